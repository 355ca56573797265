"""fusion calibrate: the estimators against known figures, the robot file, the command."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from paths import F2000_MAP, ROBOTS, SCENARIOS
from scenes import room

from fusion.calibrate import rangefix
from fusion.calibrate.figures import Figure
from fusion.calibrate.logdata import LandmarkReadings, LogData, RangeCycle
from fusion.calibrate.odometry import alpha_basis, fit_odometry, window_basis
from fusion.calibrate.pipeline import Calibration, CalibrationOptions, calibrate
from fusion.calibrate.rangefix import _parabola
from fusion.calibrate.robotfile import format_scalar, render_robot
from fusion.calibrate.roundtrip import round_trip
from fusion.calibrate.sensors import fit_compass, fit_landmarks
from fusion.cli import main
from fusion.geometry import compose
from fusion.maps import load_map
from fusion.robot import load_robot
from fusion.sim.figures import calibration_truth
from fusion.sim.hough_scans import simulate_scan
from fusion.sim.scenario import load_scenario
from fusion.sim.simulate import simulate_to_file
from fusion.types import Cycle, OdometryRecord, Pose, RangePointsRecord
from localizers.hough import HoughConfig
from localizers.hough.refmap import build_reference
from localizers.motion import FourAlpha, increment_cov

F2000 = str(F2000_MAP)
SCENARIO = SCENARIOS / "calibration-robocup.yaml"
ROBOT_FILES = sorted(ROBOTS.glob("*.yaml"))

_E = np.zeros(0)
_NO_LANDMARKS = LandmarkReadings(_E, _E.astype(np.int64), _E, _E, (), (), (), (), 0)


def _data(**kw: object) -> LogData:
    base: dict[str, object] = {
        "path": "synthetic", "cycle_t": np.arange(2) / 30, "odometry": np.zeros((2, 3)),
        "truth": np.zeros((2, 3)), "displaced": np.zeros(2, dtype=bool), "compass_t": _E,
        "compass_heading": _E, "compass_truth": _E, "compass_nearest": _E,
        "landmarks": _NO_LANDMARKS, "landmark_truth": np.zeros((0, 3)), "range_cycles": []}
    base.update(kw)
    return LogData(**base)  # type: ignore[arg-type]


def _near(value: float, truth: float, fig: Figure, rel: float = 0.2) -> bool:
    """The round trip's criterion: within 20 % or the stated uncertainty."""
    return abs(value - truth) <= max(rel * abs(truth), fig.sigma)


# --------------------------------------------------------------------------- odometry


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(-3.0, 3.0)),
                min_size=1, max_size=6),
       st.tuples(*[st.floats(0.0, 0.1)] * 4))
def test_alpha_basis_is_the_engines_increment_covariance(
        incs: list[tuple[float, float, float]], alphas: tuple[float, float, float, float]
) -> None:
    m = np.asarray(incs, dtype=np.float64)
    B = alpha_basis(m)
    got = np.einsum("k,nkij->nij", np.asarray(alphas), B)
    want = np.stack([increment_cov(u, FourAlpha(*alphas)) for u in m])
    np.testing.assert_allclose(got, want, atol=1e-12, rtol=1e-9)


def _end(incs: np.ndarray) -> np.ndarray:
    p = np.zeros(3)
    for u in incs:
        p = compose(p, u)
    return p


def test_window_basis_propagates_each_cycles_noise_to_the_windows_end() -> None:
    rng = np.random.default_rng(3)
    m = rng.normal(0.0, [0.05, 0.01, 0.2], (1, 6, 3))
    one = window_basis(m[:, :1])
    np.testing.assert_allclose(one, alpha_basis(m[0, :1]), atol=1e-15)
    # J_i of the basis against the numeric derivative of the end pose in cycle i's noise
    alphas = np.array([0.02, 0.003, 0.01, 0.001])
    want = np.zeros((3, 3))
    for i in range(6):
        J = np.zeros((3, 3))
        for j in range(3):
            d = np.zeros((6, 3))
            d[i, j] = 1e-7
            J[:, j] = (_end(m[0] + d) - _end(m[0] - d)) / 2e-7
        want += J @ increment_cov(m[0, i], FourAlpha(*alphas)) @ J.T
    got = np.einsum("k,kij->ij", alphas, window_basis(m)[0])
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-12)


def test_alphas_round_trip_on_four_alpha_noise() -> None:
    rng = np.random.default_rng(1)
    n = 6000
    true = FourAlpha(0.02, 0.004, 0.03, 0.002)
    truth = np.zeros((n, 3))
    odo = np.zeros((n, 3))
    for i in range(1, n):
        u = np.array([0.5 * (1 + math.sin(i / 50)) / 30, 0.0, 1.2 * math.sin(i / 37) / 30])
        truth[i] = compose(truth[i - 1], u)
        odo[i] = compose(odo[i - 1], rng.multivariate_normal(u, increment_cov(u, true)))
    fit = fit_odometry(_data(cycle_t=np.arange(n) / 30, odometry=odo, truth=truth,
                             displaced=np.zeros(n, dtype=bool)), window_s=0.2)
    assert fit is not None
    for fig, want in zip(fit.alphas, dataclasses.astuple(true), strict=True):
        assert _near(fig.value, want, fig), (fig.name, fig.text(), want)
    # no systematic error in these increments
    ts, rs, drift = (f.value for f in fit.systematic)
    assert abs(ts - 1.0) < 0.01
    assert abs(rs - 1.0) < 0.02
    assert abs(drift) < 0.01


# --------------------------------------------------------------------------- compass, landmarks


def test_compass_without_nearest_robot_trims_the_disturbed_readings() -> None:
    rng = np.random.default_rng(5)
    n = 2000
    truth = rng.uniform(-math.pi, math.pi, n)
    err = rng.normal(math.radians(3.0), math.radians(2.0), n)
    bad = rng.random(n) < 0.1
    err[bad] += rng.choice([-1.0, 1.0], bad.sum()) * rng.uniform(0.4, 1.0, bad.sum())
    fit = fit_compass(_data(compass_t=np.arange(n) / 10.0, compass_heading=truth + err,
                            compass_truth=truth, compass_nearest=np.full(n, np.nan)))
    assert fit is not None
    got = {f.name: f for f in fit.figures}
    assert _near(got["compass.sigma_deg"].value, 2.0, got["compass.sigma_deg"], 0.1)
    assert _near(got["compass.bias_deg"].value, 3.0, got["compass.bias_deg"], 0.1)
    assert got["compass.offset_deg"].value == pytest.approx(-got["compass.bias_deg"].value)
    assert abs(got["compass.disturbed_share"].value - bad.mean()) < 0.02


def test_landmark_false_detections_are_counted_and_left_out_of_the_noise() -> None:
    field = load_map(F2000)
    rng = np.random.default_rng(7)
    pos = np.asarray([lm.position for lm in field.landmarks])
    n = 1500
    P = np.column_stack([rng.uniform(-3, 3, n), rng.uniform(-2, 2, n), rng.uniform(-3, 3, n)])
    j = rng.integers(0, len(pos), n)
    d = pos[j] - P[:, :2]
    r = np.hypot(d[:, 0], d[:, 1])
    b = np.arctan2(d[:, 1], d[:, 0]) - P[:, 2] + rng.normal(0, math.radians(2.0), n)
    rm = r + rng.normal(0, 1, n) * 0.1 * r
    fake = rng.random(n) < 0.1
    b[fake] = rng.uniform(-math.pi, math.pi, fake.sum())
    rm[fake] = rng.uniform(0.5, 8.0, fake.sum())
    kinds = tuple(field.landmarks[i].kind for i in j)
    lm = LandmarkReadings(np.arange(n) / 5.0, np.arange(n), b, rm, kinds, ("",) * n,
                          ("",) * n, ("",) * n, n)
    fit = fit_landmarks(_data(landmarks=lm, landmark_truth=P), field)
    assert fit is not None
    got = {f.name: f for f in fit.figures}
    assert _near(got["landmarks.bearing_sigma_deg"].value, 2.0, got["landmarks.bearing_sigma_deg"],
                 0.1)
    assert _near(got["landmarks.range_sigma_rel"].value, 0.1, got["landmarks.range_sigma_rel"],
                 0.1)
    # a fake that falls within the gate of some landmark by chance is not caught
    assert 0.06 < got["landmarks.false_rate"].value <= fake.mean() + 0.01


# --------------------------------------------------------------------------- the robot file


@settings(max_examples=200, deadline=None)
@given(st.floats(allow_nan=False, allow_infinity=False))
def test_scalars_read_back_as_the_same_float(v: float) -> None:
    back = yaml.safe_load(f"k: {format_scalar(v)}")["k"]
    assert isinstance(back, float)
    assert back == pytest.approx(v, rel=1e-5, abs=0.0)


@pytest.mark.parametrize("base", ROBOT_FILES, ids=lambda p: p.stem)
def test_every_shipped_robot_file_takes_calibrated_figures(base: Path, tmp_path: Path) -> None:
    robot = load_robot(base)
    hough = next(s.name for s in robot.localizers if s.kind == "hough")
    figs = [Figure("odometry.a1", 1.5e-5, 2e-6, "test", 10, ("odometry", "a1")),
            Figure("h.map_sigma_m", 0.0271828, 0.001, "test", 10,
                   ("localizers", hough, "map_sigma_m"))]
    text = render_robot(base.read_text(), figs, "the.log", {("odometry",): ["a note"]})
    out = tmp_path / "r.yaml"
    out.write_text(text)
    got = load_robot(out)
    assert got.odometry.a1 == pytest.approx(1.5e-5)
    spec = next(s for s in got.localizers if s.name == hough)
    assert isinstance(spec.config, HoughConfig)
    assert spec.config.map_sigma_m == pytest.approx(0.0271828)
    assert got.names() == robot.names()
    # every other key as in the base
    assert got.odometry.model_copy(update={"a1": robot.odometry.a1}) == robot.odometry
    line = next(ln for ln in text.splitlines() if ln.strip().startswith("a1:"))
    assert "+- 2e-06" in line
    assert "the.log" in line
    assert "  # a note" in text


# --------------------------------------------------------------------------- a simulated log


@pytest.fixture(scope="module")
def short_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    loaded = load_scenario(SCENARIO)
    sc = loaded.scenario.model_copy(update={"duration_s": 45.0})
    out = tmp_path_factory.mktemp("calib") / "short.jsonl"
    simulate_to_file(dataclasses.replace(loaded, scenario=sc), out, seed=21)
    return out


@pytest.fixture(scope="module")
def calibrated(short_log: Path) -> Calibration:
    return calibrate(F2000, short_log, None, CalibrationOptions(max_frames=80, reps=30))


def test_round_trip_recovers_the_simulators_figures(calibrated: Calibration) -> None:
    truth = calibration_truth(load_scenario(SCENARIO).scenario)
    checks = round_trip(calibrated.figures, truth)
    assert len(checks) == 14
    bad = [(c.name, c.figure and c.figure.text(), c.truth) for c in checks
           if c.outcome == "missed"]
    assert not bad
    # the figures the 45-s log sees well are recovered, not merely flagged
    recovered = {c.name for c in checks if c.outcome == "recovered"}
    assert {"odometry.systematic.trans_scale", "compass.sigma_deg",
            "landmarks.bearing_sigma_deg", "landmarks.range_sigma_frac"} <= recovered


def test_calibrated_hough_covariance_is_more_consistent_than_the_base(
        calibrated: Calibration) -> None:
    got = {f.name: f for f in calibrated.figures}
    rms = got["hough.normalized_error_rms"].value
    base = got["hough.normalized_error_rms_base"].value
    assert 0.75 < rms < 1.33
    assert abs(math.log(rms)) < abs(math.log(base))
    assert got["hough.outlier_rate"].value < 0.1
    keys = {f.key[-1] for f in calibrated.figures if f.key[:2] == ("localizers", "hough")}
    assert keys == {"range_sigma_rel", "map_sigma_m", "map_sigma_deg"}


def test_calibrate_command_writes_a_robot_file_fusion_check_accepts(
        short_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "robot.yaml"
    rep = tmp_path / "report"
    code = main(["calibrate", "--map", F2000, "--log", str(short_log), "--out", str(out),
                 "--report", str(rep), "--max-frames", "40"])
    assert code == 0
    assert main(["check", str(out)]) == 0
    robot = load_robot(out)
    assert robot.names() == ["odometry", "hough", "landmarks", "compass"]
    pngs = sorted(p.name for p in rep.glob("*.png"))
    assert "compass.sigma_deg.png" in pngs
    assert "odometry.a1.png" in pngs
    assert len(pngs) >= 20
    assert "compass.sigma_deg" in (rep / "report.md").read_text()
    # the log's 4 % translation scale error is the self-calibration's starting value
    assert robot.odometry.systematic.trans_scale == pytest.approx(1.04, abs=0.02)
    assert "trans_scale: " in out.read_text()
    est = tmp_path / "est.jsonl"
    assert main(["run", "--map", F2000, "--log", str(short_log), "--robot", str(out),
                 "--out", str(est), "--quiet"]) == 0
    # one estimate per cycle: 45 s at 30 Hz, the first at t = 0
    assert len(est.read_text().splitlines()) == 45 * 30 + 1


def test_a_log_without_ground_truth_is_refused_with_exit_2(
        short_log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "no-truth.jsonl"
    with short_log.open() as src, log.open("w") as dst:
        for i, line in enumerate(src):
            if i > 300:
                break
            if json.loads(line)["type"] != "ground_truth":
                dst.write(line)
    out = tmp_path / "robot.yaml"
    code = main(["calibrate", "--map", F2000, "--log", str(log), "--out", str(out)])
    assert code == 2
    assert "no ground_truth records" in capsys.readouterr().err
    assert not out.exists()


def test_out_over_an_input_is_refused(short_log: Path, capsys: pytest.CaptureFixture[str]
                                      ) -> None:
    before = short_log.stat().st_size
    code = main(["calibrate", "--map", F2000, "--log", str(short_log), "--out", str(short_log)])
    assert code == 2
    assert "would be overwritten" in capsys.readouterr().err
    assert short_log.stat().st_size == before


def test_the_grid_fits_parabola_gives_the_vertex_and_the_curvature_sigma() -> None:
    xs = [0.0, 0.5, 1.0, 2.0]
    ys = [3.0 * (x - 0.7) ** 2 + 1.0 for x in xs]
    v, s, edge = _parabola(xs, ys, int(np.argmin(ys)))
    assert v == pytest.approx(0.7)
    assert s == pytest.approx(1.0 / math.sqrt(6.0))
    assert not edge
    assert _parabola(xs, ys[::-1], 3)[2]


def _room_cycles(scale_sigma: float, n: int) -> list[RangeCycle]:
    """``n`` cycles of a 360-beam laser's scans of the tests' room from one pose (1 cm
    noise), each frame's ranges scaled by a draw of ``1 + scale_sigma``."""
    ref = build_reference(room())
    rng = np.random.default_rng(5)
    true = np.array([2.5, 1.5, 0.4])
    out = []
    for i in range(n):
        pts = simulate_scan(ref, true, rng, 360, 0.01, 0.05, 0.2, max_range=30.0, laser=True)
        pts = pts * (1.0 + rng.normal(0.0, scale_sigma))
        odo = OdometryRecord(0.1 * i, Pose(0.0, 0.0, 0.0))
        cycle = Cycle(0.1 * i, odo, (RangePointsRecord(0.1 * i, pts),), index=i)
        out.append(RangeCycle(cycle, None, true))
    return out


@pytest.mark.parametrize(("scale_sigma", "refines"), [(0.0, True), (0.06, False)])
def test_auto_refinement_is_settled_on_the_frames_before_the_fit(
    scale_sigma: float, refines: bool
) -> None:
    """The fits run the fixed noise model, under which ``refine: auto`` would never refine:
    a laser's frames are settled as refined, frames of a shared 6 % scale error not."""
    runner = rangefix._Runner("hough", HoughConfig(range_sigma_rel=0.03), room(),
                              _room_cycles(scale_sigma, 12))
    assert runner.refines() is refines
