"""SE(2) geometry: the one place where angles are wrapped and poses composed.

Every function here works on plain floats or on numpy arrays whose last axis holds
``(x, y, theta)`` (metres, metres, radians), so the same code serves a single pose and a
batch of ``N`` poses of shape ``(N, 3)``. Angles are counter-clockwise and wrapped to
``(-pi, pi]`` as in REP-103.

Conventions
-----------
A pose ``a_T_b = (x, y, theta)`` places frame ``b`` in frame ``a``: a point ``p_b`` given in
``b`` is ``p_a = R(theta) @ p_b + (x, y)`` in ``a``. For example the robot's pose in the map
frame is ``field_T_base``; a range point in the robot frame is taken to the map frame by
:func:`transform_points` with that pose.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "TWO_PI",
    "angle_diff",
    "compose",
    "interpolate_pose",
    "inverse",
    "normalize_lines",
    "point_segment_distance",
    "relative",
    "rotation",
    "transform_points",
    "transform_points_by",
    "wrap_angle",
    "wrap_angle_array",
    "wrap_half_turn",
]

TWO_PI = 2.0 * math.pi

FloatArray = NDArray[np.float64]


def wrap_angle(angle: float) -> float:
    """Wrap one angle to ``(-pi, pi]``.

    Parameters
    ----------
    angle : float
        Angle in radians, any magnitude.

    Returns
    -------
    float
        The same direction in ``(-pi, pi]``; ``pi`` maps to ``pi`` and ``-pi`` to ``pi``.
        An angle already in range is returned unchanged (bit for bit).
    """
    if -math.pi < angle <= math.pi:
        return angle  # already in range: returned exactly, not shifted by rounding
    wrapped = math.fmod(angle + math.pi, TWO_PI)
    if wrapped <= 0.0:
        wrapped += TWO_PI
    return wrapped - math.pi


def wrap_angle_array(angle: ArrayLike) -> FloatArray:
    """Wrap an array of angles to ``(-pi, pi]``, element-wise.

    Parameters
    ----------
    angle : array_like, shape (...)
        Angles in radians.

    Returns
    -------
    ndarray, shape (...)
        The wrapped angles, float64. Agrees with :func:`wrap_angle` element by element.
    """
    a = np.asarray(angle, dtype=np.float64)
    wrapped = np.fmod(a + math.pi, TWO_PI)
    wrapped = np.where(wrapped <= 0.0, wrapped + TWO_PI, wrapped) - math.pi
    in_range = (a > -math.pi) & (a <= math.pi)
    return np.asarray(np.where(in_range, a, wrapped), dtype=np.float64)


def wrap_half_turn(angle: ArrayLike) -> FloatArray:
    """Same as :func:`wrap_angle_array` but modulo ``pi``: line directions, wrapped to
    ``[-pi/2, pi/2)``.

    Used for differences between Hough angles, where a line at ``theta`` and one at
    ``theta + pi`` are the same line.
    """
    a = np.asarray(angle, dtype=np.float64)
    return np.asarray(np.mod(a + math.pi / 2.0, math.pi) - math.pi / 2.0, dtype=np.float64)


def normalize_lines(theta: FloatArray, rho: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Bring lines ``(theta, rho)`` (the normal's angle and the signed distance, the Hough
    convention) to ``theta`` in ``[0, pi)``, flipping the sign of ``rho`` where needed.

    Written with numpy functions numba also compiles: the Hough kernels compile this one
    (:mod:`localizers.hough._kernels`).

    Parameters
    ----------
    theta, rho : ndarray, shape (K,)
        Normal angle (radians, any value) and signed distance (metres).

    Returns
    -------
    theta, rho : ndarray, shape (K,)
        The same lines, ``theta`` in ``[0, pi)``.
    """
    th = np.asarray(theta, dtype=np.float64)
    rh = np.asarray(rho, dtype=np.float64)
    turns = np.floor(th / math.pi)
    out_th = th - turns * math.pi
    odd = np.mod(turns, 2.0) != 0.0
    out_rh = np.where(odd, -rh, rh)
    # guard the half-open interval against rounding (theta == pi after subtraction)
    at_pi = out_th >= math.pi
    out_th = np.where(at_pi, out_th - math.pi, out_th)
    out_rh = np.where(at_pi, -out_rh, out_rh)
    return out_th, out_rh


def angle_diff(a: float, b: float) -> float:
    """Signed smallest difference ``a - b`` between two angles, in ``(-pi, pi]`` radians."""
    return wrap_angle(a - b)


def rotation(theta: float) -> FloatArray:
    """2x2 rotation matrix of ``theta`` radians (counter-clockwise), shape (2, 2)."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]], dtype=np.float64)


_F8 = np.dtype(np.float64)


def _compose_floats(px: float, py: float, pt: float, qx: float, qy: float,
                    qt: float) -> FloatArray:
    """:func:`compose` of two poses given as floats (metres, radians), shape (3,)."""
    cs, sn = math.cos(pt), math.sin(pt)
    return np.array([px + cs * qx - sn * qy, py + sn * qx + cs * qy, wrap_angle(pt + qt)])


def _inverse_floats(px: float, py: float, pt: float) -> tuple[float, float, float]:
    """:func:`inverse` of a pose given as floats (metres, radians), as floats."""
    cs, sn = math.cos(pt), math.sin(pt)
    return (-cs * px - sn * py, sn * px - cs * py, wrap_angle(-pt))


def compose(a_T_b: ArrayLike, b_T_c: ArrayLike) -> FloatArray:
    """Compose two SE(2) poses: ``a_T_c = a_T_b (+) b_T_c``.

    Parameters
    ----------
    a_T_b : array_like, shape (3,) or (N, 3)
        Pose of frame ``b`` in frame ``a``: ``(x, y, theta)`` in metres and radians.
    b_T_c : array_like, shape (3,) or (N, 3)
        Pose of frame ``c`` in frame ``b``. Broadcasts against ``a_T_b``.

    Returns
    -------
    ndarray, shape (3,) or (N, 3)
        Pose of ``c`` in ``a``, heading wrapped to ``(-pi, pi]``.
    """
    nd = np.ndarray
    if (type(a_T_b) is nd and type(b_T_c) is nd and a_T_b.shape == (3,)
            and b_T_c.shape == (3,) and a_T_b.dtype == _F8 and b_T_c.dtype == _F8):
        # one pose as float64 arrays (every per-cycle call): scalar arithmetic on plain
        # floats, without numpy's overhead per call on three numbers
        return _compose_floats(*a_T_b.tolist(), *b_T_c.tolist())
    p = np.asarray(a_T_b, dtype=np.float64)
    q = np.asarray(b_T_c, dtype=np.float64)
    if p.shape == (3,) and q.shape == (3,):
        return _compose_floats(*p.tolist(), *q.tolist())
    c = np.cos(p[..., 2])
    s = np.sin(p[..., 2])
    x = p[..., 0] + c * q[..., 0] - s * q[..., 1]
    y = p[..., 1] + s * q[..., 0] + c * q[..., 1]
    th = wrap_angle_array(p[..., 2] + q[..., 2])
    return np.stack([x, y, th], axis=-1)


def inverse(a_T_b: ArrayLike) -> FloatArray:
    """Invert an SE(2) pose: ``b_T_a = (a_T_b)^-1``.

    Parameters
    ----------
    a_T_b : array_like, shape (3,) or (N, 3)
        Pose of ``b`` in ``a`` (metres, radians).

    Returns
    -------
    ndarray, shape (3,) or (N, 3)
        Pose of ``a`` in ``b``, heading wrapped to ``(-pi, pi]``.
    """
    p = a_T_b if type(a_T_b) is np.ndarray and a_T_b.dtype == _F8 else np.asarray(
        a_T_b, dtype=np.float64)
    if p.shape == (3,):  # one pose: scalar arithmetic, without numpy's overhead per call
        return np.array(_inverse_floats(*p.tolist()))
    c = np.cos(p[..., 2])
    s = np.sin(p[..., 2])
    x = -c * p[..., 0] - s * p[..., 1]
    y = s * p[..., 0] - c * p[..., 1]
    th = wrap_angle_array(-p[..., 2])
    return np.stack([x, y, th], axis=-1)


def relative(a_T_b: ArrayLike, a_T_c: ArrayLike) -> FloatArray:
    """Pose of ``c`` seen from ``b``: ``b_T_c = (a_T_b)^-1 (+) a_T_c``.

    This is the odometry increment between two cumulative odometry poses
    (``a`` = the odom frame, ``b`` = the robot at the previous cycle, ``c`` = now).

    Parameters
    ----------
    a_T_b, a_T_c : array_like, shape (3,) or (N, 3)
        Two poses in the same frame ``a`` (metres, radians).

    Returns
    -------
    ndarray, shape (3,) or (N, 3)
        ``b_T_c``, heading wrapped to ``(-pi, pi]``.
    """
    nd = np.ndarray
    if (type(a_T_b) is nd and type(a_T_c) is nd and a_T_b.shape == (3,)
            and a_T_c.shape == (3,) and a_T_b.dtype == _F8 and a_T_c.dtype == _F8):
        # one pose (the odometry increment, every cycle): compose(inverse(a_T_b), a_T_c)
        # on the same floats, without the intermediate array
        return _compose_floats(*_inverse_floats(*a_T_b.tolist()), *a_T_c.tolist())
    return compose(inverse(a_T_b), a_T_c)


def transform_points(a_T_b: ArrayLike, points_b: ArrayLike) -> FloatArray:
    """Express points given in frame ``b`` in frame ``a``.

    Parameters
    ----------
    a_T_b : array_like, shape (3,)
        Pose of ``b`` in ``a`` (metres, radians), e.g. the robot's pose in the map frame.
    points_b : array_like, shape (N, 2)
        Points in frame ``b``, metres.

    Returns
    -------
    ndarray, shape (N, 2)
        The same points in frame ``a``, metres. ``N = 0`` gives an empty ``(0, 2)`` array.
    """
    p = np.asarray(a_T_b, dtype=np.float64)
    pts = np.asarray(points_b, dtype=np.float64).reshape(-1, 2)
    c, s = math.cos(float(p[2])), math.sin(float(p[2]))
    out = np.empty_like(pts)
    out[:, 0] = p[0] + c * pts[:, 0] - s * pts[:, 1]
    out[:, 1] = p[1] + s * pts[:, 0] + c * pts[:, 1]
    return out


def transform_points_by(a_T_b: ArrayLike, points_b: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Express points given in frame ``b`` in frame ``a``, for many poses of ``b`` at once
    (the hypotheses of a global search).

    Parameters
    ----------
    a_T_b : array_like, shape (H, 3)
        Poses of ``b`` in ``a`` (metres, radians).
    points_b : array_like, shape (N, 2)
        Points in frame ``b``, metres.

    Returns
    -------
    x, y : ndarray, shape (H, N)
        Coordinates in frame ``a`` of every point under every pose, metres: row ``h`` is
        :func:`transform_points` of ``a_T_b[h]``.
    """
    p = np.asarray(a_T_b, dtype=np.float64).reshape(-1, 3)
    q = np.asarray(points_b, dtype=np.float64).reshape(-1, 2)
    c = np.cos(p[:, 2])[:, None]
    s = np.sin(p[:, 2])[:, None]
    x = p[:, 0, None] + c * q[None, :, 0] - s * q[None, :, 1]
    y = p[:, 1, None] + s * q[None, :, 0] + c * q[None, :, 1]
    return x, y


def interpolate_pose(a: ArrayLike, b: ArrayLike, fraction: float) -> FloatArray:
    """Pose a fraction of the way from ``a`` to ``b`` (linear in position and heading).

    Used to find the cumulative odometry pose at a time between two odometry records.

    Parameters
    ----------
    a, b : array_like, shape (3,)
        Two poses in the same frame (metres, radians).
    fraction : float
        0 gives ``a``, 1 gives ``b``; values outside [0, 1] extrapolate.

    Returns
    -------
    ndarray, shape (3,)
        The interpolated pose; the heading turns the short way round, wrapped to
        ``(-pi, pi]``.
    """
    p = np.asarray(a, dtype=np.float64)
    q = np.asarray(b, dtype=np.float64)
    dth = wrap_angle(float(q[2]) - float(p[2]))
    return np.array(
        [
            p[0] + fraction * (q[0] - p[0]),
            p[1] + fraction * (q[1] - p[1]),
            wrap_angle(float(p[2]) + fraction * dth),
        ],
        dtype=np.float64,
    )


def point_segment_distance(p: ArrayLike, a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Distances from points to segments, every pair.

    Parameters
    ----------
    p : array_like, shape (N, 2)
        Points, metres.
    a, b : array_like, shape (W, 2)
        Segment end points, metres (a segment of zero length is its point).

    Returns
    -------
    ndarray, shape (N, W)
        Metres: ``d[n, w]`` from point ``n`` to the nearest point of segment ``w``.
    """
    q = np.asarray(p, dtype=np.float64).reshape(-1, 2)
    a0 = np.asarray(a, dtype=np.float64).reshape(-1, 2)
    a1 = np.asarray(b, dtype=np.float64).reshape(-1, 2)
    ex = (a1[:, 0] - a0[:, 0])[None, :]
    ey = (a1[:, 1] - a0[:, 1])[None, :]
    px = q[:, 0][:, None] - a0[:, 0][None, :]
    py = q[:, 1][:, None] - a0[:, 1][None, :]
    ll = ex * ex + ey * ey
    t = np.clip((px * ex + py * ey) / np.where(ll > 0.0, ll, 1.0), 0.0, 1.0)
    dx = px - t * ex
    dy = py - t * ey
    # sqrt of the sum, not np.hypot: map coordinates cannot overflow, and this is the
    # Hough scoring's inner loop
    return np.asarray(np.sqrt(dx * dx + dy * dy), dtype=np.float64)
