"""Replaying a log through a fusion policy: the library function behind ``fusion run``.

A *policy* turns cycles into estimates. Every policy implements :class:`Policy`; the
built-in ``odometry`` policy (:class:`DeadReckoning`) lives here, the rule engine and the
EKF elsewhere. :func:`replay` streams a log's cycles through a policy and writes exactly
one estimate per valid odometry record, never a non-finite one.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Protocol, TypeAlias

import numpy as np
import orjson

from fusion.geometry import compose, interpolate_pose, relative
from fusion.logio import EstimatesWriter, LogWarning, ReadStats, read_cycles
from fusion.types import (
    ContextRecord,
    Cycle,
    Estimate,
    FloatArray,
    InitialPoseRecord,
    Mode,
    OdometryRecord,
    Pose,
    Record,
    finite_state,
)
from localizers.motion import FourAlpha, predict

__all__ = [
    "UNKNOWN_COV",
    "CycleHook",
    "DeadReckoning",
    "OdometryTrack",
    "Policy",
    "ReplaySummary",
    "replay",
    "trace_record",
]

UNKNOWN_COV: FloatArray = np.diag([1.0e4, 1.0e4, math.pi**2])
"""Covariance of a pose that is not known at all: 100 m and pi rad standard deviation."""

DEFAULT_INITIAL_COV: FloatArray = np.diag([0.01**2, 0.01**2, math.radians(1.0) ** 2])
"""Covariance of an ``initial_pose`` record that gives none: 1 cm and 1 deg."""


CycleHook: TypeAlias = "Callable[[Cycle, Estimate, Policy], None]"
"""Called by :func:`replay` after each cycle with the cycle, its estimate and the policy
(whose ``info`` then holds the cycle's account): progress bars, MCAP writers."""


class Policy(Protocol):
    """Something that turns a log's cycles into estimates, one per cycle."""

    name: str
    """Shown in summaries and reports."""

    late_dropped: int
    """How many late records the last :meth:`step` dropped (the rest it used)."""

    def reset(self) -> None:
        """Forget everything: the next cycle starts a new log."""

    def step(self, cycle: Cycle) -> Estimate:
        """Process one cycle and return its estimate (finite pose, ``field`` frame)."""


@dataclass
class OdometryTrack:
    """The last two cumulative odometry poses, to find the motion between any two times.

    The engine's clock never goes back: a late odometry record (stamped before the
    previous one) is integrated as motion, but time stays at the latest cycle.
    """

    t: float | None = None
    pose: FloatArray | None = None
    prev_t: float | None = None
    prev_pose: FloatArray | None = None

    def advance(self, rec: OdometryRecord) -> FloatArray:
        """Take the cycle's odometry record; return the increment ``base(prev)_T_base(now)``.

        The first record gives a zero increment.
        """
        self.take(rec)
        return self.increment()

    def take(self, rec: OdometryRecord) -> None:
        """Take the cycle's odometry record (:meth:`advance` without the increment, for a
        caller that has it from elsewhere: the engine's odometry localizer)."""
        now = rec.pose.to_array()
        self.prev_t, self.prev_pose = self.t, self.pose
        self.t = rec.t if self.t is None else max(self.t, rec.t)
        self.pose = now

    def increment(self) -> FloatArray:
        """``base(prev)_T_base(now)`` between the last two records taken; zero after the
        first (or before any)."""
        if self.prev_pose is None or self.pose is None:
            return np.zeros(3)
        return relative(self.prev_pose, self.pose)

    def odom_at(self, t: float) -> FloatArray:
        """Cumulative odometry pose (``odom`` frame) at time ``t``, interpolated linearly
        between the last two records (held at the ends)."""
        if self.pose is None or self.t is None:
            raise RuntimeError("odom_at() before the first odometry record")
        if self.prev_pose is None or self.prev_t is None or t >= self.t:
            return self.pose
        if t <= self.prev_t or self.t <= self.prev_t:
            return self.prev_pose
        frac = (t - self.prev_t) / (self.t - self.prev_t)
        return interpolate_pose(self.prev_pose, self.pose, frac)

    def motion_to_now(self, t: float) -> FloatArray:
        """``base(t)_T_base(now)``: how the robot moved from time ``t`` to the last cycle."""
        if self.pose is None:
            raise RuntimeError("motion_to_now() before the first odometry record")
        return relative(self.odom_at(t), self.pose)

    def reset(self) -> None:
        """Forget the odometry history."""
        self.t = self.pose = self.prev_t = self.prev_pose = None


def initial_pose_at_cycle(
    rec: InitialPoseRecord, track: OdometryTrack
) -> tuple[FloatArray, FloatArray]:
    """An ``initial_pose`` record brought to the current cycle's time.

    Returns
    -------
    pose : ndarray, shape (3,)
        ``field_T_base(now)``: the record's pose moved by the odometry since its time.
    cov : ndarray, shape (3, 3)
        The record's covariance (or :data:`DEFAULT_INITIAL_COV`).
    """
    pose = compose(rec.pose.to_array(), track.motion_to_now(rec.t))
    cov = rec.cov if rec.cov is not None else DEFAULT_INITIAL_COV
    return pose, np.array(cov, dtype=np.float64)


class DeadReckoning:
    """The ``odometry`` policy: integrate odometry from the initial pose, nothing else.

    Covariance grows with the four-alpha model. Without an ``initial_pose`` the start is
    unknown: the pose starts at the origin with :data:`UNKNOWN_COV`. A later
    ``initial_pose`` record (a referee placing the robot) resets the pose. The mode is
    always ``hold`` (dead reckoning only); ``applied`` and ``rules`` are empty.
    """

    name = "odometry"

    def __init__(self, alpha: FourAlpha | None = None) -> None:
        self.late_dropped = 0
        self.alpha = alpha or FourAlpha()
        self.track = OdometryTrack()
        self.pose: FloatArray = np.zeros(3)
        self.cov: FloatArray = UNKNOWN_COV.copy()

    def reset(self) -> None:
        """Start a new log: unknown pose, no odometry history."""
        self.track.reset()
        self.pose = np.zeros(3)
        self.cov = UNKNOWN_COV.copy()

    def step(self, cycle: Cycle) -> Estimate:
        """Integrate the cycle's odometry; apply any ``initial_pose`` record of the cycle."""
        inc = self.track.advance(cycle.odometry)
        pose, cov = predict(self.pose, self.cov, inc, self.alpha)
        if finite_state(pose, cov):
            self.pose, self.cov = pose, cov
        self.late_dropped = sum(
            1 for r in cycle.late if not isinstance(r, InitialPoseRecord | ContextRecord)
        )
        for rec in _initial_poses(cycle):
            p, c = initial_pose_at_cycle(rec, self.track)
            if finite_state(p, c):
                self.pose, self.cov = p, c
        return Estimate(
            t=cycle.t, pose=Pose.from_array(self.pose), cov=self.cov.copy(), mode=Mode.HOLD
        )


def _initial_poses(cycle: Cycle) -> list[InitialPoseRecord]:
    recs: list[Record] = [*cycle.late, *cycle.records]
    return [r for r in recs if isinstance(r, InitialPoseRecord)]


@dataclass
class ReplaySummary:
    """What a replay did: counts for the summary line, and the time it took."""

    policy: str
    cycles: int
    stats: ReadStats
    seconds: float
    extra: dict[str, int] = field(default_factory=dict)

    def line(self) -> str:
        """The one summary line ``fusion run`` prints on stderr."""
        s = self.stats
        unknown = sum(s.unknown_types.values())
        rate = self.cycles / self.seconds if self.seconds > 0 else float("inf")
        return (
            f"fusion run: policy {self.policy}: {self.cycles} cycles, "
            f"{s.bad_lines} skipped lines, {unknown} unknown records, "
            f"{s.late} late records ({s.late_used} used, {s.late_dropped} dropped), "
            f"{self.seconds:.2f} s ({rate:.0f} cycles/s)"
        )


def replay(
    log: str | Path | IO[str] | IO[bytes],
    out: str | Path | IO[str] | IO[bytes],
    policy: Policy,
    *,
    strict: bool = False,
    on_warning: Callable[[LogWarning], None] | None = None,
    trace: str | Path | None = None,
    frontend: Callable[[Cycle, Path], Cycle] | None = None,
    on_cycle: CycleHook | None = None,
    trace_meta: Mapping[str, object] | None = None,
) -> ReplaySummary:
    """Replay ``log`` through ``policy`` and write the estimates file ``out``.

    Parameters
    ----------
    log : path or stream
        A log in the contract's JSON Lines format (``.gz`` read transparently); a stream
        (stdin) is read as its lines come.
    out : path or stream
        Where the estimates go: exactly one line per valid odometry record, in order. A
        stream is flushed after each line, so each estimate leaves as soon as its cycle
        is complete (``fusion run --log - --out -``).
    policy : Policy
        Reset before the first cycle.
    strict : bool
        Stop with :class:`~fusion.errors.InputError` at the first bad log line instead
        of skipping it.
    on_warning : callable, optional
        Called with each skipped line's :class:`~fusion.logio.LogWarning`.
    trace : path, optional
        Write one JSON object per cycle: the decision (which rules fired, with the values
        that made them fire), each localizer's report status and figures, what was
        applied and refused (policies that run the engine; see docs/rules.md).
    frontend : callable, optional
        ``frontend(cycle, log_dir) -> cycle`` applied to every cycle before the policy:
        the vision range sensor turning ``image`` records into ``range_points``
        (:func:`fusion.policies.image_frontend`).
    on_cycle : callable, optional
        ``on_cycle(cycle, estimate, policy)`` after each cycle (:data:`CycleHook`).
    trace_meta : mapping, optional
        Written as ``run`` on the first trace line: the run's provenance (the policy,
        the rule and robot files with their sha256, the version), which
        ``fusion explain --trace`` reads back.

    Returns
    -------
    ReplaySummary
    """
    start = time.perf_counter()
    policy.reset()
    reader = read_cycles(log, strict=strict, on_warning=on_warning)
    cycles = 0
    dropped = 0
    trace_file = None
    log_dir = Path(log).parent if isinstance(log, str | Path) else Path.cwd()
    live = not isinstance(out, str | Path)
    try:
        trace_file = open(trace, "wb") if trace is not None else None  # noqa: SIM115
        with EstimatesWriter(out) as writer:
            for cycle in reader:
                if frontend is not None:
                    cycle = frontend(cycle, log_dir)
                est = policy.step(cycle)
                writer.write(est)
                if live:
                    writer.flush()
                dropped += policy.late_dropped
                cycles += 1
                if trace_file is not None:
                    rec = trace_record(policy, est)
                    if trace_meta is not None and cycles == 1:
                        rec["run"] = dict(trace_meta)
                    trace_file.write(orjson.dumps(rec) + b"\n")
                if on_cycle is not None:
                    on_cycle(cycle, est, policy)
    finally:
        # the log too: a strict replay's bad line, or a policy that raises, stops it early
        reader.close()
        if trace_file is not None:
            trace_file.close()
    stats = reader.stats
    stats.late_dropped = dropped
    stats.late_used = max(0, stats.late - dropped)
    return ReplaySummary(policy.name, cycles, stats, time.perf_counter() - start)


def trace_record(policy: Policy, est: Estimate) -> dict[str, object]:
    """One trace line: the estimate's keys, then the engine's account of the cycle."""
    rec: dict[str, object] = {
        "t": est.t, "pose": est.pose.to_list(), "mode": est.mode.value,
        "applied": list(est.applied), "rules": list(est.rules),
    }
    info = getattr(policy, "info", None)
    to_dict = getattr(info, "to_dict", None)
    if callable(to_dict):
        detail = to_dict()
        if isinstance(detail, dict):
            rec.update({k: v for k, v in detail.items() if k not in rec})
    return rec
