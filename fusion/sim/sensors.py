"""Sensor models of the simulator: camera ground points, laser, compass, odometry, landmarks.

Each model is built once from its scenario section, the map and its own random
generator, and is then called with the true state of the world (the robot's pose in the
``field`` frame, the other robots' centres and radii). Models return their measurement
together with what the test suite needs to check them against their specification (the
true points, which ones are outliers, the frame's pitch error...). The equations are in
docs/simulator.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Generic, TypeVar

import numpy as np
from numpy.typing import NDArray

from fusion.geometry import compose, wrap_angle, wrap_angle_array
from fusion.sim.raycast import (
    cast_rays,
    discs_block,
    sight_blocked_by_discs,
    sight_blocked_by_walls,
    walls_block,
)
from fusion.sim.scenario import CameraSpec, CompassSpec, LandmarkSpec, LaserSpec, OdometrySpec
from fusion.types import FieldMap, FloatArray, LandmarkObservation

__all__ = [
    "SOURCE_LINE",
    "SOURCE_OUTLIER",
    "SOURCE_ROBOT",
    "SOURCE_WALL",
    "Camera",
    "CameraFrame",
    "Compass",
    "CompassReading",
    "LandmarkDetector",
    "Laser",
    "LaserScan",
    "Odometer",
    "ground_range",
]

SOURCE_LINE = 0
SOURCE_WALL = 1
SOURCE_ROBOT = 2
SOURCE_OUTLIER = 3

_EMPTY2 = np.zeros((0, 2), dtype=np.float64)
_DECIMALS = 4

SpecT = TypeVar("SpecT", CameraSpec, LaserSpec, LandmarkSpec)


class _MapSensor(Generic[SpecT]):
    """A sensor that looks at the map (its walls hide what lies behind them).

    Parameters
    ----------
    spec : CameraSpec, LaserSpec or LandmarkSpec
        The sensor's section of the scenario.
    field_map : FieldMap
    rng : numpy.random.Generator
        This sensor's own stream.
    """

    def __init__(self, spec: SpecT, field_map: FieldMap, rng: np.random.Generator) -> None:
        self.spec: SpecT = spec
        self.rng = rng
        wall = field_map.seg_is_wall
        self.wall_a = field_map.seg_start[wall]
        self.wall_b = field_map.seg_end[wall]
        self._prepare(field_map)

    def _prepare(self, field_map: FieldMap) -> None:
        """What the sensor computes once from the map, besides its walls."""
"""Range points are written to 0.1 mm (far below any sensor noise): smaller logs."""


def _to_base(pose: FloatArray, pts: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Field-frame points (N, 2) into the base frame of ``pose`` (field): (x, y) arrays."""
    c, s = math.cos(float(pose[2])), math.sin(float(pose[2]))
    rx = pts[:, 0] - pose[0]
    ry = pts[:, 1] - pose[1]
    return c * rx + s * ry, -s * rx + c * ry


def ground_range(true_range: FloatArray, height: float, angle_error: FloatArray) -> FloatArray:
    """Range a camera computes for ground points when its depression angle is off.

    A ground point at horizontal distance ``r`` from a camera ``h`` metres high is seen at
    the depression angle ``phi = atan2(h, r)``. When the camera's actual pitch exceeds the
    calibrated one by ``delta`` (and the pixel is off by ``eps``), the ray is back-projected
    at ``phi - delta + eps`` and the computed range is ``h / tan(phi - delta + eps)``. To
    first order the error is ``-(h**2 + r**2) / h * (delta - eps)``: it grows with the
    square of the distance, and ``delta`` is shared by every point of a frame.

    Parameters
    ----------
    true_range : ndarray, shape (N,)
        Horizontal distances from the camera, metres.
    height : float
        Camera height above the ground, metres.
    angle_error : ndarray, shape (N,) or scalar
        ``eps - delta``, radians, added to the depression angle.

    Returns
    -------
    ndarray, shape (N,)
        Computed ranges, metres; ``inf`` where the ray no longer meets the ground.
    """
    phi = np.arctan2(height, true_range) + angle_error
    out = np.full(np.shape(phi), np.inf)
    ok = phi > 1e-9
    out[ok] = height / np.tan(phi[ok])
    return out


# --------------------------------------------------------------------------- camera


@dataclass(frozen=True, slots=True, eq=False)
class CameraFrame:
    """One camera frame.

    Attributes
    ----------
    points : ndarray, shape (N, 2)
        Measured ground points, base frame, metres, sorted by bearing (image columns).
    true_points : ndarray, shape (N, 2)
        Where each point really is, base frame, metres; NaN for outliers.
    source : ndarray of int8, shape (N,)
        ``SOURCE_LINE``, ``SOURCE_WALL``, ``SOURCE_ROBOT`` or ``SOURCE_OUTLIER``.
    pitch_error : float
        The frame's pitch error ``delta`` (radians, bias included).
    """

    points: FloatArray
    true_points: FloatArray
    source: NDArray[np.int8]
    pitch_error: float


class Camera(_MapSensor[CameraSpec]):
    """The camera-like range sensor.

    Ground points are sampled every ``spacing_m`` along the map's lines and wall bases
    (with a random phase per segment and frame) and around the other robots' outlines,
    kept when within the field of view and range and not occluded (by walls and other
    robots), projected through the camera's height with a per-frame pitch error and
    per-point pixel noise, thinned by ``dropout``, and mixed with outliers.
    """

    def _prepare(self, field_map: FieldMap) -> None:
        spec = self.spec
        wall = field_map.seg_is_wall
        use = np.zeros(len(field_map.segments), dtype=bool)
        if spec.lines:
            use |= ~wall
        if spec.walls:
            use |= wall
        self.seg_a = field_map.seg_start[use]
        self.seg_d = field_map.seg_end[use] - field_map.seg_start[use]
        self.seg_b = field_map.seg_end[use]
        self.seg_src = np.where(wall[use], SOURCE_WALL, SOURCE_LINE).astype(np.int8)
        lengths = np.hypot(self.seg_d[:, 0], self.seg_d[:, 1])
        counts = np.maximum(1, np.ceil(lengths / spec.spacing_m).astype(np.int64))
        self.s_seg = np.repeat(np.arange(len(counts)), counts)
        starts = np.cumsum(counts) - counts
        self.s_k = (np.arange(int(counts.sum())) - np.repeat(starts, counts)).astype(np.float64)
        self.s_inv_n = 1.0 / np.repeat(counts, counts).astype(np.float64)
        za = self.seg_a[:, 0] + 1j * self.seg_a[:, 1]
        zd = self.seg_d[:, 0] + 1j * self.seg_d[:, 1]
        self.s_a = za[self.s_seg]
        self.s_d = zd[self.s_seg]
        self.s_src = self.seg_src[self.s_seg]
        self.wall_e = self.wall_b - self.wall_a
        self.half_fov = math.radians(spec.fov_deg) / 2.0
        self.pix = math.radians(spec.pixel_sigma_deg)
        self.jitter = math.radians(spec.pitch_jitter_deg)
        self.bias = math.radians(spec.pitch_bias_deg)
        self._outline_for: tuple[float, ...] | None = None

    def _outline_template(self, radii: FloatArray) -> None:
        counts = np.maximum(8, np.ceil(2.0 * np.pi * radii / self.spec.spacing_m)).astype(int)
        self.o_idx = np.repeat(np.arange(len(counts)), counts)
        starts = np.cumsum(counts) - counts
        k = np.arange(int(counts.sum())) - np.repeat(starts, counts)
        self.o_k = k.astype(np.float64)
        self.o_scale = 2.0 * np.pi / counts[self.o_idx]
        self.o_src = np.full(len(k), SOURCE_ROBOT, dtype=np.int8)
        self._outline_for = tuple(radii.tolist())

    def observe(self, pose: FloatArray, centres: FloatArray, radii: FloatArray) -> CameraFrame:
        """Take one frame.

        Parameters
        ----------
        pose : ndarray, shape (3,)
            The robot's true pose, field frame (metres, radians); the camera stands over
            its centre.
        centres : ndarray, shape (K, 2)
            Other robots' centres, field frame, metres.
        radii : ndarray, shape (K,)
            Their radii, metres.

        Returns
        -------
        CameraFrame
        """
        sp = self.spec
        rng = self.rng
        ex, ey = float(pose[0]), float(pose[1])
        eye = complex(ex, ey)
        reach = sp.max_range_m * 1.2 + 0.05
        # ground points along the segments, a random phase per segment and frame
        phase = rng.random(len(self.seg_a))
        t = (self.s_k + phase[self.s_seg]) * self.s_inv_n
        z = self.s_a + t * self.s_d
        src = self.s_src
        fx = ex - centres[:, 0]
        fy = ey - centres[:, 1]
        apart = fx * fx + fy * fy > radii * radii
        if sp.robots and apart.any():
            if self._outline_for != tuple(radii.tolist()):
                self._outline_template(radii)
            ophase = rng.random(len(radii))
            ang = (self.o_k + ophase[self.o_idx]) * self.o_scale
            zc = centres[:, 0] + 1j * centres[:, 1]
            zo = zc[self.o_idx] + radii[self.o_idx] * np.exp(1j * ang)
            m = apart[self.o_idx]
            z = np.concatenate([z, zo[m]])
            src = np.concatenate([src, self.o_src[m]])
        d = z - eye
        rel = d * complex(math.cos(pose[2]), -math.sin(pose[2]))
        r = np.abs(rel)
        b = np.angle(rel)
        keep = (r >= sp.min_range_m * 0.8) & (r <= reach) & (np.abs(b) <= self.half_fov + 0.05)
        d, src, rel, r, b = d[keep], src[keep], rel[keep], r[keep], b[keep]
        dx, dy = d.real, d.imag
        hidden = walls_block(
            dx, dy, self.wall_a[:, 0] - ex, self.wall_a[:, 1] - ey,
            self.wall_e[:, 0], self.wall_e[:, 1], 1e-3,
        )
        hidden |= discs_block(dx, dy, fx, fy, radii, 1e-3)
        vis = ~hidden
        if sp.dropout > 0.0:
            vis &= rng.random(len(vis)) >= sp.dropout
        src, rel, r, b = src[vis], rel[vis], r[vis], b[vis]
        n = len(r)
        delta = float(rng.normal(0.0, self.jitter)) + self.bias if self.jitter > 0 else self.bias
        eps = rng.normal(0.0, self.pix, n) if self.pix > 0 else np.zeros(n)
        eta = rng.normal(0.0, self.pix, n) if self.pix > 0 else np.zeros(n)
        rm = ground_range(r, sp.height_m, eps - delta)
        bm = b + eta
        ok = (rm >= sp.min_range_m) & (rm <= sp.max_range_m) & (np.abs(bm) <= self.half_fov)
        rm, bm, rel, src = rm[ok], bm[ok], rel[ok], src[ok]
        true_pts = np.column_stack([rel.real, rel.imag])
        f = sp.outlier_fraction
        k = int(rng.poisson(len(rm) * f / (1.0 - f))) if f > 0.0 else 0
        if k:
            ro = np.sqrt(rng.uniform(sp.min_range_m**2, sp.max_range_m**2, k))
            bo = rng.uniform(-self.half_fov, self.half_fov, k)
            rm = np.concatenate([rm, ro])
            bm = np.concatenate([bm, bo])
            true_pts = np.vstack([true_pts, np.full((k, 2), np.nan)])
            src = np.concatenate([src, np.full(k, SOURCE_OUTLIER, dtype=np.int8)])
        order = np.argsort(bm, kind="stable")
        rm, bm, true_pts, src = rm[order], bm[order], true_pts[order], src[order]
        zm = rm * np.exp(1j * bm)
        points = np.round(np.column_stack([zm.real, zm.imag]), _DECIMALS)
        return CameraFrame(points, true_pts, src, delta)


# --------------------------------------------------------------------------- laser


@dataclass(frozen=True, slots=True, eq=False)
class LaserScan:
    """One laser scan.

    Attributes
    ----------
    points : ndarray, shape (N, 2)
        Returns, base frame, metres, in beam order (no-returns left out).
    true_ranges : ndarray, shape (N,)
        The exact ranges of those returns, metres.
    measured_ranges : ndarray, shape (N,)
        The noisy ranges, metres.
    beam_angles : ndarray, shape (N,)
        Beam directions, base frame, radians.
    """

    points: FloatArray
    true_ranges: FloatArray
    measured_ranges: FloatArray
    beam_angles: FloatArray


class Laser(_MapSensor[LaserSpec]):
    """A scanning laser at the robot's centre, ray cast against walls and other robots.

    Beam ``k`` of ``B`` points at ``-fov/2 + (k + 0.5) * fov / B`` in the base frame (for
    360 deg: every degree, starting half a step past the rear). A beam returns
    ``r + N(0, range_sigma_m)`` when the first surface it meets lies within
    ``[min_range_m, max_range_m]``; otherwise nothing.
    """

    def _prepare(self, field_map: FieldMap) -> None:
        fov = math.radians(self.spec.fov_deg)
        self.angles = -fov / 2.0 + (np.arange(self.spec.beams) + 0.5) * fov / self.spec.beams

    def observe(self, pose: FloatArray, centres: FloatArray, radii: FloatArray) -> LaserScan:
        """Take one scan from the true ``pose`` (shape (3,), field frame, metres/radians),
        with other robots at ``centres`` (K, 2) of ``radii`` (K,), field frame, metres."""
        sp = self.spec
        if not sp.see_robots:
            centres, radii = _EMPTY2, np.zeros(0)
        true = cast_rays(
            pose[:2], self.angles + float(pose[2]), self.wall_a, self.wall_b, centres, radii
        )
        noise = self.rng.normal(0.0, sp.range_sigma_m, len(true)) if sp.range_sigma_m else 0.0
        meas = true + noise
        ok = np.isfinite(true) & (true <= sp.max_range_m) & (meas >= sp.min_range_m)
        if sp.dropout > 0.0:
            ok &= self.rng.random(len(ok)) >= sp.dropout
        ang = self.angles[ok]
        m = meas[ok]
        pts = np.round(np.column_stack([m * np.cos(ang), m * np.sin(ang)]), _DECIMALS)
        return LaserScan(pts.astype(np.float64), true[ok], np.asarray(m, np.float64), ang)


# --------------------------------------------------------------------------- compass


@dataclass(frozen=True, slots=True)
class CompassReading:
    """One compass reading: measured heading (field frame, radians), the interference bias
    included in it (radians) and the field strength (1.0 undisturbed)."""

    heading: float
    bias: float
    field_strength: float


class Compass:
    """An electronic compass disturbed by nearby robots.

    ``heading = theta + bias_deg + sum_j s_j * max_bias * ramp(d_j) + N(0, sigma)`` with
    ``ramp(d) = clip((R - d) / (R - d0), 0, 1)``, ``d_j`` the centre distance to robot ``j``,
    ``R`` the interference radius, ``d0`` the contact distance (the two radii) and ``s_j``
    a fixed signed strength per robot, drawn once in ``[-1, -0.5] U [0.5, 1]``. The field
    strength reads ``1 + 0.5 * sum_j ramp(d_j)``.

    Parameters
    ----------
    spec : CompassSpec
    robot_radius : float
        The simulated robot's radius, metres.
    other_radii : ndarray, shape (K,)
        The other robots' radii, metres.
    rng : numpy.random.Generator
        This sensor's own stream.
    """

    def __init__(
        self, spec: CompassSpec, robot_radius: float, other_radii: FloatArray,
        rng: np.random.Generator,
    ) -> None:
        self.spec = spec
        self.rng = rng
        k = len(other_radii)
        self.strength = rng.uniform(0.5, 1.0, k) * rng.choice([-1.0, 1.0], k)
        self.contact = robot_radius + other_radii
        self.sigma = math.radians(spec.sigma_deg)
        self.offset = math.radians(spec.bias_deg)

    def ramp(self, distances: FloatArray) -> FloatArray:
        """Interference weight in [0, 1] for robots at ``distances`` (K,) metres."""
        inter = self.spec.interference
        if inter is None or len(distances) == 0:
            return np.zeros(len(distances))
        span = np.maximum(inter.radius_m - self.contact, 1e-6)
        return np.asarray(np.clip((inter.radius_m - distances) / span, 0.0, 1.0))

    def observe(self, pose: FloatArray, centres: FloatArray) -> CompassReading:
        """Read the compass at the true ``pose`` (3,) (field frame) with other robots at
        ``centres`` (K, 2) (field frame, metres)."""
        d = np.hypot(centres[:, 0] - pose[0], centres[:, 1] - pose[1])
        w = self.ramp(d)
        inter = self.spec.interference
        max_bias = math.radians(inter.max_bias_deg) if inter is not None else 0.0
        bias = float(np.sum(self.strength * w)) * max_bias
        noise = float(self.rng.normal(0.0, self.sigma)) if self.sigma > 0 else 0.0
        heading = wrap_angle(float(pose[2]) + self.offset + bias + noise)
        return CompassReading(heading, bias, 1.0 + 0.5 * float(np.sum(w)))


# --------------------------------------------------------------------------- odometry


class Odometer:
    """Wheel odometry: each true base-frame increment ``(dx, dy, dtheta)`` is measured as

    - ``dx' = (1 + scale_trans) * dx + N(0, trans_sigma**2 * d)``
    - ``dy' = (1 + scale_trans) * dy + N(0, lateral_sigma**2 * d)``
    - ``dtheta' = (1 + scale_rot) * dtheta + drift_rad_per_m * dx
      + N(0, rot_sigma**2 * |dtheta| + rot_sigma_per_m**2 * d)``

    with ``d = hypot(dx, dy)``: the random error's variance grows with the motion (so it
    does not depend on the cycle rate), the systematic part is a scale and a drift per
    metre. The measured increments are composed into the cumulative odom-frame pose,
    which starts at ``origin``. External displacements (crashes, kidnaps) are never seen.

    Parameters
    ----------
    spec : OdometrySpec
    rng : numpy.random.Generator
        This sensor's own stream.
    """

    def __init__(self, spec: OdometrySpec, rng: np.random.Generator) -> None:
        self.spec = spec
        self.rng = rng
        o = spec.origin
        self.pose = np.array([o.x, o.y, wrap_angle(math.radians(o.heading_deg))])

    def measure(self, u: FloatArray) -> FloatArray:
        """The measured increment (3,) for the true increment ``u`` (3,), base frame of the
        previous cycle (metres, radians)."""
        sp = self.spec
        dx, dy, dth = float(u[0]), float(u[1]), float(u[2])
        d = math.hypot(dx, dy)
        n = self.rng.standard_normal(3)
        mx = (1.0 + sp.scale_trans) * dx + sp.trans_sigma * math.sqrt(d) * n[0]
        my = (1.0 + sp.scale_trans) * dy + sp.lateral_sigma * math.sqrt(d) * n[1]
        var_r = sp.rot_sigma**2 * abs(dth) + sp.rot_sigma_per_m**2 * d
        mth = (1.0 + sp.scale_rot) * dth + sp.drift_rad_per_m * dx + math.sqrt(var_r) * n[2]
        return np.array([mx, my, mth])

    def advance(self, u: FloatArray) -> FloatArray:
        """Measure the true increment ``u`` (3,) and return the new cumulative odom pose
        (3,), odom frame (metres, radians)."""
        self.pose = compose(self.pose, self.measure(u))
        return self.pose


# --------------------------------------------------------------------------- landmarks


class LandmarkDetector(_MapSensor[LandmarkSpec]):
    """Landmark detection by a camera at the robot's centre.

    A map landmark of a configured kind is seen when it lies within the field of view and
    ``[min_range_m, max_range_m]``, no wall or other robot stands in between, and a draw
    passes ``detection_prob``. It is reported with ``bearing + N(0, bearing_sigma)`` and,
    when ``range``, ``r + N(0, range_sigma_m + range_sigma_frac * r)``; with its ``id``,
    ``color`` and ``shape`` when so configured.
    """

    def _prepare(self, field_map: FieldMap) -> None:
        spec = self.spec
        use = [i for i, lm in enumerate(field_map.landmarks) if lm.kind in spec.kinds]
        self.landmarks = tuple(field_map.landmarks[i] for i in use)
        self.pos = field_map.lm_position[use] if use else _EMPTY2
        self.half_fov = math.radians(spec.fov_deg) / 2.0
        self.sigma_b = math.radians(spec.bearing_sigma_deg)

    def visible(
        self, pose: FloatArray, centres: FloatArray, radii: FloatArray
    ) -> NDArray[np.bool_]:
        """Which landmarks (in ``self.landmarks`` order) can be seen from the true ``pose``
        (3,), field frame, before the detection draw."""
        sp = self.spec
        bx, by = _to_base(pose, self.pos)
        r = np.hypot(bx, by)
        b = np.arctan2(by, bx)
        ok = (r >= sp.min_range_m) & (r <= sp.max_range_m) & (np.abs(b) <= self.half_fov)
        eye = pose[:2]
        ok &= ~sight_blocked_by_walls(eye, self.pos, self.wall_a, self.wall_b, tol_m=0.02)
        ok &= ~sight_blocked_by_discs(eye, self.pos, centres, radii, tol_m=0.02)
        return np.asarray(ok, dtype=bool)

    def observe(
        self, pose: FloatArray, centres: FloatArray, radii: FloatArray
    ) -> tuple[LandmarkObservation, ...]:
        """Detect landmarks from the true ``pose`` (3,), field frame (metres, radians);
        observations are in the base frame."""
        sp = self.spec
        if len(self.landmarks) == 0:
            return ()
        vis = self.visible(pose, centres, radii)
        draw = self.rng.random(len(vis))
        nb = self.rng.normal(0.0, 1.0, len(vis))
        nr = self.rng.normal(0.0, 1.0, len(vis))
        vis &= draw < sp.detection_prob
        bx, by = _to_base(pose, self.pos)
        r = np.hypot(bx, by)
        bearing = wrap_angle_array(np.arctan2(by, bx) + self.sigma_b * nb)
        rng_m = np.maximum(0.01, r + (sp.range_sigma_m + sp.range_sigma_frac * r) * nr)
        out = []
        for i in np.flatnonzero(vis):
            lm = self.landmarks[i]
            out.append(
                LandmarkObservation(
                    kind=lm.kind,
                    bearing=float(bearing[i]),
                    range=float(rng_m[i]) if sp.range else None,
                    id=lm.id if sp.ids else None,
                    color=lm.color if sp.colors else None,
                    shape=lm.shape if sp.shapes else None,
                )
            )
        return tuple(out)
