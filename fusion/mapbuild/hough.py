"""Segments by Hough on the occupied cells of a grid: a map_server grid, or ``method="hough"``.

Fully in numpy: each occupied cell (hit ``min_hits`` times) is the mean position of its
hits, weighted by their number (:meth:`~fusion.mapbuild.grid.Grid.cell_points`; the cell's
centre, weight 1, for an image), and votes in a Hough accumulator (``angle_step`` by one
cell of distance); the strongest line's nearby cells are split into runs wherever a gap is
wider than ``max_gap``; each long enough run is refitted by weighted total least squares on
its cells within ``tolerance`` of it, accepted when at least ``min_fill`` of its length is
covered, and its cells are removed (their votes subtracted). This repeats until no line
has the votes of a ``min_length`` segment. The segments are then merged, refitted and
snapped (:mod:`fusion.mapbuild.segments`), and the short faces between walls at a corner
are added back (:func:`corner_steps`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fusion.geometry import transform_points
from fusion.mapbuild.grid import Grid
from fusion.mapbuild.segments import (
    _band,
    _tls,
    merge_collinear,
    refit_segments,
    snap_corners,
    split_bent,
)
from fusion.types import (
    FloatArray,
)

__all__ = ["ExtractParams", "corner_steps", "extract_segments"]


@dataclass(frozen=True, slots=True)
class ExtractParams:
    """Parameters of the segment extraction (metres and degrees).

    Attributes
    ----------
    tolerance : float
        Half-width of a wall: cells farther than this from a line are not on it.
    max_gap : float
        A gap along a line wider than this (a door) splits it into two segments.
    min_length : float
        Shorter segments are dropped.
    min_fill : float
        Fraction of a segment's length that must be covered by occupied cells.
    angle_step : float
        Hough accumulator step, degrees (the fit refines the angle afterwards).
    merge_angle : float
        Segments at most this many degrees apart may be merged.
    merge_distance : float
        ... when each one's ends are within this of the other's line.
    max_lines : int
        Safety bound on the number of lines tried.
    max_bend : float
        A segment whose cells stray more than this (metres) from its line, averaged over a
        stretch of ``2 * tolerance`` or more, is split where two straight pieces fit best
        (:func:`~fusion.mapbuild.segments.split_bent`): a wall with a step or a bend, or
        two offset walls merged into one slanted segment. 0 (the default) turns the split
        off: measured on the real logs it does not help (docs/real-data.md, section 4).
    step_length : float
        Short pieces at least this long (metres; 0 turns it off) that join two segments at
        a corner are added (:func:`corner_steps`): the face of a recess or a pillar between
        two offset parallel walls, which the greedy extraction never finds (the walls on
        either side claim its cells). 0.15 by default: on the Intel log a 30-cm step
        between two corridor walls (its cells left after the walls' claims span about
        20 cm) was missing, and scans matched their line of it to a wall 60 cm away
        (docs/real-data.md, section 4, item 7).
    """

    tolerance: float = 0.06
    max_gap: float = 0.3
    min_length: float = 0.5
    min_fill: float = 0.7
    angle_step: float = 1.0
    merge_angle: float = 3.0
    merge_distance: float = 0.1
    max_lines: int = 4000
    max_bend: float = 0.0
    step_length: float = 0.15


def _votes(pts: FloatArray, cos: FloatArray, sin: FloatArray, rho0: float, res: float,
           n_rho: int) -> NDArray[np.int64]:
    """Hough votes of ``pts`` (N, 2): counts over (angle, distance) bins, flattened."""
    n_th = len(cos)
    out = np.zeros(n_th * n_rho, dtype=np.int64)
    for start in range(0, len(pts), 20000):
        p = pts[start:start + 20000]
        rho = p[:, :1] * cos[None, :] + p[:, 1:] * sin[None, :]
        ri = np.clip(((rho - rho0) / res).astype(np.int64), 0, n_rho - 1)
        idx = ri + (np.arange(n_th, dtype=np.int64) * n_rho)[None, :]
        out += np.bincount(idx.ravel(), minlength=n_th * n_rho)
    return out


def _runs(t: FloatArray, max_gap: float) -> list[tuple[int, int]]:
    """Index ranges ``[a, b)`` of sorted positions ``t`` split at gaps wider than max_gap."""
    if len(t) == 0:
        return []
    cuts = np.flatnonzero(np.diff(t) > max_gap) + 1
    bounds = np.concatenate([[0], cuts, [len(t)]])
    return [(int(bounds[k]), int(bounds[k + 1])) for k in range(len(bounds) - 1)]


def extract_segments(grid: Grid, params: ExtractParams | None = None) -> FloatArray:
    """Straight segments along the occupied cells of a grid.

    Parameters
    ----------
    grid : Grid
    params : ExtractParams or None

    Returns
    -------
    ndarray, shape (M, 4)
        ``[x0, y0, x1, y1]`` per segment, ``field`` frame, metres, merged and at least
        ``min_length`` long, longest first.
    """
    prm = params or ExtractParams()
    res = grid.resolution
    pts, wts = grid.cell_points()
    raw = _extract_local(pts, wts, res, prm)
    if len(raw) == 0:
        return np.zeros((0, 4))
    merged = merge_collinear(raw, prm.merge_angle, prm.merge_distance, prm.max_gap)
    merged = refit_segments(merged, pts, wts, prm.tolerance)
    if prm.max_bend > 0.0:
        merged = split_bent(merged, pts, wts, prm.tolerance, prm.max_bend, prm.min_length)
    merged = snap_corners(merged, prm.tolerance + 2.0 * res)
    length = np.hypot(merged[:, 2] - merged[:, 0], merged[:, 3] - merged[:, 1])
    merged = merged[length >= prm.min_length]
    if prm.step_length > 0.0:
        merged = corner_steps(merged, pts, wts, res, prm)
    merged = merged[np.argsort(-np.hypot(merged[:, 2] - merged[:, 0],
                                         merged[:, 3] - merged[:, 1]), kind="stable")]
    o = np.asarray(grid.origin, dtype=np.float64)
    a = transform_points(o, merged[:, 0:2])
    b = transform_points(o, merged[:, 2:4])
    return np.column_stack([a, b])


def corner_steps(segs: FloatArray, pts: FloatArray, wts: FloatArray, res: float,
                 prm: ExtractParams) -> FloatArray:
    """Add the short faces between walls that the greedy extraction leaves out.

    Two parallel walls a step apart (a recess, a pillar, a door frame) are joined by a face
    of a few cells that no segment takes: the walls on either side claim the cells within
    ``tolerance + res`` of them, and what is left is shorter than ``min_length``. A scan
    sees that face as a short line, and with no map segment for it the localizer matches
    it to the nearest parallel wall instead, which may be tens of centimetres away. Here
    the cells farther than ``tolerance`` from every segment are extracted again with
    ``step_length`` as the shortest length; each piece found is extended to the corners
    it stops short of (the segments it meets at more than 30 degrees, within
    ``tolerance + 2 res``, as :func:`~fusion.mapbuild.segments.snap_corners` does) and
    kept only when **both** of its ends reach a segment that way, and it is then at least
    ``step_length`` long.

    Parameters
    ----------
    segs : ndarray, shape (M, 4)
        ``[x0, y0, x1, y1]``, metres, the grid frame of ``pts``.
    pts, wts : ndarray, shapes (N, 2) and (N,)
        Cell points and their weights (hits), same frame.
    res : float
        Cell side, metres.
    prm : ExtractParams

    Returns
    -------
    ndarray, shape (M + K, 4)
        ``segs`` (unchanged) followed by the ``K`` pieces.
    """
    s = np.asarray(segs, dtype=np.float64).reshape(-1, 4)
    if len(s) < 2 or len(pts) == 0:
        return s
    explained = np.zeros(len(pts), dtype=bool)
    for k in range(len(s)):
        explained |= _band(s[k], pts, prm.tolerance, margin=res)[2]
    left = np.flatnonzero(~explained)
    if len(left) < 3:
        return s
    short = dataclasses.replace(prm, min_length=prm.step_length)
    cand = _extract_local(pts[left], wts[left], res, short)
    if len(cand) == 0:
        return s
    snap = prm.tolerance + 2.0 * res
    snapped = snap_corners(np.vstack([s, cand]), snap)[len(s):]
    length = np.hypot(snapped[:, 2] - snapped[:, 0], snapped[:, 3] - snapped[:, 1])
    keep = _ends_on_segments(snapped, s, snap).all(axis=1) & (length >= prm.step_length)
    return np.vstack([s, snapped[keep]])


def _ends_on_segments(cand: FloatArray, segs: FloatArray, snap: float) -> NDArray[np.bool_]:
    """For each candidate's two ends, whether it lies within ``snap`` / 4 of a segment that
    crosses the candidate at more than 30 degrees (shape (K, 2))."""
    a, b = segs[:, 0:2], segs[:, 2:4]
    v = b - a
    ln = np.hypot(v[:, 0], v[:, 1])
    u = v / ln[:, None]
    cu = cand[:, 2:4] - cand[:, 0:2]
    cu = cu / np.maximum(np.hypot(cu[:, 0], cu[:, 1]), 1e-12)[:, None]
    cross = np.abs(cu[:, None, 0] * u[None, :, 1] - cu[:, None, 1] * u[None, :, 0])
    out = np.zeros((len(cand), 2), dtype=bool)
    for e in range(2):
        p = cand[:, 2 * e:2 * e + 2]
        w = p[:, None, :] - a[None, :, :]
        t = np.einsum("jk,ijk->ij", u, w)
        d = np.abs(w[..., 0] * u[None, :, 1] - w[..., 1] * u[None, :, 0])
        on = (d <= 0.25 * snap) & (t >= -snap) & (t <= ln[None, :] + snap) & (cross > 0.5)
        out[:, e] = on.any(axis=1)
    return out


def _extract_local(pts: FloatArray, wts: FloatArray, res: float,
                   prm: ExtractParams) -> FloatArray:
    """The greedy Hough-and-fit loop on cell points ``pts`` (grid frame), weights ``wts``."""
    n = len(pts)
    if n < 2:
        return np.zeros((0, 4))
    thetas = np.arange(0.0, math.pi, math.radians(prm.angle_step))
    cos, sin = np.cos(thetas), np.sin(thetas)
    reach = float(np.hypot(*pts.max(axis=0))) + res
    rho0 = -reach
    n_rho = math.ceil(2 * reach / res) + 1
    acc = _votes(pts, cos, sin, rho0, res, n_rho)
    alive = np.ones(n, dtype=bool)
    min_votes = max(3, int(prm.min_length * prm.min_fill / res))
    band = prm.tolerance + res  # the coarse band around a Hough line
    out: list[list[float]] = []
    for _ in range(prm.max_lines):
        k = int(np.argmax(acc))
        if acc[k] < min_votes:
            break
        ti, ri = divmod(k, n_rho)
        normal = np.array([cos[ti], sin[ti]])
        rho = rho0 + (ri + 0.5) * res
        d = pts @ normal - rho
        cand = np.flatnonzero(alive & (np.abs(d) <= band))
        accepted = False
        if len(cand) >= min_votes:
            direction = np.array([-normal[1], normal[0]])
            tpos = pts[cand] @ direction
            order = np.argsort(tpos, kind="stable")
            cand, tpos = cand[order], tpos[order]
            for a, b in _runs(tpos, prm.max_gap):
                if tpos[b - 1] - tpos[a] < prm.min_length * prm.min_fill or b - a < min_votes:
                    continue
                seg, members = _fit_run(pts, wts, alive, cand[a:b], res, prm)
                if seg is None:
                    continue
                out.append(seg)
                removed = members[alive[members]]
                alive[removed] = False
                acc -= _votes(pts[removed], cos, sin, rho0, res, n_rho)
                accepted = True
        if not accepted:
            acc[k] = 0
    return np.asarray(out, dtype=np.float64).reshape(-1, 4)


def _fit_run(
    pts: FloatArray, wts: FloatArray, alive: NDArray[np.bool_], run: NDArray[np.int64],
    res: float, prm: ExtractParams,
) -> tuple[list[float] | None, NDArray[np.int64]]:
    """Refit one run of cells (weighted by their hits); returns the segment (or None) and
    the cells it claims."""
    c, u = _tls(pts[run], wts[run])
    for _ in range(2):
        t = (pts - c) @ u
        d = (pts - c) @ np.array([-u[1], u[0]])
        t_run = (pts[run] - c) @ u
        lo, hi = float(t_run.min()) - prm.max_gap, float(t_run.max()) + prm.max_gap
        near = np.flatnonzero(alive & (np.abs(d) <= prm.tolerance) & (t >= lo) & (t <= hi))
        if len(near) < 3:
            return None, run
        # keep the run of inliers that contains the original run's middle
        order = np.argsort(t[near], kind="stable")
        near = near[order]
        tn = t[near]
        mid = 0.5 * (float(t_run.min()) + float(t_run.max()))
        best = None
        for a, b in _runs(tn, prm.max_gap):
            if tn[a] - prm.max_gap <= mid <= tn[b - 1] + prm.max_gap and (
                best is None or b - a > best[1] - best[0]
            ):
                best = (a, b)
        if best is None:
            return None, run
        run = near[best[0]:best[1]]
        c, u = _tls(pts[run], wts[run])
    t = (pts[run] - c) @ u
    t0, t1 = float(t.min()), float(t.max())
    length = t1 - t0 + res  # cells cover half a cell beyond their centres
    covered = len(np.unique(np.floor(t / res))) * res
    if length < prm.min_length or covered < prm.min_fill * length:
        return None, run
    p0 = c + (t0 - 0.5 * res) * u
    p1 = c + (t1 + 0.5 * res) * u
    # claim the wall's thickness too: every live cell within the band along the segment
    tt = (pts - c) @ u
    dd = (pts - c) @ np.array([-u[1], u[0]])
    claim = np.flatnonzero(alive & (np.abs(dd) <= prm.tolerance + res) & (tt >= t0 - res)
                           & (tt <= t1 + res))
    return [float(p0[0]), float(p0[1]), float(p1[0]), float(p1[1])], claim
