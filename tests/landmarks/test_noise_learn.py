"""The landmark observations' noise learnt from their residuals at other localizers' fixes."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from pydantic import ValidationError

from fusion.geometry import compose, inverse, transform_points
from fusion.logio import read_cycles
from fusion.maps import load_map
from fusion.policies import build_engine
from fusion.robot import load_robot
from fusion.sim.families import draw
from fusion.sim.simulate import simulate_to_file
from fusion.types import (
    Cycle,
    Estimate,
    FieldMap,
    Landmark,
    LandmarkObservation,
    LandmarksRecord,
    OdometryRecord,
    Pose,
    Segment,
)
from localizers.base import LocalizerInput
from localizers.landmarks import LandmarksConfig, LandmarksLocalizer
from localizers.landmarks.noise_learn import LandmarksLearnConfig, LandmarksNoise

FIELD = FieldMap(
    "f2000",
    (Segment("s", "wall", (-4.5, -2.5), (4.5, -2.5)),),
    (
        Landmark("goal_yellow_left", "goal_post", (4.5, 1.0), "yellow"),
        Landmark("goal_yellow_right", "goal_post", (4.5, -1.0), "yellow"),
        Landmark("goal_blue_left", "goal_post", (-4.5, 1.0), "blue"),
        Landmark("goal_blue_right", "goal_post", (-4.5, -1.0), "blue"),
    ),
)
REF_COV = np.diag([1e-4, 1e-4, math.radians(0.3) ** 2])


def noise(config: LandmarksLearnConfig | None = None) -> LandmarksNoise:
    return LandmarksNoise(config or LandmarksLearnConfig(), math.radians(1.5), 0.08)


def test_the_spread_times_the_inflation() -> None:
    rng = np.random.default_rng(1)
    learnt = noise()
    for _ in range(100):
        learnt.observe(np.radians(2.0 * rng.standard_normal(3)), 0.1 * rng.standard_normal(3))
    state = learnt.state()
    # 300 samples of each: a median absolute deviation's error is about 7 %
    assert state.bearing_sigma_deg == pytest.approx(1.5 * 2.0, rel=0.2)
    assert state.range_sigma_rel == pytest.approx(1.5 * 0.1, rel=0.2)
    assert (state.bearing_samples, state.range_samples) == (300, 300)


def test_wrong_pairings_are_trimmed() -> None:
    rng = np.random.default_rng(2)
    clean, dirty = noise(), noise()
    for k in range(100):
        b = np.radians(1.0 * rng.standard_normal(3))
        clean.observe(b, np.zeros(0))
        if k % 5 == 0:  # one observation in fifteen taken for another landmark
            b[0] += math.radians(40.0)
        dirty.observe(b, np.zeros(0))
    assert dirty.state().bearing_sigma_deg == pytest.approx(
        clean.state().bearing_sigma_deg, rel=0.1)


def test_before_min_samples_and_disabled_the_robot_files_figures() -> None:
    learnt = noise(LandmarksLearnConfig(min_samples=40))
    learnt.observe(np.radians(np.full(39, 5.0)), np.full(39, 0.3))
    assert learnt.state()[:2] == pytest.approx((1.5, 0.08))
    assert learnt.observe(np.radians(np.full(1, 5.0)), np.zeros(0)) is True
    assert learnt.state().bearing_sigma_deg != pytest.approx(1.5)
    off = noise(LandmarksLearnConfig(enabled=False))
    assert off.observe(np.radians(np.full(100, 5.0)), np.full(100, 0.3)) is False
    assert off.state()[:2] == pytest.approx((1.5, 0.08))
    assert off.state()[2:] == (0, 0)
    learnt.reset()
    assert learnt.state()[:2] == pytest.approx((1.5, 0.08))
    assert learnt.state()[2:] == (0, 0)


def test_bounded() -> None:
    wide = noise()
    rng = np.random.default_rng(3)
    wide.observe(np.radians(30.0 * rng.standard_normal(200)), 3.0 * rng.standard_normal(200))
    assert wide.state()[:2] == pytest.approx((10.0, 0.5))
    exact = noise()
    exact.observe(np.zeros(200), np.zeros(200))
    assert exact.state()[:2] == pytest.approx((0.3, 0.01))
    with pytest.raises(ValidationError, match="min_samples must not exceed memory"):
        LandmarksLearnConfig(memory=20, min_samples=30)
    with pytest.raises(ValidationError, match="bearing_min_deg must not exceed"):
        LandmarksLearnConfig(bearing_min_deg=5.0, bearing_max_deg=2.0)


def test_non_finite_residuals_are_left_out() -> None:
    learnt = noise()
    assert learnt.observe(np.array([math.nan, math.inf]), np.array([math.nan])) is False
    assert learnt.state()[2:] == (0, 0)


# --------------------------------------------------------------- through the localizer

def cycle(t: float, obs: list[LandmarkObservation]) -> LocalizerInput:
    records = (LandmarksRecord(t, tuple(obs)),) if obs else ()
    prior = Estimate(t, Pose(0.0, 0.0, 0.0), np.eye(3) * 1e-2)
    return LocalizerInput(Cycle(t, OdometryRecord(t, Pose(0.0, 0.0, 0.0)), records), prior,
                          "track", lambda _t: np.zeros(3))


def observed(pose: np.ndarray, bearing_noise: float, rel_noise: float,
             rng: np.random.Generator) -> list[LandmarkObservation]:
    """The four posts of ``FIELD`` seen from ``pose``, by colour only."""
    P = np.array([lm.position for lm in FIELD.landmarks])
    loc = transform_points(inverse(pose), P)
    b = np.arctan2(loc[:, 1], loc[:, 0]) + np.radians(bearing_noise) * rng.standard_normal(4)
    r = np.hypot(loc[:, 0], loc[:, 1]) * (1.0 + rel_noise * rng.standard_normal(4))
    return [LandmarkObservation("goal_post", float(b[k]), float(r[k]), None, lm.color)
            for k, lm in enumerate(FIELD.landmarks)]


def test_the_localizer_learns_at_each_reference_and_triangulates_with_it() -> None:
    loc = LandmarksLocalizer("landmarks", LandmarksConfig(), FIELD)
    rng = np.random.default_rng(4)
    pose = np.array([0.5, 0.3, 0.2])
    for k in range(100):
        rep = loc.update(cycle(0.1 * k, observed(pose, 3.0, 0.15, rng)))
        loc.pose_reference(0.1 * k, pose, REF_COV)
    state = loc.noise.state()
    assert state.bearing_sigma_deg == pytest.approx(4.5, rel=0.2)
    assert state.range_sigma_rel == pytest.approx(0.225, rel=0.2)
    # the figures in use, the report's, follow the learnt ones to a per cent
    rep = loc.update(cycle(10.0, observed(pose, 3.0, 0.15, rng)))
    assert rep.quality["bearing_sigma_deg"] == pytest.approx(state.bearing_sigma_deg,
                                                             rel=0.0101)
    assert rep.quality["range_sigma_rel"] == pytest.approx(state.range_sigma_rel, rel=0.0101)
    # once learnt, one record in four is learnt from
    assert state.bearing_samples < 4 * 100
    # the robot file's config is left as it is
    assert loc.config.bearing_sigma_deg == 1.5
    loc.reset()
    assert loc.noise.state()[2:] == (0, 0)
    assert loc.update(cycle(11.0, [])).quality["bearing_sigma_deg"] == 1.5


def test_only_the_cycles_own_record_and_only_landmarks_it_may_be() -> None:
    loc = LandmarksLocalizer("landmarks", LandmarksConfig(), FIELD)
    rng = np.random.default_rng(5)
    pose = np.array([0.5, 0.3, 0.2])
    loc.update(cycle(0.9, observed(pose, 1.0, 0.05, rng)))
    loc.pose_reference(0.95, pose, REF_COV)  # another cycle's reference
    loc.update(cycle(1.0, observed(pose, 1.0, 0.05, rng)))
    loc.update(cycle(1.1, []))  # a cycle without a record: nothing waits
    loc.pose_reference(1.0, pose, REF_COV)
    loc.pose_reference(1.1, pose, REF_COV)
    assert loc.noise.state()[2:] == (0, 0)
    loc.update(cycle(2.0, observed(pose, 1.0, 0.05, rng)))
    loc.pose_reference(2.0, pose, REF_COV)
    assert loc.noise.state()[2:] == (4, 4)
    # a red post (no such colour in the map), and a yellow one far from any yellow post
    odd = [LandmarkObservation("goal_post", 0.0, 4.0, None, "red"),
           LandmarkObservation("goal_post", math.pi, 4.0, None, "yellow")]
    loc.update(cycle(3.0, odd))
    loc.pose_reference(3.0, pose, REF_COV)
    assert loc.noise.state()[2:] == (4, 4)


def test_the_engine_learns_noisy_landmarks(tmp_path: Path) -> None:
    """A drawn ``field`` world whose landmark detector is twice as noisy in bearing as the
    robot file says (3 deg against 1.5) learns about 1.5 times the truth."""
    drawn = draw("field", 9)
    sc = drawn.scenario
    assert sc.sensors.landmarks is not None
    sensors = sc.sensors.model_copy(update={"landmarks": sc.sensors.landmarks.model_copy(
        update={"bearing_sigma_deg": 3.0})})
    map_path = tmp_path / "map.yaml"
    map_path.write_text(yaml.safe_dump(drawn.map_doc, sort_keys=False))
    field_map = load_map(map_path)
    log = tmp_path / "log.jsonl"
    simulate_to_file(sc.model_copy(update={"sensors": sensors, "duration_s": 30.0}), log,
                     field_map=field_map)
    engine = build_engine(None, field_map, load_robot(
        Path(__file__).resolve().parents[2] / "configs" / "robots" / "paper-f2000.yaml"))
    engine.reset()
    for c in read_cycles(log):
        engine.step(c)
    loc = engine.localizers["landmarks"]
    assert isinstance(loc, LandmarksLocalizer)
    state = loc.noise.state()
    assert state.bearing_samples >= 40
    assert 3.5 < state.bearing_sigma_deg < 6.0


def test_a_record_older_than_the_cycle_is_judged_at_its_own_time() -> None:
    """The record was taken 0.1 s before the cycle, the robot turning and driving since:
    the reference (at the cycle) is brought back to the record's time, where exact
    observations leave no residual (the noise goes to its floor)."""
    loc = LandmarksLocalizer("landmarks", LandmarksConfig(), FIELD)
    motion = np.array([0.08, 0.01, 0.3])  # base(t_obs)_T_base(t)
    at_cycle = np.array([0.5, 0.3, 0.2])
    at_record = compose(at_cycle, inverse(motion))
    rng = np.random.default_rng(6)
    for k in range(20):
        t = 0.1 * k + 0.1
        records = (LandmarksRecord(t - 0.1, tuple(observed(at_record, 0.0, 0.0, rng))),)
        inp = LocalizerInput(Cycle(t, OdometryRecord(t, Pose(0.0, 0.0, 0.0)), records),
                             Estimate(t, Pose.from_array(at_cycle), np.eye(3) * 1e-2),
                             "track", lambda _t: motion)
        loc.update(inp)
        loc.pose_reference(t, at_cycle, REF_COV)
    state = loc.noise.state()
    assert state.bearing_samples >= 40
    assert state.bearing_sigma_deg == pytest.approx(0.3)
    assert state.range_sigma_rel == pytest.approx(0.01)


def test_more_samples_than_the_memory_at_once_keep_the_last() -> None:
    learnt = noise(LandmarksLearnConfig(memory=10, min_samples=5))
    learnt.observe(np.radians(np.r_[np.full(15, 50.0), np.linspace(-1.0, 1.0, 10)]),
                   np.zeros(0))
    assert learnt.state().bearing_sigma_deg < 5.0  # the 50s were dropped


def test_track_mode_associates_at_the_records_time() -> None:
    """A record taken while the robot turned 0.4 rad before the cycle: the prior (at the
    cycle) is brought back to the record's time before the association, and the fix is
    the cycle's pose."""
    loc = LandmarksLocalizer("landmarks", LandmarksConfig(learn=LandmarksLearnConfig(
        enabled=False)), FIELD)
    motion = np.array([0.05, 0.0, 0.4])  # base(t_obs)_T_base(t)
    at_cycle = np.array([0.5, 0.3, 0.2])
    at_record = compose(at_cycle, inverse(motion))
    obs = observed(at_record, 0.0, 0.0, np.random.default_rng(7))
    prior = Estimate(1.0, Pose.from_array(at_cycle),
                     np.diag([0.05**2, 0.05**2, math.radians(2.0) ** 2]))
    rep = loc.estimate(obs, 1.0, "track", prior, motion=motion)
    assert rep.pose is not None
    np.testing.assert_allclose(rep.pose.to_array(), at_cycle, atol=1e-6)
    assert rep.quality["used"] == 4
