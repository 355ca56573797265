"""Self-calibrating odometry: the estimator alone, the robot file's keys, and the engine on a
simulated log with a 4 % translation scale error."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import numpy as np
import pytest
from paths import F2000_MAP, ROBOTS, SCENARIOS

from fusion.errors import InputError
from fusion.geometry import compose
from fusion.logio import read_cycles, read_records
from fusion.maps import load_map
from fusion.policies import build_engine
from fusion.robot import load_robot
from fusion.sim.scenario import load_scenario
from fusion.sim.simulate import simulate_to_file
from fusion.types import GroundTruthRecord
from localizers.odometry_calib import (
    CalibrationPrior,
    SelfCalibrateConfig,
    SelfCalibration,
    SystematicConfig,
    correction_params,
)

ROBOT = ROBOTS / "paper-f2000.yaml"


def drive(cal: SelfCalibration, truth: tuple[float, float, float], cycles: int,
          rng: np.random.Generator) -> None:
    """A robot whose odometry has the systematic error ``truth`` (trans_scale, rot_scale,
    drift_per_m) drives curves; after every cycle the pose error of the corrected
    prediction is handed back as the applied correction (a filter that fixes it all)."""
    ts, rs, dpm = truth
    heading = 0.3
    t = 0.0
    cal.restart(t)
    for i in range(cycles):
        true_u = np.array([0.02, 0.0, 0.01 * math.sin(i / 15.0)])
        meas = np.array([ts * true_u[0], ts * true_u[1], rs * true_u[2] + dpm * true_u[0]])
        start = np.array([0.0, 0.0, heading])
        u = cal.correct(meas, heading)
        pred = compose(start, u)
        real = compose(start, true_u)
        delta = real - pred
        delta += rng.normal(0.0, [0.001, 0.001, 0.0005])  # the fix's noise
        heading = float(real[2])
        t += 0.033
        cal.learn(t, delta)


@pytest.mark.parametrize(("ts", "rs", "dpm"), [
    (1.04, 1.0, 0.0), (0.955, 1.0, 0.0), (1.0, 1.03, 0.0), (1.0, 1.0, 0.015),
    (1.03, 0.98, -0.01), (0.97, 1.02, 0.005)])
def test_the_estimate_converges_to_the_systematic_error(ts: float, rs: float,
                                                        dpm: float) -> None:
    cal = SelfCalibration(CalibrationPrior())
    drive(cal, (ts, rs, dpm), 1500, np.random.default_rng(3))
    s = cal.state()
    assert s.trans_scale == pytest.approx(ts, abs=0.005)
    assert s.rot_scale == pytest.approx(rs, abs=0.01)
    assert s.drift_per_m == pytest.approx(dpm, abs=0.005)
    assert s.corrections == 1500
    assert 0.0 < s.sigma_trans_scale < 0.05


def test_disabled_applies_the_starting_values_and_learns_nothing() -> None:
    prior = CalibrationPrior(SystematicConfig(trans_scale=1.02, rot_scale=0.99, drift_per_m=0.01),
                             SelfCalibrateConfig(enabled=False))
    cal = SelfCalibration(prior)
    drive(cal, (1.04, 1.0, 0.0), 200, np.random.default_rng(1))
    assert cal.values() == pytest.approx((1.02, 0.99, 0.01))
    kt, kr, kd = correction_params(1.02, 0.99, 0.01)
    u = cal.correct(np.array([0.1, 0.01, 0.02]), 0.0)
    assert u.tolist() == pytest.approx([kt * 0.1, kt * 0.01, kr * 0.02 + kd * 0.1])
    assert cal.state().corrections == 0


def test_the_estimate_stays_within_three_prior_sigmas() -> None:
    cal = SelfCalibration(CalibrationPrior(
        self_calibrate=SelfCalibrateConfig(trans_scale_sigma=0.01)))
    drive(cal, (1.2, 1.0, 0.0), 800, np.random.default_rng(2))
    assert cal.state().trans_scale == pytest.approx(1.0 / (1.0 - 3 * 0.01), rel=1e-3)


def test_relocalizations_and_long_gaps_are_not_learnt() -> None:
    cal = SelfCalibration(CalibrationPrior())
    cal.restart(0.0)
    cal.correct(np.array([0.02, 0.0, 0.0]), 0.0)
    cal.learn(0.03, np.array([0.5, 0.0, 0.0]))  # a relocalization, not a correction
    cal.correct(np.array([0.02, 0.0, 0.0]), 0.0)
    cal.learn(5.0, np.array([0.01, 0.0, 0.0]))  # after a long gap
    cal.correct(np.array([0.02, 0.0, 0.0]), 0.0)
    cal.jumped()
    cal.learn(5.03, np.array([0.001, 0.0, 0.0]))  # a jump in the segment
    assert cal.state().corrections == 0
    assert cal.values() == (1.0, 1.0, 0.0)


def drive_fixes(cal: SelfCalibration, truth: tuple[float, float, float], fixes: int,
                rng: np.random.Generator) -> list[tuple[float, float, float]]:
    """A robot with the systematic error ``truth`` drives curves at 0.5 m/s, odometry at
    10 Hz, a scan fix every 1.5 s (as on the CARMEN logs) with 2 cm / 0.5 deg of noise,
    merged by a filter that applies 60 % of the innovation; the estimate after each fix."""
    ts, rs, dpm = truth
    heading, t = 0.3, 0.0
    cal.restart(t)
    err = np.zeros(3)
    values = []
    for f in range(fixes):
        real = np.array([0.0, 0.0, heading])
        pred = real + err
        for i in range(15):
            true_u = np.array([0.05, 0.0, 0.02 * math.sin((15 * f + i) / 40.0)])
            meas = np.array([ts * true_u[0], ts * true_u[1], rs * true_u[2] + dpm * true_u[0]])
            pred = compose(pred, cal.correct(meas, float(pred[2])))
            real = compose(real, true_u)
            t += 0.1
        delta = 0.6 * (real + rng.normal(0.0, [0.02, 0.02, math.radians(0.5)]) - pred)
        err = pred + delta - real
        heading = float(real[2])
        cal.learn(t, delta)
        values.append(cal.values())
    return values


def test_fixes_further_apart_than_max_segment_s_are_learnt_when_allowed() -> None:
    """Scans 1.5 s apart: with the default 1-s segments nothing is learnt; with 4 s the
    estimate converges to the systematic error through noisy, partial corrections."""
    truth = (1.03, 0.98, 0.015)
    short = SelfCalibration(CalibrationPrior())
    drive_fixes(short, truth, 300, np.random.default_rng(4))
    assert short.state().corrections == 0
    assert short.values() == (1.0, 1.0, 0.0)
    cal = SelfCalibration(CalibrationPrior(
        self_calibrate=SelfCalibrateConfig(max_segment_s=4.0)))
    drive_fixes(cal, truth, 300, np.random.default_rng(4))
    s = cal.state()
    assert s.corrections == 300
    assert s.trans_scale == pytest.approx(1.03, abs=0.005)
    assert s.rot_scale == pytest.approx(0.98, abs=0.01)
    assert s.drift_per_m == pytest.approx(0.015, abs=0.003)


def _robot(tmp: Path, calib: str) -> Path:
    """The paper robot with its odometry's ``systematic`` / ``self_calibrate`` keys
    replaced by ``calib``."""
    text = re.sub(r"  systematic: .*?drift_sigma_per_m: [0-9.]+\}\n", "", ROBOT.read_text(),
                  count=1, flags=re.DOTALL)
    assert "self_calibrate" not in text
    text = text.replace("  max_angular_speed_dps: 300.0\n",
                        f"  max_angular_speed_dps: 300.0\n{calib}", 1)
    out = tmp / "robot.yaml"
    out.write_text(text)
    return out


def test_the_robot_file_keys_are_validated_with_their_place(tmp_path: Path) -> None:
    good = load_robot(_robot(tmp_path, "  systematic: {trans_scale: 1.03, rot_scale: 0.98,"
                                       " drift_per_m: 0.005}\n"
                                       "  self_calibrate: {enabled: false}\n"))
    odo = next(s.config for s in good.localizers if s.kind == "odometry")
    prior = odo.calibration_prior()  # type: ignore[attr-defined]
    sy = prior.systematic
    assert (sy.trans_scale, sy.rot_scale, sy.drift_per_m) == (1.03, 0.98, 0.005)
    assert prior.self_calibrate.enabled is False
    keys = load_robot(_robot(tmp_path, "  self_calibrate: {max_segment_s: 4.0}\n"))
    odo = next(s.config for s in keys.localizers if s.kind == "odometry")
    assert odo.calibration_prior().self_calibrate.max_segment_s == 4.0  # type: ignore[attr-defined]
    with pytest.raises(InputError) as err:
        load_robot(_robot(tmp_path, "  self_calibrate: {trans_scale_sigma: -1}\n"))
    msg = str(err.value)
    assert "robot.yaml:" in msg
    assert "trans_scale_sigma" in msg


def _along_track(calib: bool, tmp: Path) -> tuple[float, float]:
    """Mean along-track error (estimate minus truth, along the true heading) over the second
    half of a simulated nominal match whose odometry's only systematic error is a 4 %
    translation scale, and the final estimate of trans_scale."""
    loaded = load_scenario(SCENARIOS / "robocup-nominal.yaml")
    sc = loaded.scenario
    odo = sc.odometry.model_copy(update={"scale_trans": 0.04, "scale_rot": 0.0,
                                         "drift_rad_per_m": 0.0})
    log = tmp / "scale.jsonl"
    if not log.exists():
        simulate_to_file(dataclasses.replace(
            loaded, scenario=sc.model_copy(update={"odometry": odo, "duration_s": 40.0})),
            log, seed=101)
    robot = load_robot(_robot(tmp, f"  self_calibrate: {{enabled: {str(calib).lower()}}}\n"))
    engine = build_engine(None, load_map(F2000_MAP), robot)
    truth = {r.t: r.pose.to_array() for r in read_records(log)
             if isinstance(r, GroundTruthRecord)}
    errs = []
    cycles = list(read_cycles(log))
    engine.reset()
    for c in cycles:
        est = engine.step(c)
        g = truth.get(c.t)
        if g is not None and c.t > 20.0:
            d = est.pose.to_array() - g
            errs.append(d[0] * math.cos(g[2]) + d[1] * math.sin(g[2]))
    info = engine.info.calibration
    assert info is not None
    return float(np.mean(errs)), info.trans_scale


def test_self_calibration_removes_the_forward_bias_of_a_scale_error(tmp_path: Path) -> None:
    off, scale_off = _along_track(False, tmp_path)
    on, scale_on = _along_track(True, tmp_path)
    assert scale_off == 1.0
    assert scale_on == pytest.approx(1.04, abs=0.01)
    assert abs(off) > 0.008  # the uncorrected scale error: a forward bias of ~1 cm
    assert abs(on) < 0.3 * abs(off)
