"""fusion calibrate: figures the log does not identify keep the base's value, and say why."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import numpy as np
import pytest
import yaml
from paths import ROBOTS, SCENARIOS, SPL_MAP

from fusion.calibrate.figures import Figure, Regime
from fusion.calibrate.identify import MIN_SUPPORT, identify, why_not_identifiable
from fusion.calibrate.report import summary, write_report
from fusion.calibrate.robotfile import render_robot
from fusion.calibrate.roundtrip import round_trip
from fusion.cli import main
from fusion.robot import load_robot
from fusion.sim.scenario import load_scenario
from fusion.sim.simulate import simulate_to_file
from localizers.landmarks import LandmarksConfig

SCENARIO = SCENARIOS / "calibration-robocup.yaml"
BASE = ROBOTS / "paper-f2000.yaml"

NEAR = "landmark observations nearer than {t} m"


def _fig(value: float, sigma: float, **kw: object) -> Figure:
    return Figure("landmarks.range_sigma_min_m", value, sigma, "test", 500,
                  ("localizers", "landmarks", "range_sigma_min_m"), **kw)  # type: ignore[arg-type]


# --------------------------------------------------------------------------- the rule


def test_a_figure_without_a_finite_uncertainty_is_not_identifiable() -> None:
    assert why_not_identifiable(_fig(0.1, math.inf), 0.05) == \
        "no finite uncertainty (the fits on resampled readings failed)"


def test_too_few_readings_is_not_identifiable() -> None:
    fig = dataclasses.replace(_fig(0.1, 0.001), samples=MIN_SUPPORT - 1)
    assert why_not_identifiable(fig, 0.05) == "only 19 readings (at least 20 needed)"
    assert why_not_identifiable(dataclasses.replace(fig, samples=MIN_SUPPORT), 0.05) is None


def test_the_regime_is_counted_at_the_larger_of_the_estimate_and_the_base() -> None:
    # the constant term against 0.1 r: at 0.02 its regime is r <= 0.2 m, at the base's 0.05
    # r <= 0.5 m; 19 observations at 0.4 m, the rest far
    r = np.concatenate([np.full(19, 0.4), np.full(500, 4.0)])
    fig = _fig(0.02, 0.001, bound=0.0, regime=Regime(r, 0.1, False, NEAR))
    assert why_not_identifiable(fig, 0.05) == (
        "only 19 landmark observations nearer than 0.5 m, the regime that constrains it"
        " (at least 20 needed)")
    more = dataclasses.replace(fig, regime=Regime(np.append(r, 0.3), 0.1, False, NEAR))
    assert why_not_identifiable(more, 0.05) is None
    # without a base, at the estimate alone: nothing within 0.2 m
    assert why_not_identifiable(more, None) == (
        "only 0 landmark observations nearer than 0.2 m, the regime that constrains it"
        " (at least 20 needed)")


def test_a_growing_term_rests_on_the_far_readings_and_a_fixed_regime_on_its_threshold(
) -> None:
    r = np.concatenate([np.full(30, 0.5), np.full(10, 5.0)])
    far = Regime(r, 0.2, True, "landmark observations farther than {t} m")
    n, t = far.count(0.1)
    assert n == 10
    assert t == pytest.approx(2.0)
    n, t = far.count(0.5)
    assert n == 40
    assert t == pytest.approx(0.4)
    fixed = Regime(r, 1.0, False, "compass readings within {t} m of another robot", at=1.0)
    assert fixed.count(40.0) == (30, 1.0)


def test_an_estimate_at_its_bound_that_does_not_exclude_the_base_is_not_identifiable() -> None:
    fig = _fig(0.001, 0.01, bound=0.0)
    assert why_not_identifiable(fig, 0.005) == (
        "the estimate 0.001 +- 0.01 is at its bound 0 and its upper 95 % bound 0.021 reaches"
        " the base value 0.005")
    # the same estimate, tight enough to exclude a larger base: the data say it is small
    tight = _fig(0.001, 0.001, bound=0.0)
    assert why_not_identifiable(tight, 0.05) is None


def test_an_uncertainty_as_large_as_the_value_scale_is_not_identifiable() -> None:
    assert why_not_identifiable(_fig(0.1, 0.06), 0.05) == (
        "its 95 % interval +- 0.12 is as wide as the value scale 0.1, the estimate"
        " 0.1 +- 0.06")
    assert why_not_identifiable(_fig(0.1, 0.04), 0.05) is None
    # the scale is the larger of the estimate and the base: a base far above the estimate
    # is excluded by the data
    assert why_not_identifiable(_fig(0.1, 0.06), 0.5) is None


def test_a_bias_near_zero_is_judged_against_its_scale_not_its_value() -> None:
    bias = Figure("compass.bias_deg", 0.01, 0.2, "test", 500, (), scale=7.0)
    assert why_not_identifiable(bias, None) is None
    assert why_not_identifiable(dataclasses.replace(bias, scale=None), None) is not None


def test_identify_sets_the_typed_fields_and_the_written_value() -> None:
    kept = identify(_fig(0.1, 0.06), 0.05)
    assert not kept.identified
    assert kept.base == 0.05
    assert kept.written == 0.05
    assert kept.value == 0.1  # the estimate stays in the result, for the report
    fitted = identify(_fig(0.1, 0.01), 0.05)
    assert fitted.identified
    assert fitted.written == 0.1


# --------------------------------------------------------------------------- output


def test_the_robot_file_keeps_the_base_value_with_the_reason(tmp_path: Path) -> None:
    kept = identify(_fig(0.1, 0.06), 0.05)
    other = identify(Figure("landmarks.range_sigma_rel", 0.2, 0.01, "test", 500,
                            ("localizers", "landmarks", "range_sigma_rel")), 0.08)
    text = render_robot(BASE.read_text(), [kept, other], "the.log")
    out = tmp_path / "r.yaml"
    out.write_text(text)
    spec = next(s for s in load_robot(out).localizers if s.name == "landmarks")
    assert isinstance(spec.config, LandmarksConfig)
    assert spec.config.range_sigma_min_m == 0.05
    assert spec.config.range_sigma_rel == pytest.approx(0.2)
    line = next(ln for ln in text.splitlines() if "range_sigma_min_m:" in ln)
    assert "# base value kept, not identifiable from the.log: its 95 % interval" in line
    # a key whose base has no number to keep: the estimate, and the comment says so
    odd = dataclasses.replace(kept, base=None)
    assert odd.written == 0.1
    text = render_robot(BASE.read_text(), [odd], "the.log")
    line = next(ln for ln in text.splitlines() if "range_sigma_min_m:" in ln)
    assert "# estimate written (no base), not identifiable from the.log: its 95 %" in line


def test_the_summary_line_and_the_report_say_which_figures_were_kept(tmp_path: Path) -> None:
    kept = identify(_fig(0.1, 0.06), 0.05)
    fine = identify(Figure("compass.sigma_deg", 7.0, 0.1, "test", 500,
                           ("localizers", "compass", "sigma_deg")), 3.0)
    comment = identify(Figure("landmarks.range_sigma_m", 1e-9, 0.02, "test", 500, (),
                              bound=0.0), None)
    line = summary([kept, fine, comment], 1200, "the.log", "out.yaml")
    assert "\n" not in line
    assert line.startswith("fusion calibrate: 2 robot-file figures and 1 others from the.log"
                           " (1200 cycles) -> out.yaml; 1 kept at the base's value, not"
                           " identifiable from the.log: landmarks.range_sigma_min_m: its 95 %")
    assert line.endswith("; 1 others not identifiable (comments): landmarks.range_sigma_m")
    assert summary([fine], 10, "a", "b").endswith("; every robot-file figure identified")
    report = write_report(tmp_path, [kept, fine, comment], {}, "the.log", "out.yaml")
    text = report.read_text()
    assert "## Not identifiable from the log (2 figures)" in text
    assert "- `landmarks.range_sigma_min_m`: base value kept; its 95 % interval" in text
    assert "- `landmarks.range_sigma_m`: no value; " in text
    assert "| base (0.05): not identifiable |" in text
    assert "| comment: not identifiable |" in text
    assert "| estimate |" in text
    clean = write_report(tmp_path / "clean", [fine], {}, "the.log", "out.yaml").read_text()
    assert "## Not identifiable from the log (0 figures)\n\nNone: the log determines every" \
        " figure." in clean


def test_round_trip_counts_recovered_and_honestly_flagged_figures_apart() -> None:
    figs = [identify(_fig(0.031, 0.002), 0.05),                      # recovered
            identify(dataclasses.replace(_fig(0.0, 0.03, bound=0.0),
                                         name="a"), 0.05),          # flagged, covers 0.03
            identify(dataclasses.replace(_fig(0.0, 0.002, bound=0.0), name="b"),
                     0.001),                                          # flagged, excludes it
            identify(dataclasses.replace(_fig(0.05, 0.001), name="c"), 0.05)]
    truth = {"landmarks.range_sigma_min_m": 0.03, "a": 0.03, "b": 0.03, "c": 0.03, "d": 1.0}
    got = {c.name: c.outcome for c in round_trip(figs, truth)}
    assert got == {"landmarks.range_sigma_min_m": "recovered", "a": "flagged", "b": "missed",
                   "c": "missed", "d": "missed"}


# --------------------------------------------------------------------------- simulated logs


def _log(folder: Path, min_range_m: float) -> Path:
    """40 s on the SPL_MAP field (landmarks inside it), landmark ranges 0.1 m + 3 %, seen from
    ``min_range_m`` on; no camera."""
    loaded = load_scenario(SCENARIO)
    sc = loaded.scenario
    assert sc.sensors.landmarks is not None
    lm = sc.sensors.landmarks.model_copy(update={
        "min_range_m": min_range_m, "range_sigma_m": 0.1, "range_sigma_frac": 0.03,
        "shapes": True})
    sc = sc.model_copy(update={"duration_s": 40.0, "map": str(SPL_MAP),
                               "sensors": sc.sensors.model_copy(update={"camera": None,
                                                                        "landmarks": lm})})
    out = folder / f"lm-{min_range_m:g}.jsonl"
    simulate_to_file(dataclasses.replace(loaded, scenario=sc, map_path=SPL_MAP), out, seed=5)
    return out


def _calibrate(folder: Path, log: Path, capsys: pytest.CaptureFixture[str]
               ) -> tuple[str, dict[str, object], str, str]:
    raw = yaml.safe_load(BASE.read_text())
    del raw["localizers"]["hough"]  # no range points in these logs
    base = folder / "base.yaml"
    base.write_text(yaml.safe_dump(raw, sort_keys=False))
    out, rep = folder / "robot.yaml", folder / "report"
    capsys.readouterr()
    assert main(["calibrate", "--map", str(SPL_MAP), "--log", str(log), "--robot", str(base),
                 "--out", str(out), "--report", str(rep)]) == 0
    assert main(["check", str(out)]) == 0
    text = out.read_text()
    lm = yaml.safe_load(text)["localizers"]["landmarks"]
    return text, lm, capsys.readouterr().err, (rep / "report.md").read_text()


def test_landmarks_seen_only_far_keep_the_base_range_floor_and_say_why(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = _log(tmp_path, 3.0)
    text, lm, err, report = _calibrate(tmp_path, log, capsys)
    assert lm["range_sigma_min_m"] == 0.05  # the base's
    line = next(ln for ln in text.splitlines() if "range_sigma_min_m:" in ln)
    assert f"# base value kept, not identifiable from {log}: only 0 landmark observations" \
        " nearer than" in line
    assert f"kept at the base's value, not identifiable from {log}:" in err
    assert "landmarks.range_sigma_min_m: only 0 landmark observations nearer than" in err
    assert "- `landmarks.range_sigma_min_m`: base value kept; only 0 landmark" in report
    header = next(ln for ln in text.splitlines() if ln.startswith("# Kept at the base's"))
    assert header.startswith("# Kept at the base's value (not identifiable from the log): ")
    assert "landmarks.range_sigma_min_m" in header
    # the odometry's comment marks a random alpha the log does not identify
    assert re.search(r"# alphas of the random error alone: .*a2: [^,]* \(not identifiable\)",
                     text)
    # the proportional term of the simulator's form rests on the far ones: no regime here
    # for the constant one to separate from it
    assert f"# range_sigma_frac: not identifiable from {log}: " in text


def test_landmarks_seen_near_and_far_give_the_range_floor(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = _log(tmp_path, 0.3)
    text, lm, err, report = _calibrate(tmp_path, log, capsys)
    floor = lm["range_sigma_min_m"]
    assert isinstance(floor, float)
    assert 0.1 < floor < 0.2  # the max-form floor of 0.1 m + 3 %, well above the base's 0.05
    line = next(ln for ln in text.splitlines() if "range_sigma_min_m:" in ln)
    assert "not identifiable" not in line
    assert "landmarks.range_sigma_min_m" not in err
    assert "- `landmarks.range_sigma_min_m`" not in report
    # the simulator's form: 0.1 m + 3 % recovered
    note = next(ln for ln in text.splitlines() if "# range_sigma_m:" in ln)
    value = float(note.split(":", 1)[1].split("+-")[0])
    assert abs(value - 0.1) < 0.02
