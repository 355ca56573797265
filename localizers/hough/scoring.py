"""How well a pose explains a scan: the scores of global matching.

A pose's score is the fraction of the scan's points within a tolerance of a map segment,
minus the fraction (not near one) seen through a wall (:func:`score_poses`); the coarse
scoring of many hypotheses counts only the points near a segment, on a precomputed grid
for maps of many segments (:class:`NearGrid`).

On maps of more than :data:`SCORE_GRID_SEGMENTS` segments, :func:`score_poses` tests
each point against the segments and walls listed in precomputed cells of the map
(:class:`ScoreGrids`, compiled in :mod:`localizers.hough._score_kernels`) instead of
against every segment and every wall: the same tests on fewer segments, so the same
scores up to rounding. Smaller maps are scored exactly, segment by segment.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fusion.geometry import point_segment_distance, transform_points_by
from fusion.types import FloatArray
from localizers.hough._kernel_args import kernel_input
from localizers.hough._score_kernels import (
    cell_lists,
    coarse_kernel,
    crossing_kernel,
    score_kernel,
)
from localizers.hough.refmap import ReferenceMap

__all__ = [
    "SCORE_GRID_SEGMENTS",
    "NearGrid",
    "ScoreGrids",
    "coarse_scores",
    "coarse_scores_at",
    "near_grid",
    "score_grids",
    "score_pose",
    "score_poses",
    "score_poses_on_grids",
    "shorten_factor",
    "wall_crossings",
]

SCORE_GRID_SEGMENTS = 50
"""Maps with more segments are scored on :class:`ScoreGrids`, and their global
hypotheses' coarse scores on a :class:`NearGrid`: below it the exact loops over the
segments cost less than the cells' lookups."""

NEAR_CELL_M = 0.1
"""Side of the near test's cells, metres: each lists the segments within the tolerance
plus half its diagonal, a few on a map of short segments."""

WALL_CELL_M = 0.4
"""Side of the through-wall test's cells, metres; a ray is sampled every half cell."""

GRID_TOL_M = 0.25
"""The grids are built for tolerances up to this (or the largest asked for), metres."""

MAX_CELLS = 4_000_000
"""Cells of a grid at most (the cells grow on larger maps)."""

_CACHED_MAPS = 4
"""Maps whose grids are kept (a process localizes on one map, tests on a few)."""

CellGrid = tuple[NDArray[np.int64], NDArray[np.int64], FloatArray, float, int, int]
"""A cell list as the kernels take it: ``(first, items, origin, res, h, w)``."""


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


def score_poses(
    ref: ReferenceMap, points: FloatArray, poses: FloatArray, tol: float, *, exact: bool = False
) -> FloatArray:
    """:func:`score_pose` of several poses at once (``poses`` (H, 3), ``field`` frame;
    ``points`` (N, 2), ``base`` frame), (H,): the fraction of points within ``tol`` metres
    of a segment minus the fraction (not near one) seen through a wall.

    On maps of more than :data:`SCORE_GRID_SEGMENTS` segments the tests run on the map's
    :func:`score_grids` (the same scores up to rounding: a point at ``tol`` from a segment
    or a ray grazing a wall's end may count otherwise); ``exact`` tests every segment and
    wall instead, on any map.
    """
    x = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    if len(x) == 0 or len(points) == 0 or len(ref.seg_alpha) == 0:
        return np.zeros(len(x))
    if not exact and len(ref.seg_alpha) > SCORE_GRID_SEGMENTS:
        return score_poses_on_grids(ref, points, x, tol)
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


def score_poses_on_grids(ref: ReferenceMap, points: FloatArray, poses: FloatArray,
                         tol: float) -> FloatArray:
    """:func:`score_poses` on the map's :func:`score_grids`, whatever its size (``fusion
    warmup`` compiles the kernel so on a small map); ``poses`` (H, 3), ``points`` (N, 2),
    (H,)."""
    x = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    fx, fy = transform_points_by(x, points)  # (H, N), field frame
    g = score_grids(ref, tol)
    return np.asarray(score_kernel(
        kernel_input(x), kernel_input(fx), kernel_input(fy), float(tol), g.near,
        (kernel_input(ref.field_map.seg_start), kernel_input(ref.field_map.seg_end)),
        g.walls, g.step, (kernel_input(ref.wall_a), kernel_input(ref.wall_b)),
    ), dtype=np.float64)


@dataclass(frozen=True, slots=True, eq=False)
class ScoreGrids:
    """The cell lists of a map that :func:`score_poses` tests points against.

    Attributes
    ----------
    near : CellGrid
        Per cell of about :data:`NEAR_CELL_M`, the segments within ``tol`` plus half the
        cell's diagonal of its centre: every segment within ``tol`` of a point in it.
    walls : CellGrid
        Per cell of about :data:`WALL_CELL_M`, the walls within ``step / 2`` plus half the
        cell's diagonal of its centre: every wall a ray crosses within ``step / 2`` of a
        point in it (the ray's samples are ``step`` apart).
    step : float
        Metres between a ray's samples.
    tol : float
        The largest tolerance the near lists hold, metres.
    """

    near: CellGrid
    walls: CellGrid
    step: float
    tol: float


def _cell_grid(
    bounds: tuple[float, float, float, float], start: FloatArray, end: FloatArray, res: float,
    reach: float, reach_cells: float = 0.0,
) -> CellGrid:
    """The :func:`~localizers.hough._score_kernels.cell_lists` of segments ``start -> end``
    within ``reach`` plus ``reach_cells`` cells plus half a cell's diagonal of each cell's
    centre, over ``bounds`` (``xmin, ymin, xmax, ymax``) plus that and a cell; cells of
    ``res`` metres, or larger on a map of more than :data:`MAX_CELLS` of them."""
    xmin, ymin, xmax, ymax = bounds
    span = max(xmax - xmin, 1e-3) + 2 * (reach + 3 * res), max(ymax - ymin, 1e-3) + 2 * (
        reach + 3 * res)
    res = max(res, math.sqrt(span[0] * span[1] / MAX_CELLS))
    cell_reach = reach + res * (reach_cells + math.sqrt(0.5)) + 1e-9
    margin = cell_reach + res
    origin = np.array([xmin - margin, ymin - margin])
    w = math.ceil((xmax - xmin + 2 * margin) / res)
    h = math.ceil((ymax - ymin + 2 * margin) / res)
    first, items = cell_lists(kernel_input(start), kernel_input(end), origin, res, h, w,
                              cell_reach)
    return first, items, origin, float(res), int(h), int(w)


def score_grids(ref: ReferenceMap, tol: float) -> ScoreGrids:
    """The :class:`ScoreGrids` of ``ref`` for tolerances up to ``tol`` (at least
    :data:`GRID_TOL_M`), built on first use and kept for the last few maps."""
    key = id(ref)
    hit = _GRIDS.get(key)
    if hit is not None and hit[0] is ref and hit[1].tol >= tol:
        return hit[1]
    t = max(float(tol), GRID_TOL_M)
    near = _cell_grid(ref.bounds, ref.field_map.seg_start, ref.field_map.seg_end, NEAR_CELL_M, t)
    # a ray is sampled every half cell: a crossing is within a quarter cell of a sample
    walls = _cell_grid(ref.bounds, ref.wall_a, ref.wall_b, WALL_CELL_M, 0.0, 0.25)
    grids = ScoreGrids(near, walls, 0.5 * walls[3], t)
    _GRIDS.pop(key, None)
    _GRIDS[key] = (ref, grids)  # the map held, so its id names no other map meanwhile
    while len(_GRIDS) > _CACHED_MAPS:
        del _GRIDS[next(iter(_GRIDS))]
    return grids


_GRIDS: dict[int, tuple[ReferenceMap, ScoreGrids]] = {}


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


def coarse_scores_at(
    ref: ReferenceMap, poses: FloatArray, points: FloatArray, tol: float,
    grid: NearGrid | None = None,
) -> FloatArray:
    """:func:`coarse_scores` of ``points`` (n, 2, ``base`` frame) under each of ``poses``
    (H, 3, ``field`` frame), (H,).

    With ``grid`` the points are transformed and looked up one at a time, compiled
    (:func:`~localizers.hough._score_kernels.coarse_kernel`): the hundreds of thousands
    of hypotheses of a large map need no (H, n) arrays.
    """
    x = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    if grid is not None:
        return np.asarray(coarse_kernel(grid.near, kernel_input(grid.origin), float(grid.res),
                                        kernel_input(x), kernel_input(points)),
                          dtype=np.float64)
    px, py = transform_points_by(x, points)
    return coarse_scores(ref, px, py, tol)


def wall_crossings(wall_a: FloatArray, wall_b: FloatArray, origins: FloatArray,
                   ends: FloatArray, behind: float = 0.0) -> NDArray[np.int64]:
    """How many of the rays ``origins[r] -> ends[r]`` ((R, 2) each, metres) cross each
    wall ``wall_a[k] -> wall_b[k]`` ((W, 2) each) and end more than ``behind`` metres
    behind the wall's line: (W,), a ray counted once per wall (the crossing test of the
    through-wall score, on the same cells)."""
    a = np.asarray(wall_a, dtype=np.float64).reshape(-1, 2)
    b = np.asarray(wall_b, dtype=np.float64).reshape(-1, 2)
    o = np.asarray(origins, dtype=np.float64).reshape(-1, 2)
    e = np.asarray(ends, dtype=np.float64).reshape(-1, 2)
    if len(a) == 0 or len(o) == 0:
        return np.zeros(len(a), dtype=np.int64)
    ends_ab = np.vstack([a, b])
    bounds = (float(ends_ab[:, 0].min()), float(ends_ab[:, 1].min()),
              float(ends_ab[:, 0].max()), float(ends_ab[:, 1].max()))
    grid = _cell_grid(bounds, a, b, WALL_CELL_M, 0.0, 0.25)
    return np.asarray(crossing_kernel(kernel_input(o), kernel_input(e), grid,
                                      0.5 * grid[3], kernel_input(a), kernel_input(b),
                                      float(behind)),
                      dtype=np.int64)
