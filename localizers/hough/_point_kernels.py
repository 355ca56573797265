"""The compiled point refinement behind :mod:`localizers.hough.refine`.

A refinement is a few Gauss-Newton steps over a few hundred points, each pairing every
point with its cell's nearer segment: loops over the points, compiled with numba, because
as array operations their cost would be the calls' overhead, not the arithmetic. A
field's arrays come as the tuple of :meth:`~localizers.hough.refine.SegmentField.arrays`
``(index, origin, res, start, direction, normal, length)``.

The kernel compiles no function of another module into itself, so numba's cache of this
file (``cache=True``, beside it) is stale exactly when this file changes.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba
import numpy as np

__all__ = [
    "bins_kernel", "explained_kernel", "refine_kernel", "residual_kernel", "scale_fit_kernel",
    "spread_kernel",
]

_F = TypeVar("_F", bound=Callable[..., Any])


def _jit(f: _F) -> _F:
    return cast(_F, numba.njit(cache=True, nogil=True)(f))


@_jit
def _wrap(angle: float) -> float:
    """``fusion.geometry.wrap_angle``: to ``(-pi, pi]``, unchanged when already in it."""
    if -math.pi < angle <= math.pi:
        return angle
    two_pi = 2.0 * math.pi
    w: float = np.fmod(angle + math.pi, two_pi)
    if w <= 0.0:
        w += two_pi
    return w - math.pi


@_jit
def _paired(field: Any, wx: float, wy: float, reach: float) -> Any:
    """The segment a point at ``(wx, wy)`` (``field`` frame) pairs with, the nearer of its
    cell's two, and its signed distance across that segment's line: ``(-1, 0.0)`` when the
    point is off the grid, its cell holds no segment, its projection falls past the
    nearer one's ends or it lies ``reach`` or farther from its line."""
    index, origin, res, start, direction, normal, length = field
    j = math.floor((wx - origin[0]) / res)
    i = math.floor((wy - origin[1]) / res)
    if i < 0 or i >= index.shape[0] or j < 0 or j >= index.shape[1]:
        return -1, 0.0
    best = math.inf
    seg = -1
    across_best = 0.0
    past_best = 0.0
    for k in range(2):
        m = index[i, j, k]
        if m < 0:
            continue
        vx = wx - start[m, 0]
        vy = wy - start[m, 1]
        along = vx * direction[m, 0] + vy * direction[m, 1]
        across = vx * normal[m, 0] + vy * normal[m, 1]
        past = along - min(max(along, 0.0), length[m])
        d2 = across * across + past * past
        if d2 < best:
            best = d2
            seg = m
            across_best = across
            past_best = past
    if seg < 0 or past_best != 0.0 or not abs(across_best) < reach:
        return -1, 0.0
    return seg, across_best


@_jit
def _pairing(field: Any, pts: Any, pose: Any, reach: float, huber: float, inlier: float) -> Any:
    """The points (``base`` frame) paired at ``pose`` with the nearer of their cell's two
    segments, when within ``reach`` of its line and between its ends: the weighted normal
    equations ``J^T W J`` (3, 3) and ``J^T W r`` (3,) (``J`` the distance's derivative in
    ``x, y, theta``; residuals beyond ``huber`` weighted ``huber / |r|``), the pairs'
    count, and the count and sum of squares of the pairs within ``inlier``."""
    info, grad, n, n_in, sq_in, _, _, _ = _sums(field, pts, pose, reach, huber, inlier,
                                                (0.0, 0.0), np.zeros(0, dtype=np.intp))
    return info, grad, n, n_in, sq_in


@_jit
def _sums(field: Any, pts: Any, pose: Any, reach: float, huber: float, inlier: float,
          own: Any, group: Any) -> Any:
    """The one pass over the points behind :func:`_pairing` and :func:`spread_kernel`:
    :func:`_pairing`'s five figures, and, when ``group`` (S,) numbers each segment's
    wall (``0 .. G - 1``; empty: not wanted), the sums of the covariance of ``J^T W e``:
    ``sum_i w_i^2 sigma_i^2 j_i j_i^T`` (3, 3) with ``sigma_i^2 = a^2 + (b r_i)^2`` for
    ``own = (a, b)``, each wall's ``sum w_i j_i`` (G, 3) and ``sum_i w_i l_i j_i`` (3,),
    ``l_i`` the distance's derivative by a relative scale of the point's range."""
    normal = field[5]
    a_own, b_own = own
    spread = group.shape[0] > 0
    c = math.cos(pose[2])
    s = math.sin(pose[2])
    info = np.zeros((3, 3))
    grad = np.zeros(3)
    meat = np.zeros((3, 3))
    n_group = 0
    for g in range(group.shape[0]):
        n_group = max(n_group, group[g] + 1)
    per_group = np.zeros((n_group, 3))
    lever_sum = np.zeros(3)
    n = 0
    n_in = 0
    sq_in = 0.0
    for p in range(pts.shape[0]):
        qx = c * pts[p, 0] - s * pts[p, 1]
        qy = s * pts[p, 0] + c * pts[p, 1]
        wx = pose[0] + qx
        wy = pose[1] + qy
        seg, across_best = _paired(field, wx, wy, reach)
        if seg < 0:
            continue
        nx = normal[seg, 0]
        ny = normal[seg, 1]
        jac0 = nx
        jac1 = ny
        jac2 = ny * qx - nx * qy
        a = abs(across_best)
        wt = 1.0 if a <= huber else huber / max(a, huber)
        jw = (jac0 * wt, jac1 * wt, jac2 * wt)
        jac = (jac0, jac1, jac2)
        for r in range(3):
            grad[r] += jw[r] * across_best
            for q in range(3):
                info[r, q] += jw[r] * jac[q]
        n += 1
        if a < inlier:
            n_in += 1
            sq_in += across_best * across_best
        if spread:
            r2 = pts[p, 0] * pts[p, 0] + pts[p, 1] * pts[p, 1]
            var_p = a_own * a_own + b_own * b_own * r2
            lever = nx * qx + ny * qy
            for r in range(3):
                per_group[group[seg], r] += jw[r]
                lever_sum[r] += jw[r] * lever
                for q in range(3):
                    meat[r, q] += jw[r] * jw[q] * var_p
    return info, grad, n, n_in, sq_in, meat, per_group, lever_sum


@_jit
def spread_kernel(field: Any, pts: Any, pose: Any, reach: float, huber: float,
                  noise: Any, group: Any) -> Any:
    """``localizers.hough.refine.refinement_cov``'s sums at a refined ``pose``: the points
    paired as :func:`_pairing` pairs them give ``H = J^T W J`` (3, 3) and the covariance
    of ``J^T W r`` (3, 3) under three errors: each point's own (independent; variance
    ``a^2 + (b r)^2`` of its range ``r``), each wall's offset along its normal (shared by
    the points of its segments; variance ``map^2``) and a scale of every range of the frame
    (shared by all its points; variance ``k^2``). ``noise`` is ``(a, b, map, k)``,
    ``group`` (S,) numbers each segment's wall (``0 .. G - 1``; at least one segment).
    Returns ``(H, S, n)``, ``n`` the pairs."""
    a, b, sig_map, k = noise
    info, _, n, _, _, meat, per_group, lever_sum = _sums(
        field, pts, pose, reach, huber, math.inf, (a, b), group)
    m2 = sig_map * sig_map
    for g in range(per_group.shape[0]):
        for r in range(3):
            for q in range(3):
                meat[r, q] += m2 * per_group[g, r] * per_group[g, q]
    for r in range(3):
        for q in range(3):
            meat[r, q] += k * k * lever_sum[r] * lever_sum[q]
    return info, meat, n


@_jit
def _solve3(a: Any, b: Any) -> Any:
    """``a x = b`` for a 3 x 3 ``a`` by Cramer's rule (NaN when singular)."""
    det = (a[0, 0] * (a[1, 1] * a[2, 2] - a[1, 2] * a[2, 1])
           - a[0, 1] * (a[1, 0] * a[2, 2] - a[1, 2] * a[2, 0])
           + a[0, 2] * (a[1, 0] * a[2, 1] - a[1, 1] * a[2, 0]))
    x = np.empty(3)
    if det == 0.0:
        x[:] = np.nan
        return x
    for col in range(3):
        m = a.copy()
        for r in range(3):
            m[r, col] = b[r]
        x[col] = (m[0, 0] * (m[1, 1] * m[2, 2] - m[1, 2] * m[2, 1])
                  - m[0, 1] * (m[1, 0] * m[2, 2] - m[1, 2] * m[2, 0])
                  + m[0, 2] * (m[1, 0] * m[2, 1] - m[1, 1] * m[2, 0])) / det
    return x


@_jit
def refine_kernel(field: Any, pts: Any, pose: Any, schedule: Any, params: Any) -> Any:
    """``localizers.hough.refine.refine_pose``: one damped Gauss-Newton step per entry
    of ``schedule`` (a float array of pairing reaches), ``params`` ``(huber, inlier,
    min_pairs, damping)``. Returns ``(ok, pose (3,), information (3, 3), inliers, rms)``;
    ``ok`` False when a step has fewer than ``min_pairs`` pairs or the pose is not
    finite."""
    huber, inlier, min_pairs, damping = params
    x = pose.copy()
    for step in range(schedule.shape[0]):
        info, grad, n, _, _ = _pairing(field, pts, x, schedule[step], huber, inlier)
        if n < min_pairs:
            return False, x, info, 0, math.inf
        for r in range(3):
            info[r, r] += damping * n
        dx = _solve3(info, grad)
        for r in range(3):
            x[r] -= dx[r]
        if not (math.isfinite(x[0]) and math.isfinite(x[1]) and math.isfinite(x[2])):
            return False, x, info, 0, math.inf
        x[2] = _wrap(x[2])
    info, _, n, n_in, sq_in = _pairing(field, pts, x, schedule[schedule.shape[0] - 1],
                                       huber, inlier)
    if n < min_pairs:
        return False, x, info, 0, math.inf
    rms = math.sqrt(sq_in / n_in) if n_in > 0 else math.inf
    return True, x, info, n_in, rms


@_jit
def explained_kernel(field: Any, pts: Any, pose: Any, tol: float) -> int:
    """``localizers.hough.refine.explained_count``: the points at ``pose`` whose nearer
    cell segment lies within ``tol`` (their projection between its ends)."""
    _, _, n, _, _ = _pairing(field, pts, pose, tol, tol, math.inf)
    count: int = n
    return count


@_jit
def residual_kernel(field: Any, pts: Any, pose: Any, max_range: float, stride: int,
                    model: Any) -> Any:
    """A fix's residuals (``HoughLocalizer._noise_step``): every ``stride``-th point
    (``base`` frame) within ``max_range`` (not finite: not within), at ``pose``, paired
    with the segment nearest the centre of its cell (a point off the grid takes its edge's
    cell) when within ``reach`` of its line. A fix's residuals need no more: a point near
    a corner may take the other wall's segment, and their median does not mind.

    ``field`` is ``(index, origin, res, reach, start, normal)``, ``model`` the range
    noise's ``(constant, growth)`` (NaN: none yet). Returns ``(d, r, n, q, med)``: each
    pair's signed distance (M,), range (M,), segment normal (M, 2) and offset from the
    robot (M, 2, ``field`` frame), and the upper median of ``(d / sigma(r))^2``,
    ``sigma(r)^2 = constant^2 + (growth r)^2`` (NaN without pairs or a model).
    """
    index, origin, res, reach, start, normal = field
    h = index.shape[0]
    w = index.shape[1]
    c = math.cos(pose[2])
    s = math.sin(pose[2])
    a2 = model[0] * model[0]
    b2 = model[1] * model[1]
    r2_max = max_range * max_range
    m = (pts.shape[0] + stride - 1) // stride
    d = np.empty(m)
    r = np.empty(m)
    n = np.empty((m, 2))
    q = np.empty((m, 2))
    z2 = np.empty(m)
    k = 0
    for p in range(0, pts.shape[0], stride):
        x = pts[p, 0]
        y = pts[p, 1]
        r2 = x * x + y * y
        if not r2 <= r2_max:
            continue
        qx = c * x - s * y
        qy = s * x + c * y
        wx = pose[0] + qx
        wy = pose[1] + qy
        j = min(max(math.floor((wx - origin[0]) / res), 0), w - 1)
        i = min(max(math.floor((wy - origin[1]) / res), 0), h - 1)
        g = index[i, j, 0]
        if g < 0:
            continue
        dist = (wx - start[g, 0]) * normal[g, 0] + (wy - start[g, 1]) * normal[g, 1]
        if not abs(dist) < reach:
            continue
        d[k] = dist
        r[k] = math.sqrt(r2)
        n[k, 0] = normal[g, 0]
        n[k, 1] = normal[g, 1]
        q[k, 0] = qx
        q[k, 1] = qy
        z2[k] = dist * dist / (a2 + b2 * r2)
        k += 1
    med = np.sort(z2[:k])[k // 2] if k > 0 else math.nan
    return d[:k], r[:k], n[:k], q[:k], med


@_jit
def _inv4(a: Any) -> Any:
    """The inverse of the 4 x 4 matrix ``a`` by Gauss-Jordan elimination with partial
    pivoting, and whether it exists (a zero pivot: it does not)."""
    m = a.copy()
    inv = np.eye(4)
    for col in range(4):
        piv = col
        for r in range(col + 1, 4):
            if abs(m[r, col]) > abs(m[piv, col]):
                piv = r
        if m[piv, col] == 0.0 or not math.isfinite(m[piv, col]):
            return False, inv
        if piv != col:
            for k in range(4):
                m[col, k], m[piv, k] = m[piv, k], m[col, k]
                inv[col, k], inv[piv, k] = inv[piv, k], inv[col, k]
        p = m[col, col]
        for k in range(4):
            m[col, k] /= p
            inv[col, k] /= p
        for r in range(4):
            if r != col:
                f = m[r, col]
                if f != 0.0:
                    for k in range(4):
                        m[r, k] -= f * m[col, k]
                        inv[r, k] -= f * inv[col, k]
    return True, inv


@_jit
def scale_fit_kernel(jac: Any, lever: Any, d: Any, spread: Any) -> Any:
    """``localizers.hough.noise.frame_scale``: the pose and a scale of every range fitted
    to the residuals ``d`` (N,) by least squares, their derivatives ``jac`` (N, 3) and
    ``lever`` (N,), the points beyond three robust standard deviations left out (``spread``
    is ``(floor, mad_to_sigma)``: the standard deviation is the median absolute
    deviation times ``mad_to_sigma``, at least ``floor``). Returns ``(ok, s, var_s)``; not
    ``ok`` with fewer than 8 points kept or a singular fit."""
    floor, mad_to_sigma = spread
    n = d.shape[0]
    if n == 0:
        return False, 0.0, 0.0
    med = np.sort(d)[n // 2]  # the upper medians
    mad = np.sort(np.abs(d - med))[n // 2]
    sigma = max(mad_to_sigma * mad, floor)
    info = np.zeros((4, 4))
    g = np.zeros(4)
    row = np.empty(4)
    kept = 0
    for i in range(n):
        if not abs(d[i]) <= 3.0 * sigma:
            continue
        row[0] = jac[i, 0]
        row[1] = jac[i, 1]
        row[2] = jac[i, 2]
        row[3] = lever[i]
        for a in range(4):
            g[a] += row[a] * d[i]
            for b in range(4):
                info[a, b] += row[a] * row[b]
        kept += 1
    if kept < 8:
        return False, 0.0, 0.0
    ok, cov = _inv4(info)
    if not ok:
        return False, 0.0, 0.0
    delta = np.zeros(4)
    for a in range(4):
        for b in range(4):
            delta[a] -= cov[a, b] * g[b]
    ss = 0.0
    for i in range(n):
        if not abs(d[i]) <= 3.0 * sigma:
            continue
        e = d[i] + jac[i, 0] * delta[0] + jac[i, 1] * delta[1] + jac[i, 2] * delta[2] + (
            lever[i] * delta[3])
        ss += e * e
    s2 = max(ss / max(kept - 4, 1), floor * floor)
    s = delta[3]
    v = s2 * cov[3, 3]
    if not (math.isfinite(s) and math.isfinite(v)) or v <= 0.0:
        return False, 0.0, 0.0
    return True, s, v


@_jit
def bins_kernel(r: Any, d: Any, edges: Any, params: Any, state: Any) -> Any:
    """``localizers.hough.noise.RangeNoise.observe``'s update of the range bins by one
    fix: its points' ranges ``r`` (N,) and residuals ``d`` (N,), the bins' inner
    ``edges`` (B - 1,) (a point is in the bin of the edges at or below its range).

    ``params`` is ``(min_points, window, floor, cap, mad_to_sigma)``, ``state`` the bins'
    ``(var, mean r^2, count)``. Each bin of at least ``min_points`` points takes its median
    ``|d|`` times ``mad_to_sigma``, bounded by ``[floor, cap]``, squared, into its running
    variance (a plain mean over its first ``window`` fixes, then an exponential forgetting
    of that length) and its points' mean ``r^2`` likewise. Returns ``(updated, var, mean
    r^2, count)``, new arrays; ``updated`` False when no bin had enough points.
    """
    min_points, window, floor, cap, mad_to_sigma = params
    var, rng, count = state
    nb = edges.shape[0] + 1
    n = r.shape[0]
    bin_of = np.empty(n, dtype=np.int64)
    in_bin = np.zeros(nb, dtype=np.int64)
    for i in range(n):
        b = 0
        while b < nb - 1 and edges[b] <= r[i]:
            b += 1
        bin_of[i] = b
        in_bin[b] += 1
    new_var = var.copy()
    new_rng = rng.copy()
    new_count = count.copy()
    updated = False
    for b in range(nb):
        m = in_bin[b]
        if m < min_points:
            continue
        vals = np.empty(m)
        r2 = 0.0
        k = 0
        for i in range(n):
            if bin_of[i] == b:
                vals[k] = abs(d[i])
                r2 += r[i] * r[i]
                k += 1
        vals.sort()
        spread = mad_to_sigma * 0.5 * (vals[(m - 1) // 2] + vals[m // 2])
        v = min(max(spread, floor), cap) ** 2
        w = 1.0 / min(count[b] + 1, window)  # 1 for a bin's first fix: its value
        new_var[b] = var[b] + w * (v - var[b])
        new_rng[b] = rng[b] + w * (r2 / m - rng[b])
        new_count[b] = count[b] + 1
        updated = True
    return updated, new_var, new_rng, new_count
