"""The tracking floor: the oracle corrects the odometry's systematic error, takes the truth
at the cycle of each absolute sensor's record and keeps only the random error between them
(fusion.compare.floor)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from fusion.compare.floor import (
    FloorFit,
    FloorParams,
    FloorPlayback,
    floor_stats,
    tracking_floor,
)
from fusion.compare.metrics import (
    ErrorSeries,
    ErrorStats,
    Thresholds,
    Truth,
    error_series,
    error_stats,
    metrics_from_files,
)
from fusion.cycles import CycleBuilder
from fusion.geometry import compose, wrap_angle_array
from fusion.logio import read_cycles
from fusion.maps import load_map
from fusion.policies import make_policy
from fusion.replay import replay
from fusion.sim.families import draw
from fusion.sim.simulate import simulate_to_file
from fusion.types import (
    CompassRecord,
    Cycle,
    EventRecord,
    FloatArray,
    GroundTruthRecord,
    InitialPoseRecord,
    OdometryRecord,
    Pose,
    RangePointsRecord,
    Record,
)

DT = 1.0 / 30.0


def drive(cycles: int, seed: int = 0) -> FloatArray:
    """True per-cycle increments (N, 3) of a robot driving and turning (0.5 m/s forward, a
    slow sideways component, a turn rate that changes sign)."""
    rng = np.random.default_rng(seed)
    k = np.arange(cycles)
    return np.column_stack([
        np.full(cycles, 0.5 * DT) + 0.002 * rng.standard_normal(cycles) * DT,
        0.05 * DT * np.sin(k / 40.0),
        0.8 * DT * np.sin(k / 25.0),
    ])


def measure(true: FloatArray, trans_scale: float, rot_scale: float, drift_per_m: float,
            rot_sigma: float = 0.0, seed: int = 1) -> FloatArray:
    """Odometry increments of the robot file's model (``measured (dx, dy) = trans_scale *
    true``, ``measured dtheta = rot_scale * true dtheta + drift_per_m * true dx``) with
    white rotation noise of ``rot_sigma`` a cycle."""
    rng = np.random.default_rng(seed)
    return np.column_stack([
        trans_scale * true[:, 0], trans_scale * true[:, 1],
        rot_scale * true[:, 2] + drift_per_m * true[:, 0]
        + rot_sigma * rng.standard_normal(len(true)),
    ])


def chain(increments: FloatArray, start: FloatArray) -> FloatArray:
    poses = [start]
    for u in increments:
        poses.append(compose(poses[-1], u))
    return np.array(poses)


def log(true_inc: FloatArray, meas_inc: FloatArray, frame_every: int,
        events: tuple[float, ...] = (), jumps: dict[int, FloatArray] | None = None,
        compass_every: int = 0) -> list[Record]:
    """A log's records: odometry and ground truth every cycle, a range-points record every
    ``frame_every`` cycles (0: none) just before the cycle, a compass record every
    ``compass_every``, event records at ``events``; ``jumps`` displaces the truth (not the
    odometry) at a cycle."""
    truth = [np.array([1.0, -2.0, 0.3])]
    for i, u in enumerate(true_inc, start=1):
        p = compose(truth[-1], u)
        if jumps and i in jumps:
            p = compose(p, jumps[i])
        truth.append(p)
    odo = chain(meas_inc, np.array([5.0, 5.0, -1.0]))
    recs: list[Record] = []
    for i, (g, o) in enumerate(zip(truth, odo, strict=True)):
        t = i * DT
        if frame_every and i % frame_every == 0:
            recs.append(RangePointsRecord(t - 0.005, np.zeros((0, 2))))
        if compass_every and i % compass_every == 0:
            recs.append(CompassRecord(t - 0.005, 0.0))
        recs.extend(EventRecord(e, "crash") for e in events if t - DT < e <= t)
        recs.append(OdometryRecord(t, Pose.from_array(o)))
        recs.append(GroundTruthRecord(t, Pose.from_array(g)))
    return recs


def cycles_of(records: Sequence[Record]) -> list[Cycle]:
    """The records grouped into cycles by the log reader's rule."""
    builder = CycleBuilder()
    out: list[Cycle] = []
    for r in records:
        out.extend(builder.add(r))
    out.extend(builder.finish())
    return out


def scored(recs: list[Record], params: FloorParams | None = None,
           ) -> tuple[ErrorStats, FloorFit, ErrorSeries]:
    """The floor's statistics, its fit and its errors per cycle."""
    cycles = cycles_of(recs)
    traj, fit = tracking_floor(cycles, params or FloorParams())
    truth = Truth.from_records(r for r in recs if isinstance(r, GroundTruthRecord))
    es = error_series(traj, truth, 0.02)
    stats = floor_stats(cycles, params or FloorParams())
    # the shortcut scores the floor as a policy's estimates are scored
    assert stats == error_stats(es.pos, es.head, Thresholds())
    return stats, fit, es


def head_rmse(stats: ErrorStats) -> float:
    assert stats.head_rmse_deg is not None
    return stats.head_rmse_deg


@settings(max_examples=15, deadline=None)
@given(st.floats(0.9, 1.1), st.floats(0.9, 1.1), st.floats(-0.05, 0.05))
def test_the_systematic_error_is_fitted_and_taken_out(ts: float, rs: float,
                                                      drift: float) -> None:
    true = drive(600)
    stats, fit, _ = scored(log(true, measure(true, ts, rs, drift), frame_every=10))
    assert fit.trans_scale == pytest.approx(ts, rel=1e-6)
    assert fit.rot_scale == pytest.approx(rs, rel=1e-6)
    assert fit.drift_per_m == pytest.approx(drift, abs=1e-6)
    assert fit.increments == 600
    # 0.3 s between frames, every error corrected: nothing left
    assert (stats.pos_max_m or 1.0) < 1e-6
    assert (stats.head_max_deg or 1.0) < 1e-4


def test_without_enough_translation_the_odometry_is_not_corrected() -> None:
    # turning on the spot: nothing says how the translation is scaled, and the fit gives
    # no correction at all rather than a partial one
    true = np.column_stack([np.zeros(200), np.zeros(200), np.full(200, 0.02)])
    _, fit, _ = scored(log(true, measure(true, 1.0, 1.05, 0.0), frame_every=10))
    assert (fit.trans_scale, fit.rot_scale, fit.drift_per_m) == (1.0, 1.0, 0.0)
    # driving straight without a turn: the rotation scale stays neutral
    true = np.column_stack([np.full(200, 0.02), np.zeros(200), np.zeros(200)])
    _, fit, _ = scored(log(true, measure(true, 0.95, 1.1, 0.0), frame_every=10))
    assert fit.rot_scale == pytest.approx(1.0, abs=1e-12)
    assert fit.trans_scale == pytest.approx(0.95)
    assert fit.drift_per_m == pytest.approx(0.0, abs=1e-12)


def test_the_random_error_accumulates_between_frames_only() -> None:
    sigma, every = 0.002, 6
    true = drive(6000, seed=3)
    recs = log(true, measure(true, 1.02, 1.01, 0.0, rot_sigma=sigma, seed=4), every)
    stats, _, es = scored(recs)
    head = es.head
    # nothing at the cycles that take a frame
    assert np.all(head[::every] < 1e-12)
    assert np.all(head[1::every] > 0.0)
    # a random walk between them: j cycles after a frame the variance is j sigma^2, so
    # the RMSE over the cycles is sigma sqrt(mean(j)) = sigma sqrt((every - 1) / 2)
    expected = math.degrees(sigma * math.sqrt((every - 1) / 2))
    assert head_rmse(stats) == pytest.approx(expected, rel=0.08)
    # fewer frames, a higher floor
    sparse, _, _ = scored(log(true, measure(true, 1.02, 1.01, 0.0, rot_sigma=sigma,
                                            seed=4), 3 * every))
    assert head_rmse(sparse) > 1.5 * head_rmse(stats)


def test_every_absolute_sensor_reveals_the_pose_unless_left_out() -> None:
    true = drive(1200, seed=5)
    meas = measure(true, 1.0, 1.0, 0.0, rot_sigma=0.003, seed=6)
    laser, _, _ = scored(log(true, meas, 12))
    with_compass, _, _ = scored(log(true, meas, 12, compass_every=3))
    laser_only, _, _ = scored(log(true, meas, 12, compass_every=3),
                              FloorParams(revealing=frozenset({"range_points"})))
    assert head_rmse(with_compass) < 0.7 * head_rmse(laser)
    assert head_rmse(laser_only) == pytest.approx(head_rmse(laser), rel=1e-9)
    with pytest.raises(ValueError, match=r"^FloorParams.revealing: not a record type: "
                       r"range_point \(the log's types: initial_pose, odometry"):
        FloorParams(revealing=frozenset({"range_point"}))


def test_a_pose_given_to_the_robot_is_revealed_too() -> None:
    true = drive(300, seed=8)
    meas = measure(true, 1.0, 1.0, 0.0, rot_sigma=0.003, seed=9)
    recs = log(true, meas, 0)
    _, _, es_blind = scored(recs)
    # a referee places the robot at cycle 150: from there the oracle starts again
    at = recs.index(next(r for r in recs if isinstance(r, OdometryRecord)
                         and abs(r.t - 150 * DT) < 1e-9))
    recs.insert(at, InitialPoseRecord(150 * DT - 0.001, Pose(0.0, 0.0, 0.0)))
    _, _, es_placed = scored(recs)
    assert es_placed.head[150] < 1e-12
    assert es_blind.head[150] > 1e-3
    assert np.array_equal(es_placed.head[:150], es_blind.head[:150])


@pytest.mark.parametrize("cycles", [1, 3])
def test_a_push_is_not_taken_for_odometry_error(cycles: int) -> None:
    true = drive(900, seed=7)
    meas = measure(true, 1.03, 1.0, 0.0)
    # pushed over one cycle or spread over three, the event at its start only
    jump = {450 + k: np.array([0.8, -0.5, 1.0]) / cycles for k in range(cycles)}
    for at in (450 * DT - 0.01, 450 * DT):  # between two cycles, or at the first moved one
        _, fit, _ = scored(log(true, meas, 10, events=(at,), jumps=jump))
        assert fit.trans_scale == pytest.approx(1.03, rel=1e-6)
        assert fit.rot_scale == pytest.approx(1.0, abs=1e-6)
        assert fit.increments == 899


def test_only_the_cycles_the_replay_keeps_are_floored() -> None:
    true = drive(40, seed=2)
    recs = log(true, measure(true, 1.05, 1.0, 0.0), 5)
    # an odometry record that goes back in time is a bad line for the replay, and for
    # the floor; a cycle without ground truth is left out of it
    recs.insert(len(recs) - 10, OdometryRecord(0.5 * DT, Pose(9.0, 9.0, 0.0)))
    recs = [r for r in recs if not (isinstance(r, GroundTruthRecord)
                                    and abs(r.t - 20 * DT) < 1e-9)]
    traj, fit = tracking_floor(cycles_of(recs))
    assert len(traj) == 40  # 41 cycles, one without truth
    assert not np.any(np.isclose(traj.t, 20 * DT))
    assert fit.trans_scale == pytest.approx(1.05, rel=1e-6)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(-3.0, 3.0)),
                min_size=1, max_size=60))
def test_the_dead_reckoning_is_the_composition_of_the_increments(
        incs: list[tuple[float, float, float]]) -> None:
    # no frame after the first and exact odometry: the floor is the first true pose with
    # every increment composed onto it in turn, headings across +-pi included
    u = np.array(incs, dtype=np.float64)
    traj, _ = tracking_floor(cycles_of(log(u, u, 0)))
    want = chain(u, np.array([1.0, -2.0, 0.3]))
    assert np.allclose(traj.pose[:, :2], want[:, :2], atol=1e-9)
    assert np.all(np.abs(wrap_angle_array(traj.pose[:, 2] - want[:, 2])) < 1e-9)


def test_a_log_without_ground_truth_or_odometry_has_no_floor() -> None:
    true = drive(50)
    recs = [r for r in log(true, true, 5) if not isinstance(r, GroundTruthRecord)]
    traj, fit = tracking_floor(cycles_of(recs))
    assert len(traj) == 0
    assert fit.increments == 0
    traj, _ = tracking_floor(cycles_of([r for r in log(true, true, 5)
                                        if not isinstance(r, OdometryRecord)]))
    assert len(traj) == 0
    with pytest.raises(ValueError, match="an empty trajectory"):
        FloorPlayback(traj)


def test_the_engine_does_not_beat_the_floor_on_a_simulated_room(tmp_path: Path) -> None:
    # a room with a 5-Hz laser and a robot that turns: the odometry's random rotation
    # error between scans is most of the engine's heading error
    drawn = draw("room-laser", 4)
    map_path = tmp_path / "map.yaml"
    map_path.write_text(yaml.safe_dump(drawn.map_doc, sort_keys=False))
    field_map = load_map(map_path)
    log_path, est = tmp_path / "log.jsonl", tmp_path / "est.jsonl"
    simulate_to_file(drawn.scenario.model_copy(update={"duration_s": 15.0}), log_path,
                     field_map=field_map)
    replay(log_path, est, make_policy(None, field_map, None))
    engine = metrics_from_files(est, log_path).stats
    floor = floor_stats(read_cycles(log_path))
    assert floor.matched == engine.matched
    assert 0.0 < (floor.head_rmse_deg or 0.0) <= (engine.head_rmse_deg or 0.0)
    assert 0.0 < (floor.pos_rmse_m or 0.0) <= (engine.pos_rmse_m or 0.0)
    # most of it: the engine is within twice the floor in heading
    assert (engine.head_rmse_deg or 9.0) <= 2.0 * (floor.head_rmse_deg or 0.0)
