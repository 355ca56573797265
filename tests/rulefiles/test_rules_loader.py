"""Rule files: format, load-time checks, positions, shipped files (rules/loader.py)."""

from __future__ import annotations

from functools import partial
from pathlib import Path

import pytest
from paths import RULES
from schemas import STANDARD

from fusion.errors import InputError
from fusion.types import Mode
from rules import loader
from rules.schema import NameInfo, Schema, default_schema

# the loader as fusion check runs it without a robot: the built-in localizers' figures
check_rules = partial(loader.check_rules, schema=STANDARD)
check_rules_text = partial(loader.check_rules_text, schema=STANDARD)
load_rules = partial(loader.load_rules, schema=STANDARD)
load_rules_text = partial(loader.load_rules_text, schema=STANDARD)

BAD = """\
name: bad
defaults:
  strategy: pasive
  merge:
    hough: {pose: blend}
context:
  ball_seen: {type: bool, default: false}
  t: {type: float}
  task: {type: int}
  2bad: {type: int}
rules:
  - name: a
    when: hough.vald and nearest_robot_m < 1
    then: {ignore: [compass]}
  - name: a
    when: "hough.lines > 'x'"
    then: {strategy: active, stop: true}
  - name: c
    when: |
      hough.valid and
        2 ** 3
    then: {use: [landmark]}
  - name: d
    when: true
    then: {stop: true, gates: {hough: {max_correction_m: "task"}}}
  - name: e
    when: ball_seen
    then: {strategy: sometimes, colour: red}
  - name: f
    when: hough.valid
    then: {gates: {hough: {min_quality: {hough.line: 3}}}}
"""

BAD_PROBLEMS = [
    "bad.yaml:3:3: defaults.strategy: Input should be 'passive', 'active' or 'hold', "
    "got 'pasive'",
    "bad.yaml:5:5: defaults.merge.hough: 'blend' needs a factor in (0, 1]",
    "bad.yaml:8:3: context.t: 't' is already an engine name; choose another name",
    "bad.yaml:9:3: context.task: 'task' is a standard context value of type str; cannot "
    "redeclare it as int",
    "bad.yaml:10:3: context.2bad: not a name an expression can spell (letters, digits, "
    "'_', dots between parts; no leading '_', no Python keyword)",
    "bad.yaml:13:11: rules[0].when: unknown name 'hough.vald' (did you mean "
    "'hough.valid'?)",
    "bad.yaml:15:5: rules[1].name: duplicate rule name 'a' (first at line 12)",
    "bad.yaml:16:12: rules[1].when: cannot compare a number with a string using '>'",
    "bad.yaml:21:9: rules[2].when: '**' is not allowed: write the product out (x * x)",
    "bad.yaml:22:18: rules[2].then.use[0]: unknown localizer 'landmark' (did you mean "
    "'landmarks'?); known: compass, hough, landmarks, odometry",
    "bad.yaml:25:59: rules[3].then.gates.hough.max_correction_m: must be a number, got a "
    "string",
    "bad.yaml:26:5: rules[4].name: rule 'e' can never fire: rule 'd' (line 23) always "
    "fires and stops the evaluation",
    "bad.yaml:28:12: rules[4].then.strategy: Input should be 'passive', 'active' or "
    "'hold', got 'sometimes'",
    "bad.yaml:28:33: rules[4].then.colour: unknown key",
    "bad.yaml:29:5: rules[5].name: rule 'f' can never fire: rule 'd' (line 23) always "
    "fires and stops the evaluation",
    "bad.yaml:31:54: rules[5].then.gates.hough.min_quality.hough.line: unknown name "
    "'hough.line' (did you mean 'hough.lines'?)",
]


def test_every_problem_at_once_in_line_order() -> None:
    problems = check_rules_text(BAD, "bad.yaml")
    assert [str(p) for p in problems] == BAD_PROBLEMS
    with pytest.raises(InputError) as exc:
        load_rules_text(BAD, "bad.yaml")
    assert str(exc.value).splitlines() == BAD_PROBLEMS


def test_check_rules_on_a_file(tmp_path: Path) -> None:
    f = tmp_path / "bad.yaml"
    f.write_text(BAD, encoding="utf-8")
    problems = check_rules(f)
    assert [str(p).replace(str(f), "bad.yaml") for p in problems] == BAD_PROBLEMS
    assert [str(p) for p in check_rules(tmp_path / "none.yaml")] == [
        f"{tmp_path / 'none.yaml'}:0:0: (file): no such file"]
    with pytest.raises(InputError, match=r"none\.yaml:0:0: \(file\): no such file"):
        load_rules(tmp_path / "none.yaml")


def rules_text(when: str, then: str = "{strategy: active}", extra: str = "") -> str:
    return f"name: t\n{extra}rules:\n  - name: r\n    when: {when}\n    then: {then}\n"


@pytest.mark.parametrize(("when", "col"), [
    ("hough.lines > 1 and zz", 31),          # plain scalar: value column + offset
    ("'hough.lines > 1 and zz'", 32),        # single-quoted: + 1 for the quote
    ('"hough.lines > 1 and zz"', 32),        # double-quoted
])
def test_expression_positions_inside_the_string(when: str, col: int) -> None:
    text = rules_text(when)
    problems = check_rules_text(text, "f.yaml")
    assert [(p.line, p.col) for p in problems] == [(4, col)]
    assert text.splitlines()[3][col - 1:col + 1] == "zz"


def test_expression_position_in_a_folded_scalar_is_the_value_start() -> None:
    text = rules_text(">-\n      hough.valid\n      and zz")
    (p,) = check_rules_text(text, "f.yaml")
    assert (p.line, p.col, p.key) == (4, 11, "rules[0].when")
    assert p.message == "unknown name 'zz'"


def test_structure_errors() -> None:
    text = "name: t\nrules:\n  - when: true\n    then: {merge: {hough: {}}, gates: {x: {}}}\n"
    assert [str(p) for p in check_rules_text(text, "f.yaml")] == [
        "f.yaml:3:5: rules[0].name: missing key",
        "f.yaml:4:20: rules[0].then.merge.hough: set at least one of pose, x, y, theta, "
        "factor",
        "f.yaml:4:40: rules[0].then.gates.x: set at least one of max_correction_m, "
        "max_correction_deg, min_quality, confirmations",
    ]
    assert [str(p) for p in check_rules_text("name: t\n", "f.yaml")] == [
        "f.yaml:1:1: rules: missing key"]
    assert [str(p) for p in check_rules_text("rules: []\nrules: []\n", "f.yaml")] == [
        "f.yaml:2:1: rules: duplicate key (first defined at line 1)"]
    assert [str(p) for p in check_rules_text(
        rules_text("true", "{merge: {hough: {pose: blend, factor: 1.5}}}"), "f.yaml")] == [
        "f.yaml:5:41: rules[0].then.merge.hough.factor: Input should be less than or "
        "equal to 1"]
    assert [str(p) for p in check_rules_text(
        rules_text("3"), "f.yaml")] == [
        "f.yaml:4:5: rules[0].when: must be a condition: an expression string, or "
        "true/false"]
    assert [str(p) for p in check_rules_text(
        rules_text("true", "{gates: {hough: {max_correction_m: -1, min_quality: 3}}}"),
        "f.yaml")] == [
        "f.yaml:5:28: rules[0].then.gates.hough.max_correction_m: must be >= 0",
        "f.yaml:5:50: rules[0].then.gates.hough.min_quality: must be a condition (a "
        "string) or {name: minimum} thresholds"]
    assert [str(p) for p in check_rules_text(
        rules_text("true", "{gates: {hough: {max_correction_deg: [1]}}}"), "f.yaml")] == [
        "f.yaml:5:28: rules[0].then.gates.hough.max_correction_deg: must be a number or a "
        "number expression (a string)"]
    assert [str(p) for p in check_rules_text(
        rules_text("hough.lines"), "f.yaml")] == [
        "f.yaml:4:11: rules[0].when: must be a condition (true/false), got a number"]


def test_unknown_localizers_everywhere() -> None:
    text = ("name: t\ndefaults:\n  use: [hogh]\n  ignore: [x]\n"
            "  merge: {compas: {pose: replace}}\n  gates: {lm: {confirmations: 1}}\n"
            "rules: []\n")
    assert [p.message for p in check_rules_text(text, "f.yaml")] == [
        "unknown localizer 'hogh' (did you mean 'hough'?); known: compass, hough, "
        "landmarks, odometry",
        "unknown localizer 'x'; known: compass, hough, landmarks, odometry",
        "unknown localizer 'compas' (did you mean 'compass'?); known: compass, hough, "
        "landmarks, odometry, default",
        "unknown localizer 'lm'; known: compass, hough, landmarks, odometry, default",
    ]


def test_localizers_argument_restricts_and_adds_valid() -> None:
    text = rules_text("laser.valid", "{ignore: [hough]}")
    assert [p.message for p in check_rules_text(text, localizers=["laser"])] == [
        "unknown localizer 'hough'; known: laser"]
    rs = load_rules_text(rules_text("laser.valid", "{ignore: [laser]}"),
                         localizers=["laser"])
    assert rs.localizers == ("laser",)


def test_plain_mapping_schema() -> None:
    rs = load_rules_text(rules_text("laser.valid and laser.lines > 2 and t > 1",
                                    "{ignore: [laser]}"),
                         schema={"laser.lines": int, "t": float})
    assert rs.localizers == ("laser",)
    assert rs.schema["laser.valid"].default is False
    assert rs.schema["laser.lines"].group == "localizer"
    assert rs.schema["t"].group == "engine"


def test_default_schema_from_declared_quality() -> None:
    s = default_schema({"hough": {"lines": int, "valid": bool}, "compass": {}})
    assert s.localizers == frozenset({"hough", "compass"})
    assert s["compass.valid"].type is bool
    assert s["compass.valid"].default is False
    # the engine's learned figure, for every localizer, missing until learned
    assert s["hough.explained_usual"].type is float
    assert s["compass.explained_usual"].default is None
    assert "estimate.lost" in s
    assert "task" in s
    assert "hough.inliers" not in s
    with pytest.raises(ValueError, match=r"'hough.x' cannot be a localizer name"):
        default_schema({"hough.x": {}})
    with pytest.raises(ValueError, match=r"name 't' is defined twice"):
        default_schema({"hough": {}}, context={"t": NameInfo(float)})
    with pytest.raises(ValueError, match=r"'hough._x' cannot be spelled"):
        default_schema({"hough": {"_x": int}})
    with pytest.raises(ValueError, match=r"hough\.valid must be bool"):
        default_schema({"hough": {"valid": int}})


def test_usual_explained_fraction_is_known_to_every_rule_file() -> None:
    rs = load_rules_text(rules_text("hough.explained < 0.5 * hough.explained_usual"))
    assert rs.schema["hough.explained_usual"].group == "localizer"
    with pytest.raises(InputError, match=r"unknown name 'hough.explained_usal' \(did you "
                       r"mean 'hough.explained_usual'\?\)"):
        load_rules_text(rules_text("hough.explained_usal > 0.5"))


def test_context_declarations() -> None:
    extra = ("context:\n  ball_seen: {type: bool, default: true}\n"
             "  task: {type: str, default: idle}\n  n: {type: float, default: 2}\n")
    rs = load_rules_text(rules_text("ball_seen and task == 'idle' and n > 1", extra=extra))
    assert rs.schema["ball_seen"].default is True
    assert rs.schema["task"].default == "idle"
    assert rs.schema["n"].default == 2.0
    assert isinstance(rs.schema["n"].default, float)
    bad = "context:\n  b: {type: bool, default: 3}\n  c: {type: list}\n"
    assert [str(p) for p in check_rules_text(rules_text("true", extra=bad), "f.yaml")] == [
        "f.yaml:3:3: context.b: default 3 is not a bool",
        "f.yaml:4:7: context.c.type: Input should be 'bool', 'int', 'float' or 'str', "
        "got 'list'",
    ]


def test_unconditional_stop_only_when_literally_true() -> None:
    text = ("name: t\nrules:\n  - {name: a, when: 'true or hough.valid', then: {stop: true}}\n"
            "  - {name: b, when: 'true', then: {stop: false}}\n"
            "  - {name: c, when: 'true', then: {stop: true}}\n"
            "  - {name: d, when: 'crash', then: {}}\n"
            "  - {name: e, when: 'crash', then: {}}\n")
    assert [p.message for p in check_rules_text(text)] == [
        "rule 'd' can never fire: rule 'c' (line 5) always fires and stops the evaluation",
        "rule 'e' can never fire: rule 'c' (line 5) always fires and stops the evaluation",
    ]


def test_rule_set_contents() -> None:
    text = """\
name: demo
description: a demo
defaults:
  strategy: hold
  use: [hough]
  ignore: [compass]
rules:
  - name: r1
    description: first
    when: crash
    then: {strategy: active, use: [landmarks], stop: true,
           merge: {default: {pose: replace}, hough: {theta: blend, factor: 0.2}}}
"""
    rs = load_rules_text(text, "demo.yaml")
    assert (rs.name, rs.description, rs.file) == ("demo", "a demo", "demo.yaml")
    assert rs.strategy is Mode.HOLD
    assert rs.use == frozenset({"hough"})
    assert rs.ignore == frozenset({"compass"})
    (r,) = rs.rules
    assert (r.name, r.description, r.line, r.stop) == ("r1", "first", 8, True)
    assert r.strategy is Mode.ACTIVE
    assert r.use == frozenset({"landmarks"})
    assert [(m.key, dict(m.methods), m.factor) for m in r.merge] == [
        (None, {"x": "replace", "y": "replace", "theta": "replace"}, None),
        ("hough", {"theta": "blend"}, 0.2)]
    assert rs.rule_names == ("r1",)


@pytest.mark.parametrize("name", ["robocup", "office", "trust-all"])
def test_shipped_rule_files_load(name: str) -> None:
    path = RULES / f"{name}.yaml"
    assert check_rules(path) == []
    rs = load_rules(path)
    assert rs.name == name


def test_shipped_robocup_has_the_paper_situations() -> None:
    rs = load_rules(RULES / "robocup.yaml")
    assert {"lost-active", "crash-recovery", "kick-restart-active",
            "no-compass-near-robots", "kick-positioning-hold"} <= set(rs.rule_names)
    text = (RULES / "robocup.yaml").read_text(encoding="utf-8").splitlines()
    # every rule is preceded by a comment saying which situation it handles
    for i, line in enumerate(text):
        if line.startswith("  - name: "):
            assert text[i - 1].lstrip().startswith("#"), line


def test_schema_type_check() -> None:
    with pytest.raises(ValueError, match="must be bool, int, float or str"):
        NameInfo(list)
    with pytest.raises(ValueError, match="default 'x' is not a int"):
        NameInfo(int, "x")
    s = Schema.from_types({"a.b": float})
    assert s.localizers == frozenset({"a"})


@pytest.mark.parametrize(("then", "problem"), [
    ("{strategy: passive, displaced: {sigma_m: 5, sigma_deg: 90}}",
     "f.yaml:5:5: rules[0].then: 'displaced' needs strategy: active in the same rule"),
    ("{strategy: active, displaced: {sigma_m: 5, sigma_deg: 200}}",
     "f.yaml:5:54: rules[0].then.displaced.sigma_deg: Input should be less than or equal "
     "to 180"),
    ("{strategy: active, displaced: {sigma_m: 0, sigma_deg: 90}}",
     "f.yaml:5:42: rules[0].then.displaced.sigma_m: Input should be greater than 0"),
    ("{strategy: active, displaced: {sigma_m: 5}}",
     "f.yaml:5:30: rules[0].then.displaced.sigma_deg: missing key"),
])
def test_displaced_is_checked(then: str, problem: str) -> None:
    assert [str(p) for p in check_rules_text(rules_text("hough.valid", then), "f.yaml")] == [
        problem]


def test_displaced_is_compiled() -> None:
    rs = load_rules_text(rules_text(
        "hough.valid", "{strategy: active, displaced: {sigma_m: 5, sigma_deg: 90.5}}"), "f.yaml")
    assert rs.rules[0].displaced == (5.0, 90.5)
    assert load_rules_text(rules_text("hough.valid"), "f.yaml").rules[0].displaced is None
