"""The compass's offset and noise learnt from its readings against other localizers' fixes."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from paths import ROBOTS
from pydantic import ValidationError

from fusion.geometry import wrap_angle
from fusion.logio import read_cycles, read_records
from fusion.maps import load_map
from fusion.policies import build_engine
from fusion.robot import load_robot
from fusion.sim.families import draw
from fusion.sim.simulate import simulate_to_file
from fusion.types import (
    CompassRecord,
    Cycle,
    Estimate,
    FieldMap,
    GroundTruthRecord,
    OdometryRecord,
    Pose,
    Report,
)
from localizers.base import LocalizerInput, MatchMode
from localizers.compass import CompassConfig, CompassLocalizer
from localizers.compass_calib import CompassCalibration, CompassLearnConfig

ROBOT = ROBOTS / "paper-f2000.yaml"

TRACK_VAR = math.radians(0.3) ** 2
"""The heading variance of a prior the track knows well (a Hough fix's order)."""


def readings(n: int, offset_deg: float, sigma_deg: float, seed: int) -> np.ndarray:
    """Samples of the offset (radians): the prior's heading less the raw reading."""
    rng = np.random.default_rng(seed)
    return np.radians(offset_deg + sigma_deg * rng.standard_normal(n))


def learn(samples: np.ndarray, config: CompassLearnConfig | None = None,
          prior_deg: float = 0.0, prior_sigma_deg: float = 3.0) -> CompassCalibration:
    cal = CompassCalibration(config or CompassLearnConfig(), math.radians(prior_deg),
                             math.radians(prior_sigma_deg))
    for s in samples.tolist():
        cal.observe(wrap_angle(s), TRACK_VAR)
    return cal


@settings(max_examples=25, deadline=None)
@given(offset_deg=st.floats(-25.0, 25.0), sigma_deg=st.floats(1.0, 6.0),
       seed=st.integers(0, 2**16))
def test_offset_and_noise_are_recovered(offset_deg: float, sigma_deg: float, seed: int) -> None:
    # each sample: the compass's noise and the reference's 0.3 deg
    samples = readings(1500, offset_deg, math.hypot(sigma_deg, 0.3), seed)
    cal = learn(samples, CompassLearnConfig(memory=1000))
    state = cal.state()
    # the robot file's 0, known to 10 deg, weighs nothing beside 1000 samples; their
    # median's error is about 1.25 sigma / sqrt(1000), the noise's (a median absolute
    # deviation's) about 1.2 / sqrt(2000) of it
    assert state.offset_deg == pytest.approx(offset_deg, abs=0.2 * sigma_deg)  # 5 standard errors
    assert state.sigma_deg == pytest.approx(sigma_deg, rel=0.2)  # 5 of its
    assert state.samples == 1500


def test_the_reference_variance_is_taken_out_of_the_noise() -> None:
    """Samples spread by the compass's 1 deg and a reference known to 1 deg: sqrt(2) deg
    in all, of which the compass's own is 1 (2000 samples: the noise to about 5 %)."""
    rng = np.random.default_rng(12)
    cal = CompassCalibration(CompassLearnConfig(memory=2000), 0.0, math.radians(3.0))
    var = math.radians(1.0) ** 2
    for s in np.radians(2.0 + math.sqrt(2.0) * rng.standard_normal(2000)).tolist():
        cal.observe(s, var)
    assert cal.state().sigma_deg == pytest.approx(1.0, rel=0.25)  # 5 standard errors
    assert cal.state().sigma_deg < 1.2  # not the samples' sqrt(2)


def test_an_offset_that_moves_is_learnt_again() -> None:
    """Learnt at 5 deg, then the compass's mounting is knocked to 12 deg: the readings
    fail the disagreement test with the estimate, but not the learning, which follows."""
    loc = CompassLocalizer("compass", CompassConfig())
    first = biased_run(loc, -5.0, n=400)
    assert first[-1].quality["offset_deg"] == pytest.approx(5.0, abs=0.3)
    moved = biased_run(loc, -12.0, n=600)
    assert moved[-1].quality["offset_deg"] == pytest.approx(12.0, abs=0.3)
    assert sum(r.quality["disturbed"] is True for r in moved[-200:]) <= 4


def test_learning_goes_on_with_references_vaguer_than_the_learnt_noise() -> None:
    """A 1-deg compass against 2-deg references: the noise learnt may drop below the
    references' without refusing them (they are judged against the robot file's 3)."""
    loc = CompassLocalizer("compass", CompassConfig())
    rng = np.random.default_rng(13)
    for k in range(300):
        truth = 0.01 * k
        step(loc, 0.1 * k, wrap_angle(truth + math.radians(rng.normal(0.0, 1.0))),
             prior_theta=truth, odo_theta=truth,
             reference=truth + math.radians(rng.normal(0.0, 2.0)),
             reference_var=math.radians(2.0) ** 2)
    assert loc.calibration.state().samples == 300


def test_an_offset_held_at_the_bound_is_not_known_to_better_than_its_gap() -> None:
    cal = learn(readings(400, 50.0, 1.0, 14), CompassLearnConfig(max_offset_deg=20.0))
    assert cal.state().offset_deg == pytest.approx(20.0)
    assert cal.state().offset_sigma_deg == pytest.approx(30.0, abs=0.5)


def test_correlated_samples_are_worth_fewer_independent_ones() -> None:
    """Samples of a slowly wandering error (lag-one autocorrelation 0.9) know the offset
    less well than as many independent ones: about sqrt((1 + 0.9) / (1 - 0.9)) = 4.4
    times its standard deviation."""
    rng = np.random.default_rng(15)
    white = rng.standard_normal(200)
    slow = np.zeros(200)
    for i in range(1, 200):
        slow[i] = 0.9 * slow[i - 1] + math.sqrt(1 - 0.81) * white[i]
    independent = learn(np.radians(5.0 + white))
    correlated = learn(np.radians(5.0 + slow))
    ratio = correlated.state().offset_sigma_deg / independent.state().offset_sigma_deg
    assert 2.5 < ratio < 7.0


def test_solved_at_every_sample_to_min_readings_then_every_tenth() -> None:
    cal = CompassCalibration(CompassLearnConfig(min_readings=5), 0.0, math.radians(3.0))
    seen = []
    for k in range(1, 31):
        cal.observe(math.radians(float(k)), TRACK_VAR)  # every sample moves the median
        seen.append(cal.state().offset_deg)
    moved = [k for k in range(1, 30) if seen[k] != seen[k - 1]]
    assert moved == [1, 2, 3, 4, 14, 24]  # samples 2-5, then 15 and 25 (0-based here)


def test_the_median_of_an_even_count_is_between_the_middle_two() -> None:
    cal = CompassCalibration(CompassLearnConfig(offset_sigma_deg=90.0), 0.0, math.radians(3.0))
    for deg in (1.0, 2.0, 4.0, 9.0):
        cal.observe(math.radians(deg), 0.0)
    # the median of 1, 2, 4, 9 is 3; the robot file's 0 known to 90 deg weighs nothing
    assert cal.state().offset_deg == pytest.approx(3.0, abs=0.01)


def test_disturbance_episodes_do_not_move_the_learnt_offset() -> None:
    samples = readings(900, 6.0, 1.0, 1)
    # another robot passing by, three times: 40-80 deg off for 5 s each
    for start in (200, 450, 700):
        samples[start:start + 50] += np.radians(np.linspace(40.0, 80.0, 50))
    cal = learn(samples)
    assert cal.state().offset_deg == pytest.approx(6.0, abs=0.3)
    assert cal.state().sigma_deg == pytest.approx(1.0, rel=0.25)
    assert cal.state().samples == 900


def test_bounded_by_the_robot_file() -> None:
    cal = learn(readings(400, 50.0, 1.0, 2), CompassLearnConfig(max_offset_deg=20.0))
    assert cal.state().offset_deg == pytest.approx(20.0)
    cal = learn(readings(400, 0.0, 0.01, 3), CompassLearnConfig(sigma_min_deg=0.5))
    assert cal.state().sigma_deg == pytest.approx(0.5)
    cal = learn(readings(400, 0.0, 40.0, 4), CompassLearnConfig(sigma_max_deg=15.0))
    assert cal.state().sigma_deg == pytest.approx(15.0)


def test_offset_wraps_across_pi() -> None:
    cal = learn(readings(400, 178.0 + 4.0, 1.0, 5), prior_deg=178.0)
    assert wrap_angle(math.radians(cal.state().offset_deg - 182.0)) == pytest.approx(
        0.0, abs=math.radians(0.3))


def test_the_offset_is_weighed_against_the_robot_file() -> None:
    """One sample of 5 deg, a noise of 3 deg, an offset_deg of 0 known to 10 deg: the
    offset's information is 1/10^2 + 1/(pi/2 (3^2 + 0.3^2)) (per deg^2; a median's)."""
    one = learn(readings(1, 5.0, 0.0, 0))
    info0, info1 = 1.0 / 10.0**2, 1.0 / (0.5 * math.pi * (3.0**2 + 0.3**2))
    assert one.state().offset_deg == pytest.approx(5.0 * info1 / (info0 + info1))
    assert one.state().offset_sigma_deg == pytest.approx((info0 + info1) ** -0.5)
    assert math.degrees(one.total()) == pytest.approx(math.hypot(3.0, (info0 + info1) ** -0.5))
    sure = learn(readings(1, 5.0, 0.0, 0), CompassLearnConfig(offset_sigma_deg=0.1))
    assert sure.state().offset_deg < 0.01
    many = learn(readings(400, 5.0, 1.0, 11))
    assert many.state().offset_sigma_deg < 0.12  # 200 samples of 1 deg: 0.09 deg


def test_memory_forgets_the_oldest() -> None:
    samples = np.concatenate([readings(300, -5.0, 1.0, 9), readings(120, 7.0, 1.0, 10)])
    cal = learn(samples, CompassLearnConfig(memory=100))
    assert cal.state().offset_deg == pytest.approx(7.0, abs=0.4)


def test_fixed_figures_are_kept() -> None:
    cal = learn(readings(400, 8.0, 1.0, 6), CompassLearnConfig(offset=False, sigma=False),
                prior_deg=2.0, prior_sigma_deg=3.0)
    assert cal.state().offset_deg == pytest.approx(2.0)
    assert cal.state().sigma_deg == pytest.approx(3.0)
    assert cal.state().samples == 0
    assert cal.state().offset_sigma_deg == 0.0  # taken as exact
    cal = learn(readings(400, 8.0, 1.0, 6), CompassLearnConfig(sigma=False))
    assert cal.state().offset_deg == pytest.approx(8.0, abs=0.3)
    assert cal.state().sigma_deg == pytest.approx(3.0)


def test_reset_forgets() -> None:
    cal = learn(readings(300, 8.0, 1.0, 7), prior_deg=1.0)
    cal.reset()
    state = cal.state()
    assert (state.offset_deg, state.offset_sigma_deg, state.sigma_deg) == pytest.approx(
        (1.0, 10.0, 3.0))
    assert state.samples == 0


def test_non_finite_samples_are_not_used() -> None:
    cal = CompassCalibration(CompassLearnConfig(), 0.0, math.radians(3.0))
    assert cal.observe(math.nan, TRACK_VAR) is False
    assert cal.observe(0.1, math.inf) is False
    assert cal.state().samples == 0


def test_config_bounds() -> None:
    with pytest.raises(ValidationError, match="sigma_min_deg must not exceed sigma_max_deg"):
        CompassLearnConfig(sigma_min_deg=5.0, sigma_max_deg=2.0)
    with pytest.raises(ValidationError, match="greater than or equal to 2"):
        CompassLearnConfig(memory=1)
    with pytest.raises(ValidationError, match="min_readings must not exceed memory"):
        CompassLearnConfig(memory=20, min_readings=30)


# --------------------------------------------------------------- through the localizer

def step(loc: CompassLocalizer, t: float, heading: float, *, prior_theta: float = 0.0,
         prior_var: float = TRACK_VAR, mode: MatchMode = "track", odo_theta: float = 0.0,
         reference: float | None = None, reference_var: float = TRACK_VAR) -> Report:
    """One cycle with one compass reading; then, as the engine does after a full fix of
    another localizer, the heading ``reference``."""
    odo = OdometryRecord(t, Pose(0.0, 0.0, odo_theta))
    prior = Estimate(t, Pose(1.0, 2.0, prior_theta), np.diag([0.1, 0.1, prior_var]))
    rep = loc.update(LocalizerInput(Cycle(t, odo, (CompassRecord(t, heading),)), prior, mode,
                                    lambda _t: np.zeros(3)))
    if reference is not None:
        loc.heading_reference(t, reference, reference_var)
    return rep


def biased_run(loc: CompassLocalizer, bias_deg: float, n: int = 400) -> list[Report]:
    """A robot turning slowly, with a heading fix every cycle, and a compass that reads
    ``bias_deg`` more than the heading with 1 deg of noise."""
    rng = np.random.default_rng(8)
    out = []
    for k in range(n):
        truth = 0.01 * k
        heading = wrap_angle(truth + math.radians(bias_deg + rng.normal(0.0, 1.0)))
        out.append(step(loc, 0.1 * k, heading, prior_theta=truth, odo_theta=truth,
                        reference=truth))
    return out


def test_a_biased_compass_is_vague_until_its_offset_is_learnt() -> None:
    reps = biased_run(CompassLocalizer("compass", CompassConfig()), 10.0)
    first, last = reps[0], reps[-1]
    assert first.constraint is not None
    assert last.constraint is not None
    # before any sample: the noise of 3 deg and the offset's 10
    assert first.constraint.R[0, 0] == pytest.approx(math.radians(math.hypot(3.0, 10.0)) ** 2)
    assert first.quality["offset_sigma_deg"] == pytest.approx(10.0)
    assert last.quality["offset_deg"] == pytest.approx(-10.0, abs=0.3)
    assert last.quality["sigma_deg"] == pytest.approx(1.0, rel=0.25)
    noise, spread = last.quality["sigma_deg"], last.quality["offset_sigma_deg"]
    assert isinstance(noise, float)
    assert isinstance(spread, float)
    assert spread < 0.12
    sigma = math.hypot(noise, spread)
    assert last.constraint.R[0, 0] == pytest.approx(math.radians(sigma) ** 2)
    assert last.pose is not None
    assert abs(math.degrees(wrap_angle(last.pose.theta - 3.99))) < 3.0
    # not flagged while learnt (the offset's uncertainty is in the gate), and then the
    # learnt gate is 2.75 sigma of 1 deg: a reading in a hundred or two beyond it
    flagged = [r.quality["disturbed"] is True for r in reps]
    assert sum(flagged) <= 0.02 * len(flagged)
    # the robot file's offset of 0 taken as it is: 10 deg off, flagged for good
    fixed = CompassLocalizer("compass", CompassConfig(learn=CompassLearnConfig(offset=False)))
    assert sum(r.quality["disturbed"] is True for r in biased_run(fixed, 10.0)) > 0.9 * 400


def test_learnt_only_from_another_localizers_fix() -> None:
    loc = CompassLocalizer("compass", CompassConfig())
    for k in range(100):
        # tracked well, but no fix of another localizer: the estimate is partly the
        # compass's own, no reference
        step(loc, 0.1 * k, 0.2)
        # a reference vaguer than the compass's noise (3 deg), or of another cycle
        step(loc, 0.1 * k + 0.03, 0.2, reference=0.0, reference_var=math.radians(5.0) ** 2)
        loc.heading_reference(0.1 * k + 0.04, 0.0, TRACK_VAR)
    assert loc.calibration.state().samples == 0
    step(loc, 20.0, 0.2, reference=0.0)
    assert loc.calibration.state().samples == 1
    loc.heading_reference(20.0, 0.0, TRACK_VAR)  # the same reading, once only
    assert loc.calibration.state().samples == 1
    # a compass that turns without the robot is not a sample; one that disagrees with the
    # estimate is (the learning's trimming judges it among the other samples)
    loc = CompassLocalizer("compass", CompassConfig())
    step(loc, 0.0, 0.0, reference=0.0)
    r = step(loc, 0.5, math.radians(30.0), prior_theta=math.radians(30.0), reference=0.5)
    assert r.quality["reason"] == "turn_mismatch"
    assert loc.calibration.state().samples == 1
    r = step(loc, 5.7, math.radians(40.0), reference=0.0)
    assert r.quality["reason"] == "disagreement"
    assert loc.calibration.state().samples == 2
    # a reading waits for its own cycle's reference only
    loc.update(LocalizerInput(Cycle(6.0, OdometryRecord(6.0, Pose(0.0, 0.0, 0.0)), (
        CompassRecord(6.0, 0.1),)), Estimate(6.0, Pose(0.0, 0.0, 0.0), np.eye(3) * 1e-4),
        "track", lambda _t: np.zeros(3)))
    loc.update(LocalizerInput(Cycle(6.1, OdometryRecord(6.1, Pose(0.0, 0.0, 0.0)), ()),
                              Estimate(6.1, Pose(0.0, 0.0, 0.0), np.eye(3) * 1e-4), "track",
                              lambda _t: np.zeros(3)))
    loc.heading_reference(6.0, 0.0, TRACK_VAR)
    loc.heading_reference(6.1, 0.0, TRACK_VAR)
    assert loc.calibration.state().samples == 2
    loc.reset()
    assert loc.calibration.state().samples == 0


# ----------------------------------------------------------------------- in the engine

def _heading_errors(tmp: Path, learn: str) -> tuple[np.ndarray, Report]:
    """Heading errors (estimate minus truth, radians) over the second half of a drawn
    ``field`` world (tuning seed 9: a kick-positioning hold, other robots near the
    compass) whose compass reads 6 deg more than the heading, and the last compass report,
    with the paper robot's compass ``learn:`` key set to ``learn``."""
    drawn = draw("field", 9)
    sc = drawn.scenario
    assert sc.sensors.compass is not None
    sensors = sc.sensors.model_copy(update={
        "compass": sc.sensors.compass.model_copy(update={"bias_deg": 6.0})})
    map_path = tmp / "map.yaml"
    map_path.write_text(yaml.safe_dump(drawn.map_doc, sort_keys=False))
    field_map = load_map(map_path)
    log = tmp / "biased.jsonl"
    if not log.exists():
        simulate_to_file(sc.model_copy(update={"sensors": sensors}), log, field_map=field_map)
    text = ROBOT.read_text()
    anchor = "    kind: compass\n"
    assert anchor in text
    robot = tmp / "robot.yaml"
    robot.write_text(text.replace(anchor, f"{anchor}    learn: {learn}\n", 1))
    engine = build_engine(None, field_map, load_robot(robot))
    truth = {r.t: r.pose.theta for r in read_records(log) if isinstance(r, GroundTruthRecord)}
    half = 0.5 * sc.duration_s
    errs, last = [], None
    engine.reset()
    for c in read_cycles(log):
        est = engine.step(c)
        rep = (engine.info.reports or {}).get("compass")
        if rep is not None and rep.quality.get("offset_deg") is not None:
            last = rep
        if c.t > half and c.t in truth:
            errs.append(wrap_angle(est.pose.theta - truth[c.t]))
    assert last is not None
    return np.array(errs), last


def test_the_engine_learns_a_biased_compass_and_the_heading_keeps_clear_of_it(
        tmp_path: Path) -> None:
    fixed, rep_fixed = _heading_errors(tmp_path, "{offset: false, sigma: false}")
    learnt, rep = _heading_errors(tmp_path, "{}")
    assert rep_fixed.quality["offset_deg"] == 0.0
    assert rep.quality["offset_deg"] == pytest.approx(-6.0, abs=0.5)
    # the compass's pull towards its offset where the track is vague (after the hold): a
    # mean heading error on its side
    assert math.degrees(float(np.mean(fixed))) > 0.1
    assert abs(float(np.mean(learnt))) < 0.4 * abs(float(np.mean(fixed)))
    assert float(np.sqrt(np.mean(learnt**2))) < 0.7 * float(np.sqrt(np.mean(fixed**2)))


def _short_field_log(tmp: Path) -> tuple[FieldMap, Path]:
    """The first 10 s of the drawn ``field`` world of tuning seed 9, and its map."""
    drawn = draw("field", 9)
    map_path = tmp / "map.yaml"
    map_path.write_text(yaml.safe_dump(drawn.map_doc, sort_keys=False))
    field_map = load_map(map_path)
    log = tmp / "log.jsonl"
    simulate_to_file(drawn.scenario.model_copy(update={"duration_s": 10.0}), log,
                     field_map=field_map)
    return field_map, log


def test_a_compass_with_no_other_heading_learns_nothing(tmp_path: Path) -> None:
    """Odometry and the compass only: the estimate's heading is the compass's own, so
    there is no reference, and the offset stays the robot file's (its uncertainty too)."""
    field_map, log = _short_field_log(tmp_path)
    robot = tmp_path / "robot.yaml"
    robot.write_text(
        "name: compass-only\nodometry: {a1: 0.01, a2: 0.0005, a3: 0.01, a4: 0.0001}\n"
        "localizers:\n  odometry: {kind: odometry}\n  compass: {kind: compass}\n")
    engine = build_engine(None, field_map, load_robot(robot))
    engine.reset()
    applied = 0
    for c in read_cycles(log):
        engine.step(c)
        applied += "compass" in engine.info.applied
    assert applied > 50  # the compass is fused all along
    compass = engine.localizers["compass"]
    assert isinstance(compass, CompassLocalizer)
    state = compass.calibration.state()
    assert state.samples == 0
    assert state.offset_deg == 0.0
    assert state.offset_sigma_deg == pytest.approx(10.0)


def test_a_compass_the_rules_ignore_is_not_learnt_from(tmp_path: Path) -> None:
    """The engine hands the reference only to a compass the rules did not ignore in the
    cycle (rules that ignore a disturbed compass keep its readings out of the learning)."""
    field_map, log = _short_field_log(tmp_path)
    head = ("defaults:\n  strategy: passive\n  use: all\n"
            "  merge:\n    default: {pose: inverse_covariance}\n")
    samples = {}
    for name, rules in (("all", "rules: []\n"), ("none", (
            "rules:\n  - name: never-the-compass\n    when: true\n"
            "    then: {ignore: [compass]}\n"))):
        rule_file = tmp_path / f"{name}.yaml"
        rule_file.write_text(f"name: {name}\n{head}{rules}")
        engine = build_engine(str(rule_file), field_map, load_robot(ROBOT))
        engine.reset()
        for c in read_cycles(log):
            engine.step(c)
        compass = engine.localizers["compass"]
        assert isinstance(compass, CompassLocalizer)
        samples[name] = compass.calibration.state().samples
    assert samples["all"] > 30
    assert samples["none"] == 0
