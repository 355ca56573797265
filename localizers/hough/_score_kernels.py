"""The compiled scoring of poses on maps of many segments, behind
:func:`localizers.hough.scoring.score_poses`.

Two cell lists of the map (compressed rows: cell ``c`` lists ``items[start[c]:start[c + 1]]``)
replace the loops over every segment and every wall: the segments within a reach of each
cell's centre, for the near test (the exact distance to the cell's segments only), and the
walls within a reach of each cell's centre, for the through-wall test (the exact crossing
test against the walls of the cells a ray passes). Both tests are the exact path's, so the
scores are the exact path's up to rounding; the reaches make the lists complete (see
:func:`cell_lists` and :func:`score_kernel`).

The kernels compile no function of another module into themselves, so numba's cache of
this file (``cache=True``, beside it) is stale exactly when this file changes.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba
import numpy as np

__all__ = ["cell_lists", "coarse_kernel", "crosses", "crossing_kernel", "score_kernel"]

_F = TypeVar("_F", bound=Callable[..., Any])


def _jit(f: _F) -> _F:
    return cast(_F, numba.njit(cache=True, nogil=True)(f))


@_jit
def _seg_dist(px: float, py: float, ax: float, ay: float, bx: float, by: float) -> float:
    """``fusion.geometry.point_segment_distance`` of one point and one segment."""
    ex = bx - ax
    ey = by - ay
    qx = px - ax
    qy = py - ay
    ll = ex * ex + ey * ey
    t = (qx * ex + qy * ey) / (ll if ll > 0.0 else 1.0)
    t = min(max(t, 0.0), 1.0)
    dx = qx - t * ex
    dy = qy - t * ey
    return math.sqrt(dx * dx + dy * dy)


@_jit
def cell_lists(start: Any, end: Any, origin: Any, res: float, h: int, w: int,
               reach: float) -> Any:
    """The segments ``start[k] -> end[k]`` ((K, 2), metres) within ``reach`` metres of each
    cell's centre, for a grid of ``h`` by ``w`` cells of ``res`` metres from ``origin``
    (cell ``(i, j)``, row ``i`` along y, is ``i * w + j``): ``(first, items)``, ``first``
    (h w + 1,) int64, ``items`` the segment indices."""
    counts = np.zeros(h * w + 1, dtype=np.int64)
    items = np.empty(0, dtype=np.int64)
    fill = np.empty(0, dtype=np.int64)
    for p in range(2):  # count, then fill
        if p == 1:
            for c in range(h * w):
                counts[c + 1] += counts[c]
            items = np.empty(counts[h * w], dtype=np.int64)
            fill = counts[:h * w].copy()
        for k in range(start.shape[0]):
            ax, ay, bx, by = start[k, 0], start[k, 1], end[k, 0], end[k, 1]
            j0 = max(math.floor((min(ax, bx) - reach - origin[0]) / res), 0)
            j1 = min(math.floor((max(ax, bx) + reach - origin[0]) / res), w - 1)
            i0 = max(math.floor((min(ay, by) - reach - origin[1]) / res), 0)
            i1 = min(math.floor((max(ay, by) + reach - origin[1]) / res), h - 1)
            for i in range(i0, i1 + 1):
                cy = origin[1] + (i + 0.5) * res
                for j in range(j0, j1 + 1):
                    cx = origin[0] + (j + 0.5) * res
                    if _seg_dist(cx, cy, ax, ay, bx, by) <= reach:
                        if p == 0:
                            counts[i * w + j + 1] += 1
                        else:
                            items[fill[i * w + j]] = k
                            fill[i * w + j] += 1
    return counts, items


@_jit
def _near(px: float, py: float, tol: float, grid: Any, seg_a: Any, seg_b: Any) -> bool:
    """Whether a point is within ``tol`` of one of its cell's segments."""
    first, items, origin, res, h, w = grid
    j = math.floor((px - origin[0]) / res)
    i = math.floor((py - origin[1]) / res)
    if i < 0 or i >= h or j < 0 or j >= w:
        return False
    c = i * w + j
    for q in range(first[c], first[c + 1]):
        k = items[q]
        if _seg_dist(px, py, seg_a[k, 0], seg_a[k, 1], seg_b[k, 0], seg_b[k, 1]) <= tol:
            return True
    return False


@_jit
def crosses(x0: float, y0: float, vx: float, vy: float, ax: float, ay: float,
            ex: float, ey: float) -> bool:
    """The ray ``(x0, y0) + t (vx, vy)``, ``0 < t < 1``, crosses the wall from ``(ax, ay)``
    along ``(ex, ey)`` (the exact scoring's test; the visibility kernel's too)."""
    cx = ax - x0
    cy = ay - y0
    den = vx * ey - vy * ex
    tn = cx * ey - cy * ex
    un = cx * vy - cy * vx
    if den < 0.0:
        den, tn, un = -den, -tn, -un
    return den > 1e-12 and tn > 1e-6 * den and tn < (1.0 - 1e-6) * den and (
        un >= 0.0 and un <= den
    )


@_jit
def _clip(x0: float, y0: float, vx: float, vy: float, grid: Any) -> tuple[float, float]:
    """The part ``t0 <= t <= t1`` of the ray ``(x0, y0) + t (vx, vy)``, ``0 <= t <= 1``,
    inside the grid's extent (outside it there is no wall); ``t0 > t1`` when none is."""
    origin, res, h, w = grid[2], grid[3], grid[4], grid[5]
    t0 = 0.0
    t1 = 1.0
    lo = (origin[0], origin[1])
    hi = (origin[0] + w * res, origin[1] + h * res)
    for ax in range(2):
        p = x0 if ax == 0 else y0
        d = vx if ax == 0 else vy
        if d == 0.0:
            if p < lo[ax] or p > hi[ax]:
                return 1.0, 0.0
            continue
        ta = (lo[ax] - p) / d
        tb = (hi[ax] - p) / d
        if ta > tb:
            ta, tb = tb, ta
        t0 = max(t0, ta)
        t1 = min(t1, tb)
    return t0, t1


@_jit
def _walk(x0: float, y0: float, vx: float, vy: float, grid: Any, step: float, walls: Any,
          tally: Any, ray: int, behind: float) -> bool:
    """The walls the ray ``(x0, y0) + t (vx, vy)``, ``0 < t < 1``, crosses: the walls of
    the cells of its samples, ``step`` metres apart, inside the grid's extent.

    ``walls`` is ``(wall_a, wall_b)``, (W, 2) each. With ``ray < 0``, whether the ray
    crosses one (the walk stops at the first). Otherwise each wall it crosses, with its end
    more than ``behind`` metres behind the wall's line, that ``mark`` (W,) does not already
    name ``ray`` for is marked and counted in ``counts`` (W,) (``tally`` is ``(counts,
    mark)``); the result is then whether it counted one."""
    first, items, origin, res, h, w = grid
    wall_a, wall_b = walls
    counts, mark = tally
    length = math.sqrt(vx * vx + vy * vy)
    if length <= 0.0:
        return False
    t0, t1 = _clip(x0, y0, vx, vy, grid)
    if t0 > t1:
        return False
    n = math.ceil((t1 - t0) * length / step) + 1
    last = -1
    found = False
    for s in range(n + 1):
        t = t0 + (t1 - t0) * min(s / n, 1.0)
        j = min(max(math.floor((x0 + t * vx - origin[0]) / res), 0), w - 1)
        i = min(max(math.floor((y0 + t * vy - origin[1]) / res), 0), h - 1)
        c = i * w + j
        if c == last:
            continue
        last = c
        for q in range(first[c], first[c + 1]):
            k = items[q]
            if ray >= 0 and mark[k] == ray:
                continue
            ex = wall_b[k, 0] - wall_a[k, 0]
            ey = wall_b[k, 1] - wall_a[k, 1]
            if crosses(x0, y0, vx, vy, wall_a[k, 0], wall_a[k, 1], ex, ey):
                if ray < 0:
                    return True
                # the end's distance behind the wall's line: a beam that grazes a wall made
                # of several segments crosses one and ends on the next, just behind its line
                el = math.sqrt(ex * ex + ey * ey)
                qx = x0 + vx - wall_a[k, 0]
                qy = y0 + vy - wall_a[k, 1]
                if abs(ex * qy - ey * qx) <= behind * el:
                    continue
                found = True
                mark[k] = ray
                counts[k] += 1
    return found


@_jit
def crossing_kernel(origins: Any, ends: Any, grid: Any, step: float, wall_a: Any,
                    wall_b: Any, behind: float) -> Any:
    """How many of the rays ``origins[r] -> ends[r]`` ((R, 2) each, metres) cross each wall
    ``wall_a[k] -> wall_b[k]`` and end more than ``behind`` metres behind its line: (W,)
    int64, each ray counted once per wall. ``grid`` as :func:`score_kernel`'s
    ``wall_grid`` for a sampling ``step``."""
    counts = np.zeros(wall_a.shape[0], dtype=np.int64)
    mark = np.full(wall_a.shape[0], -1, dtype=np.int64)  # the last ray that counted it
    for r in range(origins.shape[0]):
        _walk(origins[r, 0], origins[r, 1], ends[r, 0] - origins[r, 0],
              ends[r, 1] - origins[r, 1], grid, step, (wall_a, wall_b), (counts, mark), r,
              behind)
    return counts


@_jit
def score_kernel(poses: Any, fx: Any, fy: Any, tol: float, near_grid: Any, segments: Any,
                 wall_grid: Any, step: float, walls_ab: Any) -> Any:
    """The scores (H,) of ``poses`` (H, 3) whose scan points are ``fx, fy`` (H, N, ``field``
    frame): the fraction of points within ``tol`` of a segment and not seen through a
    wall, minus the fraction seen through one and not near a segment.

    ``segments`` and ``walls_ab`` are ``(start, end)`` pairs of (S, 2) and (W, 2) arrays;
    ``near_grid`` and ``wall_grid`` are ``(first, items, origin, res, h, w)``
    (:func:`cell_lists` of the segments within ``tol`` plus half a cell's diagonal, and of
    the walls within ``step / 2`` plus half a cell's diagonal): a point within ``tol`` of a
    segment is within that reach of its cell's centre, and a ray crossing a wall has a
    sample within ``step / 2`` of the crossing, so each list holds every segment or wall
    the exact test could find.
    """
    seg_a, seg_b = segments
    wall_a = walls_ab[0]
    hn = fx.shape[0]
    n = fx.shape[1]
    out = np.zeros(hn)
    if n == 0:
        return out
    walls = wall_a.shape[0] > 0
    unused = np.zeros(0, dtype=np.int64)
    for hh in range(hn):
        x0 = poses[hh, 0]
        y0 = poses[hh, 1]
        good = 0
        bad = 0
        for p in range(n):
            px = fx[hh, p]
            py = fy[hh, p]
            near = _near(px, py, tol, near_grid, seg_a, seg_b)
            behind = False
            if walls:
                rx = px - x0
                ry = py - y0
                d = math.sqrt(rx * rx + ry * ry)
                k = max(d - tol, 0.0) / max(d, 1e-12)
                behind = _walk(x0, y0, rx * k, ry * k, wall_grid, step, walls_ab,
                               (unused, unused), -1, 0.0)
            if near and not behind:
                good += 1
            elif behind and not near:
                bad += 1
        out[hh] = (good - bad) / n
    return out


@_jit
def coarse_kernel(near: Any, origin: Any, res: float, poses: Any, pts: Any) -> Any:
    """The fraction (H,) of the points ``pts`` (n, 2, ``base`` frame) that fall in a true
    cell of ``near`` (h, w; cell ``(i, j)`` from ``origin``, ``res`` metres, row ``i``
    along y) under each of ``poses`` (H, 3): the points transformed one at a time, no
    (H, n) arrays."""
    hn = poses.shape[0]
    n = pts.shape[0]
    h = near.shape[0]
    w = near.shape[1]
    out = np.zeros(hn)
    if n == 0:
        return out
    for k in range(hn):
        x0 = poses[k, 0]
        y0 = poses[k, 1]
        c = math.cos(poses[k, 2])
        s = math.sin(poses[k, 2])
        hits = 0
        for p in range(n):
            qx = pts[p, 0]
            qy = pts[p, 1]
            j = math.floor((x0 + c * qx - s * qy - origin[0]) / res)
            i = math.floor((y0 + s * qx + c * qy - origin[1]) / res)
            if 0 <= i < h and 0 <= j < w and near[i, j]:
                hits += 1
        out[k] = hits / n
    return out
