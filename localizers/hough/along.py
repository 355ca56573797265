"""Moving a partial fix along its free direction (Iocchi & Nardi, section 3.3).

A fix from one line, or from parallel lines only, leaves the position along them free.
:func:`search_along` finds the shift that explains the scan best: where the walls near
the line end, where the line has a gap, where a line crosses (interval arithmetic over
bins along the free direction, no per-point loop).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fusion.geometry import (
    transform_points,
)
from fusion.types import FloatArray
from localizers.hough.refmap import ReferenceMap
from localizers.hough.scoring import (
    score_pose,
    shorten_factor,
)

__all__ = ["AlongParams", "search_along"]



def _safe(c: FloatArray) -> FloatArray:
    """``c`` with its zeros (``|c| < 1e-12``) replaced by ``1e-12``: a bound divided by it
    is then far outside any map (all or nothing, as the exact limit), with no branch."""
    return np.where(np.abs(c) < 1e-12, 1e-12, c)


def _near_intervals(
    q: FloatArray, u: FloatArray, a: FloatArray, b: FloatArray, r: float
) -> tuple[FloatArray, FloatArray]:
    """For points ``q`` (N, 2) moved by ``s u``: the shifts at which each is within ``r`` of
    the line of each segment ``a -> b`` (S, 2 each) and within its extent plus ``r``
    (:func:`coarse_scores`' test), (N, S) each; empty as ``lo >= hi``."""
    e = b - a
    length = np.maximum(np.sqrt(np.einsum("sk,sk->s", e, e)), 1e-12)
    eh = e / length[:, None]
    m = np.stack([-eh[:, 1], eh[:, 0]], axis=1)
    inv_t = 1.0 / _safe(eh @ u)  # (S,)
    inv_n = 1.0 / _safe(m @ u)
    t0 = q @ eh.T - np.einsum("sk,sk->s", a, eh)  # (N, S) along, at s = 0
    n0 = q @ m.T - np.einsum("sk,sk->s", a, m)  # across
    ta, tb = (-r - t0) * inv_t, (length + r - t0) * inv_t
    na, nb = (-r - n0) * inv_n, (r - n0) * inv_n
    lo = np.maximum(np.minimum(ta, tb), np.minimum(na, nb))
    hi = np.minimum(np.maximum(ta, tb), np.maximum(na, nb))
    return lo, hi


def _crossing_intervals(
    x0: FloatArray, v: FloatArray, u: FloatArray, wa: FloatArray, wb: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """For the rays ``x0 -> x0 + v`` (``v`` (N, 2)) moved by ``s u``: the shifts at which
    each crosses each wall ``wa -> wb`` (W, 2 each), (N, W) each; empty as ``lo >= hi``.

    Along ``u`` (``x``) and across it (``y``): a moved ray meets the wall where both have
    the same ``y``, at ``s = x_wall(y) - x_ray(y)``, linear in ``y`` over the overlap of
    their ``y`` ranges, so the interval spans its values at the overlap's two ends."""
    nu = np.array([-u[1], u[0]])
    vx, vy = v @ u, _safe(v @ nu)  # (N,)
    y0, rx0 = float(x0 @ nu), float(x0 @ u)
    ax, ay = wa @ u, wa @ nu  # (W,)
    bx, by_ = wb @ u, wb @ nu
    dy = _safe(by_ - ay)
    kw = (bx - ax) / dy  # dx/dy of each wall
    kr = vx / vy  # of each ray
    r_lo, r_hi = np.minimum(y0, y0 + vy), np.maximum(y0, y0 + vy)
    w_lo, w_hi = np.minimum(ay, ay + dy), np.maximum(ay, ay + dy)
    y1 = np.maximum(r_lo[:, None], w_lo[None, :])  # (N, W)
    y2 = np.minimum(r_hi[:, None], w_hi[None, :])
    f1 = (ax + (y1 - ay) * kw) - (rx0 + (y1 - y0) * kr[:, None])
    f2 = (ax + (y2 - ay) * kw) - (rx0 + (y2 - y0) * kr[:, None])
    miss = (y1 > y2) | (np.einsum("nk,nk->n", v, v) < 1e-24)[:, None]
    return np.where(miss, np.inf, np.minimum(f1, f2)), np.maximum(f1, f2)


def _coverage(lo: FloatArray, hi: FloatArray, s0: float, step: float, n_bins: int) -> FloatArray:
    """How many rows' union of intervals (N, K) covers each bin centre
    ``s0 + (k + 0.5) step``, (n_bins,).

    The intervals in the bins' range, offset by row (so that one sort groups them by
    row and orders each row's), each add only what they reach beyond the ones before."""
    span = n_bins * step
    lo_c = np.maximum(lo, s0 - step)
    hi_c = np.minimum(hi, s0 + span + step)
    row, col = np.nonzero(hi_c > lo_c)
    if len(row) == 0:
        return np.zeros(n_bins)
    off = row * (span + 4.0 * step)
    a0 = lo_c[row, col] - s0 + off
    b0 = hi_c[row, col] - s0 + off
    order = np.argsort(a0, kind="stable")
    a0, b0, off = a0[order], b0[order], off[order]
    reach = np.maximum.accumulate(b0)
    before = np.concatenate([[-np.inf], reach[:-1]])
    a = np.maximum(a0, before) - off
    b = np.maximum(b0, before) - off
    k0 = np.clip(np.ceil(a / step - 0.5), 0, n_bins).astype(np.intp)
    k1 = np.clip(np.floor(b / step - 0.5), -1, n_bins - 1).astype(np.intp)
    ok = (b > a) & (k0 <= k1)
    diff = np.bincount(k0[ok], minlength=n_bins + 1) - np.bincount(k1[ok] + 1, minlength=n_bins + 1)
    return np.asarray(np.cumsum(diff[:n_bins]), dtype=np.float64)


@dataclass(frozen=True, slots=True)
class AlongParams:
    """The search of :func:`search_along`: bins of ``step`` metres over the map's bounds
    plus ``margin`` metres; the runs counted within ``along_tol`` metres (the score's
    tolerance when None); with ``unique_within`` (metres), a shift that is not the only one
    within ``unique_margin`` (a fraction of the points) is refused."""

    step: float = 0.01
    margin: float = 0.5
    along_tol: float | None = None
    unique_within: float | None = None
    unique_margin: float = 0.05


def search_along(
    ref: ReferenceMap,
    points: FloatArray,
    pose: FloatArray,
    normal: FloatArray,
    tol: float,
    params: AlongParams = AlongParams(),
    score: float | None = None,
) -> tuple[FloatArray, float]:
    """The best pose along the line a partial fix leaves free, by the points' score.

    A partial fix (only parallel lines matched) fixes the heading and the position across
    the lines, not along them; but their extents do: where a wall ends, a door gap, a
    short wall across. This is :func:`score_pose` of the poses ``pose + s u``
    (``u = (-normal_y, normal_x)``, the same heading), every ``step`` metres of ``s`` over
    the map's bounds (plus ``margin``), computed exactly without scoring each pose: a
    point moved along ``u`` is within ``tol`` of a segment over one interval of ``s`` (the
    segment's capsule is convex), and its ray (shortened by ``tol``) crosses a wall over
    one interval too; the score is the number of points covered by their near intervals
    minus the number covered by their crossing intervals, over the points. It is flat
    while every point stays on its segment, so the result is the middle of the best
    score's run of shifts (of the best runs, the one nearest ``pose``).

    The runs may be counted with a tighter tolerance, ``along_tol``: occluder points a
    few centimetres in front of a hidden wall make a run beside the true one with
    ``tol``, fewer of them with a tighter band (2 cm noise keeps the wall points in it).
    The shift found is kept only when its :func:`score_pose` with ``tol`` is better.

    With ``unique_within`` the shift must also be the only one: when a shift farther than
    that (metres) from the one found counts within ``unique_margin`` (a fraction of the
    points) as many points (a line whose ends are out of view fits a range of shifts;
    two places along it may fit alike), the result is ``pose`` with the score ``-inf``:
    the position along the line is not determined.

    Parameters
    ----------
    ref : ReferenceMap
    points : ndarray, shape (N, 2)
        The scan, ``base`` frame, metres.
    pose : ndarray, shape (3,)
        The partial fix, ``field`` frame, metres and radians.
    normal : ndarray, shape (2,)
        Its observed direction of position (unit, ``field`` frame).
    tol : float
        Score tolerance, metres.
    params : AlongParams
    score : float, optional
        :func:`score_pose` of ``pose`` with ``tol`` when the caller has it.

    Returns
    -------
    pose : ndarray, shape (3,)
        ``field`` frame, metres and radians; ``pose`` itself when no shift scores better.
    score : float
        Its score (the fraction of points near a segment minus those seen through a
        wall, as :func:`score_pose` with ``tol``, to the bins' edges).
    """
    step, margin, along_tol = params.step, params.margin, params.along_tol
    unique_within, unique_margin = params.unique_within, params.unique_margin
    p0 = np.asarray(pose, dtype=np.float64)
    base = score_pose(ref, points, p0, tol) if score is None else float(score)
    nrm = np.asarray(normal, dtype=np.float64)
    if len(points) == 0 or len(ref.seg_alpha) == 0 or not np.all(np.isfinite(nrm)):
        return p0.copy(), base
    u = np.array([-nrm[1], nrm[0]]) / max(float(np.hypot(nrm[0], nrm[1])), 1e-12)
    # the shifts that keep the position inside the bounds: a slab per axis
    xmin, ymin, xmax, ymax = ref.bounds
    s_lo, s_hi = -math.inf, math.inf
    for k, (lo, hi) in enumerate(((xmin - margin, xmax + margin), (ymin - margin, ymax + margin))):
        if abs(u[k]) < 1e-9:
            if not lo <= p0[k] <= hi:
                return p0.copy(), base
            continue
        a, b = (lo - p0[k]) / u[k], (hi - p0[k]) / u[k]
        s_lo, s_hi = max(s_lo, min(a, b)), min(s_hi, max(a, b))
    n_bins = math.floor((s_hi - s_lo) / step) if s_hi > s_lo else 0
    if n_bins < 1:
        return p0.copy(), base
    q = transform_points(p0, points)  # (N, 2), field frame at s = 0
    fm = ref.field_map
    stol = tol if along_tol is None else float(along_tol)
    n_lo, n_hi = _near_intervals(q, u, fm.seg_start, fm.seg_end, stol)
    count = _coverage(n_lo, n_hi, s_lo, step, n_bins)
    if len(ref.wall_a):
        rel = q - p0[:2]
        dist = np.sqrt(np.einsum("nk,nk->n", rel, rel))
        v = rel * shorten_factor(dist, stol)[:, None]
        b_lo, b_hi = _crossing_intervals(p0[:2], v, u, ref.wall_a, ref.wall_b)
        count = count - _coverage(b_lo, b_hi, s_lo, step, n_bins)
    top = float(np.max(count))
    best = np.flatnonzero(count >= top - 0.5)
    # runs of consecutive best bins; the middle of the one nearest s = 0
    breaks = np.flatnonzero(np.diff(best) > 1)
    starts = np.concatenate([best[:1], best[breaks + 1]])
    ends = np.concatenate([best[breaks], best[-1:]])
    mids = s_lo + (0.5 * (starts + ends) + 0.5) * step
    s_best = float(mids[np.argmin(np.abs(mids))])
    if unique_within is not None:
        centres = s_lo + (np.arange(n_bins) + 0.5) * step
        rival = (count >= top - max(0.5, unique_margin * len(points))) & (
            np.abs(centres - s_best) > unique_within)
        if bool(np.any(rival)):
            return p0.copy(), -math.inf
    if stol == tol and top / len(points) <= base:
        return p0.copy(), base
    cand = p0.copy()
    cand[:2] += s_best * u
    sc = score_pose(ref, points, cand, tol)
    return (cand, sc) if sc > base else (p0.copy(), base)
