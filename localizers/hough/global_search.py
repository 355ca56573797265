"""Global matching (Iocchi & Nardi, section 3.3): ranked pose candidates with no prior.

Hypotheses from pairs of scan lines and reference lines (:func:`hypotheses`), from single
lines swept along the reference lines (:func:`sweep_hypotheses`) or at a known heading
(:func:`heading_hypotheses`), scored (:mod:`localizers.hough.scoring`), refined by
tracking from each (:mod:`localizers.hough.tracking`) and, for partial fixes, moved along
their free direction to the shift that explains the scan best (:func:`search_along`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from fusion.geometry import (
    transform_points_by,
    wrap_angle,
    wrap_angle_array,
    wrap_half_turn,
)
from fusion.types import FloatArray
from localizers.hough.along import AlongParams, search_along
from localizers.hough.refmap import ReferenceMap, visible_segments
from localizers.hough.scoring import (
    NearGrid,
    coarse_scores_at,
    score_pose,
    score_poses,
)
from localizers.hough.tracking import (
    Displacement,
    Match,
    MatchGate,
    SolveParams,
    match_tracking,
    solve_displacement,
)
from localizers.hough.transform import Lines, line_difference

__all__ = [
    "CANDIDATE_MIN_DIST_M",
    "HEADING_SWEEP_DIRS",
    "SWEEP_MIN_CROSS_ANGLE",
    "Candidate",
    "GlobalParams",
    "PairParams",
    "SweepParams",
    "distinct_pose",
    "global_candidates",
    "heading_hypotheses",
    "hypotheses",
    "sweep_hypotheses",
]



def _at_heading(angles: FloatArray, heading: tuple[float, float]) -> NDArray[np.bool_]:
    """Which ``angles`` (radians, any shape) lie within ``heading``'s tolerance of its
    heading (``(heading, tolerance)``, radians), modulo a full turn."""
    return np.asarray(np.abs(wrap_angle_array(angles - heading[0])) <= heading[1])


@dataclass(frozen=True, slots=True)
class PairParams:
    """The parameters of :func:`hypotheses`: the ``max_lines`` strongest scan lines, pairs
    agreeing within ``angle_tol`` radians, at least ``min_pair_angle`` radians apart."""

    max_lines: int = 6
    angle_tol: float = math.radians(3)
    min_pair_angle: float = math.radians(15)


def hypotheses(
    ref: ReferenceMap, lines: Lines, pairs: PairParams = PairParams(), margin: float = 0.5
) -> FloatArray:
    """Pose hypotheses from pairs of non-parallel scan lines matched to reference pairs.

    For scan lines ``i, j`` (of the ``pairs.max_lines`` with most inliers) and reference
    lines ``a, b`` whose angle difference agrees within ``pairs.angle_tol``, and each of
    the two orientations of line ``i``: the heading is ``alpha_a - theta_i`` (plus
    ``pi``), the orientation of ``j`` follows, and the position solves the two distance
    equations.

    Returns
    -------
    ndarray, shape (H, 3)
        Poses in the ``field`` frame inside the map's bounds (plus ``margin`` metres).
    """
    k = min(len(lines), int(pairs.max_lines))
    if k < 2 or len(ref.pair_a) == 0:
        return np.zeros((0, 3))
    ii, jj = np.triu_indices(k, 1)
    d_obs = wrap_half_turn(lines.theta[jj] - lines.theta[ii])
    ok = np.abs(d_obs) >= pairs.min_pair_angle
    ii, jj, d_obs = ii[ok], jj[ok], d_obs[ok]
    agree = np.abs(wrap_half_turn(d_obs[:, None] - ref.pair_delta[None, :])) <= pairs.angle_tol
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

HEADING_SWEEP_DIRS = 2
"""The scan-line directions that the search at a heading prior sweeps and starts from,
whether the search without one sweeps or not (``GlobalParams.sweep.n_dirs``)."""


@dataclass(frozen=True, slots=True)
class SweepParams:
    """The parameters of :func:`sweep_hypotheses` (see there).

    Attributes
    ----------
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
    """

    n_dirs: int = 2
    tol: float = 0.05
    min_cross_angle: float = SWEEP_MIN_CROSS_ANGLE
    min_votes: int = 4
    peaks: int = 2
    margin: float = 0.5
    far_lines: bool = False
    min_rho_sep: float = 0.3
    far_peaks: int = 1


def sweep_hypotheses(
    ref: ReferenceMap,
    lines: Lines,
    points: FloatArray,
    params: SweepParams = SweepParams(),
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
    params : SweepParams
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
    p = params
    n_dirs, tol, min_cross_angle, min_votes = p.n_dirs, p.tol, p.min_cross_angle, p.min_votes
    peaks, margin, far_lines, far_peaks = p.peaks, p.margin, p.far_lines, p.far_peaks
    min_rho_sep = p.min_rho_sep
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
    pairs: PairParams = PairParams(),
    sweep: SweepParams = SweepParams(peaks=8, far_lines=True),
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
    pairs : PairParams
        The pairs of 1.
    sweep : SweepParams
        The sweep of 2.; its ``n_dirs`` directions of scan lines are used by 3. too, its
        ``margin`` (metres) bounds every source.

    Returns
    -------
    ndarray, shape (H, 3)
        Poses in the ``field`` frame inside the map's bounds (plus ``margin`` metres).
    """
    h0, tol = float(heading[0]), float(heading[1])
    if len(lines) == 0 or ref.n_lines == 0:
        return np.zeros((0, 3))
    n_dirs, margin = sweep.n_dirs, sweep.margin
    found = hypotheses(ref, lines, pairs, margin)
    found = found[_at_heading(found[:, 2], (h0, tol))]
    swept = sweep_hypotheses(ref, lines, points, sweep, heading=(h0, tol))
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
    # found and swept are inside the bounds already (hypotheses, sweep_hypotheses)
    return np.vstack([found, swept, *(_inside_bounds(ref, h, margin) for h in starts)])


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


@dataclass(frozen=True, slots=True)
class GlobalParams:
    """The parameters of :func:`global_candidates` (see there; metres and radians), built
    from the localizer's settings by :meth:`HoughConfig.global_params
    <localizers.hough.config.HoughConfig.global_params>`, where their defaults are.

    ``max_range`` is the sensor's range for the refinement's visibility; ``map_sigma`` as
    in :class:`~localizers.hough.tracking.MatchGate`; ``gate_chi2`` and ``min_on_extent``
    gate the refinement's matching, ``min_cross_angle`` its displacement. ``sweep`` is
    the single-line sweep's (:func:`sweep_hypotheses`; ``sweep.n_dirs`` 0: no sweep
    without a heading prior; with one, :func:`heading_hypotheses` sweeps
    :data:`HEADING_SWEEP_DIRS` directions). ``medium_points`` and ``medium_tol`` (the
    shortlist's second scoring) have no setting of their own."""

    max_range: float
    coarse_points: int
    coarse_tol: float
    score_tol: float
    refine: int
    pairs: PairParams
    min_cross_angle: float
    gate_chi2: float
    min_on_extent: float
    map_sigma: float
    sweep: SweepParams
    shortlist_size: int
    swap_candidates: int
    along_search: int
    along_tol: float
    medium_points: int = 90
    medium_tol: float = 0.12


def global_candidates(
    ref: ReferenceMap,
    lines: Lines,
    points: FloatArray,
    params: GlobalParams,
    grid: NearGrid | None = None,
    heading_prior: tuple[float, float] | None = None,
) -> list[Candidate]:
    """Global matching: ranked pose candidates for a scan, with no prior.

    ``grid`` (:func:`near_grid` for ``coarse_tol``) makes the coarse scoring one lookup per
    point, for maps with many segments; ``map_sigma`` as in :func:`match_tracking`.

    1. :func:`hypotheses` from pairs of scan lines and reference lines, and (with
       ``sweep.n_dirs > 0``) :func:`sweep_hypotheses` from single lines, the position
       along the line voted by the points (``sweep.peaks`` per line pair; with
       ``sweep.far_lines`` also from the farthest line parallel to each strongest one).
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
    params : GlobalParams
    grid : NearGrid, optional
    heading_prior : (float, float), optional

    Returns
    -------
    list of Candidate
        Best first, distinct (0.3 m or 10 degrees apart).
    """
    if len(points) == 0:
        return []
    p = params
    max_range, coarse_tol, score_tol, refine = p.max_range, p.coarse_tol, p.score_tol, p.refine
    gate_chi2, min_on_extent, map_sigma = p.gate_chi2, p.min_on_extent, p.map_sigma
    along_tol, swap_candidates = p.along_tol, p.swap_candidates
    if heading_prior is not None:
        hyp = heading_hypotheses(
            ref, lines, points, heading_prior, p.pairs,
            replace(p.sweep, n_dirs=HEADING_SWEEP_DIRS),
        )
    else:
        hyp = hypotheses(ref, lines, p.pairs)
        if p.sweep.n_dirs > 0:
            hyp = np.vstack([hyp, sweep_hypotheses(ref, lines, points, p.sweep)])
    if len(hyp) == 0:
        return []
    step = max(1, len(points) // max(1, int(p.coarse_points)))
    sub = points[::step]
    coarse = coarse_scores_at(ref, hyp, sub, coarse_tol, grid)
    order = np.argsort(-coarse, kind="stable")
    shortlist: list[FloatArray] = []
    for h in order:
        if len(shortlist) >= max(refine, int(p.shortlist_size)):
            break
        if distinct_pose(shortlist, hyp[h]):
            shortlist.append(hyp[h])
    # the shortlist scored again on more points, with a tolerance for the hypotheses'
    # error and the points seen through walls: the coarse score cannot tell a pose whose
    # scan crosses walls
    step_m = max(1, len(points) // max(1, int(p.medium_points)))
    medium = score_poses(ref, points[::step_m], np.array(shortlist), p.medium_tol)
    picked = [shortlist[i] for i in np.argsort(-medium, kind="stable")[:refine]]
    tight = np.diag([0.05**2, 0.05**2, math.radians(3) ** 2])
    gate = MatchGate(gate_chi2, 0.3, min_on_extent, map_sigma)
    solve = SolveParams(p.min_cross_angle, map_sigma)
    out: list[Candidate] = []
    for p0 in picked:
        pose = p0
        disp: Displacement | None = None
        match = Match(np.zeros(0, np.intp), np.zeros(0, np.intp), np.zeros(0, bool))
        best: Candidate | None = None
        partial: Candidate | None = None
        for _ in range(2):
            vis = visible_segments(ref, pose[:2], max_range)
            match = match_tracking(ref, lines, points, pose, tight, vis, gate)
            disp = solve_displacement(ref, lines, match, pose, solve)
            # a wrong correspondence (a nearby parallel wall inside the tight gate) pulls
            # the fit: while a residual fails the gate, drop a line, the one whose removal
            # leaves the fit that explains the scan best (the worst residual of a fit
            # pulled by a wrong line is often on a right one)
            while disp is not None and len(match) > 1 and float(np.max(disp.chi2)) > gate_chi2:
                best_drop: tuple[float, Match, Displacement | None] | None = None
                for j in range(len(match)):
                    keep = np.delete(np.arange(len(match)), j)
                    m_j = Match(match.obs[keep], match.ref[keep], match.flip[keep])
                    d_j = solve_displacement(ref, lines, m_j, pose, solve)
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
    elif p.along_search > 0:
        out = _search_partials(ref, points, out, score_tol, p.along_search, along_tol)
    out.sort(key=lambda cand: -cand.score)
    # an occluder a few centimetres in front of a wall gives a line parallel to the wall's,
    # often the stronger one, and the refinement matches it: for the best candidates, try
    # each matched line's parallel neighbours in its place and keep the fit that explains
    # the scan best
    for i, cand in enumerate(out[: max(0, int(swap_candidates))]):
        out[i] = _swap_parallel(ref, lines, points, cand, solve, score_tol)
    out.sort(key=lambda cand: -cand.score)
    if heading_prior is not None:
        out = [k for k in out if bool(_at_heading(np.asarray(k.pose[2]), heading_prior))]
    distinct: list[Candidate] = []
    for cand in out:
        if distinct_pose([d.pose for d in distinct], cand.pose):
            distinct.append(cand)
    return distinct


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
            opts = AlongParams(along_tol=along_tol, unique_within=unique_within)
            p_new, sc_new = search_along(ref, points, cand.pose, n, score_tol, opts, cand.score)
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
            disp.residual_rms, disp.chi2, disp.scale,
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
    solve: SolveParams,
    score_tol: float,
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
            d = solve_displacement(ref, lines, m, best.pose, solve)
            if d is None or d.full != best.displacement.full:
                continue
            sc = score_pose(ref, points, d.pose, score_tol)
            if sc > best.score:
                best = Candidate(d.pose, sc, d, m)
    return best
