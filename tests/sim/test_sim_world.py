"""The simulated world: log structure, determinism, events, commands, the CLI entry."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from paths import SCENARIOS

from fusion.cli import main
from fusion.errors import InputError, UsageError
from fusion.geometry import relative
from fusion.logio import RecordReader
from fusion.sim.behaviour import Command
from fusion.sim.scenario import Scenario
from fusion.sim.simulate import load_world, simulate, simulate_to_file
from fusion.types import (
    ContextRecord,
    FieldMap,
    GroundTruthRecord,
    OdometryRecord,
    Record,
    Segment,
)

MAP_TEXT = """name: box
segments:
  - {id: s, kind: wall, start: [-4.0, -3.0], end: [4.0, -3.0]}
  - {id: e, kind: wall, start: [4.0, -3.0], end: [4.0, 3.0]}
  - {id: n, kind: wall, start: [4.0, 3.0], end: [-4.0, 3.0]}
  - {id: w, kind: wall, start: [-4.0, 3.0], end: [-4.0, -3.0]}
  - {id: c, kind: line, start: [0.0, -3.0], end: [0.0, 3.0]}
landmarks:
  - {id: p1, kind: goal_post, position: [4.0, 1.0], color: yellow}
  - {id: p2, kind: goal_post, position: [-4.0, 1.0], color: blue}
"""

SCENARIO = """name: test
map: box.yaml
duration_s: 6.0
rate_hz: 30.0
seed: 3
start:
  pose: {x: -1.0, y: 0.0, heading_deg: 0.0}
behaviour: {kind: random_play, margin_m: 0.3}
other_robots: {count: 3}
sensors:
  camera: {outlier_fraction: 0.1}
  compass: {rate_hz: 10, interference: {radius_m: 1.5, max_bias_deg: 40}}
  landmarks: {rate_hz: 5}
odometry: {scale_trans: 0.03}
context: {initial: {task: play}}
"""


def write(tmp_path: Path, text: str = SCENARIO, extra: str = "") -> Path:
    (tmp_path / "box.yaml").write_text(MAP_TEXT)
    p = tmp_path / "scenario.yaml"
    p.write_text(text + extra)
    return p


def box_map() -> FieldMap:
    return FieldMap(
        "box",
        (
            Segment("s", "wall", (-4.0, -3.0), (4.0, -3.0)),
            Segment("e", "wall", (4.0, -3.0), (4.0, 3.0)),
            Segment("n", "wall", (4.0, 3.0), (-4.0, 3.0)),
            Segment("w", "wall", (-4.0, 3.0), (-4.0, -3.0)),
        ),
    )


def by_type(records: list[Record], kind: str) -> list[Any]:
    return [r for r in records if r.type == kind]


def test_log_structure(tmp_path: Path) -> None:
    recs = list(simulate(write(tmp_path)))
    assert recs[0].type == "initial_pose"
    assert recs[0].pose.to_list() == pytest.approx([-1.0, 0.0, 0.0])
    odo = by_type(recs, "odometry")
    gt = by_type(recs, "ground_truth")
    assert len(odo) == len(gt) == 181
    assert [r.t for r in odo] == [r.t for r in gt] == pytest.approx([k / 30 for k in range(181)])
    times = [r.t for r in recs]
    assert times == sorted(times)
    assert len(by_type(recs, "range_points")) == 181
    assert len(by_type(recs, "compass")) == 61
    assert len(by_type(recs, "landmarks")) == 31
    assert by_type(recs, "context")[0].values["task"] == "play"
    # within a cycle: odometry then ground truth close the cycle
    for i, r in enumerate(recs):
        if r.type == "ground_truth":
            assert recs[i - 1].type == "odometry"
            assert recs[i - 1].t == r.t


def test_same_seed_same_bytes_other_seed_differs(tmp_path: Path) -> None:
    p = write(tmp_path)
    a, b, c = tmp_path / "a.jsonl", tmp_path / "b.jsonl", tmp_path / "c.jsonl"
    sa = simulate_to_file(p, a)
    simulate_to_file(p, b)
    sc = simulate_to_file(p, c, seed=4)
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes() != c.read_bytes()
    assert sa.seed == 3
    assert sc.seed == 4
    assert sa.cycles == 181
    assert sa.records["ground_truth"] == 181
    # the log reads back with the project's reader, nothing skipped
    back = list(RecordReader(a))
    assert len(back) == sum(sa.records.values())


def test_sensor_streams_are_independent(tmp_path: Path) -> None:
    p = write(tmp_path)
    with_lm = [r for r in simulate(p) if r.type == "range_points"]
    no_lm = write(tmp_path, SCENARIO.replace("  landmarks: {rate_hz: 5}\n", ""))
    without = [r for r in simulate(no_lm) if r.type == "range_points"]
    assert all(np.array_equal(x.points, y.points) for x, y in zip(with_lm, without, strict=True))


def test_robot_stays_on_the_field_and_odometry_sees_its_motion(tmp_path: Path) -> None:
    p = write(tmp_path, SCENARIO.replace("duration_s: 6.0", "duration_s: 30.0"))
    recs = list(simulate(p))
    gt = np.array([r.pose.to_array() for r in by_type(recs, "ground_truth")])
    odo = np.array([r.pose.to_array() for r in by_type(recs, "odometry")])
    assert np.all(np.abs(gt[:, 0]) <= 4.0 - 0.25)
    assert np.all(np.abs(gt[:, 1]) <= 3.0 - 0.25)
    travelled = np.sum(np.hypot(np.diff(gt[:, 0]), np.diff(gt[:, 1])))
    assert travelled > 5.0
    step_true = relative(gt[:-1], gt[1:])
    step_odo = relative(odo[:-1], odo[1:])
    moving = step_true[:, 0] > 0.01
    ratio = step_odo[moving, 0] / step_true[moving, 0]
    assert np.median(ratio) == pytest.approx(1.03, abs=0.005)


def test_no_initial_pose_when_the_start_is_unknown(tmp_path: Path) -> None:
    text = SCENARIO.replace(
        "start:\n  pose: {x: -1.0, y: 0.0, heading_deg: 0.0}\n", "start: {known: false}\n"
    )
    recs = list(simulate(write(tmp_path, text)))
    assert not by_type(recs, "initial_pose")
    a = list(simulate(write(tmp_path, text)))
    assert by_type(a, "ground_truth")[0].pose == by_type(recs, "ground_truth")[0].pose


def test_flagged_crash_moves_the_truth_not_the_odometry(tmp_path: Path) -> None:
    ev = (
        "events:\n"
        "  - {kind: crash, t: 2.0, displacement_m: 0.8, rotation_deg: 40, flagged: true}\n"
        "  - {kind: crash, t: 4.0, displacement_m: 0.5, rotation_deg: -30, flagged: false}\n"
    )
    world = load_world(write(tmp_path, extra=ev))
    recs: list[Record] = []
    while not world.done:
        recs.extend(world.step())
    gt = {round(r.t * 30): r.pose.to_array() for r in by_type(recs, "ground_truth")}
    odo = {round(r.t * 30): r.pose.to_array() for r in by_type(recs, "odometry")}
    for k, dist, rot in ((60, 0.8, 40.0), (120, 0.5, -30.0)):
        true_step = gt[k] - gt[k - 1]
        odo_step = relative(odo[k - 1], odo[k])
        assert math.hypot(true_step[0], true_step[1]) == pytest.approx(dist, abs=0.05)
        assert math.degrees(true_step[2]) == pytest.approx(rot, abs=3.0)
        assert math.hypot(odo_step[0], odo_step[1]) < 0.05
        assert abs(odo_step[2]) < math.radians(5.0)
    ctx = [(round(r.t, 3), r.values) for r in by_type(recs, "context")]
    crash = [(t, v["crash"]) for t, v in ctx if "crash" in v]
    assert crash == [(2.0, True), (2.2, False)]
    kinds = [(e.kind, e.flagged) for e in world.events]
    assert kinds == [("crash", True), ("crash", False)]
    assert world.events[0].pose_before is not None
    assert world.events[0].pose_after is not None


def test_crash_spread_over_a_duration(tmp_path: Path) -> None:
    ev = (
        "events:\n"
        "  - {kind: crash, t: 1.0, displacement_m: 0.6, rotation_deg: 0, duration_s: 0.2}\n"
    )
    recs = list(simulate(write(tmp_path, extra=ev)))
    gt = np.array([r.pose.to_array() for r in by_type(recs, "ground_truth")])
    steps = np.hypot(np.diff(gt[:, 0]), np.diff(gt[:, 1]))
    assert np.max(steps) < 0.6 / 6 + 0.05
    assert np.sum(steps[29:36]) > 0.6


def test_kidnap_is_silent_and_kick_restart_is_announced(tmp_path: Path) -> None:
    ev = (
        "events:\n"
        "  - {kind: kidnap, t: 1.0, to: {x: 2.0, y: -1.0, heading_deg: 90}}\n"
        "  - {kind: kick_restart, t: 3.0, to: {x: -0.5, y: 0.0, heading_deg: 0}, wait_s: 1.0}\n"
        "  - {kind: task, t: 5.0, task: kick_positioning}\n"
        "  - {kind: context, t: 5.5, values: {ball_seen: false}}\n"
    )
    recs = list(simulate(write(tmp_path, extra=ev)))
    gt = {round(r.t * 30): r.pose for r in by_type(recs, "ground_truth")}
    assert gt[30].x == pytest.approx(2.0, abs=0.03)
    assert gt[30].y == pytest.approx(-1.0, abs=0.03)
    assert gt[30].theta == pytest.approx(math.pi / 2, abs=0.05)
    # still while waiting for the kick
    for k in range(91, 120):
        assert gt[k].x == pytest.approx(-0.5, abs=0.02)
        assert gt[k].y == pytest.approx(0.0, abs=0.02)
    ctx = [(round(r.t, 3), dict(r.values)) for r in by_type(recs, "context")]
    flags = [(t, {k: v for k, v in d.items() if k != "nearest_robot_m"}) for t, d in ctx]
    flags = [(t, d) for t, d in flags if d]
    assert flags == [
        (0.0, {"task": "play"}),
        (3.0, {"kick_restart": True}),
        (4.0, {"kick_restart": False}),
        (5.0, {"task": "kick_positioning"}),
        (5.5, {"ball_seen": False}),
    ]
    # the evaluation-only event records: kidnap (silent) and kick restart, not task/context
    events = [(round(r.t, 3), r.kind, dict(r.values)) for r in by_type(recs, "event")]
    assert events == [(1.0, "kidnap", {"flagged": False}), (3.0, "kick_restart", {"flagged": True})]


def test_nearest_robot_context(tmp_path: Path) -> None:
    world = load_world(write(tmp_path))
    seen = 0
    while not world.done:
        for r in world.step():
            if isinstance(r, ContextRecord) and "nearest_robot_m" in r.values:
                xy = world.others.xy
                d = float(np.min(np.hypot(xy[:, 0] - world.pose[0], xy[:, 1] - world.pose[1])))
                assert r.values["nearest_robot_m"] == pytest.approx(d, abs=0.026)
                seen += 1
    assert seen >= 2


def test_compass_is_disturbed_near_robots(tmp_path: Path) -> None:
    p = write(tmp_path, SCENARIO.replace("duration_s: 6.0", "duration_s: 60.0"))
    world = load_world(p)
    rows = []
    while not world.done:
        for r in world.step():
            if r.type == "compass":
                xy = world.others.xy
                d = float(np.min(np.hypot(xy[:, 0] - world.pose[0], xy[:, 1] - world.pose[1])))
                err = math.degrees(abs(math.remainder(r.heading - world.pose[2], 2 * math.pi)))
                rows.append((d, err))
    a = np.array(rows)
    far = a[a[:, 0] > 1.5, 1]
    assert np.max(far) < 5.0  # 1 deg noise, no bias
    near = a[a[:, 0] < 0.8, 1]
    assert len(near) > 10
    assert np.max(near) > 10.0
    assert np.min(a[:, 0]) >= 0.5  # robots never overlap (radii 0.25 + 0.25)


def test_commands_stop_and_turn(tmp_path: Path) -> None:
    world = load_world(write(tmp_path))
    for _ in range(40):
        world.step()
    for _ in range(30):
        world.step(Command("stop"))
    before = world.pose.copy()
    for _ in range(10):
        world.step(Command("stop"))
    np.testing.assert_allclose(world.pose, before, atol=1e-12)
    for _ in range(30):
        world.step(Command("turn", turn_rate_rps=1.0))
    after = world.pose.copy()
    assert np.hypot(*(after[:2] - before[:2])) < 1e-9
    assert abs(math.remainder(after[2] - before[2], 2 * math.pi)) > 0.5
    while not world.done:
        world.step()
    with pytest.raises(RuntimeError, match="the scenario is over: no cycles left"):
        world.step()


def test_waypoints_behaviour(tmp_path: Path) -> None:
    text = SCENARIO.replace(
        "behaviour: {kind: random_play, margin_m: 0.3}",
        "behaviour:\n  kind: waypoints\n  loop: false\n  waypoints:\n"
        "    - {x: 1.0, y: 0.0}\n    - {x: 1.0, y: 1.0, heading_deg: 180}\n",
    ).replace("duration_s: 6.0", "duration_s: 15.0").replace("other_robots: {count: 3}\n", "")
    recs = list(simulate(write(tmp_path, text)))
    end = by_type(recs, "ground_truth")[-1].pose
    assert end.x == pytest.approx(1.0, abs=0.06)
    assert end.y == pytest.approx(1.0, abs=0.06)
    assert abs(math.remainder(end.theta - math.pi, 2 * math.pi)) < math.radians(3)


def test_laser_scenario_with_a_map_given_in_code() -> None:
    sc = Scenario.model_validate(
        {
            "name": "laser", "map": "unused.yaml", "duration_s": 1.0,
            "behaviour": {"kind": "random_play"},
            "sensors": {"laser": {"beams": 90, "range_sigma_m": 0.01}},
        }
    )
    recs = list(simulate(sc, seed=1, field_map=box_map()))
    scans = by_type(recs, "range_points")
    assert len(scans) == 11
    assert all(len(s.points) == 90 for s in scans)
    assert not by_type(recs, "compass")


def test_summary_file(tmp_path: Path) -> None:
    ev = "events:\n  - {kind: kidnap, t: 1.0}\n"
    summary = tmp_path / "sum.json"
    s = simulate_to_file(write(tmp_path, extra=ev), tmp_path / "log.jsonl", summary_path=summary)
    d = json.loads(summary.read_text())
    assert d["cycles"] == s.cycles == 181
    assert d["events"][0]["kind"] == "kidnap"
    assert d["events"][0]["t"] == pytest.approx(1.0)
    assert len(d["events"][0]["pose_after"]) == 3


def test_cli_module(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from fusion.commands import simulate as cmd

    parser = argparse.ArgumentParser()
    cmd.register(parser.add_subparsers())
    out = tmp_path / "log.jsonl"
    args = parser.parse_args(["simulate", str(write(tmp_path)), "--out", str(out), "--seed", "9"])
    assert args.run(args) == 0
    err = capsys.readouterr().err
    assert err.startswith("simulated test (seed 9): 181 cycles, 6.00 s, ")
    assert out.is_file()
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\n")
    args = parser.parse_args(["simulate", str(bad), "--out", str(out)])
    with pytest.raises(InputError) as exc:
        args.run(args)
    assert str(exc.value) == f"{bad}:1:1: map: missing key\n{bad}:1:1: duration_s: missing key\n" \
        f"{bad}:1:1: behaviour: missing key"
    args = parser.parse_args(["simulate", str(bad), "--out", str(out), "--seed", "-1"])
    with pytest.raises(UsageError, match=r"^--seed must be >= 0$"):
        args.run(args)
    assert main(["simulate", str(bad), "--out", str(out), "--seed", "-1"]) == 2
    assert capsys.readouterr().err == "fusion simulate: error: --seed must be >= 0\n"


SHIPPED = sorted(SCENARIOS.glob("*.yaml"))


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_scenarios_simulate(path: Path) -> None:
    world = load_world(path)
    recs: list[Record] = []
    for _ in range(60):
        recs.extend(world.step())
    assert len(by_type(recs, "ground_truth")) == 60
    assert all(isinstance(r, OdometryRecord | GroundTruthRecord) or r.t >= 0 for r in recs)
    assert by_type(recs, "range_points")
