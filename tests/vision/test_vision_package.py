"""The fusion.vision package: its public names, and what reading a camera file imports."""

from __future__ import annotations

from fresh import modules_after

import fusion.vision
from fusion.vision import Camera, calibrate_colors, image_to_points, render_field
from fusion.vision.calib import calibrate_colors as calib_colors
from fusion.vision.camera import Camera as CameraClass
from fusion.vision.extract import image_to_points as extract_points
from fusion.vision.render import render_field as render


def test_package_names_are_the_modules_objects() -> None:
    assert Camera is CameraClass
    assert calibrate_colors is calib_colors
    assert image_to_points is extract_points
    assert render_field is render
    assert set(fusion.vision.__all__) <= set(dir(fusion.vision))


def test_reading_a_camera_file_does_not_load_the_optimizer() -> None:
    # fusion check and the image front end read camera files; only a calibration needs
    # SciPy's optimizer (about 0.4 s to import)
    loaded = modules_after("from fusion.vision import default_camera\ndefault_camera()")
    assert "fusion.vision.camera" in loaded
    assert "scipy.optimize" not in loaded
