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
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from fusion.types import BoolArray, FloatArray, IntArray
from localizers.base import UNOBSERVED_VAR
from localizers.hough._kernel_args import check_shape, kernel_input
from localizers.hough.refmap import ReferenceMap, kernel_arrays, predict_lines
from localizers.hough.transform import HoughTransform, LineParams, Lines, line_difference

__all__ = [
    "UNOBSERVED_VAR",
    "Displacement",
    "Match",
    "MatchGate",
    "PassParams",
    "Passes",
    "ScaleFit",
    "ScanTrack",
    "SolveParams",
    "TrackingSetup",
    "kernel_lines",
    "match_tracking",
    "solve_displacement",
    "track_lines",
    "track_scan",
    "vote_heading",
]

MapArrays = tuple[NDArray[np.generic], ...]
"""The map as the compiled kernels take it (:func:`~localizers.hough.refmap.kernel_arrays`)."""

KernelDisplacement = tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, bool,
                           FloatArray, float, FloatArray, FloatArray, float, float, float]
"""The compiled solve's result: the fields of :class:`Displacement`, in order, then those
of its :class:`ScaleFit`."""

KernelPasses = tuple[NDArray[np.int64], NDArray[np.int64], BoolArray, bool, KernelDisplacement,
                     int]
"""The compiled passes' result: ``(obs, ref, flip, found, displacement, n_on)``."""

Gate = tuple[float, float, float, float, float, float]
SolveArgs = tuple[float, float, float, float, float, bool, float]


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


@dataclass(frozen=True, slots=True)
class MatchGate:
    """The gates of one matching pass (:func:`match_tracking`).

    Attributes
    ----------
    gate_chi2 : float
        Mahalanobis gate (squared, two degrees of freedom).
    extent_margin : float
        Slack of the extent check, metres.
    min_on_extent : float
        Fraction of a scan line's inliers that must lie on the reference's extent.
    map_sigma : float
        The map's error, metres (see :meth:`ReferenceMap.map_cov`).
    map_sigma_ang : float
        Each line's angular model error, radians (see :meth:`ReferenceMap.map_cov`).
    max_angle_diff : float
        Absolute angle gate, radians (0: off).
    """

    gate_chi2: float = 13.8
    extent_margin: float = 0.3
    min_on_extent: float = 0.5
    map_sigma: float = 0.0
    map_sigma_ang: float = 0.0
    max_angle_diff: float = 0.0

    def args(self) -> Gate:
        """The gate as the compiled matching takes it."""
        return (float(self.gate_chi2), float(self.extent_margin), float(self.min_on_extent),
                float(self.map_sigma), float(self.map_sigma_ang), float(self.max_angle_diff))


def match_tracking(
    ref: ReferenceMap,
    lines: Lines,
    points: FloatArray,
    pose: FloatArray,
    cov: FloatArray,
    visible: BoolArray,
    gate: MatchGate = MatchGate(),
) -> Match:
    """Each scan line to its nearest reference line, gated by the prior's uncertainty
    (compiled: :func:`localizers.hough._track_kernels.match_kernel`).

    The nearest is in the Mahalanobis sense: the difference ``(theta, rho)`` between the
    scan line and the reference line predicted from ``pose``, over the sum of the scan
    line's covariance, the map line's (:meth:`ReferenceMap.map_cov`) and the prior's
    propagated to the line (``H cov H^T`` with ``H = [[0, 0, -1], [-cos alpha, -sin alpha,
    0]]``). Only visible reference lines whose extent holds at least ``min_on_extent`` of
    the scan line's inliers are candidates (a point is on the extent when its position
    along the line is within ``extent_margin`` of a visible segment of it). A reference line
    takes at most one scan line (the one with most inliers). With ``max_angle_diff > 0``, a
    pair whose angles differ by more than that (at ``pose``) is not a candidate either,
    whatever its covariances.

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
        Segments in sight (:func:`~localizers.hough.refmap.visible_segments`).
    gate : MatchGate

    Returns
    -------
    Match

    Raises
    ------
    ValueError
        If an array does not have its shape (the compiled loops do not check bounds).
    """
    from localizers.hough import _track_kernels as tk  # numba: loaded on first use only

    c_points = kernel_input(points)
    c_pose = kernel_input(pose)
    c_cov = kernel_input(cov)
    c_vis = np.asarray(visible, dtype=bool)
    check_shape("points", c_points, (lines.inliers.shape[1], 2))
    check_shape("pose", c_pose, (3,))
    check_shape("cov", c_cov, (3, 3))
    check_shape("visible", c_vis, (len(ref.seg_alpha),))
    obs, refs, flip = tk.match_kernel(
        kernel_arrays(ref), kernel_lines(lines), c_points, c_pose, c_cov, c_vis, gate.args()
    )
    return Match(obs.astype(np.intp), refs.astype(np.intp), flip)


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


class ScaleFit(NamedTuple):
    """The frame's shared range scale in a displacement (:class:`Displacement`).

    Attributes
    ----------
    estimate : float
        The scale ``s`` solved with the pose (every measured ``rho`` is ``(1 + s)`` times
        the true one); 0 when the scale is not solved for (``SolveParams.joint_scale``
        off), only marginalised.
    variance : float
        Its variance after the solve: the prior's (``range_sigma_rel^2``) where the lines
        do not constrain it, less where they do.
    info : float
        The scale's information from the lines the covariance takes (1 / fraction^2; the
        Schur complement of the pose in the joint information, at most
        ``SolveParams.scale_info_cap`` times the prior's): 0 where the lines cannot tell
        the scale from the position (a corner of two walls), and 0 when it is not solved
        for.
    """

    estimate: float = 0.0
    variance: float = 0.0
    info: float = 0.0


NO_SCALE_FIT = ScaleFit()
"""The scale fit of a displacement made without one (its ``scale`` as it stands)."""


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
    scale : ndarray, shape (3,)
        The change of ``pose`` for a scale error shared by every range of the scan of one
        standard deviation (``SolveParams.range_sigma_rel``), ``field`` frame (zero
        without one). ``cov`` is the lines' own part plus ``scale scale^T`` (plus
        :data:`UNOBSERVED_VAR` along an unobserved direction), ``R`` the lines' own part
        plus ``(H scale) (H scale)^T``: :meth:`residual_scaled` scales the first alone.
        With the frame's scale solved with the pose (``scale_fit``), the standard
        deviation is the scale's after the solve, ``sqrt(scale_fit.variance)``.
    scale_fit : ScaleFit
        The frame's scale as the solve estimated it (:data:`NO_SCALE_FIT`: not solved for).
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
    scale: FloatArray
    scale_fit: ScaleFit = NO_SCALE_FIT

    def residual_scaled(self, factor: float) -> tuple[FloatArray, FloatArray]:
        """``(cov, R)`` with the lines' own part (what the points' independent noise makes)
        times ``factor``, the shared scale error's part and an unobserved direction's
        variance as they are.

        The lines' part of ``R`` is ``R - (H scale) (H scale)^T``; ``cov`` is ``H^T R H``
        plus the unobserved direction's variance (``H`` the identity for a full pose), so
        it changes by ``H^T dR H``. Where the frame's scale was solved with the pose
        (``scale_fit.info > 0``), the lines' information on it is divided by ``factor``
        too: the scale's variance after the solve, ``1 / (1 / prior + info / factor)``,
        grows towards its prior's and the scale's part with it.
        """
        hs = self.H @ self.scale
        hh = np.outer(hs, hs)
        d_r = (factor - 1.0) * (self.R - hh)
        fit = self.scale_fit
        if fit.info > 0.0 and fit.variance > 0.0 and factor > 0.0:
            prior_info = max(1.0 / fit.variance - fit.info, 0.0)
            grown = 1.0 / (prior_info + fit.info / factor) / fit.variance
            d_r = d_r + (grown - 1.0) * hh
        return self.cov + self.H.T @ d_r @ self.H, self.R + d_r


@dataclass(frozen=True, slots=True)
class SolveParams:
    """The parameters of the displacement (:func:`solve_displacement`).

    Attributes
    ----------
    min_cross_angle : float
        Radians: matched lines whose normals span less give a partial fix.
    map_sigma : float
        Uncertainty of the map's lines, metres.
    range_sigma_rel : float
        Standard deviation of a scale error common to all ranges of the scan (fraction).
    map_sigma_ang : float
        Angular model error of each matched line, radians (see
        :meth:`ReferenceMap.map_cov`).
    joint_scale : bool
        Solve the frame's scale with the pose, ``range_sigma_rel`` its prior's standard
        deviation (:class:`ScaleFit`); off: the scale is marginalised only (its
        ``range_sigma_rel^2 v v^T`` added to the pose-only solution's covariance).
    scale_info_cap : float
        With ``joint_scale``: the most information on the scale the covariance takes from
        the lines, in units of the prior's (``1 / range_sigma_rel^2``); the scale's
        variance stays at least ``range_sigma_rel^2 / (1 + scale_info_cap)`` (the estimate
        itself is not bounded). ``inf``: no bound.
    """

    min_cross_angle: float = math.radians(15)
    map_sigma: float = 0.0
    range_sigma_rel: float = 0.0
    map_sigma_ang: float = 0.0
    joint_scale: bool = False
    scale_info_cap: float = math.inf

    def args(self) -> SolveArgs:
        """The parameters as the compiled solve takes them (with :data:`UNOBSERVED_VAR`)."""
        return (float(self.min_cross_angle), float(self.map_sigma), float(self.range_sigma_rel),
                float(self.map_sigma_ang), UNOBSERVED_VAR, bool(self.joint_scale),
                float(self.scale_info_cap))


def _displacement(d: KernelDisplacement) -> Displacement:
    """A :class:`Displacement` from the compiled solve's tuple, field by field."""
    pose, cov, H, z, R, full, normal, rms, chi2, scale, s, var_s, info_s = d
    return Displacement(pose, cov, H, z, R, bool(full), normal, float(rms), chi2, scale,
                        ScaleFit(float(s), float(var_s), float(info_s)))


def solve_displacement(
    ref: ReferenceMap,
    lines: Lines,
    match: Match,
    prior: FloatArray,
    params: SolveParams = SolveParams(),
) -> Displacement | None:
    """Weighted least squares of the pose from matched lines (the displacement, step 5;
    compiled: :func:`localizers.hough._track_kernels.solve_kernel`).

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
    change of the solution per unit scale error of every matched ``rho``. With
    ``joint_scale`` the scale is solved with the pose under that prior
    (:class:`ScaleFit`): where the lines constrain it, the pose is freed of it and the
    covariance is the joint solve's marginal; where they do not, this is the same.

    Parameters
    ----------
    ref : ReferenceMap
    lines : Lines
        Scan lines, ``base`` frame.
    match : Match
    prior : ndarray, shape (3,)
        Linearization pose, ``field`` frame, metres and radians.
    params : SolveParams

    Returns
    -------
    Displacement or None
        None when nothing is matched.

    Raises
    ------
    ValueError
        If ``prior`` is not (3,) or the match names a line that is not there.
    """
    if len(match) == 0:
        return None
    from localizers.hough import _track_kernels as tk  # numba: loaded on first use only

    check_shape("prior", np.asarray(prior), (3,))
    if int(np.max(match.obs)) >= len(lines) or int(np.max(match.ref)) >= ref.n_lines:
        raise ValueError("the match names a line that is not there")
    c_match = (np.asarray(match.obs, dtype=np.int64), np.asarray(match.ref, dtype=np.int64),
               np.asarray(match.flip, dtype=bool))
    d = tk.solve_kernel(kernel_arrays(ref), kernel_lines(lines), c_match,
                        np.asarray(prior, dtype=np.float64), params.args())
    return _displacement(d)


@dataclass(frozen=True, slots=True)
class PassParams:
    """The parameters of tracking's two matching passes (:func:`track_lines`): the
    coarse gate at the prior, the fine one at its result, and the displacement's.

    ``kernel_args`` holds them as the compiled passes take them (``((coarse, fine),
    solve)``), built once: the parts are frozen, and every scan passes them on."""

    coarse: MatchGate
    fine: MatchGate
    solve: SolveParams
    kernel_args: tuple[tuple[Gate, Gate], SolveArgs] = field(
        init=False, repr=False, compare=False
    )

    def __post_init__(self) -> None:
        object.__setattr__(self, "kernel_args",
                           ((self.coarse.args(), self.fine.args()), self.solve.args()))


class Passes(NamedTuple):
    """What tracking's two passes found: the match, its displacement (None without one)
    and the number of points on the matched lines."""

    match: Match
    displacement: Displacement | None
    n_on: int


class ScanTrack(NamedTuple):
    """One tracking cycle from the range points on (:func:`track_scan`).

    ``n_points`` the points within range; ``lines`` their lines (with the wall model),
    ``visible`` the segments in sight from the prior (empty without lines), ``passes`` the
    matching's result (nothing matched without two points or a line)."""

    n_points: int
    lines: Lines
    visible: BoolArray
    passes: Passes


@dataclass(frozen=True, eq=False)
class TrackingSetup:
    """What tracking keeps from one cycle to the next: the map as the kernels take it,
    the transform and its line parameters, the wall model and the gate's floor.

    Attributes
    ----------
    ref : ReferenceMap
    transform : HoughTransform
        Its vote buffer is reused: a setup is not thread-safe.
    line_params : LineParams
    line_sigma : float
        A wall's deviation from a straight line, metres (0: off): each scan line's two ends
        off by that much, so its angle variance grows by ``2 line_sigma^2 / length^2``
        (rad^2), pivoting about the middle of its inliers' extent.
    max_range : float
        Metres.
    gate_floor : ndarray, shape (3, 3)
        Added to the covariance a pass gates with.
    """

    ref: ReferenceMap
    transform: HoughTransform
    line_params: LineParams
    line_sigma: float
    max_range: float
    gate_floor: FloatArray
    map_args: MapArrays = field(init=False, repr=False)
    vis_args: tuple[FloatArray | NDArray[np.int64] | int | float, ...] = field(
        init=False, repr=False
    )
    line_args: tuple[NDArray[np.int64], FloatArray, float] = field(init=False, repr=False)
    hough_args: tuple[FloatArray, FloatArray, float, float] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        from localizers.hough.refmap import visible_arrays

        object.__setattr__(self, "map_args", kernel_arrays(self.ref))
        object.__setattr__(self, "vis_args", (*visible_arrays(self.ref), float(self.max_range)))
        # the line kernel's parameters and the transform's tables, as every scan passes
        # them (the setup's parts are not changed after it is made)
        tr = self.transform
        iprm, fprm = tr.packed_params(self.line_params)
        object.__setattr__(self, "line_args", (iprm, fprm, 2.0 * self.line_sigma**2))
        object.__setattr__(self, "hough_args",
                           (tr.cos_over_d, tr.sin_over_d, tr.d_theta, tr.d_rho))


def _passes(out: KernelPasses) -> Passes:
    """:class:`Passes` from the compiled passes' tuple, field by field."""
    obs, refs, flip, found, d, n_on = out
    match = Match(obs.astype(np.intp, copy=False), refs.astype(np.intp, copy=False), flip)
    return Passes(match, _displacement(d) if found else None, int(n_on))


def _prior(setup: TrackingSetup, x0: FloatArray, p0: FloatArray) -> tuple[FloatArray, ...]:
    return (kernel_input(x0), kernel_input(p0), setup.gate_floor)


def track_lines(
    setup: TrackingSetup,
    lines: Lines,
    points: FloatArray,
    prior: tuple[FloatArray, FloatArray],
    visible: BoolArray,
    params: PassParams,
) -> Passes:
    """Tracking's two matching passes with their pruning (compiled:
    :func:`localizers.hough._track_kernels.track_kernel`) for given lines: at the prior
    with the coarse gate, then at its result with the fine one (pruning drops the worst matched line
    while its normalized residual exceeds the gate, never the last one).

    ``lines`` and ``points`` (N, 2, the points in range) are in the ``base`` frame,
    ``prior`` the pose (3,) and its covariance (3, 3) in the ``field`` frame, ``visible``
    the segments in sight from the prior."""
    from localizers.hough import _track_kernels as tk  # numba: loaded on first use only

    gates, solve = params.kernel_args
    out = tk.track_kernel(setup.map_args, kernel_lines(lines), kernel_input(points),
                          _prior(setup, *prior), np.asarray(visible, dtype=bool), gates, solve)
    return _passes(out)


def track_scan(
    setup: TrackingSetup, points: FloatArray, prior: tuple[FloatArray, FloatArray],
    params: PassParams,
) -> ScanTrack:
    """One tracking cycle in one compiled call
    (:func:`localizers.hough._track_kernels.tracking_kernel`): the points within
    ``setup.max_range``, their lines with the wall model, the segments in sight from the
    prior and :func:`track_lines`' passes.

    ``points`` (N, 2) is all of the scan, ``base`` frame; ``prior`` the pose (3,) and its
    covariance (3, 3), ``field`` frame, finite."""
    # numba: loaded on first use only
    import localizers.hough._kernels as hk
    import localizers.hough._track_kernels as tk

    tr = setup.transform
    pts = kernel_input(points)
    c_prior = _prior(setup, *prior)
    gates, solve = params.kernel_args
    n = len(pts)
    while True:
        out = tk.tracking_kernel(pts, setup.hough_args, tr.scratch(1, n), setup.line_args,
                                 setup.vis_args, setup.map_args, c_prior, gates, solve)
        if out[1] != hk.LINES_SCRATCH:
            break
        tr.scratch(out[2], n)  # grow the buffer for this k_rho, then vote again
    # (never LINES_NOT_FINITE: a point that is not finite is not in range)
    n_points, _, _, lines, visible, passes = out
    return ScanTrack(int(n_points), Lines(*lines), visible, _passes(passes))
