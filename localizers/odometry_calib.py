"""Online estimate of the odometry's systematic error, jointly with the pose.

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

``k`` is a part of the filter's state: the estimator keeps its covariance ``Sigma`` (3, 3)
and its cross-covariance ``C = Cov(pose, k)`` (3, 3) with the engine's pose (the engine
keeps the pose's own mean and covariance ``P``). With ``F`` the prediction's Jacobian in
the pose and ``B = d pose' / d k`` (the rotated increment's sensitivity to ``k``), one
prediction is the augmented filter's::

    C'  = F C + B Sigma
    P' += F C B^T + B C^T F^T + B Sigma B^T      (the increment's ``extra_cov``)

so the pose's uncertainty includes what the uncertain calibration adds along the path.
A fix measures the pose only, so ``k`` is independent of it given the pose, and whatever
the engine's merges did to the pose (one fix or several, a partial one, any gain), the
change of the pose's mean and covariance from ``(x, P)`` to ``(x+, P+)`` conditions ``k``::

    G = C^T P^-1,   k += G (x+ - x),   Sigma -= G (P - P+) G^T,   C = P+ G^T

A fix precise only across the path teaches ``k`` only what it says about the path's
length: the gain follows the geometry, as the pose's does. The estimate follows a wheel
that wears or a floor that changes: ``Sigma`` grows by the prior's variance per
``memory_m`` metres of motion (a radian of turn counts as ``turn_m_per_rad`` metres), to at
most the prior's. The estimate is clamped to within 3 prior standard deviations of the
starting values: it is bounded by the robot file.

Changes of the pose that are no conditioning on a measurement are not learnt from (the
cross-covariance restarts at zero, :meth:`SelfCalibration.restart`): the first pose, a
global relocalization, a correction over ``max_correction_m`` / ``max_correction_deg`` (a
relocalization through the gates' confirmations), the first correction after an odometry
jump, and an update that leaves the pose less certain in some direction (a ``replace``
merge of a measurement less precise than the estimate). For the others the update is exact
whatever the merge's gain: the joint covariance it leaves is the joint error covariance of
the pose and ``k`` it leaves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from fusion.geometry import wrap_angle
from fusion.mat3 import ZERO, Mat, eigenvalues_above, inverse, mul, pad, plus, times, transposed
from fusion.types import FloatArray, read_only

__all__ = [
    "CalibrationPrior",
    "CalibrationState",
    "PoseUpdate",
    "SelfCalibrateConfig",
    "SelfCalibration",
    "SystematicConfig",
    "correction_params",
]

_CLAMP_SIGMAS = 3.0
_SCALE_MIN, _SCALE_MAX = 0.5, 1.5
"""The bounds of ``trans_scale`` and ``rot_scale`` (:class:`SystematicConfig`'s)."""
_ZERO = read_only(np.zeros((3, 3)))
"""What the calibration adds to the pose's covariance while it is not correlated with the
pose (read-only, shared)."""
_SHRINK_TOL = 1e-9
"""How far below zero an eigenvalue of ``P - P+`` (the merge's shrinkage of the pose
covariance) may be, relative to the pose's largest variance: rounding, not a measurement
less precise than the estimate."""


class SystematicConfig(BaseModel):
    """The odometry's systematic error at the start: ``measured (dx, dy) = trans_scale *
    true (dx, dy)``, ``measured dtheta = rot_scale * true dtheta + drift_per_m * true dx``
    (radians per metre). The defaults: no systematic error."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    trans_scale: float = Field(default=1.0, gt=_SCALE_MIN, lt=_SCALE_MAX)
    rot_scale: float = Field(default=1.0, gt=_SCALE_MIN, lt=_SCALE_MAX)
    drift_per_m: float = Field(default=0.0, ge=-0.5, le=0.5)


class SelfCalibrateConfig(BaseModel):
    """Online estimation of the systematic error (:class:`SelfCalibration`).

    ``enabled``: estimate it from the engine's fixes; the three ``*_sigma`` are the
    prior's standard deviations around ``systematic:`` (the estimate stays within three of
    them); ``memory_m``: the metres of motion over which the estimate's variance grows back
    by the prior's (a radian of turn counts as ``turn_m_per_rad`` metres): how fast a
    calibration that changes is followed."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    enabled: bool = True
    trans_scale_sigma: float = Field(default=0.05, gt=0.0, le=0.3)
    rot_scale_sigma: float = Field(default=0.05, gt=0.0, le=0.3)
    drift_sigma_per_m: float = Field(default=0.03, gt=0.0, le=0.3)
    memory_m: float = Field(default=1000.0, gt=0.0)
    turn_m_per_rad: float = Field(default=0.3, ge=0.0)

    @model_validator(mode="before")
    @classmethod
    def _no_segments(cls, data: object) -> object:
        if isinstance(data, dict) and "max_segment_s" in data:
            raise ValueError(
                "max_segment_s is no longer a key of self_calibrate: the calibration is "
                "estimated jointly with the pose, whatever the time between fixes; remove it")
        return data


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
    max_correction_m, max_correction_deg : float
        A larger correction is a relocalization, not used.
    """

    systematic: SystematicConfig = field(default_factory=SystematicConfig)
    self_calibrate: SelfCalibrateConfig = field(default_factory=SelfCalibrateConfig)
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
        Their standard deviations (from the covariance of ``k``, linearized).
    corrections : int
        Pose updates the estimate was conditioned on since the start (one right after a
        restart of the cross-covariance changes nothing, and counts).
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


class PoseUpdate(NamedTuple):
    """What the engine's merges of one cycle did to the pose (``field`` frame).

    Attributes
    ----------
    prior_mean : ndarray, shape (3,)
        The pose before the merges, metres and radians.
    prior_cov : ndarray, shape (3, 3)
        Its covariance.
    post_mean : ndarray, shape (3,)
        The pose after them.
    post_cov : ndarray, shape (3, 3)
        Its covariance.
    """

    prior_mean: FloatArray
    prior_cov: FloatArray
    post_mean: FloatArray
    post_cov: FloatArray


def correction_params(trans_scale: float, rot_scale: float,
                      drift_per_m: float) -> tuple[float, float, float]:
    """``(kt, kr, kd)``, the correction parameters of a systematic error."""
    return 1.0 / trans_scale, 1.0 / rot_scale, -drift_per_m / (rot_scale * trans_scale)


class SelfCalibration:
    """The estimator (one per odometry localizer): ``k`` with its covariance and its
    cross-covariance with the pose. The prediction's part runs every cycle, in plain
    floats (the covariance of ``k`` as its six distinct entries, the cross-covariance as a
    :mod:`fusion.mat3` matrix), as is the update once a fix."""

    def __init__(self, prior: CalibrationPrior) -> None:
        self.prior = prior
        sy, sc = prior.systematic, prior.self_calibrate
        self._enabled = sc.enabled
        self._turn_m_per_rad = sc.turn_m_per_rad
        kt, kr, kd = correction_params(sy.trans_scale, sy.rot_scale, sy.drift_per_m)
        self._k0 = (kt, kr, kd)
        st, sr = sy.trans_scale, sy.rot_scale
        # the prior's widths in the correction parameters (first order)
        sig = (sc.trans_scale_sigma / st**2, sc.rot_scale_sigma / sr**2,
               sc.drift_sigma_per_m / (st * sr))
        self._var0 = tuple(v * v for v in sig)
        self._grow = tuple(v / sc.memory_m for v in self._var0)  # per metre of motion
        lo = [k - _CLAMP_SIGMAS * v for k, v in zip(self._k0, sig, strict=True)]
        hi = [k + _CLAMP_SIGMAS * v for k, v in zip(self._k0, sig, strict=True)]
        # and the scales within the robot file's own bounds (0.5 to 1.5): never zero or less
        for i in (0, 1):
            lo[i], hi[i] = max(lo[i], 1.0 / _SCALE_MAX), min(hi[i], 1.0 / _SCALE_MIN)
        self._lo, self._hi = tuple(lo), tuple(hi)
        self._max_turn = math.radians(prior.max_correction_deg)
        self.reset()

    def reset(self) -> None:
        """Back to the prior (a new log)."""
        self.k: tuple[float, float, float] = self._k0
        v0, v1, v2 = self._var0
        # Sigma, upper triangle row by row: 00 01 02 11 12 22
        self._sig = [v0, 0.0, 0.0, v1, 0.0, v2]
        self.corrections = 0
        self.restart()

    def restart(self) -> None:
        """The pose is no longer correlated with ``k`` (the first pose, a relocalization):
        the next fix teaches nothing about ``k`` until the prediction correlates them."""
        self._c: Mat = ZERO  # C = Cov(pose, k): rows x, y, theta; columns k
        self._bad = False
        self.added: FloatArray = _ZERO

    def correct(self, measured: FloatArray, heading: float) -> FloatArray:
        """The corrected increment of ``measured`` (3,), ``base(k-1)`` frame, integrated from
        the ``field``-frame ``heading`` (radians). Propagates the cross-covariance and sets
        :attr:`added` (3, 3), what the calibration's uncertainty adds to the pose's
        covariance in this prediction (``field`` frame)."""
        dx, dy, dth = measured.tolist()
        kt, kr, kd = self.k
        ux, uy, ut = kt * dx, kt * dy, kr * dth + kd * dx
        if self._enabled:
            c, s = math.cos(heading), math.sin(heading)
            fx, fy = c * ux - s * uy, s * ux + c * uy  # field-frame displacement
            # B = [[b0, 0, 0], [b1, 0, 0], [0, dth, dx]] = d pose' / d k
            b0, b1 = c * dx - s * dy, s * dx + c * dy
            (c00, c01, c02), (c10, c11, c12), (c20, c21, c22) = self._c
            # F C: F is the identity but for -fy, fx in column 2 of rows 0 and 1
            f00, f01, f02 = c00 - fy * c20, c01 - fy * c21, c02 - fy * c22
            f10, f11, f12 = c10 + fx * c20, c11 + fx * c21, c12 + fx * c22
            s00, s01, s02, s11, s12, s22 = self._sig
            # B Sigma: rows b0 * Sigma[0], b1 * Sigma[0], dth * Sigma[1] + dx * Sigma[2]
            g20 = dth * s01 + dx * s02
            g21 = dth * s11 + dx * s12
            g22 = dth * s12 + dx * s22
            # X = (F C) B^T, column j: row j of B against the rows of F C
            x00, x01, x02 = f00 * b0, f00 * b1, f01 * dth + f02 * dx
            x10, x11, x12 = f10 * b0, f10 * b1, f11 * dth + f12 * dx
            x20, x21, x22 = c20 * b0, c20 * b1, c21 * dth + c22 * dx
            # B Sigma B^T
            q00, q01, q02 = b0 * b0 * s00, b0 * b1 * s00, b0 * g20
            q11, q12, q22 = b1 * b1 * s00, b1 * g20, dth * g21 + dx * g22
            a01, a02, a12 = x01 + x10 + q01, x02 + x20 + q02, x12 + x21 + q12
            self.added = read_only(np.array([[2.0 * x00 + q00, a01, a02],
                                             [a01, 2.0 * x11 + q11, a12],
                                             [a02, a12, 2.0 * x22 + q22]]))
            self._c = ((f00 + b0 * s00, f01 + b0 * s01, f02 + b0 * s02),
                       (f10 + b1 * s00, f11 + b1 * s01, f12 + b1 * s02),
                       (c20 + g20, c21 + g21, c22 + g22))
            # the random walk of k, to at most the prior's variance
            m = math.hypot(dx, dy) + self._turn_m_per_rad * abs(dth)
            sig = self._sig
            v0, v1, v2 = self._var0
            w0, w1, w2 = self._grow
            sig[0] = min(s00 + w0 * m, max(s00, v0))
            sig[3] = min(s11 + w1 * m, max(s11, v1))
            sig[5] = min(s22 + w2 * m, max(s22, v2))
        return np.array([ux, uy, ut])

    def jumped(self) -> None:
        """An odometry jump: the next fix is a relocalization, not learnt from."""
        self._bad = True

    def learn(self, update: PoseUpdate) -> None:
        """Condition ``k`` on what the engine's merges did to the pose (see the module's
        description); a change that is no such conditioning restarts the
        cross-covariance instead."""
        p = self.prior
        x0, x1, x2 = update.prior_mean.tolist()
        y0, y1, y2 = update.post_mean.tolist()
        d0, d1, d2 = y0 - x0, y1 - x1, wrap_angle(y2 - x2)
        if (not self._enabled or self._bad
                or not (math.hypot(d0, d1) <= p.max_correction_m and abs(d2) <= self._max_turn)):
            self.restart()
            return
        P, Pp = pad(update.prior_cov.tolist()), pad(update.post_cov.tolist())
        inv = inverse(P, 3)
        # P+ <= P: an update that leaves the pose less certain somewhere is no measurement
        # of it (rounding aside: relative to the pose's largest variance)
        shrink = plus(P, -1.0, Pp)
        if inv is None or not eigenvalues_above(
                shrink, -_SHRINK_TOL * max(P[0][0], P[1][1], P[2][2])):
            self.restart()
            return
        G = mul(transposed(self._c), inv)  # C^T P^-1: rows k, columns the pose
        Gt = transposed(G)
        drop = mul(mul(G, shrink), Gt)  # G (P - P+) G^T
        s = self._sig
        sig = [s[0] - drop[0][0], s[1] - drop[0][1], s[2] - drop[0][2], s[3] - drop[1][1],
               s[4] - drop[1][2], s[5] - drop[2][2]]
        g = times(G, (d0, d1, d2))
        k = (self.k[0] + g[0], self.k[1] + g[1], self.k[2] + g[2])
        cross = mul(Pp, Gt)
        if not math.isfinite(sum(sig) + sum(k) + sum(map(sum, cross))):  # inf, nan propagate
            self.restart()
            return
        lo, hi = self._lo, self._hi
        self.k = (min(max(k[0], lo[0]), hi[0]), min(max(k[1], lo[1]), hi[1]),
                  min(max(k[2], lo[2]), hi[2]))
        self._sig = sig
        self._c = cross
        self.corrections += 1

    @property
    def cross_cov(self) -> FloatArray:
        """``Cov(pose, k)``, shape (3, 3): rows the pose's ``x, y, theta`` (``field``
        frame), columns ``k``'s."""
        return np.array(self._c)

    @property
    def cov(self) -> FloatArray:
        """The covariance of ``k`` (:attr:`k`, the correction parameters), shape (3, 3)."""
        s00, s01, s02, s11, s12, s22 = self._sig
        return np.array([[s00, s01, s02], [s01, s11, s12], [s02, s12, s22]])

    def values(self) -> tuple[float, float, float]:
        """``(trans_scale, rot_scale, drift_per_m)`` of the current estimate."""
        kt, kr, kd = self.k
        st, sr = 1.0 / kt, 1.0 / kr
        return st, sr, -kd * sr * st

    def state(self) -> CalibrationState:
        """The estimate in the robot file's terms, with its standard deviations."""
        st, sr, drift = self.values()
        s = self._sig
        s0, s1, s2 = (math.sqrt(max(s[0], 0.0)), math.sqrt(max(s[3], 0.0)),
                      math.sqrt(max(s[5], 0.0)))
        return CalibrationState(st, sr, drift, s0 * st * st, s1 * sr * sr, s2 * st * sr,
                                self.corrections, self._enabled)
