"""The engine's settings and the deciders it asks each cycle.

:class:`EngineOptions` tunes the engine's own behaviour (not the localizers'); a
:class:`Decider` (the rule file's interpreter, or :class:`FixedDecider` for a built-in
policy) says, each cycle, how the localizers' results are used.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Protocol

from fusion.merge import MAX_SIGMAS
from fusion.types import Mode
from localizers.motion import FourAlpha, NoiseScaleParams
from rules.decision import Decision, Gate, MergeSpec
from rules.schema import Value

__all__ = ["Decider", "EngineOptions", "FixedDecider"]


class Decider(Protocol):
    """What decides, each cycle, how to use the localizers' results."""

    name: str

    def reset(self) -> None:
        """Forget temporal state (a new log)."""

    def decide(self, namespace: Mapping[str, Value], t: float) -> Decision:
        """The decision for the cycle at time ``t`` (seconds) given its namespace."""
        ...


@dataclass
class FixedDecider:
    """A built-in policy without rules: the same decision every cycle.

    Parameters
    ----------
    name : str
        The policy's name (``hough``, ``ekf``).
    use : sequence of str
        The localizers whose results are applied.
    spec : MergeSpec
        How every one of them is merged.
    gate : Gate
        The gate each must pass.
    """

    name: str
    use: Sequence[str]
    spec: MergeSpec
    gate: Gate = field(default_factory=Gate)

    def reset(self) -> None:
        """Nothing to forget."""

    def decide(self, namespace: Mapping[str, Value], t: float) -> Decision:
        """``passive`` with the fixed settings (the engine goes active by itself when the
        pose is unknown or lost)."""
        use = tuple(sorted(self.use))
        return Decision(
            t=t,
            strategy=Mode.PASSIVE,
            use=use,
            ignore=(),
            merge=dict.fromkeys(use, self.spec),
            gates=dict.fromkeys(use, self.gate),
            fired=(),
            stopped_by=None,
            trace=(),
        )


@dataclass(frozen=True)
class EngineOptions:
    """Tuning of the engine's own behaviour (not of the localizers).

    Attributes
    ----------
    alpha : FourAlpha
        Odometry error model of the prediction (the robot configuration's).
    noise : NoiseScaleParams
        Whether and how a scale of ``alpha`` is learned from the fixes
        (:mod:`fusion.engine.noise_scale`; the robot file's ``odometry.learn_noise``).
    window_s : float
        While active: how far back range scans are accumulated for global matching, s.
    window_max_points : int
        The accumulated points are thinned evenly to at most this many.
    confirm_cycles : int
        While active: how many cycles with a consistent top hypothesis confirm it.
    confirm_ratio : float
        While active: the confirmed hypothesis' support must exceed the runner-up's by
        this factor (otherwise the pose is ambiguous and the engine keeps looking).
    lost_unmatched_s : float or None
        Lost when the absolute localizers found structure and matched none of it, with no
        position fix applied, for this long (None: never on this ground). Short enough
        for a silent kidnap's recovery within 1 s; a view of another robot's edge or of
        a line off the map lasts that long now and then with the estimate right (twice
        in 48 tuning worlds of ``bench engine``; docs/engine.md, "Lost").
    lost_unmatched_min : int
        And at least this many lines found in the localizer's run, all matching nothing,
        in views not outnumbered by its views of points without a line or of lines that
        match (such a view after more of those starts the run again, as does one after
        four times ``lost_unmatched_s`` with fewer lines): stray lines among views of
        nothing (outliers, another robot's edge) are not a run; two scans of a room, two
        lines each, that match nothing are.
    confirm_min_support : float
        While active: the confirmed hypothesis' log support must also be at least this.
        0 is that of a pose at the search prior's mean proposed once with the reference
        score: a lone hypothesis far from where the robot probably is (its prior density
        low, every rival pruned) is not confirmed until proposals make up for its prior;
        the true pose may simply not have been proposed yet.
    confirmed_sigma_m : float
        On confirming a hypothesis, the estimate's position standard deviation is at
        least this in every direction (half the match distance: the proposals confirm
        the place; the tracking fixes that follow refine the pose).
    miss_factor : float
        While active: a hypothesis that a localizer did not propose again, in a cycle in
        which it proposed others, has its support multiplied by this.
    score_ref : float
        While active: a proposal multiplies a hypothesis' support by ``score / score_ref``,
        so that a pose proposed again and again with good scores gains on one proposed
        once.
    active_sigma_m, active_sigma_deg : float
        Entering active on the rules' word (a crash, a kick restart), the estimate's
        standard deviations grow by this much: how far the robot may have been displaced
        without odometry seeing it, unless a fired rule says otherwise (``displaced:``,
        :attr:`rules.decision.Decision.displaced`: a referee may carry the robot anywhere).
        The prior weighs the hypotheses by its density (a silent kidnap, detected as
        lost, makes the prior uninformative instead).
    hypothesis_match_m, hypothesis_match_deg : float
        Two poses closer than this are the same hypothesis.
    max_hypotheses : int
        Hypotheses kept while active.
    mismatch_factor : float
        While active: a hypothesis whose heading the compass contradicts (by more than 90
        degrees), or whose predicted landmark bearings a coloured or identified landmark
        contradicts, has its support multiplied by this (mirror images on a symmetric
        field are told apart this way).
    lost_after : int
        Consecutive cycles without an accepted fix in which a report contradicted the
        estimate — a full pose refused (gate or large jump) while at least
        ``lost_min_m`` / ``lost_min_deg`` away, or a report whose data matched nothing
        (quality ``inconsistent``, or ``lines >= 2`` with ``matched == 0``) — after which
        ``estimate.lost`` becomes true (a silent kidnap, a wrong track).
    lost_after_s, lost_min_refusals : float or None, int
        Or: ``lost_min_refusals`` such cycles or more in a row spanning ``lost_after_s``
        seconds (None: off). A count of cycles alone is tied to one sensor's rate (nine
        cycles are 0.3 s of a 30 Hz camera, 0.9 s of a 10 Hz one, 1.8 s of a 5 Hz laser);
        the span makes the engine as quick at any rate, and the minimum count keeps one
        or two bad reports from being taken for a kidnap. A cycle whose absolute
        localizers matched structure to the map without a fix (lines that fit, too few
        to place the robot) ends the span (the count goes on): the span bridges a slow
        sensor's silence and its views of one line matching nothing, not views that fit.
    lost_min_m, lost_min_deg : float
        How far a refused report must be from the estimate to count as a disagreement.
    gross_m, gross_deg, gross_count, gross_window_s : float, float, int, float
        A localizer whose full pose, not applied although its gate's quality condition
        held, is more than ``gross_m`` / ``gross_deg`` from the estimate and improbable
        under both covariances, ``gross_count`` times within ``gross_window_s`` seconds,
        also makes the engine lost, whatever the other localizers say (coloured landmarks
        contradicting a Hough track that latched onto the mirror image of the field).
    process_sigma_m, process_sigma_deg : float
        Process noise the odometry model does not describe (slip, unmodelled motion), per
        square root of second: ``diag(sm^2, sm^2, sd^2) * dt`` is added to the covariance
        every cycle, so that it never collapses under frequent fixes.
    lost_sigma_m : float
        A position standard deviation above which ``estimate.lost`` is true.
    lost_prior_sigma_m, lost_prior_sigma_deg : float
        Once lost, the estimate's standard deviations become these: the prior that weighs
        the hypotheses of global localization. 5 m, about the half diagonal of a RoboCup
        field, is nearly flat: a kidnapped robot may be anywhere, and a narrower prior
        (1.5 m was tried) lets a wrong hypothesis near the old estimate win over the true
        pose when the scan fits both (a view of one board and one line, translated along
        the field), and be confirmed before the landmarks tell them apart.
    consistent_m, consistent_deg : float
        Two large-jump reports agree (count towards confirmation) within this.
    improbable_sigmas : float or None
        A report whose innovation against the estimate is as improbable as this many
        standard deviations of one Gaussian variable (its squared Mahalanobis distance
        under ``H P H^T + R`` beyond the matching chi-square quantile of its dimension:
        :func:`fusion.merge.chi2_as_improbable`; 25.0, 28.7 and 31.8 for 1, 2 and 3 rows
        at 5) is a large correction, whatever the size of the correction the optimal
        gain would make: it waits for the gate's confirmations, or is refused where the
        gate asks for none. A fix that is precise across a direction it is wrong in (two
        lines crossing at a small angle, one matched to the wrong wall) otherwise pulls
        the estimate off by a fraction of its error. Only where the rules gate the
        localizer (a ``max_correction_*`` limit or confirmations): a gate they did not set
        (trust-all, a heading merged ungated) stays open. None: off; at most
        :data:`fusion.merge.MAX_SIGMAS`.
    max_log_support : float
        While active after a hypothesis was confirmed (the rules keep the engine active),
        a hypothesis' log support never exceeds this, so that the confirmed pose, refined
        cycle after cycle, can be overtaken within a few cycles once it is no longer
        proposed and another one is (a crash still going on when the first hypothesis
        was confirmed).
    hypothesis_trackers : tuple of str
        While active: the localizers run in track mode around the best hypotheses in a
        cycle in which their global matching proposed nothing (one line, or parallel
        lines only, in view); stateless localizers only (a tracker runs several times a
        cycle). Default ``("hough",)``.
    track_hypotheses : int
        How many of the best hypotheses are tracked (0: none).
    track_sigma_m, track_sigma_deg : float
        The prior's standard deviations around a tracked hypothesis.
    compass_mismatch_deg : float
        While active: a compass heading farther than this from a hypothesis' heading
        contradicts it (``mismatch_factor``).
    landmark_mismatch_deg, landmark_range_m, landmark_range_frac : float
        While active: a landmark seen contradicts a hypothesis (``mismatch_factor``) when
        no map landmark it may be lies within ``landmark_mismatch_deg`` of its bearing
        and, when it has a range, within ``landmark_range_m + landmark_range_frac * r``
        of its range ``r`` (gates, not noise figures: a camera's range of a post far away
        may be off by a fifth).
    heading_prior : bool
        While active: the last trusted heading-only report (the compass: valid, not
        ``disturbed``, not ignored by the decision; a disturbed one drops it), moved
        with odometry's rotation, is given to the localizers' global matching as a
        heading prior (:attr:`localizers.base.LocalizerInput.heading_prior`) while no
        hypothesis is within ``heading_prior_sigmas`` of it: the Hough localizer then
        also looks for poses at that heading, from one line on. In the cycles without a
        compass reading, it is also the compass of the mismatch test
        (``compass_mismatch_deg``).
    heading_prior_min_sigma_deg : float
        The prior's standard deviation is the report's, at least this (a compass near a
        robot is often a few degrees off before it is flagged), degrees.
    heading_prior_max_age_s : float
        A heading prior older than this is dropped, seconds.
    heading_prior_sigmas : float
        A hypothesis whose heading is within this many of the prior's standard
        deviations already stands for it (no prior is given then; the Hough
        localizer keeps its candidates within as many, ``HEADING_PRIOR_SIGMAS``).
    explained_history, explained_min, explained_percentile : int, int, float
        ``<localizer>.explained_usual``, the rules' figure of how much of a localizer's
        data the map usually explains on this log: the ``explained_percentile``-th
        percentile of its ``Report.explained`` over the last ``explained_history``
        cycles in which its fix was applied while tracking (passive or hold, the pose
        known, not lost); missing until ``explained_min`` such cycles were seen. It
        survives a reset of the pose (it describes the sensor and the map, not the
        pose); :meth:`Engine.reset` forgets it.
    challenge_below, challenge_margin, challenge_scans : float, float, int
        The challenger (docs/engine.md, "The challenger"): while tracking, a scan whose
        ``Report.explained`` is under ``challenge_below`` times the localizer's
        ``explained_usual`` is also matched globally, beside the track; a pose that
        explains at least ``challenge_margin`` more of the scan than the track does (and
        at least ``challenge_below`` times the usual fraction) on ``challenge_scans``
        such scans in a row replaces the estimate. ``challenge_below`` 0: off.
    """

    alpha: FourAlpha = field(default_factory=FourAlpha)
    noise: NoiseScaleParams = field(default_factory=NoiseScaleParams)
    window_s: float = 0.2
    window_max_points: int = 720
    confirm_cycles: int = 2
    hypothesis_match_m: float = 0.3
    hypothesis_match_deg: float = 10.0
    max_hypotheses: int = 8
    mismatch_factor: float = 0.2
    miss_factor: float = 0.3
    score_ref: float = 0.3
    confirm_ratio: float = 20.0
    active_sigma_m: float = 1.0
    active_sigma_deg: float = 45.0
    lost_after: int = 9
    lost_after_s: float | None = 0.25
    lost_min_refusals: int = 3
    lost_min_m: float = 0.25
    lost_min_deg: float = 15.0
    lost_sigma_m: float = 1.0
    lost_prior_sigma_m: float = 5.0
    lost_prior_sigma_deg: float = 90.0
    gross_m: float = 1.0
    gross_deg: float = 45.0
    gross_count: int = 3
    gross_window_s: float = 2.0
    process_sigma_m: float = 0.02
    process_sigma_deg: float = 0.5
    consistent_m: float = 0.15
    consistent_deg: float = 8.0
    improbable_sigmas: float | None = 5.0
    max_log_support: float = 6.0
    hypothesis_trackers: tuple[str, ...] = ("hough",)
    track_hypotheses: int = 3
    track_sigma_m: float = 0.15
    track_sigma_deg: float = 8.0
    compass_mismatch_deg: float = 60.0
    landmark_mismatch_deg: float = 25.0
    landmark_range_m: float = 0.25
    landmark_range_frac: float = 0.25
    heading_prior: bool = True
    heading_prior_min_sigma_deg: float = 4.0
    heading_prior_max_age_s: float = 2.0
    heading_prior_sigmas: float = 3.0
    explained_history: int = 300
    explained_min: int = 30
    explained_percentile: float = 5.0
    challenge_below: float = 0.8
    challenge_margin: float = 0.2
    challenge_scans: int = 2
    confirm_min_support: float = 0.0
    confirmed_sigma_m: float = 0.15
    lost_unmatched_s: float | None = 0.5
    lost_unmatched_min: int = 3

    def __post_init__(self) -> None:
        s = self.improbable_sigmas
        if s is not None and not (math.isfinite(s) and 0.0 < s <= MAX_SIGMAS):
            raise ValueError(f"improbable_sigmas must be None (off) or in (0, "
                             f"{MAX_SIGMAS:g}], got {s!r}")
