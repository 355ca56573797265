"""Tests of ``fusion vision`` (fusion.commands.vision) through fusion.cli.main."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from fusion import cli
from fusion.types import FieldMap, Segment
from fusion.vision.camera import DEFAULT_CAMERA_PATH, default_camera, load_camera
from fusion.vision.render import render_field, render_stripes

CAM = str(DEFAULT_CAMERA_PATH)


@pytest.fixture(autouse=True)
def _wired(monkeypatch: pytest.MonkeyPatch) -> None:
    if "vision" not in cli.COMMANDS:
        monkeypatch.setattr(cli, "COMMANDS", (*cli.COMMANDS, "vision"))


def line_image(tmp_path: Path) -> Path:
    fm = FieldMap("one line", (Segment("l", "line", (1.5, -3.0), (1.5, 3.0)),))
    p = tmp_path / "img.png"
    cv2.imwrite(str(p), render_field(default_camera(), fm, (0.0, 0.0, 0.0), line_width_m=0.1))
    return p


def test_extract_to_stdout_and_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    img = line_image(tmp_path)
    assert cli.main(["vision", "extract", "--camera", CAM, "--image", str(img)]) == 0
    pts = np.array(json.loads(capsys.readouterr().out)["points"])
    assert pts.shape[1] == 2
    assert len(pts) > 100
    assert float(np.median(pts[:, 0])) == pytest.approx(1.5, abs=0.01)
    out = tmp_path / "p.json"
    assert cli.main(["vision", "extract", "--camera", CAM, "--image", str(img),
                     "--out", str(out)]) == 0
    assert json.loads(out.read_text())["points"] == pts.tolist()
    assert capsys.readouterr().err == f"{len(pts)} points; wrote {out}\n"


def test_extract_bad_inputs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "none.png"
    assert cli.main(["vision", "extract", "--camera", CAM, "--image", str(missing)]) == 2
    assert capsys.readouterr().err == f"{missing}:0:0: (file): no such file\n"
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.zeros((10, 20, 3), np.uint8))
    assert cli.main(["vision", "extract", "--camera", CAM, "--image", str(small)]) == 2
    assert capsys.readouterr().err == (
        f"{small}:0:0: (file): image is 20x10, the camera's is 640x480\n"
    )
    bad = tmp_path / "cam.yaml"
    bad.write_text(DEFAULT_CAMERA_PATH.read_text().replace("focal_length_mm", "focal"))
    assert cli.main(["vision", "extract", "--camera", str(bad), "--image", str(small)]) == 2
    err = capsys.readouterr().err
    assert f"{bad}:8:1: focal: unknown key\n" in err
    nocol = tmp_path / "nocol.yaml"
    text = DEFAULT_CAMERA_PATH.read_text()
    nocol.write_text(text[: text.index("colors:")])
    img = line_image(tmp_path)
    assert cli.main(["vision", "extract", "--camera", str(nocol), "--image", str(img)]) == 2
    assert capsys.readouterr().err == (
        "fusion vision extract: the camera has no colour class 'green'\n"
    )


def test_calibrate_internal(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    truth = default_camera()
    paths = []
    for n, a in enumerate((0.0, math.pi / 2, math.pi / 4)):
        p = tmp_path / f"s{n}.png"
        cv2.imwrite(str(p), render_stripes(truth, a))
        paths.append(str(p))
    out = tmp_path / "cam.yaml"
    assert cli.main(["vision", "calibrate-internal", *paths, "--out", str(out)]) == 0
    assert capsys.readouterr().out.startswith("k1 = ")
    cam = load_camera(out)
    assert cam.k1 == pytest.approx(truth.k1, rel=0.05)
    assert abs(cam.center_px[0] - truth.center_px[0]) < 2.0
    assert abs(cam.center_px[1] - truth.center_px[1]) < 2.0


def test_calibrate_external(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    truth = default_camera()
    ground = np.array([[0.8, -0.3], [0.8, 0.35], [1.2, 0.0], [1.6, -0.7], [2.2, 0.5]])
    pix, _ = truth.project(ground)
    pts = tmp_path / "points.yaml"
    pts.write_text("points:\n" + "".join(
        f"  - {{pixel: [{p[0]:.4f}, {p[1]:.4f}], ground: [{g[0]}, {g[1]}]}}\n"
        for p, g in zip(pix, ground, strict=True)
    ))
    start = tmp_path / "start.yaml"
    start.write_text(DEFAULT_CAMERA_PATH.read_text().replace("[0.0, 0.45, 0.0]", "[0.0, 0.3, 0.0]"))
    out = tmp_path / "cam.yaml"
    assert cli.main(["vision", "calibrate-external", "--camera", str(start), "--points",
                     str(pts), "--out", str(out)]) == 0
    assert "reprojection RMS" in capsys.readouterr().out
    cam = load_camera(out)
    assert cam.mount_rpy == pytest.approx(truth.mount_rpy, abs=1e-3)
    assert cam.mount_xyz == pytest.approx(truth.mount_xyz, abs=1e-3)
    pts.write_text("points:\n  - {pixel: [1, 2], ground: [1, 2], z: 0}\n")
    assert cli.main(["vision", "calibrate-external", "--camera", CAM, "--points", str(pts),
                     "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err == f"{pts}:2:37: points[0].z: unknown key\n"
    pts.write_text("points:\n  - {pixel: [1, 2], ground: [1, 2]}\n")
    assert cli.main(["vision", "calibrate-external", "--camera", CAM, "--points", str(pts),
                     "--out", str(out)]) == 2
    assert capsys.readouterr().err == (
        f"{pts}:1:1: points: List should have at least 4 items after validation, not 1\n"
    )


def test_calibrate_colors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    img = np.zeros((480, 640, 3), np.uint8)
    img[:, :320] = (40, 150, 45)
    img[:, 320:] = (230, 230, 230)
    ip = tmp_path / "img.png"
    cv2.imwrite(str(ip), img)
    mask = np.zeros((480, 640), np.uint8)
    mask[:, 320:] = 127
    mp = tmp_path / "mask.png"
    cv2.imwrite(str(mp), mask)
    out = tmp_path / "cam.yaml"
    assert cli.main(["vision", "calibrate-colors", "--camera", CAM, "--image", str(ip),
                     "--mask", str(mp), "--label", "white=127", "--region",
                     "green=0,0,100,479", "--out", str(out)]) == 0
    assert capsys.readouterr().out.endswith(f"wrote {out}\n")
    cam = load_camera(out)
    hsv = np.asarray(cv2.cvtColor(img, cv2.COLOR_BGR2HSV), dtype=np.uint8)
    assert cam.color("white").contains(hsv[:, 320:]).all()
    assert not cam.color("white").contains(hsv[:, :320]).any()
    assert cam.color("green").contains(hsv[:, :320]).all()
    with pytest.raises(SystemExit) as stop:
        cli.main(["vision", "calibrate-colors", "--camera", CAM, "--image", str(ip),
                  "--label", "white=300", "--out", str(out)])
    assert stop.value.code == 2
    assert "expected NAME=V or NAME=LO:HI with 0 <= LO <= HI <= 255, got 'white=300'" in (
        capsys.readouterr().err
    )
    assert cli.main(["vision", "calibrate-colors", "--camera", CAM, "--image", str(ip),
                     "--out", str(out)]) == 2
    assert capsys.readouterr().err == (
        "fusion vision calibrate-colors: give --mask with --label, or --region\n"
    )
