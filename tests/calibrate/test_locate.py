"""Tests of fusion.locate and the ``fusion locate`` command."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import pytest
from paths import OFFICE_MAP, SPL_MAP

from fusion.commands import locate as locate_cmd
from fusion.geometry import wrap_angle
from fusion.locate import locate
from fusion.maps import load_map
from fusion.sim.hough_scans import simulate_scan
from fusion.types import (
    CompassRecord,
    FieldMap,
    LandmarkObservation,
    LandmarksRecord,
    Pose,
    RangePointsRecord,
)
from localizers.hough.refmap import build_reference


def scan(map_path: Path, pose: np.ndarray, seed: int, laser: bool) -> np.ndarray:
    ref = build_reference(load_map(map_path))
    return simulate_scan(
        ref,
        pose,
        np.random.default_rng(seed),
        laser=laser,
        occluded=0.0,
        outliers=0.1,
        max_range=10.0,
    )


def write_obs(path: Path, pts: np.ndarray) -> None:
    lines = [
        json.dumps({"t": 0.0, "type": "range_points", "points": pts.tolist()}),
        json.dumps({"t": 0.0, "type": "compass", "heading": 0.1}),
    ]
    path.write_text("\n".join(lines) + "\n")


def run_cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(exit_on_error=False)
    sub = parser.add_subparsers()
    locate_cmd.register(sub)
    args = parser.parse_args(argv)
    return int(args.run(args))


def test_global_locate_on_the_office(office_map: FieldMap) -> None:
    true = np.array([3.0, 2.5, 0.7])
    pts = scan(OFFICE_MAP, true, 1, laser=True)
    res = locate(office_map, [RangePointsRecord(0.0, pts), CompassRecord(0.0, 0.7)])
    assert res.pose is not None
    assert res.cov is not None
    assert math.hypot(res.pose.x - 3.0, res.pose.y - 2.5) < 0.03
    assert abs(wrap_angle(res.pose.theta - 0.7)) < math.radians(0.5)
    assert res.candidates[0][0] == res.pose
    assert res.ignored == {}  # the compass ranks the candidates
    assert not res.ambiguous


def test_tracking_locate_with_a_guess(office_map: FieldMap) -> None:
    true = np.array([6.0, 2.0, -1.0])
    pts = scan(OFFICE_MAP, true, 2, laser=True)
    res = locate(office_map, [RangePointsRecord(0.0, pts)], Pose(6.2, 1.9, -0.9))
    assert res.pose is not None
    assert math.hypot(res.pose.x - 6.0, res.pose.y - 2.0) < 0.03
    assert len(res.candidates) == 1


def test_spl_is_ambiguous(spl_map: FieldMap) -> None:
    true = np.array([2.0, 1.0, 0.5])
    pts = scan(SPL_MAP, true, 3, laser=False)
    res = locate(spl_map, [RangePointsRecord(0.0, pts)], top_k=4)
    assert res.pose is not None
    assert res.ambiguous
    mirror = np.array([-2.0, -1.0, wrap_angle(0.5 + math.pi)])
    for target in (true, mirror):
        assert any(math.hypot(p.x - target[0], p.y - target[1]) < 0.05 for p, _ in res.candidates)


def test_no_points_no_pose(office_map: FieldMap) -> None:
    res = locate(office_map, [])
    assert res.pose is None
    assert res.reason == "no range points"


def test_cli_prints_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    obs = tmp_path / "obs.jsonl"
    write_obs(obs, scan(OFFICE_MAP, np.array([3.0, 2.5, 0.7]), 1, laser=True))
    code = run_cli(["locate", "--map", str(OFFICE_MAP), "--observations", str(obs), "--top", "2"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= {"pose", "cov", "ambiguous", "candidates"}
    assert out["pose"] == out["candidates"][0]["pose"]
    assert len(out["cov"]) == 3
    assert all(len(r) == 3 for r in out["cov"])
    assert out["pose"][0] == pytest.approx(3.0, abs=0.03)


def test_cli_exit_3_without_a_pose(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    obs = tmp_path / "obs.jsonl"
    write_obs(obs, np.zeros((0, 2)))
    code = run_cli(
        ["locate", "--map", str(OFFICE_MAP), "--observations", str(obs), "--guess", "1,2,0.5"]
    )
    assert code == 3
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err == "fusion locate: no pose: no range points\n"


@pytest.mark.parametrize("text", ["1,2", "a,b,c", "1,2,nan", "1,2,3,4"])
def test_bad_guess(text: str) -> None:
    with pytest.raises(
        argparse.ArgumentTypeError,
        match=r"^expected X,Y,THETA \(three finite numbers: metres, metres, "
        r"radians\), got '.*'$",
    ):
        locate_cmd.parse_guess(text)


def test_guess_parses() -> None:
    assert locate_cmd.parse_guess("1,-2.5,0.25") == Pose(1.0, -2.5, 0.25)


def test_compass_resolves_the_mirror_image_on_a_symmetric_field(spl_map: FieldMap) -> None:
    true = np.array([2.0, 1.0, 0.4])
    pts = scan(SPL_MAP, true, 3, laser=False)
    field_map = spl_map
    alone = locate(field_map, [RangePointsRecord(0.0, pts)])
    assert alone.ambiguous
    with_compass = locate(field_map, [RangePointsRecord(0.0, pts), CompassRecord(0.0, 0.45)])
    assert with_compass.pose is not None
    assert math.hypot(with_compass.pose.x - 2.0, with_compass.pose.y - 1.0) < 0.05
    assert not with_compass.ambiguous
    mirrored = locate(field_map, [RangePointsRecord(0.0, pts),
                                  CompassRecord(0.0, 0.4 - math.pi)])
    assert mirrored.pose is not None
    assert math.hypot(mirrored.pose.x + 2.0, mirrored.pose.y + 1.0) < 0.05


def test_landmarks_alone_locate(f2000_map: FieldMap) -> None:
    field_map = f2000_map
    true = np.array([1.0, 0.5, 0.3])
    obs = []
    for lm in field_map.landmarks:
        if lm.kind != "goal_post":
            continue
        dx, dy = lm.position[0] - true[0], lm.position[1] - true[1]
        obs.append(LandmarkObservation("goal_post", wrap_angle(math.atan2(dy, dx) - true[2]),
                                       math.hypot(dx, dy), color=lm.color))
    res = locate(field_map, [LandmarksRecord(0.0, tuple(obs))])
    assert res.pose is not None
    assert res.reason == "from landmarks only"
    assert math.hypot(res.pose.x - 1.0, res.pose.y - 0.5) < 0.01
    assert abs(wrap_angle(res.pose.theta - 0.3)) < 0.01
