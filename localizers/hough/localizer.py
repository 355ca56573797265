"""The Hough map-matching localizer (Iocchi & Nardi, section 3): the ``hough`` backend.

Each cycle it takes the cycle's ``range_points`` records, brings every point to the robot
frame at the cycle's time with ``motion_to_cycle``, finds the scan's lines
(:mod:`localizers.hough.transform`) and matches them with the map: around the prior in
``track`` mode (:mod:`localizers.hough.tracking`), over the whole map in ``global`` mode
(:mod:`localizers.hough.global_search`). See
docs/hough.md for the method and the parameters.

Report quality figures (``Report.quality``)
-------------------------------------------
``points`` (int), ``lines`` (scan lines found), ``matched`` (lines matched to the map),
``inliers`` (points on matched lines), ``residual_m`` (RMS distance residual of the matched
lines at the result), ``correction_m`` / ``correction_deg`` (size of the change from the
prior), ``ambiguous`` (bool), ``observable`` (``"x,y,theta"``, or ``"normal,theta"`` with
only parallel lines), ``normal_x`` / ``normal_y`` (that normal, ``field`` frame),
``candidates`` (global mode), ``score`` (global mode: fraction of points explained),
``weak`` (true: the scan had no line of ``min_votes`` votes, these lines come from the
search down to ``min_votes_weak``), ``time_ms``.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Sequence
from dataclasses import replace
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from fusion.geometry import inverse, transform_points, wrap_angle
from fusion.types import (
    Constraint,
    FieldMap,
    FloatArray,
    Pose,
    QualityValue,
    RangePointsRecord,
    Report,
    ReportStatus,
    read_only,
)
from localizers.base import LocalizerInput, backend_entry
from localizers.hough._kernel_args import kernel_input
from localizers.hough.config import HoughConfig
from localizers.hough.global_search import (
    Candidate,
    PairParams,
    distinct_pose,
    global_candidates,
)
from localizers.hough.noise import (
    MEDIAN_CHI2_1,
    RangeNoise,
    RangeNoiseParams,
    RangeNoiseState,
    frame_scale,
)
from localizers.hough.refine import (
    PointErrors,
    Refinement,
    SegmentField,
    explained_count,
    refine_pose,
    refinement_cov,
    segment_field,
)
from localizers.hough.refmap import build_reference, visible_segments
from localizers.hough.reports import (
    QUALITY,
    UNRANKED,
    Ranked,
    correction,
    evidence_of,
    few_points_report,
    no_lines_report,
    none_report,
    points_on,
    unmatched_report,
)
from localizers.hough.scoring import (
    SCORE_GRID_SEGMENTS,
    NearGrid,
    coarse_scores_at,
    near_grid,
    score_poses_on_grids,
)
from localizers.hough.tracking import (
    Displacement,
    MatchGate,
    Passes,
    PassParams,
    ScanTrack,
    SolveParams,
    TrackingSetup,
    track_lines,
    track_scan,
    vote_heading,
)
from localizers.hough.transform import HoughTransform, LineParams, Lines, find_lines

__all__ = ["HoughBackend", "HoughConfig", "HoughLocalizer"]


HEADING_VOTE_PEAKS = 3
"""Most heading-vote corrections tracked from (:func:`~localizers.hough.tracking.vote_heading`)."""

HEADING_VOTE_SIGMAS = 3.0
"""The heading vote (``heading_vote_sigma_deg``) tries corrections within this many of the
prior's heading standard deviations (at most 90 degrees), and pairs a scan line with a map
line whose distance is within this many standard deviations of it."""

HEADING_PRIOR_SIGMAS = 3.0
"""Global matching at a heading prior keeps the poses within this many of its standard
deviations (at most 90 degrees)."""

HEADING_PRIOR_CANDIDATES = 2
"""Most candidates at a heading prior reported besides the best-scoring ones."""

SAME_START_DEG = 0.5
"""The point refinement starts once from the line fix, not also from the prior, when the
two are within ``refine_inlier_m`` and this many degrees."""

REFINE_MAX_POSITION_VAR = 1.0
"""A point refinement (``refine``) whose x or y variance exceeds this (m^2) observes too
little of the position (a corridor without a cross wall in view): the line match's report
stands."""

REFINE_AUTO_MIN_SCALES = 5
"""``refine: auto`` refines once the shared range scale error has been learnt from at least
this many fixes (those whose points constrain the scale)."""

REFINE_MIN_RMS_M = 0.005
"""A point's error floor (metres) in a refinement's covariance before the range noise has
been learned, when the refinement's own inlier RMS stands for it."""


EXPLAINED_NEAR_M = 0.5
EXPLAINED_NEAR_DEG = 45.0
"""``Report.explained`` counts the points explained at the reported pose too when it lies
within these of the prior (a prior 30-40 deg off after an in-place turn between sparse
scans is still the right track); a fix farther away does not speak for the estimate."""


NOISE_POINTS = 64
"""At most this many of a fix's points (every k-th) give its residuals: the fix's residual
scale is a median, settled well before that."""

NOISE_LEARN_EVERY = 4
"""Once the range-noise model holds ``range_noise_window`` learning fixes, one full fix in
this many teaches it (each bin's memory is then 200 fixes, 7-20 s of scans at 10-30 Hz);
before that, every full fix does: each fix's covariance is judged against the model, and
one learned from a handful of fixes can put its point noise at the 2 mm floor (every
frame's residuals then look several times too large). One in two learns about 4 % better
on the tuning logs (docs/hough.md) at twice the learning's cost."""

NOISE_MIN_PAIRS = 12
"""Fewer points paired with a map segment at the fix: its covariance is kept as the lines
give it and nothing is learned."""

class LineFix(NamedTuple):
    """The line match of a tracking cycle, before its report: the priors the heading vote
    turned (``field`` frame; none without the vote) and either the report of a cycle
    without a match (``report``) or the match's displacement with what its report is
    made of (the lines matched and the points on them, the prior's ``x, y, theta`` and
    the quality figures so far): :meth:`HoughLocalizer._finish` makes the report once
    the noise step has scaled the displacement's covariance."""

    report: Report | None
    turned: Sequence[FloatArray] = ()
    displacement: Displacement | None = None
    counts: tuple[int, int] = (0, 0)
    prior_xyt: Sequence[float] = ()
    quality: dict[str, QualityValue] | None = None


ResidualField = tuple[NDArray[np.int32], FloatArray, float, float, FloatArray, FloatArray]
"""The nearest-segment grid as the residuals' kernel takes it: ``(index, origin, res, reach,
start, normal)``."""

class Residuals(NamedTuple):
    """A fix's residuals (:meth:`HoughLocalizer._residuals`): each pair's signed distance
    (M,), the point's range (M,), the segment's normal (M, 2) and the point's offset from
    the robot (M, 2), ``field`` frame, metres; and the upper median of ``(d /
    sigma(r))^2`` (NaN without pairs or a model)."""

    d: FloatArray
    ranges: FloatArray
    normal: FloatArray
    offset: FloatArray
    median_z2: float


# the constraints' ``angular`` flags, shared by every report (read-only)
_ANGULAR_FULL = read_only(np.array([False, False, True]))
_ANGULAR_PARTIAL = read_only(np.array([False, True]))

class HoughLocalizer:
    """Hough map matching for one map (implements :class:`localizers.base.Localizer`).

    Parameters
    ----------
    name : str
        Its name in the robot configuration (the reports' ``source``).
    config : HoughConfig
    field_map : FieldMap
    """

    def __init__(self, name: str, config: HoughConfig, field_map: FieldMap) -> None:
        self.name = name
        self.config = config
        self.ref = build_reference(
            field_map,
            # the reference pairs global matching pairs scan lines with (hypotheses)
            min_pair_angle=PairParams().min_pair_angle,
            merge_angle=math.radians(config.merge_angle_deg),
            merge_distance=config.merge_distance_m,
        )
        self.transform = HoughTransform(math.radians(config.d_theta_deg), config.d_rho_m)
        c = config
        self.line_params = LineParams(
            c.min_votes, c.min_relative, c.nms_radius, c.max_peaks, c.point_sigma_m,
            c.gate_sigmas, c.iterations, c.min_inliers, c.min_line_length_m, c.max_shared,
            c.max_gap_m, c.min_run,
        )
        self._grid: NearGrid | None = None
        self._segment_field: SegmentField | None = None
        self._residual_args: ResidualField | None = None
        # refine: auto refines only once the noise is learnt; its kernels are loaded on
        # the first frame all the same, so that a warm-up (a few frames) loads them
        self._refine_loaded = config.refine is False
        if config.refine is not False:  # built here, not in the first cycle (tens of ms)
            self._refine_field()
        fl = config.gate_floor_m**2
        self.tracking = TrackingSetup(
            self.ref, self.transform, self.line_params, c.line_sigma_m, c.max_range_m,
            np.diag([fl, fl, math.radians(config.gate_floor_deg) ** 2]),
        )
        self.weak_tracking = (
            replace(self.tracking, line_params=replace(self.line_params,
                                                       min_votes=c.min_votes_weak))
            if c.min_votes_weak < c.min_votes else None)
        self.range_noise = RangeNoise(RangeNoiseParams(
            window=c.range_noise_window, prior_rel=c.range_sigma_rel,
            prior_fixes=c.range_noise_prior_fixes, max_rel=c.range_noise_max_rel,
        ))
        self._range_rel = -1.0
        self._full_fixes = 0  # full fixes since the reset (one in NOISE_LEARN_EVERY learns)
        self._match_gates = self._gates()
        self._pass_params = self._passes_at(c.range_sigma_rel)
        self._set_range_rel(c.range_sigma_rel)

    def _gates(self) -> tuple[MatchGate, MatchGate]:
        """Tracking's coarse and fine gates (they do not change with the learned noise)."""
        c = self.config
        common = {
            "gate_chi2": c.gate_chi2,
            "map_sigma": c.map_sigma_m,
            "map_sigma_ang": math.radians(c.map_sigma_deg),
            "max_angle_diff": math.radians(c.max_angle_diff_deg),
        }
        return (
            MatchGate(extent_margin=c.extent_margin_m, min_on_extent=c.min_on_extent, **common),
            MatchGate(extent_margin=c.extent_margin_fine_m, min_on_extent=c.min_on_extent_fine,
                      **common),
        )

    def _passes_at(self, rel: float) -> PassParams:
        """Tracking's pass parameters with the shared scale error ``rel`` of a scan's
        ranges."""
        c = self.config
        return PassParams(
            *self._match_gates,
            SolveParams(math.radians(c.min_cross_angle_deg), c.map_sigma_m, rel,
                        math.radians(c.map_sigma_deg), c.range_scale == "joint",
                        c.range_scale_info_cap),
        )

    def _set_range_rel(self, rel: float) -> None:
        """The shared scale error of a scan's ranges the displacement's covariance takes
        (``range_sigma_rel`` fixed, or :class:`RangeNoise`'s learned one)."""
        if rel == self._range_rel:
            return
        self._range_rel = rel
        self._pass_params = self._passes_at(rel)

    @property
    def noise(self) -> RangeNoiseState:
        """What the localizer has learned of its range sensor's noise (docs/hough.md,
        "Noise from the data")."""
        return self.range_noise.state()

    def reset(self) -> None:
        """Forget the learned range noise (back to the robot file's prior); nothing else is
        kept between cycles (the coarse-scoring grid is a cache of the map)."""
        self.range_noise.reset()
        self._full_fixes = 0
        self._set_range_rel(self.config.range_sigma_rel)

    def _near_grid(self) -> NearGrid | None:
        """The map's :class:`~localizers.hough.scoring.NearGrid` for the coarse scoring of
        global matching, built on first use, for maps of more than ``SCORE_GRID_SEGMENTS``
        segments (smaller maps are scored exactly, segment by segment)."""
        if len(self.ref.seg_alpha) <= SCORE_GRID_SEGMENTS:
            return None
        if self._grid is None:
            self._grid = near_grid(self.ref, self.config.global_coarse_tol_m)
        return self._grid

    # ------------------------------------------------------------------ inputs

    @staticmethod
    def gather(inp: LocalizerInput) -> FloatArray:
        """The cycle's range points in the robot frame at the cycle's time, shape (N, 2).

        A record stamped ``t`` is moved by ``inverse(motion_to_cycle(t))``, the pose of
        ``base(t)`` in ``base(cycle.t)``. Non-finite points are kept: :meth:`usable`, which
        tracking and global matching both apply, drops them with those out of range. The
        result may be the record's own array (one record): read it, do not write it.
        """
        parts: list[FloatArray] = []
        for rec in inp.cycle.records:
            if not isinstance(rec, RangePointsRecord) or len(rec.points) == 0:
                continue
            pts = np.asarray(rec.points, dtype=np.float64).reshape(-1, 2)
            if rec.t != inp.cycle.t:
                pts = transform_points(inverse(inp.motion_to_cycle(rec.t)), pts)
            parts.append(pts)
        if not parts:
            return np.zeros((0, 2))
        return parts[0] if len(parts) == 1 else np.vstack(parts)

    def update(self, inp: LocalizerInput) -> Report:
        """One cycle: ``track`` around ``inp.prior`` or ``global`` search."""
        pts = self.gather(inp)
        if len(pts) == 0:
            # a cycle of odometry only (most cycles of a log with odometry at 10-20 Hz
            # and scans every 1-5 s): nothing to match, nor to refine
            return few_points_report(self.name, inp.cycle.t, time.perf_counter(), {"points": 0})
        if inp.mode == "global":
            return self.search(pts, inp.cycle.t, heading_prior=inp.heading_prior)
        return self.track(pts, inp.prior.pose.to_array(), np.asarray(inp.prior.cov), inp.cycle.t)

    # ------------------------------------------------------------------ steps

    def lines(self, points: FloatArray) -> Lines:
        """The scan's refined lines, ``base`` frame
        (:func:`localizers.hough.transform.find_lines`)."""
        return find_lines(points, self.transform, self.line_params)

    def usable(self, points: FloatArray) -> FloatArray:
        """The points within ``max_range_m`` of the sensor (``base`` frame, (N, 2)): ``points``
        itself when all are (read it, do not write it). A point that is not finite is not
        within range."""
        r = self.config.max_range_m
        near = np.einsum("nk,nk->n", points, points) <= r * r
        # the usual case: no copy (the result is then ``points`` itself); count_nonzero is
        # near.all() without its Python wrapper
        if np.count_nonzero(near) == len(near):
            return points
        return np.asarray(points[near])

    def track(
        self, points: FloatArray, prior: FloatArray, prior_cov: FloatArray, t: float
    ) -> Report:
        """Small-error matching around a prior (the paper's first strategy), then, with
        ``refine``, the point refinement of its result (:meth:`refine`).

        Parameters
        ----------
        points : ndarray, shape (N, 2)
            Range points, ``base`` frame at time ``t``, metres.
        prior : ndarray, shape (3,)
            Prior robot pose, ``field`` frame, metres and radians.
        prior_cov : ndarray, shape (3, 3)
            Its covariance (m^2, rad^2).
        t : float
            The cycle's time, seconds.

        Returns
        -------
        Report
            ``POSE``, ``PARTIAL`` (parallel lines only) or ``NONE`` with a reason.
        """
        t0 = time.perf_counter()
        c = self.config
        # in the kernels' form once, for every step below (a read-only scan is copied here)
        points = kernel_input(np.asarray(points, dtype=np.float64).reshape(-1, 2))
        fix = self._track_lines(points, prior, prior_cov, t, t0)
        rep, disp = fix.report, fix.displacement
        # the explained fraction goes into the report as it is made, unless the
        # refinement makes another report after it
        refining = self.refining()
        explain = c.explained_tol_m > 0.0 and (c.explain is True
                                                or (c.explain == "auto" and refining))
        if not self._refine_loaded and not refining and bool(np.all(np.isfinite(prior))):
            self._refine_loaded = True
            self.compile_refinement(points, prior)
        if rep is None:
            assert disp is not None
            assert fix.quality is not None
            fix_pose = _wrapped(disp.pose)
            if c.range_noise == "learned":
                disp = self._noise_step(points, disp, fix_pose)
            explained = (self._explained_at(points, prior, fix_pose if disp.full else None)
                         if explain and not refining else None)
            rep = self._finish(disp, fix.counts, fix.prior_xyt, t, t0, fix.quality,
                               explained=explained)
            explain = explain and refining
        if refining:
            rep = self.refine(rep, points, prior, t0, fix.turned)
        if explain:
            rep = replace(rep, explained=self.explained(points, prior, rep))
        return rep

    def refining(self) -> bool:
        """Whether this cycle's tracking fix is refined with the range points
        (:meth:`refine`): ``refine`` true, or ``auto`` with the learned shared scale error
        of a frame's ranges (:attr:`RangeNoise.rel`) at most ``refine_auto_max_scale``
        once :data:`REFINE_AUTO_MIN_SCALES` fixes have taught it (the data decide, not
        the robot file's prior; with ``range_noise: fixed`` nothing is learnt and ``auto``
        does not refine). The refinement takes each point's error as its own; a frame
        whose ranges share a scale error of several per cent (a camera's ground
        projection) is matched by its lines, whose fit solves that scale with the pose."""
        c = self.config
        if c.refine == "auto":
            noise = self.range_noise
            return (noise.scales >= REFINE_AUTO_MIN_SCALES
                    and noise.rel <= c.refine_auto_max_scale)
        return c.refine

    def explained(self, points: FloatArray, prior: FloatArray, rep: Report) -> float | None:
        """The fraction of the usable ``points`` (``base`` frame) within
        ``explained_tol_m`` of a map segment at ``prior`` or at ``rep``'s pose (when within
        :data:`EXPLAINED_NEAR_M` / :data:`EXPLAINED_NEAR_DEG` of it), whichever explains
        more (None without two usable points or a finite prior). A tracked
        robot's scans are explained at its estimate, up to the clutter the map does not
        hold; a prior a metre off explains only the points that happen to lie near
        another segment."""
        full = rep.status is ReportStatus.POSE and rep.pose is not None
        return self._explained_at(points, prior,
                                  rep.pose.to_array() if full and rep.pose else None)

    def _explained_at(self, points: FloatArray, prior: FloatArray,
                      fix: FloatArray | None) -> float | None:
        """:meth:`explained` with the report's pose ``fix`` (``field`` frame, (3,), heading
        wrapped) when the report is a full fix, else None."""
        c = self.config
        pts = self.usable(np.asarray(points, dtype=np.float64).reshape(-1, 2))
        x0 = np.asarray(prior, dtype=np.float64).reshape(3)
        if len(pts) < 2 or not all(map(math.isfinite, x0.tolist())):
            return None
        field = self._refine_field()
        best = explained_count(field, pts, x0, c.explained_tol_m)
        if fix is not None:
            apart = correction(fix.tolist(), x0.tolist())
            # only a fix near the estimate speaks for it: one far away (which the EKF
            # refuses) says the estimate is wrong, however well it explains the scan
            if (apart["correction_m"] <= EXPLAINED_NEAR_M
                    and apart["correction_deg"] <= EXPLAINED_NEAR_DEG):
                best = max(best, explained_count(field, pts, fix, c.explained_tol_m))
        return best / len(pts)

    def _noise_step(self, points: FloatArray, disp: Displacement,
                    fix_pose: FloatArray) -> Displacement:
        """The fix's covariance scaled by the residuals it shows, and the range-noise model
        updated from them (docs/hough.md, "Noise from the data"): ``disp`` with its
        ``cov`` and ``R`` scaled (``disp`` itself when they are not), at the fix's pose
        ``fix_pose`` (``field`` frame, (3,), the displacement's pose with its heading
        wrapped, as its report has it).

        The points (``base`` frame, every k-th of at most :data:`NOISE_POINTS`) are paired
        with their nearest map segment at the fix (within the nearest-segment grid's
        reach). Their robust variance factor, ``median((d / sigma(r))^2) / median(chi2_1)``
        with ``sigma(r)`` the model's standard deviation at each point's range, bounded by
        ``residual_scale_floor`` and ``residual_scale_cap``, scales the lines' own part of
        the covariance and of the constraint's ``R``
        (:meth:`~localizers.hough.tracking.Displacement.residual_scaled`): a frame whose
        points sit farther from the walls than the sensor's learned noise says (a wall
        that is not where the map has it, an occluder taken for one) weighs less. The
        shared scale error's part stays as the model gives it: more residual does not make
        the frame's scale error more likely to be large. Every full fix until the model
        holds ``range_noise_window`` of them, then one in :data:`NOISE_LEARN_EVERY`, teaches
        the model; the next fix's shared scale error is the model's. Where the fix solved
        the frame's scale with the pose (``range_scale: joint``), the residuals are those
        of the points with that scale taken out (what the fix says they are), and the scale
        the model learns is the fix's times the one fitted to those residuals. ``points``
        are (N, 2) ``float64``, as :meth:`track` makes them."""
        noise = self.range_noise
        s_fix = disp.scale_fit.estimate
        if s_fix != 0.0:
            points = points / (1.0 + s_fix)
        res = self._residuals(points, fix_pose)
        if len(res.d) < NOISE_MIN_PAIRS:
            return disp
        out = disp
        if math.isfinite(noise.constant_m):
            f = self._residual_factor(res)
            if f != 1.0:
                cov, r_new = disp.residual_scaled(f)
                out = replace(disp, cov=read_only(cov), R=read_only(r_new))
        if disp.full:
            self._full_fixes += 1
        # every full fix until the model holds a window of them, then one in a few
        if disp.full and (
                noise.fixes < noise.params.window
                or self._full_fixes % NOISE_LEARN_EVERY == 1):
            _learn(noise, res, s_fix)
            self._set_range_rel(noise.rel)
        return out

    def _track_lines(
        self, points: FloatArray, prior: FloatArray, prior_cov: FloatArray, t: float,
        t0: float,
    ) -> LineFix:
        """:meth:`track`'s line match, without the noise step and the refinement
        (``points`` as :func:`~localizers.hough._kernel_args.kernel_input` gives them): one
        compiled call from the range points on
        (:func:`~localizers.hough.tracking.track_scan`), then, with the heading vote, the
        passes from each turned prior. A match's report is left to :meth:`track`
        (:meth:`_finish`)."""
        c = self.config
        x0 = np.asarray(prior, dtype=np.float64)
        p0 = np.asarray(prior_cov, dtype=np.float64)
        # math.isfinite over Python floats: the kernel is given a finite prior only
        prior_xyt = x0.ravel().tolist()
        quality: dict[str, QualityValue]
        if not all(map(math.isfinite, prior_xyt + p0.ravel().tolist())):
            quality = {"points": len(self.usable(points))}
            if len(self.usable(points)) < 2:
                return LineFix(few_points_report(self.name, t, t0, quality))
            return LineFix(none_report(self.name, t, "the prior is not finite", quality))
        scan = track_scan(self.tracking, points, (x0, p0), self._pass_params)
        quality = {"points": scan.n_points}
        if scan.n_points < 2:
            return LineFix(few_points_report(self.name, t, t0, quality))
        if len(scan.lines) == 0 and self.weak_tracking is not None:
            # no line reaches min_votes: the weak ones may support the estimate (never
            # contradict it: unmatched_report)
            scan = track_scan(self.weak_tracking, points, (x0, p0), self._pass_params)
            if len(scan.lines) > 0:
                quality["weak"] = True
        quality["lines"] = len(scan.lines)
        if len(scan.lines) == 0:
            return LineFix(no_lines_report(self.name, t, t0, quality))
        passes, turned = scan.passes, list[FloatArray]()
        sigma = math.radians(c.heading_vote_sigma_deg)
        if sigma > 0.0 and float(p0[2, 2]) > sigma * sigma:
            passes, turned = self._heading_first(scan, self.usable(points), x0, p0)
        disp = passes.displacement
        if disp is None:
            return LineFix(unmatched_report(self.name, t, t0, quality), turned)
        return LineFix(None, turned, disp, (len(passes.match), passes.n_on), prior_xyt, quality)

    def _residual_factor(self, res: Residuals) -> float:
        """How much larger than the learned range noise a frame's residuals are: the robust
        variance factor ``median((d / sigma(r))^2) / median(chi2_1)``, within
        ``residual_scale_floor`` and ``residual_scale_cap``."""
        c = self.config
        return min(max(res.median_z2 / MEDIAN_CHI2_1, c.residual_scale_floor),
                   c.residual_scale_cap)

    def _residuals(self, points: FloatArray, pose: FloatArray) -> Residuals:
        """The residuals of ``points`` (``base`` frame, (N, 2) ``float64``, every k-th of at most
        :data:`NOISE_POINTS`, those within ``max_range_m``) at ``pose`` (``field`` frame)
        and the upper median of their squares over the model's variance
        (:func:`~localizers.hough._point_kernels.residual_kernel`)."""
        import localizers.hough._point_kernels as pk  # numba: on first use

        pts = kernel_input(points)
        noise = self.range_noise
        d, ranges, n, q, med = pk.residual_kernel(
            self._residual_field(), pts, kernel_input(pose), self.config.max_range_m,
            max(1, -(-len(pts) // NOISE_POINTS)), (noise.constant_m, noise.growth),
        )
        return Residuals(d, ranges, n, q, float(med))

    def _residual_field(self) -> ResidualField:
        """The nearest-segment grid as :func:`~localizers.hough._point_kernels.residual_kernel`
        takes it, built on first use."""
        if self._residual_args is None:
            f = self._refine_field()
            self._residual_args = (f.index, f.origin, float(f.res), float(f.reach), f.start,
                                   f.normal)
        return self._residual_args

    def _refine_field(self) -> SegmentField:
        """The map's nearest-segment grid for :meth:`refine`, built on first use."""
        if self._segment_field is None:
            c = self.config
            fm = self.ref.field_map
            self._segment_field = segment_field(
                fm.seg_start, fm.seg_end, max(c.refine_schedule_m), c.refine_cell_m
            )
        return self._segment_field

    def refine(
        self,
        rep: Report,
        points: FloatArray,
        prior: FloatArray,
        t0: float,
        turned: Sequence[FloatArray] = (),
    ) -> Report:
        """``rep`` (the line match of :meth:`track` from ``prior``) refined with every range
        point near a map segment (``refine``; see :class:`HoughConfig`).

        Parameters
        ----------
        rep : Report
            The line match's report.
        points : ndarray, shape (N, 2)
            The cycle's range points, ``base`` frame, metres (those beyond ``max_range_m``
            are not used).
        prior : ndarray, shape (3,)
            The prior robot pose, ``field`` frame, metres and radians.
        t0 : float
            ``time.perf_counter()`` at the start of the cycle (for ``time_ms``).
        turned : sequence of ndarray, shape (3,)
            More starts: the priors the heading vote turned (``field`` frame). A prior
            30-40 deg off after an in-place turn is too far for the refinement to start
            from, and the vote may find the turn without a full line fix.

        Returns
        -------
        Report
            A ``POSE`` report at the refined pose; ``rep`` itself (with ``refined`` False)
            when no start gives ``refine_min_inliers`` inliers or the position is not
            observed.
        """
        c = self.config
        x0 = np.asarray(prior, dtype=np.float64).reshape(3)
        pts = self.usable(np.asarray(points, dtype=np.float64).reshape(-1, 2))
        field = self._refine_field()
        starts = [x0, *turned]
        if rep.pose is not None:
            fix = rep.pose.to_array()
            apart = correction(fix.tolist(), x0.tolist())
            if (apart["correction_m"] <= c.refine_inlier_m
                    and apart["correction_deg"] <= SAME_START_DEG):
                starts = [fix, *turned]  # the prior is as good a start as the fix: once
            else:
                starts = [fix, *starts]
        starts = [s for s in starts if all(map(math.isfinite, s.tolist()))]
        best = None
        for start in starts:
            r = refine_pose(
                field, pts, start, c.refine_schedule_m, c.refine_huber_m, c.refine_inlier_m,
            )
            if r is not None and (best is None or r.inliers > best.inliers):
                best = r
        quality = dict(rep.quality)
        quality["refined"] = False
        quality["refine_inliers"] = 0 if best is None else best.inliers
        cov = None
        if best is not None and best.inliers >= c.refine_min_inliers:
            cov = self._refined_cov(best, pts)
        if (
            best is None
            or cov is None
            or not np.all(np.isfinite(cov))
            or max(float(cov[0, 0]), float(cov[1, 1])) > REFINE_MAX_POSITION_VAR
        ):
            quality["time_ms"] = 1e3 * (time.perf_counter() - t0)
            return replace(rep, quality=quality)
        px, py, pth = best.pose.tolist()
        quality.update(correction((px, py, pth), x0.tolist()))
        quality.pop("normal_x", None)  # the line match's partial normal: not this fix's
        quality.pop("normal_y", None)
        quality.update(
            {
                "refined": True,
                "observable": "x,y,theta",
                "time_ms": 1e3 * (time.perf_counter() - t0),
            }
        )
        return Report(
            self.name, rep.t, ReportStatus.POSE, pose=Pose(px, py, pth),
            cov=cov, quality=quality,
            reason="the line match refined with the range points near the map's segments",
            evidence=rep.evidence,
        )

    def _refined_cov(self, best: Refinement, pts: FloatArray) -> FloatArray | None:
        """The covariance of the refined pose ``best`` of the usable points ``pts``: with
        ``refine_sigma_m`` that point sigma times ``inv(J^T W J)``; otherwise the sandwich
        of :func:`~localizers.hough.refine.refinement_cov` with each point's error the
        learned range noise's scaled by the frame's residuals at ``best`` (as the line
        match's covariance is; before the noise has any data, the refinement's own inlier
        RMS), each reference line's ``map_sigma_m`` (the collinear segments of a wall
        share one offset, as in the line match) and the frame's learned range scale error.
        None when a direction is not observed at all."""
        c = self.config
        if c.refine_sigma_m is not None:
            try:
                return np.asarray(c.refine_sigma_m**2 * np.linalg.inv(best.information),
                                  dtype=np.float64)
            except np.linalg.LinAlgError:
                return None
        noise = self.range_noise
        res = self._residuals(pts, best.pose) if math.isfinite(noise.constant_m) else None
        if res is not None and len(res.d) >= NOISE_MIN_PAIRS:
            # the frame's own residuals against the learned noise, as for the line match
            f = math.sqrt(self._residual_factor(res))
            const, growth = f * noise.constant_m, f * noise.growth
        else:
            const, growth = max(best.rms, REFINE_MIN_RMS_M), 0.0
        errors = PointErrors(const, growth, c.map_sigma_m, noise.rel)
        return refinement_cov(self._refine_field(), pts, best.pose,
                              c.refine_schedule_m[-1], c.refine_huber_m, errors,
                              self.ref.seg_line)

    def _heading_first(
        self, scan: ScanTrack, points: FloatArray, x0: FloatArray, p0: FloatArray
    ) -> tuple[Passes, list[FloatArray]]:
        """The passes of :meth:`track` again from the prior turned by each of the heading
        vote's corrections (:func:`~localizers.hough.tracking.vote_heading`, at most
        ``HEADING_VOTE_PEAKS``, those beyond ``heading_vote_tol_deg``).

        Parameters
        ----------
        scan : ScanTrack
            The cycle from the prior: the scan's lines (``base`` frame), the segments in
            sight from the prior's position and the passes' result.
        points : ndarray, shape (N, 2)
            The scan's points in range, ``base`` frame, metres.
        x0 : ndarray, shape (3,)
            Prior pose, ``field`` frame, metres and radians.
        p0 : ndarray, shape (3, 3)
            Its covariance (m^2, rad^2). The turned prior's passes gate with it, its
            heading's standard deviation (and correlations) scaled down to the vote's
            tolerance (the vote has fixed the heading that well).

        Returns
        -------
        Passes, list of ndarray
            A turned prior's result when it is a full fix (``x, y, theta``: one direction
            of lines fits a wrong turn as well as the right one) that puts more points on
            matched lines than the prior's and than the other turns, else the prior's;
            and the turned priors tracked from (shape (3,) each, ``field`` frame).
        """
        c = self.config
        lines, vis = scan.lines, scan.visible
        tol = math.radians(c.heading_vote_tol_deg)
        half = HEADING_VOTE_SIGMAS * math.sqrt(float(p0[2, 2]))
        floor = self.tracking.gate_floor
        peaks = vote_heading(
            self.ref, lines, x0, p0[:2, :2] + floor[:2, :2], vis, half, tol,
            HEADING_VOTE_SIGMAS, c.map_sigma_m, HEADING_VOTE_PEAKS,
        )
        best = scan.passes
        best_n = -1 if best.displacement is None else best.n_on
        # the turned prior's heading is known to the vote's tolerance: its standard
        # deviation (and its correlations) scaled down to that for the passes' gates
        f = np.ones(3)
        f[2] = min(1.0, tol / math.sqrt(float(p0[2, 2])))
        p1 = p0 * np.outer(f, f)
        turned: list[FloatArray] = []
        for corr, _ in peaks:
            if abs(corr) <= tol:  # the prior's heading: tracked already
                continue
            x1 = x0.copy()
            x1[2] = wrap_angle(float(x0[2]) + corr)
            turned.append(x1)
            got = track_lines(self.tracking, lines, points, (x1, p1), vis, self._pass_params)
            d = got.displacement
            if d is None or not d.full:  # one direction of lines fits any turn
                continue
            if got.n_on > best_n:
                best, best_n = got, got.n_on
        return best._replace(n_on=max(best_n, 0)), turned

    def compile_passes(self, points: FloatArray, prior: FloatArray, prior_cov: FloatArray) -> None:
        """Load or compile every compiled kernel of tracking but the line kernel and the
        point refinement (:meth:`compile_refinement`): the matching passes and the
        visibility.

        The passes are compiled for the types the fused tracking kernel gives them (the
        values do not matter to the compilation: no line is given), so the line kernel is
        neither called nor compiled here. ``fusion warmup`` runs this in a second process
        while the first compiles the line kernel, so that the two halves of the
        compilation overlap. Nothing is kept: the localizer's state is unchanged.

        Parameters
        ----------
        points : ndarray, shape (N, 2)
            A scan, ``base`` frame, metres.
        prior : ndarray, shape (3,)
            The pose it was seen from, ``field`` frame.
        prior_cov : ndarray, shape (3, 3)
            The prior's covariance.
        """
        c = self.config
        pts = kernel_input(self.usable(np.asarray(points, dtype=np.float64).reshape(-1, 2)))
        x0, p0 = kernel_input(prior), kernel_input(prior_cov)
        # the passes first (the larger half), the visibility kernel after them
        no_vis = np.zeros(len(self.ref.seg_alpha), dtype=bool)
        track_lines(self.tracking, Lines.empty(len(pts)), pts, (x0, p0), no_vis,
                    self._pass_params)
        visible_segments(self.ref, x0[:2], c.max_range_m)

    def compile_refinement(self, points: FloatArray, prior: FloatArray) -> None:
        """Load or compile the point refinement's kernels, a fix's residuals' and the
        range-noise learning's (on a copy of the model; ``fusion warmup`` runs this beside
        :meth:`compile_passes`, after the line kernel), ``points`` and ``prior`` as
        there. Nothing is kept."""
        c = self.config
        pts = kernel_input(self.usable(np.asarray(points, dtype=np.float64).reshape(-1, 2)))
        x0 = kernel_input(prior)
        field = self._refine_field()
        refine_pose(field, pts, x0, c.refine_schedule_m, c.refine_huber_m, c.refine_inlier_m)
        refinement_cov(field, pts, x0, c.refine_schedule_m[-1], c.refine_huber_m,
                       PointErrors(0.01, 0.0, c.map_sigma_m, 0.0), self.ref.seg_line)
        explained_count(field, pts, x0, min(max(c.refine_schedule_m), 0.05))
        _learn(copy.deepcopy(self.range_noise), self._residuals(pts, x0))

    def compile_scoring(self, points: FloatArray, prior: FloatArray) -> None:
        """Load or compile global matching's scoring kernels for maps of many segments
        (:func:`~localizers.hough.scoring.score_poses_on_grids` and the compiled coarse
        scores), on this map whatever its size: ``fusion warmup``'s shipped maps are
        small, the buildings users map are not. ``points`` and ``prior`` as in
        :meth:`compile_passes`. Nothing is kept."""
        c = self.config
        pts = kernel_input(self.usable(np.asarray(points, dtype=np.float64).reshape(-1, 2)))
        x = kernel_input(np.asarray(prior, dtype=np.float64).reshape(1, 3))
        score_poses_on_grids(self.ref, pts, x, c.global_score_tol_m)
        coarse_scores_at(self.ref, x, pts, c.global_coarse_tol_m,
                         near_grid(self.ref, c.global_coarse_tol_m))

    def _finish(
        self,
        disp: Displacement,
        counts: tuple[int, int],
        prior_xyt: Sequence[float],
        t: float,
        t0: float,
        quality: dict[str, QualityValue],
        ranked: Ranked = UNRANKED,
        explained: float | None = None,
    ) -> Report:
        """The report of a displacement from the prior ``prior_xyt`` (``field`` frame, x,
        y, theta); ``counts`` the lines matched and the points on them, ``explained`` the
        report's :attr:`~fusion.types.Report.explained`."""
        pose_xyt = disp.pose.tolist()
        nx, ny = disp.normal.tolist()
        full = disp.full
        reason = ranked.reason
        quality.update(correction(pose_xyt, prior_xyt))
        matched, inliers = counts
        quality["matched"] = matched
        quality["inliers"] = inliers
        quality["residual_m"] = disp.residual_rms
        quality["ambiguous"] = ranked.ambiguous
        quality["observable"] = "x,y,theta" if full else "normal,theta"
        quality["normal_x"] = nx
        quality["normal_y"] = ny
        fit = disp.scale_fit
        if fit.variance > 0.0:  # a tracking fix: the frame's shared range scale
            quality["range_scale"] = fit.estimate
            quality["range_scale_sd"] = math.sqrt(fit.variance)
        constraint = Constraint(disp.H, disp.z, disp.R,
                                _ANGULAR_FULL if full else _ANGULAR_PARTIAL)
        if not full and not reason:
            reason = (
                "only parallel lines in view: position observed along the normal "
                f"({nx:.3f}, {ny:.3f}) and heading only"
            )
        quality["time_ms"] = 1e3 * (time.perf_counter() - t0)
        return Report(
            self.name,
            t,
            ReportStatus.POSE if full else ReportStatus.PARTIAL,
            pose=Pose(*pose_xyt),
            cov=disp.cov,
            constraint=constraint,
            quality=quality,
            reason=reason,
            candidates=ranked.candidates,
            explained=explained,
            evidence=evidence_of(quality),
        )

    def search(
        self,
        points: FloatArray,
        t: float,
        top_k: int = 5,
        heading_prior: tuple[float, float] | None = None,
    ) -> Report:
        """Global matching (the paper's second strategy): ranked candidates, no prior.

        With a ``heading_prior`` (a compass's heading while the engine localizes
        actively) the scan is also matched at that heading, within
        ``HEADING_PRIOR_SIGMAS`` of its standard deviation
        (:func:`~localizers.hough.global_search.heading_hypotheses`: from one line on, the
        heading and a line fixing the position across it, the points and the line's ends
        the rest): the ``HEADING_PRIOR_CANDIDATES`` best of those poses that are not among
        the best-scoring ones are reported too, after them (a pose turned by 90 degrees
        may explain a view of two lines as well as the true one, which is then not among
        the ``top_k``). Without a candidate of its own (one line in view), the best at
        the heading is the report's pose.

        Parameters
        ----------
        points : ndarray, shape (N, 2)
            Range points, ``base`` frame, metres.
        t : float
            Seconds.
        top_k : int
            Candidates to report.
        heading_prior : (float, float), optional
            The heading, ``field`` frame, radians, and its standard deviation, radians.

        Returns
        -------
        Report
            ``POSE`` for the best candidate (``quality["ambiguous"]`` when another distinct
            candidate scores at least ``ambiguity_ratio`` of it; all in ``candidates``), or
            ``NONE`` with a reason.
        """
        t0 = time.perf_counter()
        c = self.config
        points = self.usable(np.asarray(points, dtype=np.float64).reshape(-1, 2))
        quality: dict[str, QualityValue] = {"points": len(points)}
        if len(points) < 2:
            return few_points_report(self.name, t, t0, quality)
        lines = self.lines(points)
        quality["lines"] = len(lines)
        # with the single-line sweep on, one line is a start: it fixes the heading and the
        # position across it, and the points the position along it; so does a heading
        # prior (with one line, the heading fixes the position across it)
        sweep_dirs = (  # the sweep is skipped on maps of many segments
            c.global_sweep_dirs if len(self.ref.seg_alpha) <= c.global_sweep_max_segments else 0
        )
        need = 1 if sweep_dirs > 0 else 2
        if len(lines) < need and (heading_prior is None or len(lines) == 0):
            quality["time_ms"] = 1e3 * (time.perf_counter() - t0)
            return none_report(
                self.name, t,
                f"global matching needs {'one line' if need == 1 else 'two lines'}, "
                f"found {len(lines)}",
                quality,
            )

        params = c.global_params(sweep_dirs)

        def candidates(prior: tuple[float, float] | None) -> list[Candidate]:
            return global_candidates(self.ref, lines, points, params, self._near_grid(), prior)

        cands: list[Candidate] = candidates(None) if (
            len(lines) >= need) else []
        extra: list[Candidate] = []
        if heading_prior is not None and math.isfinite(heading_prior[0]) and (
                math.isfinite(heading_prior[1])):
            tol = min(HEADING_PRIOR_SIGMAS * abs(float(heading_prior[1])), 0.5 * math.pi)
            found = candidates((float(heading_prior[0]), tol))
            # besides candidates of its own, only those at the heading that score as well
            # as the best (within ambiguity_ratio): the others would only compete
            floor = max(c.min_score, c.ambiguity_ratio * cands[0].score if cands else 0.0)
            best_poses = [o.pose for o in cands[: max(1, int(top_k))]]
            extra = [k for k in found if k.score >= floor and distinct_pose(best_poses, k.pose)][
                : HEADING_PRIOR_CANDIDATES]
        if (not cands or cands[0].score < c.min_score) and extra:
            cands, extra = extra, []
        quality["candidates"] = len(cands) + len(extra)
        if not cands or cands[0].score < c.min_score:
            quality["time_ms"] = 1e3 * (time.perf_counter() - t0)
            best = f"; the best explains {cands[0].score:.0%} of the points" if cands else ""
            return none_report(self.name, t, f"no pose hypothesis fits the map{best}", quality)
        best_c = cands[0]
        close = [k for k in cands[1:] if k.score >= c.ambiguity_ratio * best_c.score]
        ambiguous = bool(close)
        shown = cands[: max(1, int(top_k), 1 + len(close))] + extra
        ranked = tuple((Pose.from_array(k.pose), k.score) for k in shown)
        quality["score"] = best_c.score
        reason = (
            f"ambiguous: {len(close) + 1} candidates score within "
            f"{1.0 - c.ambiguity_ratio:.0%} of the best"
            if ambiguous
            else ""
        )
        counts = (len(best_c.match), points_on(lines, best_c.match))
        return self._finish(best_c.displacement, counts, best_c.pose[:3].tolist(), t, t0,
                            quality, Ranked(ranked, ambiguous, reason))


HoughBackend = backend_entry(
    "hough", HoughConfig, QUALITY, HoughLocalizer,
    "The ``hough`` backend: registry name, configuration model and factory.")


def _wrapped(pose: FloatArray) -> FloatArray:
    """``pose`` (3,) with its heading wrapped to ``(-pi, pi]``: the array of the
    :class:`~fusion.types.Pose` a report makes of it."""
    x, y, theta = pose.tolist()
    return np.array((x, y, wrap_angle(theta)))


def _learn(noise: RangeNoise, res: Residuals, s_fix: float = 0.0) -> None:
    """Teach the range-noise model a fix's residuals: the noise by range, and the frame's
    shared scale error where its points constrain it (``s_fix`` the scale the fix took out
    of the points the residuals are of: the frame's is ``(1 + s_fix) (1 + s) - 1``)."""
    d, n, q = res.d, res.normal, res.offset
    noise.observe(res.ranges, d)
    # d(residual)/d(x, y, theta) and d(residual)/d(scale of every range)
    jac = np.stack([n[:, 0], n[:, 1], n[:, 1] * q[:, 0] - n[:, 0] * q[:, 1]], axis=1)
    fit = frame_scale(jac, np.einsum("nk,nk->n", n, q), d, noise.params.floor_m)
    if fit is not None:
        s, var_s = fit
        noise.observe_scale((1.0 + s_fix) * (1.0 + s) - 1.0, var_s * (1.0 + s_fix) ** 2)
