"""End to end: camera images in a log, the vision front end, Hough matching, the engine."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from paths import CONFIGS, F2000_MAP

from fusion.cli import main
from fusion.maps import load_map
from fusion.vision.camera import load_camera
from fusion.vision.render import render_field

CAMERA = CONFIGS / "cameras" / "default.yaml"


def robot_file(tmp_path: Path) -> Path:
    p = tmp_path / "robot.yaml"
    p.write_text(f"name: camera-robot\ncamera: {CAMERA}\n"
                 "localizers:\n  odometry: {kind: odometry}\n  hough: {kind: hough}\n")
    return p


def test_images_become_range_points_and_correct_the_pose(tmp_path: Path) -> None:
    field_map = load_map(F2000_MAP)
    camera = load_camera(CAMERA)
    truth = [(-2.0 + 0.05 * k, 0.4, math.radians(20)) for k in range(6)]
    lines = [json.dumps({"t": 0.0, "type": "initial_pose",
                         "pose": [truth[0][0] + 0.08, truth[0][1] - 0.06, truth[0][2] + 0.03]})]
    for k, pose in enumerate(truth):
        name = f"img{k}.png"
        cv2.imwrite(str(tmp_path / name), render_field(camera, field_map, pose))
        t = 0.1 * k
        lines.append(json.dumps({"t": t, "type": "image", "path": name}))
        lines.append(json.dumps({"t": t, "type": "odometry",
                                 "pose": [0.05 * k * math.cos(pose[2]),
                                          0.05 * k * math.sin(pose[2]), 0.0]}))
    log = tmp_path / "log.jsonl"
    log.write_text("\n".join(lines) + "\n")
    out = tmp_path / "est.jsonl"
    rc = main(["run", "--map", str(F2000_MAP), "--log", str(log), "--out", str(out),
               "--policy", "hough", "--robot", str(robot_file(tmp_path))])
    assert rc == 0
    rows = [json.loads(x) for x in out.read_text().splitlines()]
    assert len(rows) == 6
    assert any("hough" in r["applied"] for r in rows)
    last = np.array(rows[-1]["pose"])
    assert last[:2] == pytest.approx(np.array(truth[-1][:2]), abs=0.03)
    assert last[2] == pytest.approx(truth[-1][2], abs=math.radians(1.0))


def test_missing_image_is_skipped_and_counted(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    lines = [json.dumps({"t": 0.0, "type": "initial_pose", "pose": [0, 0, 0]}),
             json.dumps({"t": 0.0, "type": "image", "path": "nope.png"}),
             json.dumps({"t": 0.0, "type": "odometry", "pose": [0, 0, 0]})]
    log = tmp_path / "log.jsonl"
    log.write_text("\n".join(lines) + "\n")
    rc = main(["run", "--map", str(F2000_MAP), "--log", str(log), "--out", str(tmp_path / "e"),
               "--policy", "hough", "--robot", str(robot_file(tmp_path))])
    assert rc == 0
    err = capsys.readouterr().err
    assert "warning: image skipped: line 2: " in err
    assert "fusion run: 1 images could not be read" in err
