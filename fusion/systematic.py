"""The odometry's systematic error, fitted on ground truth: one implementation for the
calibration (:mod:`fusion.calibrate.odometry`) and the tracking floor
(:mod:`fusion.compare.floor`).

The model is the robot file's and the simulator's (:mod:`localizers.odometry_calib`):
``m_xy = trans_scale * u_xy`` and ``m_theta = rot_scale * u_theta + drift_per_m * u_x`` for
a measured increment ``m`` and the true one ``u``. The random part is the simulator's
diffusion: variances ``trans_sigma^2 d`` and ``lateral_sigma^2 d`` of the translation
(``d = |u_xy|``), ``rot_sigma^2 |u_theta| + rot_sigma_per_m^2 d`` of the rotation. Each
least-squares fit is weighted by those variances; a residual beyond :data:`TRIM_SIGMA` of
them (a push odometry missed, flagged or not) is left out of the next iteration.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize

from fusion.geometry import wrap_angle_array
from fusion.types import FloatArray

__all__ = ["MIN_MOTION", "TRIM_SIGMA", "fit_systematic", "rot_variance_fit"]

TRIM_SIGMA = 5.0
"""Residuals farther than this many modelled sigmas are outliers (pushes odometry missed)."""

MIN_MOTION = 1e-6
"""Increments smaller than this (m and rad) carry no information on the error model."""


def rot_variance_fit(r: FloatArray, ath: FloatArray, d: FloatArray) -> FloatArray:
    """ML of ``var(r) = A |dtheta| + B d``: returns ``(A, B)``."""
    def f(x: FloatArray) -> tuple[float, FloatArray]:
        A, Bv = np.exp(x)
        v = A * ath + Bv * d + 1e-14
        q = r * r / v
        g = 0.5 * (1.0 / v - q / v)
        return 0.5 * float(np.sum(np.log(v) + q)), np.array([np.sum(g * ath) * A,
                                                               np.sum(g * d) * Bv])
    res = minimize(f, np.log([1e-4, 1e-5]), jac=True, method="TNC",
                   bounds=[(-40.0, 2.0)] * 2)
    return np.asarray(np.exp(res.x), dtype=np.float64)


def fit_systematic(m: FloatArray, u: FloatArray) -> FloatArray:
    """The systematic error and the diffusion of measured increments ``m`` against true
    ones ``u`` (each (N, 3), ``base(k-1)`` frame): ``(trans_scale, rot_scale, drift_per_m,
    trans_sigma, lateral_sigma, rot_sigma, rot_sigma_per_m)``, weighted least squares
    iterated three times with the residuals beyond :data:`TRIM_SIGMA` left out; all NaN
    when fewer than three increments translate."""
    d = np.hypot(u[:, 0], u[:, 1])
    ath = np.abs(u[:, 2])
    keep = np.ones(len(m), dtype=bool)
    out = np.full(7, np.nan)
    var_th = ath + d + 1e-9
    for _ in range(3):
        mv = keep & (d > MIN_MOTION)
        if mv.sum() < 3:
            return out
        w = 1.0 / d[mv]
        k = float(np.sum(w * (m[mv, 0] * u[mv, 0] + m[mv, 1] * u[mv, 1]))
                  / np.sum(w * d[mv] ** 2))
        rx, ry = m[:, 0] - k * u[:, 0], m[:, 1] - k * u[:, 1]
        st2 = float(np.mean(rx[mv] ** 2 / d[mv]))
        sl2 = float(np.mean(ry[mv] ** 2 / d[mv]))
        rot = keep & ((ath > MIN_MOTION) | (d > MIN_MOTION))
        X = np.column_stack([u[rot, 2], u[rot, 0]])
        wt = 1.0 / np.sqrt(var_th[rot])
        coef, *_ = np.linalg.lstsq(X * wt[:, None], (m[rot, 2] - u[rot, 2]) * wt, rcond=None)
        rs, drift = 1.0 + float(coef[0]), float(coef[1])
        rth = wrap_angle_array(m[:, 2] - rs * u[:, 2] - drift * u[:, 0])
        A, Bv = rot_variance_fit(rth[rot], ath[rot], d[rot])
        var_th = A * ath + Bv * d + 1e-12
        zx = rx / np.sqrt(st2 * d + 1e-12)
        zy = ry / np.sqrt(sl2 * d + 1e-12)
        zt = rth / np.sqrt(var_th)
        keep = (np.abs(zx) < TRIM_SIGMA) & (np.abs(zy) < TRIM_SIGMA) & (np.abs(zt) < TRIM_SIGMA)
        out = np.array([k, rs, drift, np.sqrt(st2), np.sqrt(sl2), np.sqrt(A), np.sqrt(Bv)])
    return out
