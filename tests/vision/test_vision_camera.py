"""Tests of the vision camera model and camera file (fusion.vision.camera)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fusion.errors import InputError
from fusion.vision.camera import (
    DEFAULT_CAMERA_PATH,
    Camera,
    ColorClass,
    camera_to_yaml,
    default_camera,
    load_camera,
    rpy_from_matrix,
    rpy_matrix,
    save_camera,
)

GOOD = """\
image_size: [640, 480]
focal_length_mm: 3.6
pixel_size_mm: [0.0056, 0.0056]
distortion: {k1: 0.0, center_px: [320.0, 240.0]}
mount:
  xyz: [0.0, 0.0, 0.6]
  rpy: [0.0, 0.6, 0.0]
colors:
  green: {h: [35, 85], s: [60, 255], v: [40, 255]}
  white: {h: [0, 179], s: [0, 60], v: [170, 255]}
"""


def make_camera(
    k1: float = 0.025,
    center: tuple[float, float] = (322.0, 237.0),
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.6),
    rpy: tuple[float, float, float] = (0.0, 0.45, 0.0),
) -> Camera:
    return Camera(640, 480, 3.6, (0.0056, 0.0056), k1, center, xyz, rpy)


def write(tmp_path: Path, text: str, name: str = "cam.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def test_contract_example_loads(tmp_path: Path) -> None:
    cam = load_camera(write(tmp_path, GOOD))
    assert (cam.width, cam.height) == (640, 480)
    assert cam.focal_length_mm == 3.6
    assert cam.center_px == (320.0, 240.0)
    assert cam.mount_rpy == (0.0, 0.6, 0.0)
    assert [c.name for c in cam.colors] == ["green", "white"]
    assert cam.color("green") == ColorClass("green", 35, 85, 60, 255, 40, 255)


def test_shipped_default_camera() -> None:
    cam = default_camera()
    assert DEFAULT_CAMERA_PATH.is_file()
    assert (cam.width, cam.height) == (640, 480)
    assert cam.k1 > 0.0
    assert {c.name for c in cam.colors} >= {"green", "white"}


def test_yaml_round_trip(tmp_path: Path) -> None:
    cam = make_camera(rpy=(0.01, 0.5, -0.2)).with_colors(
        (ColorClass("red", 170, 10, 100, 255, 50, 255),)
    )
    p = tmp_path / "out.yaml"
    save_camera(cam, p)
    back = load_camera(p)
    assert camera_to_yaml(back) == camera_to_yaml(cam)
    assert back.mount_rpy == pytest.approx(cam.mount_rpy)
    assert back.color("red").wraps


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (GOOD.replace("  rpy: [0.0, 0.6, 0.0]\n", "  rpy: [0.0, 0.6, 0.0]\n  zoom: 2\n"),
         "cam.yaml:8:3: mount.zoom: unknown key"),
        (GOOD.replace("focal_length_mm: 3.6\n", ""),
         "cam.yaml:1:1: focal_length_mm: missing key"),
        (GOOD.replace("h: [35, 85]", "h: [35, 200]"),
         "cam.yaml:9:19: colors.green.h[1]: Input should be less than or equal to 179"),
        (GOOD.replace("s: [0, 60]", "s: [90, 60]"),
         "cam.yaml:10:24: colors.white.s: the range [90, 60] is empty (lo > hi)"),
        (GOOD.replace("[0.0056, 0.0056]", "[0.0056, -0.0056]"),
         "cam.yaml:3:25: pixel_size_mm[1]: Input should be greater than 0"),
        (GOOD.replace("xyz: [0.0, 0.0, 0.6]", "xyz: [0.0, 0.0, -0.6]"),
         "cam.yaml:6:3: mount.xyz: the camera must be above the ground (z > 0)"),
        (GOOD.replace("rpy: [0.0, 0.6, 0.0]", "rpy: [0.0, 0.6, .nan]"),
         "cam.yaml:7:19: mount.rpy[2]: Input should be a finite number"),
        (GOOD.replace("k1: 0.0", "k1: -0.2"),
         "cam.yaml:1:1: (document): distortion.k1 is so negative that the distortion folds "
         "over inside the image (1 + 3 k1 rd^2 <= 0 at a corner)"),
    ],
)
def test_camera_file_errors(tmp_path: Path, text: str, message: str) -> None:
    p = write(tmp_path, text)
    with pytest.raises(InputError) as err:
        load_camera(p)
    assert str(err.value) == f"{tmp_path}/{message}"


def test_missing_camera_file(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"nope\.yaml:0:0: \(file\): no such file$"):
        load_camera(tmp_path / "nope.yaml")


def test_missing_color_class() -> None:
    with pytest.raises(KeyError, match="the camera has no colour class 'green'"):
        make_camera().color("green")


def test_distortion_formula_by_hand() -> None:
    cam = make_camera(k1=0.02, center=(300.0, 200.0))
    xd, yd = (400 - 300) * 0.0056, (250 - 200) * 0.0056
    g = 1.0 + 0.02 * (xd * xd + yd * yd)
    assert cam.distorted_to_ideal([[400.0, 250.0]])[0] == pytest.approx([xd * g, yd * g])


@settings(max_examples=60, deadline=None)
@given(
    k1=st.floats(-0.04, 0.08),
    cx=st.floats(280.0, 360.0),
    cy=st.floats(200.0, 280.0),
    i=st.floats(0.0, 639.0),
    j=st.floats(0.0, 479.0),
)
def test_distortion_round_trip(k1: float, cx: float, cy: float, i: float, j: float) -> None:
    cam = make_camera(k1=k1, center=(cx, cy))
    ideal = cam.distorted_to_ideal([[i, j]])
    back, valid = cam.ideal_to_distorted(ideal)
    assert valid[0]
    assert back[0] == pytest.approx([i, j], abs=1e-7)


def test_inverse_beyond_the_fold_is_invalid() -> None:
    cam = make_camera(k1=-0.04)  # fold at rd = 1/sqrt(0.12) = 2.89 mm, ru_max = 1.92 mm
    pix, valid = cam.ideal_to_distorted([[1.0, 0.0], [2.5, 0.0]])
    assert valid.tolist() == [True, False]
    assert np.all(np.isnan(pix[1]))


def test_optical_axis_hits_the_ground_at_h_over_tan_pitch() -> None:
    cam = make_camera(k1=0.03, center=(310.0, 250.0), xyz=(0.1, -0.05, 0.6), rpy=(0, 0.5, 0))
    pts, valid = cam.ground_points([[310.0, 250.0]])
    assert valid[0]
    assert pts[0] == pytest.approx([0.1 + 0.6 / math.tan(0.5), -0.05], abs=1e-12)


def test_image_right_is_robot_right_and_up_is_far() -> None:
    cam = make_camera()
    pts, _ = cam.ground_points([[600.0, 400.0], [40.0, 400.0], [320.0, 100.0]])
    assert pts[0, 1] < 0.0 < pts[1, 1]  # right of the image is -y (robot's right)
    assert pts[2, 0] > pts[0, 0]  # higher in the image is farther


def test_horizon_and_range_limit() -> None:
    cam = make_camera(rpy=(0.0, 0.0, 0.0), k1=0.0, center=(319.5, 239.5))
    pts, valid = cam.ground_points([[320.0, 100.0], [320.0, 400.0]])
    assert valid.tolist() == [False, True]
    assert np.all(np.isnan(pts[0]))
    _, valid = cam.ground_points([[320.0, 250.0]], max_range_m=5.0)  # ~25 m away
    assert not valid[0]


@settings(max_examples=50, deadline=None)
@given(
    pitch=st.floats(0.2, 1.0),
    roll=st.floats(-0.1, 0.1),
    yaw=st.floats(-0.5, 0.5),
    k1=st.floats(-0.02, 0.05),
    i=st.floats(0.0, 639.0),
    j=st.floats(240.0, 479.0),
)
def test_ground_projection_round_trip(
    pitch: float, roll: float, yaw: float, k1: float, i: float, j: float
) -> None:
    cam = make_camera(k1=k1, xyz=(0.2, 0.1, 0.5), rpy=(roll, pitch, yaw))
    pts, valid = cam.ground_points([[i, j]])
    if not valid[0]:
        return
    pix, ok = cam.project(pts)
    assert ok[0]
    assert pix[0] == pytest.approx([i, j], abs=1e-6)


def test_project_behind_camera_is_invalid() -> None:
    pix, valid = make_camera().project([[-2.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    assert valid.tolist() == [False, True]
    assert np.all(np.isnan(pix[0]))


def test_positive_pitch_looks_down() -> None:
    cam = make_camera(rpy=(0.0, 0.3, 0.0))
    axis = cam.rotation @ np.array([0.0, 0.0, 1.0])
    assert axis == pytest.approx([math.cos(0.3), 0.0, -math.sin(0.3)])


@settings(max_examples=50, deadline=None)
@given(st.floats(-3.0, 3.0), st.floats(-1.5, 1.5), st.floats(-3.0, 3.0))
def test_rpy_round_trip(roll: float, pitch: float, yaw: float) -> None:
    r = rpy_matrix(roll, pitch, yaw)
    back = rpy_matrix(*rpy_from_matrix(r))
    assert back == pytest.approx(r, abs=1e-9)


def test_color_class_hue_wrap() -> None:
    red = ColorClass("red", 170, 10, 50, 255, 50, 255)
    hsv = np.array([[175, 100, 100], [5, 100, 100], [90, 100, 100], [175, 10, 100]], np.uint8)
    assert red.contains(hsv).tolist() == [True, True, False, False]
    plain = ColorClass("green", 35, 85, 60, 255, 40, 255)
    assert plain.contains(hsv).tolist() == [False, False, False, False]
    assert plain.contains(np.array([[60, 60, 40]], np.uint8)).tolist() == [True]
