"""Compiled kernels of the Hough line detector: voting, local maxima and refinement.

The numpy implementation in :mod:`localizers.hough` is the reference; these kernels are
the same algorithm written as loops and compiled with numba, because a scan's line
detection is a chain of small steps (a few hundred points, a few lines) whose cost in numpy
is the call overhead of some three hundred array operations, not the arithmetic. They are
selected with :class:`~localizers.hough_localizer.HoughConfig`'s ``kernel`` key and
equivalence-tested against the numpy path (``tests/test_hough_kernels.py``): the same
cells, the same peaks, the same inliers and lines to floating-point rounding (sums are
taken in a different order).

Each function documents the numpy function it mirrors; the parameters and the conventions
(frames, units, the grid) are those of :mod:`localizers.hough`. Numba compiles on first
use and caches the machine code beside this file (``cache=True``), so only the first run
on a machine pays the compilation (a few seconds).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba
import numpy as np

__all__ = ["find_peaks_kernel", "refine_kernel", "vote_kernel"]

_F = TypeVar("_F", bound=Callable[..., Any])


def _jit(f: _F) -> _F:
    return cast(_F, numba.njit(cache=True, nogil=True)(f))


CONVERGED_THETA = 2e-5
CONVERGED_RHO = 2e-5


@_jit
def vote_kernel(pts: Any, cos_d: Any, sin_d: Any, k_rho: int) -> Any:
    """Votes of every point for every theta cell (mirrors ``HoughTransform.vote``).

    ``pts`` (N, 2) metres; ``cos_d``, ``sin_d`` (T,) the cosines and sines of the theta
    centres over ``d_rho``; returns int64 votes (T, 2 k_rho + 1).
    """
    n_theta = cos_d.shape[0]
    n_rho = 2 * k_rho + 1
    out = np.zeros((n_theta, n_rho), dtype=np.int64)
    off = k_rho + 0.5
    n = pts.shape[0]
    for t in range(n_theta):
        c = cos_d[t]
        s = sin_d[t]
        row = out[t]
        for i in range(n):
            row[int(pts[i, 0] * c + pts[i, 1] * s + off)] += 1
    return out


@_jit
def find_peaks_kernel(
    votes: Any,
    min_votes: int,
    min_relative: float,
    radius_theta: int,
    radius_rho: int,
    max_peaks: int,
) -> Any:
    """Local maxima with wrapped suppression (mirrors ``localizers.hough.find_peaks``).

    Returns the theta cells, rho cells and votes of the peaks (each (K,) int64), strongest
    first, ties by the lower flat cell index.
    """
    T, R = votes.shape
    top = 0
    for n in range(T):
        for r in range(R):
            if votes[n, r] > top:
                top = votes[n, r]
    thr = max(max(min_votes, 1), math.ceil(min_relative * top))
    cap = 64
    pk = np.empty(cap, dtype=np.int64)
    npk = 0
    for n in range(T):
        for r in range(R):
            v = votes[n, r]
            if v < thr:
                continue
            flat = n * R + r
            ok = True
            for dn in range(-1, 2):
                if not ok:
                    break
                for dr in range(-1, 2):
                    if dn == 0 and dr == 0:
                        continue
                    n1 = n + dn
                    r1 = r + dr
                    if n1 < 0 or n1 >= T:
                        # across theta = 0 / pi the rho axis is mirrored
                        n1 = n1 % T
                        r1 = R - 1 - r1
                    if r1 < 0 or r1 >= R:
                        continue
                    nv = votes[n1, r1]
                    nf = n1 * R + r1
                    if not (v > nv or (v == nv and flat < nf)):
                        ok = False
                        break
            if ok:
                if npk == cap:
                    grown = np.empty(2 * cap, dtype=np.int64)
                    grown[:npk] = pk[:npk]
                    pk = grown
                    cap *= 2
                pk[npk] = flat
                npk += 1
    pk = pk[:npk]
    total = T * R
    key = np.empty(npk, dtype=np.int64)
    for i in range(npk):
        key[i] = -votes[pk[i] // R, pk[i] % R] * total + pk[i]
    pk = pk[np.argsort(key)]
    keep = np.ones(npk, dtype=np.bool_)
    if npk > 1 and (radius_theta > 1 or radius_rho > 1):
        for j in range(1, npk):
            nj = pk[j] // R
            rj = pk[j] - nj * R
            for i in range(j):
                ni = pk[i] // R
                ri = pk[i] - ni * R
                d_n = nj - ni
                d_r = rj - ri
                d_n_alt = d_n - T if d_n > 0 else d_n + T
                d_r_alt = (R - 1 - rj) - ri
                if (abs(d_n) <= radius_theta and abs(d_r) <= radius_rho) or (
                    abs(d_n_alt) <= radius_theta and abs(d_r_alt) <= radius_rho
                ):
                    keep[j] = False
                    break
    pk = pk[keep][: max(0, max_peaks)]
    k = pk.shape[0]
    out_n = np.empty(k, dtype=np.int64)
    out_r = np.empty(k, dtype=np.int64)
    out_v = np.empty(k, dtype=np.int64)
    for i in range(k):
        out_n[i] = pk[i] // R
        out_r[i] = pk[i] - out_n[i] * R
        out_v[i] = votes[out_n[i], out_r[i]]
    return out_n, out_r, out_v


@_jit
def _tls_rows(
    x: Any, y: Any, w: Any, theta: Any, rho: Any, cnt: Any, lam_min: Any, lam_max: Any
) -> None:
    """TLS of every row of the 0/1 weights ``w`` (K, N), in place (mirrors ``_tls``)."""
    K, N = w.shape
    for k in range(K):
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        s3 = 0.0
        s4 = 0.0
        c = 0.0
        for i in range(N):
            if w[k, i]:
                xi = x[i]
                yi = y[i]
                s0 += xi
                s1 += yi
                s2 += xi * xi
                s3 += xi * yi
                s4 += yi * yi
                c += 1.0
        d = max(c, 1.0)
        mx = s0 / d
        my = s1 / d
        sxx = s2 / d - mx * mx
        sxy = s3 / d - mx * my
        syy = s4 / d - my * my
        th = 0.5 * math.atan2(2.0 * sxy, sxx - syy) + 0.5 * math.pi
        half = 0.5 * (sxx + syy)
        disc = math.hypot(0.5 * (sxx - syy), sxy)
        theta[k] = th
        rho[k] = mx * math.cos(th) + my * math.sin(th)
        cnt[k] = c
        lam_min[k] = max(half - disc, 0.0)
        lam_max[k] = max(half + disc, 0.0)


@_jit
def _unshared_rows(w: Any, votes: Any, max_shared: float) -> Any:
    """Rows of ``w`` (K, N) kept by the greedy side-lobe rule (mirrors ``_unshared``)."""
    K, N = w.shape
    count = np.zeros(K, dtype=np.int64)
    for k in range(K):
        for i in range(N):
            if w[k, i]:
                count[k] += 1
    # order: most inliers, then most votes, then index (np.lexsort((-votes, -count)))
    big = np.int64(1) << 40
    key = np.empty(K, dtype=np.int64)
    for k in range(K):
        key[k] = (-count[k] * big - votes[k]) * K + k
    order = np.argsort(key)
    kept = np.empty(K, dtype=np.int64)
    nk = 0
    for jj in range(K):
        j = order[jj]
        limit = max_shared * float(count[j])
        ok = True
        for q in range(nk):
            i = kept[q]
            shared = 0
            for p in range(N):
                if w[i, p] and w[j, p]:
                    shared += 1
            if shared > limit:
                ok = False
                break
        if ok:
            kept[nk] = j
            nk += 1
    return kept[:nk]


@_jit
def _in_runs_rows(along: Any, w: Any, max_gap: float, min_run: int) -> Any:
    """Inliers in runs of at least ``min_run`` points with no gap over ``max_gap`` metres
    along their line (mirrors ``_in_runs``)."""
    K, N = w.shape
    out = np.zeros((K, N), dtype=np.bool_)
    idx = np.empty(N, dtype=np.int64)
    u = np.empty(N, dtype=np.float64)
    for k in range(K):
        m = 0
        for i in range(N):
            if w[k, i]:
                idx[m] = i
                u[m] = along[k, i]
                m += 1
        if m == 0:
            continue
        order = np.argsort(u[:m], kind="mergesort")
        start = 0
        for q in range(1, m + 1):
            if q == m or u[order[q]] - u[order[q - 1]] > max_gap:
                if q - start >= min_run:
                    for s in range(start, q):
                        out[k, idx[order[s]]] = True
                start = q
    return out


@_jit
def _dist_rows(x: Any, y: Any, theta: Any, rho: Any) -> Any:
    """``|cos(theta_k) x_i + sin(theta_k) y_i - rho_k|``, shape (K, N)."""
    K = theta.shape[0]
    N = x.shape[0]
    out = np.empty((K, N), dtype=np.float64)
    for k in range(K):
        c = math.cos(theta[k])
        s = math.sin(theta[k])
        for i in range(N):
            out[k, i] = abs(c * x[i] + s * y[i] - rho[k])
    return out


@_jit
def _along_rows(x: Any, y: Any, theta: Any) -> Any:
    """``-sin(theta_k) x_i + cos(theta_k) y_i``, shape (K, N)."""
    K = theta.shape[0]
    N = x.shape[0]
    out = np.empty((K, N), dtype=np.float64)
    for k in range(K):
        c = math.cos(theta[k])
        s = math.sin(theta[k])
        for i in range(N):
            out[k, i] = -s * x[i] + c * y[i]
    return out


@_jit
def refine_kernel(
    pts: Any,
    theta0: Any,
    rho0: Any,
    votes0: Any,
    d_theta: float,
    d_rho: float,
    point_sigma: float,
    gate_sigmas: float,
    iterations: int,
    min_inliers: int,
    min_length: float,
    max_shared: float,
    max_gap: float,
    min_run: int,
) -> Any:
    """Sub-cell refinement of grid maxima (mirrors ``localizers.hough.refine_lines``).

    Returns ``(theta, rho, cov, inliers, count, sigma, u_min, u_max, votes)``, the fields
    of :class:`~localizers.hough.Lines`, most inliers first.
    """
    N = pts.shape[0]
    x = np.ascontiguousarray(pts[:, 0])
    y = np.ascontiguousarray(pts[:, 1])
    K = theta0.shape[0]
    gate = gate_sigmas * point_sigma
    reach = d_rho + gate
    w = np.zeros((K, N), dtype=np.bool_)
    for k in range(K):
        c = math.cos(theta0[k])
        s = math.sin(theta0[k])
        for i in range(N):
            resid = c * x[i] + s * y[i] - rho0[k]
            along = -s * x[i] + c * y[i]
            w[k, i] = abs(resid) <= reach + abs(along) * d_theta
    min_n = max(2, min_inliers)
    theta = np.empty(K)
    rho = np.empty(K)
    cnt = np.empty(K)
    lam_min = np.empty(K)
    lam_max = np.empty(K)
    for _ in range(2):
        _tls_rows(x, y, w, theta, rho, cnt, lam_min, lam_max)
        w = _dist_rows(x, y, theta, rho) <= gate
    n_in = np.zeros(K, dtype=np.int64)
    for k in range(K):
        for i in range(N):
            if w[k, i]:
                n_in[k] += 1
    sel = np.flatnonzero(n_in >= min_n)
    keep = sel[_unshared_rows(w[sel], votes0[sel], max_shared)]
    K = keep.shape[0]
    w = w[keep]
    votes = votes0[keep]
    theta = theta[keep]
    rho = rho[keep]
    cnt = cnt[keep]
    lam_min = lam_min[keep]
    lam_max = lam_max[keep]
    prev_w = w
    if K > 0:
        for _ in range(max(1, iterations)):
            along = _along_rows(x, y, theta)
            w = _in_runs_rows(along, w, max_gap, min_run)
            prev_theta = theta.copy()
            prev_rho = rho.copy()
            prev_w = w
            _tls_rows(x, y, w, theta, rho, cnt, lam_min, lam_max)
            if (
                np.max(np.abs(theta - prev_theta)) < CONVERGED_THETA
                and np.max(np.abs(rho - prev_rho)) < CONVERGED_RHO
            ):
                break
            dist = _dist_rows(x, y, theta, rho)
            nearest = np.empty(N)
            for i in range(N):
                best = np.inf
                for k in range(K):
                    if dist[k, i] < best:
                        best = dist[k, i]
                nearest[i] = best
            w = np.empty((K, N), dtype=np.bool_)
            for k in range(K):
                for i in range(N):
                    w[k, i] = dist[k, i] <= gate and dist[k, i] <= nearest[i]
            if np.array_equal(w, prev_w):
                break
    w = prev_w
    # the lines with enough inliers and a proper spread, normalized to theta in [0, pi)
    ok = np.empty(K, dtype=np.bool_)
    for k in range(K):
        ok[k] = int(cnt[k]) >= min_n and lam_max[k] > 0.0
    idx = np.flatnonzero(ok)
    K = idx.shape[0]
    th = np.empty(K)
    rh = np.empty(K)
    for q in range(K):
        t = theta[idx[q]]
        r = rho[idx[q]]
        turns = math.floor(t / math.pi)
        t = t - turns * math.pi
        if turns % 2.0 != 0.0:
            r = -r
        if t >= math.pi:
            t -= math.pi
            r = -r
        th[q] = t
        rh[q] = r
    w = w[idx]
    votes = votes[idx]
    cnt = cnt[idx]
    lam_min = lam_min[idx]
    lam_max = lam_max[idx]
    along = _along_rows(x, y, th)
    cov = np.empty((K, 2, 2))
    u_min = np.empty(K)
    u_max = np.empty(K)
    sigma = np.empty(K)
    count = np.empty(K, dtype=np.int64)
    long_enough = np.empty(K, dtype=np.bool_)
    floor2 = (0.25 * point_sigma) ** 2
    for q in range(K):
        safe = max(cnt[q], 1.0)
        su = 0.0
        lo = np.inf
        hi = -np.inf
        for i in range(N):
            if w[q, i]:
                a = along[q, i]
                su += a
                lo = min(lo, a)
                hi = max(hi, a)
        u_c = su / safe
        dof = max(cnt[q] - 2.0, 1.0)
        s2 = max(lam_min[q] * cnt[q] / dof, floor2)
        var_t = s2 / (safe * max(lam_max[q], 1e-12))
        cov[q, 0, 0] = var_t
        cov[q, 0, 1] = u_c * var_t
        cov[q, 1, 0] = u_c * var_t
        cov[q, 1, 1] = s2 / safe + u_c * u_c * var_t
        u_min[q] = lo
        u_max[q] = hi
        sigma[q] = math.sqrt(lam_min[q])
        count[q] = int(cnt[q])
        long_enough[q] = hi - lo >= min_length
    le = np.flatnonzero(long_enough)
    sub = _unshared_rows(w[le], votes[le], max_shared)
    final = le[sub]
    return (
        th[final],
        rh[final],
        cov[final],
        w[final],
        count[final],
        sigma[final],
        u_min[final],
        u_max[final],
        votes[final],
    )
