"""The odometry's random error learned from the fixes: one scale of the four alphas.

A robot file's alphas (``a1..a4``) are a guess about the odometry's random error. Too
large, and the prior grows so fast between fixes that a wrong fix 20 degrees off passes
the EKF's gate (csail, docs/real-data.md); too small, and good fixes are refused. The data
say which: each fix's innovation ``nu = z - H x`` against its predicted covariance ``S =
H P H^T + R``. With the prediction's noise written ``P = P_rest + q A`` (``A`` the process
noise of the robot file's alphas accumulated since the last applied fix, ``q`` the scale in
use, ``P_rest`` everything else: the last fix's covariance carried forward, jumps, the
diffusion), a fix's normalized squared innovation has the expectation

    E[nu^T S^-1 nu] = m + (q_true - q) a,    a = tr(S^-1 H A H^T)

(``m`` the constraint's rows), so ``r = nu^T S^-1 nu - m + q a`` has the expectation
``q_true a`` and, for normal errors, about the variance ``2 m``: weighted least squares
gives ``q = sum w r / sum w a`` with ``w = a / 2m`` (a fix just after the previous one,
``a`` near 0, says nothing about ``q``), the data forgotten with the factor ``1 - 1 /
memory_fixes`` a fix, the robot file's ``q = 1`` added with the weight of
``prior_fixes`` fixes that tell ``q`` well (``a = m``, full fixes), and the result
bounded to ``[min_scale, max_scale]``. A refused fix counts too, its ``nu^T S^-1 nu``
clipped to the gate's 99 % value: a prior too tight for the data makes the fixes
refused, and they must raise ``q``.

The engine predicts with ``q`` times the robot file's alphas (``StepInfo.noise_scale``).
It learns from the first absolute fix of each cycle in passive mode only (the prior of the
following ones is that fix's posterior), and a relocalization (a new pose) starts ``A``
again from zero.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fusion.ekf import CHI2_99, PoseEKF
from fusion.merge import innovation
from fusion.types import Constraint, FloatArray
from localizers.motion import FourAlpha, NoiseScaleParams

__all__ = ["NoiseSample", "NoiseScale"]

_PRIOR_INFO = 1.5
"""The information about ``q`` of one of the prior's fixes: that of a full fix (``m = 3``)
whose alphas' part of ``S`` is as large as the rest (``a = m``), ``a^2 / 2m``."""


@dataclass(frozen=True, slots=True)
class NoiseSample:
    """One fix's terms (:meth:`NoiseScale.sample`).

    Attributes
    ----------
    nis : float
        ``nu^T S^-1 nu``, clipped to the 99 % chi-square value of ``rows``.
    a : float
        ``tr(S^-1 H A H^T)``: the part of ``S`` the scaled alphas make, at ``q = 1``.
    rows : int
        The constraint's rows ``m``.
    """

    nis: float
    a: float
    rows: int


class NoiseScale:
    """The scale ``q`` of the robot file's alphas, learned online (module docstring).

    Parameters
    ----------
    params : NoiseScaleParams
        Bounds, prior weight and memory (the robot file's ``odometry.learn_noise``).
    base : FourAlpha
        The robot file's alphas (``q = 1``).
    """

    def __init__(self, params: NoiseScaleParams, base: FourAlpha) -> None:
        self.params = params
        self.base = base
        self._acc = PoseEKF(base)  # propagates A with the robot file's alphas
        self.reset()

    def reset(self) -> None:
        """Forget what was learnt: ``q = 1``, ``A = 0``."""
        self.scale = 1.0
        self._r = 0.0
        self._a = 0.0
        self._acc.reset(np.zeros(3), np.zeros((3, 3)))

    def alpha(self) -> FourAlpha:
        """The alphas the prediction uses: the robot file's times :attr:`scale`."""
        b, q = self.base, self.scale
        return FourAlpha(b.a1 * q, b.a2 * q, b.a3 * q, b.a4 * q)

    def predicted(self, mean_before: FloatArray, u: FloatArray) -> None:
        """Carry ``A`` through the prediction by ``u`` from ``mean_before`` (3,), and add
        the process noise of the robot file's alphas."""
        self._acc.reset(mean_before, self._acc.cov)
        self._acc.predict(u)

    def restart(self) -> None:
        """A fix was applied or a new pose set: ``A`` starts again from zero."""
        self._acc.reset(np.zeros(3), np.zeros((3, 3)))

    def sample(self, mean: FloatArray, cov: FloatArray, c: Constraint) -> NoiseSample | None:
        """The terms of a fix ``c`` against the prior ``(mean (3,), cov (3, 3))``; None
        when ``S`` is singular or a term is not finite."""
        inn = innovation(mean, cov, c)
        if inn.S_inv is None:
            return None
        rows = len(inn.y)
        nis = inn.mahalanobis2
        a = float(np.trace(inn.S_inv @ inn.H @ self._acc.cov @ inn.H.T))
        if not (math.isfinite(nis) and math.isfinite(a)) or nis < 0.0 or a < 0.0:
            return None
        return NoiseSample(min(nis, CHI2_99.get(rows, CHI2_99[6])), a, rows)

    def observe(self, s: NoiseSample) -> None:
        """Learn from one fix's terms (applied or refused by the gate)."""
        p = self.params
        keep = 1.0 - 1.0 / p.memory_fixes
        # each fix weighs as the information it holds about q: r / a has the variance
        # 2 m / a^2, so a fix right after the previous one (a near 0) says nothing
        w = s.a / (2.0 * s.rows)
        self._r = keep * self._r + w * (s.nis - s.rows + self.scale * s.a)
        self._a = keep * self._a + w * s.a
        prior = p.prior_fixes * _PRIOR_INFO
        q = (self._r + prior) / (self._a + prior)
        self.scale = min(max(q, p.min_scale), p.max_scale)
