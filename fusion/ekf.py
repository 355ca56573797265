"""An extended Kalman filter over the robot's pose, on filterpy.

State ``x = [x, y, theta]``: the robot's pose ``field_T_base`` (metres, radians), with
covariance ``P`` (3, 3). The prediction takes the odometry increment as the control
input through the four-alpha model (:mod:`localizers.motion`); updates take

- any linear(ized) :class:`~fusion.types.Constraint` a localizer reports (a Hough pose,
  the normal of a line, a compass heading): ``z = H x + v``, ``v ~ N(0, R)``;
- a range and/or bearing to a map landmark (nonlinear, linearized at the prior).

Angular residuals are wrapped to ``(-pi, pi]``; an optional Mahalanobis gate rejects
measurements whose squared distance exceeds a chi-square quantile.

This class is the numerical-fusion path of the project: ``--policy ekf`` runs it on every
report, and the rules can choose it as a merge method. It holds the state ``x``, ``P``
itself; the prediction is multiplied out in plain floats, and the measurement updates go
through filterpy's :class:`~filterpy.kalman.ExtendedKalmanFilter`, which is imported and
built on the first update. A replay whose rules never ask for one (the shipped RoboCup
rules merge with ``fusion.merge``) then does not import filterpy, whose package imports
``scipy.stats``: 0.5-0.6 s of a process's start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from fusion.geometry import compose, wrap_angle, wrap_angle_array
from fusion.types import Constraint, FloatArray
from localizers.motion import FourAlpha, decompose, process_noise

__all__ = ["CHI2_99", "PoseEKF", "UpdateResult"]

CHI2_99: dict[int, float] = {1: 6.635, 2: 9.210, 3: 11.345, 4: 13.277, 5: 15.086, 6: 16.812}
"""99 % quantiles of the chi-square distribution by degrees of freedom (the default gate)."""

_F8 = np.dtype(np.float64)


@dataclass(frozen=True, slots=True)
class UpdateResult:
    """The outcome of one measurement update.

    Attributes
    ----------
    accepted : bool
        False when the gate rejected the measurement (the state is unchanged).
    mahalanobis2 : float
        Squared Mahalanobis distance of the innovation, ``y^T S^-1 y``.
    dof : int
        Dimension of the measurement.
    """

    accepted: bool
    mahalanobis2: float
    dof: int


class PoseEKF:
    """EKF over ``(x, y, theta)`` in the ``field`` frame.

    Parameters
    ----------
    alpha : FourAlpha
        Odometry error model for the prediction.
    gate : float or None
        Squared Mahalanobis distance above which an update is rejected, or None for the
        99 % chi-square quantile of the measurement's dimension; ``math.inf`` disables it.
    """

    def __init__(self, alpha: FourAlpha | None = None, gate: float | None = None) -> None:
        self.alpha = alpha or FourAlpha()
        self.gate = gate
        self._kf: Any = None  # filterpy's filter: built by the first measurement update
        self._x = np.zeros(3)
        self._P = np.eye(3)

    def _filter(self) -> Any:
        """filterpy's ``ExtendedKalmanFilter`` with this filter's state, imported and built
        on first use (the measurement updates; the prediction does not need it)."""
        if self._kf is None:
            from filterpy.kalman import ExtendedKalmanFilter

            self._kf = ExtendedKalmanFilter(dim_x=3, dim_z=1)
        self._kf.x = self._x.copy()
        self._kf.P = self._P.copy()
        return self._kf

    # ------------------------------------------------------------------ state

    # Every method that sets the state leaves ``_x`` and ``_P`` float64 arrays of shape
    # (3,) and (3, 3): the two properties (read many times a cycle) copy them as they are.

    @property
    def mean(self) -> FloatArray:
        """The pose ``field_T_base``, shape (3,), metres and radians (a copy)."""
        x: FloatArray = self._x.copy()
        return x

    @property
    def cov(self) -> FloatArray:
        """The covariance of :attr:`mean`, shape (3, 3) (a copy)."""
        P: FloatArray = self._P.copy()
        return P

    def reset(self, pose: FloatArray, cov: FloatArray) -> None:
        """Set the state: ``pose`` shape (3,) in the ``field`` frame, ``cov`` shape (3, 3)."""
        nd, f8 = np.ndarray, _F8
        if type(pose) is nd and pose.dtype == f8 and pose.shape == (3,):
            # the usual input (a merge's result): the same floats, without the reshape and
            # the element writes
            x0, x1, x2 = pose.tolist()
            self._x = np.array((x0, x1, wrap_angle(x2)))
        else:
            self._x = np.array(pose, dtype=np.float64).reshape(3)
            self._x[2] = wrap_angle(float(self._x[2]))
        if type(cov) is nd and cov.dtype == f8 and cov.shape == (3, 3):
            self._P = cov.copy()
        else:
            self._P = np.array(cov, dtype=np.float64).reshape(3, 3)

    # ------------------------------------------------------------------ predict

    def predict(self, u: FloatArray) -> None:
        """Predict with the odometry increment ``u = base(k-1)_T_base(k)``, shape (3,).

        The EKF prediction with :func:`localizers.motion.linearize`'s Jacobian ``F`` and
        noise ``Q`` (``x = x (+) u``, ``P = F P F^T + Q``, symmetrized), multiplied out in
        plain floats (``F`` is the identity but for two entries); equal to the matrix
        products to rounding (tests/test_speed_paths.py)."""
        u = np.asarray(u, dtype=np.float64)
        rot1, trans, rot2 = decompose(u)
        x = self._x
        heading = float(x[2]) + rot1
        c, s = math.cos(heading), math.sin(heading)
        g02, g12 = -trans * s, trans * c
        q00, q01, q02, q11, q12, q22 = process_noise(float(x[2]), rot1, trans, rot2,
                                                     self.alpha)
        (p00, p01, p02), (p10, p11, p12), (p20, p21, p22) = self._P.tolist()
        # F P: rows 0 and 1 get g02, g12 times row 2
        a00, a01, a02 = p00 + g02 * p20, p01 + g02 * p21, p02 + g02 * p22
        a10, a11, a12 = p10 + g12 * p20, p11 + g12 * p21, p12 + g12 * p22
        # (F P) F^T + Q
        b00, b01, b02 = a00 + a02 * g02 + q00, a01 + a02 * g12 + q01, a02 + q02
        b10, b11, b12 = a10 + a12 * g02 + q01, a11 + a12 * g12 + q11, a12 + q12
        b20, b21, b22 = p20 + p22 * g02 + q02, p21 + p22 * g12 + q12, p22 + q22
        self._x = compose(x, u)
        s01, s02, s12 = 0.5 * (b01 + b10), 0.5 * (b02 + b20), 0.5 * (b12 + b21)
        self._P = np.array([[0.5 * (b00 + b00), s01, s02],
                            [0.5 * (b10 + b01), 0.5 * (b11 + b11), s12],
                            [0.5 * (b20 + b02), 0.5 * (b21 + b12), 0.5 * (b22 + b22)]])

    def grow(self, add: FloatArray) -> None:
        """Add ``add`` (3, 3) to the covariance, the mean unchanged: the same state as
        ``reset(mean, cov + add)``, without copying the state out and back."""
        if not (type(add) is np.ndarray and add.dtype == _F8 and add.shape == (3, 3)):
            add = np.asarray(add, dtype=np.float64).reshape(3, 3)
        self._P = self._P + add

    # ------------------------------------------------------------------ updates

    def _gate_for(self, dof: int) -> float:
        if self.gate is not None:
            return self.gate
        return CHI2_99.get(dof, CHI2_99[6])

    def _update(
        self,
        z: FloatArray,
        H: FloatArray,
        hx: FloatArray,
        R: FloatArray,
        angular: FloatArray | np.ndarray,
    ) -> UpdateResult:
        ang = np.asarray(angular, dtype=bool)

        def residual(a: FloatArray, b: FloatArray) -> FloatArray:
            y = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
            if ang.any():
                y = y.copy()
                y[ang] = wrap_angle_array(y[ang])
            return y

        y = residual(z, hx)
        S = H @ self._P @ H.T + R
        try:
            d2 = float(y @ np.linalg.solve(S, y))
        except np.linalg.LinAlgError:
            return UpdateResult(False, math.inf, len(z))
        if not math.isfinite(d2) or d2 > self._gate_for(len(z)):
            return UpdateResult(False, d2, len(z))
        kf = self._filter()
        kf.update(z, lambda _x: H, lambda _x: hx, R=R, residual=residual)
        self._x = np.asarray(kf.x, dtype=np.float64).reshape(3).copy()
        self._x[2] = wrap_angle(float(self._x[2]))
        self._P = np.asarray(0.5 * (kf.P + kf.P.T), dtype=np.float64)
        return UpdateResult(True, d2, len(z))

    def update_constraint(self, c: Constraint) -> UpdateResult:
        """Update with a linear measurement ``z = H x + v`` (a localizer's constraint).

        Parameters
        ----------
        c : Constraint
            ``H`` (k, 3), ``z`` (k,), ``R`` (k, k), ``angular`` (k,) — ``field`` frame.
        """
        H = np.asarray(c.H, dtype=np.float64).reshape(-1, 3)
        hx = H @ self._x
        return self._update(np.asarray(c.z, dtype=np.float64), H, hx, c.R, c.angular)

    def update_landmark(
        self,
        position: tuple[float, float],
        bearing: float | None,
        rng: float | None,
        sigma_bearing: float,
        sigma_range: float,
    ) -> UpdateResult:
        """Update with a landmark seen at a bearing and/or range.

        Parameters
        ----------
        position : (float, float)
            The landmark's position in the ``field`` frame, metres.
        bearing : float or None
            Measured bearing in the ``base`` frame, radians.
        rng : float or None
            Measured range, metres.
        sigma_bearing, sigma_range : float
            Standard deviations (radians, metres).
        """
        x, y, th = self._x.tolist()
        dx, dy = position[0] - x, position[1] - y
        q = dx * dx + dy * dy
        if q < 1e-12:
            return UpdateResult(False, math.inf, 0)
        r = math.sqrt(q)
        rows_H: list[list[float]] = []
        z: list[float] = []
        hx: list[float] = []
        var: list[float] = []
        ang: list[bool] = []
        if rng is not None:
            rows_H.append([-dx / r, -dy / r, 0.0])
            z.append(rng)
            hx.append(r)
            var.append(sigma_range**2)
            ang.append(False)
        if bearing is not None:
            rows_H.append([dy / q, -dx / q, -1.0])
            z.append(bearing)
            hx.append(wrap_angle(math.atan2(dy, dx) - th))
            var.append(sigma_bearing**2)
            ang.append(True)
        if not z:
            return UpdateResult(False, math.inf, 0)
        return self._update(
            np.array(z), np.array(rows_H), np.array(hx), np.diag(var), np.array(ang)
        )
