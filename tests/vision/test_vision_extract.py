"""Tests of range data extraction and the renderer (fusion.vision.extract, fusion.vision.render)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from paths import ROOT

from fusion.geometry import point_segment_distance, transform_points
from fusion.types import FieldMap, ImageRecord, Segment
from fusion.vision.calib import calibrate_colors
from fusion.vision.camera import Camera, ColorClass
from fusion.vision.extract import (
    ExtractConfig,
    classify,
    detect,
    image_record_points,
    image_to_points,
    line_pixel_mask,
)
from fusion.vision.render import Palette, RobotObstacle, render_field

GREEN = ColorClass("green", 35, 85, 60, 255, 40, 255)
WHITE = ColorClass("white", 0, 179, 0, 60, 170, 255)
TORSO = ROOT.parent / "shared" / "data" / "torso21"


def camera(**kw: object) -> Camera:
    args: dict[str, object] = {
        "width": 640, "height": 480, "focal_length_mm": 3.6, "pixel_size_mm": (0.0056, 0.0056),
        "k1": 0.025, "center_px": (322.0, 237.0), "mount_xyz": (0.0, 0.0, 0.6),
        "mount_rpy": (0.0, 0.45, 0.0), "colors": (GREEN, WHITE),
    }
    args.update(kw)
    return Camera(**args)  # type: ignore[arg-type]


def f2000() -> FieldMap:
    segs = (
        Segment("a", "wall", (-4.5, -2.5), (4.5, -2.5)),
        Segment("e", "wall", (4.5, -2.5), (4.5, 2.5)),
        Segment("f", "wall", (4.5, 2.5), (-4.5, 2.5)),
        Segment("g", "wall", (-4.5, 2.5), (-4.5, -2.5)),
        Segment("b", "line", (-3.5, -1.5), (-3.5, 1.5)),
        Segment("c", "line", (0.0, -2.5), (0.0, 2.5)),
        Segment("d", "line", (3.5, -1.5), (3.5, 1.5)),
    )
    return FieldMap("f2000-test", segs)


def test_rendered_field_points_lie_on_the_map() -> None:
    cam, fm = camera(), f2000()
    pose = (-1.5, 0.3, 0.4)
    img = render_field(cam, fm, pose, noise_sigma=6.0, line_width_m=0.1,
                       rng=np.random.default_rng(3))
    pts = image_to_points(img, cam)
    assert len(pts) > 300
    d = point_segment_distance(transform_points(pose, pts), fm.seg_start, fm.seg_end).min(axis=1)
    near = np.hypot(pts[:, 0], pts[:, 1]) < 3.0
    assert near.sum() > 200
    assert float(np.median(d[near])) < 0.01
    assert float(np.percentile(d[near], 95)) < 0.05


def test_line_gives_its_centre_not_its_edges() -> None:
    cam = camera()
    fm = FieldMap("one line", (Segment("l", "line", (1.5, -3.0), (1.5, 3.0)),))
    img = render_field(cam, fm, (0.0, 0.0, 0.0), line_width_m=0.12)
    pts = image_to_points(img, cam)
    assert len(pts) > 100
    assert float(np.median(pts[:, 0])) == pytest.approx(1.5, abs=0.005)
    assert float(np.max(np.abs(pts[:, 0] - 1.5))) < 0.03  # the edges are 6 cm away


def test_board_base_is_a_point_at_the_wall() -> None:
    cam = camera()
    fm = FieldMap("one wall", (Segment("w", "wall", (2.0, -4.0), (2.0, 4.0)),))
    img = render_field(cam, fm, (0.0, 0.0, 0.0), board_height_m=0.5)
    pts = image_to_points(img, cam)
    assert len(pts) > 300
    assert float(np.median(np.abs(pts[:, 0] - 2.0))) < 0.01
    off = image_to_points(img, cam, ExtractConfig(walls=False))
    assert len(off) == 0


def test_occluding_robot_hides_the_line_behind_it() -> None:
    cam = camera()
    fm = FieldMap("one line", (Segment("l", "line", (2.0, -3.0), (2.0, 3.0)),))
    free = image_to_points(render_field(cam, fm, (0.0, 0.0, 0.0)), cam)
    blocked = image_to_points(
        render_field(cam, fm, (0.0, 0.0, 0.0), robots=[RobotObstacle(1.2, 0.0, 0.3, 0.6)]),
        cam,
    )
    assert np.any(np.abs(free[:, 1]) < 0.1)
    # the robot's shadow on the line, seen from the camera at the origin, is |y| < ~0.5
    assert not np.any(np.abs(blocked[:, 1]) < 0.3)
    assert len(blocked) < len(free)


def test_wrong_image_size_and_missing_class() -> None:
    cam = camera()
    with pytest.raises(ValueError, match=r"^image is 320x240, the camera's is 640x480$"):
        image_to_points(np.zeros((240, 320, 3), np.uint8), cam)
    with pytest.raises(KeyError, match="the camera has no colour class 'white'"):
        image_to_points(np.zeros((480, 640, 3), np.uint8), camera(colors=(GREEN,)))


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"window": 16}, "window must be 1..15 pixels, got 16"),
        ({"threshold": 1.0}, r"threshold must be in \(0, 1\), got 1.0"),
        ({"blur_px": 4}, "blur_px must be 0 or odd, got 4"),
    ],
)
def test_extract_config_errors(kw: dict[str, float], message: str) -> None:
    with pytest.raises(ValueError, match=f"^{message}$"):
        ExtractConfig(**kw)  # type: ignore[arg-type]


def test_classify_priority_and_labels() -> None:
    img = np.array([[[40, 150, 45], [235, 235, 235], [20, 20, 20]]], np.uint8)
    assert classify(img, (GREEN, WHITE)).tolist() == [[1, 2, 0]]
    everything = ColorClass("all", 0, 179, 0, 255, 0, 255)
    assert classify(img, (everything, GREEN)).tolist() == [[1, 1, 1]]


def test_line_pixel_mask_of_a_band() -> None:
    img = np.zeros((120, 160, 3), np.uint8)
    img[:] = Palette().field
    img[50:58, :] = Palette().line  # a horizontal band, 8 rows
    img[:, 100:104] = Palette().line  # a vertical one, 4 columns
    det = detect(img, camera(width=160, height=120))
    mask = line_pixel_mask(det, img.shape[:2])
    truth = np.zeros((120, 160), bool)
    truth[50:58, :] = True
    truth[:, 100:104] = True
    # the crossing is white along both its row and its column: no run covers it
    crossing = np.zeros_like(truth)
    crossing[50:58, 100:104] = True
    assert np.array_equal(mask, truth & ~crossing)


def test_image_record_front_end(tmp_path: Path) -> None:
    cam = camera()
    fm = FieldMap("one line", (Segment("l", "line", (1.5, -3.0), (1.5, 3.0)),))
    img = render_field(cam, fm, (0.0, 0.0, 0.0))
    (tmp_path / "img").mkdir()
    cv2.imwrite(str(tmp_path / "img" / "f0.png"), img)
    rec = image_record_points(ImageRecord(t=2.5, path="img/f0.png", line=7), tmp_path, cam)
    assert (rec.t, rec.line, rec.type) == (2.5, 7, "range_points")
    assert not rec.points.flags.writeable
    assert np.array_equal(rec.points, image_to_points(img, cam))
    with pytest.raises(FileNotFoundError, match="no such image file"):
        image_record_points(ImageRecord(t=0.0, path="img/none.png"), tmp_path, cam)


@pytest.mark.skipif(not TORSO.is_dir(), reason="shared data (torso21) not available")
@pytest.mark.parametrize("n", [1, 2])
def test_torso21_line_pixels(n: int) -> None:
    raw = cv2.imread(str(TORSO / f"segmentation_{n}_1.png"), cv2.IMREAD_COLOR)
    raw_mask = cv2.imread(str(TORSO / f"segmentation_{n}_0.png"), cv2.IMREAD_COLOR)
    assert raw is not None
    assert raw_mask is not None
    img = np.asarray(raw, dtype=np.uint8)
    mask = np.asarray(raw_mask, dtype=np.uint8)[:, :, 0]
    line = mask == 127
    classes = calibrate_colors(img, {"green": mask >= 200, "white": line}, blur_px=5)
    cam = camera(width=img.shape[1], height=img.shape[0], colors=classes)
    det = detect(img, cam, ExtractConfig(blur_px=5))
    found = line_pixel_mask(det, img.shape[:2])
    tp = np.count_nonzero(found & line)
    precision = tp / max(int(np.count_nonzero(found)), 1)
    recall = tp / int(np.count_nonzero(line))
    assert precision > 0.6
    assert recall > 0.7
