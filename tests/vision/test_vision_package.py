"""The fusion.vision package: its public names, and what reading a camera file imports."""

from __future__ import annotations

import subprocess
import sys

import pytest
from paths import ROOT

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


def test_unknown_name_is_an_attribute_error() -> None:
    with pytest.raises(AttributeError, match="no_such_name"):
        fusion.vision.no_such_name  # noqa: B018


def test_reading_a_camera_file_imports_neither_opencv_nor_the_optimizer() -> None:
    code = ("import sys\n"
            "from fusion.vision import default_camera\n"
            "default_camera()\n"
            "print(sorted(m for m in ('cv2', 'scipy.optimize') if m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, check=True)
    assert out.stdout.strip() == "[]", out.stderr
