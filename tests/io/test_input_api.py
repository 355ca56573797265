"""The API refuses non-finite input and the engine's estimate stays finite whatever is fed.

The rule (docs/api.md, "Validation"): ``Pose``, ``Cycle`` and every record type raise
``ValueError`` naming the field for a NaN or an infinity (``TypeError`` for a record of
no known type); ``Engine.step`` raises ``ValueError`` naming ``Cycle.t`` for a cycle
earlier than the previous one, and otherwise returns a finite estimate with a symmetric
positive semi-definite covariance.
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from paths import F2000_MAP, GOLDEN

from fusion.engine import Engine, Hypothesis
from fusion.logio import read_cycles
from fusion.maps import load_map
from fusion.policies import make_policy
from fusion.types import (
    CompassRecord,
    ContextRecord,
    Cycle,
    EventRecord,
    GroundTruthRecord,
    InitialPoseRecord,
    LandmarkObservation,
    LandmarksRecord,
    OdometryRecord,
    Pose,
    RangePointsRecord,
    ReportStatus,
)

LOG = GOLDEN / "nominal.jsonl.gz"

NAN, INF = math.nan, math.inf


@pytest.fixture(scope="module")
def engine() -> Engine:
    policy = make_policy(None, load_map(F2000_MAP))
    assert isinstance(policy, Engine)
    return policy


@pytest.mark.parametrize("bad", [NAN, INF, -INF])
def test_pose_names_the_non_finite_field(bad: float) -> None:
    for i, name in enumerate(("x", "y", "theta")):
        vals = [0.0, 0.0, 0.0]
        vals[i] = bad
        with pytest.raises(ValueError, match=rf"^Pose\.{name}: not a finite number"):
            Pose(*vals)
    with pytest.raises(ValueError, match=r"^Pose\.x"):
        Pose.from_array(np.array([bad, 0.0, 0.0]))


def test_records_and_cycle_name_the_non_finite_field() -> None:
    p = Pose(0.0, 0.0, 0.0)
    cases: list[tuple[Any, str]] = [
        (lambda: OdometryRecord(NAN, p), r"OdometryRecord\.t"),
        (lambda: GroundTruthRecord(INF, p), r"GroundTruthRecord\.t"),
        (lambda: CompassRecord(0.0, NAN), r"CompassRecord\.heading"),
        (lambda: CompassRecord(0.0, 0.1, INF), r"CompassRecord\.field_strength"),
        (lambda: RangePointsRecord(0.0, np.array([[1.0, NAN]])), r"RangePointsRecord\.points"),
        (lambda: LandmarkObservation("corner", NAN), r"LandmarkObservation\.bearing"),
        (lambda: LandmarkObservation("corner", 0.1, -INF), r"LandmarkObservation\.range"),
        (lambda: LandmarksRecord(NAN, ()), r"LandmarksRecord\.t"),
        (lambda: ContextRecord(0.0, {"nearest_robot_m": NAN}), r"ContextRecord\.values"),
        (lambda: EventRecord(0.0, "crash", {"x": INF}), r"EventRecord\.values"),
        (lambda: InitialPoseRecord(0.0, p, np.full((3, 3), NAN)), r"InitialPoseRecord\.cov"),
        (lambda: Cycle(NAN, OdometryRecord(0.0, p)), r"Cycle\.t"),
    ]
    for make, field in cases:
        with pytest.raises(ValueError, match="^" + field):
            make()
    with pytest.raises(TypeError, match=r"^Cycle\.records: not a log record \(dict\)"):
        Cycle(0.0, OdometryRecord(0.0, p), ({"t": 0.0},))  # type: ignore[arg-type]
    with pytest.raises(TypeError, match=r"^Cycle\.odometry"):
        Cycle(0.0, GroundTruthRecord(0.0, p))  # type: ignore[arg-type]


def _real_cycles(n: int) -> list[Cycle]:
    with read_cycles(LOG) as reader:
        return list(itertools.islice(reader, n))


def test_huge_odometry_then_crash_keeps_the_estimate_finite(engine: Engine) -> None:
    """The issue's crash: odometry that breaks the arithmetic, then a rule going active.
    NaN cannot be built any more; values whose increments overflow used to give NaN
    supports, an empty hypothesis list and an IndexError in the active strategy."""
    engine.reset()
    cycles = _real_cycles(14)
    for i, c in enumerate(cycles):
        if i in (3, 4):
            big = (1.7e308, -1.7e308, 3.0) if i == 3 else (-1.7e308, 1.7e308, -3.0)
            c = Cycle(c.t, OdometryRecord(c.t, Pose(*big)), c.records, c.late, c.index)
        if i >= 6:
            c = Cycle(c.t, c.odometry, (*c.records, ContextRecord(c.t, {"crash": True})),
                      c.late, c.index)
        est = engine.step(c)
        assert est.pose.is_finite()
        assert np.all(np.isfinite(est.cov))
    assert engine.mode.value == "active"


def _crash(c: Cycle) -> Cycle:
    return Cycle(c.t, c.odometry, (*c.records, ContextRecord(c.t, {"crash": True})),
                 c.late, c.index)


def test_no_finite_hypothesis_left_is_no_crash(engine: Engine) -> None:
    """``best = self.hypotheses[0]`` on an empty list: every support NaN (as NaN odometry
    made them) leaves no hypothesis above ``top - 12``."""
    engine.reset()
    cycles = _real_cycles(8)
    for c in cycles[:4]:
        engine.step(c)
    for c in cycles[4:]:
        engine.hypotheses = [Hypothesis(np.array([1.0, 0.5, 0.2]), np.eye(3) * 0.01, NAN,
                                        1, "hough")]
        est = engine.step(_crash(c))
        assert est.pose.is_finite()
        assert np.all(np.isfinite(est.cov))
        assert all(math.isfinite(h.log_support) for h in engine.hypotheses)


def test_many_contradicting_landmarks_are_no_crash(engine: Engine) -> None:
    """Hundreds of landmarks that contradict every hypothesis: the evidence factor
    underflows to 0 (``math.log(0)`` raised 'math domain error'); it is floored."""
    engine.reset()
    cycles = _real_cycles(10)
    seen = tuple(LandmarkObservation("goal_post", b, None, None, "yellow")
                 for b in (0.0, 1.6, 3.1, -1.6) for _ in range(200))
    for i, c in enumerate(cycles):
        if i >= 3:
            c = _crash(c)
            c = Cycle(c.t, c.odometry, (*c.records, LandmarksRecord(c.t, seen)), c.late,
                      c.index)
        est = engine.step(c)
        assert est.pose.is_finite()
    assert engine.mode.value == "active"


def test_step_refuses_a_cycle_that_goes_back_in_time(engine: Engine) -> None:
    engine.reset()
    a, b = _real_cycles(2)
    engine.step(b)
    with pytest.raises(ValueError, match=r"^Cycle\.t: .* is earlier than the previous"):
        engine.step(a)
    # a cycle at the same time is not going back: taken
    est = engine.step(Cycle(b.t, b.odometry))
    assert est.t == b.t


# ----------------------------------------------------------------- the property test

_any_float = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-10.0, 10.0),
    st.sampled_from([0.0, 1e-300, 1e300, -1e300, 1.7e308, math.pi, -math.pi]),
)


_OWNERS = frozenset({
    "Pose", "OdometryRecord", "CompassRecord", "RangePointsRecord", "LandmarkObservation",
    "LandmarksRecord", "ContextRecord", "InitialPoseRecord", "GroundTruthRecord",
    "EventRecord", "Cycle"})


@st.composite
def _maybe(draw: st.DrawFn, make: Any) -> Any:
    """A record or cycle from ``make`` (arguments drawn), or None when its constructor
    refuses the values (ValueError naming the field, TypeError for a record of no known
    type: documented)."""
    try:
        return draw(make)
    except (ValueError, TypeError) as exc:
        owner = str(exc).split(":")[0].split(".")[0]
    assert owner in _OWNERS, owner
    return None


_finite_float = st.one_of(
    st.floats(-10.0, 10.0),
    st.sampled_from([1.7e308, -1.7e308, 1e300, -1e300, 0.0]),
    st.floats(allow_nan=False, allow_infinity=False),
)


def _pose(draw: st.DrawFn) -> Pose:
    """Mostly finite (huge ones too: their differences overflow), now and then not."""
    f = _any_float if draw(st.integers(0, 9)) == 0 else _finite_float
    return Pose(draw(f), draw(f), draw(f))


@st.composite
def _record(draw: st.DrawFn, t: float) -> Any:
    kind = draw(st.sampled_from(["range", "compass", "landmarks", "context", "initial",
                                 "truth", "event"]))
    if kind == "range":
        n = draw(st.integers(0, 40))
        pts = np.array([[draw(_any_float), draw(_any_float)] for _ in range(n)],
                       dtype=np.float64).reshape(-1, 2)
        return RangePointsRecord(t, pts)
    if kind == "compass":
        return CompassRecord(t, draw(_any_float))
    if kind == "landmarks":
        obs = tuple(
            LandmarkObservation(draw(st.sampled_from(["goal_post", "corner"])),
                                draw(_any_float), draw(st.none() | _any_float))
            for _ in range(draw(st.integers(0, 3))))
        return LandmarksRecord(t, obs)
    if kind == "context":
        key = draw(st.sampled_from(["crash", "nearest_robot_m", "kick_restart", "task"]))
        value = draw(st.one_of(st.booleans(), _any_float, st.text(max_size=5), st.none()))
        return ContextRecord(t, {key: value})
    if kind == "initial":
        return InitialPoseRecord(t, _pose(draw))
    if kind == "truth":
        return GroundTruthRecord(t, _pose(draw))
    return EventRecord(t, draw(st.text(max_size=5)))


@st.composite
def _cycle(draw: st.DrawFn, t: float) -> Cycle:
    records = []
    for _ in range(draw(st.integers(0, 4))):
        rec = draw(_maybe(_record(draw(st.sampled_from([t, t - 0.05, t - 5.0])))))
        if rec is not None:
            records.append(rec)
    late: list[Any] = [r for r in records if r.t < t - 1.0]
    now: list[Any] = [r for r in records if r.t >= t - 1.0]
    if draw(st.integers(0, 9)) == 0:  # a record of no known type: a TypeError
        now.append(draw(st.sampled_from([{"t": t, "type": "odometry"}, "compass", None, 1.5])))
    return Cycle(t, OdometryRecord(t, _pose(draw)), tuple(now), tuple(late))


@st.composite
def _cycles(draw: st.DrawFn) -> list[Cycle | None]:
    times = draw(st.lists(st.one_of(st.floats(-10.0, 100.0), st.sampled_from([0.0, 1e9])),
                          min_size=1, max_size=12))
    out: list[Cycle | None] = []
    for t in times:
        out.append(draw(_maybe(_cycle(t))))
    return out


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.data_too_large])
@given(cycles=_cycles())
def test_step_on_arbitrary_cycles(engine: Engine, cycles: list[Cycle | None]) -> None:
    _check_steps(engine, cycles)


def test_a_landmark_fix_that_odometry_carries_past_the_floats_range(engine: Engine) -> None:
    """A fix of landmarks seen before the cycle is brought to it by the odometry since:
    an increment near the largest float overflows the moved pose and its candidates
    (found by hypothesis). The report is none, not an exception or an infinite pose."""
    posts = tuple(LandmarkObservation("goal_post", b, None) for b in (0.0, 0.0, 1.0))
    cycles: list[Cycle | None] = [
        Cycle(0.0, OdometryRecord(0.0, Pose(0.0, 1.7e308, 0.0)), (), ()),
        Cycle(0.0, OdometryRecord(0.0, Pose(1.7e308, 0.0, 0.0)),
              (LandmarksRecord(-0.05, posts), RangePointsRecord(0.0, np.zeros((0, 2)))), ()),
    ]
    _check_steps(engine, cycles)
    rep = engine.info.reports["landmarks"]
    assert rep.status is ReportStatus.NONE
    assert rep.reason == ("the odometry since the landmarks were seen is too large to bring "
                          "their fix to the cycle")


def _check_steps(engine: Engine, cycles: list[Cycle | None]) -> None:
    """Only the documented exception, and every estimate finite with a symmetric positive
    semi-definite covariance."""
    engine.reset()
    last: float | None = None
    for c in cycles:
        if c is None:
            continue
        if last is not None and c.t < last:
            with pytest.raises(ValueError, match=r"^Cycle\.t"):
                engine.step(c)
            continue
        est = engine.step(c)
        last = c.t
        assert est.t == c.t
        assert est.pose.is_finite()
        cov = np.asarray(est.cov, dtype=np.float64)
        assert cov.shape == (3, 3)
        assert np.all(np.isfinite(cov))
        assert np.allclose(cov, cov.T, rtol=1e-9, atol=0.0)
        scale = max(1.0, float(np.abs(cov).max()))
        assert float(np.linalg.eigvalsh(0.5 * (cov + cov.T)).min()) >= -1e-9 * scale


_REAL: list[Cycle] = []


def _real_prefix(n: int) -> list[Cycle]:
    if len(_REAL) < n:
        _REAL[:] = _real_cycles(max(n, 40))
    return _REAL[:n]


@st.composite
def _damaged_real(draw: st.DrawFn) -> list[Cycle | None]:
    """A real log's first cycles (Hough fixes, hypotheses once a crash makes the engine
    active), some of them damaged: odometry replaced (huge values too), a crash flag,
    arbitrary records added, the time moved back or repeated."""
    out: list[Cycle | None] = []
    for c in _real_prefix(draw(st.integers(4, 30))):
        what = draw(st.integers(0, 7))
        t = c.t
        if what == 0:
            t = draw(st.sampled_from([c.t - 5.0, c.t - 0.05, c.t]))
        records = list(c.records)
        if what in (1, 2):
            rec = draw(_maybe(_record(t)))
            if rec is not None:
                records.append(rec)
        if what == 3 or draw(st.integers(0, 3)) == 0:
            records.append(ContextRecord(t, {"crash": True}))
        odometry = c.odometry
        if what == 4:
            odometry = draw(_maybe(st.builds(OdometryRecord, st.just(t),
                                             st.builds(Pose, _finite_float, _finite_float,
                                                       _finite_float))))
        if odometry is None:
            out.append(None)
            continue
        if odometry.t != t:
            odometry = OdometryRecord(t, odometry.pose)
        out.append(Cycle(t, odometry, tuple(r for r in records if r.t <= t), c.late))
    return out


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.data_too_large])
@given(cycles=_damaged_real())
def test_step_on_damaged_real_cycles(engine: Engine, cycles: list[Cycle | None]) -> None:
    _check_steps(engine, cycles)
