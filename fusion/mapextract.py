"""Walls from a hit-count grid by seeded line growing, driven by what is left unexplained.

The scans, placed at their trusted poses, are counted in square cells
(:class:`HitGrid`: per cell the number of hits, their mean position, their second
moments and their mean range from the sensor). Segments are then grown from seeds:

1. **Seeds.** Every cell's window of ``seed_radius`` (a square of cells) is summarised by
   the scatter of the occupied cells in it (one vote a cell, so a far wall with one hit a
   cell seeds as well as a near one with hundreds); the cells are tried in the order of
   ``cells in the window x (1 - minor / major eigenvalue)``: long, straight, filled first.
2. **Growing.** From a seed's local line, the live cells within ``tolerance`` of the line
   are looked up in a band along it (a raster of the band, so the cost is the band's
   length, not the grid's size); the run of them that holds the seed, split wherever the
   gap between two cells exceeds the allowed gap, is refitted by weighted total least
   squares (weights: hits), and the band is searched again, four times as long, until the
   run stops growing. A 40-m corridor wall seen at grazing angles is one segment after a
   handful of rounds.
3. **Acceptance.** A run is a segment when it is at least ``min_length`` long and filled:
   its cells, each counted as the spacing expected between hits at its range
   (``max(cell, range x beam step)``), cover ``min_fill`` of its length. It claims the
   live cells within ``tolerance + cell / 2`` of it; a seed that fails is not retried.
4. **Coverage.** The loop runs over the seeds until none is left, then once more with
   half the minimum length over the cells left unexplained (short faces, chords of tight
   curves), again until no seed is left.

Two thresholds come from the data rather than from the log's name:

- **Tolerance**: the wall's half-width is ``2.5`` standard deviations of the hits about
  their local line, the median over the straightest windows (range noise plus the poses'
  error, as the log shows it), clipped to ``[cell / 2, 2 cells]``.
- **Allowed gap**: ``max(max_gap, gap_beams x range x beam step)``: far walls are sampled
  sparsely (a SICK's 1-deg beams are 35 cm apart at 20 m), and a gap the beams' spacing
  explains is not a door.

Curves come out as chains of chords: a chord of length ``L`` on a circle of radius ``r``
stays within ``L**2 / (8 r)`` of it, so it is as long as the tolerance allows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fusion.types import FloatArray

__all__ = ["GrowParams", "HitGrid", "beam_step", "estimate_tolerance", "grow_segments", "hit_grid"]


@dataclass(frozen=True, slots=True)
class GrowParams:
    """Parameters of the line growing (metres unless stated).

    Attributes
    ----------
    tolerance : float or None
        Half-width of a wall; None: from the data (:func:`estimate_tolerance`).
    min_length : float
        Shorter runs are not segments (the second, coverage pass uses half of it).
    min_fill : float
        Fraction of a segment's length its cells must cover (each cell counted as the
        spacing of hits expected at its range).
    max_gap : float
        Smallest gap that splits a run (a door), for near walls.
    gap_beams : float
        At range ``r`` a gap up to ``gap_beams x r x beam_step`` is the beams' spacing,
        not a door.
    beam_step : float
        Angle between two beams, radians (from the data: :func:`beam_step`).
    seed_radius : float
        Half-side of a seed's window.
    max_segments : int
        Safety bound.
    """

    tolerance: float | None = None
    min_length: float = 0.5
    min_fill: float = 0.6
    max_gap: float = 0.3
    gap_beams: float = 2.5
    beam_step: float = math.radians(1.0)
    seed_radius: float = 0.25
    max_segments: int = 20000


@dataclass(frozen=True, slots=True, eq=False)
class HitGrid:
    """Hits counted in square cells, grid frame (the lower-left corner of cell (0, 0) at
    the origin; row ``i`` is ``y``, column ``j`` is ``x``).

    Attributes
    ----------
    resolution : float
        Cell side, metres.
    counts : ndarray, shape (H, W)
        Hits per cell.
    sums : ndarray, shape (H, W, 5)
        Per cell the sums of ``x, y, x*x, x*y, y*y`` over its hits (grid frame, metres).
    range_sum : ndarray, shape (H, W)
        Per cell the sum of its hits' ranges from the sensor, metres.
    """

    resolution: float
    counts: FloatArray
    sums: FloatArray
    range_sum: FloatArray

    def mean_range(self) -> FloatArray:
        """Mean range of each cell's hits (0 where there are none), metres, shape (H, W)."""
        return np.where(self.counts > 0, self.range_sum / np.maximum(self.counts, 1.0), 0.0)


def hit_grid(local: FloatArray, ranges: FloatArray, resolution: float,
             shape: tuple[int, int]) -> HitGrid:
    """Count points ``local`` (N, 2; grid frame, metres, inside ``shape`` cells) in cells.

    ``ranges`` (N,) are the points' distances from the sensor that saw them.
    """
    h, w = shape
    j = np.clip(np.floor(local[:, 0] / resolution).astype(np.int64), 0, w - 1)
    i = np.clip(np.floor(local[:, 1] / resolution).astype(np.int64), 0, h - 1)
    flat = i * w + j
    n = h * w
    counts = np.bincount(flat, minlength=n).astype(np.float64)
    x, y = local[:, 0], local[:, 1]
    sums = np.stack([np.bincount(flat, weights=v, minlength=n)
                     for v in (x, y, x * x, x * y, y * y)], axis=1).astype(np.float64)
    rs = np.bincount(flat, weights=ranges, minlength=n).astype(np.float64)
    return HitGrid(resolution, counts.reshape(h, w), sums.reshape(h, w, 5), rs.reshape(h, w))


def _window_sums(a: FloatArray, half: int) -> FloatArray:
    """Sum of ``a`` (H, W, ...) over the (2 half + 1)^2 window around each cell (cells
    outside the grid count 0), by an integral image."""
    h, w = a.shape[:2]
    pad = [(half + 1, half), (half + 1, half)] + [(0, 0)] * (a.ndim - 2)
    c = np.pad(a, pad).cumsum(axis=0).cumsum(axis=1)
    size = 2 * half + 1
    return np.asarray(c[size:size + h, size:size + w] - c[:h, size:size + w]
                      - c[size:size + h, :w] + c[:h, :w], dtype=np.float64)


def _scatter_eig(s: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """From sums ``(n, x, y, xx, xy, yy)`` (..., 6): major and minor eigenvalues of the
    covariance, and the major direction's angle."""
    n = np.maximum(s[..., 0], 1e-12)
    mx, my = s[..., 1] / n, s[..., 2] / n
    cxx = s[..., 3] / n - mx * mx
    cxy = s[..., 4] / n - mx * my
    cyy = s[..., 5] / n - my * my
    tr = 0.5 * (cxx + cyy)
    det = np.sqrt(np.maximum(0.25 * (cxx - cyy) ** 2 + cxy * cxy, 0.0))
    ang = 0.5 * np.arctan2(2.0 * cxy, cxx - cyy)
    return tr + det, np.maximum(tr - det, 0.0), ang


def estimate_tolerance(grid: HitGrid, seed_radius: float = 0.25, top: int = 400) -> float:
    """A wall's half-width from the data: ``2.5`` standard deviations of the hits about
    their local line, median over the ``top`` straightest windows with the most hits,
    clipped to ``[resolution / 2, 2 resolution]``."""
    res = grid.resolution
    half = max(1, round(seed_radius / res))
    c = grid.counts
    s = np.concatenate([c[..., None], grid.sums], axis=2)
    ws = _window_sums(s, half)
    ok = (c > 0) & (ws[..., 0] >= 3 * half)
    if not ok.any():
        return res
    major, minor, _ = _scatter_eig(ws[ok])
    lin = 1.0 - minor / np.maximum(major, 1e-12)
    score = ws[ok][:, 0] * (lin > 0.98)
    pick = np.argsort(-score, kind="stable")[:top]
    pick = pick[score[pick] > 0]
    if len(pick) == 0:
        return res
    sigma = float(np.sqrt(np.median(minor[pick])))
    return float(np.clip(2.5 * sigma, 0.5 * res, 2.0 * res))


@dataclass(slots=True)
class _Cells:
    """The grid's occupied cells as weighted points, and the lookups the growing needs."""

    pts: FloatArray  # (N, 2) mean hit position, grid frame
    wts: FloatArray  # (N,) hits
    spacing: FloatArray  # (N,) expected distance between hits along a wall at its range
    gap: FloatArray  # (N,) allowed gap after this cell
    index: NDArray[np.int64]  # (H, W) cell id or -1
    res: float


def _cells(grid: HitGrid, prm: GrowParams) -> _Cells:
    res = grid.resolution
    occ = grid.counts > 0
    i, j = np.nonzero(occ)
    n = grid.counts[i, j]
    pts = np.column_stack([grid.sums[i, j, 0] / n, grid.sums[i, j, 1] / n])
    rng = grid.range_sum[i, j] / n
    spacing = np.maximum(res, rng * prm.beam_step)
    gap = np.maximum(prm.max_gap, prm.gap_beams * rng * prm.beam_step)
    index = np.full(occ.shape, -1, dtype=np.int64)
    index[i, j] = np.arange(len(i))
    return _Cells(pts, n, spacing, gap, index, res)


def _tls(p: FloatArray, w: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Weighted total least squares line: (centroid, unit direction)."""
    c = (w[:, None] * p).sum(axis=0) / w.sum()
    q = (p - c) * np.sqrt(w)[:, None]
    _, _, vt = np.linalg.svd(q, full_matrices=False)
    return c, vt[0]


def _band_cells(cells: _Cells, c: FloatArray, u: FloatArray, t0: float, t1: float,
                half: float) -> NDArray[np.int64]:
    """Ids of the cells whose squares a band ``[t0, t1] x [-half, half]`` along the line
    ``c + t u`` touches (a raster of the band at half-cell steps)."""
    res = cells.res
    h, w = cells.index.shape
    ts = np.arange(t0, t1 + 0.5 * res, 0.5 * res)
    ss = np.arange(-half, half + 0.5 * res, 0.5 * res)
    nrm = np.array([-u[1], u[0]])
    p = c[None, None, :] + ts[:, None, None] * u[None, None, :] + ss[None, :, None] * nrm
    jj = np.floor(p[..., 0] / res).astype(np.int64).ravel()
    ii = np.floor(p[..., 1] / res).astype(np.int64).ravel()
    inside = (ii >= 0) & (ii < h) & (jj >= 0) & (jj < w)
    ids = cells.index[ii[inside], jj[inside]]
    return np.unique(ids[ids >= 0])


def _grow(cells: _Cells, alive: NDArray[np.bool_], seed: int, c: FloatArray, u: FloatArray,
          tol: float) -> tuple[NDArray[np.int64], FloatArray, FloatArray] | None:
    """Grow a run of live cells along the line through ``c`` with direction ``u`` from the
    cell ``seed``; returns (the run's cell ids, its line's centroid, direction) or None."""
    pts = cells.pts
    t_lo, t_hi = -cells.res, cells.res
    prev = -1
    run = np.zeros(0, dtype=np.int64)
    for _ in range(12):
        span = t_hi - t_lo
        reach = max(1.0, span)
        ids = _band_cells(cells, c, u, t_lo - reach, t_hi + reach, tol + cells.res)
        ids = ids[alive[ids]]
        if len(ids) < 3:
            return None
        rel = pts[ids] - c
        d = rel @ np.array([-u[1], u[0]])
        ids = ids[np.abs(d) <= tol]
        if len(ids) < 3:
            return None
        t = (pts[ids] - c) @ u
        order = np.argsort(t, kind="stable")
        ids, t = ids[order], t[order]
        gaps = np.diff(t)
        allowed = np.minimum(cells.gap[ids[:-1]], cells.gap[ids[1:]])
        cuts = np.flatnonzero(gaps > allowed) + 1
        bounds = np.concatenate([[0], cuts, [len(t)]])
        t_seed = float((pts[seed] - c) @ u)
        k = int(np.searchsorted(bounds, int(np.searchsorted(t, t_seed)), side="right")) - 1
        k = min(max(k, 0), len(bounds) - 2)
        a, b = int(bounds[k]), int(bounds[k + 1])
        if b - a < 3:
            return None
        run = ids[a:b]
        c_new, u_new = _tls(pts[run], cells.wts[run])
        if u_new @ u < 0:
            u_new = -u_new
        c, u = c_new, u_new
        tr = (pts[run] - c) @ u
        t_lo, t_hi = float(tr.min()), float(tr.max())
        if len(run) == prev:
            break
        prev = len(run)
    return run, c, u


def grow_segments(grid: HitGrid, prm: GrowParams) -> tuple[FloatArray, float]:
    """Segments ``[x0, y0, x1, y1]`` (M, 4; grid frame, metres) along the grid's walls,
    and the tolerance used (metres)."""
    res = grid.resolution
    tol = prm.tolerance if prm.tolerance is not None else estimate_tolerance(
        grid, prm.seed_radius)
    cells = _cells(grid, prm)
    n = len(cells.pts)
    if n < 3:
        return np.zeros((0, 4)), tol
    alive = np.ones(n, dtype=bool)
    out: list[FloatArray] = []
    for min_length in (prm.min_length, 0.5 * prm.min_length):
        seeds, dirs = _seeds(grid, cells, alive, prm.seed_radius)
        tried = np.zeros(n, dtype=bool)
        for seed, ang in zip(seeds.tolist(), dirs.tolist(), strict=True):
            if len(out) >= prm.max_segments:
                break
            if not alive[seed]:
                continue
            u = np.array([math.cos(ang), math.sin(ang)])
            if tried[seed]:
                continue
            grown = _grow(cells, alive, seed, cells.pts[seed].copy(), u, tol)
            tried[seed] = True
            if grown is None:
                continue
            run, c, u = grown
            seg = _accept(cells, run, c, u, min_length, prm.min_fill)
            if seg is None:
                # the run's cells would grow the same line again: seed elsewhere
                tried[run] = True
                continue
            out.append(seg)
            a, b = seg[0:2], seg[2:4]
            length = float(np.hypot(*(b - a)))
            claim = _band_cells(cells, a, u, -res, length + res, tol + res)
            rel = cells.pts[claim] - a
            dn = np.abs(rel @ np.array([-u[1], u[0]]))
            tt = rel @ u
            claim = claim[(dn <= tol + 0.5 * res) & (tt >= -res) & (tt <= length + res)]
            alive[claim] = False
            alive[run] = False
    return np.asarray(out, dtype=np.float64).reshape(-1, 4), tol


def _seeds(grid: HitGrid, cells: _Cells, alive: NDArray[np.bool_], radius: float
           ) -> tuple[NDArray[np.int64], FloatArray]:
    """Live cells in seed order (best first) and their windows' line directions."""
    res = grid.resolution
    half = max(1, round(radius / res))
    h, w = grid.counts.shape
    live = np.flatnonzero(alive)
    ii = np.floor(cells.pts[live, 1] / res).astype(np.int64).clip(0, h - 1)
    jj = np.floor(cells.pts[live, 0] / res).astype(np.int64).clip(0, w - 1)
    # the cells' own centres: the window's shape, one vote a cell
    x, y = (jj + 0.5) * res, (ii + 0.5) * res
    s = np.zeros((h, w, 6))
    s[ii, jj] = np.column_stack([np.ones(len(live)), x, y, x * x, x * y, y * y])
    ws = _window_sums(s, half)[ii, jj]
    major, minor, ang = _scatter_eig(ws)
    lin = 1.0 - minor / np.maximum(major, 1e-12)
    score = ws[:, 0] * lin
    order = np.argsort(-score, kind="stable")
    keep = ws[order, 0] >= 3
    return live[order][keep], ang[order][keep]


def _accept(cells: _Cells, run: NDArray[np.int64], c: FloatArray, u: FloatArray,
            min_length: float, min_fill: float) -> FloatArray | None:
    """The run's segment when it is long and filled enough, else None."""
    res = cells.res
    t = (cells.pts[run] - c) @ u
    t0, t1 = float(t.min()), float(t.max())
    length = t1 - t0
    if length < min_length:
        return None
    # each distinct slot along the line, with the hit spacing expected at its range
    slot = np.floor((t - t0) / res).astype(np.int64)
    _, first = np.unique(slot, return_index=True)
    covered = float(np.minimum(cells.spacing[run[first]], 4.0 * res).sum())
    if covered < min_fill * length:
        return None
    p0, p1 = c + t0 * u, c + t1 * u
    return np.array([p0[0], p0[1], p1[0], p1[1]])


def beam_step(angles: FloatArray) -> float:
    """The angle between neighbouring beams, radians: the median positive difference of
    the sorted bearings of one scan's points (``angles``, radians)."""
    a = np.sort(np.asarray(angles, dtype=np.float64))
    d = np.diff(a)
    d = d[d > 1e-6]
    return float(np.median(d)) if len(d) else math.radians(1.0)
