"""Self-calibrating odometry: the estimator alone, the robot file's keys, and the engine on a
simulated log with a 4 % translation scale error."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from paths import F2000_MAP, ROBOTS, SCENARIOS

from fusion.errors import InputError
from fusion.geometry import compose
from fusion.logio import read_cycles, read_records
from fusion.maps import load_map
from fusion.merge import merge
from fusion.policies import build_engine
from fusion.robot import load_robot
from fusion.sim.scenario import load_scenario
from fusion.sim.simulate import simulate_to_file
from fusion.types import Constraint, Cycle, Estimate, GroundTruthRecord, OdometryRecord, Pose
from localizers.base import LocalizerInput
from localizers.odometry import OdometryConfig, OdometryLocalizer
from localizers.odometry_calib import (
    CalibrationPrior,
    PoseUpdate,
    SelfCalibrateConfig,
    SelfCalibration,
    SystematicConfig,
    correction_params,
)

ROBOT = ROBOTS / "paper-f2000.yaml"

Truth = tuple[float, float, float]


def measured_of(true_u: np.ndarray, truth: Truth) -> np.ndarray:
    """The increment odometry with the systematic error ``truth`` (trans_scale, rot_scale,
    drift_per_m) measures for the true ``true_u`` (the module's model)."""
    ts, rs, dpm = truth
    return np.array([ts * true_u[0], ts * true_u[1], rs * true_u[2] + dpm * true_u[0]])


def predict(cal: SelfCalibration, x: np.ndarray, P: np.ndarray, meas: np.ndarray,
            q: float) -> tuple[np.ndarray, np.ndarray]:
    """The engine's prediction: the corrected increment composed onto ``x``, ``P``
    through the composition's Jacobian, plus ``q^2`` of random error per component and
    what the calibration adds."""
    u = cal.correct(meas, float(x[2]))
    c, s = math.cos(x[2]), math.sin(x[2])
    fx, fy = c * u[0] - s * u[1], s * u[0] + c * u[1]
    F = np.array([[1.0, 0.0, -fy], [0.0, 1.0, fx], [0.0, 0.0, 1.0]])
    return compose(x, u), F @ P @ F.T + q * q * np.eye(3) + cal.added


def kalman_drive(cal: SelfCalibration, truth: Truth, fixes: int, rng: np.random.Generator,
                 R: np.ndarray, steps: int = 10, H: np.ndarray | None = None) -> None:
    """A robot with the systematic error ``truth`` drives curves at 0.6 m/s, odometry at
    30 Hz with a little random error, a fix ``H x + v, v ~ N(0, R)`` every ``steps``
    cycles, merged with the optimal gain; the estimator is told what every merge did."""
    H = np.eye(3) if H is None else H
    real = np.array([0.0, 0.0, 0.3])
    x, P = real.copy(), np.diag([1e-4, 1e-4, 1e-4])
    cal.restart()
    q = 2e-4
    for f in range(fixes):
        for i in range(steps):
            true_u = np.array([0.02, 0.0, 0.03 * math.sin((steps * f + i) / 25.0)])
            x, P = predict(cal, x, P, measured_of(true_u, truth), q)
            real = compose(real, true_u) + rng.normal(0.0, q, 3)
        z = H @ real + rng.multivariate_normal(np.zeros(len(R)), R)
        angular = np.array([bool(row[2]) and not row[0] and not row[1] for row in H])
        m = merge(x, P, Constraint(H, z, R, angular), "inverse_covariance")
        cal.learn(PoseUpdate(x, P, m.pose, m.cov))
        x, P = m.pose, m.cov


FIX = np.diag([0.01**2, 0.01**2, math.radians(0.3) ** 2])


@pytest.mark.parametrize(("ts", "rs", "dpm"), [
    (1.04, 1.0, 0.0), (0.955, 1.0, 0.0), (1.0, 1.03, 0.0), (1.0, 1.0, 0.015),
    (1.03, 0.98, -0.01), (0.97, 1.02, 0.005)])
def test_the_estimate_converges_to_the_systematic_error(ts: float, rs: float,
                                                        dpm: float) -> None:
    cal = SelfCalibration(CalibrationPrior())
    kalman_drive(cal, (ts, rs, dpm), 400, np.random.default_rng(3), FIX)
    s = cal.state()
    assert s.trans_scale == pytest.approx(ts, abs=0.005)
    assert s.rot_scale == pytest.approx(rs, abs=0.01)
    assert s.drift_per_m == pytest.approx(dpm, abs=0.005)
    assert s.corrections == 400
    assert 0.0 < s.sigma_trans_scale < 0.01  # learnt: well below the prior's 0.05
    assert 0.0 < s.sigma_drift_per_m < 0.03


def test_fixes_weak_along_the_path_still_teach_the_scale() -> None:
    """Lines crossing at a small angle: every fix is precise across the field's y axis
    and in heading, 0.5 m vague along x, so the merge corrects a few per cent of the
    along-x error. The cross-covariance weighs each fix by what it says about the
    path's length: the scale is learnt all the same, and its uncertainty says how well."""
    truth = (0.957, 1.0, 0.0)
    R = np.diag([0.5**2, 0.005**2, math.radians(0.3) ** 2])
    cal = SelfCalibration(CalibrationPrior())
    kalman_drive(cal, truth, 600, np.random.default_rng(5), R)
    s = cal.state()
    assert s.trans_scale == pytest.approx(0.957, abs=0.006)
    assert s.sigma_trans_scale < 0.01


def test_partial_fixes_teach_what_they_observe() -> None:
    """Heading-only fixes (a compass) say nothing about the path's length: the
    translation scale stays at its prior, the heading drift is learnt."""
    truth = (1.04, 1.0, 0.012)
    cal = SelfCalibration(CalibrationPrior())
    kalman_drive(cal, truth, 400, np.random.default_rng(6),
                 np.array([[math.radians(0.3) ** 2]]), H=np.array([[0.0, 0.0, 1.0]]))
    s = cal.state()
    assert s.trans_scale == pytest.approx(1.0, abs=1e-9)
    assert s.sigma_trans_scale == pytest.approx(0.05, rel=1e-6)
    assert s.drift_per_m == pytest.approx(0.012, abs=0.004)


def test_one_exact_fix_after_a_curve_recovers_the_calibration() -> None:
    """From an exactly known pose, noise-free odometry with a small systematic error over
    a curved path, then one fix of the exact pose: the cross-covariance is the path's
    sensitivity to ``k`` times its covariance, and what the calibration adds to the pose
    covariance is that sensitivity's square, so the update solves the path for ``k``
    (to first order in the error)."""
    truth = (1.006, 0.995, 0.003)
    cal = SelfCalibration(CalibrationPrior(
        self_calibrate=SelfCalibrateConfig(memory_m=1e9)))  # no random walk on the way
    x, P = np.array([0.5, -0.2, 0.4]), np.zeros((3, 3))
    real = x.copy()
    for i in range(90):
        true_u = np.array([0.02, 0.004, 0.04 * math.cos(i / 12.0)])
        x, P = predict(cal, x, P, measured_of(true_u, truth), 0.0)
        real = compose(real, true_u)
    R = np.diag([1e-12, 1e-12, 1e-14])
    m = merge(x, P, Constraint(np.eye(3), real, R, np.array([False, False, True])),
              "inverse_covariance")
    cal.learn(PoseUpdate(x, P, m.pose, m.cov))
    assert cal.values() == pytest.approx(truth, abs=5e-4)


def test_the_estimator_is_the_augmented_kalman_filter() -> None:
    """``k``, its covariance and its cross-covariance with the pose, after a drive of
    curves with fixes of the whole pose and of parts of it, equal a 6-state Kalman
    filter's over ``(pose, k)``: the prediction's Jacobian ``[[F, B], [0, I]]`` (``B``
    by finite differences of the composition), its process noise the random walk of
    ``k`` (the prior's variance per ``memory_m`` metres, capped at the prior's), every
    fix a measurement of the pose alone."""
    sc = SelfCalibrateConfig(memory_m=3.0)
    cal = SelfCalibration(CalibrationPrior(self_calibrate=sc))
    var0 = np.array([0.05**2, 0.05**2, 0.03**2])
    truth = (1.03, 0.98, 0.01)
    rng = np.random.default_rng(8)
    q = 2e-4
    x = np.array([0.2, -0.1, 0.3])
    P = np.diag([1e-4, 1e-4, 1e-4])
    X = np.concatenate([x, [1.0, 1.0, 0.0]])
    P6 = np.zeros((6, 6))
    P6[:3, :3], P6[3:, 3:] = P, np.diag(var0)
    real = x.copy()
    cal.restart()
    fixes = [(np.eye(3), np.diag([1e-4, 1e-4, 1e-5])),
             (np.array([[0.6, 0.8, 0.0]]), np.array([[1e-4]])),
             (np.array([[0.0, 0.0, 1.0]]), np.array([[3e-5]]))]

    def moved(pose_k: np.ndarray, meas: np.ndarray) -> np.ndarray:
        kt, kr, kd = pose_k[3:]
        u = np.array([kt * meas[0], kt * meas[1], kr * meas[2] + kd * meas[0]])
        return np.concatenate([compose(pose_k[:3], u), pose_k[3:]])

    for i in range(240):
        true_u = np.array([0.02, 0.002, 0.04 * math.sin(i / 20.0)])
        meas = measured_of(true_u, truth)
        # the reference: the Jacobian of the augmented prediction, by central differences
        J = np.empty((6, 6))
        for j in range(6):
            e = np.zeros(6)
            e[j] = 1e-6
            d = moved(X + e, meas) - moved(X - e, meas)
            d[2] = math.remainder(d[2], math.tau)
            J[:, j] = d / 2e-6
        X = moved(X, meas)
        s_k = np.diag(P6[3:, 3:])
        m = math.hypot(meas[0], meas[1]) + 0.3 * abs(meas[2])
        grow = np.minimum(s_k + var0 * m / sc.memory_m, np.maximum(s_k, var0)) - s_k
        P6 = J @ P6 @ J.T + np.diag([q * q] * 3 + list(grow))
        x, P = predict(cal, x, P, meas, q)
        real = compose(real, true_u)
        if i % 8 == 7:
            H, R = fixes[(i // 8) % 3]
            z = H @ real + rng.multivariate_normal(np.zeros(len(R)), R)
            H6 = np.hstack([H, np.zeros((len(H), 3))])
            S = H6 @ P6 @ H6.T + R
            K = P6 @ H6.T @ np.linalg.inv(S)
            X = X + K @ (z - H6 @ X)
            P6 = (np.eye(6) - K @ H6) @ P6
            P6 = 0.5 * (P6 + P6.T)
            mrg = merge(x, P, Constraint(H, z, R, np.zeros(len(R), dtype=bool)),
                        "inverse_covariance")
            cal.learn(PoseUpdate(x, P, mrg.pose, mrg.cov))
            x, P = mrg.pose, mrg.cov
    np.testing.assert_allclose(x, X[:3], atol=1e-7)
    np.testing.assert_allclose(cal.k, X[3:], atol=1e-7)
    np.testing.assert_allclose(P, P6[:3, :3], rtol=1e-5, atol=1e-12)
    np.testing.assert_allclose(cal.cross_cov, P6[:3, 3:], rtol=1e-5, atol=1e-12)
    np.testing.assert_allclose(cal.cov, P6[3:, 3:], rtol=1e-5, atol=1e-12)
    assert cal.cov[0, 0] < 0.5 * var0[0]  # learnt, the walk notwithstanding


def test_disabled_applies_the_starting_values_and_learns_nothing() -> None:
    prior = CalibrationPrior(SystematicConfig(trans_scale=1.02, rot_scale=0.99, drift_per_m=0.01),
                             SelfCalibrateConfig(enabled=False))
    cal = SelfCalibration(prior)
    kalman_drive(cal, (1.04, 1.0, 0.0), 60, np.random.default_rng(1), FIX)
    assert cal.values() == pytest.approx((1.02, 0.99, 0.01))
    kt, kr, kd = correction_params(1.02, 0.99, 0.01)
    u = cal.correct(np.array([0.1, 0.01, 0.02]), 0.0)
    assert u.tolist() == pytest.approx([kt * 0.1, kt * 0.01, kr * 0.02 + kd * 0.1])
    assert not cal.added.any()
    assert cal.state().corrections == 0


def test_the_estimate_stays_within_three_prior_sigmas() -> None:
    cal = SelfCalibration(CalibrationPrior(
        self_calibrate=SelfCalibrateConfig(trans_scale_sigma=0.01)))
    kalman_drive(cal, (1.2, 1.0, 0.0), 300, np.random.default_rng(2), FIX)
    assert cal.state().trans_scale == pytest.approx(1.0 / (1.0 - 3 * 0.01), rel=1e-3)


def _curve(cal: SelfCalibration, truth: Truth) -> tuple[np.ndarray, np.ndarray]:
    x, P = np.zeros(3), np.diag([1e-4, 1e-4, 1e-4])
    for i in range(30):
        x, P = predict(cal, x, P, measured_of(np.array([0.02, 0.0, 0.02 * i / 30]), truth),
                       1e-4)
    return x, P


def test_relocalizations_jumps_and_growing_covariances_are_not_learnt() -> None:
    truth = (1.04, 1.0, 0.0)
    cal = SelfCalibration(CalibrationPrior())
    x, P = _curve(cal, truth)
    # a relocalization through the gates' confirmations, not a measurement of the path
    cal.learn(PoseUpdate(x, P, x + np.array([0.5, 0.0, 0.0]), P / 10))
    x, P = _curve(cal, truth)
    cal.jumped()  # an odometry jump in the segment
    cal.learn(PoseUpdate(x, P, x + np.array([0.01, 0.0, 0.0]), P / 10))
    x, P = _curve(cal, truth)
    # a replace merge of a fix less precise than the estimate: the covariance grows
    cal.learn(PoseUpdate(x, P, x + np.array([0.01, 0.0, 0.0]), P * 4))
    x, P = _curve(cal, truth)
    cal.learn(PoseUpdate(x, P, x + np.array([np.nan, 0.0, 0.0]), P / 10))
    assert cal.state().corrections == 0
    assert cal.values() == (1.0, 1.0, 0.0)
    # and after each of them the cross-covariance started again: a fix right away
    # teaches nothing
    cal.learn(PoseUpdate(x, P, x + np.array([0.01, 0.0, 0.0]), P / 10))
    cal.learn(PoseUpdate(x, P, x + np.array([0.01, 0.0, 0.0]), P / 10))
    assert cal.values() == (1.0, 1.0, 0.0)
    assert cal.state().corrections == 2


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), rows=st.integers(1, 3),
       method=st.sampled_from(["inverse_covariance", "blend", "replace"]))
@example(seed=11689, rows=3, method="blend")  # a merge that left the pose less certain
def test_any_merge_keeps_the_calibration_finite_bounded_and_its_covariance_positive(
        seed: int, rows: int, method: str) -> None:
    rng = np.random.default_rng(seed)
    cal = SelfCalibration(CalibrationPrior())
    x, P = np.zeros(3), np.diag([1e-4, 1e-4, 1e-5])
    for _ in range(20):
        for _ in range(int(rng.integers(1, 40))):
            meas = np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.01, 0.01),
                             rng.uniform(-0.1, 0.1)])
            x, P = predict(cal, x, P, meas, 1e-4)
        H = rng.normal(size=(rows, 3))
        A = rng.normal(size=(rows, rows))
        R = A @ A.T * rng.uniform(1e-6, 1e-1) + 1e-9 * np.eye(rows)
        z = H @ x + rng.normal(0.0, 0.1, rows)
        m = merge(x, P, Constraint(H, z, R, np.zeros(rows, dtype=bool)),
                  method, factor=0.5)  # type: ignore[arg-type]
        cal.learn(PoseUpdate(x, P, m.pose, m.cov))
        x, P = m.pose, m.cov
        s = cal.state()
        ts, rs, _ = cal.values()
        assert all(math.isfinite(v) for v in cal.values())
        # within the clamp (3 prior sigmas of k around 1), the spread at most the prior's
        assert 1.0 / 1.15 - 1e-9 <= ts <= 1.0 / 0.85 + 1e-9
        assert 1.0 / 1.15 - 1e-9 <= rs <= 1.0 / 0.85 + 1e-9
        assert s.sigma_trans_scale / ts**2 <= 0.05 * (1 + 1e-9)
        assert s.sigma_rot_scale / rs**2 <= 0.05 * (1 + 1e-9)
        assert np.linalg.eigvalsh(cal.cov)[0] > -1e-15
        joint = np.block([[P, cal.cross_cov], [cal.cross_cov.T, cal.cov]])
        assert np.linalg.eigvalsh(joint)[0] > -1e-12 * np.abs(joint).max()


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
    keys = load_robot(_robot(tmp_path, "  self_calibrate: {memory_m: 50.0}\n"))
    odo = next(s.config for s in keys.localizers if s.kind == "odometry")
    assert odo.calibration_prior().self_calibrate.memory_m == 50.0  # type: ignore[attr-defined]
    with pytest.raises(InputError) as err:
        load_robot(_robot(tmp_path, "  self_calibrate: {max_segment_s: 4.0}\n"))
    assert "max_segment_s is no longer a key of self_calibrate" in str(err.value)
    assert "robot.yaml:" in str(err.value)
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


def test_a_pose_the_engine_replaced_teaches_nothing() -> None:
    """After ``decorrelate`` (the engine lost its track, or refined it by an active
    match), the odometry's cross-covariance starts again: the next fix's change of the
    pose is not taken for the odometry's error, as it is without it."""
    loc = OdometryLocalizer("odometry", OdometryConfig())
    taught = []
    for replaced in (False, True):
        loc.reset()
        loc.fix_accepted(0.0)
        for i in range(40):
            rec = OdometryRecord(0.05 * i, Pose(0.02 * i, 0.0, 0.0))
            prior = Estimate(rec.t, Pose(0.02 * i, 0.0, 0.0), np.eye(3) * 1e-4)
            loc.update(LocalizerInput(Cycle(rec.t, rec), prior, "track",
                                      lambda _t: np.zeros(3)))
        if replaced:
            loc.decorrelate()
        P = np.diag([4e-4, 1e-4, 1e-4])
        loc.fix_accepted(2.0, PoseUpdate(np.array([0.78, 0.0, 0.0]), P,
                                         np.array([0.76, 0.0, 0.0]), P / 4))
        taught.append(loc.calibration().trans_scale)
    assert taught[0] > 1.001  # the path came out 2 cm short of the 0.78 m it measured
    assert taught[1] == 1.0
