"""The tracking floor: the oracle corrects the odometry's systematic error, takes the truth
at each absolute sensor's record and keeps only the random error between them
(fusion.compare.floor)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from fusion.compare.floor import (
    FloorParams,
    FloorPlayback,
    OdometryFit,
    fit_odometry,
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
from fusion.geometry import compose
from fusion.logio import read_records
from fusion.maps import load_map
from fusion.policies import make_policy
from fusion.replay import replay
from fusion.sim.families import draw
from fusion.sim.simulate import simulate_to_file
from fusion.types import (
    CompassRecord,
    EventRecord,
    FloatArray,
    GroundTruthRecord,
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
    """A log: odometry and ground truth every cycle, a range-points record every
    ``frame_every`` cycles (0: none), a compass record every ``compass_every``, event
    records at ``events``; ``jumps`` displaces the truth (not the odometry) at a cycle."""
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
        recs.append(OdometryRecord(t, Pose.from_array(o)))
        recs.append(GroundTruthRecord(t, Pose.from_array(g)))
    recs.extend(EventRecord(t, "crash") for t in events)
    return recs


def scored(recs: list[Record], params: FloorParams | None = None,
           ) -> tuple[ErrorStats, OdometryFit, ErrorSeries]:
    """The floor's statistics, its fit and its errors per cycle."""
    traj, fit = tracking_floor(recs, params or FloorParams())
    truth = Truth.from_records(r for r in recs if isinstance(r, GroundTruthRecord))
    es = error_series(traj, truth, 0.02)
    stats = floor_stats(recs, params or FloorParams())
    # the shortcut scores the floor as a policy's estimates are scored
    assert stats == error_stats(es.pos, es.head, Thresholds())
    return stats, fit, es


def head_rmse(stats: ErrorStats) -> float:
    assert stats.head_rmse_deg is not None
    return stats.head_rmse_deg


@settings(max_examples=25, deadline=None)
@given(st.floats(0.9, 1.1), st.floats(0.9, 1.1), st.floats(-0.05, 0.05))
def test_the_fit_recovers_the_systematic_error(ts: float, rs: float, drift: float) -> None:
    true = drive(600)
    fit = fit_odometry(measure(true, ts, rs, drift), true)
    assert fit.kt == pytest.approx(1.0 / ts, rel=1e-9)
    assert fit.kr == pytest.approx(1.0 / rs, rel=1e-6)
    assert fit.kd == pytest.approx(-drift / (rs * ts), abs=1e-6)
    assert fit.increments == 600


def test_a_parameter_the_motion_leaves_open_stays_neutral() -> None:
    # turning on the spot: nothing says how the heading drifts per metre driven
    true = np.column_stack([np.zeros(200), np.zeros(200), np.full(200, 0.02)])
    fit = fit_odometry(measure(true, 1.0, 1.05, 0.0), true)
    assert fit.kr == pytest.approx(1.0 / 1.05)
    assert fit.kd == pytest.approx(0.0, abs=1e-12)
    assert fit.kt == 1.0
    # driving straight without a turn: nothing says how the rotation is scaled
    true = np.column_stack([np.full(200, 0.02), np.zeros(200), np.zeros(200)])
    fit = fit_odometry(measure(true, 0.95, 1.1, 0.0), true)
    assert fit.kr == pytest.approx(1.0, abs=1e-12)
    assert fit.kt == pytest.approx(1.0 / 0.95)
    assert fit.kd == pytest.approx(0.0, abs=1e-12)


def test_systematic_error_alone_leaves_no_floor() -> None:
    true = drive(900)
    stats, _, _ = scored(log(true, measure(true, 1.04, 0.97, 0.02), frame_every=10))
    # 4 % scale, 3 % rotation scale and a drift, 0.3 s between frames: all corrected
    assert (stats.pos_max_m or 1.0) < 1e-9
    assert (stats.head_max_deg or 1.0) < 1e-7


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
                                   FloorParams(sensors=frozenset({"range_points"})))
    assert head_rmse(with_compass) < 0.7 * head_rmse(laser)
    assert head_rmse(laser_only) == pytest.approx(head_rmse(laser), rel=1e-9)


def test_a_displacement_is_not_taken_for_odometry_error() -> None:
    true = drive(900, seed=7)
    meas = measure(true, 1.03, 1.0, 0.0)
    jump = {450: np.array([0.8, -0.5, 1.0])}
    # an event between two cycles, or at the cycle whose pose the jump moved
    for at in (450 * DT - 0.01, 450 * DT):
        _, fit, _ = scored(log(true, meas, 10, events=(at,), jumps=jump))
        assert fit.kt == pytest.approx(1.0 / 1.03, rel=1e-9)
        assert fit.kr == pytest.approx(1.0, abs=1e-9)
        assert fit.increments == 899
    # unflagged by an event, the jump spoils the fit
    _, spoilt, _ = scored(log(true, meas, 10, jumps=jump))
    assert abs(spoilt.kt - 1.0 / 1.03) > 1e-3


def test_a_log_without_ground_truth_or_odometry_has_no_floor() -> None:
    true = drive(50)
    recs = [r for r in log(true, true, 5) if not isinstance(r, GroundTruthRecord)]
    traj, fit = tracking_floor(recs)
    assert len(traj) == 0
    assert fit.increments == 0
    traj, _ = tracking_floor([r for r in log(true, true, 5)
                              if not isinstance(r, OdometryRecord)])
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
    floor = floor_stats(list(read_records(log_path)))
    assert floor.matched == engine.matched
    assert 0.0 < (floor.head_rmse_deg or 0.0) <= (engine.head_rmse_deg or 0.0)
    assert 0.0 < (floor.pos_rmse_m or 0.0) <= (engine.pos_rmse_m or 0.0)
    # most of it: the engine is within twice the floor in heading
    assert (engine.head_rmse_deg or 9.0) <= 2.0 * (floor.head_rmse_deg or 0.0)
