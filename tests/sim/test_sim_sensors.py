"""Sensor models of the simulator against their specification."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fusion.sim.raycast import cast_rays, sight_blocked_by_discs, sight_blocked_by_walls
from fusion.sim.scenario import (
    CameraSpec,
    CompassSpec,
    InterferenceSpec,
    LandmarkSpec,
    LaserSpec,
    OdometrySpec,
)
from fusion.sim.sensors import (
    SOURCE_LINE,
    SOURCE_OUTLIER,
    SOURCE_ROBOT,
    SOURCE_WALL,
    Camera,
    Compass,
    LandmarkDetector,
    Laser,
    Odometer,
    ground_range,
)
from fusion.types import FieldMap, Landmark, Segment

NONE2 = np.zeros((0, 2))
NONE1 = np.zeros(0)


def box(half: float = 3.0, lines: tuple[Segment, ...] = (), extra: tuple[Segment, ...] = (),
        landmarks: tuple[Landmark, ...] = ()) -> FieldMap:
    h = half
    walls = (
        Segment("s", "wall", (-h, -h), (h, -h)),
        Segment("e", "wall", (h, -h), (h, h)),
        Segment("n", "wall", (h, h), (-h, h)),
        Segment("w", "wall", (-h, h), (-h, -h)),
    )
    return FieldMap("box", walls + lines + extra, landmarks)


def rng(seed: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed)


def field_map_with_grid() -> FieldMap:
    lines = tuple(
        Segment(f"v{i}", "line", (float(x), -3.0), (float(x), 3.0))
        for i, x in enumerate((-2, -1, 0, 1, 2))
    ) + tuple(
        Segment(f"h{i}", "line", (-3.0, float(y)), (3.0, float(y)))
        for i, y in enumerate((-2, -1, 0, 1, 2))
    )
    return box(3.0, lines)


# --------------------------------------------------------------------------- geometry


def test_sight_lines_and_rays() -> None:
    a = np.array([[1.0, -1.0]])
    b = np.array([[1.0, 1.0]])
    eye = np.array([0.0, 0.0])
    pts = np.array([[2.0, 0.0], [0.5, 0.0], [1.0, 0.0], [2.0, 3.0]])
    assert sight_blocked_by_walls(eye, pts, a, b).tolist() == [True, False, False, False]
    disc = sight_blocked_by_discs(eye, pts, np.array([[1.5, 0.0]]), np.array([0.2]))
    assert disc.tolist() == [True, False, False, False]
    # the eye inside a disc is not occluded by it
    inside = sight_blocked_by_discs(eye, pts, np.array([[0.0, 0.0]]), np.array([0.3]))
    assert not inside.any()
    r = cast_rays(eye, np.array([0.0, math.pi, math.pi / 2]), a, b,
                  np.array([[-2.0, 0.0]]), np.array([0.5]))
    assert r[0] == pytest.approx(1.0)
    assert r[1] == pytest.approx(1.5)
    assert math.isinf(r[2])


@settings(max_examples=40, deadline=None)
@given(
    x=st.floats(-2.5, 2.5), y=st.floats(-2.5, 2.5), th=st.floats(-math.pi, math.pi),
)
def test_ray_cast_in_a_box_is_exact(x: float, y: float, th: float) -> None:
    m = box(3.0)
    laser = Laser(LaserSpec(beams=72, range_sigma_m=0.0, max_range_m=20.0), m, rng())
    scan = laser.observe(np.array([x, y, th]), NONE2, NONE1)
    assert len(scan.points) == 72
    # every return lies on the box, back in the field frame
    c, s = math.cos(th), math.sin(th)
    fx = x + c * scan.points[:, 0] - s * scan.points[:, 1]
    fy = y + s * scan.points[:, 0] + c * scan.points[:, 1]
    on_wall = np.maximum(np.abs(fx), np.abs(fy))
    np.testing.assert_allclose(on_wall, 3.0, atol=2e-4)


# --------------------------------------------------------------------------- camera


def frames(cam: Camera, poses: np.ndarray, centres: np.ndarray = NONE2,
           radii: np.ndarray = NONE1) -> list[Any]:
    return [cam.observe(p, centres, radii) for p in poses]


def random_poses(n: int, half: float = 2.5, seed: int = 1) -> np.ndarray:
    g = rng(seed)
    return np.column_stack(
        [g.uniform(-half, half, n), g.uniform(-half, half, n), g.uniform(-math.pi, math.pi, n)]
    )


def test_camera_field_of_view_and_range() -> None:
    spec = CameraSpec(fov_deg=90.0, min_range_m=0.3, max_range_m=4.0, outlier_fraction=0.2)
    cam = Camera(spec, field_map_with_grid(), rng())
    total = 0
    for f in frames(cam, random_poses(150)):
        r = np.hypot(f.points[:, 0], f.points[:, 1])
        b = np.arctan2(f.points[:, 1], f.points[:, 0])
        assert np.all(np.abs(b) <= math.radians(45.0) + 1e-3)
        assert np.all(r >= 0.3 - 1e-3)
        assert np.all(r <= 4.0 + 1e-3)
        # sorted by bearing (image columns)
        assert np.all(np.diff(b) >= -1e-3)
        total += len(f.points)
    assert total > 150 * 30


def test_camera_points_lie_on_the_map() -> None:
    spec = CameraSpec(pitch_jitter_deg=0.0, pixel_sigma_deg=0.0)
    m = field_map_with_grid()
    cam = Camera(spec, m, rng())
    for pose, f in zip(random_poses(40), frames(cam, random_poses(40)), strict=True):
        assert not np.any(f.source == SOURCE_OUTLIER)
        np.testing.assert_allclose(f.points, f.true_points, atol=1e-4)
        c, s = math.cos(pose[2]), math.sin(pose[2])
        fx = pose[0] + c * f.points[:, 0] - s * f.points[:, 1]
        fy = pose[1] + s * f.points[:, 0] + c * f.points[:, 1]
        near_grid = np.minimum(np.abs(fx - np.round(fx)), np.abs(fy - np.round(fy)))
        on_wall = np.abs(np.maximum(np.abs(fx), np.abs(fy)) - 3.0)
        assert np.all(np.minimum(near_grid, on_wall) < 2e-4)


def test_camera_sees_nothing_behind_a_wall() -> None:
    wall = Segment("block", "wall", (1.0, -3.0), (1.0, 3.0))
    line = Segment("far", "line", (2.0, -3.0), (2.0, 3.0))
    m = box(3.0, (line,), (wall,))
    spec = CameraSpec(max_range_m=4.0, pitch_jitter_deg=0.0, pixel_sigma_deg=0.0)
    cam = Camera(spec, m, rng())
    f = cam.observe(np.array([0.0, 0.0, 0.0]), NONE2, NONE1)
    assert len(f.points) > 10
    assert np.all(f.true_points[:, 0] <= 1.0 + 1e-6)
    assert np.all(f.source == SOURCE_WALL)
    # without the blocking wall the line is seen
    cam2 = Camera(spec, box(3.0, (line,)), rng())
    f2 = cam2.observe(np.array([0.0, 0.0, 0.0]), NONE2, NONE1)
    assert np.sum(f2.source == SOURCE_LINE) > 10


def test_camera_robots_occlude_and_show_their_near_outline() -> None:
    line = Segment("far", "line", (2.5, -0.15), (2.5, 0.15))
    m = box(3.0, (line,))
    spec = CameraSpec(pitch_jitter_deg=0.0, pixel_sigma_deg=0.0, spacing_m=0.02)
    cam = Camera(spec, m, rng())
    centre = np.array([[1.5, 0.0]])
    radius = np.array([0.25])
    f = cam.observe(np.array([0.0, 0.0, 0.0]), centre, radius)
    assert not np.any(f.source == SOURCE_LINE)
    robot = f.true_points[f.source == SOURCE_ROBOT]
    assert len(robot) >= 5
    np.testing.assert_allclose(np.hypot(robot[:, 0] - 1.5, robot[:, 1]), 0.25, atol=1e-9)
    # only the half facing the camera: closer than the tangent points
    tangent = math.sqrt(1.5**2 - 0.25**2)
    assert np.all(np.hypot(robot[:, 0], robot[:, 1]) <= tangent + 1e-9)
    # nothing of the wall directly behind it, within the robot's shadow
    wall = f.true_points[f.source == SOURCE_WALL]
    shadow = math.asin(0.25 / 1.5)
    assert np.all(np.abs(np.arctan2(wall[:, 1], wall[:, 0])) > shadow - 1e-6)
    # robots: false shows no outline but still occludes
    cam3 = Camera(CameraSpec(robots=False, pitch_jitter_deg=0.0, pixel_sigma_deg=0.0), m, rng())
    f3 = cam3.observe(np.array([0.0, 0.0, 0.0]), centre, radius)
    assert not np.any(f3.source == SOURCE_ROBOT)
    assert not np.any(f3.source == SOURCE_LINE)


def test_ground_range_matches_the_projection() -> None:
    r = np.array([1.0, 2.0, 4.0])
    np.testing.assert_allclose(ground_range(r, 0.8, np.zeros(3)), r)
    delta = math.radians(0.3)
    got = ground_range(r, 0.8, np.full(3, -delta))
    np.testing.assert_allclose(got, 0.8 / np.tan(np.arctan2(0.8, r) - delta))
    # first order: -(h^2 + r^2) / h * delta, i.e. 6.2 cm at 3 m for a camera 0.8 m high
    lin = -(0.8**2 + r**2) / 0.8 * delta
    np.testing.assert_allclose(got - r, -lin, rtol=0.15)
    assert math.isinf(float(ground_range(np.array([4.0]), 0.8, np.array([-0.5]))[0]))


def test_pitch_jitter_is_shared_by_a_frame_and_grows_with_distance() -> None:
    h = 0.8
    spec = CameraSpec(height_m=h, pitch_jitter_deg=0.3, pixel_sigma_deg=0.0, max_range_m=4.0)
    cam = Camera(spec, field_map_with_grid(), rng(7))
    deltas = []
    near_err, far_err = [], []
    for f in frames(cam, random_poses(300, seed=3)):
        if len(f.points) < 5:
            continue
        r_true = np.hypot(f.true_points[:, 0], f.true_points[:, 1])
        r_meas = np.hypot(f.points[:, 0], f.points[:, 1])
        # exactly the projection with the frame's pitch error
        np.testing.assert_allclose(r_meas, ground_range(r_true, h, -f.pitch_error), atol=2e-4)
        err = r_meas - r_true
        # one sign for the whole frame: the error is correlated, not independent
        big = np.abs(err) > 1e-3
        assert np.all(np.sign(err[big]) == np.sign(f.pitch_error))
        deltas.append(f.pitch_error)
        near_err.extend(err[r_true < 1.5])
        far_err.extend(err[r_true > 3.0])
    d = np.array(deltas)
    assert len(d) > 200
    assert np.std(d) == pytest.approx(math.radians(0.3), rel=0.12)
    assert abs(np.mean(d)) < 3 * math.radians(0.3) / math.sqrt(len(d))
    # at 3-4 m the pitch jitter gives several cm; at under 1.5 m about a centimetre
    assert 0.05 < np.std(far_err) < 0.14
    assert np.std(near_err) < 0.02


def test_pixel_noise_gives_range_dependent_independent_errors() -> None:
    h, sig = 0.8, 0.1
    spec = CameraSpec(height_m=h, pitch_jitter_deg=0.0, pixel_sigma_deg=sig, max_range_m=4.0)
    cam = Camera(spec, field_map_with_grid(), rng(11))
    rows = []
    for f in frames(cam, random_poses(200, seed=5)):
        r_true = np.hypot(f.true_points[:, 0], f.true_points[:, 1])
        r_meas = np.hypot(f.points[:, 0], f.points[:, 1])
        b_true = np.arctan2(f.true_points[:, 1], f.true_points[:, 0])
        b_meas = np.arctan2(f.points[:, 1], f.points[:, 0])
        rows.append(np.column_stack([r_true, r_meas - r_true, b_meas - b_true]))
    a = np.vstack(rows)
    s = math.radians(sig)
    np.testing.assert_allclose(np.std(a[:, 2]), s, rtol=0.05)
    for lo, hi in ((0.5, 1.5), (2.0, 3.0), (3.0, 3.8)):
        sel = (a[:, 0] > lo) & (a[:, 0] < hi)
        mid = (lo + hi) / 2
        expected = (h**2 + mid**2) / h * s
        assert np.std(a[sel, 1]) == pytest.approx(expected, rel=0.2)


@pytest.mark.parametrize("fraction", [0.1, 0.25])
def test_camera_outlier_fraction(fraction: float) -> None:
    spec = CameraSpec(outlier_fraction=fraction)
    cam = Camera(spec, field_map_with_grid(), rng(2))
    src = np.concatenate([f.source for f in frames(cam, random_poses(200, seed=9))])
    assert np.mean(src == SOURCE_OUTLIER) == pytest.approx(fraction, abs=0.02)


def test_camera_dropout_thins_points() -> None:
    m = field_map_with_grid()
    poses = random_poses(60, seed=4)
    full = sum(len(f.points) for f in frames(Camera(CameraSpec(), m, rng(1)), poses))
    thin = sum(
        len(f.points) for f in frames(Camera(CameraSpec(dropout=0.5), m, rng(1)), poses)
    )
    assert thin / full == pytest.approx(0.5, abs=0.05)


# --------------------------------------------------------------------------- laser


def test_laser_noise_max_range_and_shadow() -> None:
    m = box(3.0)
    laser = Laser(LaserSpec(beams=360, range_sigma_m=0.01, max_range_m=8.0), m, rng(3))
    errs = []
    for _ in range(30):
        scan = laser.observe(np.array([0.5, -0.5, 0.3]), NONE2, NONE1)
        assert len(scan.points) == 360
        errs.append(scan.measured_ranges - scan.true_ranges)
    e = np.concatenate(errs)
    assert np.std(e) == pytest.approx(0.01, rel=0.05)
    assert abs(np.mean(e)) < 0.001
    short = Laser(LaserSpec(beams=360, range_sigma_m=0.0, max_range_m=3.5), m, rng())
    scan = short.observe(np.array([0.0, 0.0, 0.0]), NONE2, NONE1)
    assert np.all(scan.true_ranges <= 3.5)
    assert 0 < len(scan.points) < 360
    # another robot shadows the beams towards it
    shadowed = Laser(LaserSpec(beams=360, range_sigma_m=0.0), m, rng())
    s2 = shadowed.observe(np.array([0.0, 0.0, 0.0]), np.array([[1.0, 0.0]]), np.array([0.25]))
    front = np.abs(s2.beam_angles) < math.radians(10.0)
    assert np.all(s2.true_ranges[front] < 1.0)
    blind = Laser(LaserSpec(beams=360, range_sigma_m=0.0, see_robots=False), m, rng())
    s3 = blind.observe(np.array([0.0, 0.0, 0.0]), np.array([[1.0, 0.0]]), np.array([0.25]))
    assert np.all(s3.true_ranges > 2.9)


# --------------------------------------------------------------------------- compass


def test_compass_noise_and_bias() -> None:
    spec = CompassSpec(sigma_deg=2.0, bias_deg=5.0)
    comp = Compass(spec, 0.25, NONE1, rng(4))
    err = np.array(
        [comp.observe(np.array([0.0, 0.0, 1.0]), NONE2).heading - 1.0 for _ in range(4000)]
    )
    assert np.mean(err) == pytest.approx(math.radians(5.0), abs=math.radians(0.15))
    assert np.std(err) == pytest.approx(math.radians(2.0), rel=0.05)


def test_compass_interference_ramps_with_distance() -> None:
    spec = CompassSpec(sigma_deg=0.0, interference=InterferenceSpec(radius_m=1.5, max_bias_deg=40))
    comp = Compass(spec, 0.25, np.array([0.25]), rng(5))
    pose = np.array([0.0, 0.0, 0.0])
    biases = [
        comp.observe(pose, np.array([[d, 0.0]])).bias for d in (3.0, 1.5, 1.2, 0.9, 0.6, 0.5)
    ]
    mags = np.degrees(np.abs(biases))
    assert mags[0] == 0.0
    assert mags[1] == 0.0
    assert np.all(np.diff(mags[1:]) > 0)
    # at contact the full (per-robot) strength: between 20 and 40 degrees
    assert 20.0 <= mags[-1] <= 40.0
    # the bias is in the measured heading, and the field strength rises
    r = comp.observe(pose, np.array([[0.5, 0.0]]))
    assert r.heading == pytest.approx(r.bias)
    assert r.field_strength == pytest.approx(1.5)
    assert comp.observe(pose, np.array([[3.0, 0.0]])).field_strength == 1.0


# --------------------------------------------------------------------------- odometry


def test_odometry_systematic_error() -> None:
    spec = OdometrySpec(scale_trans=0.03, scale_rot=-0.02, drift_rad_per_m=0.01,
                        trans_sigma=0.0, lateral_sigma=0.0, rot_sigma=0.0, rot_sigma_per_m=0.0)
    odo = Odometer(spec, rng())
    for _ in range(100):  # 10 m straight ahead
        odo.advance(np.array([0.1, 0.0, 0.0]))
    pose = odo.pose
    # 10 m measured as 10.3 m along a slowly turning heading (0.1 rad in total)
    assert pose[2] == pytest.approx(0.1)
    assert math.hypot(pose[0], pose[1]) == pytest.approx(10.3 * math.sin(0.05) / 0.05, rel=1e-3)
    odo2 = Odometer(spec, rng())
    for _ in range(90):  # a full turn in place
        odo2.advance(np.array([0.0, 0.0, 2 * math.pi / 90]))
    assert odo2.pose[2] == pytest.approx(-0.02 * 2 * math.pi)
    assert odo2.pose[0] == 0.0
    assert odo2.pose[1] == 0.0


def test_odometry_random_error_grows_with_the_square_root_of_motion() -> None:
    spec = OdometrySpec(trans_sigma=0.01, lateral_sigma=0.004, rot_sigma=0.02, rot_sigma_per_m=0.0)
    g = rng(6)
    ends = []
    for _ in range(400):
        odo = Odometer(spec, g)
        for _ in range(20):  # 1 m in 5 cm steps
            odo.measure(np.array([0.05, 0.0, 0.0]))
        m = np.array([odo.measure(np.array([0.05, 0.0, 0.0])) for _ in range(20)])
        ends.append(m.sum(axis=0))
    e = np.array(ends)
    assert np.std(e[:, 0]) == pytest.approx(0.01, rel=0.12)
    assert np.std(e[:, 1]) == pytest.approx(0.004, rel=0.12)
    spins = np.array(
        [Odometer(spec, g).measure(np.array([0.0, 0.0, 1.0]))[2] for _ in range(2000)]
    )
    assert np.std(spins) == pytest.approx(0.02, rel=0.06)
    assert np.mean(spins) == pytest.approx(1.0, abs=0.003)


# --------------------------------------------------------------------------- landmarks


LMS = (
    Landmark("post_y", "goal_post", (2.0, 0.5), color="yellow"),
    Landmark("post_b", "goal_post", (-2.0, 0.5), color="blue"),
    Landmark("corner", "corner", (3.0, 3.0), shape="L"),
    Landmark("far", "corner", (2.9, -2.9), shape="T"),
)


def test_landmarks_field_of_view_range_and_occlusion() -> None:
    m = box(3.0, landmarks=LMS)
    spec = LandmarkSpec(fov_deg=90.0, max_range_m=3.5, detection_prob=1.0,
                        bearing_sigma_deg=0.0, range_sigma_m=0.0, range_sigma_frac=0.0)
    det = LandmarkDetector(spec, m, rng())
    obs = det.observe(np.array([0.0, 0.0, 0.0]), NONE2, NONE1)
    assert [o.kind for o in obs] == ["goal_post"]
    assert obs[0].bearing == pytest.approx(math.atan2(0.5, 2.0))
    assert obs[0].range == pytest.approx(math.hypot(2.0, 0.5))
    assert obs[0].color == "yellow"
    assert obs[0].id is None
    assert obs[0].shape is None
    # a corner where two walls meet is visible from inside
    spec2 = spec.model_copy(update={"max_range_m": 5.0, "ids": True, "shapes": True})
    det2 = LandmarkDetector(spec2, m, rng())
    obs2 = det2.observe(np.array([0.5, 0.5, math.pi / 4]), NONE2, NONE1)
    assert {o.id for o in obs2} == {"post_y", "corner"}
    assert {o.shape for o in obs2 if o.kind == "corner"} == {"L"}
    # a robot in the way hides the post
    assert det.observe(np.array([0.0, 0.0, 0.0]), np.array([[1.0, 0.25]]), np.array([0.2])) == ()
    # a wall in the way hides it too
    wall = Segment("screen", "wall", (1.0, -1.0), (1.0, 1.0))
    det3 = LandmarkDetector(spec, box(3.0, extra=(wall,), landmarks=LMS), rng())
    assert det3.observe(np.array([0.0, 0.0, 0.0]), NONE2, NONE1) == ()
    # without range, and only the configured kinds
    spec4 = spec.model_copy(update={"range": False, "kinds": ["corner"], "fov_deg": 360.0,
                                    "max_range_m": 10.0})
    obs4 = LandmarkDetector(spec4, m, rng()).observe(np.array([0.0, 0.0, 0.0]), NONE2, NONE1)
    assert {o.kind for o in obs4} == {"corner"}
    assert all(o.range is None for o in obs4)


def test_landmark_noise_and_detection_probability() -> None:
    m = box(3.0, landmarks=LMS[:1])
    spec = LandmarkSpec(detection_prob=0.7, bearing_sigma_deg=1.0, range_sigma_m=0.02,
                        range_sigma_frac=0.05)
    det = LandmarkDetector(spec, m, rng(8))
    seen = [det.observe(np.array([0.0, 0.0, 0.0]), NONE2, NONE1) for _ in range(3000)]
    hits = [o[0] for o in seen if o]
    assert len(hits) / 3000 == pytest.approx(0.7, abs=0.03)
    b = np.array([h.bearing for h in hits]) - math.atan2(0.5, 2.0)
    r = np.array([h.range for h in hits]) - math.hypot(2.0, 0.5)
    assert np.std(b) == pytest.approx(math.radians(1.0), rel=0.06)
    assert np.std(r) == pytest.approx(0.02 + 0.05 * math.hypot(2.0, 0.5), rel=0.06)
