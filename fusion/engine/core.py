"""The engine: one control cycle at a time, predict, localize, decide, merge, explain.

See the package's docstring (:mod:`fusion.engine`) for the steps of a cycle.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import replace

import numpy as np

from fusion.ekf import PoseEKF
from fusion.engine.active import (
    Challenger,
    challenge,
    support_gain,
    take_heading,
    track_hypotheses,
    window_cycle,
)
from fusion.engine.apply import (
    DEFAULT_GATE,
    DEFAULT_SPEC,
    GateInput,
    gate_and_merge,
    heading_reference,
    pose_reference,
)
from fusion.engine.contradictions import (
    UnmatchedRun,
    contradicts,
    describe,
    disagrees,
    grossly_off,
    matches_nothing,
    places,
    sees_structure,
)
from fusion.engine.hold import hold_step, minus, release_step
from fusion.engine.hypotheses import (
    MIN_EVIDENCE,
    Hypothesis,
    close,
    confirmed_cov,
    evidence,
    heading_reports,
    hypothesis_cov,
    log_prior,
    match_hypothesis,
    merge_duplicates,
)
from fusion.engine.info import Contradiction, StepInfo, StepTiming, spreads
from fusion.engine.noise_scale import NoiseScale
from fusion.engine.options import Decider, EngineOptions
from fusion.engine.usual import UsualFraction
from fusion.geometry import compose, wrap_angle
from fusion.merge import constraint_of, merge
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
    Mode,
    Pose,
    RangePointsRecord,
    Report,
    ReportStatus,
    finite_array,
    finite_state,
)
from fusion.warmup import VARIANTS as WARMUP_VARIANTS
from fusion.warmup import warmup_cycles
from localizers.base import (
    Displaceable,
    HeadingReferenced,
    Localizer,
    LocalizerInput,
    MatchMode,
    MotionSource,
    PoseCorrelated,
    PoseReferenced,
)
from localizers.odometry_calib import PoseUpdate
from rules.decision import Decision
from rules.schema import Value, namespace_from_reports

__all__ = ["LOOK_AROUND", "Engine"]

LOOK_AROUND = "look_around"
"""The ``request`` an estimate carries while the engine localizes actively: stop and turn
to look around (a closed-loop robot performs it; a replay just records it)."""


class Engine:
    """The fusion engine for one robot on one map.

    Parameters
    ----------
    field_map : FieldMap
        The reference map.
    localizers : Mapping[str, Localizer]
        The localizers to run, by name (the robot configuration's order is the order in
        which their results are merged). An odometry localizer among them
        (a :class:`~localizers.base.MotionSource`, e.g.
        :class:`~localizers.odometry.OdometryLocalizer`) provides jump detection and the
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
        odo = [loc for loc in self.localizers.values() if isinstance(loc, MotionSource)]
        self._odometry: MotionSource | None = odo[0] if odo else None
        self._correlated = (self._odometry if isinstance(self._odometry, PoseCorrelated)
                            else None)
        self._absolute = [n for n, loc in self.localizers.items()
                          if not isinstance(loc, MotionSource)]
        self._referenced: list[tuple[str, HeadingReferenced]] = [
            (n, loc) for n, loc in self.localizers.items() if isinstance(loc, HeadingReferenced)]
        self._learners = frozenset(n for n, _ in self._referenced)
        self._posed: list[tuple[str, PoseReferenced]] = [
            (n, loc) for n, loc in self.localizers.items() if isinstance(loc, PoseReferenced)]
        self._pose_learners = frozenset(n for n, _ in self._posed)
        self.ekf = PoseEKF(self.options.alpha)
        o = self.options
        self._noise = NoiseScale(o.noise, o.alpha) if o.noise.enabled else None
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
        # the time of the first refusal of the current span (lost_after_s); None: the
        # next refusal starts one
        self.refused_since: float | None = None
        # each absolute localizer's run of views whose structure matches nothing, with no
        # position fix applied (lost_unmatched_s)
        self.unmatched: dict[str, UnmatchedRun] = {}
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
        # per localizer: how much of its data the map usually explains on this log
        self.usual: dict[str, UsualFraction] = {}
        # per localizer: the pose its global matching puts up against the track
        self.challengers: dict[str, Challenger] = {}
        self.ekf.reset(np.zeros(3), UNKNOWN_COV)
        if self._noise is not None:
            self._noise.reset()
            self.ekf.alpha = self._noise.alpha()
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
        pred_cov = self.ekf.cov
        if (not finite_state(self.ekf.mean, pred_cov) or pred_cov[0, 0] < 0.0
                or pred_cov[1, 1] < 0.0 or pred_cov[2, 2] < 0.0):
            # the prediction overflowed, or a covariance no state can have: not applied
            self._replace_state(start_mean, start_cov)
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
        challenged: set[str] = set()
        if strategy is Mode.PASSIVE and match_mode == "track" and self.known and not self.lost:
            challenged = self._challenge(decision, reports, cycle, now, info)
        else:
            self.challengers.clear()
        if strategy is not Mode.ACTIVE and self.known and not self.lost:
            # a scan that a challenger explains clearly better does not teach what is
            # usual here (a wrong track would lower the figure that exposes it); a scan
            # explained less than usual that global matching explains no better does
            # (the building, not the pose)
            applied = info.held_applied if strategy is Mode.HOLD else info.applied
            self._learn_usual(reports, [n for n in applied if n not in challenged])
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
            self._replace_state(prior_mean, prior_cov)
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
        shown = None if self.held is None else minus(self.ekf.mean, self.held)
        self.track.take(cycle.odometry)
        u: FloatArray | None = None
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
                extra_cov = inc.extra_cov
        if u is None:  # no odometry localizer, or its first record
            u = self.track.increment()
        if not finite_array(u):
            # odometry of huge values (a sum that overflows): the motion is unknown, not
            # applied; the estimate stays finite
            u, extra_cov = np.zeros(3), None
            if self._correlated is not None:
                self._correlated.decorrelate()
        if self._noise is not None:
            self._noise.predicted(self.ekf.mean, u)
            self.info.noise_scale = self._noise.scale
        self.ekf.predict(u)
        if shown is not None:
            self.held = minus(self.ekf.mean, compose(shown, u))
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
        for name, ch in list(self.challengers.items()):
            self.challengers[name] = replace(ch, pose=compose(ch.pose, u))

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

    def _replace_state(self, pose: FloatArray, cov: FloatArray) -> None:
        """Set the filter's state other than by a prediction or a passive merge (lost, an
        active refinement, a fallback): the odometry's calibration is no longer
        correlated with the pose as it knew it."""
        self.ekf.reset(pose, cov)
        if self._correlated is not None:
            self._correlated.decorrelate()

    def _set_pose(self, pose: FloatArray, cov: FloatArray, t: float) -> None:
        self.ekf.reset(pose, cov)
        self.known = True
        self.ever_known = True
        self.lost = False
        self.lost_since, self.lost_cause, self.lost_evidence = None, "", ()
        self.refusals = 0
        self.unmatched.clear()
        self.gross.clear()
        self.pending.clear()
        self.hypotheses.clear()
        self.challengers.clear()
        self.held = None  # a new pose is shown as it is
        self.mode = Mode.PASSIVE
        if self._noise is not None:
            self._noise.restart()
        if self._odometry is not None:
            self._odometry.fix_accepted(t)

    def _remember_scans(self, cycle: Cycle, now: float) -> None:
        """Keep recent scans, with the odometry pose at their time, for the active window."""
        for rec in cycle.records:
            if isinstance(rec, RangePointsRecord) and len(rec.points):
                self.scans.append((rec.t, self.track.odom_at(rec.t), rec.points))
        while self.scans and self.scans[0][0] < now - self.options.window_s:
            self.scans.popleft()

    def _run_localizers(self, cycle: Cycle, prior: Estimate,
                        mode: MatchMode) -> dict[str, Report]:
        reports: dict[str, Report] = {}
        if self._odometry is not None and self._odo_report is not None:
            reports[self._odometry.name] = self._odo_report
        data = (window_cycle(cycle, self.scans, self.track.odom_at(prior.t),
                             self.options.window_max_points)
                if mode == "global" and len(self.scans) > 1 else cycle)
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

    def _displaced(self) -> None:
        """Tell the localizers that compare their data with odometry's that the robot may
        have been moved without odometry seeing it (:class:`localizers.base.Displaceable`:
        the compass's turn test must not hold a crash's own turn against it)."""
        for loc in self.localizers.values():
            if isinstance(loc, Displaceable):
                loc.displaced()

    def _challenge(self, decision: Decision, reports: Mapping[str, Report], cycle: Cycle,
                   t: float, info: StepInfo) -> set[str]:
        """The challenger: a scan the track explains less than usual is matched globally
        too, and a pose that explains clearly more than the track on ``challenge_scans``
        such scans in a row becomes the estimate (:func:`fusion.engine.active.challenge`).

        A wrong track that still explains half of each scan (a corridor's walls seen 2 m
        off) neither makes the rules go active nor the EKF refuse its fixes for many
        scans; the scans' own global matching tells it apart from the true pose, which
        explains them as well as tracked scans usually are. A scan that is explained as
        usual (or none of the challengers' poses) ends a challenge; a false start costs
        a global matching, never the estimate. Returns the localizers that had a
        challenger on this cycle's data (their reports do not teach the usual
        fraction)."""
        o = self.options
        challenged: set[str] = set()
        if o.challenge_below <= 0.0:
            return challenged
        for name in self._absolute:
            rep = reports.get(name)
            usual = self.usual.get(name)
            value = usual.value() if usual is not None else None
            if rep is None or rep.explained is None or value is None:
                continue  # no scan this cycle (or not learned yet): a challenger waits
            if rep.explained >= o.challenge_below * value or not decision.considers(name):
                self.challengers.pop(name, None)
                continue
            prior = Estimate(t, Pose.from_array(self.ekf.mean), self.ekf.cov, self.mode)
            begin = time.perf_counter()
            glob = self.localizers[name].update(
                LocalizerInput(cycle, prior, "global", self.track.motion_to_now))
            self._localizer_ms[name] = (self._localizer_ms.get(name, 0.0)
                                        + 1e3 * (time.perf_counter() - begin))
            ch = challenge(self.challengers.get(name), rep.explained, value, glob,
                           self.ekf.mean, o)
            if ch is None:
                self.challengers.pop(name, None)
                continue
            self.challengers[name] = ch
            challenged.add(name)
            mean = self.ekf.mean
            dist = math.hypot(float(ch.pose[0] - mean[0]), float(ch.pose[1] - mean[1]))
            angle = abs(math.degrees(wrap_angle(float(ch.pose[2] - mean[2]))))
            c = Contradiction(name, t, "challenged", dist, angle,
                              f"the track explains {ch.track_explained:.0%} of the scan "
                              f"(usual {value:.0%}), a pose found globally "
                              f"{ch.explained:.0%} ({ch.wins} of {o.challenge_scans} scans)")
            info.contradictions.append(c)
            self.recent.append(c)
            if ch.wins >= o.challenge_scans:
                self._set_pose(ch.pose, ch.cov, t)
                info.applied = [n for n in info.applied if n != name] + [name]
                break
        return challenged

    def _learn_usual(self, reports: Mapping[str, Report], applied: Sequence[str]) -> None:
        """Learn the usual explained fraction from the fixes applied while tracking."""
        o = self.options
        for name in applied:
            rep = reports.get(name)
            if rep is None or rep.explained is None or not math.isfinite(rep.explained):
                continue
            usual = self.usual.get(name)
            if usual is None:
                usual = self.usual[name] = UsualFraction(
                    o.explained_history, o.explained_min, o.explained_percentile)
            usual.add(rep.explained)

    def _engine_figures(self, t: float, dt: float, cov: FloatArray) -> dict[str, Value]:
        sx, sy, pos, st = spreads(cov)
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
            **{f"{name}.explained_usual": u.value() for name, u in self.usual.items()},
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
            held = hold_step(held, mean, prior_mean)
        elif held is not None:
            held = release_step(held, decision.release, dt)
        self.held = held
        if held is None:
            return mean, cov
        info.held = (float(held[0]), float(held[1]), float(held[2]))
        info.release = decision.release
        return minus(mean, held), cov + np.outer(held, held)

    # ------------------------------------------------------------------ passive

    def _passive(self, decision: Decision, reports: Mapping[str, Report], t: float,
                 info: StepInfo) -> None:
        refused_absolute = False
        accepted_absolute = False
        placed = False  # a position-observing fix applied: the refusals' run ends
        # the odometry's systematic error is conditioned on what the merges do to the pose
        before, before_cov = self.ekf.mean, self.ekf.cov
        # the odometry's random error is learnt from the first fix of the cycle (the prior
        # of the others is its posterior)
        learn = self._noise is not None and self.known and not self.lost
        for name in self._absolute:
            rep = reports.get(name)
            if rep is None or not rep.valid:
                continue
            if not decision.allows(name):
                continue
            c = constraint_of(rep)
            if c is None:
                continue
            spec = decision.merge.get(name, DEFAULT_SPEC)
            gate = decision.gates.get(name, DEFAULT_GATE)
            if not gate.quality_ok:
                info.refused[name] = "min_quality not met"
                continue
            sample = None
            if learn and self._noise is not None:
                sample = self._noise.sample(self.ekf.mean, self.ekf.cov, c)
                learn = False
            outcome = gate_and_merge(self.ekf, self.pending, GateInput(name, rep, c, spec, gate),
                                     self.options, info)
            if sample is not None and self._noise is not None and outcome != "pending":
                self._noise.observe(sample)
            if outcome == "applied":
                accepted_absolute = True
                placed = placed or places(c)
            elif outcome == "refused" and disagrees(rep, self.ekf.mean, self.options):
                refused_absolute = True
                self._contradiction(info, name, t, "far", rep, info.refused.get(name, ""))
        for name in self._absolute:
            rep = reports.get(name)
            if rep is not None and name not in decision.ignore and contradicts(rep):
                refused_absolute = True
                ev = rep.evidence
                assert ev is not None  # _contradicts reads it
                detail = ("the report says its data contradict the prior"
                          if ev.inconsistent else
                          f"{ev.found} lines found, {ev.matched} matched the map")
                kind = "inconsistent" if ev.inconsistent else "unmatched"
                c_bad = self._contradiction(info, name, t, kind, rep, detail)
                if ev.inconsistent:
                    # data the localizer judges the estimate cannot explain, seen again
                    # and again while other fixes keep being applied, count as a gross
                    # contradiction does
                    self._gross_run(name, t, c_bad)
            trusted = decision.gates.get(name, DEFAULT_GATE).quality_ok
            m2 = (grossly_off(rep, self.ekf.mean, self.ekf.cov, self.options)
                  if rep is not None and name not in info.applied and trusted else None)
            if rep is not None and m2 is not None:
                c_gross = self._contradiction(
                    info, name, t, "gross", rep,
                    f"squared Mahalanobis distance {m2:.1f} over 16.27 (99.9 %)")
                self._gross_run(name, t, c_gross)
        if (accepted_absolute and (self._referenced or self._posed) and self.known
                and not self.lost and not self.rules_active and not info.contradictions):
            # a reference only while tracking, from a cycle without contradictions: not
            # a global match's, nor a fix the engine doubts
            ref = heading_reference(reports, info.applied, self._learners)
            if ref is not None:
                for name, loc in self._referenced:
                    if decision.allows(name):
                        loc.heading_reference(t, ref[1], ref[2])
            fix = pose_reference(reports, info.applied, self._pose_learners)
            if fix is not None:
                for name, pl in self._posed:
                    if decision.allows(name):
                        pl.pose_reference(t, fix[1], fix[2])
        if accepted_absolute:
            if self._noise is not None:
                self._noise.restart()
                self.ekf.alpha = self._noise.alpha()
            if self._odometry is not None:
                self._odometry.fix_accepted(
                    t, PoseUpdate(before, before_cov, self.ekf.mean, self.ekf.cov))
        if placed:
            self.refusals = 0
        else:
            self._count_refusal(refused_absolute, decision, reports, t)
        self._unmatched_run(placed, decision, reports, t)

    def _gross_run(self, name: str, t: float, c: Contradiction) -> None:
        """Lost when ``name`` contradicted the estimate grossly ``gross_count`` times within
        ``gross_window_s`` (e.g. landmarks of known colour say: mirror image)."""
        o = self.options
        times = self.gross.setdefault(name, deque())
        times.append(t)
        while times and times[0] < t - o.gross_window_s:
            times.popleft()
        if len(times) >= o.gross_count:
            self._become_lost(
                f"{name} grossly off {len(times)} times in {o.gross_window_s:g} s "
                f"(gross_count {o.gross_count}), last {describe(c)}")

    def _count_refusal(self, refused: bool, decision: Decision,
                       reports: Mapping[str, Report], t: float) -> None:
        """A cycle without a position fix applied: a refused or contradicting absolute
        report (``refused``) adds to the run of refusals; what the others saw decides
        whether the run's span goes on."""
        if refused:
            if self.refusals == 0 or self.refused_since is None:
                self.refused_since = t
            self.refusals += 1
            self._refusals_run(t)
            return
        spoke = [rep for rep in (reports.get(n) for n in self._absolute
                                 if n not in decision.ignore) if sees_structure(rep)]
        if any(not matches_nothing(rep) for rep in spoke):
            # the data of this cycle fit the estimate without placing it (lines matched,
            # no position fix applied): the refusals' count goes on, but the span ends
            # here. The span stands for a sensor slower than the loop, silent between its
            # refusals; a sensor that spoke and said nothing against the estimate is not
            # silent, and bridging its inconclusive cycles would make a fast camera lost
            # on a third of the refusals the count asks for
            self.refused_since = None
        elif spoke and self.refusals:
            # only structure that matches nothing at the estimate (one line): not a
            # contradiction to count, but no sign that the estimate fits either, so the
            # span runs on through it
            self._refusals_run(t)

    def _refusals_run(self, t: float) -> None:
        """Lost after ``lost_after`` refused or contradicted cycles in a row, or after
        ``lost_min_refusals`` of them spanning ``lost_after_s``."""
        o = self.options
        span = 0.0 if self.refused_since is None else t - self.refused_since
        if self.refusals >= o.lost_after or (
                o.lost_after_s is not None and self.refusals >= o.lost_min_refusals
                and span >= o.lost_after_s):
            self._become_lost(
                f"{self.refusals} cycles in a row over {span:.2f} s with an absolute "
                f"report refused or contradicting and none applied (lost_after "
                f"{o.lost_after}, or {o.lost_min_refusals} over lost_after_s "
                f"{o.lost_after_s})")

    def _unmatched_run(self, placed: bool, decision: Decision, reports: Mapping[str, Report],
                       t: float) -> None:
        """Lost when an absolute localizer's run of views whose structure matches nothing,
        with no position fix applied, lasts ``lost_unmatched_s`` and holds
        ``lost_unmatched_min`` lines (:class:`~fusion.engine.contradictions.UnmatchedRun`):
        one line that fits nothing at the estimate neither fits nor contradicts it, but a
        run of them after a silent kidnap does (the compass, turned with the robot, flags
        itself disturbed by its own turn test and says nothing)."""
        o = self.options
        if placed or o.lost_unmatched_s is None:
            self.unmatched.clear()
            return
        for name in self._absolute:
            if name in decision.ignore:
                continue
            rep = reports.get(name)
            run = UnmatchedRun.after(self.unmatched.get(name), t, rep, o.lost_unmatched_s,
                                     o.lost_unmatched_min)
            if run is None:
                continue
            self.unmatched[name] = run
            if (matches_nothing(rep) and t - run.since >= o.lost_unmatched_s
                    and run.lines >= o.lost_unmatched_min):
                self._become_lost(run.cause(name, t, o.lost_unmatched_s, o.lost_unmatched_min))
                return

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
            self._replace_state(self.ekf.mean, np.diag([
                o.lost_prior_sigma_m**2, o.lost_prior_sigma_m**2,
                math.radians(o.lost_prior_sigma_deg) ** 2]))
            self.search_prior = (self.ekf.mean, self.ekf.cov)

    # ------------------------------------------------------------------ active

    def _active(self, decision: Decision, reports: Mapping[str, Report], t: float,
                info: StepInfo, cycle: Cycle) -> None:
        """Global localization over hypotheses; confirm one, then set the pose to it."""
        opts = self.options
        # the heading-only reports, found once for the cycle (not once per hypothesis)
        headings = heading_reports(reports)
        self.heading_fix = take_heading(self.heading_fix, decision, headings, t, opts)
        heading_cs = [c for _, _, c in headings]
        proposed: set[int] = set()
        proposing: set[str] = set()
        # new hypotheses are weighed by the search prior (the estimate as it was on
        # entering active, moved with odometry), or by the current estimate
        prior_mean, prior_cov = (self.search_prior if self.search_prior is not None
                                 else (self.ekf.mean, self.ekf.cov))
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
            cov = hypothesis_cov(rep.cov, opts)
            for pose, score in cands[: opts.max_hypotheses]:
                p = pose.to_array()
                gain = support_gain(score, opts)
                idx = match_hypothesis(self.hypotheses, p, opts)
                if idx is None:
                    prior = log_prior(p, prior_mean, prior_cov)
                    self.hypotheses.append(Hypothesis(p, np.array(cov), prior + gain, 1, name))
                    proposed.add(len(self.hypotheses) - 1)
                elif idx not in proposed:
                    h = self.hypotheses[idx]
                    h.pose, h.cov = p, np.array(cov)
                    h.log_support += gain
                    h.hits += 1
                    proposed.add(idx)
        trackers = {n: self.localizers[n] for n in opts.hypothesis_trackers
                    if n in self._absolute and n not in proposing and decision.considers(n)}
        missed = track_hypotheses(self.hypotheses, trackers, proposed, cycle,
                                  self.track.motion_to_now, t, opts)
        miss = math.log(opts.miss_factor)
        for i, h in enumerate(self.hypotheses):
            if (h.source in proposing or i in missed) and i not in proposed:
                # its own localizer proposed others, not this one; or, tracked around it,
                # a localizer found lines of which none matched the map there
                h.log_support += miss
            # other sensors tell mirror images apart: the compass (even a disturbed one is
            # rarely 90 degrees off), the colours and ids of the landmarks seen
            # floored: many mismatching landmarks would underflow the factor to 0
            h.log_support += math.log(max(evidence(h.pose, heading_cs, self.heading_fix, cycle,
                                                   self.field_map, opts),
                                          MIN_EVIDENCE))
        if not self.hypotheses:
            return
        fresh = {id(h) for i, h in enumerate(self.hypotheses) if i in proposed}
        self.hypotheses = merge_duplicates(self.hypotheses, opts)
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
        confident = (best.hits >= opts.confirm_cycles
                     and margin >= math.log(opts.confirm_ratio)
                     and best.log_support >= opts.confirm_min_support)
        already_there = self.known and not self.lost and close(
            self.ekf.mean, best.pose, opts.hypothesis_match_m, opts.hypothesis_match_deg)
        if confident and not already_there:
            self._set_pose(best.pose, confirmed_cov(best.cov, opts), t)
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
                self._replace_state(m.pose, m.cov)
                info.applied.append(best.source)
        elif not self.ever_known or (not self.known and not self.lost
                                     and best.log_support >= opts.confirm_min_support):
            # nothing confirmed yet (no initial pose, or a displacement since the rules
            # said active): show the best guess so far, with the uncertainty of an
            # unconfirmed guess. After a displacement the dead-reckoned pose is off by
            # the displacement, and the best hypothesis is most often the pose confirmed
            # a few cycles later; but a pose the prior makes less likely than the
            # reference (one far from where the robot was, proposed once or twice) may be
            # all that was proposed yet. Lost, the dead-reckoned pose stays: being lost
            # is inferred from the data, and is now and then wrong
            self._replace_state(best.pose, UNKNOWN_COV)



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
