"""Walls from a hit-count grid by seeded line growing, driven by what is left unexplained.

The scans, placed at their trusted poses, are counted in square cells
(:class:`HitGrid`: per cell the number of hits, their mean position and second moments,
their mean range from the sensor and the mean direction they were seen from). Segments
are then grown from seeds:

1. **Seeds.** Every cell's neighbourhood (the cells within ``seed_radius``, or within
   twice the hits' spacing at its range when that is wider) is summarised by the scatter
   of its cells (one vote a cell, so a far wall with one hit a cell seeds as well as a
   near one with hundreds); the cells are tried in the order of
   ``cells x (1 - minor / major eigenvalue)``: long, straight, filled first.
2. **Growing.** From a seed's local line, the live cells within ``tolerance`` of the line
   are looked up in a band along it (a raster of the band, so the cost is the band's
   length, not the grid's size); the run of them that holds the seed, split wherever the
   gap between two cells exceeds the allowed gap, is refitted by weighted total least
   squares (weights: hits), and the band is searched again, reaching as far again beyond
   each end as the run is long, until the
   run stops growing. A 40-m corridor wall seen at grazing angles is one segment after a
   handful of rounds.
3. **Acceptance.** A run is a segment when it is at least ``min_length`` long and filled:
   each cell covers the stretch to the next one along the line: its own cell, and beyond
   it up to the spacing expected between hits at its range and incidence
   (``range x beam step / sin(incidence)``) in proportion to the hits of the stretch's
   weaker end (up to the run's median cell); together they cover ``min_fill`` of its
   length. It runs half a cell beyond its end cells' mean hits (a cell's hits spread
   about their mean) and claims the live cells within ``tolerance + cell / 2`` of it; a
   seed that fails is not retried, nor are the cells of its run.
4. **Coverage.** The loop runs over the seeds until none is left, then once more over the
   cells left unexplained (short faces, chords of tight curves) with half the minimum
   length, a fill of ``coverage_fill`` and cells hit at least a quarter as often as the
   first pass's walls (median over the run), again until no seed is left.

Two thresholds come from the data rather than from the log's name:

- **Tolerance**: the wall's half-width is ``2.5`` standard deviations of the hits about
  their local line, the median over the straightest windows (range noise plus the poses'
  error, as the log shows it), clipped to ``[cell / 2, 2 cells]``.
- **Allowed gap**: ``max(max_gap, gap_beams x range x beam step / sin(incidence))``: far
  walls are sampled sparsely (a SICK's 1-deg beams are 35 cm apart at 20 m), walls seen at
  grazing angles more sparsely still (the incidence is the angle between the wall and the
  mean direction the cell's hits were seen from, at least 15 deg), and a gap the beams'
  spacing explains is not a door.

Curves come out as chains of chords: a chord of length ``L`` on a circle of radius ``r``
stays within ``L**2 / (8 r)`` of it, so it is as long as the tolerance allows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fusion.mapbuild.segments import _tls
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
    coverage_length : float
        The coverage pass's minimum length, as a fraction of ``min_length``.
    coverage_fill : float
        The coverage pass's ``min_fill``: its runs are short, and a short run is filled by
        chance more easily.
    coverage_hits : float
        The coverage pass keeps a run only when its cells' median hits reach this fraction
        of the median hits of the cells the first pass's walls claimed: a short run of
        cells hit far less often than the log's walls is as likely a chance alignment of
        outliers (beams through dust, a passer-by) as a surface; how often a wall's cell
        is hit depends on the log (its scans, its beams), hence the fraction.
    max_segments : int
        Safety bound.
    """

    tolerance: float | None = None
    min_length: float = 0.5
    min_fill: float = 0.65
    max_gap: float = 0.3
    gap_beams: float = 2.5
    beam_step: float = math.radians(1.0)
    seed_radius: float = 0.25
    coverage_length: float = 0.5
    coverage_hits: float = 0.25
    coverage_fill: float = 0.8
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
    view_sum : ndarray, shape (H, W, 2)
        Per cell the sum of the unit vectors from the sensor to its hits: their mean
        tells the angle a wall through the cell was seen at.
    """

    resolution: float
    counts: FloatArray
    sums: FloatArray
    range_sum: FloatArray
    view_sum: FloatArray


def hit_grid(local: FloatArray, ranges: FloatArray, views: FloatArray, resolution: float,
             shape: tuple[int, int]) -> HitGrid:
    """Count points ``local`` (N, 2; grid frame, metres, inside ``shape`` cells) in cells.

    ``ranges`` (N,) are the points' distances from the sensor that saw them, ``views``
    (N, 2) the unit vectors from that sensor to them.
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
    vs = np.stack([np.bincount(flat, weights=views[:, k], minlength=n) for k in (0, 1)],
                  axis=1).astype(np.float64)
    return HitGrid(resolution, counts.reshape(h, w), sums.reshape(h, w, 5), rs.reshape(h, w),
                   vs.reshape(h, w, 2))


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
    step: FloatArray  # (N,) range x beam step: the beams' spacing across the view, metres
    view: FloatArray  # (N, 2) mean unit vector from the sensor to the hits
    index: NDArray[np.int64]  # (H, W) cell id or -1
    res: float
    max_gap: float
    gap_beams: float

    @property
    def spacing(self) -> FloatArray:
        """Hits' spacing expected on a wall facing the sensor, metres (at least a cell)."""
        return np.maximum(self.res, self.step)

    def along(self, ids: NDArray[np.int64], u: FloatArray) -> FloatArray:
        """The beams' spacing along a wall of direction ``u`` through cells ``ids``: the
        spacing across the view over the sine of the incidence (at least 15 deg)."""
        v = self.view[ids]
        sin = np.abs(v[:, 0] * u[1] - v[:, 1] * u[0])
        return np.asarray(self.step[ids] / np.maximum(sin, _MIN_SIN), dtype=np.float64)


#: Grazing incidences below 15 deg are counted as 15 deg: a wall seen nearly edge-on gets
#: at most 3.9 times the gap it gets face-on.
_MIN_SIN = math.sin(math.radians(15.0))


def _cells(grid: HitGrid, prm: GrowParams) -> _Cells:
    occ = grid.counts > 0
    i, j = np.nonzero(occ)
    n = grid.counts[i, j]
    pts = np.column_stack([grid.sums[i, j, 0] / n, grid.sums[i, j, 1] / n])
    rng = grid.range_sum[i, j] / n
    view = grid.view_sum[i, j]
    view = view / np.maximum(np.hypot(view[:, 0], view[:, 1]), 1e-12)[:, None]
    index = np.full(occ.shape, -1, dtype=np.int64)
    index[i, j] = np.arange(len(i))
    return _Cells(pts, n, rng * prm.beam_step, view, index, grid.resolution, prm.max_gap,
                  prm.gap_beams)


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
        gap = np.maximum(cells.max_gap, cells.gap_beams * cells.along(ids, u))
        allowed = np.minimum(gap[:-1], gap[1:])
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
    tol = prm.tolerance if prm.tolerance is not None else estimate_tolerance(
        grid, prm.seed_radius)
    cells = _cells(grid, prm)
    n = len(cells.pts)
    if n < 3:
        return np.zeros((0, 4)), tol
    alive = np.ones(n, dtype=bool)
    out: list[FloatArray] = []
    _one_pass(grid, cells, alive, tol, prm.min_length, prm.min_fill, 1.0, prm, out)
    walls = ~alive
    typical = float(np.median(cells.wts[walls])) if walls.any() else 1.0
    _one_pass(grid, cells, alive, tol, prm.coverage_length * prm.min_length,
              prm.coverage_fill, prm.coverage_hits * typical, prm, out)
    return np.asarray(out, dtype=np.float64).reshape(-1, 4), tol


def _one_pass(grid: HitGrid, cells: _Cells, alive: NDArray[np.bool_], tol: float,
              min_length: float, min_fill: float, min_hits: float, prm: GrowParams,
              out: list[FloatArray]) -> None:
    """Grow from every live seed in order; append the segments to ``out`` and mark the
    cells they claim dead in ``alive``."""
    res = cells.res
    seeds, dirs = _seeds(grid, cells, alive, prm.seed_radius)
    tried = np.zeros(len(alive), dtype=bool)
    for seed, ang in zip(seeds.tolist(), dirs.tolist(), strict=True):
        if len(out) >= prm.max_segments:
            break
        if not alive[seed] or tried[seed]:
            continue
        u = np.array([math.cos(ang), math.sin(ang)])
        grown = _grow(cells, alive, seed, cells.pts[seed].copy(), u, tol)
        tried[seed] = True
        if grown is None:
            continue
        run, c, u = grown
        seg = _accept(cells, run, c, u, min_length, min_fill, min_hits)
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


def _seeds(grid: HitGrid, cells: _Cells, alive: NDArray[np.bool_], radius: float
           ) -> tuple[NDArray[np.int64], FloatArray]:
    """Live cells in seed order (best first) and their neighbourhoods' line directions.

    A cell's neighbourhood is the live cells within ``max(radius, 2 x spacing)`` of it (its
    hits' expected spacing at their range, so that a far, sparse wall has neighbours), at
    most ``_NEIGHBOURS`` of them, one vote a cell.
    """
    from scipy.spatial import cKDTree

    live = np.flatnonzero(alive)
    if len(live) < 3:
        return np.zeros(0, dtype=np.int64), np.zeros(0)
    p = cells.pts[live]
    reach = np.maximum(radius, 2.0 * cells.spacing[live])
    k = min(_NEIGHBOURS, len(live))
    dist, idx = cKDTree(p).query(p, k=k, distance_upper_bound=float(reach.max()))
    ok = (dist <= reach[:, None]) & (idx < len(live))
    q = p[np.where(ok, idx, 0)]
    n = ok.sum(axis=1).astype(np.float64)
    okf = ok.astype(np.float64)
    mx = (q[..., 0] * okf).sum(axis=1) / n
    my = (q[..., 1] * okf).sum(axis=1) / n
    dx, dy = (q[..., 0] - mx[:, None]) * okf, (q[..., 1] - my[:, None]) * okf
    sums = np.column_stack([n, np.zeros(len(n)), np.zeros(len(n)), (dx * dx).sum(axis=1),
                            (dx * dy).sum(axis=1), (dy * dy).sum(axis=1)])
    major, minor, ang = _scatter_eig(sums)
    lin = 1.0 - minor / np.maximum(major, 1e-12)
    score = n * lin
    order = np.argsort(-score, kind="stable")
    keep = n[order] >= 3
    return live[order][keep], ang[order][keep]


_NEIGHBOURS = 24


def _accept(cells: _Cells, run: NDArray[np.int64], c: FloatArray, u: FloatArray,
            min_length: float, min_fill: float, min_hits: float) -> FloatArray | None:
    """The run's segment when it is long and filled enough and its cells' median hits are
    at least ``min_hits``, else None."""
    res = cells.res
    if float(np.median(cells.wts[run])) < min_hits:
        return None
    t = (cells.pts[run] - c) @ u
    t0, t1 = float(t.min()), float(t.max())
    length = t1 - t0
    if length < min_length:
        return None
    # each cell covers the stretch to the next one: its own cell, and beyond it up to the
    # hits' spacing expected at its range and incidence, so that a sparse far wall is
    # filled; that stretch beyond the cell counts in proportion to the hits of its weaker
    # end, up to the run's median cell: a post seen end-on and a stray hit or two beyond
    # it do not make a wall
    order = np.argsort(t, kind="stable")
    ts, ids = t[order], run[order]
    d = np.diff(ts)
    reach = np.maximum(res, cells.along(ids, u))[:-1]
    share = np.minimum(1.0, cells.wts[ids] / float(np.median(cells.wts[ids])))
    weak = np.minimum(share[:-1], share[1:])
    beyond = np.clip(np.minimum(reach, d) - res, 0.0, None)
    covered = float((np.minimum(d, res) + beyond * weak).sum()) + res
    if covered < min_fill * length:
        return None
    p0, p1 = c + (t0 - 0.5 * res) * u, c + (t1 + 0.5 * res) * u
    return np.array([p0[0], p0[1], p1[0], p1[1]])


def beam_step(angles: FloatArray) -> float:
    """The angle between neighbouring beams, radians: the median positive difference of
    the sorted bearings of one scan's points (``angles``, radians)."""
    a = np.sort(np.asarray(angles, dtype=np.float64))
    d = np.diff(a)
    d = d[d > 1e-6]
    return float(np.median(d)) if len(d) else math.radians(1.0)
