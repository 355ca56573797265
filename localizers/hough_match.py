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

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fusion.geometry import (
    inverse,
    normalize_lines,
    transform_points,
    transform_points_by,
    wrap_angle,
    wrap_angle_array,
    wrap_half_turn,
)
from fusion.types import FieldMap, FloatArray, Pose
from localizers.hough import KERNELS, Lines, line_difference
from localizers.kernel_args import kernel_input

__all__ = [
    "Displacement",
    "Match",
    "NearGrid",
    "ReferenceMap",
    "build_reference",
    "distinct_pose",
    "global_candidates",
    "kernel_arrays",
    "kernel_lines",
    "match_tracking",
    "near_grid",
    "predict_lines",
    "score_pose",
    "score_poses",
    "search_along",
    "simulate_scan",
    "solve_displacement",
    "sweep_hypotheses",
    "visible_arrays",
    "visible_segments",
    "vote_heading",
]

IntArray = NDArray[np.intp]
BoolArray = NDArray[np.bool_]

SHORTLIST_SEPARATION_M = 0.3
SHORTLIST_SEPARATION_DEG = 10.0
UNOBSERVED_VAR = 1e6
"""Variance (m^2) reported on a direction the lines in view do not constrain."""


@dataclass(frozen=True, slots=True, eq=False)
class ReferenceMap:
    """The map in the Hough domain, built once per map.

    Segments on nearly one infinite line (directions within ``merge_angle`` and both ends
    within ``merge_distance`` of the line) form one reference line with several extents:
    a map built from real scans breaks a wall into many short, slightly offset pieces
    (furniture, door gaps), which a scan sees as one line.

    Attributes
    ----------
    field_map : FieldMap
    seg_alpha, seg_d : ndarray, shape (S,)
        Each segment's own line in the ``field`` frame: normal angle in ``[0, pi)``, signed
        distance from the origin, metres.
    seg_u0, seg_u1 : ndarray, shape (S,)
        The segment's extent along its line direction ``(-sin alpha, cos alpha)``, metres,
        ``u0 < u1``.
    seg_line : ndarray of intp, shape (S,)
        Index of its reference line.
    line_alpha, line_d : ndarray, shape (G,)
        The reference lines (``field`` frame): a length-weighted total least-squares fit of
        their segments.
    line_uc : ndarray, shape (G,)
        Centroid of the line's segments along ``(-sin alpha, cos alpha)``, metres.
    line_length : ndarray, shape (G,)
        Total length of the line's segments, metres.
    line_span : ndarray, shape (G,)
        Distance from the first end to the last along the line, metres.
    line_spread : ndarray, shape (G,)
        RMS distance of the segments (as uniform mass) from the fitted line, metres: 0 for
        exactly collinear pieces.
    wall_a, wall_b : ndarray, shape (W, 2)
        End points of the walls (segments that block sight), metres.
    wall_seg : ndarray of intp, shape (W,)
        The segment index of each wall.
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
    line_uc: FloatArray
    line_length: FloatArray
    line_span: FloatArray
    line_spread: FloatArray
    wall_a: FloatArray
    wall_b: FloatArray
    wall_seg: IntArray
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

    def map_cov(
        self, g: IntArray, pose: FloatArray, map_sigma: float, map_sigma_ang: float = 0.0
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Uncertainty of reference lines ``g`` seen from ``pose``: the map's own error.

        Each line's position is uncertain by ``map_sigma`` plus its :attr:`line_spread`
        (metres, across the line) and its direction by ``sqrt(2) * map_sigma / span``
        (its two ends uncertain by ``map_sigma`` each). Seen from the robot, a direction
        error moves the line by its lever, the distance along the line from the robot's
        foot to the segments' centroid.

        ``map_sigma_ang`` adds an angular model error of each line where it is seen (a real
        wall is not perfectly straight, so the scan's fit of its visible part and the map's
        segment differ in direction by about a degree, independently from line to line): it
        adds ``map_sigma_ang^2`` to the direction's variance only, with no lever (the error
        pivots about the seen points, whose centroid is not known here).

        Parameters
        ----------
        g : ndarray of intp, shape (J,)
        pose : ndarray, shape (3,)
            Robot pose, ``field`` frame, metres and radians.
        map_sigma : float
            Metres (>= 0).
        map_sigma_ang : float
            Radians (>= 0).

        Returns
        -------
        var_theta, cov_theta_rho, var_rho : ndarray, shape (J,)
            rad^2, rad*m, m^2, in the reference line's orientation.
        """
        a = self.line_alpha[g]
        u_r = -pose[0] * np.sin(a) + pose[1] * np.cos(a)
        lever = self.line_uc[g] - u_r
        v_a = 2.0 * map_sigma**2 / np.maximum(self.line_span[g], 0.1) ** 2
        v_c = map_sigma**2 + self.line_spread[g] ** 2
        return v_a + map_sigma_ang**2, lever * v_a, v_c + lever**2 * v_a


def _segment_moments(a: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Length, centroid (S, 2) and second moment about the origin (S, 2, 2) of segments
    as uniform unit-density mass."""
    e = b - a
    length = np.sqrt(np.einsum("sk,sk->s", e, e))
    m = 0.5 * (a + b)
    second = length[:, None, None] * (
        m[:, :, None] * m[:, None, :] + e[:, :, None] * e[:, None, :] / 12.0
    )
    return length, m, second


def build_reference(
    field_map: FieldMap,
    sample_step: float = 0.25,
    min_pair_angle: float = math.radians(15),
    merge_angle: float = math.radians(2.0),
    merge_distance: float = 0.05,
) -> ReferenceMap:
    """The map's reference lines in the Hough domain (``field`` frame).

    Segments are taken longest first; each joins the first reference line whose direction
    is within ``merge_angle`` of its own and whose line passes within ``merge_distance`` of
    both its ends (the line is then refitted to all its segments), or starts a new one.

    Parameters
    ----------
    field_map : FieldMap
    sample_step : float
        Spacing of the visibility samples along segments, metres.
    min_pair_angle : float
        Smallest angle between two lines of a global hypothesis pair, radians.
    merge_angle : float
        Radians (0 merges only exactly collinear segments, within 1e-6).
    merge_distance : float
        Metres.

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
    length, centre, second = _segment_moments(a, b)
    tol_a = max(float(merge_angle), 1e-6)
    tol_d = max(float(merge_distance), 1e-6)
    seg_line = np.full(n_seg, -1, dtype=np.intp)
    # per line: accumulated mass, first moment, second moment; current (alpha, d)
    l_mass: list[float] = []
    l_first: list[FloatArray] = []
    l_second: list[FloatArray] = []
    l_alpha: list[float] = []
    l_d: list[float] = []
    for i in np.argsort(-length, kind="stable"):  # once per map, not per cycle
        joined = -1
        if l_alpha:
            la = np.asarray(l_alpha)
            ld = np.asarray(l_d)
            dth = np.abs(wrap_half_turn(alpha[i] - la))
            na = np.abs(a[i, 0] * np.cos(la) + a[i, 1] * np.sin(la) - ld)
            nb = np.abs(b[i, 0] * np.cos(la) + b[i, 1] * np.sin(la) - ld)
            ok = np.flatnonzero((dth <= tol_a) & (na <= tol_d) & (nb <= tol_d))
            if len(ok):
                joined = int(ok[np.argmin((na + nb)[ok])])
        if joined < 0:
            seg_line[i] = len(l_alpha)
            l_mass.append(float(length[i]))
            l_first.append(length[i] * centre[i])
            l_second.append(second[i].copy())
            l_alpha.append(float(alpha[i]))
            l_d.append(float(d[i]))
            continue
        seg_line[i] = joined
        l_mass[joined] += float(length[i])
        l_first[joined] = l_first[joined] + length[i] * centre[i]
        l_second[joined] = l_second[joined] + second[i]
        m = l_first[joined] / l_mass[joined]
        cov = l_second[joined] / l_mass[joined] - np.outer(m, m)
        _, evecs = np.linalg.eigh(cov)
        nrm = evecs[:, 0]  # the normal: direction of least spread
        th_n, d_n = normalize_lines(
            np.array([math.atan2(nrm[1], nrm[0])]), np.array([float(m @ nrm)])
        )
        l_alpha[joined] = float(th_n[0])
        l_d[joined] = float(d_n[0])
    la_arr = np.array(l_alpha, dtype=np.float64)
    ld_arr = np.array(l_d, dtype=np.float64)
    n_line = len(la_arr)
    mass = np.array(l_mass, dtype=np.float64)
    line_uc = np.zeros(n_line)
    line_spread = np.zeros(n_line)
    line_span = np.zeros(n_line)
    for g in range(n_line):
        cg, sg = math.cos(la_arr[g]), math.sin(la_arr[g])
        m = l_first[g] / mass[g]
        line_uc[g] = -m[0] * sg + m[1] * cg
        nrm = np.array([cg, sg])
        spread2 = float(nrm @ (l_second[g] / mass[g]) @ nrm) - float(m @ nrm) ** 2
        line_spread[g] = math.sqrt(max(spread2, 0.0)) if spread2 > 1e-12 else 0.0
        members = np.flatnonzero(seg_line == g)
        ends = np.vstack([a[members], b[members]])
        u = -ends[:, 0] * sg + ends[:, 1] * cg
        line_span[g] = float(u.max() - u.min())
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
        line_uc=line_uc,
        line_length=mass,
        line_span=line_span,
        line_spread=line_spread,
        wall_a=a[walls].copy(),
        wall_b=b[walls].copy(),
        wall_seg=np.flatnonzero(walls).astype(np.intp),
        samples=np.vstack(samples) if samples else np.zeros((0, 2)),
        sample_seg=np.concatenate(sample_seg) if sample_seg else np.zeros(0, np.intp),
        pair_a=gi[ok].astype(np.intp),
        pair_b=gj[ok].astype(np.intp),
        pair_delta=delta[ok],
        bounds=field_map.bounds(),
    )


def _at_heading(angles: FloatArray, heading: tuple[float, float]) -> NDArray[np.bool_]:
    """Which ``angles`` (radians, any shape) lie within ``heading``'s tolerance of its
    heading (``(heading, tolerance)``, radians), modulo a full turn."""
    return np.asarray(np.abs(wrap_angle_array(angles - heading[0])) <= heading[1])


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


def visible_segments(
    ref: ReferenceMap, position: FloatArray, max_range: float, kernel: str = "numpy"
) -> BoolArray:
    """Which segments have a sample in sight from ``position``.

    A sample is in sight when it is within ``max_range`` and no wall other than its own
    segment crosses the open segment from ``position`` to it. Only the samples and the
    walls within ``max_range`` are tested (a large built map has hundreds of walls).

    Parameters
    ----------
    ref : ReferenceMap
    position : ndarray, shape (2,)
        The sensor's position in the ``field`` frame, metres.
    max_range : float
        Metres.
    kernel : {"numpy", "compiled"}
        ``"compiled"``: the same test as compiled loops (:mod:`localizers.hough_kernels`).

    Returns
    -------
    ndarray of bool, shape (S,)
    """
    if _compiled(kernel):
        from localizers import hough_kernels as hk  # numba: loaded on first use only

        _check_shape("position", np.asarray(position)[:2], (2,))
        out: BoolArray = hk.visible_kernel(
            *visible_arrays(ref), np.asarray(position, dtype=np.float64), float(max_range)
        )
        return out
    c = np.asarray(position, dtype=np.float64)[:2]
    n_seg = len(ref.seg_alpha)
    vis = np.zeros(n_seg, dtype=bool)
    if len(ref.samples) == 0:
        return vis
    rel_all = ref.samples - c
    near = np.flatnonzero(np.einsum("qk,qk->q", rel_all, rel_all) <= max_range**2)
    if len(near) == 0:
        return vis
    rel = rel_all[near]
    seg = ref.sample_seg[near]
    if len(ref.wall_a) == 0:
        vis[seg] = True
        return vis
    # walls that come within max_range of the position
    wa = ref.wall_a - c
    e_all = ref.wall_b - ref.wall_a
    ee = np.maximum(np.einsum("wk,wk->w", e_all, e_all), 1e-300)
    tc = np.clip(-np.einsum("wk,wk->w", wa, e_all) / ee, 0.0, 1.0)
    foot = wa + tc[:, None] * e_all
    w_in = np.flatnonzero(np.einsum("wk,wk->w", foot, foot) <= max_range**2)
    if len(w_in) == 0:
        vis[seg] = True
        return vis
    e = e_all[w_in]
    ca = wa[w_in]
    # segment c + t rel (t in (0, 1)) against wall a + u e (u in [0, 1])
    den = np.multiply.outer(rel[:, 0], e[:, 1]) - np.multiply.outer(rel[:, 1], e[:, 0])
    t_num = ca[:, 0] * e[:, 1] - ca[:, 1] * e[:, 0]  # (W,)
    u_num = np.multiply.outer(rel[:, 1], ca[:, 0]) - np.multiply.outer(rel[:, 0], ca[:, 1])
    # t = t_num / den in (0, 1) and u = u_num / den in [0, 1], without dividing
    sgn = np.where(den >= 0.0, 1.0, -1.0)
    ad = den * sgn
    tn = t_num[None, :] * sgn
    un = u_num * sgn
    hit = (ad > 1e-12) & (tn > 1e-6 * ad) & (tn < (1.0 - 1e-6) * ad) & (un >= 0.0) & (un <= ad)
    own = ref.wall_seg[w_in][None, :] == seg[:, None]
    seen = ~np.any(hit & ~own, axis=1)
    vis[seg[seen]] = True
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
        ``"compiled"``: the same matching as compiled loops (:mod:`localizers.hough_kernels`).

    Returns
    -------
    Match
    """
    if _compiled(kernel):
        from localizers import hough_kernels as hk  # numba: loaded on first use only

        c_points = kernel_input(points)
        c_pose = kernel_input(pose)
        c_cov = kernel_input(cov)
        c_vis = np.asarray(visible, dtype=bool)
        _check_shape("points", c_points, (lines.inliers.shape[1], 2))
        _check_shape("pose", c_pose, (3,))
        _check_shape("cov", c_cov, (3, 3))
        _check_shape("visible", c_vis, (len(ref.seg_alpha),))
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

def _compiled(kernel: str) -> bool:
    """True for the compiled kernel, False for numpy; ``ValueError`` for another name."""
    if kernel not in KERNELS:
        raise ValueError(f"unknown kernel {kernel!r}: choose one of {', '.join(KERNELS)}")
    return kernel == "compiled"


def _check_shape(name: str, a: NDArray[np.generic], shape: tuple[int, ...]) -> None:
    """The compiled kernels do not check bounds: refuse a wrong shape before calling one."""
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")


def kernel_arrays(ref: ReferenceMap) -> tuple[NDArray[np.generic], ...]:
    """The map's arrays as the compiled kernels take them (:mod:`localizers.hough_kernels`):
    ``(line_alpha, line_d, line_uc, line_span, line_spread, seg_alpha, seg_u0, seg_u1,
    seg_line)``."""
    return (
        ref.line_alpha,
        ref.line_d,
        ref.line_uc,
        ref.line_span,
        ref.line_spread,
        ref.seg_alpha,
        ref.seg_u0,
        ref.seg_u1,
        np.asarray(ref.seg_line, dtype=np.int64),
    )


def visible_arrays(
    ref: ReferenceMap,
) -> tuple[FloatArray, NDArray[np.int64], FloatArray, FloatArray, NDArray[np.int64], int]:
    """The map's arguments of the compiled visibility test
    (:func:`localizers.hough_kernels.visible_kernel`, before the position and the range):
    ``(samples, sample_seg, wall_a, wall_b, wall_seg, n_segments)``."""
    return (
        ref.samples,
        np.asarray(ref.sample_seg, dtype=np.int64),
        ref.wall_a,
        ref.wall_b,
        np.asarray(ref.wall_seg, dtype=np.int64),
        len(ref.seg_alpha),
    )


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
        ``"compiled"``: the same solve as compiled loops (:mod:`localizers.hough_kernels`).

    Returns
    -------
    Displacement or None
        None when nothing is matched.
    """
    if _compiled(kernel):
        if len(match) == 0:
            return None
        from localizers import hough_kernels as hk  # numba: loaded on first use only

        _check_shape("prior", np.asarray(prior), (3,))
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
        + rel * _shorten_factor(dist, tol)[:, None]
    )
    behind = ~_unblocked(
        ref, np.asarray(pose[:2], dtype=np.float64), short, np.full(len(pf), -1, dtype=np.intp)
    )
    return float(np.mean(near & ~behind) - np.mean(behind & ~near))


def _shorten_factor(dist: FloatArray, tol: float) -> FloatArray:
    """The factor that shortens rays of lengths ``dist`` (metres) by ``tol`` (to zero at
    most): a point seen through a wall is one whose ray, shortened so, crosses it."""
    return np.asarray(np.maximum(dist - tol, 0.0) / np.maximum(dist, 1e-12))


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
    return _inside_bounds(ref, hyp, margin)


def _direction_lines(lines: Lines, n_dirs: int, sin_min: float) -> list[int]:
    """Indices of the strongest scan line of each of up to ``n_dirs`` directions: in the
    lines' order (most inliers first), each at least ``asin(sin_min)`` across those
    taken before it."""
    first: list[int] = []
    for k in range(len(lines)):  # a few lines
        if len(first) >= int(n_dirs):
            break
        if all(abs(math.sin(float(lines.theta[k] - lines.theta[j]))) >= sin_min for j in first):
            first.append(k)
    return first


def _inside_bounds(ref: ReferenceMap, hyp: FloatArray, margin: float) -> FloatArray:
    """The poses of ``hyp`` (H, 3), ``field`` frame, within the map's bounds plus
    ``margin`` metres."""
    xmin, ymin, xmax, ymax = ref.bounds
    inside = (
        (hyp[:, 0] >= xmin - margin)
        & (hyp[:, 0] <= xmax + margin)
        & (hyp[:, 1] >= ymin - margin)
        & (hyp[:, 1] <= ymax + margin)
    )
    return np.asarray(hyp[inside], dtype=np.float64)


CANDIDATE_MIN_DIST_M = 0.3
"""Candidates closer than this (metres) are one pose (:func:`distinct_pose`); at a heading
prior a partial candidate's position along its line must be the only one fitting the
points to this many metres, otherwise it is dropped (the engine's hypothesis match
distance, ``EngineOptions.hypothesis_match_m``, is the same figure)."""

SWEEP_MIN_CROSS_ANGLE = math.radians(20.0)
"""Scan lines of one direction, for the sweeps: those within this angle of parallel."""


def sweep_hypotheses(
    ref: ReferenceMap,
    lines: Lines,
    points: FloatArray,
    n_dirs: int = 2,
    tol: float = 0.05,
    min_cross_angle: float = SWEEP_MIN_CROSS_ANGLE,
    min_votes: int = 4,
    peaks: int = 2,
    margin: float = 0.5,
    far_lines: bool = False,
    min_rho_sep: float = 0.3,
    far_peaks: int = 1,
    heading: tuple[float, float] | None = None,
) -> FloatArray:
    """Pose hypotheses from one scan line and the points, for scans without a second line.

    A scan line matched to a reference line ``(alpha, d)`` (either orientation) fixes the
    heading and the position across the line: the robot is on a line of the ``field``
    frame, ``t = t0 + s u`` with ``u = (-sin alpha, cos alpha)``. The remaining ``s`` is
    voted for by the points, a one-dimensional Hough transform: a point ``q`` (``field``
    frame at ``s = 0``) lies on a map segment of normal ``n_m`` (at least
    ``min_cross_angle`` from the line) at ``s = (d_m - n_m . q) / (n_m . u)``, counted
    when it then falls on the segment's extent (plus ``tol``). Votes go to bins of ``tol``
    metres, summed over three bins; the ``peaks`` best of each line pair (0.3 m apart, at
    least ``min_votes``) are hypotheses. Short walls across the line (a cabinet, a door
    jamb) fix the pose even when too few of their points make a scan line.

    The scan lines used are the strongest of each direction (``n_dirs`` directions at least
    ``min_cross_angle`` apart); the inliers of the scan lines parallel to it do not vote
    (they cannot fix ``s``). Only reference lines whose span is at least the scan line's
    extent (less 1 m: a line's inliers may run past a corner) are tried.

    With ``far_lines``, each direction also sweeps the farthest scan line parallel to its
    strongest one (``|rho|`` largest, of those whose distance differs by more than
    ``min_rho_sep`` metres), with ``far_peaks`` peaks per line pair: the strongest line
    may be an occluder, or a short wall merged with occluder points, that the span test
    refuses for its wall, while occluders stand in front of the walls, not behind them.

    Parameters
    ----------
    ref : ReferenceMap
    lines : Lines
        Scan lines, ``base`` frame, strongest first.
    points : ndarray, shape (N, 2)
        The scan points the lines were found in, ``base`` frame, metres.
    n_dirs : int
    tol : float
        Metres.
    min_cross_angle : float
        Radians.
    min_votes, peaks : int
    margin : float
        Metres.
    far_lines : bool
    min_rho_sep : float
        Metres.
    far_peaks : int
    heading : (float, float), optional
        A heading prior, ``field`` frame: the heading and the tolerance, radians; only the
        line pairs whose heading is within the tolerance of it vote.

    Returns
    -------
    ndarray, shape (H, 3)
        Poses in the ``field`` frame inside the map's bounds (plus ``margin`` metres).
    """
    if len(lines) == 0 or len(points) == 0 or ref.n_lines == 0:
        return np.zeros((0, 3))
    sin_min = math.sin(min_cross_angle)
    first = _direction_lines(lines, n_dirs, sin_min)
    chosen = list(first)
    if far_lines:
        # the strongest line may be an occluder (or merged with one) that no wall fits:
        # also the farthest line parallel to it (occluders stand in front of the walls)
        for k in first:
            cand = np.flatnonzero(
                (np.abs(np.sin(lines.theta - lines.theta[k])) < sin_min)
                & (np.abs(lines.rho) > abs(float(lines.rho[k])) + min_rho_sep)
                & ~np.isin(np.arange(len(lines)), chosen)
            )
            if len(cand):
                chosen.append(int(cand[np.argmax(np.abs(lines.rho[cand]))]))
    xmin, ymin, xmax, ymax = ref.bounds
    s_max = math.hypot(xmax - xmin, ymax - ymin) + 2 * margin
    n_bins = math.ceil(2 * s_max / tol) + 1
    mc, ms = np.cos(ref.seg_alpha), np.sin(ref.seg_alpha)
    sep = max(1, round(0.3 / tol))
    out: list[FloatArray] = []
    for k in chosen:
        ext = float(lines.u_max[k] - lines.u_min[k])
        gg = np.flatnonzero(ref.line_span >= ext - 1.0)
        parallel = np.abs(np.sin(lines.theta - lines.theta[k])) < sin_min
        pts = points[~np.any(lines.inliers[parallel], axis=0)]
        if len(gg) == 0 or len(pts) == 0:
            continue
        gg = np.concatenate([gg, gg])
        flip = np.repeat([False, True], len(gg) // 2)
        alpha = ref.line_alpha[gg]
        ca, sa = np.cos(alpha), np.sin(alpha)
        phi = wrap_angle_array(alpha - lines.theta[k] + np.where(flip, math.pi, 0.0))
        if heading is not None:
            near = _at_heading(phi, heading)
            if not near.any():
                continue
            gg, flip, alpha, ca, sa, phi = gg[near], flip[near], alpha[near], ca[near], \
                sa[near], phi[near]
        off = ref.line_d[gg] - np.where(flip, -lines.rho[k], lines.rho[k])  # n . t
        # the points at s = 0, field frame, (F, N)
        qx, qy = transform_points_by(np.column_stack([off * ca, off * sa, phi]), pts)
        nu = -sa[:, None] * mc + ca[:, None] * ms  # n_m . u, (F, S)
        across = np.abs(nu) >= sin_min
        fs_f, fs_s = np.nonzero(across)  # the (family, segment) pairs that can vote
        if len(fs_f) == 0:
            continue
        # (P, N): s of every point on each such segment, and its place along the segment
        s_val = (
            ref.seg_d[fs_s, None] - qx[fs_f] * mc[fs_s, None] - qy[fs_f] * ms[fs_s, None]
        ) / nu[fs_f, fs_s][:, None]
        uu = sa[fs_f] * ms[fs_s] + ca[fs_f] * mc[fs_s]  # u . u_m
        along = -qx[fs_f] * ms[fs_s, None] + qy[fs_f] * mc[fs_s, None] + s_val * uu[:, None]
        b = np.floor((s_val + s_max) / tol).astype(np.intp)
        ok = (
            (along >= ref.seg_u0[fs_s, None] - tol)
            & (along <= ref.seg_u1[fs_s, None] + tol)
            & (b >= 0)
            & (b < n_bins)
        )
        pi, ni = np.nonzero(ok)
        if len(pi) == 0:
            continue
        n_fam = len(gg)
        fb = fs_f[pi] * n_bins + b[pi, ni]
        hist = np.bincount(fb, minlength=n_fam * n_bins).reshape(n_fam, n_bins)
        hist = hist.astype(np.float64)
        smooth = hist.copy()
        smooth[:, 1:] += hist[:, :-1]
        smooth[:, :-1] += hist[:, 1:]
        cols = np.arange(n_bins)
        for _ in range(int(peaks) if k in first else int(far_peaks)):
            best = np.argmax(smooth, axis=1)
            good = np.flatnonzero(smooth[np.arange(n_fam), best] >= min_votes)
            if len(good) == 0:
                break
            bi = best[good]
            # the votes' centroid over the three bins gives s within a bin
            w_lo = hist[good, np.maximum(bi - 1, 0)]
            w_mid = hist[good, bi]
            w_hi = hist[good, np.minimum(bi + 1, n_bins - 1)]
            centre = (bi + 0.5) + (w_hi - w_lo) / np.maximum(w_lo + w_mid + w_hi, 1e-12)
            s_hat = centre * tol - s_max
            f = good
            px = off[f] * ca[f] - s_hat * sa[f]
            py = off[f] * sa[f] + s_hat * ca[f]
            out.append(np.column_stack([px, py, phi[f]]))
            smooth[good] = np.where(np.abs(cols[None, :] - bi[:, None]) <= sep, -1.0, smooth[good])
    if not out:
        return np.zeros((0, 3))
    return _inside_bounds(ref, np.vstack(out), margin)


def heading_hypotheses(
    ref: ReferenceMap,
    lines: Lines,
    points: FloatArray,
    heading: tuple[float, float],
    max_lines: int = 6,
    angle_tol: float = math.radians(3),
    min_pair_angle: float = math.radians(15),
    sweep_peaks: int = 8,
    far_lines: bool = True,
    n_dirs: int = 2,
    margin: float = 0.5,
) -> FloatArray:
    """Pose hypotheses at a known heading (a compass's), from as little as one scan line.

    With the heading known, a scan line matched to a reference line of the same
    orientation fixes the position across that line; the pose is on a line of the
    ``field`` frame, one-dimensional. Three sources, each kept only within the
    tolerance of the heading:

    1. :func:`hypotheses` from pairs of scan lines (position fixed);
    2. :func:`sweep_hypotheses` of the reference lines at that heading (the position
       along the line voted by the points off it: short walls across);
    3. for the strongest line of each of ``n_dirs`` directions, each reference line at
       that heading, with the scan line's middle at the middle of the reference line's
       segments: a start from which the refinement fixes the position across and the
       search along the line (:func:`search_along`: where the line ends, a gap, a line
       across) the rest.

    Parameters
    ----------
    ref, lines : as in :func:`hypotheses`
    points : ndarray, shape (N, 2)
        The scan, ``base`` frame, metres.
    heading : (float, float)
        The heading, ``field`` frame, and the tolerance, radians.
    max_lines, angle_tol, min_pair_angle : as in :func:`hypotheses`
    sweep_peaks, far_lines : as ``peaks`` and ``far_lines`` of :func:`sweep_hypotheses`
    n_dirs : int
        Directions of scan lines used by 2. and 3.
    margin : float
        Metres.

    Returns
    -------
    ndarray, shape (H, 3)
        Poses in the ``field`` frame inside the map's bounds (plus ``margin`` metres).
    """
    h0, tol = float(heading[0]), float(heading[1])
    if len(lines) == 0 or ref.n_lines == 0:
        return np.zeros((0, 3))
    pairs = hypotheses(ref, lines, max_lines, angle_tol, min_pair_angle, margin)
    pairs = pairs[_at_heading(pairs[:, 2], (h0, tol))]
    swept = sweep_hypotheses(
        ref, lines, points, n_dirs, peaks=sweep_peaks, margin=margin, far_lines=far_lines,
        heading=(h0, tol),
    )
    first = _direction_lines(lines, n_dirs, math.sin(SWEEP_MIN_CROSS_ANGLE))
    starts: list[FloatArray] = []
    for k in first:
        for flip in (False, True):
            phi = wrap_angle_array(ref.line_alpha - lines.theta[k] + (math.pi if flip else 0.0))
            g = np.flatnonzero(_at_heading(phi, (h0, tol)))
            if len(g) == 0:
                continue
            ca, sa = np.cos(ref.line_alpha[g]), np.sin(ref.line_alpha[g])
            off = ref.line_d[g] - (-lines.rho[k] if flip else lines.rho[k])
            # the scan line's middle along the reference line: turned by phi, the scan
            # line's direction is the reference line's (reversed when flipped)
            um = 0.5 * float(lines.u_min[k] + lines.u_max[k])
            along_mid = -um if flip else um
            s_start = ref.line_uc[g] - along_mid
            starts.append(np.column_stack(
                [off * ca - s_start * sa, off * sa + s_start * ca, phi[g]]))
    # pairs and swept are inside the bounds already (hypotheses, sweep_hypotheses)
    return np.vstack([pairs, swept, *(_inside_bounds(ref, h, margin) for h in starts)])


def score_poses(ref: ReferenceMap, points: FloatArray, poses: FloatArray, tol: float) -> FloatArray:
    """:func:`score_pose` of several poses at once (``poses`` (H, 3), ``field`` frame;
    ``points`` (N, 2), ``base`` frame), (H,): the fraction of points within ``tol`` metres
    of a segment minus the fraction (not near one) seen through a wall."""
    x = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    if len(x) == 0 or len(points) == 0 or len(ref.seg_alpha) == 0:
        return np.zeros(len(x))
    fx, fy = transform_points_by(x, points)  # (H, N), field frame
    rx, ry = fx - x[:, 0, None], fy - x[:, 1, None]  # from the robot
    a = ref.field_map.seg_start
    e = ref.field_map.seg_end - a
    ee = np.maximum(np.einsum("sk,sk->s", e, e), 1e-300)
    qx = fx[:, :, None] - a[:, 0]  # (H, N, S)
    qy = fy[:, :, None] - a[:, 1]
    t = np.clip((qx * e[:, 0] + qy * e[:, 1]) / ee, 0.0, 1.0)
    near = np.min((qx - t * e[:, 0]) ** 2 + (qy - t * e[:, 1]) ** 2, axis=2) <= tol * tol
    if len(ref.wall_a) == 0:
        return np.asarray(near.mean(axis=1), dtype=np.float64)
    # the ray from the robot to each point shortened by tol, against every wall
    dist = np.sqrt(rx * rx + ry * ry)
    k = _shorten_factor(dist, tol)
    vx, vy = rx * k, ry * k  # (H, N)
    we = ref.wall_b - ref.wall_a  # (W, 2)
    cx = ref.wall_a[:, 0] - x[:, 0, None]  # (H, W)
    cy = ref.wall_a[:, 1] - x[:, 1, None]
    den = vx[:, :, None] * we[:, 1] - vy[:, :, None] * we[:, 0]  # (H, N, W)
    tn = (cx * we[:, 1] - cy * we[:, 0])[:, None, :]
    un = cx[:, None, :] * vy[:, :, None] - cy[:, None, :] * vx[:, :, None]
    sgn = np.where(den >= 0.0, 1.0, -1.0)
    ad, tn, un = den * sgn, tn * sgn, un * sgn
    hit = (ad > 1e-12) & (tn > 1e-6 * ad) & (tn < (1.0 - 1e-6) * ad) & (un >= 0.0) & (un <= ad)
    behind = np.any(hit, axis=2)
    return np.asarray(np.mean(near & ~behind, axis=1) - np.mean(behind & ~near, axis=1))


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


def distinct_pose(poses: list[FloatArray], p: FloatArray, min_dist: float = CANDIDATE_MIN_DIST_M,
                  min_angle: float = math.radians(10)) -> bool:
    """Whether ``p`` (shape (3,), ``field`` frame) is distinct from every pose of ``poses``
    as a global candidate: at least ``min_dist`` metres or ``min_angle`` radians away."""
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
    map_sigma: float = 0.0,
    grid: NearGrid | None = None,
    sweep_dirs: int = 2,
    sweep_peaks: int = 8,
    shortlist_size: int = 32,
    medium_points: int = 90,
    medium_tol: float = 0.12,
    kernel: str = "numpy",
    swap_candidates: int = 0,
    along_search: int = 3,
    along_tol: float = 0.05,
    sweep_far_lines: bool = True,
    heading_prior: tuple[float, float] | None = None,
) -> list[Candidate]:
    """Global matching: ranked pose candidates for a scan, with no prior.

    ``grid`` (:func:`near_grid` for ``coarse_tol``) makes the coarse scoring one lookup per
    point, for maps with many segments; ``map_sigma`` as in :func:`match_tracking`;
    ``kernel`` ``"compiled"`` refines with the compiled matching, solve and visibility
    (the same results to rounding).

    1. :func:`hypotheses` from pairs of scan lines and reference lines, and (with
       ``sweep_dirs > 0``) :func:`sweep_hypotheses` from single lines, the position along
       the line voted by the points (``sweep_peaks`` per line pair; with
       ``sweep_far_lines`` also from the farthest line parallel to each strongest one).
    2. Each scored on a subsample of ``coarse_points`` points: the fraction within
       ``coarse_tol`` metres of a map segment.
    3. The ``shortlist_size`` best distinct ones scored again (:func:`score_poses`) on
       ``medium_points`` points within ``medium_tol``, minus the points seen through a wall.
    4. The ``refine`` best of those are refined by tracking from them
       (:func:`match_tracking` with a tight prior, then :func:`solve_displacement`), and
       scored on every point with ``score_tol``. When only parallel lines match, the
       partial fix (heading and position across the lines) is the candidate.
    5. The ``along_search`` best partial candidates are moved along their free direction
       to the shift that explains the scan best (:func:`search_along`: the walls'
       extents fix it; its runs counted within ``along_tol`` metres); 0 turns this off.
    6. The ``swap_candidates`` best try each matched scan line's parallel neighbours in
       its place (an occluder in front of a wall gives a line parallel to the wall's).

    With a ``heading_prior`` (heading and tolerance, ``field`` frame, radians) step 1 is
    :func:`heading_hypotheses` instead (poses at that heading, from one line on), step 5
    moves every partial candidate and keeps it only where its position along the line is
    unique (``search_along``'s ``unique_within`` of ``CANDIDATE_MIN_DIST_M``), and only
    candidates within the tolerance of the heading are returned.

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
    if len(points) == 0:
        return []
    if heading_prior is not None:
        hyp = heading_hypotheses(
            ref, lines, points, heading_prior, max_lines, angle_tol, min_pair_angle,
            sweep_peaks, sweep_far_lines,
        )
    else:
        hyp = hypotheses(ref, lines, max_lines, angle_tol, min_pair_angle)
        if sweep_dirs > 0:
            swept = sweep_hypotheses(
                ref, lines, points, sweep_dirs, peaks=sweep_peaks, far_lines=sweep_far_lines
            )
            hyp = np.vstack([hyp, swept])
    if len(hyp) == 0:
        return []
    step = max(1, len(points) // max(1, int(coarse_points)))
    sub = points[::step]
    # all hypotheses at once: (H, n, 2) points in the field frame
    px, py = transform_points_by(hyp, sub)
    coarse = _coarse_scores(ref, px, py, coarse_tol, grid)
    order = np.argsort(-coarse, kind="stable")
    shortlist: list[FloatArray] = []
    for h in order:
        if len(shortlist) >= max(refine, int(shortlist_size)):
            break
        if distinct_pose(shortlist, hyp[h]):
            shortlist.append(hyp[h])
    # the shortlist scored again on more points, with a tolerance for the hypotheses'
    # error and the points seen through walls: the coarse score cannot tell a pose whose
    # scan crosses walls
    step_m = max(1, len(points) // max(1, int(medium_points)))
    medium = score_poses(ref, points[::step_m], np.array(shortlist), medium_tol)
    picked = [shortlist[i] for i in np.argsort(-medium, kind="stable")[:refine]]
    tight = np.diag([0.05**2, 0.05**2, math.radians(3) ** 2])
    _compiled(kernel)  # a bad name fails before any work
    match_fn = functools.partial(match_tracking, kernel=kernel)
    solve_fn = functools.partial(solve_displacement, kernel=kernel)
    out: list[Candidate] = []
    for p0 in picked:
        pose = p0
        disp: Displacement | None = None
        match = Match(np.zeros(0, np.intp), np.zeros(0, np.intp), np.zeros(0, bool))
        best: Candidate | None = None
        partial: Candidate | None = None
        for _ in range(2):
            vis = visible_segments(ref, pose[:2], max_range, kernel)
            match = match_fn(
                ref, lines, points, pose, tight, vis, gate_chi2, 0.3, min_on_extent, map_sigma
            )
            disp = solve_fn(ref, lines, match, pose, min_cross_angle, map_sigma)
            # a wrong correspondence (a nearby parallel wall inside the tight gate) pulls
            # the fit: while a residual fails the gate, drop a line, the one whose removal
            # leaves the fit that explains the scan best (the worst residual of a fit
            # pulled by a wrong line is often on a right one)
            while disp is not None and len(match) > 1 and float(np.max(disp.chi2)) > gate_chi2:
                best_drop: tuple[float, Match, Displacement | None] | None = None
                for j in range(len(match)):
                    keep = np.delete(np.arange(len(match)), j)
                    m_j = Match(match.obs[keep], match.ref[keep], match.flip[keep])
                    d_j = solve_fn(ref, lines, m_j, pose, min_cross_angle, map_sigma)
                    sc_j = (
                        -math.inf if d_j is None else score_pose(ref, points, d_j.pose, score_tol)
                    )
                    if best_drop is None or sc_j > best_drop[0]:
                        best_drop = (sc_j, m_j, d_j)
                assert best_drop is not None
                _, match, disp = best_drop
            if disp is not None and not disp.full and best is None and partial is None:
                sc = score_pose(ref, points, disp.pose, score_tol)
                partial = Candidate(disp.pose, sc, disp, match)
            if disp is None or not disp.full:
                break
            if best is not None and np.array_equal(match.obs, best.match.obs) and (
                np.array_equal(match.ref, best.match.ref)
            ):
                break  # the same lines again: the same fit (the model is linear)
            pose = disp.pose
            # keep the refinement that explains the scan best (each pass may also worsen)
            sc = score_pose(ref, points, disp.pose, score_tol)
            if best is None or sc > best.score:
                best = Candidate(disp.pose, sc, disp, match)
        if best is None:
            # only parallel lines matched (a corridor, or the cross walls too short for a
            # line): the partial fix, heading and position across the lines, is the
            # candidate; along them the pose stays as the hypothesis put it
            best = partial
        if best is not None:
            out.append(best)
    if heading_prior is not None:
        # at a known heading one line is often all there is: a partial candidate is kept
        # only where the points fix the position along its line, and only there
        out = _search_partials(ref, points, out, score_tol, len(out), along_tol,
                               unique_within=CANDIDATE_MIN_DIST_M)
    elif along_search > 0:
        out = _search_partials(ref, points, out, score_tol, along_search, along_tol)
    out.sort(key=lambda cand: -cand.score)
    # an occluder a few centimetres in front of a wall gives a line parallel to the wall's,
    # often the stronger one, and the refinement matches it: for the best candidates, try
    # each matched line's parallel neighbours in its place and keep the fit that explains
    # the scan best
    for i, cand in enumerate(out[: max(0, int(swap_candidates))]):
        out[i] = _swap_parallel(ref, lines, points, cand, min_cross_angle, map_sigma,
                                score_tol, solve_fn)
    out.sort(key=lambda cand: -cand.score)
    if heading_prior is not None:
        out = [k for k in out if bool(_at_heading(np.asarray(k.pose[2]), heading_prior))]
    distinct: list[Candidate] = []
    for cand in out:
        if distinct_pose([d.pose for d in distinct], cand.pose):
            distinct.append(cand)
    return distinct


def _safe(c: FloatArray) -> FloatArray:
    """``c`` with its zeros (``|c| < 1e-12``) replaced by ``1e-12``: a bound divided by it
    is then far outside any map (all or nothing, as the exact limit), with no branch."""
    return np.where(np.abs(c) < 1e-12, 1e-12, c)


def _near_intervals(
    q: FloatArray, u: FloatArray, a: FloatArray, b: FloatArray, r: float
) -> tuple[FloatArray, FloatArray]:
    """For points ``q`` (N, 2) moved by ``s u``: the shifts at which each is within ``r`` of
    the line of each segment ``a -> b`` (S, 2 each) and within its extent plus ``r``
    (:func:`_coarse_scores`' test), (N, S) each; empty as ``lo >= hi``."""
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


def search_along(
    ref: ReferenceMap,
    points: FloatArray,
    pose: FloatArray,
    normal: FloatArray,
    tol: float,
    step: float = 0.01,
    margin: float = 0.5,
    score: float | None = None,
    along_tol: float | None = None,
    unique_within: float | None = None,
    unique_margin: float = 0.05,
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
    step, margin : float
        Metres.
    score : float, optional
        :func:`score_pose` of ``pose`` with ``tol`` when the caller has it.
    along_tol : float, optional
        Metres; ``tol`` when not given.
    unique_within : float, optional
        Metres.
    unique_margin : float

    Returns
    -------
    pose : ndarray, shape (3,)
        ``field`` frame, metres and radians; ``pose`` itself when no shift scores better.
    score : float
        Its score (the fraction of points near a segment minus those seen through a
        wall, as :func:`score_pose` with ``tol``, to the bins' edges).
    """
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
        v = rel * _shorten_factor(dist, stol)[:, None]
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


def _search_partials(
    ref: ReferenceMap,
    points: FloatArray,
    cands: list[Candidate],
    score_tol: float,
    limit: int,
    along_tol: float | None = None,
    unique_within: float | None = None,
) -> list[Candidate]:
    """``cands`` with each partial one moved along its free direction (:func:`search_along`,
    with ``along_tol`` and ``unique_within``); with ``unique_within``, a searched candidate
    whose place along its line is not unique is dropped.

    Partial candidates on the same line (heading within 1 degree, the same normal, the
    position across within 5 cm) share one search."""
    done: list[tuple[FloatArray, FloatArray, FloatArray, float]] = []
    out: list[Candidate] = []
    ranked = sorted(
        (i for i, c in enumerate(cands) if not c.displacement.full), key=lambda i: -cands[i].score
    )
    searched = set(ranked[: max(0, int(limit))])
    for i, cand in enumerate(cands):
        disp = cand.displacement
        if i not in searched:
            out.append(cand)
            continue
        n = disp.normal
        across = float(n @ cand.pose[:2])
        hit = None
        for p_in, n_in, p_out, sc in done:
            if (
                abs(wrap_angle(float(cand.pose[2] - p_in[2]))) < math.radians(1.0)
                and abs(float(n @ n_in)) > math.cos(math.radians(1.0))
                and abs(across - float(n_in @ p_in[:2]) * float(np.sign(n @ n_in))) < 0.05
            ):
                hit = (p_out, sc)
                break
        if hit is None:
            p_new, sc_new = search_along(
                ref, points, cand.pose, n, score_tol, score=cand.score, along_tol=along_tol,
                unique_within=unique_within,
            )
            done.append((cand.pose, n, p_new, sc_new))
            hit = (p_new, sc_new)
        p_new, sc_new = hit
        if not math.isfinite(sc_new):
            continue  # unique_within: its place along the line is not unique: dropped
        # the same constraint (normal and heading unchanged), at the pose found along it
        p_new = p_new.copy()
        shift = p_new[:2] - cand.pose[:2]
        p_new[:2] = cand.pose[:2] + (shift - (shift @ n) * n)
        d = Displacement(
            p_new, disp.cov, disp.H, disp.z, disp.R, disp.full, disp.normal,
            disp.residual_rms, disp.chi2,
        )
        out.append(Candidate(p_new, sc_new, d, cand.match))
    return out


_SWAP_ANGLE = math.radians(3.0)
_SWAP_RHO = 0.5


def _swap_parallel(
    ref: ReferenceMap,
    lines: Lines,
    points: FloatArray,
    cand: Candidate,
    min_cross_angle: float,
    map_sigma: float,
    score_tol: float,
    solve_fn: Callable[..., Displacement | None],
) -> Candidate:
    """``cand`` with, line by line, a matched scan line replaced by an unmatched one parallel
    to it (within 3 deg, 0.5 m) when the fit from that explains the scan better."""
    best = cand
    for j in range(len(cand.match)):
        k0 = int(best.match.obs[j])
        d_th, d_rho, _ = line_difference(lines.theta[k0], lines.rho[k0], lines.theta, lines.rho)
        alt = np.flatnonzero((np.abs(d_th) <= _SWAP_ANGLE) & (np.abs(d_rho) <= _SWAP_RHO))
        for k in alt.tolist():
            if k in best.match.obs.tolist():
                continue
            obs = best.match.obs.copy()
            obs[j] = k
            flip = best.match.flip.copy()
            # the swapped line keeps the orientation of the one it replaces
            flip[j] = bool(flip[j]) != bool(line_difference(
                lines.theta[k0], lines.rho[k0], lines.theta[k], lines.rho[k])[2])
            m = Match(obs, best.match.ref.copy(), flip)
            d = solve_fn(ref, lines, m, best.pose, min_cross_angle, map_sigma)
            if d is None or d.full != best.displacement.full:
                continue
            sc = score_pose(ref, points, d.pose, score_tol)
            if sc > best.score:
                best = Candidate(d.pose, sc, d, m)
    return best


@dataclass(frozen=True, slots=True, eq=False)
class NearGrid:
    """Cells of the map's plane that lie within a tolerance of a segment (``field`` frame).

    Attributes
    ----------
    near : ndarray of bool, shape (H, W)
        ``near[i, j]``: the cell centred on ``origin + ((j + 0.5) res, (i + 0.5) res)`` is
        within ``tol`` (plus half a cell) of a segment.
    origin : ndarray, shape (2,)
        Metres.
    res, tol : float
        Metres.
    """

    near: NDArray[np.bool_]
    origin: FloatArray
    res: float
    tol: float

    def lookup(self, px: FloatArray, py: FloatArray) -> NDArray[np.bool_]:
        """Whether each point (any shape, metres) falls in a near cell (False outside)."""
        h, w = self.near.shape
        j = np.floor((px - self.origin[0]) / self.res).astype(np.intp)
        i = np.floor((py - self.origin[1]) / self.res).astype(np.intp)
        inside = (i >= 0) & (i < h) & (j >= 0) & (j < w)
        return np.asarray(self.near[np.clip(i, 0, h - 1), np.clip(j, 0, w - 1)] & inside)


def near_grid(ref: ReferenceMap, tol: float, res: float | None = None) -> NearGrid:
    """The :class:`NearGrid` of ``ref`` for ``tol`` metres (cells of ``tol / 3`` by default).

    Built once per map and tolerance: samples every half cell along the segments, each
    marking the cells within ``tol`` of it.
    """
    step = float(res) if res is not None else max(tol / 3.0, 0.01)
    xmin, ymin, xmax, ymax = ref.bounds
    margin = tol + 2 * step
    origin = np.array([xmin - margin, ymin - margin])
    w = math.ceil((xmax - xmin + 2 * margin) / step)
    h = math.ceil((ymax - ymin + 2 * margin) / step)
    near = np.zeros((h, w), dtype=bool)
    a = ref.field_map.seg_start
    e = ref.field_map.seg_end - a
    pts: list[FloatArray] = []
    for k in range(len(a)):  # once per map
        n = max(2, math.ceil(float(np.hypot(*e[k])) / (0.5 * step)) + 1)
        t = np.linspace(0.0, 1.0, n)
        pts.append(a[k] + t[:, None] * e[k])
    if pts:
        q = np.vstack(pts)
        ci = np.floor((q[:, 1] - origin[1]) / step).astype(np.intp)
        cj = np.floor((q[:, 0] - origin[0]) / step).astype(np.intp)
        r = math.ceil(tol / step)
        for di in range(-r, r + 1):
            for dj in range(-r, r + 1):
                if (abs(di) - 0.5) ** 2 + (abs(dj) - 0.5) ** 2 > (tol / step) ** 2 and (di or dj):
                    continue
                ii = np.clip(ci + di, 0, h - 1)
                jj = np.clip(cj + dj, 0, w - 1)
                near[ii, jj] = True
    return NearGrid(near, origin, step, float(tol))


def _coarse_scores(
    ref: ReferenceMap, px: FloatArray, py: FloatArray, tol: float, grid: NearGrid | None = None
) -> FloatArray:
    """Fraction of points (H, n) near a segment, per hypothesis, (H,).

    With ``grid`` (a :class:`NearGrid`), a point counts when it falls in a cell within the
    grid's tolerance of a segment: one lookup per point, for maps of hundreds of segments.
    Without it, a point counts when its distance to a segment's line is within ``tol`` and
    its position along the line within the segment's extent (plus ``tol``).
    """
    if grid is not None:
        return np.asarray(grid.lookup(px, py).mean(axis=1), dtype=np.float64)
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
