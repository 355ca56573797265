"""Point-to-segment refinement of a pose: every range point against the map's segments.

The Hough fix (:mod:`localizers.hough.tracking`) rests on the scan's *lines*: in a
cluttered room those are a few short pieces (0.3-1.7 m, 10-40 points each) whose angles are a few
degrees off the walls they are matched to, and the fix's heading follows them. This step
refines a pose with *every* range point that lies near a map segment, whether or not it
was part of a detected line, by Gauss-Newton on the point-to-line distances (the classic
point-to-segment matcher of Cox's Blanche, 1991): each iteration pairs each point with the
nearest segment within a shrinking reach, and the Huber-weighted least-squares step of
``(x, y, theta)`` moves them onto their segments' lines. Points of unknown obstacles lie
farther than the reach from any segment and take no part.

Nearest segments are looked up in a :class:`SegmentField`, built once per map: a grid whose
cells hold the two segments nearest the cell's centre (within the reach), so one
iteration is one pass over the points (compiled: :mod:`localizers.hough._point_kernels`),
never a loop over segments. Frames: map segments and poses in ``field`` (metres,
radians), range points in ``base`` (metres).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fusion.types import FloatArray
from localizers.hough._kernel_args import check_shape, kernel_input

__all__ = [
    "MAX_CELLS", "PIECE_M", "PointErrors", "Refinement", "SegmentField", "explained_count",
    "refine_pose", "refinement_cov", "segment_field",
]

PIECE_M = 4.0
"""A segment's cells are found piece by piece, each piece's bounding box at most this long
(metres): the band around a long diagonal wall is a sliver of its own box."""

MAX_CELLS = 1 << 23
"""Most cells of a :class:`SegmentField` (64 MiB of two ``int32`` each): a larger map gets
coarser cells (:func:`segment_field`)."""

DAMPING = 1e-3
"""Levenberg damping of each Gauss-Newton step, per paired point (the information of one
point along a segment's normal is 1): it keeps a direction no segment constrains (along a
corridor) where it is instead of letting it drift on rounding."""


@dataclass(frozen=True, eq=False)
class SegmentField:
    """The map's segments with, for each cell of a grid over them, the nearest one.

    Attributes
    ----------
    index : ndarray of int32, shape (H, W, 2)
        ``index[i, j]``: the two segments nearest the centre ``origin + ((j + 0.5) res,
        (i + 0.5) res)`` of the cell, nearest first, when within ``reach + res``; -1
        otherwise. A point takes the nearer of its cell's two exactly: at a corner, the
        cell's nearest segment is not always the point's.
    origin : ndarray, shape (2,)
        The grid's lower-left corner, ``field`` frame, metres.
    res, reach : float
        Cell size and the largest point-to-segment distance looked up, metres.
    start, direction, normal : ndarray, shape (M, 2)
        Each segment's start point (metres), unit direction and unit normal (the
        direction turned by +90 degrees).
    length : ndarray, shape (M,)
        Metres.
    """

    index: NDArray[np.int32]
    origin: FloatArray
    res: float
    reach: float
    start: FloatArray
    direction: FloatArray
    normal: FloatArray
    length: FloatArray

    def distances(self, x: FloatArray, y: FloatArray) -> FloatArray:
        """Distance of each point ``(x, y)`` (``field`` frame, arrays of one shape) to the
        nearer of its cell's two segments, at most ``reach`` (a point off the grid, or in a
        cell without a segment, is ``reach`` away): the compiled kernels' lookup, in numpy
        for many points at once (the score of many poses, :mod:`fusion.compare.identifiable`).
        """
        if len(self.start) == 0:
            return np.full(np.shape(x), self.reach)
        j = np.floor((x - self.origin[0]) / self.res).astype(np.intp)
        i = np.floor((y - self.origin[1]) / self.res).astype(np.intp)
        h, w = self.index.shape[:2]
        inside = (i >= 0) & (i < h) & (j >= 0) & (j < w)
        ii, jj = np.where(inside, i, 0), np.where(inside, j, 0)
        best = np.full(np.shape(x), self.reach)
        for slot in (0, 1):
            m = self.index[ii, jj, slot]
            ok = inside & (m >= 0)
            mm = np.where(ok, m, 0)
            vx, vy = x - self.start[mm, 0], y - self.start[mm, 1]
            t = np.clip(vx * self.direction[mm, 0] + vy * self.direction[mm, 1], 0.0,
                        self.length[mm])
            d = np.hypot(vx - t * self.direction[mm, 0], vy - t * self.direction[mm, 1])
            best = np.where(ok, np.minimum(best, d), best)
        return best

    def arrays(self) -> tuple[NDArray[np.int32], FloatArray, float, FloatArray, FloatArray,
                              FloatArray, FloatArray]:
        """The field as the compiled kernels take it: ``(index, origin, res, start,
        direction, normal, length)``."""
        return (self.index, self.origin, self.res, self.start, self.direction, self.normal,
                self.length)


def segment_field(
    start: FloatArray, end: FloatArray, reach: float, res: float = 0.05
) -> SegmentField:
    """The :class:`SegmentField` of segments ``start[m] -> end[m]`` (``field`` frame,
    metres, shape (M, 2) each) for distances up to ``reach`` metres, cells of ``res``
    metres (coarser when the grid would exceed :data:`MAX_CELLS`).

    Built once per map: each segment marks the cells of its band that it is one of the two
    nearest segments of (the loop is over segments, at build time only).
    """
    start = np.asarray(start, dtype=np.float64).reshape(-1, 2)
    end = np.asarray(end, dtype=np.float64).reshape(-1, 2)
    if len(start) == 0:  # a map of landmarks only: one cell, no segment
        none = np.zeros((0, 2))
        return SegmentField(np.full((1, 1, 2), -1, dtype=np.int32), np.zeros(2), float(res),
                            float(reach), none, none, none, np.zeros(0))
    d = end - start
    length = np.hypot(d[:, 0], d[:, 1])
    direction = d / length[:, None]
    normal = np.stack([-direction[:, 1], direction[:, 0]], axis=1)
    lo = np.minimum(start.min(axis=0), end.min(axis=0))
    hi = np.maximum(start.max(axis=0), end.max(axis=0))
    span = hi - lo + 2.0 * reach
    cells = float(span[0] * span[1]) / (res * res)
    if cells > MAX_CELLS:
        res *= math.sqrt(cells / MAX_CELLS)
    margin = reach + 2.0 * res
    origin = lo - margin
    w = math.ceil(float(hi[0] - lo[0] + 2.0 * margin) / res)
    h = math.ceil(float(hi[1] - lo[1] + 2.0 * margin) / res)
    best = np.full((h, w, 2), np.inf)
    index = np.full((h, w, 2), -1, dtype=np.int32)
    limit = reach + res
    for m in range(len(start)):
        # the band around a long diagonal segment is a sliver of its bounding box: the
        # box of each piece of at most PIECE_M is looked at instead (a cell two pieces
        # share is taken once)
        pieces = max(1, math.ceil(float(length[m]) / PIECE_M))
        for k in range(pieces):
            p0 = start[m] + d[m] * (k / pieces) if k else start[m]
            p1 = start[m] + d[m] * ((k + 1) / pieces) if k + 1 < pieces else end[m]
            _mark(index, best, m, (p0, p1), (start[m], direction[m], float(length[m])),
                  (origin, float(res), limit))
    return SegmentField(index, origin, float(res), float(reach), start, direction, normal, length)


def _mark(index: NDArray[np.int32], best: FloatArray, m: int,
          piece: tuple[FloatArray, FloatArray], seg: tuple[FloatArray, FloatArray, float],
          grid: tuple[FloatArray, float, float]) -> None:
    """Make segment ``m`` one of the two nearest of each cell of ``piece``'s bounding box
    (within ``limit``) that it is nearer than: ``seg`` is the whole segment's ``(start,
    direction, length)``, ``grid`` ``(origin, res, limit)``; ``index`` and ``best`` (the
    two distances) are updated in place."""
    (p0, p1), (s0, u, length), (origin, res, limit) = piece, seg, grid
    h, w = index.shape[:2]
    a0 = np.maximum(np.floor((np.minimum(p0, p1) - limit - origin) / res).astype(np.intp), 0)
    a1 = np.minimum(np.ceil((np.maximum(p0, p1) + limit - origin) / res).astype(np.intp), (w, h))
    jj, ii = np.meshgrid(np.arange(a0[0], a1[0]), np.arange(a0[1], a1[1]))
    vx = origin[0] + (jj + 0.5) * res - s0[0]
    vy = origin[1] + (ii + 0.5) * res - s0[1]
    t = np.clip(vx * u[0] + vy * u[1], 0.0, length)
    dist = np.hypot(vx - t * u[0], vy - t * u[1])
    near = (dist <= limit) & (index[ii, jj, 0] != m) & (index[ii, jj, 1] != m)
    ii, jj, dist = ii[near], jj[near], dist[near]
    first = dist < best[ii, jj, 0]
    second = ~first & (dist < best[ii, jj, 1])
    f, g = (ii[first], jj[first]), (ii[second], jj[second])
    best[f[0], f[1], 1] = best[f[0], f[1], 0]
    index[f[0], f[1], 1] = index[f[0], f[1], 0]
    best[f[0], f[1], 0] = dist[first]
    index[f[0], f[1], 0] = m
    best[g[0], g[1], 1] = dist[second]
    index[g[0], g[1], 1] = m


@dataclass(frozen=True, eq=False)
class Refinement:
    """The result of :func:`refine_pose`.

    Attributes
    ----------
    pose : ndarray, shape (3,)
        The refined robot pose, ``field`` frame, metres and radians (heading in
        ``(-pi, pi]``).
    information : ndarray, shape (3, 3)
        ``J^T W J`` of the last pairing at ``pose`` (per unit point variance): the pose's
        covariance is ``sigma^2 inv(information)`` for a point standard deviation
        ``sigma``.
    inliers : int
        Points within the inlier distance of their segment at ``pose``.
    rms : float
        RMS distance of those points, metres.
    """

    pose: FloatArray
    information: FloatArray
    inliers: int
    rms: float


def refine_pose(
    field: SegmentField,
    points: FloatArray,
    pose: FloatArray,
    schedule: Sequence[float],
    huber: float,
    inlier: float,
    min_pairs: int = 10,
) -> Refinement | None:
    """Refine ``pose`` so that ``points`` lie on the map's segments (compiled:
    :func:`localizers.hough._point_kernels.refine_kernel`).

    Each point is paired with the nearer of its cell's two segments (:class:`SegmentField`)
    when its projection falls between that segment's ends; each step solves the damped,
    Huber-weighted normal equations of the point-to-line distances.

    Parameters
    ----------
    field : SegmentField
        The map's segments (:func:`segment_field`, built with a reach of at least
        ``max(schedule)``).
    points : ndarray, shape (N, 2)
        Range points, ``base`` frame, metres.
    pose : ndarray, shape (3,)
        The starting robot pose, ``field`` frame, metres and radians.
    schedule : sequence of float
        One Gauss-Newton step per entry: the points within that distance (metres) of their
        nearest segment at the current pose are paired (wide first, to reach a start a few
        decimetres off; narrow last, to leave clutter out).
    huber : float
        Residuals beyond this (metres) are weighted down as ``huber / |r|``.
    inlier : float
        A point within this distance (metres) of its segment at the result is an inlier.
    min_pairs : int
        Fewer paired points at any step: no result.

    Returns
    -------
    Refinement or None
        None when a step has fewer than ``min_pairs`` pairs or the result is not finite.
    """
    from localizers.hough._point_kernels import refine_kernel  # numba: loaded on first use

    x = np.array(pose, dtype=np.float64).reshape(3)
    pts = kernel_input(np.asarray(points, dtype=np.float64).reshape(-1, 2))
    ok, xk, info_k, n_in, rms_k = refine_kernel(
        field.arrays(), pts, x, np.asarray(schedule, dtype=np.float64),
        (float(huber), float(inlier), int(min_pairs), DAMPING),
    )
    return Refinement(xk, info_k, int(n_in), float(rms_k)) if ok else None


@dataclass(frozen=True)
class PointErrors:
    """What a refined pose's covariance (:func:`refinement_cov`) takes the points' errors
    to be.

    Attributes
    ----------
    constant_m, growth : float
        Each point's own error, independent of the others': standard deviation
        ``sqrt(constant_m^2 + (growth r)^2)`` at range ``r`` (metres; metres per metre).
    map_m : float
        Each map segment's offset along its normal, shared by every point paired with it
        (metres): a wall is only as well placed as the map has it.
    scale : float
        A relative error of every range of the frame, shared by all its points (a camera's
        pitch error).
    """

    constant_m: float
    growth: float
    map_m: float
    scale: float


def refinement_cov(
    field: SegmentField,
    points: FloatArray,
    pose: FloatArray,
    reach: float,
    huber: float,
    errors: PointErrors,
    walls: NDArray[np.intp] | None = None,
) -> FloatArray | None:
    """The covariance (3, 3) of a pose refined by :func:`refine_pose` with ``reach`` its
    last pairing reach and ``huber`` its Huber width, under ``errors``.

    The refinement solves ``H dx = J^T W r``, so its error is ``H^-1 J^T W e`` for the
    points' errors ``e``; its covariance is the sandwich ``H^-1 Cov(J^T W e) H^-1``. The
    points of one wall share its offset and every point shares the frame's range
    scale, so ``Cov(J^T W e)`` is ``sum_i w_i^2 sigma_i^2 j_i j_i^T + map^2 sum_s g_s
    g_s^T + scale^2 v v^T`` with ``g_s = sum_{i on wall s} w_i j_i`` and ``v = sum_i w_i l_i
    j_i`` (``l_i`` the residual's derivative by the range scale): a hundred points on one
    wall observe it no better than the wall is placed, not ten times better than one point.
    None when fewer than three points pair or ``H`` is singular.

    Parameters
    ----------
    field : SegmentField
        The map's segments, as for :func:`refine_pose`.
    points : ndarray, shape (N, 2)
        Range points, ``base`` frame, metres.
    pose : ndarray, shape (3,)
        The refined pose, ``field`` frame, metres and radians.
    reach, huber : float
        Metres.
    errors : PointErrors
    walls : ndarray of intp, shape (M,), optional
        Each segment's wall (``0 .. G - 1``): the segments of one wall share its offset
        (a built map cuts a wall into many collinear pieces; the Hough localizer passes
        its reference lines, :attr:`~localizers.hough.refmap.ReferenceMap.seg_line`).
        Default: every segment its own wall.
    """
    from localizers.hough._point_kernels import spread_kernel  # numba: loaded on first use

    pts = kernel_input(np.asarray(points, dtype=np.float64).reshape(-1, 2))
    x = np.asarray(pose, dtype=np.float64).reshape(3)
    m = len(field.start)
    wall = np.ascontiguousarray(np.arange(m) if walls is None else walls, dtype=np.intp)
    check_shape("walls", wall, (m,))
    if m and (int(wall.min()) < 0 or int(wall.max()) >= m):
        raise ValueError(f"walls must number the segments' walls 0 .. {m - 1}")
    h, meat, n = spread_kernel(
        field.arrays(), pts, x, float(reach), float(huber),
        (errors.constant_m, errors.growth, errors.map_m, errors.scale),
        wall,
    )
    if n < 3:
        return None
    try:
        h_inv = np.linalg.inv(h)
    except np.linalg.LinAlgError:
        return None
    cov = h_inv @ meat @ h_inv
    cov = 0.5 * (cov + cov.T)
    return cov if bool(np.all(np.isfinite(cov))) else None


def explained_count(field: SegmentField, points: FloatArray, pose: FloatArray, tol: float) -> int:
    """How many of ``points`` (``base`` frame, (N, 2)) lie within ``tol`` metres of a map
    segment (their projection between its ends) with the robot at ``pose`` (``field``
    frame): the points the map explains there. ``tol`` at most the field's reach."""
    from localizers.hough._point_kernels import explained_kernel  # numba: loaded on first use

    pts = kernel_input(np.asarray(points, dtype=np.float64).reshape(-1, 2))
    x = np.asarray(pose, dtype=np.float64).reshape(3)
    return int(explained_kernel(field.arrays(), pts, x, float(tol)))
