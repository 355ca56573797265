"""The fusion engine: one control cycle at a time, predict, localize, decide, merge, explain.

Each call to :meth:`Engine.step` takes one :class:`~fusion.types.Cycle` (an odometry record
and the records that belong to it) and returns the :class:`~fusion.types.Estimate` of that
cycle:

1. **predict** with the odometry increment and the four-alpha error model (an odometry
   jump, a motion faster than the robot can move, is not integrated: the covariance grows
   by the largest plausible motion instead);
2. take the cycle's ``initial_pose`` (reset) and ``context`` records (each value holds until
   changed); late sensor records are dropped, late ``context`` and ``initial_pose`` records
   are used;
3. run every localizer (tracking mode around the prediction, or global mode while active);
4. build the rules' namespace (context, each localizer's quality figures, the engine's own
   figures) and ask the **decider** (the rule file's interpreter, or a built-in policy);
5. apply the decision: ``hold`` keeps estimating as ``passive`` does but shows the
   estimate dead-reckoned from the hold's start, holding the correction back, and applies
   that at the rule file's rate once the hold ends (``hold:``); ``passive`` merges each
   allowed, valid
   report after its gates (large corrections wait for confirmations); ``active`` stops
   trusting the prior, gathers observations over a window, runs global matching, tracks
   several pose hypotheses and returns to passive when one is confirmed;
6. emit the estimate with ``mode``, ``applied``, ``rules``, and — while it is localizing
   actively — ``request: "look_around"`` for a closed-loop robot.

The state lives in an extended Kalman filter (:class:`~fusion.ekf.PoseEKF`): the ``ekf``
merge method is its gated update, through filterpy (imported by the first such update);
``replace``, ``blend`` and ``inverse_covariance`` are computed by
:func:`fusion.merge.merge` and written back.

Same inputs, same outputs, bit for bit: nothing here draws random numbers or depends on
the wall clock (``time_ms`` quality figures are excluded from the decision).
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import Protocol

import numpy as np

from fusion.ekf import PoseEKF
from fusion.geometry import compose, relative, transform_points, wrap_angle
from fusion.merge import MergeMethod, constraint_of, merge
from fusion.replay import DEFAULT_INITIAL_COV, UNKNOWN_COV, OdometryTrack, initial_pose_at_cycle
from fusion.types import (
    Constraint,
    ContextRecord,
    ContextValue,
    Cycle,
    Estimate,
    FieldMap,
    FloatArray,
    InitialPoseRecord,
    LandmarksRecord,
    Mode,
    Pose,
    RangePointsRecord,
    Record,
    Report,
    ReportStatus,
    finite_array,
    finite_state,
)
from fusion.warmup import VARIANTS as WARMUP_VARIANTS
from fusion.warmup import warmup_cycles
from localizers.base import Displaceable, Localizer, LocalizerInput, MatchMode
from localizers.motion import FourAlpha
from localizers.odometry import OdometryLocalizer
from localizers.odometry_calib import CalibrationState
from rules.decision import Decision, Gate, HoldRelease, MergeSpec, json_value
from rules.schema import Value, namespace_from_reports

__all__ = [
    "Contradiction",
    "Decider",
    "Engine",
    "EngineOptions",
    "FixedDecider",
    "Hypothesis",
    "StepInfo",
    "StepTiming",
]

LOOK_AROUND = "look_around"
"""The ``request`` an estimate carries while the engine localizes actively: stop and turn
to look around (a closed-loop robot performs it; a replay just records it)."""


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
    window_s : float
        While active: how far back range scans are accumulated for global matching, s.
    window_max_points : int
        The accumulated points are thinned evenly to at most this many.
    confirm_cycles : int
        While active: how many cycles with a consistent top hypothesis confirm it.
    confirm_ratio : float
        While active: the confirmed hypothesis' support must exceed the runner-up's by
        this factor (otherwise the pose is ambiguous and the engine keeps looking).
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
    """

    alpha: FourAlpha = field(default_factory=FourAlpha)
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
    max_log_support: float = 6.0
    hypothesis_trackers: tuple[str, ...] = ("hough",)
    track_hypotheses: int = 3
    track_sigma_m: float = 0.15
    track_sigma_deg: float = 8.0
    compass_mismatch_deg: float = 60.0
    heading_prior: bool = True
    heading_prior_min_sigma_deg: float = 4.0
    heading_prior_max_age_s: float = 2.0
    heading_prior_sigmas: float = 3.0


@dataclass
class Hypothesis:
    """A candidate pose while localizing actively (``field`` frame).

    ``log_support`` is the log of the evidence for it: the prior's density at the pose
    when it was first seen, plus, each cycle, ``log(score / score_ref)`` when a localizer
    proposed it (again), ``log(miss_factor)`` when its localizer proposed poses but not
    this one, and ``log(mismatch_factor)`` for each contradiction by the compass or a
    landmark. ``hits`` counts the cycles it was proposed.
    """

    pose: FloatArray
    cov: FloatArray
    log_support: float
    hits: int
    source: str


@dataclass(frozen=True, slots=True)
class StepTiming:
    """Where the wall time of one :meth:`Engine.step` went, milliseconds.

    Attributes
    ----------
    total_ms : float
        The whole call.
    predict_ms : float
        The odometry prediction (the odometry localizer included) and the cycle's
        ``initial_pose`` and ``context`` records.
    localize_ms : float
        The localizers (twice when the cycle switched to active and matched again).
    decide_ms : float
        The rules' namespace and decision.
    apply_ms : float
        The passive merges or the active strategy, and the estimate.
    localizers : Mapping[str, float]
        Each localizer's share of ``localize_ms``, by name (the odometry localizer's is
        in ``predict_ms``).
    """

    total_ms: float = 0.0
    predict_ms: float = 0.0
    localize_ms: float = 0.0
    decide_ms: float = 0.0
    apply_ms: float = 0.0
    localizers: Mapping[str, float] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class Contradiction:
    """A localizer's report that contradicted the estimate in a cycle, by how much: the
    engine's own figures (``fusion explain`` shows them; being lost follows from them).

    Attributes
    ----------
    source : str
        The localizer.
    t : float
        The cycle's time, seconds.
    kind : str
        ``far`` (a full pose refused and more than ``lost_min_m`` / ``lost_min_deg``
        from the estimate), ``gross`` (a full pose more than ``gross_m`` / ``gross_deg``
        away and improbable under both covariances), ``inconsistent`` (the report says
        its data contradict the prior) or ``unmatched`` (lines found, none on the map).
    distance_m, angle_deg : float or None
        How far the report's pose is from the estimate (None without a pose).
    detail : str
        The figures behind ``kind`` (the refusal, the Mahalanobis distance, the lines).
    """

    source: str
    t: float
    kind: str
    distance_m: float | None = None
    angle_deg: float | None = None
    detail: str = ""

    def to_dict(self) -> dict[str, object]:
        """JSON-ready."""
        return {"source": self.source, "t": self.t, "kind": self.kind,
                "distance_m": self.distance_m, "angle_deg": self.angle_deg,
                "detail": self.detail}


@dataclass
class StepInfo:
    """What the last :meth:`Engine.step` saw and did (for traces and ``fusion explain``).

    ``contradictions`` are this cycle's; ``lost`` is the engine's state after the cycle,
    with ``lost_since`` (the time it became lost), ``lost_cause`` (why, in the engine's
    figures) and ``lost_evidence`` (the contradictions of the cycles before it became
    lost); ``known`` is false while the pose is searched globally (no initial pose yet,
    or the rules asked for active), with ``unknown_since`` and ``unknown_cause``. The
    rules' ``estimate.lost`` is ``lost or not known``. ``timing`` is where the call's wall
    time went (never part of the decision).
    """

    reports: dict[str, Report] = field(default_factory=dict)
    decision: Decision | None = None
    namespace: dict[str, Value] = field(default_factory=dict)
    applied: list[str] = field(default_factory=list)
    refused: dict[str, str] = field(default_factory=dict)
    late_dropped: int = 0
    hypotheses: int = 0
    timing: StepTiming = field(default_factory=StepTiming)
    contradictions: list[Contradiction] = field(default_factory=list)
    lost: bool = False
    lost_since: float | None = None
    lost_cause: str = ""
    lost_evidence: tuple[Contradiction, ...] = ()
    known: bool = True
    unknown_since: float | None = None
    unknown_cause: str = ""
    calibration: CalibrationState | None = None
    held: tuple[float, float, float] | None = None
    held_applied: list[str] = field(default_factory=list)
    release: HoldRelease | None = None

    def to_dict(self) -> dict[str, object]:
        """JSON-ready summary of the cycle (the decision's trace plus the engine's part)."""
        out: dict[str, object] = {}
        if self.decision is not None:
            out.update(self.decision.to_dict())
        out["reports"] = {
            name: {"status": r.status.value, "reason": r.reason,
                   "quality": {k: json_value(v) for k, v in r.quality.items()}}
            for name, r in self.reports.items()
        }
        out["applied"] = list(self.applied)
        out["refused"] = dict(self.refused)
        out["hypotheses"] = self.hypotheses
        out["contradictions"] = [c.to_dict() for c in self.contradictions]
        out["lost"] = self.lost
        if self.lost:
            out["lost_since"] = self.lost_since
            out["lost_cause"] = self.lost_cause
        out["known"] = self.known
        if not self.known:
            out["unknown_since"] = self.unknown_since
            out["unknown_cause"] = self.unknown_cause
        if self.calibration is not None:
            out["calibration"] = self.calibration.to_dict()
        if self.held is not None:
            out["held_back"] = list(self.held)
            out["held_applied"] = list(self.held_applied)
            if self.release is not None:
                out["release"] = self.release.to_dict()
        return out



class Engine:
    """The fusion engine for one robot on one map.

    Parameters
    ----------
    field_map : FieldMap
        The reference map.
    localizers : Mapping[str, Localizer]
        The localizers to run, by name (the robot configuration's order is the order in
        which their results are merged). An odometry localizer among them
        (:class:`~localizers.odometry.OdometryLocalizer`) provides jump detection and the
        ``odometry.*`` figures.
    decider : Decider
        The rules' interpreter or a built-in policy.
    options : EngineOptions, optional

    Examples
    --------
    >>> engine = Engine(field_map, localizers, decider)        # doctest: +SKIP
    >>> engine.reset(initial_pose=Pose(0.0, 0.0, 0.0))          # doctest: +SKIP
    >>> for cycle in read_cycles("match.jsonl"):                 # doctest: +SKIP
    ...     estimate = engine.step(cycle)
    """

    def __init__(
        self,
        field_map: FieldMap,
        localizers: Mapping[str, Localizer],
        decider: Decider,
        options: EngineOptions | None = None,
    ) -> None:
        self.field_map = field_map
        self.options = options or EngineOptions()
        self.decider = decider
        self.name = decider.name
        self.localizers: dict[str, Localizer] = dict(localizers)
        odo = [loc for loc in self.localizers.values() if isinstance(loc, OdometryLocalizer)]
        self._odometry: OdometryLocalizer | None = odo[0] if odo else None
        self._absolute = [n for n, loc in self.localizers.items()
                          if not isinstance(loc, OdometryLocalizer)]
        self.ekf = PoseEKF(self.options.alpha)
        o = self.options
        self._process_noise = np.diag([o.process_sigma_m**2, o.process_sigma_m**2,
                                       math.radians(o.process_sigma_deg) ** 2])
        self.track = OdometryTrack()
        self.info = StepInfo()
        self.late_dropped = 0
        # one caller at a time: a second thread entering step/reset/warmup while one is
        # inside raises instead of interleaving two cycles' updates of the state
        self._busy = threading.Lock()
        self._localizer_ms: dict[str, float] = {}
        self._pending_initial: tuple[Pose, FloatArray] | None = None
        self.reset()

    # ------------------------------------------------------------------ control-loop API

    def reset(self, initial_pose: Pose | None = None, cov: FloatArray | None = None) -> None:
        """Start again: forget the past, optionally from a known pose.

        Parameters
        ----------
        initial_pose : Pose, optional
            The robot's pose in the ``field`` frame. Without it the pose is unknown and
            the engine starts active (global localization).
        cov : ndarray, shape (3, 3), optional
            Its covariance (default 1 cm, 1 deg).

        Raises
        ------
        RuntimeError
            When another thread is inside :meth:`step`, :meth:`reset` or :meth:`warmup`
            of this engine (see :meth:`step`).
        """
        with self._exclusive("reset"):
            self._reset(initial_pose, cov)

    def warmup(self, cycles: int = WARMUP_VARIANTS) -> float:
        """Make the first real cycle as fast as the others; the engine's state is as before.

        The compiled kernels are loaded (or, where ``fusion warmup`` never ran, compiled)
        on their first call in a process, and some modules are imported on first use: the
        first :meth:`step` of a process takes most of a second instead of milliseconds.
        This steps through synthetic cycles made from the map
        (:func:`fusion.warmup.warmup_cycles`), first with the pose known (tracking), then
        unknown (global matching), then resets the engine as the last :meth:`reset` left
        it (the pose given to it is kept). Estimates are the same with and without it.

        Parameters
        ----------
        cycles : int
            Synthetic cycles of each kind (the default has each variant of the scans
            once).

        Returns
        -------
        float
            Seconds it took.

        Raises
        ------
        RuntimeError
            After a :meth:`step` since the last :meth:`reset` (a warm-up would lose the
            state), or when another thread is inside the engine.
        """
        with self._exclusive("warmup"):
            if self.cycle_index:
                raise RuntimeError("Engine.warmup(): call it before the first step (or "
                                   "right after reset()); it would lose the engine's state")
            start = time.perf_counter()
            pending = self._pending_initial
            scene = warmup_cycles(self.field_map, cycles)
            try:
                for initial in (scene.pose, None):
                    self._reset(initial)
                    for cycle in scene.cycles:
                        self._step(cycle)
                probe = PoseEKF(self.options.alpha)  # the EKF merge's filterpy, imported
                probe.reset(np.zeros(3), np.eye(3))
                probe.update_constraint(Constraint(np.eye(3), np.zeros(3), np.eye(3),
                                                   np.array([False, False, True])))
            finally:
                self._reset()
                self._pending_initial = pending
                self.info = StepInfo()
                self.late_dropped = 0
            return time.perf_counter() - start

    def _exclusive(self, what: str) -> _Exclusive:
        return _Exclusive(self._busy, what)

    def _reset(self, initial_pose: Pose | None = None, cov: FloatArray | None = None) -> None:
        self.track.reset()
        for loc in self.localizers.values():
            loc.reset()
        self.decider.reset()
        self.context: dict[str, ContextValue] = {}
        self.clock: float | None = None
        self.cycle_index = 0
        self.mode = Mode.ACTIVE
        self.known = False
        # why the pose is not known, and since when (fusion explain)
        self.unknown_since: float | None = None
        self.unknown_cause = "no initial pose: the pose is being found globally"
        self.rules_active = False
        self.ever_known = False
        self.lost = False
        self.lost_since: float | None = None
        self.lost_cause = ""
        self.lost_evidence: tuple[Contradiction, ...] = ()
        # the last cycles' contradictions: the evidence shown for becoming lost
        self.recent: deque[Contradiction] = deque(maxlen=4 * self.options.lost_after + 8)
        self.refusals = 0
        self.gross: dict[str, deque[float]] = {}
        self.hypotheses: list[Hypothesis] = []
        # while active: the prior that weighs new hypotheses (field frame, moved with
        # odometry); it stays as wide as it was on entering active until the engine
        # leaves active, even once a hypothesis was confirmed and the estimate narrowed
        self.search_prior: tuple[FloatArray, FloatArray] | None = None
        self.pending: dict[str, tuple[FloatArray, int]] = {}
        # while active: the last trusted heading-only fix, (heading rad field frame moved
        # with odometry, standard deviation rad, time s), the global matching's prior
        self.heading_fix: tuple[float, float, float] | None = None
        self.scans: deque[tuple[float, FloatArray, FloatArray]] = deque()
        self._pending_initial = None
        self._odo_report: Report | None = None
        # the correction held back by a hold: the engine's estimate minus the one shown
        # (field frame, heading wrapped), None when they are the same
        self.held: FloatArray | None = None
        self.ekf.reset(np.zeros(3), UNKNOWN_COV)
        if initial_pose is not None:
            c = DEFAULT_INITIAL_COV if cov is None else np.asarray(cov, dtype=np.float64)
            self._pending_initial = (initial_pose, c)

    @property
    def pose(self) -> Pose:
        """The current estimate's pose (``field`` frame)."""
        return Pose.from_array(self.ekf.mean)

    @property
    def cov(self) -> FloatArray:
        """The current estimate's covariance, shape (3, 3)."""
        return self.ekf.cov

    def step(self, cycle: Cycle) -> Estimate:
        """Process one control cycle and return its estimate.

        Parameters
        ----------
        cycle : Cycle
            The cycle's odometry record and every record that belongs to it (see
            :func:`fusion.logio.read_cycles` and :class:`fusion.cycles.CycleBuilder`);
            records of the ``ground_truth`` type are never read.

        Returns
        -------
        Estimate
            ``field``-frame pose (always finite) and covariance, with ``mode``,
            ``applied`` (localizers whose results changed the estimate) and ``rules``
            (the rules that fired); ``extra["request"]`` while localizing actively.
            ``info.timing`` tells where the call's time went.

        Raises
        ------
        ValueError
            When the cycle's ``t`` is earlier than the previous cycle's (``Cycle.t`` is
            named); the engine's state is unchanged.
        RuntimeError
            When another thread is inside :meth:`step`, :meth:`reset` or :meth:`warmup`
            of this engine. An engine holds one robot's state: use one engine per thread
            (engines share nothing mutable), or hold one lock around every call to a
            shared one; an engine may pass from one thread to another between calls.
        """
        with self._exclusive("step"):
            return self._step(cycle)

    def _step(self, cycle: Cycle) -> Estimate:
        clock = time.perf_counter
        start = clock()
        self._localizer_ms = {}
        t = cycle.t
        if self.clock is not None and t < self.clock:
            raise ValueError(
                f"Cycle.t: {t!r} is earlier than the previous cycle's {self.clock!r}: a "
                "cycle's time may not go back (the log readers skip such odometry records)")
        info = StepInfo()
        self.info = info
        start_mean, start_cov = self.ekf.mean, self.ekf.cov
        dt = 0.0 if self.clock is None else max(0.0, t - self.clock)
        self.clock = t if self.clock is None else max(self.clock, t)
        now = self.clock

        self._predict(cycle)
        if not finite_state(self.ekf.mean, self.ekf.cov):
            self.ekf.reset(start_mean, start_cov)  # the prediction overflowed: not applied
        self.hypotheses = [h for h in self.hypotheses if finite_array(h.pose)]
        self._take_records(cycle, info)
        self.late_dropped = info.late_dropped
        if self._pending_initial is not None:
            p, c = self._pending_initial
            self._pending_initial = None
            self._set_pose(p.to_array(), c, now)
        predicted = clock()

        prior_mean, prior_cov = self.ekf.mean, self.ekf.cov
        # the decision comes after the localizers (the rules read their figures); a switch
        # to active matches this cycle's data again, globally (below); while the rules
        # keep the engine active (a crash may still be going on), matching
        # stays global even after a hypothesis was confirmed
        match_mode: MatchMode = ("track" if (self.known and not self.lost
                                             and not self.rules_active) else "global")
        prior = Estimate(now, Pose.from_array(prior_mean), prior_cov, self.mode)
        self._remember_scans(cycle, now)
        reports = self._run_localizers(cycle, prior, match_mode)
        info.reports = reports
        localized = clock()

        engine_figures = self._engine_figures(now, dt, prior_cov)
        namespace = namespace_from_reports(
            (r for r in reports.values()), engine_figures, self.context
        )
        info.namespace = namespace
        decision = self.decider.decide(namespace, now)
        info.decision = decision
        decided = clock()
        again_ms = 0.0

        requested = decision.strategy
        self.rules_active = requested is Mode.ACTIVE
        if requested is Mode.ACTIVE and self.mode is not Mode.ACTIVE and self.known:
            # active on the rules' word: stop trusting the past; the robot may have been
            # displaced by up to active_sigma (or what the rules say) without odometry
            # seeing it
            self.known = False
            self.unknown_since = now
            self.unknown_cause = (f"the rules asked for active ({', '.join(decision.fired)}): "
                                  "the robot may have been displaced, its pose is searched "
                                  "again")
            self.scans.clear()  # scans from before a displacement do not fit after it
            self.heading_fix = None
            self._displaced()
            o = self.options
            sig_m, sig_deg = decision.displaced or (o.active_sigma_m, o.active_sigma_deg)
            grow = np.diag([sig_m**2, sig_m**2, math.radians(sig_deg) ** 2])
            self.ekf.reset(self.ekf.mean, self.ekf.cov + grow)
            self.search_prior = (self.ekf.mean, self.ekf.cov)
        if requested is Mode.HOLD:
            strategy = Mode.HOLD
        elif not self.known or self.lost:
            strategy = Mode.ACTIVE  # an unknown pose cannot be tracked
        else:
            strategy = requested
        if strategy is Mode.ACTIVE and match_mode == "track":
            # entering active (the rules' word, or lost): this cycle's data were matched
            # around a prior no longer trusted; match them again, globally, at once
            # rather than a cycle later (a long one in a sparse log)
            again = Estimate(now, Pose.from_array(self.ekf.mean), self.ekf.cov, self.mode)
            rerun = clock()
            reports = self._run_localizers(cycle, again, "global")
            info.reports = reports
            again_ms = 1e3 * (clock() - rerun)
        if strategy is Mode.ACTIVE:
            self._active(decision, reports, now, info, cycle)
        else:
            self.hypotheses.clear()
            self.search_prior = None
            self.heading_fix = None
            if strategy is Mode.PASSIVE:
                self._passive(decision, reports, now, info)
            elif self.known and not self.lost:
                # hold: keep estimating; the estimate shown does not move (_shown)
                self._passive(replace(decision, strategy=Mode.PASSIVE), reports, now, info)
                info.held_applied, info.applied = info.applied, []
        self.mode = strategy
        info.hypotheses = len(self.hypotheses)

        info.lost = self.lost
        info.known = self.known
        if not self.known:
            info.unknown_since, info.unknown_cause = self.unknown_since, self.unknown_cause
        if self.lost:
            info.lost_since, info.lost_cause = self.lost_since, self.lost_cause
            info.lost_evidence = self.lost_evidence
        mean, cov = self.ekf.mean, self.ekf.cov
        if not finite_state(mean, cov):
            # never emit a non-finite estimate: the prediction's, else the last cycle's
            # (finite by induction: the engine starts at the origin, UNKNOWN_COV)
            if not finite_state(prior_mean, prior_cov):
                prior_mean, prior_cov = start_mean, start_cov
            self.ekf.reset(prior_mean, prior_cov)
            mean, cov = prior_mean, prior_cov
        if self.held is not None or strategy is Mode.HOLD:
            mean, cov = self._shown(mean, cov, prior_mean, strategy, decision, dt, info)
        extra: dict[str, object] = {}
        if strategy is Mode.ACTIVE and (not self.known or self.lost):
            extra["request"] = LOOK_AROUND
        if self.lost:
            extra["lost"] = True
        self.cycle_index += 1
        end = clock()
        info.timing = StepTiming(
            total_ms=1e3 * (end - start),
            predict_ms=1e3 * (predicted - start),
            localize_ms=1e3 * (localized - predicted) + again_ms,
            decide_ms=1e3 * (decided - localized),
            apply_ms=1e3 * (end - decided) - again_ms,
            localizers=self._localizer_ms,
        )
        return Estimate(
            t=cycle.t,
            pose=Pose.from_array(mean),
            cov=cov,
            mode=self.mode,
            applied=tuple(info.applied),
            rules=decision.fired,
            extra=extra,
        )

    # ------------------------------------------------------------------ steps of a cycle

    def _predict(self, cycle: Cycle) -> None:
        # while a correction is held back, the estimate shown is dead-reckoned on its own
        shown = None if self.held is None else _minus(self.ekf.mean, self.held)
        u = self.track.advance(cycle.odometry)
        extra_cov: FloatArray | None = None
        if self._odometry is not None:
            # the odometry localizer sees every cycle first: it decides about jumps
            inp = LocalizerInput(cycle, Estimate(cycle.t, self.pose, self.cov), "track",
                                 self.track.motion_to_now)
            self._odo_report = self._odometry.update(inp)
            self.info.calibration = self._odometry.calibration()
            inc = self._odometry.increment()
            if inc is not None:
                u = inc.u
                if inc.jump:
                    extra_cov = inc.extra_cov
        if not finite_array(u):
            # odometry of huge values (a sum that overflows): the motion is unknown, not
            # applied; the estimate stays finite
            u, extra_cov = np.zeros(3), None
        self.ekf.predict(u)
        if shown is not None:
            self.held = _minus(self.ekf.mean, compose(shown, u))
        dt = 0.0 if self.track.prev_t is None or self.track.t is None else \
            max(0.0, self.track.t - self.track.prev_t)
        add = self._process_noise * dt
        if extra_cov is not None:
            add = add + extra_cov
        if dt > 0.0 or extra_cov is not None:
            self.ekf.grow(add)
        for h in self.hypotheses:
            h.pose = compose(h.pose, u)
        if self.heading_fix is not None:
            hf = self.heading_fix
            self.heading_fix = (wrap_angle(hf[0] + float(u[2])), hf[1], hf[2])
        if self.search_prior is not None:
            self.search_prior = (compose(self.search_prior[0], u), self.search_prior[1])
        for name, (pose, count) in list(self.pending.items()):
            self.pending[name] = (compose(pose, u), count)

    def _take_records(self, cycle: Cycle, info: StepInfo) -> None:
        late_sensor = 0
        for rec in cycle.late:
            if isinstance(rec, ContextRecord):
                self.context.update(rec.values)
            elif isinstance(rec, InitialPoseRecord):
                self._apply_initial(rec)
            elif rec.type != "ground_truth":
                late_sensor += 1
        info.late_dropped = late_sensor
        for rec in cycle.records:
            if isinstance(rec, ContextRecord):
                self.context.update(rec.values)
            elif isinstance(rec, InitialPoseRecord):
                self._apply_initial(rec)

    def _apply_initial(self, rec: InitialPoseRecord) -> None:
        pose, cov = initial_pose_at_cycle(rec, self.track)
        if finite_state(pose, cov):  # moved by odometry of huge values, it may overflow
            self._pending_initial = (Pose.from_array(pose), cov)

    def _set_pose(self, pose: FloatArray, cov: FloatArray, t: float) -> None:
        self.ekf.reset(pose, cov)
        self.known = True
        self.ever_known = True
        self.lost = False
        self.lost_since, self.lost_cause, self.lost_evidence = None, "", ()
        self.refusals = 0
        self.gross.clear()
        self.pending.clear()
        self.hypotheses.clear()
        self.held = None  # a new pose is shown as it is
        self.mode = Mode.PASSIVE
        if self._odometry is not None:
            self._odometry.fix_accepted(t)

    def _remember_scans(self, cycle: Cycle, now: float) -> None:
        """Keep recent scans, with the odometry pose at their time, for the active window."""
        for rec in cycle.records:
            if isinstance(rec, RangePointsRecord) and len(rec.points):
                self.scans.append((rec.t, self.track.odom_at(rec.t), rec.points))
        while self.scans and self.scans[0][0] < now - self.options.window_s:
            self.scans.popleft()

    def _window_cycle(self, cycle: Cycle, now: float) -> Cycle:
        """The cycle with its range scans replaced by every scan of the window, all brought
        to the robot frame at ``now`` with odometry (more data for global matching)."""
        if len(self.scans) <= 1:
            return cycle
        odom_now = self.track.odom_at(now)
        parts = [transform_points(relative(odom_now, odom_then), pts)
                 for (_, odom_then, pts) in self.scans]
        merged = np.vstack(parts)
        if not finite_array(merged):  # moved by odometry of huge values: those are lost
            merged = merged[np.isfinite(merged).all(axis=1)]
        if len(merged) > self.options.window_max_points:  # evenly thinned, deterministic
            step = math.ceil(len(merged) / self.options.window_max_points)
            merged = np.ascontiguousarray(merged[::step])
        merged.flags.writeable = False
        others: list[Record] = [r for r in cycle.records
                                if not isinstance(r, RangePointsRecord)]
        others.append(RangePointsRecord(now, merged))
        return Cycle(cycle.t, cycle.odometry, tuple(others), cycle.late, cycle.index)

    def _run_localizers(self, cycle: Cycle, prior: Estimate,
                        mode: MatchMode) -> dict[str, Report]:
        reports: dict[str, Report] = {}
        if self._odometry is not None and self._odo_report is not None:
            reports[self._odometry.name] = self._odo_report
        data = self._window_cycle(cycle, prior.t) if mode == "global" else cycle
        heading: tuple[float, float] | None = None
        if mode == "global" and self.heading_fix is not None:
            if prior.t - self.heading_fix[2] <= self.options.heading_prior_max_age_s:
                heading = (self.heading_fix[0], self.heading_fix[1])
                # a hypothesis at that heading is already there: it is tracked (a
                # localizer that proposes candidates does not track, and those found at
                # the prior's heading would only compete with it)
                tol = self.options.heading_prior_sigmas * heading[1]
                if any(abs(wrap_angle(float(h.pose[2]) - heading[0])) <= tol
                       for h in self.hypotheses):
                    heading = None
            else:
                self.heading_fix = None
        # the same (frozen) input for every localizer: built once
        inp = LocalizerInput(data, prior, mode, self.track.motion_to_now, heading)
        spent = self._localizer_ms
        clock = time.perf_counter
        for name in self._absolute:
            begin = clock()
            reports[name] = self.localizers[name].update(inp)
            spent[name] = spent.get(name, 0.0) + 1e3 * (clock() - begin)
        return reports

    def _support_gain(self, score: float) -> float:
        """A proposal's gain in a hypothesis' log support, ``log(score / score_ref)`` (the
        score floored at 1e-3)."""
        return math.log(max(float(score), 1e-3) / self.options.score_ref)

    def _displaced(self) -> None:
        """Tell the localizers that compare their data with odometry's that the robot may
        have been moved without odometry seeing it (:class:`localizers.base.Displaceable`:
        the compass's turn test must not hold a crash's own turn against it)."""
        for loc in self.localizers.values():
            if isinstance(loc, Displaceable):
                loc.displaced()

    def _take_heading(self, decision: Decision,
                      headings: Sequence[tuple[str, Report, Constraint]], t: float) -> None:
        """While active: keep the cycle's trusted heading-only report as the heading prior
        of global matching (``heading_prior``); a disturbed one drops it.

        ``headings`` are the cycle's heading-only reports, as :func:`_heading_reports`
        finds them (name, report, its constraint), in the reports' order."""
        if not self.options.heading_prior:
            return
        for name, rep, c in headings:
            ignored = not decision.considers(name)
            if rep.quality.get("disturbed") is True or ignored or not rep.valid:
                self.heading_fix = None
                continue
            sigma = max(math.sqrt(max(float(c.R[0, 0]), 0.0)),
                        math.radians(self.options.heading_prior_min_sigma_deg))
            heading = float(c.z[0])
            if math.isfinite(heading) and math.isfinite(sigma):
                self.heading_fix = (heading, sigma, t)

    def _engine_figures(self, t: float, dt: float, cov: FloatArray) -> dict[str, Value]:
        (a, b, _), (_, d, _), (_, _, c22) = cov.tolist()  # plain floats, one call
        sx = math.sqrt(max(0.0, a))
        sy = math.sqrt(max(0.0, d))
        # the largest eigenvalue of the 2 x 2 position block, in closed form
        pos = math.sqrt(max(0.0, 0.5 * (a + d) + math.hypot(0.5 * (a - d), b)))
        st = math.degrees(math.sqrt(max(0.0, c22)))
        if self.known and pos > self.options.lost_sigma_m:
            self._become_lost(f"position standard deviation {pos:.2f} m over lost_sigma_m "
                              f"{self.options.lost_sigma_m:g} m")
        return {
            "t": t,
            "dt": dt,
            "cycle": self.cycle_index,
            "mode": _MODE_VALUE[self.mode],
            "estimate.sigma_x_m": sx,
            "estimate.sigma_y_m": sy,
            "estimate.sigma_pos_m": pos,
            "estimate.sigma_theta_deg": st,
            "estimate.lost": self.lost or not self.known,
            "estimate.held_m": 0.0 if self.held is None else math.hypot(
                float(self.held[0]), float(self.held[1])),
            "estimate.held_deg": 0.0 if self.held is None else abs(
                math.degrees(float(self.held[2]))),
        }

    # ------------------------------------------------------------------ hold

    def _shown(self, mean: FloatArray, cov: FloatArray, prior_mean: FloatArray,
               strategy: Mode, decision: Decision, dt: float,
               info: StepInfo) -> tuple[FloatArray, FloatArray]:
        """The estimate shown: the engine's minus the correction held back.

        While a hold goes on, this cycle's corrections (``mean - prior_mean``) are added to
        the held-back correction, so that the estimate shown moves with odometry alone;
        after it, the held-back correction shrinks towards zero at the decision's release
        rate (``rate_mps`` of position, ``rate_dps`` of heading, per second), or at once
        (``release: jump``). The covariance shown grows by the held-back correction's
        outer product (the estimate shown is off the engine's by that much)."""
        held = self.held
        if not self.known or self.lost:
            held = None
        elif strategy is Mode.HOLD:
            step = _minus(mean, prior_mean)
            held = step if held is None else held + step
        elif held is not None:
            rel = decision.release
            if rel.release == "jump":
                held = None
            else:
                d = math.hypot(float(held[0]), float(held[1]))
                keep = max(0.0, d - rel.rate_mps * dt) / d if d > 0.0 else 0.0
                turn = float(held[2])
                turn_left = max(0.0, abs(turn) - math.radians(rel.rate_dps) * dt)
                held = np.array([held[0] * keep, held[1] * keep,
                                 math.copysign(turn_left, turn)])
                if keep == 0.0 and turn_left == 0.0:
                    held = None
        self.held = held
        if held is None:
            return mean, cov
        info.held = (float(held[0]), float(held[1]), float(held[2]))
        info.release = decision.release
        return _minus(mean, held), cov + np.outer(held, held)

    # ------------------------------------------------------------------ passive

    def _passive(self, decision: Decision, reports: Mapping[str, Report], t: float,
                 info: StepInfo) -> None:
        refused_absolute = False
        accepted_absolute = False
        before = self.ekf.mean  # the odometry learns its systematic error from the change
        for name in self._absolute:
            rep = reports.get(name)
            if rep is None or not rep.valid:
                continue
            if not decision.allows(name):
                continue
            c = constraint_of(rep)
            if c is None:
                continue
            spec = decision.merge.get(name, _DEFAULT_SPEC)
            gate = decision.gates.get(name, _DEFAULT_GATE)
            if not gate.quality_ok:
                info.refused[name] = "min_quality not met"
                continue
            outcome = self._apply_with_gate(name, rep, c, spec, gate, t, info)
            if outcome == "applied":
                accepted_absolute = True
            elif outcome == "refused" and self._disagrees(rep):
                refused_absolute = True
                self._contradiction(info, name, t, "far", rep, info.refused.get(name, ""))
        for name in self._absolute:
            rep = reports.get(name)
            if rep is not None and name not in decision.ignore and _contradicts(rep):
                refused_absolute = True
                ev = rep.evidence
                assert ev is not None  # _contradicts reads it
                detail = ("the report says its data contradict the prior"
                          if ev.inconsistent else
                          f"{ev.found} lines found, {ev.matched} matched the map")
                kind = "inconsistent" if ev.inconsistent else "unmatched"
                self._contradiction(info, name, t, kind, rep, detail)
            trusted = decision.gates.get(name, _DEFAULT_GATE).quality_ok
            m2 = (self._grossly_off(rep) if rep is not None and name not in info.applied
                  and trusted else None)
            if rep is not None and m2 is not None:
                c_gross = self._contradiction(
                    info, name, t, "gross", rep,
                    f"squared Mahalanobis distance {m2:.1f} over 16.27 (99.9 %)")
                times = self.gross.setdefault(name, deque())
                times.append(t)
                while times and times[0] < t - self.options.gross_window_s:
                    times.popleft()
                if len(times) >= self.options.gross_count:
                    # e.g. landmarks of known colour say: mirror image
                    self._become_lost(
                        f"{name} grossly off {len(times)} times in "
                        f"{self.options.gross_window_s:g} s (gross_count "
                        f"{self.options.gross_count}), last {_off(c_gross)}")
        if accepted_absolute:
            self.refusals = 0
            if self._odometry is not None:
                after = self.ekf.mean
                self._odometry.fix_accepted(t, np.array(
                    [after[0] - before[0], after[1] - before[1],
                     wrap_angle(float(after[2] - before[2]))]))
        elif refused_absolute:
            self.refusals += 1
            if self.refusals >= self.options.lost_after:
                self._become_lost(
                    f"{self.refusals} cycles in a row with an absolute report refused or "
                    f"contradicting and none applied (lost_after {self.options.lost_after})")

    def _contradiction(self, info: StepInfo, name: str, t: float, kind: str, rep: Report,
                       detail: str) -> Contradiction:
        dist = angle = None
        if rep.pose is not None and rep.status is ReportStatus.POSE:
            mean = self.ekf.mean
            dist = math.hypot(rep.pose.x - float(mean[0]), rep.pose.y - float(mean[1]))
            angle = abs(math.degrees(wrap_angle(rep.pose.theta - float(mean[2]))))
        c = Contradiction(name, t, kind, dist, angle, detail)
        info.contradictions.append(c)
        self.recent.append(c)
        return c

    def _become_lost(self, cause: str) -> None:
        """The estimate is not to be trusted any more: its covariance grows to
        ``lost_prior_sigma_m`` / ``lost_prior_sigma_deg`` (a weak prior: most
        displacements that odometry misses are short, but a kidnap may be anywhere).
        ``cause`` says why, in the engine's figures (``fusion explain``)."""
        if not self.lost:
            self.lost = True
            self.lost_since, self.lost_cause = self.clock, cause
            self.lost_evidence = tuple(self.recent)
            self.scans.clear()
            self._displaced()
            o = self.options
            self.ekf.reset(self.ekf.mean, np.diag([
                o.lost_prior_sigma_m**2, o.lost_prior_sigma_m**2,
                math.radians(o.lost_prior_sigma_deg) ** 2]))
            self.search_prior = (self.ekf.mean, self.ekf.cov)

    def _grossly_off(self, rep: Report) -> float | None:
        """A full pose more than ``gross_m`` / ``gross_deg`` from the estimate, and
        improbable under both covariances (squared Mahalanobis distance over the 99.9 %
        chi-square quantile of 3 degrees of freedom, 16.27): a report that knows itself
        to be poor (a wide covariance) does not count. Returns that squared distance when
        the report is grossly off, else None."""
        if rep.status is not ReportStatus.POSE or rep.pose is None or rep.cov is None:
            return None
        p = rep.pose.to_array()
        if _close(self.ekf.mean, p, self.options.gross_m, self.options.gross_deg):
            return None
        d = p - self.ekf.mean
        d[2] = wrap_angle(float(d[2]))
        try:
            m2 = float(d @ np.linalg.solve(self.ekf.cov + np.asarray(rep.cov), d))
        except np.linalg.LinAlgError:
            return None
        return m2 if m2 > 16.27 else None

    def _disagrees(self, rep: Report) -> bool:
        """A full-pose report far from the estimate (a sign of being lost when repeated)."""
        if rep.status is not ReportStatus.POSE or rep.pose is None:
            return False
        return not _close(self.ekf.mean, rep.pose.to_array(), self.options.lost_min_m,
                          self.options.lost_min_deg)

    def _apply_with_gate(self, name: str, rep: Report, c: Constraint, spec: MergeSpec,
                         gate: Gate, t: float, info: StepInfo) -> str:
        """Merge ``c``, the constraint of ``rep`` (:func:`fusion.merge.constraint_of`,
        built once by the caller), after the gate; ``applied``, ``pending`` or
        ``refused``."""
        mean, cov = self.ekf.mean, self.ekf.cov
        trial = _merge_spec(mean, cov, c, spec)
        if trial is None:
            info.refused[name] = "refused by the merge (gate or singular)"
            return "refused"
        corr = trial[2]
        cx, cy, ct = corr.tolist()
        dist = math.hypot(cx, cy)
        turn = abs(math.degrees(ct))
        large = (gate.max_correction_m is not None and dist > gate.max_correction_m) or (
            gate.max_correction_deg is not None and turn > gate.max_correction_deg)
        if large:
            if gate.confirmations <= 0:
                self.pending.pop(name, None)
                info.refused[name] = f"correction {dist:.2f} m / {turn:.1f} deg over the gate"
                return "refused"
            target = rep.pose.to_array() if rep.pose is not None else compose(mean, corr)
            prev = self.pending.get(name)
            count = 1
            if prev is not None and _close(prev[0], target, self.options.consistent_m,
                                           self.options.consistent_deg):
                count = prev[1] + 1
            if count < gate.confirmations + 1:
                self.pending[name] = (target, count)
                info.refused[name] = (f"large correction {dist:.2f} m / {turn:.1f} deg: "
                                      f"{count} of {gate.confirmations + 1} confirmations")
                return "pending"
            self.pending.pop(name, None)
        else:
            self.pending.pop(name, None)
        _commit(self.ekf, c, spec, trial)
        info.applied.append(name)
        return "applied"

    # ------------------------------------------------------------------ active

    def _active(self, decision: Decision, reports: Mapping[str, Report], t: float,
                info: StepInfo, cycle: Cycle) -> None:
        """Global localization over hypotheses; confirm one, then set the pose to it."""
        opts = self.options
        # the heading-only reports, found once for the cycle (not once per hypothesis)
        headings = _heading_reports(reports)
        self._take_heading(decision, headings, t)
        heading_cs = [c for _, _, c in headings]
        proposed: set[int] = set()
        proposing: set[str] = set()
        for name in self._absolute:
            rep = reports.get(name)
            if rep is None or not rep.valid or not decision.considers(name):
                continue
            cands = list(rep.candidates)
            if not cands and rep.status is ReportStatus.POSE and rep.pose is not None:
                cands = [(rep.pose, 1.0)]
            if not cands:
                continue
            proposing.add(name)
            cov = self._hypothesis_cov(rep.cov)
            for pose, score in cands[: opts.max_hypotheses]:
                p = pose.to_array()
                gain = self._support_gain(score)
                idx = self._match_hypothesis(p)
                if idx is None:
                    prior = self._log_prior(p)
                    self.hypotheses.append(Hypothesis(p, np.array(cov), prior + gain, 1, name))
                    proposed.add(len(self.hypotheses) - 1)
                elif idx not in proposed:
                    h = self.hypotheses[idx]
                    h.pose, h.cov = p, np.array(cov)
                    h.log_support += gain
                    h.hits += 1
                    proposed.add(idx)
        missed = self._track_hypotheses(decision, proposed, proposing, t, cycle)
        miss = math.log(opts.miss_factor)
        for i, h in enumerate(self.hypotheses):
            if (h.source in proposing or i in missed) and i not in proposed:
                # its own localizer proposed others, not this one; or, tracked around it,
                # a localizer found lines of which none matched the map there
                h.log_support += miss
            # other sensors tell mirror images apart: the compass (even a disturbed one is
            # rarely 90 degrees off), the colours and ids of the landmarks seen
            # floored: many mismatching landmarks would underflow the factor to 0
            h.log_support += math.log(max(self._evidence(h.pose, heading_cs, cycle),
                                          _MIN_EVIDENCE))
        if not self.hypotheses:
            return
        fresh = {id(h) for i, h in enumerate(self.hypotheses) if i in proposed}
        self.hypotheses = self._merge_duplicates(self.hypotheses)
        if self.known and not self.lost:
            # a hypothesis was confirmed and the rules keep the engine active: the
            # confirmed pose must not gather so much support that a displacement still
            # going on could not be followed (before a confirmation, the supports are
            # not capped: a cap would also narrow the margins between a pose and its
            # mirror image); after the merging, so that it is a ceiling
            for h in self.hypotheses:
                h.log_support = min(h.log_support, opts.max_log_support)
        # a hypothesis whose pose or support is not finite (odometry of huge values) can
        # never be confirmed: dropped, so that the best one below always exists
        self.hypotheses = [h for h in self.hypotheses if math.isfinite(h.log_support)
                           and finite_array(h.pose)]
        if not self.hypotheses:
            return
        top = self.hypotheses[0].log_support
        self.hypotheses = [h for h in self.hypotheses if h.log_support > top - 12.0][
            : opts.max_hypotheses]
        best = self.hypotheses[0]
        best_proposed = id(best) in fresh
        margin = (best.log_support - self.hypotheses[1].log_support
                  if len(self.hypotheses) > 1 else math.inf)
        confident = best.hits >= opts.confirm_cycles and margin >= math.log(opts.confirm_ratio)
        already_there = self.known and not self.lost and _close(
            self.ekf.mean, best.pose, opts.hypothesis_match_m, opts.hypothesis_match_deg)
        if confident and not already_there:
            self._set_pose(best.pose, best.cov, t)
            info.applied.append(best.source)
            self.hypotheses = [best]
        elif confident and already_there and best.hits > 0 and best_proposed:
            # still active by the rules' word, and the confirmed hypothesis was proposed
            # again this cycle: refine the estimate with that proposal (not with the
            # report's own best pose, which may be another hypothesis)
            c = Constraint(np.eye(3), best.pose.copy(), best.cov,
                           np.array([False, False, True]))
            m = merge(self.ekf.mean, self.ekf.cov, c, "inverse_covariance")
            if m.applied:
                self.ekf.reset(m.pose, m.cov)
                info.applied.append(best.source)
        elif not self.known and not self.ever_known:
            # no pose was ever known (no initial pose): show the best guess so far, with
            # the uncertainty of an unconfirmed guess; after a crash or a kidnap the
            # dead-reckoned estimate is kept until a hypothesis is confirmed
            self.ekf.reset(best.pose, UNKNOWN_COV)

    def _track_hypotheses(self, decision: Decision, proposed: set[int],
                          proposing: set[str], t: float, cycle: Cycle) -> set[int]:
        """Track around the best few hypotheses, and take the results as evidence.

        Each of the ``track_hypotheses`` best hypotheses (by support) is given, as a
        prior, to each localizer of
        ``hypothesis_trackers`` (in ``track`` mode, the cycle's own data, a prior of
        ``track_sigma_m`` / ``track_sigma_deg``): global matching needs two crossing
        lines, tracking makes do with one line or parallel ones; a localizer tracks only
        in a cycle in which its global matching proposed nothing. A fix (full or partial)
        within the match distance refines the hypothesis' pose (a partial one across its
        lines only), counts as a proposal (a hit, ``log(score / score_ref)`` with the
        fraction of the points its lines explain as the score) and is added to
        ``proposed``; a tracker that found lines of which none matches the map there
        puts the hypothesis in the returned set (a miss).

        Parameters
        ----------
        decision : Decision
            The cycle's decision (ignored localizers do not track).
        proposed : set of int
            Indices into ``self.hypotheses`` proposed this cycle; updated in place.
        proposing : set of str
            The localizers that proposed candidates this cycle: their global matching
            already weighed every hypothesis, they do not track.
        t : float
            The cycle's time, seconds.
        cycle : Cycle
            The cycle's records.

        Returns
        -------
        set of int
            Indices of the hypotheses a tracker found no match for.
        """
        opts = self.options
        missed: set[int] = set()
        names = [n for n in opts.hypothesis_trackers if n in self._absolute
                 and n not in proposing and decision.considers(n)]
        if not names or opts.track_hypotheses <= 0 or not self.hypotheses:
            return missed
        order = sorted(range(len(self.hypotheses)),
                       key=lambda i: -self.hypotheses[i].log_support)[: opts.track_hypotheses]
        prior_cov = np.diag([opts.track_sigma_m**2, opts.track_sigma_m**2,
                             math.radians(opts.track_sigma_deg) ** 2])
        for i in order:
            h = self.hypotheses[i]
            for name in names:
                prior = Estimate(t, Pose.from_array(h.pose), prior_cov, Mode.ACTIVE)
                inp = LocalizerInput(cycle, prior, "track", self.track.motion_to_now)
                rep = self.localizers[name].update(inp)
                if not rep.valid or rep.pose is None:
                    ev = rep.evidence
                    if ev is not None and ev.found >= 1 and ev.matched == 0:
                        missed.add(i)
                    continue
                if not _close(h.pose, rep.pose.to_array(), opts.hypothesis_match_m,
                              opts.hypothesis_match_deg):
                    continue
                if rep.status is ReportStatus.POSE:
                    h.pose, h.cov = rep.pose.to_array(), self._hypothesis_cov(rep.cov)
                else:
                    c = constraint_of(rep)
                    if c is None:
                        continue
                    m = merge(h.pose, h.cov, c, "inverse_covariance")
                    if not m.applied:
                        continue
                    h.pose, h.cov = m.pose, m.cov
                share = rep.evidence.inlier_share if rep.evidence is not None else None
                score = share if share is not None else opts.score_ref
                h.log_support += self._support_gain(score)
                h.hits += 1
                proposed.add(i)
                missed.discard(i)
        return missed

    def _hypothesis_cov(self, cov: FloatArray | None) -> FloatArray:
        """The covariance (3, 3) of a hypothesis proposed with a report's covariance
        ``cov``: the report's information plus that of being matched, cycle after cycle,
        within ``hypothesis_match_m`` / ``hypothesis_match_deg`` (what confirms a
        hypothesis). A partial report (one line in view) leaves a direction unobserved,
        with a huge variance along it; taken as it is, a hypothesis confirmed from such
        reports would make the estimate lost at once (its position uncertainty over
        ``lost_sigma_m``), though the repeated proposals place it to within the match
        distance. A full pose's covariance, far tighter, is barely changed."""
        o = self.options
        match_info = np.diag([o.hypothesis_match_m**-2, o.hypothesis_match_m**-2,
                              math.radians(o.hypothesis_match_deg) ** -2])
        if cov is None:
            return np.array(np.diag([0.05**2, 0.05**2, 0.03**2]))
        try:
            out = np.linalg.inv(np.linalg.inv(np.asarray(cov, dtype=np.float64)) + match_info)
        except np.linalg.LinAlgError:
            return np.array(np.linalg.inv(match_info))
        return np.asarray(0.5 * (out + out.T), dtype=np.float64)

    def _merge_duplicates(self, hyps: list[Hypothesis]) -> list[Hypothesis]:
        """Sorted by support, with hypotheses closer than the match distance to a better one
        folded into it (their evidence added: log-sum-exp), so that two localizers, or two
        cycles, proposing the same place do not split its support."""
        out: list[Hypothesis] = []
        for h in sorted(hyps, key=lambda h: -h.log_support):
            for k in out:
                if _close(k.pose, h.pose, self.options.hypothesis_match_m,
                          self.options.hypothesis_match_deg):
                    hi, lo = max(k.log_support, h.log_support), min(k.log_support,
                                                                     h.log_support)
                    k.log_support = hi + math.log1p(math.exp(lo - hi))
                    k.hits = max(k.hits, h.hits)
                    break
            else:
                out.append(h)
        out.sort(key=lambda h: -h.log_support)
        return out

    def _log_prior(self, pose: FloatArray) -> float:
        """Log density (up to a constant) at ``pose`` of the search prior (the estimate as
        it was on entering active, moved with odometry), or of the current estimate."""
        mean, cov = self.search_prior if self.search_prior is not None else (
            self.ekf.mean, self.ekf.cov)
        d = pose - mean
        d[2] = wrap_angle(float(d[2]))
        try:
            # a damaged log's pose far out overflows to inf: as improbable as the cap
            with np.errstate(over="ignore", invalid="ignore"):
                m2 = float(d @ np.linalg.solve(cov, d))
        except np.linalg.LinAlgError:
            return 0.0
        return -0.5 * (min(m2, 100.0) if math.isfinite(m2) else 100.0)

    def _evidence(self, pose: FloatArray, headings: Sequence[Constraint], cycle: Cycle) -> float:
        """How well a hypothesis agrees with this cycle's compass and landmarks, in (0, 1].

        A compass heading more than ``compass_mismatch_deg`` from the hypothesis' heading
        multiplies its support by ``mismatch_factor`` (in a cycle without a heading-only
        report, the kept heading prior, :attr:`heading_fix`, stands for the compass); so
        does each landmark seen whose colour or id names no map landmark within 25
        degrees of its bearing from the hypothesis.

        Parameters
        ----------
        pose : ndarray, shape (3,)
            The hypothesis ``field_T_base``, metres and radians.
        headings : sequence of Constraint
            The constraints of the cycle's heading-only reports, in the reports' order
            (:func:`_heading_reports`, found once a cycle by :meth:`_active`).
        cycle : Cycle
            The cycle's records (the landmarks seen).
        """
        factor = 1.0
        bad = self.options.mismatch_factor
        heading_seen = False
        for c in headings:
            heading_seen = True
            if (abs(wrap_angle(float(pose[2]) - float(c.z[0])))
                    > math.radians(self.options.compass_mismatch_deg)):
                factor *= bad
        if (not heading_seen and self.heading_fix is not None
                and abs(wrap_angle(float(pose[2]) - self.heading_fix[0]))
                > math.radians(self.options.compass_mismatch_deg)):
            factor *= bad
        lms = self.field_map.landmarks
        if not lms:
            return factor
        for rec in cycle.records:
            if not isinstance(rec, LandmarksRecord):
                continue
            for ob in rec.observations:
                if ob.id is None and ob.color is None:
                    continue  # an anonymous corner fits many places: no evidence
                cands = [lm for lm in lms if (ob.id is not None and lm.id == ob.id) or (
                    ob.id is None and lm.kind == ob.kind and lm.color == ob.color)]
                if not cands:
                    continue
                best = min(
                    abs(wrap_angle(math.atan2(lm.position[1] - float(pose[1]),
                                              lm.position[0] - float(pose[0]))
                                   - float(pose[2]) - ob.bearing))
                    for lm in cands
                )
                if best > math.radians(25.0):
                    factor *= bad
        return factor

    def _match_hypothesis(self, pose: FloatArray) -> int | None:
        for i, h in enumerate(self.hypotheses):
            if _close(h.pose, pose, self.options.hypothesis_match_m,
                      self.options.hypothesis_match_deg):
                return i
        return None


# ---------------------------------------------------------------------- helpers


_MIN_EVIDENCE = 1e-300
"""The smallest evidence factor a cycle gives a hypothesis (its log stays finite)."""


def _heading_only(rep: Report) -> Constraint | None:
    """The constraint of ``rep`` when it is a heading-only partial fix (the compass's:
    ``H = [[0, 0, 1]]``), else None."""
    c = rep.constraint
    if (rep.status is ReportStatus.PARTIAL and c is not None and c.H.shape == (1, 3)
            and np.allclose(c.H, [[0.0, 0.0, 1.0]])):
        return c
    return None


def _heading_reports(reports: Mapping[str, Report]) -> list[tuple[str, Report, Constraint]]:
    """The heading-only partial fixes among ``reports`` (see :func:`_heading_only`), as
    ``(name, report, constraint)``, in the reports' order."""
    found: list[tuple[str, Report, Constraint]] = []
    for name, rep in reports.items():
        c = _heading_only(rep)
        if c is not None:
            found.append((name, rep, c))
    return found


def _contradicts(rep: Report) -> bool:
    """A report whose data contradicts the prior (:attr:`MatchEvidence.contradicts`): it
    says so (``inconsistent``), or, without a result, it found structure (two lines or
    more) of which nothing matched the map."""
    ev = rep.evidence
    if ev is None:
        return False
    return ev.inconsistent or (rep.status is ReportStatus.NONE and ev.contradicts)


def _off(c: Contradiction) -> str:
    """``hough 1.23 m / 4.5 deg from the estimate`` (or the detail without a pose)."""
    if c.distance_m is None or c.angle_deg is None:
        return f"{c.source}: {c.detail}"
    return f"{c.source} {c.distance_m:.2f} m / {c.angle_deg:.1f} deg from the estimate"
def _minus(a: FloatArray, b: FloatArray) -> FloatArray:
    """``a - b`` of two poses (3,), the heading wrapped (field frame)."""
    (a0, a1, a2), (b0, b1, b2) = a.tolist(), b.tolist()
    return np.array([a0 - b0, a1 - b1, wrap_angle(a2 - b2)])


def _close(a: FloatArray, b: FloatArray, dist_m: float, angle_deg: float) -> bool:
    return bool(
        math.hypot(float(a[0] - b[0]), float(a[1] - b[1])) <= dist_m
        and abs(math.degrees(wrap_angle(float(a[2] - b[2])))) <= angle_deg
    )


class _Exclusive:
    """Holds an engine's lock for one call, or raises when another thread holds it."""

    __slots__ = ("_lock", "_what")

    def __init__(self, lock: threading.Lock, what: str) -> None:
        self._lock = lock
        self._what = what

    def __enter__(self) -> None:
        if not self._lock.acquire(blocking=False):
            raise RuntimeError(
                f"Engine.{self._what}() while another thread is inside this engine: use "
                "one engine per thread, or hold one lock around every call to a shared one")

    def __exit__(self, *exc: object) -> None:
        self._lock.release()


_MODE_VALUE: dict[Mode, str] = {m: m.value for m in Mode}
"""Each mode's ``value`` (a dictionary look-up is cheaper than the enum's property)."""

_DEFAULT_SPEC = MergeSpec()
"""The merge of a localizer the decision names no spec for (frozen: shared)."""

_DEFAULT_GATE = Gate()
"""The gate of a localizer the decision names no gate for (frozen: shared)."""


@lru_cache(maxsize=64)
def _groups(spec: MergeSpec) -> tuple[tuple[MergeMethod, tuple[str, ...]], ...]:
    """Components grouped by merge method, heading first (as the paper corrects it).

    Cached: a spec is frozen, and the rules use a handful of them."""
    order: dict[MergeMethod, list[str]] = {}
    for comp in ("theta", "x", "y"):
        order.setdefault(getattr(spec, comp), []).append(comp)
    return tuple((method, tuple(comps)) for method, comps in order.items())


def _merge_spec(
    mean: FloatArray,
    cov: FloatArray,
    c: Constraint,
    spec: MergeSpec,
) -> tuple[FloatArray, FloatArray, FloatArray] | None:
    """Merge ``c`` into ``(mean, cov)`` per the spec's per-component methods.

    Components with different methods are merged group by group, heading first. Returns
    the new pose (3,), covariance (3, 3) and the correction (3,, heading wrapped), or None
    when nothing could be applied (gate, singular geometry). The state is not touched: the
    caller commits it (see :func:`_commit`).
    """
    # merge() never writes into its inputs and returns new arrays: no copies needed
    groups = _groups(spec)
    if len(groups) == 1:  # one method for every component (the usual spec)
        method, comps = groups[0]
        r = merge(mean, cov, c, method, components=comps, factor=spec.factor)
        # its correction is the pose - mean computed below, the same float operations
        return (r.pose, r.cov, r.correction) if r.applied else None
    pose, P = mean, cov
    changed = False
    for method, comps in groups:
        r = merge(pose, P, c, method, components=comps, factor=spec.factor)
        if r.applied:
            pose, P = r.pose, r.cov
            changed = True
    if not changed:
        return None
    # pose - mean, heading wrapped, in plain floats (the same float64 subtractions)
    (p0, p1, p2), (m0, m1, m2) = pose.tolist(), mean.tolist()
    corr = np.array([p0 - m0, p1 - m1, wrap_angle(p2 - m2)])
    return pose, P, corr


def _commit(ekf: PoseEKF, c: Constraint, spec: MergeSpec,
            merged: tuple[FloatArray, FloatArray, FloatArray]) -> None:
    """Write a merge into the filter. A spec that is ``ekf`` on all three components goes
    through filterpy's update (:meth:`PoseEKF.update_constraint`), which computes what
    ``fusion.merge.merge(..., "ekf")`` did (tests/test_merge.py checks the two agree);
    the others are written back as they were computed."""
    if spec.x == spec.y == spec.theta == "ekf" and ekf.update_constraint(c).accepted:
        return
    ekf.reset(merged[0], merged[1])
