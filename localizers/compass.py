"""The compass localizer: absolute heading, and the signs that the compass is disturbed.

A compass record gives the robot's heading; the localizer adds the offset
(``heading_field = heading + offset``), brings it to the cycle's time with the odometry
rotation since the record, and reports a ``PARTIAL`` heading constraint ``H = [[0, 0,
1]]`` with variance ``sigma**2``. The offset and the noise are learnt from the readings
against other localizers' heading fixes (:mod:`localizers.compass_calib`, starting at
``offset_deg`` and ``sigma_deg``); ``sigma**2`` is the noise's variance plus the learnt
offset's. The paper's failure (another robot passing by throws the compass off) is
detected three ways:

(a) *disagreement*: the heading differs from the prior's by more than
    ``gate_sigma * sqrt(var_prior_theta + sigma**2)`` (skipped when the prior's heading
    is unknown: global mode, or its sigma above ``max_prior_sigma_deg``); after a
    disturbed reading the tighter ``release_sigma`` applies until a reading passes, so
    the tail of a disturbance is flagged too;
(b) *turn mismatch*: the compass turned by a different amount than odometry did since
    the last clean reading (the compass turning while odometry does not, or the reverse),
    beyond ``turn_gate_deg`` plus ``gate_sigma * sqrt(2)`` times the noise (an offset
    cancels in a turn); the reference reading
    expires after ``turn_window_s``;
(c) *field strength*: the record's ``field_strength`` is outside
    ``field_strength_range``, when both are given.

When the robot may have been moved without odometry seeing it (a flagged crash: the
engine calls :meth:`CompassLocalizer.displaced`), the reference of (b) is dropped: the
compass turned with the crash and odometry did not, which is the crash, not a fault of
the compass.

A disturbed reading is still reported (status ``PARTIAL``): ``disturbed`` and ``reason``
say why, and the rules decide. See docs/localizers.md for the quality figures.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from types import MappingProxyType

import numpy as np
from pydantic import Field, model_validator

from fusion.geometry import angle_diff, wrap_angle
from fusion.types import (
    CompassRecord,
    Constraint,
    Pose,
    QualityValue,
    Report,
    ReportStatus,
    read_only,
)
from localizers.base import UNOBSERVED_VAR, LocalizerConfig, LocalizerInput, backend_entry
from localizers.compass_calib import CompassCalibration, CompassLearnConfig

__all__ = ["QUALITY", "UNOBSERVED_VAR", "CompassBackend", "CompassConfig", "CompassLocalizer"]

QUALITY: Mapping[str, type] = MappingProxyType(
    {
        "disturbed": bool,
        "reason": str,
        "disagreement_deg": float,
        "turn_mismatch_deg": float,
        "field_strength": float,
        "count": int,
        "offset_deg": float,
        "offset_sigma_deg": float,
        "sigma_deg": float,
    }
)
"""Quality figures of a compass report (documented in docs/localizers.md)."""


class CompassConfig(LocalizerConfig):
    """Configuration of the compass localizer.

    Attributes
    ----------
    offset_deg : float
        Added to the compass heading to get the heading in the map frame, degrees (where
        the learnt offset starts).
    sigma_deg : float
        Standard deviation of a clean reading, degrees (where the learnt noise starts).
    gate_sigma : float
        ``k`` of the k-sigma tests (a) and (b).
    release_sigma : float
        After a disturbed reading, test (a) uses this tighter ``k`` until a reading
        passes it (a disturbance is an episode: its tail is flagged too).
    pair_sigma : float
        Test (a) also flags a reading when it and the previous reading both differ from
        their predictions by more than this ``k``, on the same side (a bias building up).
    max_prior_sigma_deg : float
        Test (a) is skipped when the prior's heading sigma is larger, degrees.
    turn_gate_deg : float
        Extra tolerance of test (b) for odometry's own rotation error, degrees.
    turn_window_s : float
        Test (b) compares with the last clean reading at most this old, seconds.
    field_strength_range : [low, high] or None
        Band of plausible ``field_strength`` values (the compass's unit); None: no test.
    learn : CompassLearnConfig
        How the offset and the noise are learnt from the readings against other fixes
        (:mod:`localizers.compass_calib`).
    """

    offset_deg: float = 0.0
    sigma_deg: float = Field(default=3.0, gt=0.0)
    gate_sigma: float = Field(default=2.75, gt=0.0)
    release_sigma: float = Field(default=1.5, gt=0.0)
    pair_sigma: float = Field(default=2.25, gt=0.0)
    max_prior_sigma_deg: float = Field(default=30.0, gt=0.0)
    turn_gate_deg: float = Field(default=6.0, ge=0.0)
    turn_window_s: float = Field(default=5.0, gt=0.0)
    field_strength_range: tuple[float, float] | None = None
    learn: CompassLearnConfig = CompassLearnConfig()

    @model_validator(mode="after")
    def _band_ordered(self) -> CompassConfig:
        band = self.field_strength_range
        if band is not None and not band[0] < band[1]:
            raise ValueError("field_strength_range must be [low, high] with low < high")
        return self


class CompassLocalizer:
    """Heading from compass records with disturbance detection (see the module doc)."""

    def __init__(self, name: str, config: CompassConfig) -> None:
        self.name = name
        self.config = config
        self.calibration = CompassCalibration(config.learn, math.radians(config.offset_deg),
                                              math.radians(config.sigma_deg))
        # constant across cycles (the config is frozen): built once, read-only, shared by
        # every report
        self._H = read_only(np.array([[0.0, 0.0, 1.0]]))
        self._angular = read_only(np.array([True]))
        self.reset()

    def reset(self) -> None:
        """Forget the reference reading of the turn test and what was learnt."""
        # (t, compass heading at t without the offset, odometry heading at t), radians
        self._ref: tuple[float, float, float] | None = None
        self._episode = False  # the previous reading was disturbed
        self._last_innov = 0.0  # previous reading's normalized disagreement (signed)
        # (cycle time, the reading's heading then without the offset): the last reading
        # the independent tests passed, waiting for the cycle's heading reference
        self._pending: tuple[float, float] | None = None
        self.calibration.reset()
        self._noise(self.calibration.total())

    def _noise(self, sigma: float) -> None:
        """The report's arrays for a reading's standard deviation ``sigma`` (radians): made
        again only when the learnt noise has moved, read-only and shared until then."""
        self._sigma = sigma
        self._R = read_only(np.array([[sigma * sigma]]))
        self._cov = read_only(np.diag([UNOBSERVED_VAR, UNOBSERVED_VAR, sigma * sigma]))

    def displaced(self) -> None:
        """The robot may have been moved without odometry seeing it (a crash, a kick
        restart, a kidnap found out): the turn test (b) would hold that displacement's
        turn against the compass, which is right about it, and the episode of test (a)
        was judged against a prior that no longer holds. Both are forgotten: the next
        reading is tested only by the field strength (c) and the prior's heading, when
        known, and becomes the turn test's reference (see
        :class:`localizers.base.Displaceable`)."""
        self._ref = None
        self._episode = False
        self._last_innov = 0.0

    def heading_reference(self, t: float, heading: float, var: float) -> None:
        """Learn the offset and the noise from the cycle's reading against another
        localizer's heading fix (:class:`localizers.base.HeadingReferenced`): a sample
        when that fix knows the heading at least as well as the robot file's
        ``sigma_deg``."""
        pending = self._pending
        self._pending = None
        cal = self.calibration
        # against the robot file's noise, not the learnt one: a noise learnt below a
        # reference's would refuse every later one
        if pending is not None and pending[0] == t and 0.0 < var <= cal.prior_sigma**2:
            cal.observe(angle_diff(heading, pending[1]), var)

    def update(self, inp: LocalizerInput) -> Report:
        """Report the heading of the cycle's last compass record.

        Returns
        -------
        Report
            ``PARTIAL`` with ``pose = (prior.x, prior.y, heading)`` (``field`` frame,
            metres, radians) and ``cov = diag(1e6, 1e6, sigma^2)``, or ``NONE`` when
            the cycle has no usable compass record.
        """
        cycle = inp.cycle
        t = float(cycle.t)
        self._pending = None
        # one pass: how many compass records, and the last one with a finite heading
        count = 0
        last: CompassRecord | None = None
        for r in cycle.records:
            if isinstance(r, CompassRecord):
                count += 1
                if math.isfinite(r.heading):
                    last = r
        if last is None:
            why = "no compass record this cycle" if not count else "compass heading not finite"
            return Report(self.name, t, ReportStatus.NONE, reason=why,
                          quality={"disturbed": False, "reason": "", "count": count})
        rec = last
        cfg = self.config
        calib = self.calibration
        total = calib.total()
        if total != self._sigma:
            self._noise(total)
        sigma = self._sigma  # the noise and the offset's uncertainty
        noise = calib.sigma
        motion = inp.motion_to_cycle(float(rec.t))  # base(rec.t)_T_base(t)
        mx, my, mtheta = motion.tolist()
        dtheta = (mtheta if math.isfinite(mx) and math.isfinite(my) and math.isfinite(mtheta)
                  else 0.0)
        offset = calib.offset
        heading_rec = wrap_angle(rec.heading + offset)
        heading = wrap_angle(heading_rec + dtheta)
        odo_rec = wrap_angle(cycle.odometry.pose.theta - dtheta)  # odom heading at rec.t
        reasons: list[str] = []
        texts: list[str] = []

        # (c) field strength outside its band
        strength = rec.field_strength
        band = cfg.field_strength_range
        if band is not None and strength is not None and not band[0] <= strength <= band[1]:
            reasons.append("field_strength")
            texts.append(f"field strength {strength:g} outside [{band[0]:g}, {band[1]:g}]")

        # (b) the compass and odometry turned by different amounts since the reference
        mismatch_deg: float | None = None
        ref = self._ref
        if ref is not None and 0.0 <= rec.t - ref[0] <= cfg.turn_window_s:
            d_compass = angle_diff(rec.heading, ref[1])  # a turn: the offset cancels
            d_odo = angle_diff(odo_rec, ref[2])
            mismatch = angle_diff(d_compass, d_odo)
            mismatch_deg = math.degrees(abs(mismatch))
            gate = cfg.turn_gate_deg + cfg.gate_sigma * math.sqrt(2.0) * math.degrees(noise)
            if mismatch_deg > gate:
                reasons.append("turn_mismatch")
                texts.append(
                    f"compass turned {math.degrees(d_compass):.1f} deg while odometry"
                    f" turned {math.degrees(d_odo):.1f} deg"
                )

        # (a) disagreement with the prior's heading
        prior = inp.prior
        innov = angle_diff(heading, prior.pose.theta)
        disagreement_deg = math.degrees(abs(innov))
        var_prior = float(prior.cov[2, 2])
        prior_known = (
            inp.mode == "track"
            and math.isfinite(var_prior)
            and var_prior <= math.radians(cfg.max_prior_sigma_deg) ** 2
        )
        norm = 0.0
        if prior_known:
            k = cfg.release_sigma if self._episode else cfg.gate_sigma
            scale = math.sqrt(var_prior + sigma * sigma)
            gate_a = k * scale
            norm = innov / scale
            pair = (abs(norm) > cfg.pair_sigma and abs(self._last_innov) > cfg.pair_sigma
                    and norm * self._last_innov > 0.0)
            if abs(innov) > gate_a or pair:
                reasons.append("disagreement")
                texts.append(
                    f"heading differs from the prediction by {disagreement_deg:.1f} deg"
                    + (f" (gate {math.degrees(gate_a):.1f} deg)" if abs(innov) > gate_a else
                       f" (twice in a row beyond {cfg.pair_sigma:g} sigma)")
                )
        self._last_innov = norm
        # the disagreement test (with the estimate) is no ground to leave a reading out of
        # the learning: once an offset is learnt, one that moved would fail it for good;
        # the learning's own trimming leaves out what is far from the other samples
        independent = len(reasons) == ("disagreement" in reasons)
        self._pending = (t, wrap_angle(rec.heading + dtheta)) if independent else None

        disturbed = bool(reasons)
        self._episode = disturbed
        if not disturbed:  # a clean reading is the reference of test (b)
            self._ref = (float(rec.t), float(rec.heading), odo_rec)
        quality: dict[str, QualityValue] = {
            "disturbed": disturbed,
            "reason": "+".join(reasons),
            "disagreement_deg": disagreement_deg,
            "turn_mismatch_deg": mismatch_deg,
            "field_strength": strength,
            "count": count,
            "offset_deg": math.degrees(offset),
            "offset_sigma_deg": math.degrees(calib.offset_sigma),
            "sigma_deg": math.degrees(noise),
        }
        constraint = Constraint(H=self._H, z=np.array([heading]), R=self._R,
                                angular=self._angular)
        cov = self._cov
        reason = "heading only"
        if disturbed:
            reason += "; disturbed: " + "; ".join(texts)
        return Report(
            self.name, t, ReportStatus.PARTIAL,
            pose=Pose(prior.pose.x, prior.pose.y, heading), cov=cov,
            constraint=constraint, quality=quality, reason=reason,
        )


CompassBackend = backend_entry(
    "compass", CompassConfig, QUALITY, lambda name, config, _map: CompassLocalizer(name, config),
    "Registry entry of the compass localizer (kind ``compass``; the map is not used).")
