"""Per-cycle evaluation: conflicts, temporal predicates, trace, state (rules/interpreter.py)."""

from __future__ import annotations

import json
import math
from functools import partial
from typing import Any

import numpy as np
import pytest
from paths import DOCS, RULES
from schemas import STANDARD

from fusion.types import Mode, Pose, Report, ReportStatus
from rules import loader
from rules.decision import Gate, MergeSpec
from rules.interpreter import Interpreter
from rules.schema import Value, namespace_from_reports

load_rules_text = partial(loader.load_rules_text, schema=STANDARD)


def interp(rules: str, defaults: str = "") -> Interpreter:
    return Interpreter(load_rules_text(f"name: t\n{defaults}rules:\n{rules}", "t.yaml"))


def one(when: str) -> Interpreter:
    return interp(f"  - {{name: r, when: \"{when}\", then: {{}}}}\n")


def fires(it: Interpreter, t: float, values: dict[str, Value] | None = None) -> bool:
    return it.evaluate(t, values or {}).fired == ("r",)


# --------------------------------------------------------------------------- conflicts

CONFLICT = """\
  - {name: p, when: "task == 'a'", then: {strategy: passive, ignore: [compass]}}
  - {name: act, when: crash, then: {strategy: active, use: [landmarks]}}
  - {name: h, when: "task == 'a'", then: {strategy: hold, ignore: [hough]}}
  - {name: s, when: kick_restart, then: {stop: true, ignore: [odometry]}}
  - {name: after, when: "true", then: {strategy: hold, ignore: [landmarks]}}
"""
CONFLICT_DEFAULTS = "defaults: {strategy: passive, use: [hough, compass, odometry]}\n"


def test_strategy_precedence_active_hold_passive() -> None:
    it = interp(CONFLICT, CONFLICT_DEFAULTS)
    d = it.evaluate(0.0, {"task": "a", "crash": True, "kick_restart": True})
    assert d.fired == ("p", "act", "h", "s")
    assert d.strategy is Mode.ACTIVE  # active beats hold beats passive, whatever the order
    d = it.evaluate(1.0, {"task": "a", "kick_restart": True})
    assert d.strategy is Mode.HOLD
    d = it.evaluate(2.0, {"kick_restart": True})
    assert d.fired == ("s",)
    assert d.strategy is Mode.PASSIVE  # the defaults' strategy when no rule sets one


def test_use_and_ignore_accumulate_ignore_wins() -> None:
    it = interp(CONFLICT, CONFLICT_DEFAULTS)
    d = it.evaluate(0.0, {"task": "a", "crash": True, "kick_restart": True})
    assert d.ignore == ("compass", "hough", "odometry")
    assert d.use == ("landmarks",)  # defaults + landmarks, minus the ignored
    assert d.allows("landmarks")
    assert not d.allows("hough")
    d = it.evaluate(1.0, {})
    assert d.fired == ("after",)
    assert d.ignore == ("landmarks",)
    assert d.use == ("compass", "hough", "odometry")
    assert d.strategy is Mode.HOLD
    assert not d.allows("hough")  # hold applies nothing


def test_stop_ends_evaluation() -> None:
    it = interp(CONFLICT, CONFLICT_DEFAULTS)
    d = it.evaluate(0.0, {"kick_restart": True})
    assert d.stop
    assert d.stopped_by == "s"
    assert "after" not in d.fired
    d = it.evaluate(1.0, {})
    assert not d.stop
    assert d.stopped_by is None


MERGE = """\
defaults:
  merge:
    default: {pose: replace}
    compass: {theta: blend, factor: 0.3}
  gates:
    hough: {max_correction_m: 0.5, confirmations: 2}
rules:
  - name: one
    when: crash
    then:
      merge: {hough: {x: ekf}, default: {theta: inverse_covariance}}
      gates: {default: {max_correction_deg: 30}, hough: {max_correction_m: 1.0}}
  - name: two
    when: kick_restart
    then:
      merge: {default: {pose: ekf, factor: 0.9}}
      gates: {hough: {confirmations: 0}}
"""


def test_merge_and_gates_cascade_later_overrides_earlier() -> None:
    it = Interpreter(load_rules_text("name: t\n" + MERGE))
    d = it.evaluate(0.0, {})
    assert d.merge["hough"] == MergeSpec("replace", "replace", "replace", 0.5)
    assert d.merge["compass"] == MergeSpec("replace", "replace", "blend", 0.3)
    assert d.gates["hough"] == Gate(0.5, None, 2, True)
    assert d.gates["compass"] == Gate(None, None, 0, True)
    d = it.evaluate(1.0, {"crash": True})
    # a rule's localizer entry overrides its own default entry
    assert d.merge["hough"] == MergeSpec("ekf", "replace", "inverse_covariance", 0.5)
    assert d.merge["compass"] == MergeSpec("replace", "replace", "inverse_covariance", 0.3)
    assert d.gates["hough"] == Gate(1.0, 30.0, 2, True)
    assert d.gates["landmarks"] == Gate(None, 30.0, 0, True)
    d = it.evaluate(2.0, {"crash": True, "kick_restart": True})
    # the later rule's default overrides the earlier rule's localizer entry
    assert d.merge["hough"] == MergeSpec("ekf", "ekf", "ekf", 0.9)
    assert d.gates["hough"] == Gate(1.0, 30.0, 0, True)
    assert d.gates["hough"].max_correction_rad == pytest.approx(math.radians(30))


def test_builtin_merge_default_is_inverse_covariance() -> None:
    d = one("true").evaluate(0.0, {})
    assert set(d.merge) == {"compass", "hough", "landmarks", "odometry"}
    assert all(m == MergeSpec() for m in d.merge.values())
    assert MergeSpec().x == "inverse_covariance"
    assert d.strategy is Mode.PASSIVE


def test_gate_expressions_are_evaluated_each_cycle() -> None:
    it = interp("""  - name: g
    when: "true"
    then:
      gates:
        hough:
          max_correction_m: "0.5 + 0.1 * odometry.dist_since_fix_m"
          min_quality: {hough.lines: 2, hough.inliers: 15}
""")
    g = it.evaluate(0.0, {"odometry.dist_since_fix_m": 5.0, "hough.lines": 2,
                          "hough.inliers": 15}).gates["hough"]
    assert g.max_correction_m == pytest.approx(1.0)
    assert g.quality_ok is True
    g = it.evaluate(1.0, {"hough.lines": 3, "hough.inliers": 14}).gates["hough"]
    assert g.max_correction_m == 0.0  # missing limit: no correction passes
    assert g.quality_ok is False


# --------------------------------------------------------------------------- temporal


def test_since() -> None:
    it = interp("  - {name: r, when: 'since(crash) < 2.0', then: {}}\n")
    assert not fires(it, 0.0)          # never true: inf
    assert fires(it, 1.0, {"crash": True})
    assert fires(it, 2.5)              # 1.5 s since
    assert not fires(it, 3.0)          # 2.0 s since: not < 2
    d = it.evaluate(3.5, {})
    assert d.fired == ()
    it2 = interp("  - {name: r, when: 'since(crash) > 1e9', then: {}}\n")
    d = it2.evaluate(0.0, {})
    assert d.fired == ("r",)           # inf > 1e9
    assert d.to_dict()["trace"] == [{"rule": "r", "values": {"crash": False,
                                                             "since(crash)": "inf"}}]


def test_within_for_two_seconds_after_a_crash() -> None:
    it = one("within(crash, 2.0)")
    assert not fires(it, 0.0)
    assert fires(it, 0.1, {"crash": True})
    assert fires(it, 1.0)
    assert fires(it, 2.1)              # exactly 2 s after: within
    assert not fires(it, 2.2)


def test_held() -> None:
    it = one("held(nearest_robot_m < 1.0, 1.0)")
    assert not fires(it, 0.0, {"nearest_robot_m": 0.5})
    assert not fires(it, 0.5, {"nearest_robot_m": 0.5})
    assert fires(it, 1.0, {"nearest_robot_m": 0.5})
    assert fires(it, 1.2, {"nearest_robot_m": 0.5})
    assert not fires(it, 1.3, {})      # missing is false: the run ends
    assert not fires(it, 1.4, {"nearest_robot_m": 0.5})
    assert fires(it, 2.4, {"nearest_robot_m": 0.5})
    it0 = one("held(crash, 0)")
    assert fires(it0, 0.0, {"crash": True})


def test_latch_hysteresis() -> None:
    it = one("latch(estimate.sigma_pos_m > 0.5, estimate.sigma_pos_m < 0.2)")
    seq = [(0.1, False), (0.4, False), (0.6, True), (0.4, True), (0.3, True), (0.1, False),
           (0.4, False)]
    for i, (sigma, expected) in enumerate(seq):
        assert fires(it, float(i), {"estimate.sigma_pos_m": sigma}) is expected, i
    both = one("latch(crash, crash)")  # set wins over reset
    assert fires(both, 0.0, {"crash": True})


def test_temporal_state_updates_even_when_the_rule_is_not_reached() -> None:
    rules = """\
  - {name: stopper, when: kick_restart, then: {stop: true}}
  - {name: late, when: "crash and within(estimate.lost, 5.0)", then: {}}
"""
    it = interp(rules)
    # estimate.lost is true while the rule is unreachable (stop) and while its and
    # short-circuits (crash false): the predicate must still see it.
    it.evaluate(0.0, {"kick_restart": True, "estimate.lost": True})
    it.evaluate(1.0, {"estimate.lost": False})
    assert it.evaluate(2.0, {"crash": True}).fired == ("late",)
    assert it.evaluate(6.0, {"crash": True}).fired == ()


def test_nested_temporal_predicates() -> None:
    it = one("within(held(crash, 1.0), 2.0)")
    assert not fires(it, 0.0, {"crash": True})
    assert fires(it, 1.0, {"crash": True})
    assert fires(it, 2.5)
    assert not fires(it, 3.5)


def test_reset_forgets_history() -> None:
    it = one("within(crash, 10.0)")
    assert fires(it, 0.0, {"crash": True})
    assert fires(it, 1.0)
    it.reset()
    assert not fires(it, 0.5)          # time may restart after reset
    assert it.evaluate(0.6, {}).fired == ()


def test_time_must_not_go_back() -> None:
    it = one("true")
    it.evaluate(1.0, {})
    with pytest.raises(ValueError, match=r"cycle time went back from 1\.0 to 0\.5"):
        it.evaluate(0.5, {})
    with pytest.raises(ValueError, match="cycle time must be finite, got nan"):
        it.evaluate(float("nan"), {})
    it.evaluate(1.0, {})               # equal times are fine


def test_engine_names_filled_in() -> None:
    it = one("t >= 1 and dt > 0.4 and cycle == 1 and mode == 'passive'")
    assert not fires(it, 0.5)
    assert fires(it, 1.0)
    it2 = interp("  - {name: r, when: \"mode == 'active'\", then: {strategy: hold}}\n"
                 "  - {name: a, when: 'cycle == 0', then: {strategy: active}}\n")
    assert it2.evaluate(0.0, {}).strategy is Mode.ACTIVE
    assert it2.evaluate(1.0, {}).strategy is Mode.HOLD   # mode = previous strategy
    assert it2.evaluate(2.0, {"mode": "active"}).strategy is Mode.HOLD  # engine's value
    assert it2.evaluate(3.0, {}).strategy is Mode.PASSIVE


# --------------------------------------------------------------------------- values


def test_wrong_types_are_missing_and_reported() -> None:
    it = one("nearest_robot_m < 1.0 or crash or task == 'a' or hough.lines > 1")
    d = it.evaluate(0.0, {"nearest_robot_m": "close", "crash": 1, "task": 3,
                          "hough.lines": True})
    assert d.fired == ()
    assert d.invalid == ("crash", "hough.lines", "nearest_robot_m", "task")
    d = it.evaluate(1.0, {"nearest_robot_m": float("nan")})
    assert d.invalid == ("nearest_robot_m",)
    assert not d.fired


def test_numpy_values_are_accepted() -> None:
    it = one("hough.lines == 3 and hough.residual_m < 0.1 and hough.ambiguous")
    values: dict[str, object] = {"hough.lines": np.int64(3),
                                 "hough.residual_m": np.float32(0.05),
                                 "hough.ambiguous": np.bool_(True)}
    d = it.evaluate(0.0, values)  # type: ignore[arg-type]
    assert d.fired == ("r",)
    assert d.invalid == ()


def test_trace_and_json() -> None:
    it = Interpreter.from_file(RULES / "robocup.yaml", STANDARD)
    d = it.evaluate(12.0, {"nearest_robot_m": 0.6, "hough.valid": True,
                           "task": "kick_positioning", "estimate.sigma_pos_m": 0.05,
                           "hough.residual_m": 0.04})
    assert d.fired == ("no-compass-near-robots", "kick-positioning-hold")
    assert d.trace[0].values == {"nearest_robot_m": 0.6,
                                 "since(nearest_robot_m < 1.0)": 0.0,
                                 "compass.disturbed": None}
    assert d.trace[1].values == {"task": "kick_positioning", "estimate.sigma_pos_m": 0.05,
                                 "hough.residual_m": 0.04, "estimate.held_m": 0.0}
    rec: dict[str, Any] = d.to_dict()
    assert json.loads(json.dumps(rec, allow_nan=False)) == rec
    assert rec["strategy"] == "hold"
    assert rec["fired"] == ["no-compass-near-robots", "kick-positioning-hold"]
    assert rec["ignore"] == ["compass"]
    assert rec["use"] == ["hough", "landmarks", "odometry"]
    assert rec["merge"]["compass"] == {"x": "inverse_covariance",
                                       "y": "inverse_covariance",
                                       "theta": "inverse_covariance", "factor": 0.5}
    assert rec["gates"]["hough"] == {"max_correction_m": 0.5, "max_correction_deg": 20.0,
                                     "confirmations": 3, "quality_ok": False}
    assert rec["stopped_by"] is None
    assert rec["invalid"] == []
    assert rec["t"] == 12.0


def test_namespace_from_reports() -> None:
    reports = [
        Report("hough", 1.0, ReportStatus.POSE, Pose(0, 0, 0),
               quality={"lines": 3, "residual_m": float("nan")}),
        Report("compass", 1.0, ReportStatus.NONE, reason="no data"),
    ]
    ns = namespace_from_reports(reports, {"t": 1.0, "estimate.lost": False},
                                {"task": "attack", "t": 99.0})
    assert ns == {"hough.valid": True, "hough.lines": 3, "hough.residual_m": None,
                  "compass.valid": False, "t": 1.0, "estimate.lost": False,
                  "task": "attack"}


def test_shipped_robocup_scenarios() -> None:
    it = Interpreter.from_file(RULES / "robocup.yaml", STANDARD)
    base: dict[str, Value] = {"hough.valid": True, "hough.lines": 4, "hough.inliers": 40,
                              "estimate.sigma_pos_m": 0.2, "task": "attack"}
    assert it.evaluate(0.0, base).strategy is Mode.PASSIVE
    d = it.evaluate(0.1, {**base, "estimate.lost": True})
    assert (d.strategy, d.fired) == (Mode.ACTIVE, ("lost-active",))
    assert it.evaluate(0.2, {**base, "crash": True}).strategy is Mode.ACTIVE
    assert it.evaluate(2.0, base).strategy is Mode.ACTIVE     # still within 2 s
    assert it.evaluate(2.3, base).strategy is Mode.PASSIVE
    # kicking: hold unless the error is larger than what a fix would introduce
    kick = {**base, "task": "kick_positioning", "hough.residual_m": 0.05}
    assert it.evaluate(3.0, {**kick, "estimate.sigma_pos_m": 0.05}).strategy is Mode.HOLD
    assert it.evaluate(3.1, {**kick, "estimate.sigma_pos_m": 0.3}).strategy is Mode.PASSIVE
    # robot close: compass ignored, and for 1 s after it has gone
    assert "compass" in it.evaluate(4.0, {**base, "nearest_robot_m": 0.5}).ignore
    assert "compass" in it.evaluate(4.9, {**base, "nearest_robot_m": 3.0}).ignore
    assert "compass" not in it.evaluate(5.1, {**base, "nearest_robot_m": 3.0}).ignore


def test_shipped_robocup_long_without_fix_needs_time_distance_and_uncertainty() -> None:
    """Active after 5 s without a valid Hough fix, a metre travelled and the estimate 25 cm
    uncertain, until a fix with 30 inliers; without the uncertainty (a laser scanning
    every 2 s, its estimate good to centimetres) the estimate is kept."""
    blind: dict[str, Value] = {"hough.valid": False, "odometry.dist_since_fix_m": 2.0,
                               "task": "attack"}

    def strategies(sigma_m: float) -> list[Mode]:
        it = Interpreter.from_file(RULES / "robocup.yaml", STANDARD)
        out = [it.evaluate(0.1 * k, {**blind, "estimate.sigma_pos_m": sigma_m}).strategy
               for k in range(61)]
        back = {"hough.valid": True, "hough.inliers": 10, "estimate.sigma_pos_m": sigma_m}
        out.append(it.evaluate(6.1, {**blind, **back}).strategy)
        out.append(it.evaluate(6.2, {**blind, **back, "hough.inliers": 30}).strategy)
        return out

    uncertain = strategies(0.3)
    assert uncertain[:50] == [Mode.PASSIVE] * 50  # 0-4.9 s
    assert uncertain[51:61] == [Mode.ACTIVE] * 10  # from 5.1 s
    assert uncertain[61:] == [Mode.ACTIVE, Mode.PASSIVE]  # latched until 30 inliers
    assert set(strategies(0.1)) == {Mode.PASSIVE}


def test_shipped_trust_all_applies_everything() -> None:
    it = Interpreter.from_file(RULES / "trust-all.yaml", STANDARD)
    d = it.evaluate(0.0, {"compass.disturbed": True, "nearest_robot_m": 0.1})
    assert d.use == ("compass", "hough", "landmarks", "odometry")
    assert d.strategy is Mode.PASSIVE
    assert d.fired == ()


def test_docs_python_examples_run(capsys: pytest.CaptureFixture[str],
                                  monkeypatch: pytest.MonkeyPatch) -> None:
    docs = DOCS / "rules.md"
    text = docs.read_text(encoding="utf-8")
    blocks = [b.split("```", 1)[0] for b in text.split("```python\n")[1:]]
    assert len(blocks) >= 2
    monkeypatch.chdir(docs.parent.parent)
    for block in blocks:
        capsys.readouterr()
        exec(compile(block, str(docs), "exec"), {})  # the docs' own examples
        printed = capsys.readouterr().out.strip().splitlines()
        expected = [ln[2:] for ln in block.splitlines() if ln.startswith("# ") and
                    printed and ln[2:] == printed[-1]]
        assert not printed or expected, (printed, block)


def test_displaced_is_the_largest_of_the_fired_rules() -> None:
    it = interp("""\
  - {name: a, when: crash, then: {strategy: active, displaced: {sigma_m: 1, sigma_deg: 90}}}
  - {name: b, when: kick_restart, then: {strategy: active, displaced: {sigma_m: 5, sigma_deg: 45}}}
  - {name: c, when: "true", then: {}}
""")
    assert it.evaluate(0.0, {}).displaced is None
    assert it.evaluate(1.0, {"crash": True}).displaced == (1.0, 90.0)
    d = it.evaluate(2.0, {"crash": True, "kick_restart": True})
    assert d.displaced == (5.0, 90.0)
    assert d.to_dict()["displaced"] == [5.0, 90.0]
    assert it.evaluate(3.0, {}).to_dict()["displaced"] is None
