"""Tracking in the Hough domain: scan lines matched to reference lines, the displacement.

Steps 4 and 5 of Iocchi & Nardi's method (section 3.2): the refined maxima of a scan
(:mod:`localizers.hough.transform`) are matched to the reference lines predicted from the
prior (:mod:`localizers.hough.refmap`), and the displacement between the two gives the
robot's pose. A matched scan line ``(theta', rho')`` gives two linear equations

``theta' = alpha - phi`` and ``rho' = d - x cos alpha - y sin alpha``

(the paper's ``dtheta = a'theta - a theta`` and ``dx = a'rho - a rho`` for a line of
``alpha = 0``, for lines of any direction). All matched lines together are solved by
weighted least squares with each line's ``(theta, rho)`` covariance from the refinement.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fusion.geometry import (
    transform_points,
    wrap_angle,
    wrap_angle_array,
)
from fusion.types import FloatArray
from localizers.hough._kernel_args import check_shape, compiled, kernel_input
from localizers.hough.refmap import ReferenceMap, kernel_arrays, predict_lines
from localizers.hough.transform import Lines, line_difference

IntArray = NDArray[np.intp]
BoolArray = NDArray[np.bool_]

UNOBSERVED_VAR = 1e6
"""Variance (m^2) reported on a direction the lines in view do not constrain."""


@dataclass(frozen=True, slots=True, eq=False)
class Match:
    """Correspondences between scan lines and reference lines.

    Attributes
    ----------
    obs : ndarray of intp, shape (J,)
        Index of the scan line (in the :class:`~localizers.hough.transform.Lines`).
    ref : ndarray of intp, shape (J,)
        Index of the reference line.
    flip : ndarray of bool, shape (J,)
        True where the scan line ``(theta, rho)`` is the reference's ``(theta - pi, -rho)``.
    """

    obs: IntArray
    ref: IntArray
    flip: BoolArray

    def __len__(self) -> int:
        return len(self.obs)


def _on_extent(
    ref: ReferenceMap,
    lines: Lines,
    points: FloatArray,
    pose: FloatArray,
    margin: float,
    segs: IntArray | None = None,
) -> tuple[IntArray, FloatArray]:
    """Fraction of each scan line's inliers on the extent of each reference line.

    ``points`` (N, 2) in the ``base`` frame, ``pose`` (3,) in the ``field`` frame; a point is
    on the extent of a reference line when its position along it is within ``margin``
    metres of one of its segments (only segments ``segs`` count, by default all). Only the
    lines' inliers are transformed.

    Returns
    -------
    glines : ndarray of intp, shape (G',)
        The reference lines of those segments, ascending.
    frac : ndarray, shape (K, G')
        ``frac[k, i]``: fraction of scan line ``k``'s inliers on the extent of ``glines[i]``.
    """
    k = len(lines)
    sel = np.arange(len(ref.seg_alpha)) if segs is None else np.asarray(segs, dtype=np.intp)
    sel = sel[np.argsort(ref.seg_line[sel], kind="stable")]
    glines, starts = np.unique(ref.seg_line[sel], return_index=True)
    used = np.flatnonzero(np.any(lines.inliers, axis=0))
    if len(used) == 0 or len(sel) == 0:
        return glines.astype(np.intp), np.zeros((k, len(glines)))
    pf = transform_points(pose, points[used])  # (M, 2) field frame
    sa = ref.seg_alpha[sel]
    u = pf @ np.stack([-np.sin(sa), np.cos(sa)])  # (M, S')
    on_seg = (u >= ref.seg_u0[sel] - margin) & (u <= ref.seg_u1[sel] + margin)
    on_line = np.logical_or.reduceat(on_seg, starts, axis=1)  # (M, G')
    counts = lines.inliers[:, used].astype(np.float64) @ on_line.astype(np.float64)
    frac = counts / np.maximum(lines.count, 1)[:, None]
    return glines.astype(np.intp), np.asarray(frac, dtype=np.float64)


def _predicted_lines(
    ref: ReferenceMap, visible: BoolArray, pose: FloatArray
) -> tuple[IntArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """The reference lines with a visible segment (ascending indices, (G,)), the cosines
    and sines of their normals, and their ``(theta, rho)`` in the ``base`` frame predicted
    from ``pose`` (``field`` frame, metres and radians)."""
    present = np.zeros(ref.n_lines, dtype=bool)
    present[ref.seg_line[np.flatnonzero(visible)]] = True
    cand = np.flatnonzero(present)
    la = ref.line_alpha[cand]
    theta, rho = predict_lines(ref, pose)
    return cand, np.cos(la), np.sin(la), theta[cand], rho[cand]


def _across_var(ca: FloatArray, sa: FloatArray, pc: FloatArray) -> FloatArray:
    """Variance of a position of covariance ``pc`` (at least 2 x 2, m^2) along the
    normals ``(ca, sa)``, (G,)."""
    return np.asarray(ca * ca * pc[0, 0] + 2 * ca * sa * pc[0, 1] + sa * sa * pc[1, 1])


def match_tracking(
    ref: ReferenceMap,
    lines: Lines,
    points: FloatArray,
    pose: FloatArray,
    cov: FloatArray,
    visible: BoolArray,
    gate_chi2: float = 13.8,
    extent_margin: float = 0.3,
    min_on_extent: float = 0.5,
    map_sigma: float = 0.0,
    map_sigma_ang: float = 0.0,
    max_angle_diff: float = 0.0,
    kernel: str = "numpy",
) -> Match:
    """Each scan line to its nearest reference line, gated by the prior's uncertainty.

    The nearest is in the Mahalanobis sense: the difference ``(theta, rho)`` between the
    scan line and the reference line predicted from ``pose``, over the sum of the scan
    line's covariance, the map line's (:meth:`ReferenceMap.map_cov`) and the prior's
    propagated to the line (``H cov H^T`` with ``H = [[0, 0, -1], [-cos alpha, -sin alpha,
    0]]``). Only visible reference lines whose extent holds at least ``min_on_extent`` of
    the scan line's inliers are candidates. A reference line takes at most one scan line
    (the one with most inliers). With ``max_angle_diff > 0``, a pair whose angles differ by
    more than that (at ``pose``) is not a candidate either, whatever its covariances.

    Parameters
    ----------
    ref : ReferenceMap
    lines : Lines
        Scan lines, ``base`` frame.
    points : ndarray, shape (N, 2)
        The scan's points, ``base`` frame, metres.
    pose : ndarray, shape (3,)
        Prior robot pose, ``field`` frame, metres and radians.
    cov : ndarray, shape (3, 3)
        Its covariance (m^2, rad^2).
    visible : ndarray of bool, shape (S,)
        Segments in sight (:func:`visible_segments`).
    gate_chi2 : float
        Mahalanobis gate (squared, two degrees of freedom).
    extent_margin : float
        Slack of the extent check, metres.
    min_on_extent : float
        Fraction of inliers that must lie on the reference's extent.
    map_sigma : float
        The map's error, metres (see :meth:`ReferenceMap.map_cov`).
    map_sigma_ang : float
        Each line's angular model error, radians (see :meth:`ReferenceMap.map_cov`).
    max_angle_diff : float
        Absolute angle gate, radians (0: off).

    kernel : {"numpy", "compiled"}
        ``"compiled"``: the same matching as compiled loops (:mod:`localizers.hough._kernels`).

    Returns
    -------
    Match
    """
    if compiled(kernel):
        from localizers.hough import _kernels as hk  # numba: loaded on first use only

        c_points = kernel_input(points)
        c_pose = kernel_input(pose)
        c_cov = kernel_input(cov)
        c_vis = np.asarray(visible, dtype=bool)
        check_shape("points", c_points, (lines.inliers.shape[1], 2))
        check_shape("pose", c_pose, (3,))
        check_shape("cov", c_cov, (3, 3))
        check_shape("visible", c_vis, (len(ref.seg_alpha),))
        c_obs, c_refs, c_flip = hk.match_kernel(
            kernel_arrays(ref),
            kernel_lines(lines),
            c_points,
            c_pose,
            c_cov,
            c_vis,
            float(gate_chi2),
            float(extent_margin),
            float(min_on_extent),
            float(map_sigma),
            float(map_sigma_ang),
            float(max_angle_diff),
        )
        return Match(c_obs.astype(np.intp), c_refs.astype(np.intp), c_flip)
    k = len(lines)
    vis_segs = np.flatnonzero(visible)
    p = np.asarray(pose, dtype=np.float64)
    cand, ca, sa, th_p, rh_p = _predicted_lines(ref, visible, p)
    if k == 0 or len(cand) == 0:
        e = np.zeros(0, dtype=np.intp)
        return Match(e, e, np.zeros(0, dtype=bool))
    dth, drh, flip = line_difference(
        th_p[None, :], rh_p[None, :], lines.theta[:, None], lines.rho[:, None]
    )  # (K, G'): scan minus predicted
    # H P H^T plus the map's own error per candidate line, (G',)
    pc = np.asarray(cov, dtype=np.float64)
    m_tt, m_tr, m_rr = ref.map_cov(cand, p, map_sigma, map_sigma_ang)
    s_tt = pc[2, 2] + m_tt
    s_tr = ca * pc[0, 2] + sa * pc[1, 2] + m_tr
    s_rr = _across_var(ca, sa, pc) + m_rr
    c_tt = lines.cov[:, 0, 0][:, None] + s_tt[None, :]
    c_rr = lines.cov[:, 1, 1][:, None] + s_rr[None, :]
    # the scan line's (theta, rho) cross term changes sign when it is flipped
    c_tr = np.where(flip, -1.0, 1.0) * lines.cov[:, 0, 1][:, None] + s_tr[None, :]
    det = np.maximum(c_tt * c_rr - c_tr**2, 1e-30)
    m2 = (c_rr * dth**2 - 2 * c_tr * dth * drh + c_tt * drh**2) / det
    gated = m2 <= gate_chi2
    if max_angle_diff > 0.0:
        gated &= np.abs(dth) <= max_angle_diff
    if not np.any(gated):
        e = np.zeros(0, dtype=np.intp)
        return Match(e, e, np.zeros(0, dtype=bool))
    # the extent check only where the gate passes (on the gated lines' segments)
    cols = np.flatnonzero(np.any(gated, axis=0))
    wanted = np.zeros(ref.n_lines, dtype=bool)
    wanted[cand[cols]] = True
    segs = vis_segs[wanted[ref.seg_line[vis_segs]]]
    glines, frac = _on_extent(ref, lines, points, p, extent_margin, segs)
    ext = np.zeros(gated.shape)
    ext[:, np.searchsorted(cand, glines)] = frac
    allowed = gated & (ext >= min_on_extent)
    m2 = np.where(allowed, m2, np.inf)
    best = np.argmin(m2, axis=1)
    has = np.isfinite(m2[np.arange(k), best])
    obs = np.flatnonzero(has)
    refs = best[obs]
    # one scan line per reference line: lines are sorted by inliers, keep the first
    taken: set[int] = set()
    first: list[int] = []
    for i, g in enumerate(refs.tolist()):  # a few lines
        if g not in taken:
            taken.add(g)
            first.append(i)
    order = sorted(first, key=lambda i: int(refs[i]))
    obs, refs = obs[order], refs[order]
    return Match(obs.astype(np.intp), cand[refs].astype(np.intp), flip[obs, refs])


def vote_heading(
    ref: ReferenceMap,
    lines: Lines,
    pose: FloatArray,
    pos_cov: FloatArray,
    visible: BoolArray,
    half_range: float,
    tol: float,
    n_sigmas: float = 3.0,
    map_sigma: float = 0.0,
    max_peaks: int = 3,
) -> list[tuple[float, float]]:
    """Heading corrections that align most of the scan's lines with map lines in sight,
    from the lines' angles (the paper's heading first, then the position).

    Turning the robot about its position changes the scan lines' angles and not their
    distances, so scan line ``k`` (``base`` frame, ``(theta_k, rho_k)``) can be reference
    line ``g`` (``field`` frame, ``alpha_g``) only when ``rho_k`` is within ``n_sigmas``
    standard deviations of the distance predicted from the prior position (the position's
    covariance across the line, the scan line's and the map's, ``map_sigma``); the pair
    then agrees at the correction ``c = alpha_g - heading - theta_k`` (mod pi, the sign of
    ``rho`` telling which half-turn). A candidate correction (within ``half_range`` of 0,
    on a grid of ``tol / 2``) scores the inliers of every scan line with such a pair
    within ``tol`` of it. The best candidate (of equal scores, the one nearest 0) is
    refined to the inlier-weighted mean of its supporting pairs' corrections; then the
    next best more than ``2 tol`` from those taken, up to ``max_peaks``, while they score
    at least half the first.

    Parameters
    ----------
    ref : ReferenceMap
    lines : Lines
        Scan lines, ``base`` frame.
    pose : ndarray, shape (3,)
        Prior robot pose, ``field`` frame, metres and radians.
    pos_cov : ndarray, shape (2, 2)
        Covariance of its position, m^2.
    visible : ndarray of bool, shape (S,)
        Segments in sight (:func:`visible_segments`).
    half_range : float
        Largest correction tried, radians (at most pi/2: line angles repeat every pi).
    tol : float
        Angle tolerance of an agreement, radians (> 0).
    n_sigmas : float
        Distance gate of a pair, standard deviations.
    map_sigma : float
        The map's error, metres (see :meth:`ReferenceMap.map_cov`).
    max_peaks : int
        Most corrections returned.

    Returns
    -------
    list of (float, float)
        ``(correction, support)``, best first: radians to add to the prior heading, and
        the fraction of the scan lines' inliers that agree there (``(0, 1]``). Empty when
        no pair agrees.
    """
    p = np.asarray(pose, dtype=np.float64)
    g, ca, sa, th_p, rho_g = _predicted_lines(ref, visible, p)  # rho_g heading-free
    w = lines.count.astype(np.float64)
    total = float(np.sum(w))
    if len(lines) == 0 or len(g) == 0 or total <= 0.0 or tol <= 0.0 or max_peaks < 1:
        return []
    pc = np.asarray(pos_cov, dtype=np.float64)
    var_g = _across_var(ca, sa, pc) + ref.map_cov(g, p, map_sigma)[2]
    var = var_g[None, :] + lines.cov[:, 1, 1][:, None]  # (K, G)
    # d: the turn from scan line to predicted line, mod pi; where it flipped the scan
    # line's side, its rho is compared with -rho_g (line_difference). A copy of the pair
    # a half-turn away (d -+ pi) is on the other side.
    d, d_rho, flip = line_difference(
        lines.theta[:, None], lines.rho[:, None], th_p[None, :], rho_g[None, :]
    )  # (K, G)
    d_rho_copy = np.where(flip, rho_g[None, :], -rho_g[None, :]) - lines.rho[:, None]
    ok_d = d_rho**2 <= n_sigmas**2 * var
    ok_c = d_rho_copy**2 <= n_sigmas**2 * var
    half = min(float(half_range), 0.5 * math.pi)
    step = 0.5 * tol
    n = math.ceil(half / step)
    cand = step * np.arange(-n, n + 1)  # (C,)
    d3 = np.concatenate([d - math.pi, d, d + math.pi], axis=1)  # (K, 3G)
    ok3 = np.concatenate([ok_c, ok_d, ok_c], axis=1)
    # candidate bins each pair's interval [d - tol, d + tol] covers, as a difference array
    lo = np.clip(np.ceil((d3 - tol) / step - 1e-9).astype(np.intp) + n, 0, 2 * n + 1)
    hi = np.clip(np.floor((d3 + tol) / step + 1e-9).astype(np.intp) + n + 1, 0, 2 * n + 1)
    k_idx = np.broadcast_to(np.arange(len(lines))[:, None], d3.shape)
    use = ok3 & (hi > lo)
    marks = np.zeros((len(lines), 2 * n + 2))
    np.add.at(marks, (k_idx[use], lo[use]), 1.0)
    np.add.at(marks, (k_idx[use], hi[use]), -1.0)
    covered = np.cumsum(marks, axis=1)[:, : 2 * n + 1] > 0.5  # (K, C)
    score = w @ covered  # (C,)
    peaks: list[tuple[float, float]] = []
    first = float(np.max(score))
    rows = np.arange(len(lines))
    while len(peaks) < max_peaks:
        best = float(np.max(score))
        if best <= 0.0 or best < 0.5 * first:
            break
        top = np.flatnonzero(score >= best - 1e-9)
        c0 = float(cand[top[np.argmin(np.abs(cand[top]))]])
        # refine: each supporting line's nearest agreeing pair, inlier-weighted mean
        off = np.where(ok3, d3 - c0, np.inf)
        nearest = np.argmin(np.abs(off), axis=1)
        o = off[rows, nearest]
        sup = np.abs(o) <= tol
        corr = c0 + float(np.sum(w[sup] * o[sup]) / np.sum(w[sup]))
        peaks.append((corr, float(np.sum(w[sup]) / total)))
        score = np.where(np.abs(cand - c0) <= 2.0 * tol, 0.0, score)
    return peaks


def kernel_lines(lines: Lines) -> tuple[NDArray[np.generic], ...]:
    """A scan's lines as the compiled kernels take them: ``(theta, rho, cov, inliers,
    count)``."""
    return (
        lines.theta,
        lines.rho,
        lines.cov,
        lines.inliers,
        np.asarray(lines.count, dtype=np.int64),
    )


@dataclass(frozen=True, slots=True, eq=False)
class Displacement:
    """The pose the matched lines give, as a full pose or a partial constraint.

    Attributes
    ----------
    pose : ndarray, shape (3,)
        ``field`` frame, metres and radians. When partial: the prior corrected along the
        observed directions only.
    cov : ndarray, shape (3, 3)
        Its covariance; :data:`UNOBSERVED_VAR` along an unobserved direction.
    H : ndarray, shape (k, 3)
        The observed directions (rows): the identity for a full pose; for parallel lines,
        the line normal ``[nx, ny, 0]`` and the heading ``[0, 0, 1]``.
    z, R : ndarray, shapes (k,) and (k, k)
        The measured values ``H @ pose`` and their covariance.
    full : bool
        True when every direction is observed.
    normal : ndarray, shape (2,)
        For a partial result, the observed direction of position (``field`` frame).
    residual_rms : float
        RMS of the matched lines' distance residuals at ``pose``, metres.
    chi2 : ndarray, shape (J,)
        Each matched line's normalized squared residual (two degrees of freedom).
    """

    pose: FloatArray
    cov: FloatArray
    H: FloatArray
    z: FloatArray
    R: FloatArray
    full: bool
    normal: FloatArray
    residual_rms: float
    chi2: FloatArray


def solve_displacement(
    ref: ReferenceMap,
    lines: Lines,
    match: Match,
    prior: FloatArray,
    min_cross_angle: float = math.radians(15),
    map_sigma: float = 0.0,
    range_sigma_rel: float = 0.0,
    map_sigma_ang: float = 0.0,
    kernel: str = "numpy",
) -> Displacement | None:
    """Weighted least squares of the pose from matched lines (the displacement, step 5).

    Linearized at ``prior`` (exact, as the model is linear): the residual of line ``j`` is
    ``r = (theta' - (alpha - phi0), rho' - (d - n . t0))`` and ``r = H dX`` with
    ``H = [[0, 0, -1], [-cos alpha, -sin alpha, 0]]``, weighted by the inverse of the scan
    line's covariance plus the map line's (:meth:`ReferenceMap.map_cov` with
    ``map_sigma``). When the normals of the matched lines span less than
    ``min_cross_angle`` (only parallel lines in view), the position is solved along their
    mean normal only and the other direction is left as in ``prior``, with variance
    :data:`UNOBSERVED_VAR`.

    Errors shared by every line of a scan are not averaged away by more lines: with
    ``range_sigma_rel > 0`` the ranges of a scan are taken to share a scale error of that
    standard deviation (a camera's pitch error lengthens or shortens every range of a
    frame alike), which adds ``range_sigma_rel^2 v v^T`` to the covariance, ``v`` the
    change of the solution per unit scale error of every matched ``rho``.

    Parameters
    ----------
    ref : ReferenceMap
    lines : Lines
        Scan lines, ``base`` frame.
    match : Match
    prior : ndarray, shape (3,)
        Linearization pose, ``field`` frame, metres and radians.
    min_cross_angle : float
        Radians.
    map_sigma : float
        Uncertainty of the map's lines, metres.
    range_sigma_rel : float
        Standard deviation of a scale error common to all ranges of the scan (fraction).
    map_sigma_ang : float
        Angular model error of each matched line, radians (see
        :meth:`ReferenceMap.map_cov`).

    kernel : {"numpy", "compiled"}
        ``"compiled"``: the same solve as compiled loops (:mod:`localizers.hough._kernels`).

    Returns
    -------
    Displacement or None
        None when nothing is matched.
    """
    if compiled(kernel):
        if len(match) == 0:
            return None
        from localizers.hough import _kernels as hk  # numba: loaded on first use only

        check_shape("prior", np.asarray(prior), (3,))
        if int(np.max(match.obs)) >= len(lines) or int(np.max(match.ref)) >= ref.n_lines:
            raise ValueError("the match names a line that is not there")
        c_pose, c_cov, c_H, c_z, c_R, c_full, c_normal, c_rms, c_chi2 = hk.solve_kernel(
            kernel_arrays(ref),
            kernel_lines(lines),
            np.asarray(match.obs, dtype=np.int64),
            np.asarray(match.ref, dtype=np.int64),
            np.asarray(match.flip, dtype=bool),
            np.asarray(prior, dtype=np.float64),
            float(min_cross_angle),
            float(map_sigma),
            float(range_sigma_rel),
            float(map_sigma_ang),
            UNOBSERVED_VAR,
        )
        return Displacement(
            c_pose, c_cov, c_H, c_z, c_R, bool(c_full), c_normal, float(c_rms), c_chi2
        )
    j = len(match)
    if j == 0:
        return None
    x0 = np.asarray(prior, dtype=np.float64)
    a = ref.line_alpha[match.ref]
    dd = ref.line_d[match.ref]
    sign = np.where(match.flip, -1.0, 1.0)
    th = lines.theta[match.obs] + np.where(match.flip, math.pi, 0.0)
    rh = sign * lines.rho[match.obs]
    lc = lines.cov[match.obs]
    m_tt, m_tr, m_rr = ref.map_cov(match.ref, x0, map_sigma, map_sigma_ang)
    c_tt = lc[:, 0, 0] + m_tt
    c_tr = sign * lc[:, 0, 1] + m_tr
    c_rr = lc[:, 1, 1] + m_rr
    det = np.maximum(c_tt * c_rr - c_tr**2, 1e-300)
    # information of each line: inverse of [[c_tt, c_tr], [c_tr, c_rr]]
    i_tt, i_tr, i_rr = c_rr / det, -c_tr / det, c_tt / det
    ca, sa = np.cos(a), np.sin(a)
    r_th = wrap_angle_array(th - (a - x0[2]))
    r_rh = rh - (dd - ca * x0[0] - sa * x0[1])
    # H_j = [[0, 0, -1], [-ca, -sa, 0]]; H^T W H and H^T W r in closed form, every sum
    # over the lines in one reduction (a scan has a few lines: numpy calls dominate)
    w_t = i_tt * r_th + i_tr * r_rh  # (W r)_theta
    w_r = i_tr * r_th + i_rr * r_rh  # (W r)_rho
    # the same for a common scale error of the ranges: d r / d s = (0, rho')
    w_rs = i_rr * rh
    w_ts = i_tr * rh
    cc, cs, ss = ca * ca, ca * sa, sa * sa
    sums = (
        np.stack(
            [
                i_rr * cc,
                i_rr * cs,
                i_rr * ss,
                i_tr * ca,
                i_tr * sa,
                i_tt,
                ca * w_r,
                sa * w_r,
                w_t,
                ca * w_rs,
                sa * w_rs,
                w_ts,
                cc,
                cs,
                ss,
            ]
        )
        .sum(axis=1)
        .tolist()
    )
    j00, j01, j11, j02, j12, j22 = sums[:6]
    J = np.array([[j00, j01, j02], [j01, j11, j12], [j02, j12, j22]])
    g = -np.array(sums[6:9])
    g_s = -np.array(sums[9:12])
    # observability of the position: spread of the normals (each line counts once),
    # the eigenvalues of their 2 x 2 scatter in closed form
    m_cc, m_cs, m_ss = sums[12] / j, sums[13] / j, sums[14] / j
    half_tr = 0.5 * (m_cc + m_ss)
    disc = math.hypot(0.5 * (m_cc - m_ss), m_cs)
    ev_min, ev_max = half_tr - disc, half_tr + disc
    ratio = ev_min / max(ev_max, 1e-300)
    full = ratio >= math.tan(0.5 * min_cross_angle) ** 2
    s2 = float(range_sigma_rel) ** 2
    if full:
        P = np.linalg.inv(J)
        dx = P @ g
        pose = x0 + dx
        pose[2] = wrap_angle(float(pose[2]))
        v = P @ g_s
        cov = P + s2 * np.outer(v, v)
        H = np.eye(3)
        z = pose.copy()
        R = cov
        normal = np.zeros(2)
    else:
        # the eigenvector of the largest eigenvalue of [[m_cc, m_cs], [m_cs, m_ss]]
        ang = 0.5 * math.atan2(2.0 * m_cs, m_cc - m_ss)
        normal = np.array([math.cos(ang), math.sin(ang)])
        B = np.array([[normal[0], 0.0], [normal[1], 0.0], [0.0, 1.0]])
        Ju = B.T @ J @ B
        Pu = np.linalg.inv(Ju)
        du = Pu @ (B.T @ g)
        vu = Pu @ (B.T @ g_s)
        Pu = Pu + s2 * np.outer(vu, vu)
        pose = x0 + B @ du
        pose[2] = wrap_angle(float(pose[2]))
        along = np.array([-normal[1], normal[0], 0.0])
        cov = B @ Pu @ B.T + UNOBSERVED_VAR * np.outer(along, along)
        H = B.T.copy()
        z = H @ pose
        z[1] = pose[2]
        R = Pu
    dx_all = pose - x0
    dx_all[2] = wrap_angle(float(dx_all[2]))
    res_t = r_th + dx_all[2]
    res_r = r_rh + ca * dx_all[0] + sa * dx_all[1]
    chi2 = i_tt * res_t**2 + 2.0 * i_tr * res_t * res_r + i_rr * res_r**2
    rms = float(np.sqrt(np.mean(res_r**2)))
    cov = 0.5 * (cov + cov.T)
    return Displacement(pose, cov, H, z, 0.5 * (R + R.T), bool(full), normal, rms, chi2)
