"""The per-cycle fast paths give exactly what the general code gives.

Each fast path (the NaN test of rules/schema.py ``namespace_from_reports``, the
interpreter's gate cache, fusion/logio.py's range points and estimates writing) is
compared with a straightforward reference written here: the code the fast path replaced.
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import orjson
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fusion.logio import EstimatesWriter, read_records
from fusion.types import Estimate, Mode, Pose, RangePointsRecord, Report, ReportStatus
from rules.decision import Gate
from rules.interpreter import Interpreter
from rules.loader import load_rules_text
from rules.schema import Value, maybe_nan, namespace_from_reports

# --------------------------------------------------------------------------- namespace


def reference_namespace(reports: list[Report], engine: Mapping[str, Value],
                        context: Mapping[str, Value]) -> dict[str, Value]:
    out: dict[str, Value] = dict(context)
    for rep in reports:
        out[f"{rep.source}.valid"] = rep.valid
        for k, v in rep.quality.items():
            out[f"{rep.source}.{k}"] = v
    out.update(engine)
    for k, v in out.items():
        if isinstance(v, float) and math.isnan(v):
            out[k] = None
    return out


values = st.one_of(
    st.none(), st.booleans(), st.integers(-5, 5), st.text(max_size=3),
    st.sampled_from([0.5, -0.0, math.inf, -math.inf, math.nan, np.float64("nan"),
                     np.float64(2.5)]),
)
figure_names = st.sampled_from(["lines", "inliers", "valid", "residual_m", "x", "t"])
reports_st = st.lists(
    st.builds(
        lambda src, ok, q: Report(src, 0.0, ReportStatus.POSE if ok else ReportStatus.NONE,
                                  quality=q),
        st.sampled_from(["hough", "compass", "odometry", "t"]),
        st.booleans(),
        st.dictionaries(figure_names, values, max_size=5),
    ),
    max_size=4,
)
flat_names = st.sampled_from(["t", "dt", "task", "hough.lines", "compass.valid", "crash"])


def same(a: dict[str, Value], b: dict[str, Value]) -> bool:
    """Same keys in the same order, same values of the same types (NaN: none left)."""
    return list(a) == list(b) and all(
        type(x) is type(y) and (x == y or x is y) for x, y in zip(a.values(), b.values(),
                                                                   strict=True))


@settings(max_examples=150, deadline=None)
@given(reports_st, st.dictionaries(flat_names, values, max_size=4),
       st.dictionaries(flat_names, values, max_size=4))
def test_namespace_is_the_reference_one(reports: list[Report], engine: dict[str, Value],
                                        context: dict[str, Value]) -> None:
    got = namespace_from_reports(iter(reports), engine, context)
    assert same(got, reference_namespace(reports, engine, context))


def test_maybe_nan() -> None:
    assert not maybe_nan([None, True, 3, 2.5, "x", math.inf])
    assert maybe_nan([1, math.nan])
    assert maybe_nan([np.float64("nan")])
    assert maybe_nan([np.array([1.0, 2.0])])  # type: ignore[list-item]  # undecided: True


# --------------------------------------------------------------------------- gates

GATED = """\
name: g
defaults:
  gates:
    hough: {max_correction_m: 0.5, max_correction_deg: 20, confirmations: 3,
            min_quality: {hough.inliers: 15}}
    landmarks: {min_quality: "landmarks.used >= 2"}
rules:
  - name: wide
    when: odometry.dist_since_fix_m > 3.0
    then:
      gates: {hough: {max_correction_m: "0.5 + 0.1 * odometry.dist_since_fix_m"}}
"""


def test_gates_follow_min_quality_and_expression_limits_every_cycle() -> None:
    it = Interpreter(load_rules_text(GATED, "g.yaml"))
    cycles: list[tuple[dict[str, Value], Gate, Gate]] = [
        ({"hough.inliers": 20, "landmarks.used": 1},
         Gate(0.5, 20.0, 3, True), Gate(None, None, 0, False)),
        ({"hough.inliers": 10, "landmarks.used": 3},
         Gate(0.5, 20.0, 3, False), Gate(None, None, 0, True)),
        ({"hough.inliers": 20, "landmarks.used": 1},  # the first cycle's gates again
         Gate(0.5, 20.0, 3, True), Gate(None, None, 0, False)),
        ({"hough.inliers": 20, "odometry.dist_since_fix_m": 5.0},
         Gate(0.5 + 0.1 * 5.0, 20.0, 3, True), Gate(None, None, 0, False)),
        ({"hough.inliers": 20, "odometry.dist_since_fix_m": 6.0},
         Gate(0.5 + 0.1 * 6.0, 20.0, 3, True), Gate(None, None, 0, False)),
        ({}, Gate(0.5, 20.0, 3, False), Gate(None, None, 0, False)),
    ]
    for i, (vals, hough, landmarks) in enumerate(cycles):
        d = it.evaluate(float(i), vals)
        assert d.gates["hough"] == hough, i
        assert d.gates["landmarks"] == landmarks, i
        assert type(d.gates["hough"].quality_ok) is bool
        assert d.gates["odometry"] == Gate()


# --------------------------------------------------------------------------- range points


def reference_points(pts: list[Any]) -> np.ndarray[Any, Any] | None:
    """The points as the general code reads them, or None when the line is bad."""
    if not pts:
        return np.zeros((0, 2))
    for p in pts:
        if type(p) is not list or len(p) != 2:
            return None
        if not all(type(c) in (float, int) for c in p):
            return None
    return np.array(pts, dtype=np.float64).reshape(len(pts), 2)


coord = st.one_of(
    st.floats(allow_nan=False, allow_infinity=False),
    st.integers(-(2**63), 2**64 - 1),
    st.sampled_from([True, False, None, "1.5", "ab", [1.0], {"a": 1}]),
)
point = st.one_of(st.lists(coord, min_size=2, max_size=2),
                  st.lists(coord, min_size=0, max_size=3), coord)


def read_points(line: bytes, text: bool) -> tuple[RangePointsRecord | None, list[str]]:
    warnings: list[str] = []
    src: io.BytesIO | io.StringIO = (io.StringIO(line.decode()) if text
                                     else io.BytesIO(line))
    recs = list(read_records(src, on_warning=lambda w: warnings.append(w.message)))
    assert len(recs) <= 1
    rec = recs[0] if recs else None
    assert rec is None or isinstance(rec, RangePointsRecord)
    return rec, warnings


@settings(max_examples=200, deadline=None)
@given(st.lists(st.one_of(st.lists(st.floats(-10, 10), min_size=2, max_size=2), point),
                max_size=6),
       st.sampled_from([{}, {"note": "u"}, {"f": 1}]), st.booleans())
def test_range_points_read_as_the_general_code_does(pts: list[Any], extra: dict[str, Any],
                                                    text: bool) -> None:
    line = orjson.dumps({"t": 1.0, "type": "range_points", "points": pts, **extra})
    rec, warnings = read_points(line, text)
    want = reference_points(pts)
    if want is None:
        assert rec is None
        assert len(warnings) == 1
        assert warnings[0].startswith("<stream>:1: range_points.points")
    else:
        assert rec is not None
        assert not warnings
        got = rec.points
        assert got.dtype == np.float64
        assert got.shape == want.shape
        assert got.flags.c_contiguous
        assert not got.flags.writeable
        assert got.tobytes() == want.tobytes()


@pytest.mark.parametrize(("points", "message"), [
    ("[[1, true]]", "range_points.points[0][1]: expected a number, got true"),
    ("[[1, 2], [false, 2]]", "range_points.points[1][0]: expected a number, got false"),
    ('[[1, "x"]]', "range_points.points[0][1]: expected a number, got a string"),
    ('["ab"]', "range_points.points[0]: expected [x, y], got a string"),
    ('[{"a": 1, "b": 2}]', "range_points.points[0]: expected [x, y], got an object"),
    ("[[1, null]]", "range_points.points[0][1]: expected a number, got null"),
    ("[[1, [2]]]", "range_points.points[0][1]: expected a number, got an array of 1"),
    ("[[1, 2, 3]]", "range_points.points[0]: expected [x, y], got an array of 3"),
])
@pytest.mark.parametrize("text", [False, True])
def test_bad_points_are_reported_as_before(points: str, message: str, text: bool) -> None:
    line = b'{"t": 1.0, "type": "range_points", "points": ' + points.encode() + b"}\n"
    rec, warnings = read_points(line, text)
    assert rec is None
    assert warnings == [f"<stream>:1: {message}"]


# --------------------------------------------------------------------------- estimates


def reference_estimate_line(e: Estimate) -> bytes:
    cov = np.asarray(e.cov, dtype=np.float64)
    assert np.all(np.isfinite(cov))
    d = {"t": e.t, "pose": [e.pose.x, e.pose.y, e.pose.theta], "cov": cov.tolist(),
         "mode": e.mode.value, "applied": list(e.applied), "rules": list(e.rules),
         **e.extra}
    return orjson.dumps(d, option=orjson.OPT_APPEND_NEWLINE | orjson.OPT_SERIALIZE_NUMPY)


def write_one(e: Estimate) -> bytes:
    out = io.BytesIO()
    with EstimatesWriter(out) as w:
        w.write(e)
    return out.getvalue()


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=9, max_size=9),
       st.floats(0, 1e6), st.booleans())
def test_estimates_are_written_as_before(c: list[float], t: float, as_list: bool) -> None:
    cov = np.array(c).reshape(3, 3)
    e = Estimate(t, Pose(1.0, -2.0, 0.5), cov.tolist() if as_list else cov,  # type: ignore[arg-type]
                 Mode.PASSIVE, ("hough",), ("r1",), {"request": "look"})
    assert write_one(e) == reference_estimate_line(e)


def test_finite_cov_whose_sum_overflows_is_written() -> None:
    cov = np.full((3, 3), 1.7e308)
    e = Estimate(0.0, Pose(0.0, 0.0, 0.0), cov, Mode.HOLD)
    assert write_one(e) == reference_estimate_line(e)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_cov_is_refused_as_before(bad: float) -> None:
    cov = np.eye(3)
    cov[1, 2] = bad
    e = Estimate(2.5, Pose(0.0, 0.0, 0.0), cov, Mode.PASSIVE)
    out = io.BytesIO()
    w = EstimatesWriter(out)
    with pytest.raises(ValueError, match=r"^estimate at t=2\.5: non-finite cov cannot be "
                                         r"written$"):
        w.write(e)
    assert out.getvalue() == b""
