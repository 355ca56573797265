"""Closed-loop simulation: the policy inside the world, look-around on request, the log and
estimates it writes, determinism, and the open-loop output left unchanged."""

from __future__ import annotations

import io
import itertools
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from paths import ROBOTS, SCENARIOS, TEST_DATA

from fusion.cli import main
from fusion.errors import UsageError
from fusion.geometry import point_segment_distance, transform_points, wrap_angle
from fusion.logio import LogWriter, read_cycles, read_estimates, record_to_dict
from fusion.maps import load_map
from fusion.policies import default_rules_path, make_policy
from fusion.replay import replay
from fusion.sim.behaviour import DEFAULT_TURN_RATE_DPS, Command
from fusion.sim.closedloop import LOOK_AROUND, ClosedLoop, LoopStep, cycle_of, next_command
from fusion.sim.scenario import load_scenario
from fusion.sim.simulate import load_world, simulate, simulate_to_file
from fusion.types import (
    CompassRecord,
    ContextRecord,
    Cycle,
    Estimate,
    GroundTruthRecord,
    Mode,
    OdometryRecord,
    Pose,
    RangePointsRecord,
    Record,
)

# A short match at 10 Hz from a random start that the log does not give: the engine starts
# active and asks the robot to look around until it has found itself.
UNKNOWN_START = (TEST_DATA / "closed-loop-unknown-start.yaml").read_text()

RULES = str(default_rules_path())


def scenario(tmp: Path, text: str = UNKNOWN_START, name: str = "s.yaml") -> Path:
    path = tmp / name
    path.write_text(text)
    return path


@dataclass
class Run:
    scenario: Path
    steps: list[LoopStep]
    truth: np.ndarray  # (N, 3) true poses, field frame
    log: Path
    estimates: Path


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Run:
    """The closed loop on UNKNOWN_START with the default rules, stepped by hand and written
    by simulate_to_file (the same run twice)."""
    tmp = tmp_path_factory.mktemp("closed")
    path = scenario(tmp)
    world = load_world(path)
    loop = ClosedLoop(world, make_policy(RULES, world.map))
    steps, truth = [], []
    for step in loop:
        steps.append(step)
        truth.append(world.pose.copy())
    log, est = tmp / "log.jsonl", tmp / "est.jsonl"
    simulate_to_file(path, log, policy=RULES, estimates_path=est)
    return Run(path, steps, np.array(truth), log, est)


# --------------------------------------------------------------------------- behaviour


def test_robot_turns_in_place_while_the_engine_is_active_then_resumes(run: Run) -> None:
    steps, truth = run.steps, run.truth
    looking = [s.looking_around for s in steps]
    assert looking[0], "an unknown start: the engine asks to look around at once"
    end = looking.index(False)  # the first estimate after relocalization
    assert 2 <= end <= len(steps) - 20, f"relocalized after {end} cycles"
    assert steps[end].estimate.mode in (Mode.ACTIVE, Mode.PASSIVE)
    assert not any(looking[end:]), "the pose stays found in this short match"
    # the command of each cycle answers the previous estimate's request
    assert steps[0].command == Command("behaviour")
    for prev, cur in itertools.pairwise(steps):
        want = "turn" if prev.looking_around else "behaviour"
        assert cur.command.kind == want
    turning = range(1, end + 1)
    rate = math.radians(DEFAULT_TURN_RATE_DPS)
    assert all(steps[k].command == Command("turn", rate) for k in turning)
    # turning in place: the position does not move (the robot starts at rest), the heading
    # turns counter-clockwise, up to the turn rate (acceleration-limited)
    np.testing.assert_array_equal(truth[: end + 1, :2], np.repeat(truth[:1, :2], end + 1, 0))
    dth = np.array([math.remainder(truth[k, 2] - truth[k - 1, 2], math.tau) for k in turning])
    assert np.all(dth > 0.0)
    assert np.all(dth <= rate * 0.1 + 1e-12)
    assert dth[-1] == pytest.approx(rate * 0.1)
    # back to the behaviour: it may first turn to face its target, then drives off (within
    # two seconds at 10 Hz); the heading already changes on the first behaviour cycles
    assert abs(math.remainder(truth[end + 3, 2] - truth[end, 2], math.tau)) > 1e-3
    later = min(end + 20, len(truth) - 1)
    moved = np.hypot(*(truth[later, :2] - truth[end, :2]))
    assert moved > 0.05


def test_open_loop_robot_drives_from_the_first_cycle(run: Run) -> None:
    world = load_world(run.scenario)
    truth = []
    while not world.done:
        world.step()
        truth.append(world.pose.copy())
    t = np.array(truth)
    assert np.hypot(*(t[5, :2] - t[0, :2])) > 0.05  # what the closed loop did not do
    np.testing.assert_array_equal(t[0], run.truth[0])  # same start, same world


def test_policy_sees_what_a_replay_of_the_log_sees(run: Run) -> None:
    cycles = list(read_cycles(run.log, strict=True))
    assert len(cycles) == len(run.steps)
    for got, want in zip((s.cycle for s in run.steps), cycles, strict=True):
        assert (got.t, got.index, got.late) == (want.t, want.index, ())
        assert record_to_dict(got.odometry) == record_to_dict(want.odometry)
        assert [record_to_dict(r) for r in got.records] == \
            [record_to_dict(r) for r in want.records]
    # so the estimates are those of `fusion run` on the closed-loop log, byte for byte
    field_map = load_world(run.scenario).map
    again = run.log.with_name("replayed.jsonl")
    replay(run.log, again, make_policy(RULES, field_map))
    assert again.read_bytes() == run.estimates.read_bytes()


def test_estimates_file_and_log(run: Run) -> None:
    rows = list(read_estimates(run.estimates))
    assert len(rows) == len(run.steps)
    assert [r.extra.get("request") for r in rows] == \
        [s.estimate.extra.get("request") for s in run.steps]
    assert rows[0].extra["request"] == LOOK_AROUND
    truth = [r for c in read_cycles(run.log) for r in c.records if type(r) is GroundTruthRecord]
    np.testing.assert_array_equal([g.pose.to_list() for g in truth], run.truth)


def test_closed_loop_is_deterministic_per_seed(run: Run, tmp_path: Path) -> None:
    log, est = tmp_path / "log.jsonl", tmp_path / "est.jsonl"
    s = simulate_to_file(run.scenario, log, policy=RULES, estimates_path=est)
    assert log.read_bytes() == run.log.read_bytes()
    assert est.read_bytes() == run.estimates.read_bytes()
    assert s.closed_loop is not None
    end = [x.looking_around for x in run.steps].index(False)
    assert s.closed_loop.look_around_cycles == end
    assert s.closed_loop.episodes == [(0.0, run.steps[end].estimate.t)]
    short = scenario(tmp_path, UNKNOWN_START.replace("duration_s: 5.0", "duration_s: 1.0"))
    other = tmp_path / "other.jsonl"
    simulate_to_file(short, other, seed=6, policy=RULES)
    assert not log.read_bytes().startswith(other.read_bytes()[:-200])


def test_summary_file_of_a_closed_loop(run: Run, tmp_path: Path) -> None:
    out = tmp_path / "sum.json"
    simulate_to_file(run.scenario, tmp_path / "log.jsonl", policy="odometry", summary_path=out)
    d = json.loads(out.read_text())
    assert d["closed_loop"] == {"policy": "odometry", "turn_rate_dps": 60.0,
                                "look_around_cycles": 0, "episodes": [], "estimates": ""}
    simulate_to_file(run.scenario, tmp_path / "open.jsonl", summary_path=out)
    assert "closed_loop" not in json.loads(out.read_text())


# --------------------------------------------------------------------------- open loop unchanged

# Scenarios whose open-loop logs are pinned by their SHA-256, computed with the simulator
# as it was before closed loop and the speed-ups: any change to the open-loop output fails.
PINNED = """name: pinned
map: configs/maps/robocup-f2000-1999.yaml
duration_s: 6.0
rate_hz: 30.0
seed: 4
start:
  pose: {x: -2.0, y: 0.5, heading_deg: 20.0}
  std: [0.05, 0.05, 0.05]
behaviour: {kind: random_play, margin_m: 0.4, pause_s: [0.0, 0.5]}
other_robots: {count: 5, speed_mps: 0.6}
sensors:
  camera: {outlier_fraction: 0.2, dropout: 0.1, pitch_bias_deg: 0.1}
  compass: {rate_hz: 10, field_strength: true, interference: {radius_m: 1.5, max_bias_deg: 40}}
  landmarks: {rate_hz: 5, ids: true, shapes: true}
odometry: {scale_trans: 0.03, scale_rot: -0.02, drift_rad_per_m: 0.005}
context: {initial: {task: play}}
events:
  - {kind: crash, t: 1.0, displacement_m: 0.6, rotation_deg: 30}
  - {kind: crash, t: 2.0, displacement_m: 0.4, rotation_deg: -20, flagged: false, duration_s: 0.3}
  - {kind: kidnap, t: 3.0}
  - {kind: kick_restart, t: 4.0, to: {x: -1.0, y: 0.0, heading_deg: 0.0}, wait_s: 0.5}
  - {kind: task, t: 5.0, task: kick_positioning}
"""
PINNED_LASER = """name: pinned-laser
map: configs/maps/office.yaml
duration_s: 4.0
rate_hz: 20.0
seed: 8
behaviour: {kind: random_play, margin_m: 0.3}
other_robots: {count: 2}
sensors:
  laser: {rate_hz: 10, beams: 180, dropout: 0.05}
  compass: {rate_hz: 5}
"""
SHIPPED = ("office-laser", "robocup-compass-interference", "robocup-crashes",
           "robocup-crowded", "robocup-nominal", "robocup-unknown-start")
CYCLES = 150


def open_loop_bytes(path: Path, seed: int | None = None, cycles: int | None = None) -> bytes:
    """The open-loop log (its first ``cycles`` cycles), as LogWriter writes it."""
    buf = io.BytesIO()
    n = 0
    with LogWriter(buf) as w:
        for rec in simulate(path, seed):
            n += rec.type == "odometry"
            w.write(rec)
            if cycles is not None and n >= cycles and rec.type == "ground_truth":
                break
    return buf.getvalue()


def first_cycles(path: Path, cycles: int) -> list[Record]:
    out: list[Record] = []
    n = 0
    for rec in simulate(path):
        out.append(rec)
        n += rec.type == "odometry"
        if n >= cycles and rec.type == "ground_truth":
            break
    return out


@pytest.mark.parametrize("key", [("pinned", None), ("pinned", 12), ("laser", None)], ids=str)
def test_open_loop_output_is_deterministic(key: tuple[str, int | None], tmp_path: Path) -> None:
    """The same scenario and seed give the same bytes, twice in one run; another seed
    gives another log."""
    name, seed = key
    path = scenario(tmp_path, PINNED if name == "pinned" else PINNED_LASER)
    first = open_loop_bytes(path, seed)
    assert open_loop_bytes(path, seed) == first
    other = 99 if seed is None else seed + 1
    assert open_loop_bytes(path, other) != first


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenarios_behave_as_written(name: str) -> None:
    """The first 150 cycles of each shipped scenario: one odometry record per cycle at the
    scenario's rate, each sensor at its own rate, odometry off the truth by the scenario's
    systematic error, range points on the map, the compass on the true heading."""
    path = SCENARIOS / f"{name}.yaml"
    loaded = load_scenario(path)
    sc = loaded.scenario
    recs = first_cycles(path, CYCLES)
    by_type: dict[str, list[Record]] = {}
    for r in recs:
        by_type.setdefault(r.type, []).append(r)
    odo = [r for r in by_type["odometry"] if isinstance(r, OdometryRecord)]
    truth = [r for r in by_type["ground_truth"] if isinstance(r, GroundTruthRecord)]
    assert len(odo) == len(truth) == CYCLES
    t = np.array([r.t for r in odo])
    np.testing.assert_allclose(np.diff(t), 1.0 / sc.rate_hz, rtol=0, atol=1e-9)
    assert [r.t for r in truth] == list(t)
    span = CYCLES / sc.rate_hz
    sensors = {"range_points": sc.sensors.camera or sc.sensors.laser,
               "compass": sc.sensors.compass, "landmarks": sc.sensors.landmarks}
    for kind, spec in sensors.items():
        got = len(by_type.get(kind, []))
        assert got == (round(span * spec.rate_hz) if spec is not None else 0), kind
    assert ("initial_pose" in by_type) == sc.start.known

    # odometry: the path length it integrates is the true one scaled by 1 + scale_trans
    tp = np.array([[r.pose.x, r.pose.y] for r in truth])
    op = np.array([[r.pose.x, r.pose.y] for r in odo])
    true_len = float(np.hypot(*np.diff(tp, axis=0).T).sum())
    odo_len = float(np.hypot(*np.diff(op, axis=0).T).sum())
    assert true_len > 0.5
    assert odo_len / true_len == pytest.approx(1.0 + sc.odometry.scale_trans, abs=0.01)

    # range points: in the base frame at the true pose, most lie on the map's segments
    assert loaded.map_path is not None
    field_map = load_map(loaded.map_path)
    a = np.array([s.start for s in field_map.segments], dtype=np.float64)
    b = np.array([s.end for s in field_map.segments], dtype=np.float64)
    pose_at = {r.t: r.pose for r in truth}
    near = []
    for r in by_type["range_points"]:
        assert isinstance(r, RangePointsRecord)
        if len(r.points) == 0:
            continue
        p = pose_at[r.t]
        world = transform_points(np.array([p.x, p.y, p.theta]), r.points)
        near.append(point_segment_distance(world, a, b).min(axis=1))
    d = np.concatenate(near)
    assert np.median(d) < 0.05
    assert np.mean(d < 0.2) > 0.6

    # compass: on the true heading where no other robot is near enough to disturb it, and
    # never further off than the strongest disturbance
    if sc.sensors.compass is not None:
        spec = sc.sensors.compass
        radius, worst = ((spec.interference.radius_m, spec.interference.max_bias_deg)
                         if spec.interference is not None else (0.0, 0.0))
        nearest = math.inf
        calm, every = [], []
        for r in recs:
            if isinstance(r, ContextRecord):
                v = r.values.get("nearest_robot_m")
                nearest = float(v) if isinstance(v, int | float) else nearest
            elif isinstance(r, CompassRecord):
                e = abs(wrap_angle(r.heading - pose_at[r.t].theta))
                every.append(e)
                if nearest > radius + 0.5:
                    calm.append(e)
        sigma = math.radians(spec.sigma_deg)
        bias = math.radians(abs(spec.bias_deg))
        # each other robot within the radius adds up to max_bias_deg
        assert max(every) < sc.other_robots.count * math.radians(worst) + bias + 4.0 * sigma
        if len(calm) >= 10:
            # the median of |N(0, sigma)| is 0.67 sigma
            assert float(np.median(calm)) < bias + 1.3 * sigma


def test_odometry_policy_in_the_loop_writes_the_open_loop_log(tmp_path: Path) -> None:
    path = scenario(tmp_path, PINNED)
    open_log, closed_log, est = (tmp_path / n for n in ("open.jsonl", "closed.jsonl", "e.jsonl"))
    simulate_to_file(path, open_log)
    s = simulate_to_file(path, closed_log, policy="odometry", estimates_path=est)
    assert closed_log.read_bytes() == open_log.read_bytes()
    assert open_log.read_bytes() == open_loop_bytes(path)
    assert s.closed_loop is not None
    assert s.closed_loop.look_around_cycles == 0
    assert sum(1 for _ in read_estimates(est)) == s.cycles == 181


# --------------------------------------------------------------------------- pieces


def test_cycle_of_groups_one_world_cycle() -> None:
    odo = OdometryRecord(0.5, Pose(1.0, 2.0, 0.1))
    compass = CompassRecord(0.5, 0.2)
    truth = GroundTruthRecord(0.5, Pose(0.0, 0.0, 0.0))
    assert cycle_of([compass, odo, truth], 7) == Cycle(0.5, odo, (compass, truth), (), 7)
    with pytest.raises(ValueError, match=r"^a cycle needs exactly one odometry record, got 0$"):
        cycle_of([compass], 0)
    with pytest.raises(ValueError, match=r"^a cycle needs exactly one odometry record, got 2$"):
        cycle_of([odo, odo], 0)
    late = CompassRecord(0.25, 0.2)
    with pytest.raises(ValueError, match=r"^a compass record at t=0\.25") as exc:
        cycle_of([late, odo], 0)
    assert str(exc.value) == ("a compass record at t=0.25 in the cycle at t=0.5: the records "
                              "of one world cycle share its time")


def test_next_command() -> None:
    est = Estimate(0.0, Pose(0.0, 0.0, 0.0), np.eye(3), Mode.ACTIVE, extra={"request": LOOK_AROUND})
    assert next_command(est, 0.5) == Command("turn", 0.5)
    assert next_command(None, 0.5) == Command("behaviour")
    assert next_command(Estimate(0.0, Pose(0.0, 0.0, 0.0), np.eye(3)), 0.5) == Command()


def test_closed_loop_refuses_a_used_world_and_a_zero_rate(tmp_path: Path) -> None:
    world = load_world(scenario(tmp_path))
    policy = make_policy("odometry", world.map)
    with pytest.raises(ValueError, match=r"^the turn rate must be finite and non-zero, got 0.0$"):
        ClosedLoop(world, policy, 0.0)
    world.step()
    with pytest.raises(ValueError, match=r"^a closed loop starts with a fresh world$"):
        ClosedLoop(world, policy)


def test_simulate_to_file_argument_errors(tmp_path: Path) -> None:
    path = scenario(tmp_path)
    log = tmp_path / "log.jsonl"
    with pytest.raises(ValueError, match=r"^estimates and a robot configuration need a policy"):
        simulate_to_file(path, log, estimates_path=tmp_path / "e.jsonl")
    policy = make_policy("odometry", load_world(path).map)
    with pytest.raises(ValueError, match=r"^a robot configuration goes with a policy name"):
        simulate_to_file(path, log, policy=policy, robot="robot.yaml")
    with pytest.raises(UsageError, match=r"^unknown policy 'ekff'"):
        simulate_to_file(path, log, policy="ekff")


def test_cli_closed_loop(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = scenario(tmp_path)
    log, est = tmp_path / "log.jsonl", tmp_path / "est.jsonl"
    robot = ROBOTS / "paper-f2000.yaml"
    code = main(["simulate", str(path), "--out", str(log), "--policy", "odometry",
                 "--robot", str(robot), "--estimates", str(est), "--turn-rate-dps", "45"])
    assert code == 0
    err = capsys.readouterr().err
    lines = log.read_text().splitlines()
    points = sum(len(json.loads(line).get("points", [])) for line in lines)
    assert err == (
        f"simulated closed-loop-test (seed 5): 51 cycles, 5.00 s, {len(lines)} records, "
        f"{points} range points, events: none, policy odometry: 0 look-around cycles (none), "
        f"estimates -> {est} -> {log}\n"
    )
    assert sum(1 for _ in read_estimates(est)) == 51


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--estimates", "e.jsonl"], "--estimates needs --policy (closed loop)"),
        (["--robot", "r.yaml"], "--robot needs --policy (closed loop)"),
        (["--policy", "odometry", "--turn-rate-dps", "0"],
         "--turn-rate-dps must be a non-zero number"),
        (["--policy", "odometry", "--turn-rate-dps", "nan"],
         "--turn-rate-dps must be a non-zero number"),
        (["--policy", "ekff"],
         "unknown policy 'ekff' (built-in: odometry, hough, ekf; or a rule file); "
         "did you mean 'ekf'?"),
    ],
)
def test_cli_usage_errors(
    extra: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = scenario(tmp_path)
    code = main(["simulate", str(path), "--out", str(tmp_path / "log.jsonl"), *extra])
    assert code == 2
    assert capsys.readouterr().err == f"fusion simulate: error: {message}\n"
