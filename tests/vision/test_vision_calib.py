"""Tests of internal, external and colour calibration (fusion.vision.calib)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from fusion.vision.calib import (
    calibrate_colors,
    calibrate_external,
    calibrate_internal,
    edge_chains,
    fit_color_class,
)
from fusion.vision.camera import Camera
from fusion.vision.render import render_stripes


def camera(k1: float = 0.025, center: tuple[float, float] = (322.0, 237.0)) -> Camera:
    return Camera(640, 480, 3.6, (0.0056, 0.0056), k1, center, (0.0, 0.0, 0.6), (0.0, 0.45, 0.0))


def stripes(cam: Camera) -> list[np.ndarray]:
    rng = np.random.default_rng(5)
    out = []
    for n, a in enumerate((0.0, math.pi / 2, math.pi / 4, -math.pi / 4)):
        img = render_stripes(cam, a, offset_mm=0.1 * n).astype(np.float64)
        out.append(np.clip(img + rng.normal(0.0, 3.0, img.shape), 0, 255).astype(np.uint8))
    return out


def test_internal_recovers_k1_and_centre() -> None:
    truth = camera(k1=0.03, center=(328.0, 231.0))
    res = calibrate_internal(camera(k1=0.0, center=(320.0, 240.0)), stripes(truth))
    assert res.k1 == pytest.approx(0.03, rel=0.05)
    assert abs(res.center_px[0] - 328.0) < 2.0
    assert abs(res.center_px[1] - 231.0) < 2.0
    assert res.rms_after_px < 0.5 * res.rms_before_px
    assert res.camera.k1 == res.k1
    assert res.chains >= 20


def test_internal_of_an_undistorted_camera_finds_k1_near_zero() -> None:
    res = calibrate_internal(camera(k1=0.01), stripes(camera(k1=0.0)))
    assert abs(res.k1) < 0.001


def test_internal_needs_lines() -> None:
    blank = np.full((480, 640), 200, np.uint8)
    with pytest.raises(ValueError, match=r"^found 0 straight-line edge chains, need at least 3$"):
        calibrate_internal(camera(), [blank])
    with pytest.raises(ValueError, match=r"^image is 320x240, the camera's is 640x480$"):
        calibrate_internal(camera(), [np.zeros((240, 320), np.uint8)])


def test_edge_chains_are_separate_per_stripe_edge() -> None:
    img = np.full((200, 300), 230, np.uint8)
    img[50:60, :] = 20
    img[120:130, :] = 20
    chains = edge_chains(img)
    assert len(chains) == 4
    rows = sorted(float(np.mean(c[:, 1])) for c in chains)
    assert rows == pytest.approx([49.5, 59.5, 119.5, 129.5], abs=1.0)


GROUND = np.array(
    [[0.8, -0.3], [0.8, 0.35], [1.2, 0.0], [1.6, -0.7], [1.6, 0.7], [2.2, -0.4], [2.5, 0.6],
     [3.0, 0.0]]
)


def test_external_recovers_the_mount_exactly_without_noise() -> None:
    truth = camera().with_mount((0.12, -0.03, 0.55), (0.02, 0.5, -0.1))
    pix, ok = truth.project(GROUND)
    assert ok.all()
    res = calibrate_external(camera(), pix, GROUND)
    assert res.xyz == pytest.approx((0.12, -0.03, 0.55), abs=1e-6)
    assert res.rpy == pytest.approx((0.02, 0.5, -0.1), abs=1e-6)
    assert res.rms_px < 1e-6


def test_external_with_noise_within_the_target() -> None:
    truth = camera()
    pix, _ = truth.project(GROUND)
    noisy = pix + np.random.default_rng(2).normal(0.0, 0.5, pix.shape)
    res = calibrate_external(camera().with_mount((0.1, 0.1, 0.4), (0.1, 0.2, 0.2)), noisy, GROUND)
    assert np.linalg.norm(np.subtract(res.xyz, truth.mount_xyz)) < 0.01
    assert np.max(np.abs(np.subtract(res.rpy, truth.mount_rpy))) < math.radians(0.5)
    assert 0.1 < res.rms_px < 1.0


def test_external_errors() -> None:
    cam = camera()
    with pytest.raises(ValueError, match=r"^need at least 4 points, got 3$"):
        calibrate_external(cam, np.zeros((3, 2)), np.ones((3, 2)))
    with pytest.raises(ValueError, match=r"^5 pixel points but 4 ground points$"):
        calibrate_external(cam, np.zeros((5, 2)), np.ones((4, 2)))
    line = np.array([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [4.0, 0.0]])
    with pytest.raises(ValueError, match="the ground points are collinear"):
        calibrate_external(cam, cam.project(line)[0], line)


def test_fit_color_class_plain_wrapping_and_grey() -> None:
    rng = np.random.default_rng(0)
    n = 2000
    green = np.stack([rng.integers(50, 71, n), rng.integers(100, 201, n),
                      rng.integers(80, 161, n)], axis=1).astype(np.uint8)
    c = fit_color_class("green", green, coverage=1.0)
    assert (c.h_lo, c.h_hi, c.s_lo, c.s_hi, c.v_lo, c.v_hi) == (50, 70, 100, 200, 80, 160)
    red_h = np.concatenate([rng.integers(172, 180, n), rng.integers(0, 8, n)])
    red = np.stack([red_h, np.full(2 * n, 200), np.full(2 * n, 200)], axis=1).astype(np.uint8)
    r = fit_color_class("red", red, coverage=1.0)
    assert r.wraps
    assert (r.h_lo, r.h_hi) == (172, 7)
    grey = np.stack([rng.integers(0, 180, n), rng.integers(0, 20, n), rng.integers(200, 256, n)],
                    axis=1).astype(np.uint8)
    assert (fit_color_class("white", grey).h_lo, fit_color_class("white", grey).h_hi) == (0, 179)
    with pytest.raises(ValueError, match="class 'x' has no sample pixels"):
        fit_color_class("x", np.zeros((0, 3), np.uint8))


def test_calibrate_colors_separates_the_labelled_regions() -> None:
    rng = np.random.default_rng(1)
    base = np.zeros((100, 100, 3), np.float64)
    base[:, :50] = (40, 150, 45)
    base[:, 50:] = (230, 230, 230)
    img = np.clip(base + rng.normal(0.0, 8.0, base.shape), 0, 255).astype(np.uint8)
    left = np.zeros((100, 100), bool)
    left[:, :50] = True
    green, white = calibrate_colors(img, {"green": left, "white": ~left})
    hsv = np.asarray(cv2.cvtColor(img, cv2.COLOR_BGR2HSV), dtype=np.uint8)
    assert green.contains(hsv[:, :50]).mean() > 0.97
    assert not green.contains(hsv[:, 50:]).any()
    assert white.contains(hsv[:, 50:]).mean() > 0.97
    assert not white.contains(hsv[:, :50]).any()
    with pytest.raises(ValueError, match="class 'green': mask is 10x10, image is 100x100"):
        calibrate_colors(img, {"green": np.ones((10, 10), bool)})
