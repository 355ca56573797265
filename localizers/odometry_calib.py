"""Online estimate of the odometry's systematic error from the corrections the engine applies.

The odometry's systematic error is described, as the robot file gives it (``systematic:``),
by how the measured increment relates to the true one::

    measured (dx, dy)  = trans_scale * true (dx, dy)
    measured dtheta    = rot_scale * true dtheta + drift_per_m * true dx

Its inverse is linear in three *correction* parameters ``k = (kt, kr, kd)``::

    true (dx, dy) = kt * measured (dx, dy)
    true dtheta   = kr * measured dtheta + kd * measured dx

with ``kt = 1 / trans_scale``, ``kr = 1 / rot_scale``,
``kd = -drift_per_m / (rot_scale * trans_scale)``. Every increment the engine integrates
is corrected with the current estimate of ``k`` (:meth:`SelfCalibration.correct`).

Between two corrections the estimator accumulates ``S = d pose / d k``, the sensitivity
of the predicted ``field``-frame pose to ``k`` (the prediction's own Jacobian, propagated
through each composition in plain floats). When the engine applies a correction ``delta``
(the pose after its merges minus the pose before, ``field`` frame), a filter tracking
the pose with a steady lag corrects, cycle after cycle, what the odometry got wrong since
the previous correction: ``delta ~ S (k - k_used)``. So ``z = delta + S k_used ~ S k`` is
a linear measurement of ``k``, taken into a least-squares estimate in information form::

    Lambda = Lambda0 + sum_i f_i S_i^T W_i S_i,   eta = Lambda0 k0 + sum_i f_i S_i^T W_i z_i,
    k = Lambda^-1 eta

where ``Lambda0`` is the prior (the robot file's ``self_calibrate`` widths around the
``systematic`` values), ``W`` the correction's weight (``1 / sigma^2``: 5 mm, 0.3 deg, the
order of one cycle's correction noise) with a Huber factor on its residual (solved for
every fourth correction), and ``f_i`` an
exponential forgetting: the data's information decays by ``exp(-m / memory_m)`` for ``m``
metres of motion (a radian of turn counts as ``turn_m_per_rad`` metres), so the estimate
follows a wheel that wears or a floor that changes with a time constant of ``memory_m``
of travel (20 m by default: a few minutes of play). The prior is never forgotten and the
estimate is clamped to within 3 prior standard deviations of the starting values: it is
bounded by the robot file.

Corrections that say nothing about the odometry are not used: the first pose, a global
relocalization (:meth:`SelfCalibration.restart`), a correction after an odometry jump, one
over ``max_correction_m`` / ``max_correction_deg`` (a relocalization through the gates'
confirmations), and one after more than ``max_segment_s`` without correction (the lag of
a long gap is not a steady one).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from fusion.geometry import wrap_angle
from fusion.types import FloatArray

__all__ = [
    "CalibrationPrior",
    "CalibrationState",
    "SelfCalibrateConfig",
    "SelfCalibration",
    "SystematicConfig",
    "correction_params",
]

_CLAMP_SIGMAS = 3.0
_HUBER = 2.5
_SOLVE_EVERY = 4
"""The estimate is solved for every this many corrections (it moves slowly: the sums of a
few cycles change it by little, and the solve is half of the cost)."""


class SystematicConfig(BaseModel):
    """The odometry's systematic error at the start: ``measured (dx, dy) = trans_scale *
    true (dx, dy)``, ``measured dtheta = rot_scale * true dtheta + drift_per_m * true dx``
    (radians per metre). The defaults: no systematic error."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    trans_scale: float = Field(default=1.0, gt=0.5, lt=1.5)
    rot_scale: float = Field(default=1.0, gt=0.5, lt=1.5)
    drift_per_m: float = Field(default=0.0, ge=-0.5, le=0.5)


class SelfCalibrateConfig(BaseModel):
    """Online estimation of the systematic error (:class:`SelfCalibration`).

    ``enabled``: estimate it from the engine's corrections; the three ``*_sigma`` are the
    prior's standard deviations around ``systematic:`` (the estimate stays within three of
    them); ``memory_m``: the forgetting's time constant, metres of motion (a radian of
    turn counts as ``turn_m_per_rad`` metres); ``max_segment_s``: a correction after a
    longer time without one is not used (at least the time between two scans, or the
    estimate learns only from the few scans that come early)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    enabled: bool = True
    trans_scale_sigma: float = Field(default=0.05, gt=0.0, le=0.3)
    rot_scale_sigma: float = Field(default=0.05, gt=0.0, le=0.3)
    drift_sigma_per_m: float = Field(default=0.03, gt=0.0, le=0.3)
    memory_m: float = Field(default=20.0, gt=0.0)
    turn_m_per_rad: float = Field(default=0.3, ge=0.0)
    max_segment_s: float = Field(default=1.0, gt=0.0)


@dataclass(frozen=True, slots=True)
class CalibrationPrior:
    """The starting values and prior widths (the robot file's), and the estimator's
    constants.

    Attributes
    ----------
    systematic : SystematicConfig
        The odometry's systematic error at the start (see the module's description).
    self_calibrate : SelfCalibrateConfig
        Whether it is estimated online (otherwise the starting values are applied as they
        are), the prior's widths and the forgetting.
    sigma_m, sigma_deg : float
        The standard deviations of one correction (position, heading).
    max_correction_m, max_correction_deg : float
        A larger correction is a relocalization, not used.
    """

    systematic: SystematicConfig = field(default_factory=SystematicConfig)
    self_calibrate: SelfCalibrateConfig = field(default_factory=SelfCalibrateConfig)
    sigma_m: float = 0.005
    sigma_deg: float = 0.3
    max_correction_m: float = 0.15
    max_correction_deg: float = 5.0


class CalibrationState(NamedTuple):
    """The current estimate, in the robot file's terms (for the trace and ``engine.info``;
    a named tuple: built every cycle, five times cheaper than a frozen dataclass).

    Attributes
    ----------
    trans_scale, rot_scale, drift_per_m : float
        The estimated systematic error (``systematic:`` keys of the robot file).
    sigma_trans_scale, sigma_rot_scale, sigma_drift_per_m : float
        Their standard deviations (from the information matrix, linearized).
    corrections : int
        Corrections taken into the estimate since the start.
    enabled : bool
        Whether the estimate is updated online.
    """

    trans_scale: float
    rot_scale: float
    drift_per_m: float
    sigma_trans_scale: float
    sigma_rot_scale: float
    sigma_drift_per_m: float
    corrections: int
    enabled: bool

    def to_dict(self) -> dict[str, object]:
        """JSON-ready."""
        return {"trans_scale": self.trans_scale, "rot_scale": self.rot_scale,
                "drift_per_m": self.drift_per_m,
                "sigma_trans_scale": self.sigma_trans_scale,
                "sigma_rot_scale": self.sigma_rot_scale,
                "sigma_drift_per_m": self.sigma_drift_per_m,
                "corrections": self.corrections, "enabled": self.enabled}


def correction_params(trans_scale: float, rot_scale: float,
                      drift_per_m: float) -> tuple[float, float, float]:
    """``(kt, kr, kd)``, the correction parameters of a systematic error."""
    return 1.0 / trans_scale, 1.0 / rot_scale, -drift_per_m / (rot_scale * trans_scale)


class SelfCalibration:
    """The estimator (one per odometry localizer). All of it in plain floats: a few dozen
    float operations per increment, one 3 x 3 solve per correction."""

    def __init__(self, prior: CalibrationPrior) -> None:
        self.prior = prior
        sy, sc = prior.systematic, prior.self_calibrate
        self._enabled = sc.enabled
        self._turn_m_per_rad, self._memory_m = sc.turn_m_per_rad, sc.memory_m
        self._max_segment_s = sc.max_segment_s
        kt, kr, kd = correction_params(sy.trans_scale, sy.rot_scale, sy.drift_per_m)
        self._k0 = (kt, kr, kd)
        st, sr = sy.trans_scale, sy.rot_scale
        # the prior's widths in the correction parameters (first order)
        sig = (sc.trans_scale_sigma / st**2, sc.rot_scale_sigma / sr**2,
               sc.drift_sigma_per_m / (st * sr))
        self._sig0 = sig
        self._lam0 = tuple(1.0 / v**2 for v in sig)
        self._lo = tuple(k - _CLAMP_SIGMAS * v for k, v in zip(self._k0, sig, strict=True))
        self._hi = tuple(k + _CLAMP_SIGMAS * v for k, v in zip(self._k0, sig, strict=True))
        self._w = (1.0 / prior.sigma_m**2, 1.0 / prior.sigma_m**2,
                   1.0 / math.radians(prior.sigma_deg) ** 2)
        self._sw = tuple(math.sqrt(w) for w in self._w)
        self._max_turn = math.radians(prior.max_correction_deg)
        self.reset()

    def reset(self) -> None:
        """Back to the prior (a new log)."""
        self.k: tuple[float, float, float] = self._k0
        self._lam = [0.0] * 6  # the data's information, upper triangle row by row
        self._eta = [0.0] * 3
        self._sk: tuple[float, ...] = self._sig0
        self.corrections = 0
        self.restart(None)

    def restart(self, t: float | None) -> None:
        """Start a new segment at time ``t`` without learning from the last one (the first
        pose, a relocalization)."""
        self._s = [0.0] * 9  # S row-major: rows x, y, theta; columns kt, kr, kd
        self._motion = 0.0
        self._t0 = t
        self._bad = False

    def correct(self, measured: FloatArray, heading: float) -> FloatArray:
        """The corrected increment of ``measured`` (3,), ``base(k-1)`` frame, integrated from
        the ``field``-frame ``heading`` (radians); accumulates the segment's sensitivity."""
        dx, dy, dth = measured.tolist()
        kt, kr, kd = self.k
        ux, uy, ut = kt * dx, kt * dy, kr * dth + kd * dx
        if self._enabled:
            c, s = math.cos(heading), math.sin(heading)
            fx, fy = c * ux - s * uy, s * ux + c * uy  # field-frame displacement
            S = self._s
            st0, st1, st2 = S[6], S[7], S[8]
            # d pos' / dk = S_pos + [-fy, fx] S_theta + R [[dx, 0, 0], [dy, 0, 0]]
            S[0] += -fy * st0 + (c * dx - s * dy)
            S[1] += -fy * st1
            S[2] += -fy * st2
            S[3] += fx * st0 + (s * dx + c * dy)
            S[4] += fx * st1
            S[5] += fx * st2
            S[7] += dth
            S[8] += dx
            self._motion += math.hypot(dx, dy) + self._turn_m_per_rad * abs(dth)
        return np.array([ux, uy, ut])

    def jumped(self) -> None:
        """An odometry jump in this segment: its correction is not used."""
        self._bad = True

    def learn(self, t: float, delta: FloatArray) -> None:
        """Take the correction ``delta`` (3,), ``field`` frame, applied at time ``t``, and
        start a new segment."""
        p = self.prior
        ok = (self._enabled and not self._bad and self._t0 is not None
              and t - self._t0 <= self._max_segment_s and self._motion > 0.0)
        if ok:
            d0, d1, d2 = delta.tolist()
            d2 = wrap_angle(d2)
            ok = math.hypot(d0, d1) <= p.max_correction_m and abs(d2) <= self._max_turn
        if ok:
            self._take(d0, d1, d2)
        self.restart(t)

    def _take(self, d0: float, d1: float, d2: float) -> None:
        """One correction into the information sums, in plain floats (3 x 3 symmetric
        matrices as their six entries; a numpy version costs ten times as much, and it
        runs in most cycles); every ``_SOLVE_EVERY`` corrections, the estimate."""
        S = self._s
        w0, w1, w2 = self._w
        q0, q1, q2 = self._sw
        # Huber: a component over _HUBER standard deviations counts with a smaller weight
        # (its residual against the current estimate is the correction itself)
        r0, r1, r2 = abs(d0) * q0, abs(d1) * q1, abs(d2) * q2
        if r0 > _HUBER:
            w0 *= _HUBER / r0
        if r1 > _HUBER:
            w1 *= _HUBER / r1
        if r2 > _HUBER:
            w2 *= _HUBER / r2
        kt, kr, kd = self.k
        s00, s01, s02, s10, s11, s12, s20, s21, s22 = S
        z0 = d0 + s00 * kt + s01 * kr + s02 * kd
        z1 = d1 + s10 * kt + s11 * kr + s12 * kd
        z2 = d2 + s20 * kt + s21 * kr + s22 * kd
        f = math.exp(-self._motion / self._memory_m)
        # S^T W S and S^T W z
        a0, a1, a2 = w0 * s00, w1 * s10, w2 * s20  # column 0 of S, weighted
        b0, b1, b2 = w0 * s01, w1 * s11, w2 * s21
        c0, c1, c2 = w0 * s02, w1 * s12, w2 * s22
        lam, eta = self._lam, self._eta
        lam[0] = f * lam[0] + a0 * s00 + a1 * s10 + a2 * s20
        lam[1] = f * lam[1] + a0 * s01 + a1 * s11 + a2 * s21
        lam[2] = f * lam[2] + a0 * s02 + a1 * s12 + a2 * s22
        lam[3] = f * lam[3] + b0 * s01 + b1 * s11 + b2 * s21
        lam[4] = f * lam[4] + b0 * s02 + b1 * s12 + b2 * s22
        lam[5] = f * lam[5] + c0 * s02 + c1 * s12 + c2 * s22
        eta[0] = f * eta[0] + a0 * z0 + a1 * z1 + a2 * z2
        eta[1] = f * eta[1] + b0 * z0 + b1 * z1 + b2 * z2
        eta[2] = f * eta[2] + c0 * z0 + c1 * z1 + c2 * z2
        self.corrections += 1
        if self.corrections % _SOLVE_EVERY == 0:
            self._solve()

    def _solve(self) -> None:
        """The estimate from the information sums (and its standard deviations)."""
        lam, eta = self._lam, self._eta
        l0, l1, l2 = self._lam0
        k0, k1, k2 = self._k0
        m00, m01, m02, m11, m12, m22 = (lam[0] + l0, lam[1], lam[2], lam[3] + l1, lam[4],
                                        lam[5] + l2)
        e0, e1, e2 = eta[0] + l0 * k0, eta[1] + l1 * k1, eta[2] + l2 * k2
        # the inverse of the symmetric M by its cofactors
        c00 = m11 * m22 - m12 * m12
        c01 = m02 * m12 - m01 * m22
        c02 = m01 * m12 - m02 * m11
        c11 = m00 * m22 - m02 * m02
        c12 = m01 * m02 - m00 * m12
        c22 = m00 * m11 - m01 * m01
        det = m00 * c00 + m01 * c01 + m02 * c02
        if not det > 0.0 or not math.isfinite(det):
            return
        est = ((c00 * e0 + c01 * e1 + c02 * e2) / det,
               (c01 * e0 + c11 * e1 + c12 * e2) / det,
               (c02 * e0 + c12 * e1 + c22 * e2) / det)
        if not all(math.isfinite(v) for v in est):
            return
        lo, hi = self._lo, self._hi
        self.k = (min(max(est[0], lo[0]), hi[0]), min(max(est[1], lo[1]), hi[1]),
                  min(max(est[2], lo[2]), hi[2]))
        self._sk = (math.sqrt(max(c00 / det, 0.0)), math.sqrt(max(c11 / det, 0.0)),
                    math.sqrt(max(c22 / det, 0.0)))

    def values(self) -> tuple[float, float, float]:
        """``(trans_scale, rot_scale, drift_per_m)`` of the current estimate."""
        kt, kr, kd = self.k
        st, sr = 1.0 / kt, 1.0 / kr
        return st, sr, -kd * sr * st

    def state(self) -> CalibrationState:
        """The estimate in the robot file's terms, with its standard deviations."""
        st, sr, drift = self.values()
        s0, s1, s2 = self._sk
        return CalibrationState(st, sr, drift, s0 * st * st, s1 * sr * sr, s2 * st * sr,
                                self.corrections, self._enabled)
