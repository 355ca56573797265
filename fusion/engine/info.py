"""What one engine step saw and did: its timing, the contradictions it counted, its account.

:class:`StepInfo` is :attr:`fusion.engine.Engine.info` after each step; traces
(``fusion run --trace``) and ``fusion explain`` read it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from fusion.types import FloatArray, Report
from localizers.odometry_calib import CalibrationState
from rules.decision import Decision, HoldRelease, json_value
from rules.schema import Value

__all__ = ["Contradiction", "StepInfo", "StepTiming", "spreads"]


def spreads(cov: FloatArray) -> tuple[float, float, float, float]:
    """The estimate's figures of spread from its covariance (3, 3): the standard deviations
    of x and y and of the position along its worst direction (the square root of the
    largest eigenvalue of the position block, in closed form), metres, and of the heading,
    degrees (the rules' ``estimate.sigma_x_m``, ``_y_m``, ``_pos_m``, ``_theta_deg``)."""
    (a, b, _), (_, d, _), (_, _, c22) = cov.tolist()  # plain floats, one call
    pos = math.sqrt(max(0.0, 0.5 * (a + d) + math.hypot(0.5 * (a - d), b)))
    return (math.sqrt(max(0.0, a)), math.sqrt(max(0.0, d)), pos,
            math.degrees(math.sqrt(max(0.0, c22))))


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
        its data contradict the prior), ``unmatched`` (lines found, none on the map) or
        ``challenged`` (a scan explained less than usual, and a pose found globally
        that explains it clearly better: the challenger, which does not count towards
        being lost).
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
    time went (never part of the decision). ``noise_scale`` is the scale of the robot
    file's alphas the prediction uses (:mod:`fusion.engine.noise_scale`; None unless the
    robot file's ``odometry.learn_noise`` is enabled).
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
    noise_scale: float | None = None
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
        if self.noise_scale is not None:
            out["noise_scale"] = self.noise_scale
        if self.held is not None:
            out["held_back"] = list(self.held)
            out["held_applied"] = list(self.held_applied)
            if self.release is not None:
                out["release"] = self.release.to_dict()
        return out
