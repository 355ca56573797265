"""The compiled kernels of Hough tracking: visibility, matching, the displacement, both
passes with their pruning, and one tracking cycle in one call.

They are the implementation behind :mod:`localizers.hough.refmap` and
:mod:`localizers.hough.tracking`; :func:`tracking_kernel` calls the line kernel of
:mod:`localizers.hough._kernels`. Numba checks only this file when it decides whether its
cached code is stale, but these kernels also compile functions of :mod:`fusion.geometry`
and of :mod:`localizers.hough._kernels` into themselves: on import, their cached code is
dropped when either file is not the one it was compiled with.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from fusion.geometry import transform_points, wrap_angle_array, wrap_half_turn
from localizers.hough._kernels import (
    LINES_OK,
    drop_stale,
    jit,
    lines_kernel,
    no_lines,
    source_stamp,
)
from localizers.hough._score_kernels import crosses

__all__ = [
    "match_kernel",
    "solve_kernel",
    "track_kernel",
    "tracking_kernel",
    "visible_kernel",
]

_jit = jit

# the geometry is fusion.geometry's own functions, compiled: angles are wrapped and points
# transformed in one place
_wrap = _jit(wrap_angle_array)
_half_turn = _jit(wrap_half_turn)
_transform = _jit(transform_points)


@_jit
def _wrap1(angle: float) -> float:
    buf = np.empty(1)
    buf[0] = angle
    out: float = _wrap(buf)[0]
    return out


@_jit
def _map_cov(
    g: Any, pose: Any, line_alpha: Any, line_uc: Any, line_span: Any, line_spread: Any,
    map_sigma: float, map_sigma_ang: float,
) -> Any:
    """Mirrors ``ReferenceMap.map_cov``: (var_theta, cov_theta_rho, var_rho) of lines ``g``."""
    J = g.shape[0]
    m_tt = np.empty(J)
    m_tr = np.empty(J)
    m_rr = np.empty(J)
    for q in range(J):
        a = line_alpha[g[q]]
        u_r = -pose[0] * math.sin(a) + pose[1] * math.cos(a)
        lever = line_uc[g[q]] - u_r
        span = max(line_span[g[q]], 0.1)
        v_a = 2.0 * map_sigma**2 / span**2
        v_c = map_sigma**2 + line_spread[g[q]] ** 2
        m_tt[q] = v_a + map_sigma_ang**2
        m_tr[q] = lever * v_a
        m_rr[q] = v_c + lever**2 * v_a
    return m_tt, m_tr, m_rr


@_jit
def _match(ref: Any, lines: Any, points: Any, pose: Any, pc: Any, visible: Any, gate: Any) -> Any:
    """One matching pass (``localizers.hough.tracking.match_tracking``): (obs, ref, flip)
    arrays. ``gate`` is ``(gate_chi2, extent_margin, min_on_extent, map_sigma,
    map_sigma_ang, max_angle_diff)``."""
    gate_chi2, margin, min_on_extent, map_sigma, map_sigma_ang, max_angle_diff = gate
    line_alpha, line_d, line_uc, line_span, line_spread, seg_alpha, seg_u0, seg_u1, seg_line = ref
    theta, rho, lcov, inliers, count = lines
    K = theta.shape[0]
    S = seg_alpha.shape[0]
    G_all = line_alpha.shape[0]
    e_i = np.zeros(0, dtype=np.int64)
    e_b = np.zeros(0, dtype=np.bool_)
    present = np.zeros(G_all, dtype=np.bool_)
    for s in range(S):
        if visible[s]:
            present[seg_line[s]] = True
    cand = np.flatnonzero(present)
    G = cand.shape[0]
    if K == 0 or G == 0:
        return e_i, e_i.copy(), e_b
    # line differences, scan minus predicted (mirrors line_difference)
    raw = np.empty((K, G))
    rh_p = np.empty(G)
    for c in range(G):
        la = line_alpha[cand[c]]
        rh_p[c] = line_d[cand[c]] - pose[0] * math.cos(la) - pose[1] * math.sin(la)
        th_p = la - pose[2]
        for k in range(K):
            raw[k, c] = theta[k] - th_p
    dth = _half_turn(raw)
    m_tt, m_tr, m_rr = _map_cov(
        cand, pose, line_alpha, line_uc, line_span, line_spread, map_sigma, map_sigma_ang
    )
    m2 = np.empty((K, G))
    flip = np.empty((K, G), dtype=np.bool_)
    col_gated = np.zeros(G, dtype=np.bool_)
    n_gated = 0
    for c in range(G):
        la = line_alpha[cand[c]]
        ca = math.cos(la)
        sa = math.sin(la)
        s_tt = pc[2, 2] + m_tt[c]
        s_tr = ca * pc[0, 2] + sa * pc[1, 2] + m_tr[c]
        s_rr = ca * ca * pc[0, 0] + 2 * ca * sa * pc[0, 1] + sa * sa * pc[1, 1] + m_rr[c]
        for k in range(K):
            d_t = dth[k, c]
            turns = np.rint((raw[k, c] - d_t) / math.pi)
            fl = turns % 2.0 != 0.0
            r2 = -rho[k] if fl else rho[k]
            d_r = r2 - rh_p[c]
            c_tt = lcov[k, 0, 0] + s_tt
            c_rr = lcov[k, 1, 1] + s_rr
            c_tr = (-1.0 if fl else 1.0) * lcov[k, 0, 1] + s_tr
            det = max(c_tt * c_rr - c_tr**2, 1e-30)
            v = (c_rr * d_t**2 - 2 * c_tr * d_t * d_r + c_tt * d_r**2) / det
            if max_angle_diff > 0.0 and abs(d_t) > max_angle_diff:
                v = np.inf  # outside the absolute angle gate
            m2[k, c] = v
            flip[k, c] = fl
            if v <= gate_chi2:
                col_gated[c] = True
                n_gated += 1
    if n_gated == 0:
        return e_i, e_i.copy(), e_b
    # the extent check on the gated lines' visible segments
    wanted = np.zeros(G_all, dtype=np.bool_)
    for c in range(G):
        if col_gated[c]:
            wanted[cand[c]] = True
    # sorting and np.unique are replaced by masks over the reference lines (the order of
    # the segments does not matter; numba compiles its sorts for seconds)
    segs_l = [s for s in range(S) if visible[s] and wanted[seg_line[s]]]
    sel = np.array(segs_l, dtype=np.int64) if len(segs_l) > 0 else e_i
    N = points.shape[0]
    used_mask = np.zeros(N, dtype=np.bool_)
    for k in range(K):
        for i in range(N):
            if inliers[k, i]:
                used_mask[i] = True
    used = np.flatnonzero(used_mask)
    ext = np.zeros((K, G))
    if used.shape[0] > 0 and sel.shape[0] > 0:
        pf = _transform(pose, points[used])
        M = used.shape[0]
        # one column per distinct reference line of ``sel`` (ascending)
        has_line = np.zeros(G_all, dtype=np.bool_)
        for q in range(sel.shape[0]):
            has_line[seg_line[sel[q]]] = True
        gl = np.flatnonzero(has_line)
        col_of = np.full(G_all, -1, dtype=np.int64)
        for q in range(gl.shape[0]):
            col_of[gl[q]] = q
        on_line = np.zeros((M, gl.shape[0]), dtype=np.bool_)
        for q in range(sel.shape[0]):
            s = sel[q]
            dx = -math.sin(seg_alpha[s])
            dy = math.cos(seg_alpha[s])
            lo = seg_u0[s] - margin
            hi = seg_u1[s] + margin
            col = col_of[seg_line[s]]
            for m in range(M):
                u = pf[m, 0] * dx + pf[m, 1] * dy
                if u >= lo and u <= hi:
                    on_line[m, col] = True
        for c in range(G):
            col = col_of[cand[c]]
            if col < 0:
                continue
            for k in range(K):
                n_on = 0
                for m in range(M):
                    if inliers[k, used[m]] and on_line[m, col]:
                        n_on += 1
                ext[k, c] = n_on / max(count[k], 1)
    # the nearest allowed reference per scan line; one scan line per reference line
    taken = np.zeros(G, dtype=np.bool_)
    obs_l = []
    ref_l = []
    for k in range(K):
        best = -1
        best_v = np.inf
        for c in range(G):
            if m2[k, c] <= gate_chi2 and ext[k, c] >= min_on_extent and m2[k, c] < best_v:
                best_v = m2[k, c]
                best = c
        if best >= 0 and not taken[best]:
            taken[best] = True
            obs_l.append(k)
            ref_l.append(best)
    if len(obs_l) == 0:
        return e_i, e_i.copy(), e_b
    # by reference (each taken once): a pass over the columns instead of a sort
    scan_of = np.full(G, -1, dtype=np.int64)
    for q in range(len(obs_l)):
        scan_of[ref_l[q]] = obs_l[q]
    refs = np.flatnonzero(taken)
    obs = scan_of[refs]
    fl_out = np.empty(obs.shape[0], dtype=np.bool_)
    for q in range(obs.shape[0]):
        fl_out[q] = flip[obs[q], refs[q]]
    return obs, cand[refs], fl_out


@_jit
def _solve(ref: Any, lines: Any, match: Any, x0: Any, solve_args: Any) -> Any:
    """The displacement of ``j > 0`` matched lines
    (``localizers.hough.tracking.solve_displacement``): ``match`` is ``(obs, ref, flip)``,
    ``solve_args`` ``(min_cross_angle, map_sigma, range_sigma_rel, map_sigma_ang,
    unobserved_var, joint, cap)``.

    Returns ``(pose, cov, H, z, R, full, normal, residual_rms, chi2, scale, s, var_s,
    info_s)``: ``scale`` (3,) the change of the solution for a shared scale error of every
    matched ``rho`` of one standard deviation (the scale's variance after the solve,
    ``var_s``), ``field`` frame; ``cov`` holds ``scale scale^T`` and ``R`` ``(H scale)
    (H scale)^T`` besides the lines' own part (and ``cov`` the unobserved direction's
    variance).

    With ``joint`` the frame's scale ``s`` (every measured ``rho`` is ``(1 + s)`` times the
    true one) is solved with the pose, under a prior of mean 0 and variance
    ``range_sigma_rel^2``: the pose is the pose-only solution less ``v s`` (``v`` the change
    of the solution per unit scale), ``info_s`` the scale's information from the lines
    (the Schur complement of the pose in the joint information) bounded by ``cap /
    range_sigma_rel^2``, ``var_s = 1 / (1 / range_sigma_rel^2 + info_s)`` and the pose's
    covariance the marginal of the joint solve, the lines' own part plus ``var_s v v^T``.
    Where the lines cannot tell the scale from the position (``info_s`` about 0: a corner
    of two walls) this is the pose-only solution with ``range_sigma_rel^2 v v^T``. Without
    ``joint``: ``s`` and ``info_s`` are 0 and ``var_s`` is ``range_sigma_rel^2``.
    """
    obs, refs, flip = match
    min_cross_angle, map_sigma, range_sigma_rel, map_sigma_ang, unobserved_var, joint, cap = (
        solve_args)
    line_alpha, line_d, line_uc, line_span, line_spread = ref[:5]
    theta, rho, lcov = lines[:3]
    j = obs.shape[0]
    m_tt, m_tr, m_rr = _map_cov(
        refs, x0, line_alpha, line_uc, line_span, line_spread, map_sigma, map_sigma_ang
    )
    i_tt = np.empty(j)
    i_tr = np.empty(j)
    i_rr = np.empty(j)
    r_th_raw = np.empty(j)
    r_rh = np.empty(j)
    ca = np.empty(j)
    sa = np.empty(j)
    sums = np.zeros(17)
    for q in range(j):
        a = line_alpha[refs[q]]
        sign = -1.0 if flip[q] else 1.0
        th = theta[obs[q]] + (math.pi if flip[q] else 0.0)
        rh = sign * rho[obs[q]]
        c_tt = lcov[obs[q], 0, 0] + m_tt[q]
        c_tr = sign * lcov[obs[q], 0, 1] + m_tr[q]
        c_rr = lcov[obs[q], 1, 1] + m_rr[q]
        det = max(c_tt * c_rr - c_tr**2, 1e-300)
        i_tt[q] = c_rr / det
        i_tr[q] = -c_tr / det
        i_rr[q] = c_tt / det
        ca[q] = math.cos(a)
        sa[q] = math.sin(a)
        r_th_raw[q] = th - (a - x0[2])
        r_rh[q] = rh - (line_d[refs[q]] - ca[q] * x0[0] - sa[q] * x0[1])
    r_th = _wrap(r_th_raw)
    for q in range(j):
        rh = (-1.0 if flip[q] else 1.0) * rho[obs[q]]
        w_t = i_tt[q] * r_th[q] + i_tr[q] * r_rh[q]
        w_r = i_tr[q] * r_th[q] + i_rr[q] * r_rh[q]
        w_rs = i_rr[q] * rh
        w_ts = i_tr[q] * rh
        cc = ca[q] * ca[q]
        cs = ca[q] * sa[q]
        ss = sa[q] * sa[q]
        sums[0] += i_rr[q] * cc
        sums[1] += i_rr[q] * cs
        sums[2] += i_rr[q] * ss
        sums[3] += i_tr[q] * ca[q]
        sums[4] += i_tr[q] * sa[q]
        sums[5] += i_tt[q]
        sums[6] += ca[q] * w_r
        sums[7] += sa[q] * w_r
        sums[8] += w_t
        sums[9] += ca[q] * w_rs
        sums[10] += sa[q] * w_rs
        sums[11] += w_ts
        sums[12] += cc
        sums[13] += cs
        sums[14] += ss
        sums[15] += i_rr[q] * rh * rh  # the scale's own information
        sums[16] += rh * w_r  # and its gradient
    J = np.array(
        [
            [sums[0], sums[1], sums[3]],
            [sums[1], sums[2], sums[4]],
            [sums[3], sums[4], sums[5]],
        ]
    )
    g = -sums[6:9]
    g_s = -sums[9:12]
    m_cc = sums[12] / j
    m_cs = sums[13] / j
    m_ss = sums[14] / j
    half_tr = 0.5 * (m_cc + m_ss)
    disc = math.hypot(0.5 * (m_cc - m_ss), m_cs)
    ratio = (half_tr - disc) / max(half_tr + disc, 1e-300)
    full = ratio >= math.tan(0.5 * min_cross_angle) ** 2
    s2 = range_sigma_rel**2
    scale = np.zeros(3)
    s_hat = 0.0
    var_s = s2
    info_s = 0.0
    sd_s = range_sigma_rel
    # 3 x 3 and 2 x 2 algebra written out: numba's np.linalg.inv and the BLAS calls of
    # ``@`` on such small matrices cost more than the whole fit
    if full:
        P = _inv3(J)
        pose = np.empty(3)
        v = np.empty(3)
        for a in range(3):
            pose[a] = P[a, 0] * g[0] + P[a, 1] * g[1] + P[a, 2] * g[2]
            v[a] = P[a, 0] * g_s[0] + P[a, 1] * g_s[1] + P[a, 2] * g_s[2]
        if joint and s2 > 0.0:
            # the pose eliminated from the joint normal equations (Schur complement)
            info_s = max(sums[15] - (g_s[0] * v[0] + g_s[1] * v[1] + g_s[2] * v[2]), 0.0)
            s_hat = (sums[16] - (g_s[0] * pose[0] + g_s[1] * pose[1] + g_s[2] * pose[2])) / (
                1.0 / s2 + info_s)
            info_s = min(info_s, cap / s2)
            var_s = 1.0 / (1.0 / s2 + info_s)
            sd_s = math.sqrt(var_s)
        for a in range(3):
            pose[a] = x0[a] + pose[a] - v[a] * s_hat
        pose[2] = _wrap1(pose[2])
        cov = np.empty((3, 3))
        for a in range(3):
            scale[a] = sd_s * v[a]
            for b in range(3):
                cov[a, b] = P[a, b] + var_s * (v[a] * v[b])
        H = np.eye(3)
        z = pose.copy()
        R = cov.copy()
        normal = np.zeros(2)
    else:
        ang = 0.5 * math.atan2(2.0 * m_cs, m_cc - m_ss)
        nx = math.cos(ang)
        ny = math.sin(ang)
        normal = np.empty(2)
        normal[0] = nx
        normal[1] = ny
        # B = [[nx, 0], [ny, 0], [0, 1]]: the observed directions (columns)
        bt_g0 = nx * g[0] + ny * g[1]
        bt_gs0 = nx * g_s[0] + ny * g_s[1]
        M = np.empty((2, 2))
        M[0, 0] = nx * (J[0, 0] * nx + J[0, 1] * ny) + ny * (J[1, 0] * nx + J[1, 1] * ny)
        M[0, 1] = nx * J[0, 2] + ny * J[1, 2]
        M[1, 0] = J[2, 0] * nx + J[2, 1] * ny
        M[1, 1] = J[2, 2]
        Pu = _inv2(M)
        du0 = Pu[0, 0] * bt_g0 + Pu[0, 1] * g[2]
        du1 = Pu[1, 0] * bt_g0 + Pu[1, 1] * g[2]
        vu0 = Pu[0, 0] * bt_gs0 + Pu[0, 1] * g_s[2]
        vu1 = Pu[1, 0] * bt_gs0 + Pu[1, 1] * g_s[2]
        if joint and s2 > 0.0:
            # as the full pose's, in the observed directions (parallel lines at different
            # distances separate the scale from the position along their normal)
            info_s = max(sums[15] - (bt_gs0 * vu0 + g_s[2] * vu1), 0.0)
            s_hat = (sums[16] - (bt_gs0 * du0 + g_s[2] * du1)) / (1.0 / s2 + info_s)
            info_s = min(info_s, cap / s2)
            var_s = 1.0 / (1.0 / s2 + info_s)
            sd_s = math.sqrt(var_s)
            du0 -= vu0 * s_hat
            du1 -= vu1 * s_hat
        Pu[0, 0] += var_s * (vu0 * vu0)
        Pu[0, 1] += var_s * (vu0 * vu1)
        Pu[1, 0] += var_s * (vu1 * vu0)
        Pu[1, 1] += var_s * (vu1 * vu1)
        pose = np.empty(3)
        pose[0] = x0[0] + nx * du0
        pose[1] = x0[1] + ny * du0
        pose[2] = _wrap1(x0[2] + du1)
        scale[0] = sd_s * nx * vu0  # B vu: the same change, field frame
        scale[1] = sd_s * ny * vu0
        scale[2] = sd_s * vu1
        b0 = (nx, ny, 0.0)  # B's columns
        b1 = (0.0, 0.0, 1.0)
        al = (-ny, nx, 0.0)  # the unobserved direction
        cov = np.empty((3, 3))
        for a in range(3):
            for b in range(3):
                bpb = b0[a] * (Pu[0, 0] * b0[b] + Pu[0, 1] * b1[b]) + b1[a] * (
                    Pu[1, 0] * b0[b] + Pu[1, 1] * b1[b]
                )
                cov[a, b] = bpb + unobserved_var * (al[a] * al[b])
        H = np.zeros((2, 3))
        H[0, 0] = nx
        H[0, 1] = ny
        H[1, 2] = 1.0
        z = np.empty(2)
        z[0] = nx * pose[0] + ny * pose[1]
        z[1] = pose[2]
        R = Pu
    dx = pose - x0
    dx[2] = _wrap1(dx[2])
    chi2 = np.empty(j)
    ssq = 0.0
    for q in range(j):
        res_t = r_th[q] + dx[2]
        # the scale's part of the residual: the matched rho less its estimated scale error
        res_r = r_rh[q] + ca[q] * dx[0] + sa[q] * dx[1] - s_hat * (
            (-1.0 if flip[q] else 1.0) * rho[obs[q]])
        chi2[q] = i_tt[q] * res_t**2 + 2.0 * i_tr[q] * res_t * res_r + i_rr[q] * res_r**2
        ssq += res_r**2
    rms = math.sqrt(ssq / j)
    return (pose, 0.5 * (cov + cov.T), H, z, 0.5 * (R + R.T), full, normal, rms, chi2, scale,
            s_hat, var_s, info_s)


@_jit
def _inv3(J: Any) -> Any:
    """The inverse of the 3 x 3 matrix ``J`` by cofactors (``LinAlgError`` if singular)."""
    c00 = J[1, 1] * J[2, 2] - J[1, 2] * J[2, 1]
    c01 = J[1, 2] * J[2, 0] - J[1, 0] * J[2, 2]
    c02 = J[1, 0] * J[2, 1] - J[1, 1] * J[2, 0]
    det = J[0, 0] * c00 + J[0, 1] * c01 + J[0, 2] * c02
    if det == 0.0 or not math.isfinite(det):
        raise np.linalg.LinAlgError("Matrix is singular to machine precision.")
    P = np.empty((3, 3))
    P[0, 0] = c00 / det
    P[1, 0] = c01 / det
    P[2, 0] = c02 / det
    P[0, 1] = (J[0, 2] * J[2, 1] - J[0, 1] * J[2, 2]) / det
    P[1, 1] = (J[0, 0] * J[2, 2] - J[0, 2] * J[2, 0]) / det
    P[2, 1] = (J[0, 1] * J[2, 0] - J[0, 0] * J[2, 1]) / det
    P[0, 2] = (J[0, 1] * J[1, 2] - J[0, 2] * J[1, 1]) / det
    P[1, 2] = (J[0, 2] * J[1, 0] - J[0, 0] * J[1, 2]) / det
    P[2, 2] = (J[0, 0] * J[1, 1] - J[0, 1] * J[1, 0]) / det
    return P


@_jit
def _inv2(M: Any) -> Any:
    """The inverse of the 2 x 2 matrix ``M`` (``LinAlgError`` if singular)."""
    det = M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]
    if det == 0.0 or not math.isfinite(det):
        raise np.linalg.LinAlgError("Matrix is singular to machine precision.")
    P = np.empty((2, 2))
    P[0, 0] = M[1, 1] / det
    P[0, 1] = -M[0, 1] / det
    P[1, 0] = -M[1, 0] / det
    P[1, 1] = M[0, 0] / det
    return P


@_jit
def _prune(ref: Any, lines: Any, match: Any, x0: Any, gate_chi2: float, solve_args: Any) -> Any:
    """Drop the worst matched line while its normalized residual exceeds the gate (never
    the last one): ``(obs, ref, flip, found, displacement)``."""
    obs, refs, flip = match
    if obs.shape[0] == 0:
        return obs, refs, flip, False, _solve_empty()
    # one call site of _solve (each call site is inlined and compiled again)
    while True:
        d = _solve(ref, lines, (obs, refs, flip), x0, solve_args)
        if obs.shape[0] <= 1 or np.max(d[8]) <= gate_chi2:
            break
        worst = np.argmax(d[8])
        keep = np.array([q for q in range(obs.shape[0]) if q != worst], dtype=np.int64)
        obs = obs[keep]
        refs = refs[keep]
        flip = flip[keep]
    if obs.shape[0] == 1 and d[8][0] > gate_chi2:
        return obs[:0], refs[:0], flip[:0], False, d
    return obs, refs, flip, True, d


@_jit
def _solve_empty() -> Any:
    z3 = np.zeros(3)
    return (z3, np.zeros((3, 3)), np.zeros((3, 3)), z3.copy(), np.zeros((3, 3)), False,
            np.zeros(2), 0.0, np.zeros(0), z3.copy(), 0.0, 0.0, 0.0)


@_jit
def track_kernel(ref: Any, lines: Any, points: Any, prior: Any, visible: Any, gates: Any,
                 solve_args: Any) -> Any:
    """Both matching passes of tracking with their pruning: at the prior with the coarse
    gate, then at its result with the fine one.

    ``ref`` is the tuple ``(line_alpha, line_d, line_uc, line_span, line_spread,
    seg_alpha, seg_u0, seg_u1, seg_line)``, ``lines`` ``(theta, rho, cov, inliers,
    count)``, ``prior`` ``(x0, p0, floor)`` (the pose, its covariance and the gate's floor
    added to it), ``gates`` the two passes' :func:`_match` gates, ``solve_args`` as
    :func:`_solve`'s. Returns ``(obs, ref, flip, found, displacement, n_on)``, ``n_on`` the
    number of points on the matched lines (inliers of any of them).
    """
    x0, p0, floor = prior
    # the two passes in a loop: LLVM inlines every call site, and each one more would
    # add the callee's compilation again
    pose = x0.copy()
    gate_cov = p0.copy()
    for g in range(2):
        gate = gates[0] if g == 0 else gates[1]
        obs, refs, flip = _match(ref, lines, points, pose, gate_cov + floor, visible, gate)
        obs, refs, flip, found, d = _prune(ref, lines, (obs, refs, flip), x0, gate[0],
                                           solve_args)
        if not found:
            break
        pose = d[0].copy()
        gate_cov = d[1].copy() if d[5] else p0.copy()
    return obs, refs, flip, found, d, _points_on(lines[3], obs)


@_jit
def _points_on(inliers: Any, obs: Any) -> int:
    """The number of points on the lines ``obs``: ``np.count_nonzero(inliers[obs].any(0))``."""
    n_on = 0
    for n in range(inliers.shape[1]):
        for j in range(obs.shape[0]):
            if inliers[obs[j], n]:
                n_on += 1
                break
    return n_on


match_kernel = _match
"""``_match`` under its public name: one matching pass (``HoughLocalizer`` global mode)."""
solve_kernel = _solve
"""``_solve`` under its public name: the displacement of matched lines."""


@_jit
def visible_kernel(
    samples: Any,
    sample_seg: Any,
    wall_a: Any,
    wall_b: Any,
    wall_seg: Any,
    n_seg: int,
    position: Any,
    max_range: float,
) -> Any:
    """Mirrors ``localizers.hough.refmap.visible_segments``: (S,) bool."""
    vis = np.zeros(n_seg, dtype=np.bool_)
    cx = position[0]
    cy = position[1]
    r2 = max_range**2
    W = wall_a.shape[0]
    # the walls that come within max_range of the position
    w_in = np.empty(W, dtype=np.int64)
    n_in = 0
    for w in range(W):
        ax = wall_a[w, 0] - cx
        ay = wall_a[w, 1] - cy
        ex = wall_b[w, 0] - wall_a[w, 0]
        ey = wall_b[w, 1] - wall_a[w, 1]
        ee = max(ex * ex + ey * ey, 1e-300)
        tc = min(max(-(ax * ex + ay * ey) / ee, 0.0), 1.0)
        fx = ax + tc * ex
        fy = ay + tc * ey
        if fx * fx + fy * fy <= r2:
            w_in[n_in] = w
            n_in += 1
    for q in range(samples.shape[0]):
        rx = samples[q, 0] - cx
        ry = samples[q, 1] - cy
        if rx * rx + ry * ry > r2:
            continue
        s = sample_seg[q]
        if vis[s]:
            continue
        seen = True
        for m in range(n_in):
            w = w_in[m]
            if wall_seg[w] == s:
                continue
            if crosses(cx, cy, rx, ry, wall_a[w, 0], wall_a[w, 1],
                       wall_b[w, 0] - wall_a[w, 0], wall_b[w, 1] - wall_a[w, 1]):
                seen = False
                break
        if seen:
            vis[s] = True
    return vis


@_jit
def tracking_kernel(
    pts: Any, hough: Any, scratch: Any, line_args: Any, vis_args: Any, ref: Any, prior: Any,
    gates: Any, solve_args: Any,
) -> Any:
    """One tracking cycle in one call: the points within range (``x^2 + y^2 <=
    max_range^2``, which no non-finite point is), their lines (:func:`lines_kernel`), the
    lines' wall model, the segments in sight (:func:`visible_kernel`) and both matching
    passes (:func:`track_kernel`), without boxing the lines to Python in between.

    ``hough`` is ``(cos_d, sin_d, d_theta, d_rho)`` (:func:`lines_kernel`'s grid),
    ``line_args`` ``(iprm, fprm, line_var)`` (``line_var = 2 line_sigma_m^2``, 0: off: a
    line's ends off by ``line_sigma_m`` each, its angle variance grown by ``line_var /
    length^2`` about the middle of its inliers' extent), ``vis_args`` ``(samples,
    sample_seg, wall_a, wall_b, wall_seg, n_seg, max_range)``; ``ref``, ``prior``,
    ``gates``, ``solve_args`` as :func:`track_kernel`'s.

    Returns ``(n_points, status, k_rho, lines, visible, passes)``: ``n_points`` the points
    within range (below two, nothing else is computed), ``status`` and ``k_rho`` as
    :func:`lines_kernel`'s (nothing else is meaningful unless ``LINES_OK``), ``lines`` the
    nine fields of ``Lines`` (with the wall model), ``visible`` the segments in sight (empty
    without lines) and ``passes`` :func:`track_kernel`'s result.
    """
    # the points in range are copied even when all are: one array type for the callees,
    # each compiled once
    N = pts.shape[0]
    max_range = vis_args[6]
    r2 = max_range * max_range
    n_in = 0
    for i in range(N):
        if pts[i, 0] * pts[i, 0] + pts[i, 1] * pts[i, 1] <= r2:
            n_in += 1
    near = np.empty((n_in, 2))
    j = 0
    for i in range(N):
        if pts[i, 0] * pts[i, 0] + pts[i, 1] * pts[i, 1] <= r2:
            near[j, 0] = pts[i, 0]
            near[j, 1] = pts[i, 1]
            j += 1
    if n_in < 2:
        return _no_track(n_in, np.int64(LINES_OK), np.int64(0))
    cos_d, sin_d, d_theta, d_rho = hough
    iprm, fprm, line_var = line_args
    out = lines_kernel(near, cos_d, sin_d, d_theta, d_rho, scratch, iprm, fprm)
    status = out[0]
    k = out[1]
    K = out[2].shape[0]
    if status != LINES_OK or K == 0:
        return _no_track(n_in, status, k)
    cov = out[4]
    if line_var > 0.0:
        u_min = out[8]
        u_max = out[9]
        for q in range(K):
            v = line_var / max(u_max[q] - u_min[q], 0.1) ** 2
            um = 0.5 * (u_min[q] + u_max[q])
            cov[q, 0, 0] += v
            cov[q, 0, 1] += um * v
            cov[q, 1, 0] += um * v
            cov[q, 1, 1] += um**2 * v
    samples, sample_seg, wall_a, wall_b, wall_seg, n_seg, _ = vis_args
    x0 = prior[0]
    vis = visible_kernel(samples, sample_seg, wall_a, wall_b, wall_seg, n_seg, x0[:2], max_range)
    lines = (out[2], out[3], cov, out[5], out[6])
    passes = track_kernel(ref, lines, near, prior, vis, gates, solve_args)
    found_lines = (out[2], out[3], cov, out[5], out[6], out[7], out[8], out[9], out[10])
    return n_in, status, k, found_lines, vis, passes


@_jit
def _no_track(n_points: int, status: int | np.int64, k: int | np.int64) -> Any:
    """:func:`tracking_kernel`'s result without lines."""
    e_i = np.zeros(0, dtype=np.int64)
    passes = (e_i, e_i.copy(), np.zeros(0, dtype=np.bool_), False, _solve_empty(), 0)
    return (n_points, status, k, no_lines(status, k, n_points)[2:],
            np.zeros(0, dtype=np.bool_), passes)


drop_stale(visible_kernel, "_track_kernels", source_stamp(transform_points, drop_stale, crosses))
