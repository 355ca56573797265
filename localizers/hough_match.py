"""Map matching in the Hough domain: reference lines, correspondence, displacement, search.

Steps 4 and 5 of Iocchi & Nardi's method (section 3.2). The map's segments become
reference points of the Hough domain; the refined maxima of a scan (:mod:`localizers.hough`)
are matched to them, and the displacement between the two gives the robot's pose.

Geometry
--------
A map line in the ``field`` frame is ``(alpha, d)``: the points ``p`` with
``p . (cos alpha, sin alpha) = d``. Seen from a robot at ``(x, y, phi)`` (``field`` frame,
metres and radians) it is the line ``(alpha - phi, d - x cos alpha - y sin alpha)`` of the
``base`` frame. Both components are linear in the pose, and the distance does not depend on
the heading, so a matched scan line ``(theta', rho')`` gives two linear equations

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

from fusion.geometry import inverse, transform_points, wrap_angle, wrap_angle_array, wrap_half_turn
from fusion.types import FieldMap, FloatArray, Pose
from localizers.hough import Lines, line_difference, normalize_lines

__all__ = [
    "Displacement",
    "Match",
    "ReferenceMap",
    "build_reference",
    "global_candidates",
    "match_tracking",
    "predict_lines",
    "score_pose",
    "simulate_scan",
    "solve_displacement",
    "visible_segments",
]

IntArray = NDArray[np.intp]
BoolArray = NDArray[np.bool_]

UNOBSERVED_VAR = 1e6
"""Variance (m^2) reported on a direction the lines in view do not constrain."""


@dataclass(frozen=True, slots=True, eq=False)
class ReferenceMap:
    """The map in the Hough domain, built once per map.

    Segments on one infinite line (within 1e-6 rad and 1e-6 m) form one reference line.

    Attributes
    ----------
    field_map : FieldMap
    seg_alpha, seg_d : ndarray, shape (S,)
        Each segment's line in the ``field`` frame: normal angle in ``[0, pi)``, signed
        distance from the origin, metres.
    seg_u0, seg_u1 : ndarray, shape (S,)
        The segment's extent along its line direction ``(-sin alpha, cos alpha)``, metres,
        ``u0 < u1``.
    seg_line : ndarray of intp, shape (S,)
        Index of its reference line.
    line_alpha, line_d : ndarray, shape (G,)
        The reference lines (``field`` frame).
    line_of_seg : ndarray, shape (S, G)
        1.0 where segment ``s`` lies on line ``g``.
    wall_a, wall_b : ndarray, shape (W, 2)
        End points of the walls (segments that block sight), metres.
    samples : ndarray, shape (Q, 2)
        Points along every segment for visibility (``sample_step`` apart), metres.
    sample_seg : ndarray of intp, shape (Q,)
        The segment of each sample.
    pair_a, pair_b : ndarray of intp, shape (P,)
        Ordered pairs of non-parallel reference lines, for global hypotheses.
    pair_delta : ndarray, shape (P,)
        ``line_alpha[b] - line_alpha[a]`` modulo pi, in ``[-pi/2, pi/2)``.
    bounds : tuple of float
        ``(xmin, ymin, xmax, ymax)`` of the map, metres.
    """

    field_map: FieldMap
    seg_alpha: FloatArray
    seg_d: FloatArray
    seg_u0: FloatArray
    seg_u1: FloatArray
    seg_line: IntArray
    line_alpha: FloatArray
    line_d: FloatArray
    line_of_seg: FloatArray
    wall_a: FloatArray
    wall_b: FloatArray
    samples: FloatArray
    sample_seg: IntArray
    pair_a: IntArray
    pair_b: IntArray
    pair_delta: FloatArray
    bounds: tuple[float, float, float, float]

    @property
    def n_lines(self) -> int:
        """Number of reference lines ``G``."""
        return len(self.line_alpha)


def build_reference(
    field_map: FieldMap, sample_step: float = 0.25, min_pair_angle: float = math.radians(15)
) -> ReferenceMap:
    """The map's reference lines in the Hough domain (``field`` frame).

    Parameters
    ----------
    field_map : FieldMap
    sample_step : float
        Spacing of the visibility samples along segments, metres.
    min_pair_angle : float
        Smallest angle between two lines of a global hypothesis pair, radians.

    Returns
    -------
    ReferenceMap
    """
    a = field_map.seg_start
    b = field_map.seg_end
    dvec = b - a
    direction = np.arctan2(dvec[:, 1], dvec[:, 0])
    alpha, _ = normalize_lines(direction + 0.5 * math.pi, np.zeros(len(direction)))
    c, s = np.cos(alpha), np.sin(alpha)
    d = a[:, 0] * c + a[:, 1] * s
    ua = -a[:, 0] * s + a[:, 1] * c
    ub = -b[:, 0] * s + b[:, 1] * c
    u0, u1 = np.minimum(ua, ub), np.maximum(ua, ub)
    n_seg = len(alpha)
    seg_line = np.full(n_seg, -1, dtype=np.intp)
    line_alpha: list[float] = []
    line_d: list[float] = []
    for i in range(n_seg):  # once per map, not per cycle
        for g, (la, ld) in enumerate(zip(line_alpha, line_d, strict=True)):
            dth, drh, _ = line_difference(la, ld, alpha[i], d[i])
            if abs(float(dth)) < 1e-6 and abs(float(drh)) < 1e-6:
                seg_line[i] = g
                break
        else:
            seg_line[i] = len(line_alpha)
            line_alpha.append(float(alpha[i]))
            line_d.append(float(d[i]))
    la_arr = np.array(line_alpha, dtype=np.float64)
    ld_arr = np.array(line_d, dtype=np.float64)
    n_line = len(la_arr)
    line_of_seg = np.zeros((n_seg, n_line))
    line_of_seg[np.arange(n_seg), seg_line] = 1.0
    walls = field_map.seg_is_wall
    samples: list[FloatArray] = []
    sample_seg: list[IntArray] = []
    for i in range(n_seg):
        n = max(2, math.ceil(field_map.segments[i].length / sample_step))
        t = (np.arange(n) + 0.5) / n
        samples.append(a[i] + t[:, None] * dvec[i])
        sample_seg.append(np.full(n, i, dtype=np.intp))
    gi, gj = np.meshgrid(np.arange(n_line), np.arange(n_line), indexing="ij")
    delta = wrap_half_turn(la_arr[gj] - la_arr[gi])
    ok = (gi != gj) & (np.abs(delta) >= min_pair_angle)
    return ReferenceMap(
        field_map=field_map,
        seg_alpha=alpha,
        seg_d=d,
        seg_u0=u0,
        seg_u1=u1,
        seg_line=seg_line,
        line_alpha=la_arr,
        line_d=ld_arr,
        line_of_seg=line_of_seg,
        wall_a=a[walls].copy(),
        wall_b=b[walls].copy(),
        samples=np.vstack(samples) if samples else np.zeros((0, 2)),
        sample_seg=np.concatenate(sample_seg) if sample_seg else np.zeros(0, np.intp),
        pair_a=gi[ok].astype(np.intp),
        pair_b=gj[ok].astype(np.intp),
        pair_delta=delta[ok],
        bounds=field_map.bounds(),
    )


def predict_lines(ref: ReferenceMap, pose: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The reference lines as seen from ``pose``, ``base`` frame, not normalized.

    Parameters
    ----------
    ref : ReferenceMap
    pose : ndarray, shape (3,) or (H, 3)
        Robot pose(s) in the ``field`` frame, metres and radians.

    Returns
    -------
    theta, rho : ndarray, shape (G,) or (H, G)
        ``alpha - phi`` (radians, not wrapped) and ``d - x cos alpha - y sin alpha`` metres.
    """
    p = np.asarray(pose, dtype=np.float64)
    x, y, phi = p[..., 0, None], p[..., 1, None], p[..., 2, None]
    theta = ref.line_alpha - phi
    rho = ref.line_d - x * np.cos(ref.line_alpha) - y * np.sin(ref.line_alpha)
    return theta, rho


def visible_segments(ref: ReferenceMap, position: FloatArray, max_range: float) -> BoolArray:
    """Which segments have a sample in sight from ``position``.

    A sample is in sight when it is within ``max_range`` and no wall other than its own
    segment crosses the open segment from ``position`` to it.

    Parameters
    ----------
    ref : ReferenceMap
    position : ndarray, shape (2,)
        The sensor's position in the ``field`` frame, metres.
    max_range : float
        Metres.

    Returns
    -------
    ndarray of bool, shape (S,)
    """
    c = np.asarray(position, dtype=np.float64)[:2]
    q = ref.samples
    n_seg = len(ref.seg_alpha)
    if len(q) == 0:
        return np.zeros(n_seg, dtype=bool)
    rel = q - c
    in_range = (rel[:, 0] ** 2 + rel[:, 1] ** 2) <= max_range**2
    if len(ref.wall_a) == 0:
        seen = in_range
    else:
        # segment c + t rel (t in (0, 1)) against wall a + u e (u in [0, 1])
        e = ref.wall_b - ref.wall_a  # (W, 2)
        ca = ref.wall_a - c  # (W, 2)
        den = rel[:, None, 0] * e[None, :, 1] - rel[:, None, 1] * e[None, :, 0]  # (Q, W)
        t_num = ca[None, :, 0] * e[None, :, 1] - ca[None, :, 1] * e[None, :, 0]
        u_num = ca[None, :, 0] * rel[:, None, 1] - ca[None, :, 1] * rel[:, None, 0]
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            t = t_num / den
            u = u_num / den
        hit = (np.abs(den) > 1e-12) & (t > 1e-6) & (t < 1.0 - 1e-6) & (u >= 0.0) & (u <= 1.0)
        wall_ids = np.flatnonzero(ref.field_map.seg_is_wall)
        own = wall_ids[None, :] == ref.sample_seg[:, None]
        seen = in_range & ~np.any(hit & ~own, axis=1)
    vis = np.zeros(n_seg, dtype=bool)
    vis[ref.sample_seg[seen]] = True
    return vis


@dataclass(frozen=True, slots=True, eq=False)
class Match:
    """Correspondences between scan lines and reference lines.

    Attributes
    ----------
    obs : ndarray of intp, shape (J,)
        Index of the scan line (in the :class:`~localizers.hough.Lines`).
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
    ref: ReferenceMap, lines: Lines, points: FloatArray, pose: FloatArray, margin: float
) -> FloatArray:
    """``[k, g]``: fraction of scan line ``k``'s inliers on the extent of line ``g``.

    ``points`` (N, 2) in the ``base`` frame, ``pose`` (3,) in the ``field`` frame; a point is
    on the extent when its position along ``g`` is within ``margin`` metres of a segment of
    ``g``.
    """
    pf = transform_points(pose, points)  # (N, 2) field frame
    u = pf @ np.stack([-np.sin(ref.seg_alpha), np.cos(ref.seg_alpha)])  # (N, S)
    on_seg = (u >= ref.seg_u0 - margin) & (u <= ref.seg_u1 + margin)
    on_line = (on_seg.astype(np.float64) @ ref.line_of_seg) > 0.0  # (N, G)
    counts = lines.inliers.astype(np.float64) @ on_line.astype(np.float64)  # (K, G)
    return np.asarray(counts / np.maximum(lines.count, 1)[:, None], dtype=np.float64)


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
) -> Match:
    """Each scan line to its nearest reference line, gated by the prior's uncertainty.

    The nearest is in the Mahalanobis sense: the difference ``(theta, rho)`` between the
    scan line and the reference line predicted from ``pose``, over the sum of the scan
    line's covariance and the prior's propagated to the line (``H cov H^T`` with
    ``H = [[0, 0, -1], [-cos alpha, -sin alpha, 0]]``). Only visible reference lines whose
    extent holds at least ``min_on_extent`` of the scan line's inliers are candidates. A
    reference line takes at most one scan line (the one with most inliers).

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

    Returns
    -------
    Match
    """
    k = len(lines)
    line_vis = (visible.astype(np.float64) @ ref.line_of_seg) > 0.0  # (G,)
    if k == 0 or not np.any(line_vis):
        e = np.zeros(0, dtype=np.intp)
        return Match(e, e, np.zeros(0, dtype=bool))
    th_p, rh_p = predict_lines(ref, pose)
    dth, drh, flip = line_difference(
        th_p[None, :], rh_p[None, :], lines.theta[:, None], lines.rho[:, None]
    )  # (K, G): scan minus predicted
    ca, sa = np.cos(ref.line_alpha), np.sin(ref.line_alpha)
    # H P H^T per reference line, (G, 2, 2)
    p = np.asarray(cov, dtype=np.float64)
    s_tt = np.full_like(ca, p[2, 2])
    s_tr = ca * p[0, 2] + sa * p[1, 2]
    s_rr = ca * ca * p[0, 0] + 2 * ca * sa * p[0, 1] + sa * sa * p[1, 1]
    c_tt = lines.cov[:, 0, 0][:, None] + s_tt[None, :]
    c_rr = lines.cov[:, 1, 1][:, None] + s_rr[None, :]
    # the scan line's (theta, rho) cross term changes sign when it is flipped
    c_tr = np.where(flip, -1.0, 1.0) * lines.cov[:, 0, 1][:, None] + s_tr[None, :]
    det = np.maximum(c_tt * c_rr - c_tr**2, 1e-30)
    m2 = (c_rr * dth**2 - 2 * c_tr * dth * drh + c_tt * drh**2) / det
    ext = _on_extent(ref, lines, points, pose, extent_margin)
    allowed = line_vis[None, :] & (ext >= min_on_extent) & (m2 <= gate_chi2)
    m2 = np.where(allowed, m2, np.inf)
    best = np.argmin(m2, axis=1)
    has = np.isfinite(m2[np.arange(k), best])
    obs = np.flatnonzero(has)
    refs = best[obs]
    # one scan line per reference line: lines are sorted by inliers, keep the first
    _, first = np.unique(refs, return_index=True)
    obs, refs = obs[first], refs[first]
    return Match(obs.astype(np.intp), refs.astype(np.intp), flip[obs, refs])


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
) -> Displacement | None:
    """Weighted least squares of the pose from matched lines (the displacement, step 5).

    Linearized at ``prior`` (exact, as the model is linear): the residual of line ``j`` is
    ``r = (theta' - (alpha - phi0), rho' - (d - n . t0))`` and ``r = H dX`` with
    ``H = [[0, 0, -1], [-cos alpha, -sin alpha, 0]]``, weighted by the inverse of the scan
    line's covariance (plus ``map_sigma^2`` on ``rho``). When the normals of the matched
    lines span less than ``min_cross_angle`` (only parallel lines in view), the position is
    solved along their mean normal only and the other direction is left as in ``prior``,
    with variance :data:`UNOBSERVED_VAR`.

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

    Returns
    -------
    Displacement or None
        None when nothing is matched.
    """
    j = len(match)
    if j == 0:
        return None
    x0 = np.asarray(prior, dtype=np.float64)
    a = ref.line_alpha[match.ref]
    dd = ref.line_d[match.ref]
    th = lines.theta[match.obs] + np.where(match.flip, math.pi, 0.0)
    rh = np.where(match.flip, -lines.rho[match.obs], lines.rho[match.obs])
    cv = lines.cov[match.obs].copy()
    cv[:, 0, 1] *= np.where(match.flip, -1.0, 1.0)
    cv[:, 1, 0] = cv[:, 0, 1]
    cv[:, 1, 1] += map_sigma**2
    ca, sa = np.cos(a), np.sin(a)
    r_th = wrap_angle_array(th - (a - x0[2]))
    r_rh = rh - (dd - ca * x0[0] - sa * x0[1])
    Hs = np.zeros((j, 2, 3))
    Hs[:, 0, 2] = -1.0
    Hs[:, 1, 0] = -ca
    Hs[:, 1, 1] = -sa
    info = np.linalg.inv(cv)  # (J, 2, 2)
    r = np.stack([r_th, r_rh], axis=1)
    HtW = np.transpose(Hs, (0, 2, 1)) @ info  # (J, 3, 2)
    J = np.einsum("jab,jbc->ac", HtW, Hs)
    g = np.einsum("jab,jb->a", HtW, r)
    # observability of the position: spread of the normals (each line counts once)
    nrm = np.stack([ca, sa], axis=1)
    scatter = nrm.T @ nrm / j
    evals, evecs = np.linalg.eigh(scatter)
    ratio = float(evals[0] / max(evals[1], 1e-300))
    full = ratio >= math.tan(0.5 * min_cross_angle) ** 2
    if full:
        P = np.linalg.inv(J)
        dx = P @ g
        pose = x0 + dx
        pose[2] = wrap_angle(float(pose[2]))
        H = np.eye(3)
        z = pose.copy()
        R = P
        cov = P
        normal = np.zeros(2)
    else:
        normal = evecs[:, 1]
        B = np.array([[normal[0], 0.0], [normal[1], 0.0], [0.0, 1.0]])
        Ju = B.T @ J @ B
        Pu = np.linalg.inv(Ju)
        du = Pu @ (B.T @ g)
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
    res = r - np.einsum("jab,b->ja", Hs, dx_all)
    chi2 = np.einsum("ja,jab,jb->j", res, info, res)
    rms = float(np.sqrt(np.mean(res[:, 1] ** 2)))
    cov = 0.5 * (cov + cov.T)
    return Displacement(pose, cov, H, z, 0.5 * (R + R.T), bool(full), normal, rms, chi2)


def _point_segment_dist2(pf: FloatArray, ref: ReferenceMap) -> FloatArray:
    """Squared distance (m^2) of each point (N, 2) to its nearest map segment, (N,)."""
    a = ref.field_map.seg_start
    e = ref.field_map.seg_end - a
    ee = np.maximum(np.einsum("sk,sk->s", e, e), 1e-300)
    rel = pf[:, None, :] - a[None, :, :]  # (N, S, 2)
    t = np.clip(np.einsum("nsk,sk->ns", rel, e) / ee, 0.0, 1.0)
    diff = rel - t[:, :, None] * e[None, :, :]
    return np.asarray(np.min(np.einsum("nsk,nsk->ns", diff, diff), axis=1), dtype=np.float64)


def score_pose(ref: ReferenceMap, points: FloatArray, pose: FloatArray, tol: float) -> float:
    """How well a pose explains a scan: the fraction of ``points`` (N, 2, ``base`` frame)
    within ``tol`` metres of a map segment when the robot is at ``pose`` (``field`` frame),
    minus the fraction of points (not near a segment) that lie behind a wall, seen through
    it. In ``[-1, 1]``; 0 for no points."""
    if len(points) == 0 or len(ref.seg_alpha) == 0:
        return 0.0
    pf = transform_points(pose, points)
    d2 = _point_segment_dist2(pf, ref)
    near = d2 <= tol * tol
    # a point seen through a wall (its ray, shortened by tol, crosses one) counts against
    rel = pf - np.asarray(pose[:2], dtype=np.float64)
    dist = np.sqrt(np.einsum("nk,nk->n", rel, rel))
    short = (
        np.asarray(pose[:2])
        + rel * (np.maximum(dist - tol, 0.0) / np.maximum(dist, 1e-12))[:, None]
    )
    behind = ~_unblocked(
        ref, np.asarray(pose[:2], dtype=np.float64), short, np.full(len(pf), -1, dtype=np.intp)
    )
    return float(np.mean(near & ~behind) - np.mean(behind & ~near))


def hypotheses(
    ref: ReferenceMap,
    lines: Lines,
    max_lines: int = 6,
    angle_tol: float = math.radians(3),
    min_pair_angle: float = math.radians(15),
    margin: float = 0.5,
) -> FloatArray:
    """Pose hypotheses from pairs of non-parallel scan lines matched to reference pairs.

    For scan lines ``i, j`` (of the ``max_lines`` with most inliers) and reference lines
    ``a, b`` whose angle difference agrees within ``angle_tol``, and each of the two
    orientations of line ``i``: the heading is ``alpha_a - theta_i`` (plus ``pi``), the
    orientation of ``j`` follows, and the position solves the two distance equations.

    Returns
    -------
    ndarray, shape (H, 3)
        Poses in the ``field`` frame inside the map's bounds (plus ``margin`` metres).
    """
    k = min(len(lines), int(max_lines))
    if k < 2 or len(ref.pair_a) == 0:
        return np.zeros((0, 3))
    ii, jj = np.triu_indices(k, 1)
    d_obs = wrap_half_turn(lines.theta[jj] - lines.theta[ii])
    ok = np.abs(d_obs) >= min_pair_angle
    ii, jj, d_obs = ii[ok], jj[ok], d_obs[ok]
    agree = np.abs(wrap_half_turn(d_obs[:, None] - ref.pair_delta[None, :])) <= angle_tol
    oi, pi = np.nonzero(agree)
    if len(oi) == 0:
        return np.zeros((0, 3))
    i, j = ii[oi], jj[oi]
    ga, gb = ref.pair_a[pi], ref.pair_b[pi]
    out = []
    for flip_i in (False, True):
        phi = ref.line_alpha[ga] - lines.theta[i] + (math.pi if flip_i else 0.0)
        rho_i = -lines.rho[i] if flip_i else lines.rho[i]
        phi_j = ref.line_alpha[gb] - lines.theta[j]
        flip_j = np.abs(wrap_angle_array(phi - phi_j)) > 0.5 * math.pi
        rho_j = np.where(flip_j, -lines.rho[j], lines.rho[j])
        phi_j = phi_j + np.where(flip_j, math.pi, 0.0)
        # heading: the mean of the two lines' headings
        phi = wrap_angle_array(phi + 0.5 * wrap_angle_array(phi_j - phi))
        ca, sa = np.cos(ref.line_alpha[ga]), np.sin(ref.line_alpha[ga])
        cb, sb = np.cos(ref.line_alpha[gb]), np.sin(ref.line_alpha[gb])
        ra = ref.line_d[ga] - rho_i
        rb = ref.line_d[gb] - rho_j
        det = ca * sb - sa * cb
        x = (ra * sb - sa * rb) / det
        y = (ca * rb - ra * cb) / det
        out.append(np.stack([x, y, phi], axis=1))
    hyp = np.vstack(out)
    xmin, ymin, xmax, ymax = ref.bounds
    inside = (
        (hyp[:, 0] >= xmin - margin)
        & (hyp[:, 0] <= xmax + margin)
        & (hyp[:, 1] >= ymin - margin)
        & (hyp[:, 1] <= ymax + margin)
    )
    return np.asarray(hyp[inside], dtype=np.float64)


@dataclass(frozen=True, slots=True, eq=False)
class Candidate:
    """A ranked pose of global matching.

    Attributes
    ----------
    pose : ndarray, shape (3,)
        ``field`` frame, metres and radians.
    score : float
        Fraction of the scan's points within the score tolerance of a map segment.
    displacement : Displacement
        The refined fit behind ``pose``.
    match : Match
    """

    pose: FloatArray
    score: float
    displacement: Displacement
    match: Match


def _distinct(poses: list[FloatArray], p: FloatArray, min_dist: float, min_angle: float) -> bool:
    for q in poses:
        if (
            math.hypot(float(p[0] - q[0]), float(p[1] - q[1])) < min_dist
            and abs(wrap_angle(float(p[2] - q[2]))) < min_angle
        ):
            return False
    return True


def global_candidates(
    ref: ReferenceMap,
    lines: Lines,
    points: FloatArray,
    max_range: float,
    coarse_points: int = 60,
    coarse_tol: float = 0.15,
    score_tol: float = 0.06,
    refine: int = 12,
    max_lines: int = 6,
    angle_tol: float = math.radians(3),
    min_pair_angle: float = math.radians(15),
    min_cross_angle: float = math.radians(15),
    gate_chi2: float = 13.8,
    min_on_extent: float = 0.5,
) -> list[Candidate]:
    """Global matching: ranked pose candidates for a scan, with no prior.

    1. :func:`hypotheses` from pairs of scan lines and reference lines.
    2. Each scored on a subsample of ``coarse_points`` points: the fraction within
       ``coarse_tol`` metres of a map segment.
    3. The ``refine`` best distinct hypotheses are refined by tracking from them
       (:func:`match_tracking` with a tight prior, then :func:`solve_displacement`), and
       scored on every point with ``score_tol``.

    Parameters
    ----------
    ref, lines : as in :func:`match_tracking`
    points : ndarray, shape (N, 2)
        The scan, ``base`` frame, metres.
    max_range : float
        Sensor range for the visibility of the refinement, metres.

    Returns
    -------
    list of Candidate
        Best first, distinct (0.3 m or 10 degrees apart).
    """
    hyp = hypotheses(ref, lines, max_lines, angle_tol, min_pair_angle)
    if len(hyp) == 0 or len(points) == 0:
        return []
    step = max(1, len(points) // max(1, int(coarse_points)))
    sub = points[::step]
    # all hypotheses at once: (H, n, 2) points in the field frame
    c, s = np.cos(hyp[:, 2]), np.sin(hyp[:, 2])
    px = hyp[:, 0, None] + c[:, None] * sub[None, :, 0] - s[:, None] * sub[None, :, 1]
    py = hyp[:, 1, None] + s[:, None] * sub[None, :, 0] + c[:, None] * sub[None, :, 1]
    coarse = _coarse_scores(ref, px, py, coarse_tol)
    order = np.argsort(-coarse, kind="stable")
    picked: list[FloatArray] = []
    for h in order:
        if len(picked) >= refine:
            break
        if _distinct(picked, hyp[h], 0.3, math.radians(10)):
            picked.append(hyp[h])
    tight = np.diag([0.05**2, 0.05**2, math.radians(3) ** 2])
    out: list[Candidate] = []
    for p0 in picked:
        pose = p0
        disp: Displacement | None = None
        match = Match(np.zeros(0, np.intp), np.zeros(0, np.intp), np.zeros(0, bool))
        for _ in range(2):
            vis = visible_segments(ref, pose[:2], max_range)
            match = match_tracking(
                ref, lines, points, pose, tight, vis, gate_chi2, 0.3, min_on_extent
            )
            disp = solve_displacement(ref, lines, match, pose, min_cross_angle)
            if disp is None:
                break
            pose = disp.pose if disp.full else pose
        if disp is None or not disp.full:
            continue
        out.append(Candidate(disp.pose, score_pose(ref, points, disp.pose, score_tol), disp, match))
    out.sort(key=lambda cand: -cand.score)
    distinct: list[Candidate] = []
    for cand in out:
        if _distinct([d.pose for d in distinct], cand.pose, 0.3, math.radians(10)):
            distinct.append(cand)
    return distinct


def _coarse_scores(ref: ReferenceMap, px: FloatArray, py: FloatArray, tol: float) -> FloatArray:
    """Fraction of points (H, n) within ``tol`` of a segment, per hypothesis, (H,).

    A point counts when its distance to a segment's line is within ``tol`` and its
    position along the line within the segment's extent (plus ``tol``).
    """
    ca, sa = np.cos(ref.seg_alpha), np.sin(ref.seg_alpha)
    hits = np.zeros(px.shape, dtype=bool)
    for s in range(len(ca)):  # per segment (a few tens), vectorized over hypotheses/points
        dist = px * ca[s] + py * sa[s] - ref.seg_d[s]
        u = -px * sa[s] + py * ca[s]
        hits |= (np.abs(dist) <= tol) & (u >= ref.seg_u0[s] - tol) & (u <= ref.seg_u1[s] + tol)
    return np.asarray(hits.mean(axis=1), dtype=np.float64)


def pose_to_obj(pose: FloatArray) -> Pose:
    """A :class:`~fusion.types.Pose` from an array ``(x, y, theta)`` (``field`` frame)."""
    return Pose(float(pose[0]), float(pose[1]), float(pose[2]))


def simulate_scan(
    ref: ReferenceMap,
    pose: FloatArray,
    rng: np.random.Generator,
    n_points: int = 360,
    sigma: float = 0.02,
    outliers: float = 0.2,
    occluded: float = 0.3,
    max_range: float = 10.0,
    laser: bool = False,
) -> FloatArray:
    """A synthetic scan of the map, for tests, benchmarks and the docs' figures.

    Parameters
    ----------
    ref : ReferenceMap
    pose : ndarray, shape (3,)
        True robot pose, ``field`` frame, metres and radians.
    rng : numpy Generator
        Seeded by the caller.
    n_points : int
        Points in the scan (beams for a laser).
    sigma : float
        Isotropic Gaussian noise of a point, metres.
    outliers : float
        Fraction of points that are not on the map: uniform within ``max_range`` (vision
        noise), or for a laser a beam stopped at a random fraction of its range (an
        unknown obstacle).
    occluded : float
        Fraction of the segments in sight that are hidden (rounded; at random). A laser
        beam towards a hidden segment returns a point on the occluder, at a random
        fraction of the range.
    max_range : float
        Metres.
    laser : bool
        True: ``n_points`` beams evenly over 360 degrees, each returning the nearest
        ``wall``. False (vision-like): points uniform along the segments in sight (walls
        and lines).

    Returns
    -------
    ndarray, shape (M, 2)
        Points in the ``base`` frame, metres (``M <= n_points``).
    """
    p = np.asarray(pose, dtype=np.float64)
    fm = ref.field_map
    vis = visible_segments(ref, p[:2], max_range)
    if laser:
        vis &= fm.seg_is_wall
    seen = np.flatnonzero(vis)
    n_hide = round(occluded * len(seen))
    hidden = np.zeros(len(vis), dtype=bool)
    if n_hide:
        hidden[rng.choice(seen, size=n_hide, replace=False)] = True
    if laser:
        ang = p[2] + np.arange(n_points) * (2 * math.pi / n_points)
        dvec = np.stack([np.cos(ang), np.sin(ang)], axis=1)  # (B, 2)
        a = fm.seg_start
        e = fm.seg_end - a
        ca = a - p[:2]
        den = dvec[:, None, 0] * e[None, :, 1] - dvec[:, None, 1] * e[None, :, 0]
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            tt = (ca[None, :, 0] * e[None, :, 1] - ca[None, :, 1] * e[None, :, 0]) / den
            uu = (ca[None, :, 0] * dvec[:, None, 1] - ca[None, :, 1] * dvec[:, None, 0]) / den
        hit = (np.abs(den) > 1e-12) & (tt > 0) & (uu >= 0) & (uu <= 1) & fm.seg_is_wall[None, :]
        tt = np.where(hit, tt, np.inf)
        first = np.argmin(tt, axis=1)
        rng_b = tt[np.arange(n_points), first]
        ok = np.isfinite(rng_b) & (rng_b <= max_range)
        occl = ok & hidden[first]
        rng_b = np.where(occl, rng_b * rng.uniform(0.2, 0.9, n_points), rng_b)
        pf = p[:2] + dvec[ok] * rng_b[ok, None]
        pts = transform_points(inverse(p), pf)
    else:
        keep = vis & ~hidden
        lengths = np.array([fm.segments[i].length for i in range(len(vis))]) * keep
        if lengths.sum() <= 0:
            pts = np.zeros((0, 2))
        else:
            # dense candidates on the kept segments, then those actually in sight
            m = 4 * n_points
            seg = rng.choice(len(vis), size=m, p=lengths / lengths.sum())
            u = rng.uniform(0, 1, m)
            pf = fm.seg_start[seg] + u[:, None] * (fm.seg_end[seg] - fm.seg_start[seg])
            rel = pf - p[:2]
            in_range = np.einsum("nk,nk->n", rel, rel) <= max_range**2
            sight = in_range & _unblocked(ref, p[:2], pf, seg)
            pf = pf[sight][:n_points]
            pts = transform_points(inverse(p), pf)
    pts = pts + rng.normal(0.0, sigma, pts.shape)
    n_out = round(outliers * len(pts))
    if n_out and laser:  # an unknown obstacle in front of the wall
        idx = rng.choice(len(pts), size=n_out, replace=False)
        pts[idx] *= rng.uniform(0.1, 0.95, n_out)[:, None]
    elif n_out:
        idx = rng.choice(len(pts), size=n_out, replace=False)
        r = max_range * np.sqrt(rng.uniform(0, 1, n_out))
        a_out = rng.uniform(-math.pi, math.pi, n_out)
        pts[idx] = np.stack([r * np.cos(a_out), r * np.sin(a_out)], axis=1)
    return np.asarray(pts, dtype=np.float64)


def _unblocked(ref: ReferenceMap, c: FloatArray, q: FloatArray, seg: IntArray) -> BoolArray:
    """Points ``q`` (M, 2) on segments ``seg`` seen from ``c`` (2,) past every other wall."""
    if len(ref.wall_a) == 0 or len(q) == 0:
        return np.ones(len(q), dtype=bool)
    rel = q - c
    e = ref.wall_b - ref.wall_a
    ca = ref.wall_a - c
    den = rel[:, None, 0] * e[None, :, 1] - rel[:, None, 1] * e[None, :, 0]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        t = (ca[None, :, 0] * e[None, :, 1] - ca[None, :, 1] * e[None, :, 0]) / den
        u = (ca[None, :, 0] * rel[:, None, 1] - ca[None, :, 1] * rel[:, None, 0]) / den
    hit = (np.abs(den) > 1e-12) & (t > 1e-6) & (t < 1.0 - 1e-6) & (u >= 0.0) & (u <= 1.0)
    wall_ids = np.flatnonzero(ref.field_map.seg_is_wall)
    own = wall_ids[None, :] == seg[:, None]
    return np.asarray(~np.any(hit & ~own, axis=1), dtype=bool)
