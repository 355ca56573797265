"""The condition language: syntax, types, missing values, safety (rules/expr.py)."""

from __future__ import annotations

from collections.abc import Mapping

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from schemas import STANDARD

from rules.expr import ExprError, Slots, compile_expression
from rules.schema import Schema, Value

SCHEMA = STANDARD


def run(text: str, values: Mapping[str, Value] | None = None) -> Value:
    """Compile ``text`` and evaluate it on ``values`` (no temporal predicates)."""
    slots = Slots()
    c = compile_expression(text, SCHEMA, slots)
    v: list[Value] = [None] * slots.size
    for name, slot in slots.names.items():
        x = (values or {}).get(name)
        v[slot] = SCHEMA[name].default if x is None else x
    return c.truth(v) if c.kind == "bool" else c.value(v)


def error(text: str, schema: Schema = SCHEMA) -> tuple[int, str]:
    with pytest.raises(ExprError) as exc:
        compile_expression(text, schema, Slots())
    return exc.value.offset, exc.value.message


# --------------------------------------------------------------------------- semantics


@pytest.mark.parametrize(("text", "values", "expected"), [
    ("hough.lines >= 3", {"hough.lines": 3}, True),
    ("hough.lines >= 3", {"hough.lines": 2}, False),
    ("hough.valid and hough.lines > 2", {"hough.valid": True, "hough.lines": 3}, True),
    ("hough.valid and hough.lines > 2", {"hough.valid": False, "hough.lines": 3}, False),
    ("hough.ambiguous or compass.disturbed", {"compass.disturbed": True}, True),
    ("not hough.ambiguous", {"hough.ambiguous": True}, False),
    ("task in ['kick_positioning', 'penalty']", {"task": "penalty"}, True),
    ("task in ['kick_positioning', 'penalty']", {"task": "attack"}, False),
    ("task not in ['kick_positioning', 'penalty']", {"task": "attack"}, True),
    ("hough.lines in [2, 3]", {"hough.lines": 3}, True),
    ("hough.lines in [-1, 3]", {"hough.lines": -1}, True),
    ("0.5 < nearest_robot_m <= 1.0", {"nearest_robot_m": 1.0}, True),
    ("0.5 < nearest_robot_m <= 1.0", {"nearest_robot_m": 0.5}, False),
    ("task == 'attack'", {"task": "attack"}, True),
    ("task != 'attack'", {"task": "defend"}, True),
    ("crash == true", {"crash": True}, True),
    ("crash == True", {"crash": False}, False),
    ("hough.correction_m * 2 - 1 > estimate.sigma_pos_m / 2 + 0.1",
     {"hough.correction_m": 1.0, "estimate.sigma_pos_m": 1.0}, True),
    ("-hough.correction_deg < -10", {"hough.correction_deg": 11.0}, True),
    ("abs(hough.correction_deg) > 10", {"hough.correction_deg": -11.0}, True),
    ("min(hough.residual_m, 0.1, 0.2) == 0.05", {"hough.residual_m": 0.05}, True),
    ("max(hough.residual_m, 0.1) == 0.1", {"hough.residual_m": 0.05}, True),
    ("landmarks.count + 1 == 3", {"landmarks.count": 2}, True),
    ("+landmarks.count == 2", {"landmarks.count": 2}, True),
    ("hough.lines > 1 and hough.lines < 5 and hough.lines != 3", {"hough.lines": 4}, True),
    ("hough.lines > 5 or hough.lines < 1 or hough.lines == 3", {"hough.lines": 4}, False),
    ("hough.lines > 5 or hough.lines < 1 or hough.lines == 3", {"hough.lines": 3}, True),
    ("true", {}, True),
    ("false or True", {}, True),
    ("hough.residual_m\n  < 0.1", {"hough.residual_m": 0.05}, True),
])
def test_semantics(text: str, values: dict[str, Value], expected: Value) -> None:
    assert run(text, values) is expected or run(text, values) == expected


@pytest.mark.parametrize("text", [
    # every comparison with a missing operand is false, != included
    "hough.lines > 2", "hough.lines < 2", "hough.lines == 2", "hough.lines != 2",
    "hough.lines >= 0", "0 <= hough.lines", "1 < hough.lines < 3",
    "task in ['attack']", "task not in ['attack']", "task == 'attack'", "task != 'x'",
    "hough.ambiguous == false", "hough.ambiguous != true",
    # arithmetic with missing is missing: the comparison is false
    "hough.lines + 1 > 0", "hough.lines * 0 == 0", "abs(hough.correction_m) >= 0",
    "max(hough.residual_m, 0.1) >= 0.1", "min(0.1, hough.residual_m) <= 1",
    "-hough.correction_m < 1",
    # a missing bool in a condition is false
    "hough.ambiguous", "hough.ambiguous and true",
    # hough.valid is never missing: false without a report
    "hough.valid",
    "present(hough.lines)", "missing(hough.valid)",
])
def test_missing_is_false(text: str) -> None:
    assert run(text, {}) is False


def test_missing_helpers_and_not() -> None:
    assert run("missing(hough.lines)") is True
    assert run("missing(hough.lines + 1)") is True
    assert run("missing(hough.lines)", {"hough.lines": 0}) is False
    assert run("present(task)", {"task": "attack"}) is True
    # not flips the false of a missing comparison: documented pitfall
    assert run("not (hough.lines > 2)") is True
    assert run("not hough.ambiguous") is True
    assert run("hough.valid == false") is True


def test_division_by_zero_is_missing() -> None:
    assert run("missing(landmarks.count / landmarks.used)",
               {"landmarks.count": 3, "landmarks.used": 0}) is True
    assert run("landmarks.count / landmarks.used > 1",
               {"landmarks.count": 3, "landmarks.used": 0}) is False
    assert run("landmarks.count / landmarks.used == 1.5",
               {"landmarks.count": 3, "landmarks.used": 2}) is True


@settings(max_examples=60, deadline=None)
@given(st.floats(-1e6, 1e6), st.floats(-1e6, 1e6))
def test_comparisons_match_python(a: float, b: float) -> None:
    vals = {"hough.residual_m": a, "hough.correction_m": b}
    assert run("hough.residual_m < hough.correction_m", vals) is (a < b)
    assert run("hough.residual_m - hough.correction_m >= 0", vals) is (a - b >= 0)
    assert run("max(hough.residual_m, hough.correction_m) == "
               "hough.residual_m", vals) is (max(a, b) == a)


def test_reads_in_source_order_without_repeats() -> None:
    c = compile_expression("task == 'a' and hough.lines > 1 or task == 'b'", SCHEMA,
                           Slots())
    assert [label for label, _ in c.reads] == ["task", "hough.lines"]


def test_constant() -> None:
    assert compile_expression("true", SCHEMA, Slots()).constant is True
    assert compile_expression("hough.valid", SCHEMA, Slots()).constant is None


# --------------------------------------------------------------------------- type errors


@pytest.mark.parametrize(("text", "offset", "message"), [
    ("hough.valid > 1", 0, "cannot compare a bool with a number using '>'"),
    ("crash == 1", 0, "cannot compare a bool with a number using '=='"),
    ("task == 3", 0, "cannot compare a string with a number using '=='"),
    ("task < 'b'", 0, "'<' needs numbers, got a string"),
    ("hough.lines and true", 0, "'and' needs true/false, got a number"),
    ("true or task", 8, "'or' needs true/false, got a string"),
    ("not hough.lines", 4, "'not' needs true/false, got a number"),
    ("task + 1 > 0", 0, "'+' needs numbers, got a string"),
    ("'a' * 10", 0, "'*' needs numbers, got a string"),
    ("-crash", 0, "unary '-' needs a number, got a bool"),
    ("task in task", 8, "'in' needs a list literal on its right, e.g. "
     "task in ['kick_positioning', 'penalty']"),
    ("task in ['a', 1]", 14, "'in' compares a string with a number"),
    ("task in [task]", 9, "the list of 'in' may hold only literals"),
    ("1 < hough.lines in [1]", 0, "'in' cannot be chained with other comparisons: join "
     "them with 'and'"),
    ("abs(task) > 1", 4, "abs() needs a number, got a string"),
    ("since(hough.lines) > 1", 6, "since() needs true/false, got a number"),
    ("held(crash, hough.lines)", 12, "held()'s duration must be a number of seconds "
     "written out, e.g. 2.0"),
    ("within(crash, -1)", 14, "within()'s duration must be between 0 and 1e+06 s"),
    ("min(1) > 0", 0, "min() takes 2 to 8 arguments, got 1"),
    ("abs(1, 2) > 0", 0, "abs() takes 1 argument, got 2"),
    ("max(x=1) > 0", 0, "max() takes no keyword arguments"),
    ("hough.valid is true", 0, "'is' is not allowed: use == or != (and missing(x) for "
     "a missing value)"),
    ("hough.lines % 2 == 0", 0, "operator '%' is not allowed"),
    ("hough.lines // 2 == 0", 0, "operator '//' is not allowed"),
    ("~hough.lines == 0", 0, "operator '~' is not allowed"),
    ("hough.vald", 0, "unknown name 'hough.vald' (did you mean 'hough.valid'?)"),
    ("hough.valid and compas.disturbed", 16,
     "unknown name 'compas.disturbed' (did you mean 'compass.disturbed'?)"),
    ("zzz > 1", 0, "unknown name 'zzz'"),
    ("abs", 0, "'abs' is a function: call it, e.g. abs(...)"),
    ("hough.lines >", 13, "syntax error: the expression ends too early"),
    ("a b", 2, "syntax error: invalid syntax"),
    ("", 0, "empty expression"),
    ("None", 0, "the literal None is not allowed (only numbers, strings, true and false)"),
])
def test_errors(text: str, offset: int, message: str) -> None:
    assert error(text) == (offset, message)


# --------------------------------------------------------------------------- safety


@pytest.mark.parametrize(("text", "message"), [
    ("__import__('os')", "names starting with '_' are not allowed: '__import__'"),
    ("__import__('os').system('true')",
     "only abs, min, max, missing, present, since, held, within and latch can be called"),
    ("().__class__.__bases__",
     "attribute access is allowed only in dotted names such as hough.valid"),
    ("''.__class__", "attribute access is allowed only in dotted names such as hough.valid"),
    ("(1).real", "attribute access is allowed only in dotted names such as hough.valid"),
    ("'abc'.upper()", "only abs, min, max, missing, present, since, held, within and "
     "latch can be called"),
    ("hough.__class__", "names starting with '_' are not allowed: 'hough.__class__'"),
    ("__builtins__", "names starting with '_' are not allowed: '__builtins__'"),
    ("_x > 1", "names starting with '_' are not allowed: '_x'"),
    ("lambda: 1", "lambda is not allowed"),
    ("(lambda: 1)()", "only abs, min, max, missing, present, since, held, within and "
     "latch can be called"),
    ("[x for x in [1]]", "comprehensions are not allowed"),
    ("any(x for x in [1])", "'any' is not a function; the "
     "functions are abs, min, max, missing, present, since, held, within, latch"),
    ("{x for x in [1]}", "comprehensions are not allowed"),
    ("{x: 1 for x in [1]}", "comprehensions are not allowed"),
    ("9**9**9", "'**' is not allowed: write the product out (x * x)"),
    ("hough.lines ** 2 > 1", "'**' is not allowed: write the product out (x * x)"),
    ("'a' * 1000000000", "'*' needs numbers, got a string"),
    ("[1] * 1000000000", "a list is allowed only on the right of 'in'"),
    ("(1, 2)", "a tuple is allowed only on the right of 'in'"),
    ("{'a': 1}", "dictionaries are not allowed"),
    ("f'{t}'", "f-strings are not allowed"),
    ("(x := 1)", "':=' is not allowed"),
    ("max(*[1, 2])", "'*' unpacking is not allowed"),
    ("task[0] == 'a'", "subscripts ('x[...]') are not allowed"),
    ("1 if true else 2", "'a if c else b' is not allowed: write two rules"),
    ("eval('1')", "'eval' is not a function; the functions are abs, min, max, missing, "
     "present, since, held, within, latch"),
    ("open('/etc/passwd')", "'open' is not a function; the functions are abs, min, max, "
     "missing, present, since, held, within, latch"),
    ("getattr(t, 'x')", "'getattr' is not a function; the functions are abs, min, max, "
     "missing, present, since, held, within, latch"),
    ("b'x' == b'x'", "the literal b'x' is not allowed (only numbers, strings, true and "
     "false)"),
    ("1j == 1j", "the literal 1j is not allowed (only numbers, strings, true and false)"),
    ("... == 1", "the literal ... is not allowed (only numbers, strings, true and false)"),
    ("hough.lines > 1e999", "number too large (at most 1e+15)"),
    ("hough.lines > " + "9" * 40, "number too large (at most 1e+15)"),
    ("task == '" + "a" * 201 + "'", "string too long (201 characters; at most 200)"),
    ("task in [" + ", ".join(["'a'"] * 65) + "]", "list too long (65 items; at most 64)"),
    ("hough.lines > " + " + ".join(["1"] * 200), "expression too complex (605 syntax "
     "nodes; at most 300)"),
    ("x" * 1001, "expression too long (1001 characters; at most 1000)"),
    ("-" * 50 + "hough.lines > 0", "expression nested too deeply (more than 40 levels)"),
    ("(" * 300 + "1" + ")" * 300, "syntax error: too many nested parentheses"),
])
def test_escapes_are_rejected(text: str, message: str) -> None:
    assert error(text)[1] == message


def test_no_eval_exec_or_compile_in_rules() -> None:
    import ast
    import pathlib

    import rules
    for path in pathlib.Path(rules.__file__).parent.glob("*.py"):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        calls = {n.func.id for n in ast.walk(tree)
                 if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)}
        assert not calls & {"eval", "exec", "compile", "__import__"}, path


def test_big_arithmetic_is_bounded() -> None:
    # the largest product the bounds allow saturates to inf: floats do not grow
    assert run(" * ".join(["1e15"] * 30) + " > 0") is True
    assert run("hough.residual_m * 1e15 * 1e15 > 1e15", {"hough.residual_m": 1e15}) is True


_FLAGS = ("hough.valid", "hough.ambiguous", "compass.disturbed", "landmarks.valid", "odometry.jump")


@given(st.lists(st.tuples(st.sampled_from(_FLAGS), st.booleans() | st.none()), min_size=2,
                max_size=5), st.sampled_from(("and", "or")))
@settings(max_examples=60, deadline=None)
def test_and_or_of_any_length_evaluate_as_python_does(
        operands: list[tuple[str, bool | None]], word: str) -> None:
    """A missing flag counts as false; the chain's value is Python's on the truths."""
    values = dict(operands)
    names = [name for name, _ in operands]
    truths = [values[n] is True for n in names]
    expected = all(truths) if word == "and" else any(truths)
    assert run(f" {word} ".join(names), values) is expected
