"""The ``hough`` localizer's parameters, validated at the robot file's boundary."""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import Field

from localizers.base import LocalizerConfig
from localizers.hough.global_search import GlobalParams, PairParams, SweepParams

__all__ = ["HoughConfig"]


class HoughConfig(LocalizerConfig):
    """Parameters of the ``hough`` localizer (units in the names; see docs/hough.md).

    Global mode (:meth:`HoughLocalizer.search`): ``global_sweep_dirs`` scan-line
    directions each give single-line hypotheses whose position along the line is voted by
    the points, ``global_sweep_peaks`` of them per reference line. Off (0) by default: it
    is for a 360-degree laser, which often sees the cross walls only as a few points
    (``laser-office.yaml`` sets 2); a camera's narrow view is mostly one line, whose
    points fit every position along it, and the sweep's poses along the line then only
    compete with the true one (a crash on the F-2000 field was followed to a wrong pose);
    the ``global_shortlist`` best hypotheses of the coarse scoring are scored again on more
    points (with the points seen through walls) before the ``global_refine`` best are
    refined. The sweep's cost grows with map lines x segments x points: on maps of more
    than ``global_sweep_max_segments`` segments (a map built from real scans has hundreds)
    it is skipped. The ``global_swap_candidates`` best candidates try each matched scan
    line's parallel neighbours in its place (an occluder a few centimetres in front of a
    wall gives a line parallel to the wall's, often the stronger one); off (0) by default,
    3 in ``laser-office.yaml``: on a camera's few lines it changed which of several
    near-equal candidates won after a crash, not whether the right one was found.
    The ``global_along_search`` best partial candidates (only parallel lines matched) are
    moved along their lines to the shift that explains the scan best
    (:func:`~localizers.hough.along.search_along`: the walls' ends and gaps fix it); 0
    turns it off; the best run of shifts is counted within ``global_along_tol_m`` (5 cm,
    tighter than the score's tolerance: occluder points in front of a hidden wall fall
    within 6 cm of it at a wrong shift). With the sweep on, one scan line is enough to
    start global matching; without, two are needed; ``global_sweep_far_lines`` (on) also
    sweeps, per direction, the farthest parallel scan line more than 0.3 m beyond the
    strongest (occluders stand in front of walls, not behind them).

    Weak lines (tracking only): a scan none of whose cells reaches ``min_votes`` votes is
    searched again down to ``min_votes_weak`` (off when it is not below ``min_votes``).
    Its lines are matched as any others, so that they can support the estimate (a fix
    from them is judged as any fix), but matching nothing they never contradict it: a
    scan of weak lines of which none matches reports no structure
    (``MatchEvidence.found`` 0), as a scan without a line does, and the engine's lost
    tests see what they saw without them. A line's votes in its best cell are a fraction
    of its points (the ``d_rho_m`` cell is as wide as a point's noise): the lines of a
    laser's far or rough walls, a dozen to twenty points, often peak at 6-8 votes; in the
    CARMEN office logs whole stretches of scans hold no other.

    Tracking (:meth:`HoughLocalizer.track`): ``max_angle_diff_deg``
    (0: off) refuses any scan line / reference line pair whose angles differ by more than
    that at the pass's pose (the prior, then the first fix), however wide the covariances;
    ``line_sigma_m`` (0: off) gives each scan line the angle error of a wall that is not
    straight, ``2 line_sigma_m^2 / length^2``, so short lines weigh less (both in the gate
    and the fit). Both are off by default; ``carmen-laser.yaml`` sets ``line_sigma_m``
    0.02 (measured on the CARMEN logs: docs/real-data.md, section 4, items 6 and 7).
    ``heading_vote_sigma_deg`` (0: off): when the prior's heading standard deviation
    exceeds it, the heading is also found first, from the lines' angles (the paper's
    order: heading, then position; :func:`~localizers.hough.tracking.vote_heading`: the
    corrections within ``HEADING_VOTE_SIGMAS`` standard deviations that bring the most
    scan-line inliers within ``heading_vote_tol_deg`` of a map line in sight at a
    matching distance), and the usual passes run again from the prior turned by each of
    the ``HEADING_VOTE_PEAKS`` best (the same gates, with the heading's standard deviation
    scaled down to the tolerance); a turned prior's result replaces the one from the prior
    when it is a full fix that puts more points on matched lines. A prior 30-40 deg off
    (an in-place turn between scans seconds apart) is otherwise often unmatched: its
    lines' extents, checked at the prior, miss the walls'. Off by default;
    ``carmen-laser.yaml`` sets 10 (docs/real-data.md, section 4, items 8 and 9).

    ``refine`` (``true``, ``false`` or ``auto``, the default): the tracking result (or,
    with none, the prior) is refined with every range point near a map segment
    (:func:`~localizers.hough.refine.refine_pose`: Gauss-Newton on the point-to-segment
    distances, one step per entry of ``refine_schedule_m``, the pairing reach of that
    step; residuals beyond ``refine_huber_m`` weighted down). It starts from the Hough
    pose, from the prior (unless within ``refine_inlier_m`` and ``SAME_START_DEG`` of the
    Hough pose) and from the priors the heading vote turned, and keeps the result with more
    points within ``refine_inlier_m`` of their segments; with at least
    ``refine_min_inliers`` of them and the position observed (variance under
    ``REFINE_MAX_POSITION_VAR``), the report is a full fix at the refined pose. ``auto``
    refines while the learned shared scale error of a frame's ranges is at most
    ``refine_auto_max_scale`` (a laser's, 0.3-0.6 %; a camera's ground projection's is
    several per cent, and its frames are matched by their lines, whose fit solves that
    scale with the pose), once ``REFINE_AUTO_MIN_SCALES`` fixes have taught it; with
    ``range_noise: fixed`` nothing is learnt and ``auto`` does not refine
    (:meth:`HoughLocalizer.refining`).

    The refined pose's covariance is the sandwich of
    :func:`~localizers.hough.refine.refinement_cov`: each point's own error (the learned
    range noise), each wall's offset along its normal (``map_sigma_m``, shared by the
    points of the segments of one reference line: a hundred points on a wall observe it no
    better than the map places it) and the frame's learned range scale error.
    ``refine_sigma_m`` set instead gives the fixed model ``refine_sigma_m^2 inv(J^T W J)``,
    a point's effective standard deviation.
    The line match's figures (``lines``, ``matched``, ``inliers``, ``residual_m``) stay
    those of the Hough match; ``refined`` and ``refine_inliers`` say what the refinement
    did. In a cluttered room the Hough fix rests on 2-4 short lines a few degrees off their
    walls; the refinement uses all points on the walls (docs/real-data.md, section 4, item
    12). Tracking only: global matching is not refined.

    ``range_scale``: ``joint`` (the default) solves the frame's shared range scale with
    the pose of a tracking fix under the prior ``k`` (its learned standard deviation)
    (:class:`~localizers.hough.tracking.ScaleFit`): where its lines constrain the scale the
    pose is freed of it and its covariance is the joint solve's marginal, where they do
    not (a corner of two walls) it is the ``marginal`` fix: the pose-only solution with
    the scale's ``k^2 v v^T`` added to its covariance (docs/hough.md, "Noise from the
    data", point 5). ``range_scale_info_cap`` bounds the information on the scale the
    covariance takes from the lines, in units of the prior's ``1 / k^2`` (the scale's
    variance stays at least ``k^2 / (1 + cap)``; the estimate is not bounded).

    ``explain`` (``true``, ``false`` or ``auto``, the default) with ``explained_tol_m``
    (0: off): each tracking report carries ``Report.explained``, the fraction of the
    usable points within that distance of a map segment at the prior or at the reported
    pose (:meth:`HoughLocalizer.explained`); the rules read it as ``hough.explained``
    (``configs/rules/carmen.yaml`` relocalizes globally when it collapses) and the
    engine's challenger matches globally a scan explained much less than usual
    (docs/engine.md, "The challenger"). ``auto`` carries it while the fix is refined
    (``refine``: a laser's ranges, which a pose explains to centimetres); a camera's
    ground projection, with its frame's scale error and its robots and outliers, is
    explained too unevenly for the challenger (on the families' camera worlds it
    replaced good estimates: ``field`` tuning 11/12 -> 8/12).
    """

    d_theta_deg: float = Field(default=1.0, gt=0.0, le=45.0)
    d_rho_m: float = Field(default=0.02, gt=0.0, le=1.0)
    min_votes: int = Field(default=10, ge=2)
    min_votes_weak: int = Field(default=6, ge=2)
    min_relative: float = Field(default=0.05, ge=0.0, le=1.0)
    nms_radius: int = Field(default=3, ge=1, le=20)
    max_peaks: int = Field(default=40, ge=1, le=200)
    point_sigma_m: float = Field(default=0.02, gt=0.0, le=1.0)
    gate_sigmas: float = Field(default=3.0, gt=0.0, le=10.0)
    iterations: int = Field(default=6, ge=1, le=50)
    min_inliers: int = Field(default=8, ge=2)
    min_line_length_m: float = Field(default=0.2, ge=0.0)
    max_shared: float = Field(default=0.5, gt=0.0, le=1.0)
    max_gap_m: float = Field(default=0.5, gt=0.0)
    min_run: int = Field(default=5, ge=1)
    max_range_m: float = Field(default=30.0, gt=0.0)
    gate_chi2: float = Field(default=13.8, gt=0.0)
    gate_floor_m: float = Field(default=0.03, ge=0.0)
    gate_floor_deg: float = Field(default=1.0, ge=0.0)
    extent_margin_m: float = Field(default=0.3, ge=0.0)
    extent_margin_fine_m: float = Field(default=0.1, ge=0.0)
    min_on_extent: float = Field(default=0.5, ge=0.0, le=1.0)
    min_on_extent_fine: float = Field(default=0.8, ge=0.0, le=1.0)
    min_cross_angle_deg: float = Field(default=15.0, gt=0.0, lt=90.0)
    map_sigma_m: float = Field(default=0.02, ge=0.0)
    map_sigma_deg: float = Field(default=0.0, ge=0.0, le=10.0)
    line_sigma_m: float = Field(default=0.0, ge=0.0, le=1.0)
    max_angle_diff_deg: float = Field(default=0.0, ge=0.0, le=90.0)
    heading_vote_sigma_deg: float = Field(default=0.0, ge=0.0, le=90.0)
    heading_vote_tol_deg: float = Field(default=3.0, gt=0.0, le=20.0)
    refine: bool | Literal["auto"] = "auto"
    refine_auto_max_scale: float = Field(default=0.02, ge=0.0, le=0.5)
    refine_schedule_m: tuple[Annotated[float, Field(gt=0.0, le=2.0)], ...] = Field(
        default=(0.3, 0.2, 0.1, 0.1, 0.05, 0.05), min_length=1, max_length=50
    )
    refine_huber_m: float = Field(default=0.03, gt=0.0, le=1.0)
    refine_inlier_m: float = Field(default=0.05, gt=0.0, le=1.0)
    refine_min_inliers: int = Field(default=40, ge=3)
    refine_sigma_m: float | None = Field(default=None, gt=0.0, le=10.0)
    refine_cell_m: float = Field(default=0.05, gt=0.0, le=1.0)
    explain: bool | Literal["auto"] = "auto"
    explained_tol_m: float = Field(default=0.05, ge=0.0, le=0.3)
    range_sigma_rel: float = Field(default=0.0, ge=0.0, le=0.5)
    range_noise: Literal["learned", "fixed"] = "learned"
    range_noise_window: int = Field(default=50, ge=1, le=10000)
    range_noise_prior_fixes: float = Field(default=2.0, ge=0.0)
    range_noise_max_rel: float = Field(default=0.1, ge=0.0, le=0.5)
    residual_scale_floor: float = Field(default=1.0, gt=0.0, le=1.0)
    residual_scale_cap: float = Field(default=25.0, ge=1.0, le=1e4)
    range_scale: Literal["marginal", "joint"] = "joint"
    range_scale_info_cap: float = Field(default=3.0, gt=0.0, le=1e12)
    merge_angle_deg: float = Field(default=2.0, ge=0.0, le=10.0)
    merge_distance_m: float = Field(default=0.05, ge=0.0, le=0.5)
    global_max_lines: int = Field(default=6, ge=2, le=20)
    global_angle_tol_deg: float = Field(default=3.0, gt=0.0, le=30.0)
    global_coarse_points: int = Field(default=60, ge=4)
    global_coarse_tol_m: float = Field(default=0.15, gt=0.0)
    global_score_tol_m: float = Field(default=0.06, gt=0.0)
    global_refine: int = Field(default=12, ge=1, le=100)
    global_sweep_dirs: int = Field(default=0, ge=0, le=10)
    global_sweep_peaks: int = Field(default=8, ge=1, le=50)
    global_shortlist: int = Field(default=32, ge=1, le=500)
    global_sweep_max_segments: int = Field(default=60, ge=0)
    global_swap_candidates: int = Field(default=0, ge=0, le=20)
    global_along_search: int = Field(default=3, ge=0, le=20)
    global_along_tol_m: float = Field(default=0.05, gt=0.0)
    global_sweep_far_lines: bool = True
    min_score: float = Field(default=0.3, ge=0.0, le=1.0)
    ambiguity_ratio: float = Field(default=0.9, gt=0.0, le=1.0)

    def global_params(self, sweep_dirs: int | None = None) -> GlobalParams:
        """The :class:`~localizers.hough.global_search.GlobalParams` of these settings, with
        ``sweep_dirs`` in place of ``global_sweep_dirs`` when given (the localizer turns the
        sweep off on maps of more than ``global_sweep_max_segments`` segments)."""
        return GlobalParams(
            max_range=self.max_range_m,
            coarse_points=self.global_coarse_points,
            coarse_tol=self.global_coarse_tol_m,
            score_tol=self.global_score_tol_m,
            refine=self.global_refine,
            pairs=PairParams(self.global_max_lines, math.radians(self.global_angle_tol_deg)),
            min_cross_angle=math.radians(self.min_cross_angle_deg),
            gate_chi2=self.gate_chi2,
            min_on_extent=self.min_on_extent,
            map_sigma=self.map_sigma_m,
            sweep=SweepParams(
                n_dirs=self.global_sweep_dirs if sweep_dirs is None else sweep_dirs,
                peaks=self.global_sweep_peaks,
                far_lines=self.global_sweep_far_lines,
            ),
            shortlist_size=self.global_shortlist,
            swap_candidates=self.global_swap_candidates,
            along_search=self.global_along_search,
            along_tol=self.global_along_tol_m,
        )
