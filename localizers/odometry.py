"""The odometry localizer: relative motion, its error, and the signs that it failed.

Odometry gives no absolute pose, so its :class:`~fusion.types.Report` always has status
``NONE`` for the absolute pose; what it offers is

- the increment ``base(k-1)_T_base(k)`` between the last two cumulative odometry poses
  (:func:`fusion.geometry.relative`) with its covariance from the four-alpha model
  (:mod:`localizers.motion`), through the typed method :meth:`OdometryLocalizer.increment`;
- jump detection: an increment faster than ``max_linear_speed_mps`` or
  ``max_angular_speed_dps`` over the cycle's ``dt`` (plus a small margin) is implausible
  (a crash, a wheel slip, an odometry reset); the increment then recommends holding the
  pose and growing the covariance by the largest plausible motion instead. The motion is
  judged over at least the log's usual interval between records (an exponentially
  weighted mean), plus the time a late record before it left unused (at most one usual
  interval), so stamps that bunch do not make a plausible step a jump;
- distance and time since the last accepted absolute fix, which the engine signals with
  :meth:`OdometryLocalizer.fix_accepted`;
- the odometry's systematic error (translation scale, rotation scale, heading drift per
  metre: ``systematic:``), applied to every increment, and estimated online jointly with
  the pose (``self_calibrate:``, :mod:`localizers.odometry_calib`); what its uncertainty
  adds to the pose's is the increment's ``extra_cov``.

All of it is in the report's quality figures (see :data:`QUALITY` and docs/localizers.md).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from types import MappingProxyType

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from fusion.geometry import relative
from fusion.types import FloatArray, QualityValue, Report, ReportStatus
from localizers.base import LocalizerConfig, LocalizerInput, backend_entry
from localizers.motion import FourAlpha, NoiseScaleParams, OdometryIncrement, increment_cov
from localizers.odometry_calib import (
    CalibrationPrior,
    CalibrationState,
    PoseUpdate,
    SelfCalibrateConfig,
    SelfCalibration,
    SystematicConfig,
)

__all__ = [
    "QUALITY",
    "OdometryBackend",
    "OdometryConfig",
    "OdometryIncrement",
    "OdometryLocalizer",
    "SelfCalibrateConfig",
    "SystematicConfig",
]

_DEFAULT = FourAlpha()
_DT_MEMORY = 0.05
"""The weight of each new interval in the usual one (a memory of about 20 records); an
interval counts at most four times the usual one, so that a pause does not make the next
few records' jumps plausible, and at least a quarter of it, so that records bunched a
millisecond apart do not drag it to nothing (pairs 1 ms and 99 ms apart: 57 ms)."""

QUALITY: Mapping[str, type] = MappingProxyType(
    {
        "dist_since_fix_m": float,
        "time_since_fix_s": float,
        "has_fix": bool,
        "jump": bool,
        "jumps_since_fix": int,
        "speed_mps": float,
        "turn_rate_dps": float,
        "step_m": float,
        "step_deg": float,
        "dt_s": float,
        "trans_scale": float,
        "rot_scale": float,
        "drift_per_m": float,
    }
)
"""Quality figures of an odometry report (documented in docs/localizers.md)."""


class LearnNoiseConfig(BaseModel):
    """One scale of the four alphas learned by the engine from the fixes' innovations
    (:mod:`fusion.engine.noise_scale`). ``enabled``: learn it (off: the alphas as
    written); ``min_scale``, ``max_scale``: its bounds; ``prior_fixes``: the alphas'
    weight, in fixes; ``memory_fixes``: the forgetting's time constant, in fixes."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    enabled: bool = False
    min_scale: float = Field(default=0.05, gt=0.0, le=1.0)
    max_scale: float = Field(default=4.0, ge=1.0)
    prior_fixes: float = Field(default=5.0, gt=0.0)
    memory_fixes: float = Field(default=200.0, gt=1.0)

    def params(self) -> NoiseScaleParams:
        """The engine's parameters these describe."""
        return NoiseScaleParams(self.enabled, self.min_scale, self.max_scale,
                                self.prior_fixes, self.memory_fixes)


class OdometryConfig(LocalizerConfig):
    """Configuration of the odometry localizer (and the robot's odometry error model).

    Attributes
    ----------
    a1, a2, a3, a4 : float
        The four-alpha error model (see :class:`localizers.motion.FourAlpha`), >= 0.
    max_linear_speed_mps : float
        The fastest the robot can drive, m/s; a faster increment is a jump.
    max_angular_speed_dps : float
        The fastest the robot can turn, degrees/s; a faster increment is a jump.
    jump_margin_m, jump_margin_deg : float
        Slack added to the largest plausible motion of one cycle (timing jitter,
        encoder quantization), metres and degrees.
    systematic : SystematicConfig
        The odometry's systematic error at the start (applied to every increment).
    self_calibrate : SelfCalibrateConfig
        Whether and how it is estimated online.
    learn_noise : LearnNoiseConfig
        Whether the engine learns a scale of the four alphas from the fixes.
    """

    a1: float = Field(default=_DEFAULT.a1, ge=0.0)
    a2: float = Field(default=_DEFAULT.a2, ge=0.0)
    a3: float = Field(default=_DEFAULT.a3, ge=0.0)
    a4: float = Field(default=_DEFAULT.a4, ge=0.0)
    max_linear_speed_mps: float = Field(default=2.0, gt=0.0)
    max_angular_speed_dps: float = Field(default=360.0, gt=0.0)
    jump_margin_m: float = Field(default=0.05, ge=0.0)
    jump_margin_deg: float = Field(default=5.0, ge=0.0)
    systematic: SystematicConfig = SystematicConfig()
    self_calibrate: SelfCalibrateConfig = SelfCalibrateConfig()
    learn_noise: LearnNoiseConfig = LearnNoiseConfig()

    def calibration_prior(self) -> CalibrationPrior:
        """The estimator's prior and constants these parameters describe."""
        return CalibrationPrior(self.systematic, self.self_calibrate)

    def motion_model(self) -> FourAlpha:
        """The four-alpha model these parameters describe."""
        return FourAlpha(self.a1, self.a2, self.a3, self.a4)


class OdometryLocalizer:
    """Relative motion from cumulative odometry poses, with jump detection.

    Use: call :meth:`update` once per cycle (it reads ``inp.cycle.odometry``), then
    :meth:`increment` for the motion to integrate; call :meth:`fix_accepted` whenever
    the engine applies an absolute fix (including the initial pose).
    """

    def __init__(self, name: str, config: OdometryConfig) -> None:
        self.name = name
        self.config = config
        self._alpha = config.motion_model()
        # constant across cycles (the config is frozen), radians
        self._max_rate = math.radians(config.max_angular_speed_dps)
        self._margin_rad = math.radians(config.jump_margin_deg)
        self.calib = SelfCalibration(config.calibration_prior())
        self.reset()

    def reset(self) -> None:
        """Forget the previous odometry pose and the fix bookkeeping."""
        self._prev_pose: FloatArray | None = None
        self._prev_t = 0.0
        self._usual_dt = 0.0  # the mean interval between records, exponentially weighted
        # the time a late record left unused, seconds of the linear and of the angular
        # speed limit, added to the next records' (at most one usual interval)
        self._credit = (0.0, 0.0)
        self._last: OdometryIncrement | None = None
        self._fix_t: float | None = None
        self._start_t: float | None = None
        self._dist_since_fix = 0.0
        self._jumps_since_fix = 0
        self.calib.reset()

    def calibration(self) -> CalibrationState:
        """The current estimate of the odometry's systematic error."""
        return self.calib.state()

    def decorrelate(self) -> None:
        """The engine's pose is no longer the one the calibration's cross-covariance was
        propagated with (:meth:`localizers.odometry_calib.SelfCalibration.restart`)."""
        self.calib.restart()

    def fix_accepted(self, t: float, update: PoseUpdate | None = None) -> None:
        """Tell the localizer that the engine accepted an absolute fix at time ``t``.

        ``dist_since_fix_m``, ``jumps_since_fix`` restart from zero and
        ``time_since_fix_s`` counts from ``t`` (seconds). Call it for the initial pose
        too; before the first call, both count from the first odometry record and
        ``has_fix`` is False.

        ``update``: what the cycle's merges did to the predicted pose and its covariance,
        on which the systematic error is conditioned; None for a pose that is no
        measurement of the prediction (the initial pose, a global relocalization).
        """
        if update is None:
            self.calib.restart()
        else:
            self.calib.learn(update)
        self._fix_t = float(t)
        self._dist_since_fix = 0.0
        self._jumps_since_fix = 0

    def increment(self) -> OdometryIncrement | None:
        """The increment of the last :meth:`update`, or None before the second record."""
        return self._last

    def _quality(self, t: float, jump: bool = False, speed_mps: float = 0.0,
                 turn_rate_dps: float = 0.0, step_m: float = 0.0, step_deg: float = 0.0,
                 dt_s: float = 0.0) -> dict[str, QualityValue]:
        ts, rs, dpm = self.calib.values()
        ref = self._fix_t if self._fix_t is not None else self._start_t
        since = max(0.0, t - ref) if ref is not None else 0.0
        return {
            "dist_since_fix_m": self._dist_since_fix,
            "time_since_fix_s": since,
            "has_fix": self._fix_t is not None,
            "jump": jump,
            "jumps_since_fix": self._jumps_since_fix,
            "speed_mps": speed_mps,
            "turn_rate_dps": turn_rate_dps,
            "step_m": step_m,
            "step_deg": step_deg,
            "dt_s": dt_s,
            "trans_scale": ts,
            "rot_scale": rs,
            "drift_per_m": dpm,
        }

    def update(self, inp: LocalizerInput) -> Report:
        """Compute the increment since the previous cycle's odometry record.

        Returns
        -------
        Report
            Status ``NONE`` (odometry is no absolute fix), ``reason`` saying so or
            describing a jump, and the quality figures of :data:`QUALITY`.
        """
        rec = inp.cycle.odometry
        t = float(rec.t)
        pose = rec.pose.to_array()  # odom frame
        if not rec.pose.is_finite():
            self._last = None
            return Report(self.name, t, ReportStatus.NONE,
                          quality=self._quality(t), reason="odometry pose is not finite")
        if self._start_t is None:
            self._start_t = t
        prev = self._prev_pose
        t0 = self._prev_t
        self._prev_pose = pose
        self._prev_t = t
        if prev is None:
            self._last = None
            return Report(self.name, t, ReportStatus.NONE, quality=self._quality(t),
                          reason="first odometry record: no increment yet")
        measured = relative(prev, pose)  # base(t0)_T_base(t)
        dt = max(0.0, t - t0)
        mx, my, mtheta = measured.tolist()
        step = math.hypot(mx, my)
        turn = abs(mtheta)
        cfg = self.config
        # the motion is judged over at least the log's usual interval between records,
        # plus what a late record before it left unused (at most one usual interval):
        # stamps that bunch after a late record (two a millisecond apart, stamped when
        # read rather than when measured) make a plausible step look impossibly fast
        # over its own interval, and catch up the motion the late one did not show
        usual_dt = self._usual_dt
        base = max(dt, usual_dt)
        span_lin = base + self._credit[0]
        span_ang = base + self._credit[1]
        if dt > 0.0:
            self._usual_dt = (dt if usual_dt == 0.0 else usual_dt + _DT_MEMORY * (
                min(max(dt, 0.25 * usual_dt), 4.0 * usual_dt) - usual_dt))
        max_step = cfg.max_linear_speed_mps * span_lin
        max_turn = self._max_rate * span_ang
        too_far = step > max_step + cfg.jump_margin_m
        too_fast = turn > max_turn + self._margin_rad
        jump = too_far or too_fast
        self._credit = ((0.0, 0.0) if jump else
                        (_carried(self._credit[0], step / cfg.max_linear_speed_mps, base,
                                  dt - usual_dt, usual_dt),
                         _carried(self._credit[1], turn / self._max_rate, base,
                                  dt - usual_dt, usual_dt)))
        if jump:
            d2 = max_step * max_step
            bound = np.diag([d2, d2, max_turn * max_turn])
            inc = OdometryIncrement(t0, t, measured, True, np.zeros(3), bound, bound)
            self._jumps_since_fix += 1
            self.calib.jumped()
        else:
            u = self.calib.correct(measured, inp.prior.pose.theta)
            cov = increment_cov(u, self._alpha)
            inc = OdometryIncrement(t0, t, measured, False, u, cov, self.calib.added)
            self._dist_since_fix += step
        self._last = inc
        speed = step / dt if dt > 0.0 else (0.0 if step == 0.0 else math.inf)
        rate = math.degrees(turn) / dt if dt > 0.0 else (0.0 if turn == 0.0 else math.inf)
        # never report infinity: a zero-dt motion is a jump; cap its speed figures
        speed = min(speed, 1e9)
        rate = min(rate, 1e9)
        quality = self._quality(
            t, jump=jump, speed_mps=speed, turn_rate_dps=rate, step_m=step,
            step_deg=math.degrees(turn), dt_s=dt,
        )
        if jump:
            what = []
            if too_far:
                what.append(f"{step:.3f} m in {dt:.3f} s{_over(span_lin, dt)} (max "
                            f"{cfg.max_linear_speed_mps:g} m/s)")
            if too_fast:
                what.append(
                    f"{math.degrees(turn):.1f} deg in {dt:.3f} s{_over(span_ang, dt)}"
                    f" (max {cfg.max_angular_speed_dps:g} deg/s)"
                )
            reason = (
                "odometry jump: " + " and ".join(what)
                + "; hold the pose and grow the covariance instead of integrating it"
            )
        else:
            reason = "odometry is relative motion only: see increment()"
        return Report(self.name, t, ReportStatus.NONE, quality=quality, reason=reason)


def _carried(credit: float, used: float, base: float, late: float, cap: float) -> float:
    """The time left for the next records (seconds at the speed limit): ``credit`` less
    what this record used beyond its ``base`` (its interval, at least the usual one),
    plus what it left unused of the time by which it was ``late`` (its interval beyond
    the usual one), at most ``cap`` (the usual interval)."""
    spent = max(0.0, credit - max(0.0, used - base))
    saved = max(0.0, min(late, base - used))
    return min(cap, spent + saved)


def _over(span: float, dt: float) -> str:
    """How a jump's message says the time it was judged over, where that is not its own
    interval."""
    if f"{span:.3f}" == f"{dt:.3f}":
        return ""
    return (f" (judged over {span:.3f} s: at least the usual interval, and the time a late "
            "record left)")


OdometryBackend = backend_entry(
    "odometry", OdometryConfig, QUALITY, lambda name, config, _map: OdometryLocalizer(name, config),
    "Registry entry of the odometry localizer (kind ``odometry``; the map is not used).")
