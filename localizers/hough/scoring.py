"""How well a pose explains a scan: the scores of global matching.

A pose's score is the fraction of the scan's points within a tolerance of a map segment,
minus the fraction (not near one) seen through a wall (:func:`score_poses`); the coarse
scoring of many hypotheses counts only the points near a segment, on a precomputed grid
for maps of many segments (:class:`NearGrid`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fusion.geometry import point_segment_distance, transform_points_by
from fusion.types import FloatArray
from localizers.hough.refmap import ReferenceMap

__all__ = [
    "NearGrid",
    "coarse_scores",
    "near_grid",
    "score_pose",
    "score_poses",
    "shorten_factor",
]

BoolArray = NDArray[np.bool_]


def score_pose(ref: ReferenceMap, points: FloatArray, pose: FloatArray, tol: float) -> float:
    """How well a pose explains a scan: the fraction of ``points`` (N, 2, ``base`` frame)
    within ``tol`` metres of a map segment when the robot is at ``pose`` (``field`` frame),
    minus the fraction of points (not near a segment) that lie behind a wall, seen through
    it. In ``[-1, 1]``; 0 for no points."""
    p = np.asarray(pose, dtype=np.float64).reshape(1, 3)
    return float(score_poses(ref, points, p, tol)[0])


def shorten_factor(dist: FloatArray, tol: float) -> FloatArray:
    """The factor that shortens rays of lengths ``dist`` (metres) by ``tol`` (to zero at
    most): a point seen through a wall is one whose ray, shortened so, crosses it."""
    return np.asarray(np.maximum(dist - tol, 0.0) / np.maximum(dist, 1e-12))


def score_poses(ref: ReferenceMap, points: FloatArray, poses: FloatArray, tol: float) -> FloatArray:
    """:func:`score_pose` of several poses at once (``poses`` (H, 3), ``field`` frame;
    ``points`` (N, 2), ``base`` frame), (H,): the fraction of points within ``tol`` metres
    of a segment minus the fraction (not near one) seen through a wall."""
    x = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    if len(x) == 0 or len(points) == 0 or len(ref.seg_alpha) == 0:
        return np.zeros(len(x))
    fx, fy = transform_points_by(x, points)  # (H, N), field frame
    rx, ry = fx - x[:, 0, None], fy - x[:, 1, None]  # from the robot
    fm = ref.field_map
    dist_seg = point_segment_distance(np.stack([fx.ravel(), fy.ravel()], axis=1),
                                      fm.seg_start, fm.seg_end)  # (H N, S)
    near = (dist_seg.min(axis=1) <= tol).reshape(fx.shape)
    if len(ref.wall_a) == 0:
        return np.asarray(near.mean(axis=1), dtype=np.float64)
    # the ray from the robot to each point shortened by tol, against every wall
    dist = np.sqrt(rx * rx + ry * ry)
    k = shorten_factor(dist, tol)
    vx, vy = rx * k, ry * k  # (H, N)
    we = ref.wall_b - ref.wall_a  # (W, 2)
    cx = ref.wall_a[:, 0] - x[:, 0, None]  # (H, W)
    cy = ref.wall_a[:, 1] - x[:, 1, None]
    den = vx[:, :, None] * we[:, 1] - vy[:, :, None] * we[:, 0]  # (H, N, W)
    tn = (cx * we[:, 1] - cy * we[:, 0])[:, None, :]
    un = cx[:, None, :] * vy[:, :, None] - cy[:, None, :] * vx[:, :, None]
    sgn = np.where(den >= 0.0, 1.0, -1.0)
    ad, tn, un = den * sgn, tn * sgn, un * sgn
    hit = (ad > 1e-12) & (tn > 1e-6 * ad) & (tn < (1.0 - 1e-6) * ad) & (un >= 0.0) & (un <= ad)
    behind = np.any(hit, axis=2)
    return np.asarray(np.mean(near & ~behind, axis=1) - np.mean(behind & ~near, axis=1))


@dataclass(frozen=True, slots=True, eq=False)
class NearGrid:
    """Cells of the map's plane that lie within a tolerance of a segment (``field`` frame).

    Attributes
    ----------
    near : ndarray of bool, shape (H, W)
        ``near[i, j]``: the cell centred on ``origin + ((j + 0.5) res, (i + 0.5) res)`` is
        within ``tol`` (plus half a cell) of a segment.
    origin : ndarray, shape (2,)
        Metres.
    res, tol : float
        Metres.
    """

    near: NDArray[np.bool_]
    origin: FloatArray
    res: float
    tol: float

    def lookup(self, px: FloatArray, py: FloatArray) -> NDArray[np.bool_]:
        """Whether each point (any shape, metres) falls in a near cell (False outside)."""
        h, w = self.near.shape
        j = np.floor((px - self.origin[0]) / self.res).astype(np.intp)
        i = np.floor((py - self.origin[1]) / self.res).astype(np.intp)
        inside = (i >= 0) & (i < h) & (j >= 0) & (j < w)
        return np.asarray(self.near[np.clip(i, 0, h - 1), np.clip(j, 0, w - 1)] & inside)


def near_grid(ref: ReferenceMap, tol: float, res: float | None = None) -> NearGrid:
    """The :class:`NearGrid` of ``ref`` for ``tol`` metres (cells of ``tol / 3`` by default).

    Built once per map and tolerance: samples every half cell along the segments, each
    marking the cells within ``tol`` of it.
    """
    step = float(res) if res is not None else max(tol / 3.0, 0.01)
    xmin, ymin, xmax, ymax = ref.bounds
    margin = tol + 2 * step
    origin = np.array([xmin - margin, ymin - margin])
    w = math.ceil((xmax - xmin + 2 * margin) / step)
    h = math.ceil((ymax - ymin + 2 * margin) / step)
    near = np.zeros((h, w), dtype=bool)
    a = ref.field_map.seg_start
    e = ref.field_map.seg_end - a
    pts: list[FloatArray] = []
    for k in range(len(a)):  # once per map
        n = max(2, math.ceil(float(np.hypot(*e[k])) / (0.5 * step)) + 1)
        t = np.linspace(0.0, 1.0, n)
        pts.append(a[k] + t[:, None] * e[k])
    if pts:
        q = np.vstack(pts)
        ci = np.floor((q[:, 1] - origin[1]) / step).astype(np.intp)
        cj = np.floor((q[:, 0] - origin[0]) / step).astype(np.intp)
        r = math.ceil(tol / step)
        for di in range(-r, r + 1):
            for dj in range(-r, r + 1):
                if (abs(di) - 0.5) ** 2 + (abs(dj) - 0.5) ** 2 > (tol / step) ** 2 and (di or dj):
                    continue
                ii = np.clip(ci + di, 0, h - 1)
                jj = np.clip(cj + dj, 0, w - 1)
                near[ii, jj] = True
    return NearGrid(near, origin, step, float(tol))


def coarse_scores(
    ref: ReferenceMap, px: FloatArray, py: FloatArray, tol: float, grid: NearGrid | None = None
) -> FloatArray:
    """Fraction of points (H, n) near a segment, per hypothesis, (H,).

    With ``grid`` (a :class:`NearGrid`), a point counts when it falls in a cell within the
    grid's tolerance of a segment: one lookup per point, for maps of hundreds of segments.
    Without it, a point counts when its distance to a segment's line is within ``tol`` and
    its position along the line within the segment's extent (plus ``tol``).
    """
    if grid is not None:
        return np.asarray(grid.lookup(px, py).mean(axis=1), dtype=np.float64)
    ca, sa = np.cos(ref.seg_alpha), np.sin(ref.seg_alpha)
    hits = np.zeros(px.shape, dtype=bool)
    for s in range(len(ca)):  # per segment (a few tens), vectorized over hypotheses/points
        dist = px * ca[s] + py * sa[s] - ref.seg_d[s]
        u = -px * sa[s] + py * ca[s]
        hits |= (np.abs(dist) <= tol) & (u >= ref.seg_u0[s] - tol) & (u <= ref.seg_u1[s] + tol)
    return np.asarray(hits.mean(axis=1), dtype=np.float64)
