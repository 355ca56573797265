"""The compiled kernels of the Hough matcher: voting, maxima, line refinement, visibility,
matching and the displacement, and one tracking cycle in one call.

They are the implementation; the typed wrappers of :mod:`localizers.hough.transform`,
:mod:`~localizers.hough.refmap` and :mod:`~localizers.hough.tracking` call them. They are
loops compiled with numba because a scan's matching is a chain of small steps (a few
hundred points, a few lines) whose cost as array operations would be their calls'
overhead, not the arithmetic. The parameters and the conventions (frames, units, the
grid) are those of the wrappers. Numba compiles on first use and caches the machine code
beside this file (``cache=True``), so only the first run on a machine pays the
compilation (a few seconds).

Numba checks only this file when it decides whether its cached code is stale, but the
kernels also compile functions of :mod:`fusion.geometry` into themselves: on import,
:func:`drop_stale_cache` removes this module's cached code when ``fusion/geometry.py``
is not the one it was compiled with.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar, cast

import numba
import numpy as np

from fusion.geometry import normalize_lines

__all__ = [
    "LINES_NOT_FINITE",
    "LINES_OK",
    "LINES_SCRATCH",
    "drop_stale_cache",
    "find_peaks_kernel",
    "jit",
    "lines_kernel",
    "no_lines",
    "refine_kernel",
    "source_stamp",
    "vote_kernel",
    "vote_peaks_kernel",
]

_F = TypeVar("_F", bound=Callable[..., Any])


def jit(f: _F) -> _F:
    """``f`` compiled by numba, cached beside its source, releasing the GIL."""
    return cast(_F, numba.njit(cache=True, nogil=True)(f))


_jit = jit


CONVERGED_THETA = 2e-5
CONVERGED_RHO = 2e-5

# the geometry is fusion.geometry's own function, compiled: lines are normalized in one place
_normalize = jit(normalize_lines)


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
def find_peaks_kernel(votes: Any, prm: Any) -> Any:
    """Local maxima with wrapped suppression (mirrors ``localizers.hough.transform.find_peaks``).

    ``prm`` is ``(min_votes, min_relative, radius_theta, radius_rho, max_peaks)``, the
    arguments of ``find_peaks`` after the accumulator. Returns the theta cells, rho cells
    and votes of the peaks (each (K,) int64), strongest first, ties by the lower flat cell
    index.
    """
    T, R = votes.shape
    floor = max(prm[0], 1)
    cand = np.empty(64, dtype=np.int64)
    n_cand = 0
    for n in range(T):
        for r in range(R):
            if votes[n, r] >= floor:
                if n_cand == cand.shape[0]:
                    grown = np.empty(2 * n_cand, dtype=np.int64)
                    grown[:n_cand] = cand
                    cand = grown
                cand[n_cand] = n * R + r
                n_cand += 1
    return _peaks_of(votes, cand[:n_cand], prm)


@_jit
def vote_peaks_kernel(
    pts: Any,
    cos_d: Any,
    sin_d: Any,
    k_rho: int,
    scratch: Any,
    prm: Any,
) -> Any:
    """:func:`vote_kernel` then :func:`find_peaks_kernel` (``prm`` as there), without a
    fresh accumulator.

    The votes go into ``scratch``, a zeroed integer buffer of at least ``T (2 k_rho + 1)``
    cells whose type holds ``N`` (a cell gets at most one vote per point:
    :func:`localizers.hough._kernel_args.counter_dtype`), which is zeroed again
    before returning; the cells that reach ``min_votes`` are noted as they do, so the
    maxima are looked for among those only, not over the whole grid. The same peaks as
    the two kernels in turn (the candidates are the same cells and the order is a total
    one), in a fraction of the time on a sparse scan.

    The points are the outer loop: a point's ``T`` cells (one per row) are computed in
    one vectorized pass, then incremented; consecutive increments then go to different
    rows, where theta rows as the outer loop would chain the increments of the points of
    one line in one cell. The cell of a vote is computed exactly as in
    :func:`vote_kernel` (the same operations in the same order). The grid is zeroed
    again as one contiguous block (a memset of ``T (2 k_rho + 1)`` small cells costs less
    than finding the touched ones).
    """
    n_theta = cos_d.shape[0]
    n_rho = 2 * k_rho + 1
    m = n_theta * n_rho
    flat = scratch[:m]
    floor = max(prm[0], 1)
    n = pts.shape[0]
    cand = np.empty(max(1, (n_theta * n) // floor), dtype=np.int64)
    n_cand = 0
    off = k_rho + 0.5
    base = np.empty(n_theta, dtype=np.uint64)
    for t in range(n_theta):
        base[t] = t * n_rho
    q = np.empty(n_theta, dtype=np.uint64)  # unsigned: no negative-index wraparound
    for i in range(n):
        x = pts[i, 0]
        y = pts[i, 1]
        for t in range(n_theta):
            q[t] = base[t] + np.uint64(int(x * cos_d[t] + y * sin_d[t] + off))
        for t in range(n_theta):
            j = q[t]
            v = flat[j] + 1
            flat[j] = v
            if v == floor:
                cand[n_cand] = j
                n_cand += 1
    votes = flat.reshape((n_theta, n_rho))
    out = _peaks_of(votes, cand[:n_cand], prm)
    for j in range(m):
        flat[j] = 0
    return out


@_jit
def _sort_by(key: Any, values: Any) -> None:
    """Sort ``key`` (distinct int64) ascending and ``values`` with it, in place: a Shell
    sort, which compiles in a fraction of the time of numba's ``np.argsort``."""
    n = key.shape[0]
    gap = n // 2
    while gap > 0:
        for i in range(gap, n):
            k = key[i]
            v = values[i]
            j = i
            while j >= gap and key[j - gap] > k:
                key[j] = key[j - gap]
                values[j] = values[j - gap]
                j -= gap
            key[j] = k
            values[j] = v
        gap //= 2


@_jit
def _peaks_of(votes: Any, cand: Any, prm: Any) -> Any:
    """The maxima among ``cand``, the flat indices of every cell with at least
    ``max(min_votes, 1)`` votes (in any order): the body of :func:`find_peaks_kernel`
    (``prm`` as there)."""
    min_votes, min_relative, radius_theta, radius_rho, max_peaks = prm
    floor = max(min_votes, 1)
    T, R = votes.shape
    top = 0
    for q in range(cand.shape[0]):
        v = votes[cand[q] // R, cand[q] % R]
        if v > top:
            top = v
    thr = max(floor, math.ceil(min_relative * top))
    cap = 64
    pk = np.empty(cap, dtype=np.int64)
    npk = 0
    for q in range(cand.shape[0]):
        flat = cand[q]
        n = flat // R
        r = flat - n * R
        v = votes[n, r]
        if v < thr:
            continue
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
                for i in range(npk):
                    grown[i] = pk[i]
                pk = grown
                cap *= 2
            pk[npk] = flat
            npk += 1
    pk = pk[:npk]
    total = T * R
    key = np.empty(npk, dtype=np.int64)
    for i in range(npk):
        key[i] = -np.int64(votes[pk[i] // R, pk[i] % R]) * total + pk[i]
    _sort_by(key, pk)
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
    """Total least squares of every row of the 0/1 weights ``w`` (K, N), in place: the
    line ``(theta, rho)``, the inlier count and the scatter's two eigenvalues."""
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
def _unshared_of(w: Any, votes: Any, rows: Any, max_shared: float) -> Any:
    """The rows of ``w`` (K, N) among ``rows`` kept by the greedy side-lobe rule (a row
    is dropped when more than ``max_shared`` of its inliers support a stronger kept row),
    as indices into ``w``.

    The order (most inliers, then most votes, then position in ``rows``: the
    ``np.lexsort((-votes, -count))`` of ``_unshared``) is a total one, taken by an
    insertion sort (a scan has a few lines)."""
    K = rows.shape[0]
    N = w.shape[1]
    count = np.zeros(K, dtype=np.int64)
    for k in range(K):
        for i in range(N):
            if w[rows[k], i]:
                count[k] += 1
    order = np.empty(K, dtype=np.int64)
    for p in range(K):
        q = p
        while q > 0 and (
            count[order[q - 1]] < count[p]
            or (count[order[q - 1]] == count[p] and votes[rows[order[q - 1]]] < votes[rows[p]])
        ):
            order[q] = order[q - 1]
            q -= 1
        order[q] = p
    kept = np.empty(K, dtype=np.int64)
    nk = 0
    for jj in range(K):
        j = rows[order[jj]]
        limit = max_shared * float(count[order[jj]])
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
    along their line.

    A row's inliers are sorted by ``along`` with an insertion sort: they come in scan
    order, which on a line is already (nearly) sorted one way or the other, so they are
    taken in the direction of their ends. Which points form a run depends only on the
    sorted values (equal values are adjacent in any order), so the runs are those of a
    stable sort."""
    K, N = w.shape
    out = np.zeros((K, N), dtype=np.bool_)
    idx = np.empty(N, dtype=np.int64)
    u = np.empty(N, dtype=np.float64)
    for k in range(K):
        m = 0
        for i in range(N):
            if w[k, i]:
                idx[m] = i
                m += 1
        if m == 0:
            continue
        if along[k, idx[m - 1]] < along[k, idx[0]]:
            for p in range(m // 2):  # descending ends: take them in reverse
                t = idx[p]
                idx[p] = idx[m - 1 - p]
                idx[m - 1 - p] = t
        for p in range(m):
            ip = idx[p]
            vp = along[k, ip]
            q = p
            while q > 0 and u[q - 1] > vp:
                u[q] = u[q - 1]
                idx[q] = idx[q - 1]
                q -= 1
            u[q] = vp
            idx[q] = ip
        start = 0
        for q in range(1, m + 1):
            if q == m or u[q] - u[q - 1] > max_gap:
                if q - start >= min_run:
                    for s in range(start, q):
                        out[k, idx[s]] = True
                start = q
    return out


@_jit
def _line_frame_rows(x: Any, y: Any, theta: Any, rho: Any, along: bool) -> Any:
    """Each point's coordinate in each line's frame, shape (K, N): the distance across the
    line ``|cos(theta_k) x_i + sin(theta_k) y_i - rho_k|``, or with ``along`` the position
    along it, ``-sin(theta_k) x_i + cos(theta_k) y_i`` (``rho`` unused)."""
    K = theta.shape[0]
    N = x.shape[0]
    out = np.empty((K, N), dtype=np.float64)
    for k in range(K):
        c = math.cos(theta[k])
        s = math.sin(theta[k])
        if along:
            for i in range(N):
                out[k, i] = -s * x[i] + c * y[i]
        else:
            for i in range(N):
                out[k, i] = abs(c * x[i] + s * y[i] - rho[k])
    return out


@_jit
def _dist_rows(x: Any, y: Any, theta: Any, rho: Any) -> Any:
    """The points' distances to the lines, shape (K, N) (see :func:`_line_frame_rows`)."""
    return _line_frame_rows(x, y, theta, rho, False)


@_jit
def _along_rows(x: Any, y: Any, theta: Any) -> Any:
    """The points' positions along the lines, shape (K, N) (see :func:`_line_frame_rows`)."""
    return _line_frame_rows(x, y, theta, theta, True)


@_jit
def refine_kernel(pts: Any, peaks: Any, grid: Any, iprm: Any, fprm: Any) -> Any:
    """Sub-cell refinement of grid maxima (``localizers.hough.transform.refine_lines``):
    ``peaks`` is ``(theta, rho, votes)`` of the maxima's cell centres, ``grid`` ``(d_theta,
    d_rho)``, ``iprm`` and ``fprm`` the packed line parameters of :func:`lines_kernel`.

    Returns ``(theta, rho, cov, inliers, count, sigma, u_min, u_max, votes)``, the fields
    of :class:`~localizers.hough.transform.Lines`, most inliers first.
    """
    theta0, rho0, votes0 = peaks
    d_theta, d_rho = grid
    iterations, min_inliers, min_run = iprm[4], iprm[5], iprm[6]
    point_sigma, gate_sigmas, min_length, max_shared, max_gap = (
        fprm[1], fprm[2], fprm[3], fprm[4], fprm[5]
    )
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
    keep = _unshared_of(w, votes0, sel, max_shared)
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
    th, rh = _normalize(theta[idx], rho[idx])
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
    final = _unshared_of(w, votes, le, max_shared)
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


LINES_OK = 0
"""``lines_kernel`` status: the lines were found."""
LINES_NOT_FINITE = 1
"""``lines_kernel`` status: a point is not finite (nothing was voted)."""
LINES_SCRATCH = 2
"""``lines_kernel`` status: the scratch buffer is smaller than the grid, or its type cannot
count the points: nothing voted."""


@_jit
def lines_kernel(
    pts: Any,
    cos_d: Any,
    sin_d: Any,
    d_theta: float,
    d_rho: float,
    scratch: Any,
    iprm: Any,
    fprm: Any,
) -> Any:
    """The whole of ``localizers.hough.transform.find_lines`` (compiled) in one call.

    Checks that the points are finite, takes the rho grid's half width as
    ``HoughTransform.k_rho_for`` does, runs :func:`vote_peaks_kernel` into ``scratch``,
    takes the peaks' cell centres as ``Accumulator.theta_of`` / ``rho_of`` do and refines
    them with :func:`refine_kernel`. ``iprm`` is int64 ``(min_votes, radius_theta,
    radius_rho, max_peaks, iterations, min_inliers, min_run)``, ``fprm`` float64
    ``(min_relative, point_sigma, gate_sigmas, min_length, max_shared, max_gap)``.

    Returns ``(status, k_rho, theta, rho, cov, inliers, count, sigma, u_min, u_max,
    votes)``: ``status`` is :data:`LINES_OK`, :data:`LINES_NOT_FINITE` or
    :data:`LINES_SCRATCH` (then ``k_rho`` is the half width the scratch must hold, and the
    scratch's type must count ``N`` votes); the arrays are the
    fields of :class:`~localizers.hough.transform.Lines` (no lines unless ``OK``).
    """
    N = pts.shape[0]
    r2 = -np.inf
    for i in range(N):
        x = pts[i, 0]
        y = pts[i, 1]
        if not (math.isfinite(x) and math.isfinite(y)):
            return no_lines(np.int64(LINES_NOT_FINITE), np.int64(0), N)
        r2 = max(r2, x * x + y * y)
    k = 1 if N == 0 else math.ceil(math.sqrt(r2) / d_rho) + 1
    if cos_d.shape[0] * (2 * k + 1) > scratch.shape[0] or N > np.iinfo(scratch.dtype).max:
        return no_lines(np.int64(LINES_SCRATCH), k, N)
    n, r, v = vote_peaks_kernel(
        pts, cos_d, sin_d, k, scratch, (iprm[0], fprm[0], iprm[1], iprm[2], iprm[3])
    )
    K = n.shape[0]
    if K == 0 or N < 2:
        return no_lines(np.int64(LINES_OK), k, N)
    theta = np.empty(K)
    rho = np.empty(K)
    for q in range(K):
        theta[q] = float(n[q]) * d_theta
        rho[q] = (float(r[q]) - k) * d_rho
    th, rh, cov, w, count, sigma, u_min, u_max, votes = refine_kernel(
        pts, (theta, rho, v), (d_theta, d_rho), iprm, fprm
    )
    return LINES_OK, k, th, rh, cov, w, count, sigma, u_min, u_max, votes


@_jit
def no_lines(status: int | np.int64, k: int | np.int64, n_points: int) -> Any:
    """:func:`lines_kernel`'s result without lines (mirrors ``Lines.empty``)."""
    z = np.zeros(0)
    return (
        status, k, z, z, np.zeros((0, 2, 2)), np.zeros((0, n_points), dtype=np.bool_),
        np.zeros(0, dtype=np.int64), z, z, z, np.zeros(0, dtype=np.int64),
    )


def drop_stale_cache(cache_dir: Path, stem: str, stamp: str) -> bool:
    """Remove the cached machine code of module ``stem`` in ``cache_dir`` unless it was
    compiled with the sources whose digest is ``stamp`` (kept in ``<stem>.source-stamp``
    there). Returns True when files were removed or the stamp was (re)written; a folder
    that cannot be written is left alone (numba then compiles in memory)."""
    marker = cache_dir / f"{stem}.source-stamp"
    try:
        if marker.is_file() and marker.read_text(encoding="ascii") == stamp:
            return False
        for f in cache_dir.glob(f"{stem}.*.nb[ic]"):
            f.unlink(missing_ok=True)
        cache_dir.mkdir(parents=True, exist_ok=True)
        marker.write_text(stamp, encoding="ascii")
    except OSError:
        return False
    return True


def source_stamp(*functions: Callable[..., Any]) -> str:
    """Digest of the files that define ``functions`` (the modules compiled into a
    kernel module besides its own)."""
    h = hashlib.sha256()
    for f in functions:
        h.update(Path(f.__code__.co_filename).read_bytes())
    return h.hexdigest()


def drop_stale(dispatcher: Any, stem: str, stamp: str) -> None:
    """:func:`drop_stale_cache` for the cache folder of ``dispatcher`` (a compiled
    kernel of module ``stem``), when numba keeps one on disk."""
    cache_dir = getattr(getattr(dispatcher, "_cache", None), "_cache_path", None)
    if isinstance(cache_dir, str):
        drop_stale_cache(Path(cache_dir), stem, stamp)


drop_stale(vote_kernel, "_kernels", source_stamp(normalize_lines))
