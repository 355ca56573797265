"""The odometry motion model: the four-alpha model of Probabilistic Robotics (ch. 5.4).

An odometry increment ``u = base(k-1)_T_base(k)`` (from two cumulative odometry poses,
:func:`fusion.geometry.relative`) is decomposed into a first rotation, a translation and
a second rotation; each gets a variance that grows with the motion:

- ``var_rot1  = a1 * rot1**2 + a2 * trans**2``
- ``var_trans = a3 * trans**2 + a4 * (rot1**2 + rot2**2)``
- ``var_rot2  = a1 * rot2**2 + a2 * trans**2``

(``a1``: rotation noise from rotation, ``a2``: rotation from translation, ``a3``:
translation from translation, ``a4``: translation from rotation; all dimensionless, as
variances per squared motion). Driving backwards is a translation of negative length, not
a half turn followed by a forward translation.

The variances take the rotations of :func:`noise_rotations`: for an increment shorter than
:data:`ARC_TRANS_M` the two rotations are half the turn each (the chord of an arc), not the
bearing of the translation. A step of a few micrometres (a robot starting to move, turning
in place) has a bearing anywhere, and ``a1 * rot1**2`` of a bearing near 90 degrees gives
the heading a standard deviation of some ten degrees from nothing; at a higher odometry
rate such steps come more often.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fusion.geometry import compose, wrap_angle
from fusion.types import FloatArray

__all__ = ["ARC_TRANS_M", "FourAlpha", "NoiseScaleParams", "decompose", "increment_cov",
           "linearize", "noise_rotations", "noise_terms", "predict", "process_noise"]

_EPS_TRANS = 1e-9

ARC_TRANS_M = 1e-4
"""Below this translation (metres; 1 cm/s at 100 Hz) an increment's noise takes half its
turn as each rotation (:func:`noise_rotations`), as AMCL does below 1 cm
(``amcl_odom.cpp``: no bearing from two poses extremely near each other). 1 cm here took
from slow motion the only rotation variance the model gave it: ``fusion calibrate`` then
fitted ``a2`` at its bound on a log of slow motion (docs/localizers.md, "odometry")."""
_F8 = np.dtype(np.float64)


@dataclass(frozen=True, slots=True)
class FourAlpha:
    """Parameters of the four-alpha odometry error model (dimensionless).

    Attributes
    ----------
    a1 : float
        Rotation variance per squared rotation (rad^2 / rad^2).
    a2 : float
        Rotation variance per squared translation (rad^2 / m^2).
    a3 : float
        Translation variance per squared translation (m^2 / m^2).
    a4 : float
        Translation variance per squared rotation (m^2 / rad^2).
    """

    a1: float = 0.01
    a2: float = 0.0005
    a3: float = 0.01
    a4: float = 0.0001


@dataclass(frozen=True, slots=True)
class NoiseScaleParams:
    """How the engine learns one scale of the four alphas from the fixes
    (:mod:`fusion.engine.noise_scale`; the robot file's ``odometry.learn_noise``).

    Attributes
    ----------
    enabled : bool
        Learn the scale (otherwise the alphas are used as they are).
    min_scale, max_scale : float
        Bounds of the scale.
    prior_fixes : float
        The weight of the robot file's alphas (scale 1), in fixes.
    memory_fixes : float
        The forgetting's time constant, in fixes.
    """

    enabled: bool = False
    min_scale: float = 0.05
    max_scale: float = 4.0
    prior_fixes: float = 5.0
    memory_fixes: float = 200.0


def decompose(u: FloatArray) -> tuple[float, float, float]:
    """Split an increment into ``(rot1, trans, rot2)``.

    Parameters
    ----------
    u : ndarray, shape (3,)
        ``base(k-1)_T_base(k)``: metres, metres, radians.

    Returns
    -------
    rot1, trans, rot2 : float
        Radians, metres (negative when driving backwards), radians;
        ``rot1 + rot2 == u[2]`` (wrapped).
    """
    if type(u) is np.ndarray and u.dtype == _F8 and u.shape == (3,):
        dx, dy, dth = u.tolist()  # the same floats, in one call
    else:
        dx, dy, dth = float(u[0]), float(u[1]), float(u[2])
    trans = math.hypot(dx, dy)
    if trans < _EPS_TRANS:
        return 0.0, 0.0, wrap_angle(dth)
    rot1 = math.atan2(dy, dx)
    if dx < 0.0:  # backwards: a negative translation along the heading
        rot1 = wrap_angle(rot1 + math.pi)
        trans = -trans
    return rot1, trans, wrap_angle(dth - rot1)


def noise_rotations(rot1: float, trans: float, rot2: float) -> tuple[float, float]:
    """The two rotations the variances of :func:`decompose`'s ``(rot1, trans, rot2)`` are
    computed from: themselves, or, for ``|trans| <`` :data:`ARC_TRANS_M`, half the turn
    ``rot1 + rot2`` each (an arc's chord: a differential drive's short step, whatever
    direction its few micrometres of translation happen to point)."""
    if abs(trans) < ARC_TRANS_M:
        half = 0.5 * wrap_angle(rot1 + rot2)
        return half, half
    return rot1, rot2


def linearize(
    pose: FloatArray, u: FloatArray, alpha: FourAlpha
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The motion model linearized at ``pose``, for an EKF's prediction.

    Parameters
    ----------
    pose : ndarray, shape (3,)
        ``field_T_base(k-1)``: metres, radians.
    u : ndarray, shape (3,)
        Odometry increment ``base(k-1)_T_base(k)``.
    alpha : FourAlpha
        The error model.

    Returns
    -------
    mean : ndarray, shape (3,)
        ``field_T_base(k) = pose (+) u``, heading wrapped.
    G : ndarray, shape (3, 3)
        Jacobian of the mean in the state.
    Q : ndarray, shape (3, 3)
        Process noise in the state: ``V M V^T`` with ``V`` the Jacobian in
        ``(rot1, trans, rot2)`` and ``M`` their variances.
    """
    rot1, trans, rot2 = decompose(u)
    heading = float(pose[2]) + rot1
    c, s = math.cos(heading), math.sin(heading)
    G = np.array([[1.0, 0.0, -trans * s], [0.0, 1.0, trans * c], [0.0, 0.0, 1.0]])
    return compose(pose, u), G, _matrix(process_noise(float(pose[2]), rot1, trans, rot2,
                                                      alpha))


def increment_cov(u: FloatArray, alpha: FourAlpha) -> FloatArray:
    """The covariance (3, 3) of an odometry increment ``u = base(k-1)_T_base(k)`` (shape
    (3,), metres and radians) in the ``base(k-1)`` frame: :func:`predict` of a certain
    pose at the origin, ``predict(zeros(3), zeros((3, 3)), u, alpha)[1]``, bit for bit,
    without the Jacobian and the composition (the odometry localizer's every cycle)."""
    rot1, trans, rot2 = decompose(u)
    return _matrix(process_noise(0.0, rot1, trans, rot2, alpha))  # as predict's at 0.0


def process_noise(theta: float, rot1: float, trans: float, rot2: float, alpha: FourAlpha
                  ) -> tuple[float, float, float, float, float, float]:
    """:func:`noise_terms` of the increment ``(rot1, trans, rot2)`` (:func:`decompose`)
    from a pose of heading ``theta`` (radians, ``field`` frame), with the rotations of
    :func:`noise_rotations`: the one place the prediction's process noise is made."""
    n1, n2 = noise_rotations(rot1, trans, rot2)
    heading = theta + n1
    return noise_terms(math.cos(heading), math.sin(heading), n1, trans, n2, alpha)


def _matrix(q: tuple[float, float, float, float, float, float]) -> FloatArray:
    """The symmetric (3, 3) of :func:`noise_terms`' six entries."""
    q00, q01, q02, q11, q12, q22 = q
    return np.array([[q00, q01, q02], [q01, q11, q12], [q02, q12, q22]])


def _noise(c: float, s: float, rot1: float, trans: float, rot2: float,
           alpha: FourAlpha) -> FloatArray:
    """``V M V^T`` (symmetrized) for the heading ``atan2(s, c)`` after ``rot1``."""
    return _matrix(noise_terms(c, s, rot1, trans, rot2, alpha))


def noise_terms(c: float, s: float, rot1: float, trans: float, rot2: float,
                alpha: FourAlpha) -> tuple[float, float, float, float, float, float]:
    """The process noise ``Q = V M V^T`` of :func:`linearize` as plain floats
    ``(Q00, Q01, Q02, Q11, Q12, Q22)`` (it is symmetric), for the heading
    ``atan2(s, c)`` (radians, ``field`` frame) after ``rot1``.

    ``V = [[-trans s, c, 0], [trans c, s, 0], [1, 0, 1]]`` and
    ``M = diag(var_rot1, var_trans, var_rot2)``, multiplied out (the zero terms
    dropped): a few float operations instead of four numpy calls. Agrees with the matrix
    product to rounding
    (tests/test_speed_paths.py::test_noise_terms_are_the_matrix_product); no entry is a
    negative zero."""
    tt = trans * trans
    var_r1 = alpha.a1 * rot1 * rot1 + alpha.a2 * tt
    var_tr = alpha.a3 * tt + alpha.a4 * (rot1 * rot1 + rot2 * rot2)
    var_r2 = alpha.a1 * rot2 * rot2 + alpha.a2 * tt
    v00, v10 = -trans * s, trans * c
    w00, w10 = v00 * var_r1, v10 * var_r1  # first column of V M
    w01, w11 = c * var_tr, s * var_tr  # second column
    q01 = 0.5 * ((w00 * v10 + w01 * s) + (w10 * v00 + w11 * c))
    # + 0.0: no negative zero (the matrix code's symmetrization added one's positive twin)
    return (w00 * v00 + w01 * c + 0.0, q01 + 0.0, w00 + 0.0, w10 * v10 + w11 * s + 0.0,
            w10 + 0.0, var_r1 + var_r2 + 0.0)


def predict(
    pose: FloatArray, cov: FloatArray, u: FloatArray, alpha: FourAlpha
) -> tuple[FloatArray, FloatArray]:
    """Move a pose estimate by an odometry increment and grow its covariance.

    Parameters
    ----------
    pose, u, alpha : as in :func:`linearize`
    cov : ndarray, shape (3, 3)
        Covariance of ``pose`` over (x, y, theta).

    Returns
    -------
    pose : ndarray, shape (3,)
        The ``mean`` of :func:`linearize`.
    cov : ndarray, shape (3, 3)
        ``G P G^T + Q`` with its ``G`` and ``Q``.
    """
    mean, G, Q = linearize(pose, u, alpha)
    new_cov = G @ cov @ G.T + Q
    return mean, 0.5 * (new_cov + new_cov.T)


@dataclass(frozen=True, slots=True, eq=False)
class OdometryIncrement:
    """The robot's motion over one cycle, from odometry, and what to do with it.

    Attributes
    ----------
    t0, t1 : float
        Times of the previous and the current odometry record, seconds.
    measured : ndarray, shape (3,)
        ``base(t0)_T_base(t1)`` as odometry measured it: metres, metres, radians.
    jump : bool
        True when ``measured`` is faster than the robot can move: do not integrate it.
    u : ndarray, shape (3,)
        The increment to integrate, ``base(t0)_T_base(t1)``: ``measured`` when
        plausible, zero (hold the pose) on a jump.
    cov : ndarray, shape (3, 3)
        Covariance of ``u`` over (x, y, theta), in the ``base(t0)`` frame, from the
        four-alpha model; on a jump it is instead the largest plausible motion of the
        cycle, ``diag(d^2, d^2, a^2)`` with ``d = max_linear_speed_mps * dt`` and
        ``a = max_angular_speed * dt``, ``dt`` the time the motion was judged over (its
        interval, at least the usual one, and what a late record before it left unused:
        :class:`~localizers.odometry.OdometryLocalizer`; isotropic in x, y: the same in
        any frame).
    extra_cov : ndarray, shape (3, 3)
        What the engine should add to its pose covariance after
        :func:`localizers.motion.predict` with ``u``, ``field`` frame: when plausible,
        what the uncertain calibration of ``u`` adds (:mod:`localizers.odometry_calib`;
        zero when it is not estimated), the largest-plausible-motion covariance above on a
        jump.
    """

    t0: float
    t1: float
    measured: FloatArray
    jump: bool
    u: FloatArray
    cov: FloatArray
    extra_cov: FloatArray

    @property
    def dt(self) -> float:
        """``t1 - t0``, seconds."""
        return self.t1 - self.t0
