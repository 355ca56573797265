"""The engine's cycle with scripted localizers: strategies, merges, gates, confirmations,
active relocalization, lost detection, odometry jumps, late records, determinism."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import pytest
from scenes import ONE_WALL

from fusion.engine import LOOK_AROUND, Engine, EngineOptions, FixedDecider
from fusion.engine.hypotheses import evidence, heading_reports
from fusion.engine.usual import UsualFraction
from fusion.merge import innovation
from fusion.types import (
    Constraint,
    ContextRecord,
    Cycle,
    Estimate,
    InitialPoseRecord,
    MatchEvidence,
    Mode,
    OdometryRecord,
    Pose,
    RangePointsRecord,
    Record,
    Report,
    ReportStatus,
)
from localizers.base import LocalizerInput, MotionSource, PoseCorrelated
from localizers.motion import FourAlpha, OdometryIncrement
from localizers.odometry import OdometryConfig, OdometryLocalizer
from localizers.odometry_calib import CalibrationState, PoseUpdate
from rules.decision import Decision, Gate, MergeSpec
from rules.schema import Value

MAP = ONE_WALL
REPLACE = MergeSpec("replace", "replace", "replace")


@dataclass
class Scripted:
    """A localizer that reports what a function of the cycle's index says (called twice in
    the cycle that enters active: tracking, then global)."""

    name: str
    script: Callable[[int, LocalizerInput], Report | None]
    calls: list[str] = field(default_factory=list)
    index: int = 0

    def reset(self) -> None:
        self.index = 0
        self.calls.clear()

    def update(self, inp: LocalizerInput) -> Report:
        self.calls.append(inp.mode)
        rep = self.script(inp.cycle.index, inp)
        self.index += 1
        if rep is None:
            return Report(self.name, inp.cycle.t, ReportStatus.NONE, reason="scripted: none")
        return rep


def pose_report(name: str, t: float, pose: Sequence[float], sigma: float = 0.01,
                candidates: Sequence[tuple[Sequence[float], float]] = ()) -> Report:
    cov = np.diag([sigma**2, sigma**2, math.radians(1) ** 2])
    cands = tuple((Pose.from_array(list(p)), s) for p, s in candidates)
    return Report(name, t, ReportStatus.POSE, Pose.from_array(list(pose)), cov,
                  candidates=cands)


def _headings(reports: dict[str, Report]) -> list[Constraint]:
    """The heading constraints ``Engine._evidence`` weighs, as the engine finds them."""
    return [c for _, _, c in heading_reports(reports)]


def cycles(n: int, step: float = 0.02, dt: float = 0.1,
           extra: Mapping[int, Sequence[Record]] | None = None) -> list[Cycle]:
    """A robot driving along +x in its odom frame at ``step`` m per cycle."""
    out = []
    for i in range(n):
        t = i * dt
        recs = tuple((extra or {}).get(i, ()))
        out.append(Cycle(t, OdometryRecord(t, Pose(i * step, 0.0, 0.0)), recs, (), i))
    return out


@dataclass
class ScriptedDecider:
    name: str
    strategies: Callable[[int], Mode]
    use: tuple[str, ...] = ("fake",)
    gate: Gate = field(default_factory=Gate)
    seen: list[Mapping[str, Value]] = field(default_factory=list)
    spec: MergeSpec = REPLACE

    def reset(self) -> None:
        self.seen.clear()

    def decide(self, namespace: Mapping[str, Value], t: float) -> Decision:
        i = len(self.seen)
        self.seen.append(dict(namespace))
        return Decision(t, self.strategies(i), self.use, (), dict.fromkeys(self.use, self.spec),
                        dict.fromkeys(self.use, self.gate), (f"rule{i}",), None, ())


def run(engine: Engine, cs: Sequence[Cycle]) -> list[Estimate]:
    return [engine.step(c) for c in cs]


def test_passive_replace_applies_the_report() -> None:
    def truth(i: int) -> list[float]:  # the world is offset
        return [i * 0.02 + 0.05, 0.03, 0.0]

    fake = Scripted("fake", lambda i, inp: pose_report("fake", inp.cycle.t, truth(i)))
    eng = Engine(MAP, {"fake": fake}, FixedDecider("hough", ["fake"], REPLACE))
    eng.reset(initial_pose=Pose(0, 0, 0))
    out = run(eng, cycles(5))
    assert out[-1].pose.to_list() == pytest.approx(truth(4), abs=1e-6)
    assert out[-1].applied == ("fake",)
    assert out[-1].mode is Mode.PASSIVE
    assert fake.calls == ["track"] * 5


def test_hold_applies_nothing_and_dead_reckons() -> None:
    fake = Scripted("fake", lambda i, inp: pose_report("fake", inp.cycle.t, [9, 9, 0]))
    dec = ScriptedDecider("rules", lambda i: Mode.HOLD)
    eng = Engine(MAP, {"fake": fake}, dec)
    eng.reset(initial_pose=Pose(1, 2, 0))
    out = run(eng, cycles(4))
    assert out[-1].pose.to_list() == pytest.approx([1 + 3 * 0.02, 2, 0])
    assert all(e.applied == () for e in out)
    assert all(e.mode is Mode.HOLD for e in out)
    assert out[2].rules == ("rule2",)


def test_large_correction_needs_confirmations() -> None:
    fake = Scripted("fake", lambda i, inp: pose_report("fake", inp.cycle.t,
                                                        [i * 0.02 + 1.0, 0.0, 0.0]))
    gate = Gate(max_correction_m=0.3, confirmations=2)
    dec = ScriptedDecider("rules", lambda i: Mode.PASSIVE, gate=gate)
    eng = Engine(MAP, {"fake": fake}, dec)
    eng.reset(initial_pose=Pose(0, 0, 0))
    cs = cycles(4)
    out = [eng.step(cs[0])]
    assert eng.info.refused["fake"] == "large correction 1.00 m / 0.0 deg: 1 of 3 confirmations"
    out.append(eng.step(cs[1]))
    assert eng.info.refused["fake"] == "large correction 1.00 m / 0.0 deg: 2 of 3 confirmations"
    out += [eng.step(c) for c in cs[2:]]
    # two cycles held, the third consistent report is applied
    assert [e.applied for e in out[:3]] == [(), (), ("fake",)]
    assert out[2].pose.x == pytest.approx(1.04, abs=1e-6)


def test_large_correction_without_confirmations_is_refused() -> None:
    fake = Scripted("fake", lambda i, inp: pose_report("fake", inp.cycle.t, [2.0, 0.0, 0.0]))
    dec = ScriptedDecider("rules", lambda i: Mode.PASSIVE, gate=Gate(max_correction_m=0.3))
    eng = Engine(MAP, {"fake": fake}, dec)
    eng.reset(initial_pose=Pose(0, 0, 0))
    out = run(eng, cycles(3))
    assert all(e.applied == () for e in out)
    assert eng.info.refused["fake"] == "correction 1.96 m / 0.0 deg over the gate"


def test_a_partial_large_correction_is_confirmed_while_the_robot_turns() -> None:
    # a line's fix says y is 1 m off, cycle after cycle, while the robot turns in place
    # 20 degrees a cycle: the jump it asks for is the same one, in the field frame
    line = Constraint(np.array([[0.0, 1.0, 0.0]]), np.array([1.0]), np.array([[1e-4]]),
                      np.array([False]))
    fake = Scripted("fake", lambda i, inp: Report("fake", inp.cycle.t, ReportStatus.PARTIAL,
                                                  constraint=line))
    dec = ScriptedDecider("rules", lambda i: Mode.PASSIVE,
                          gate=Gate(max_correction_m=0.3, confirmations=2), spec=MergeSpec())
    eng = Engine(MAP, {"fake": fake}, dec)
    eng.reset(initial_pose=Pose(0, 0, 0), cov=np.diag([0.2**2, 0.2**2, math.radians(1) ** 2]))
    turn = math.radians(20.0)
    out = [eng.step(Cycle(i * 0.1, OdometryRecord(i * 0.1, Pose(0.0, 0.0, i * turn)), (), (), i))
           for i in range(3)]
    assert [e.applied for e in out] == [(), (), ("fake",)]
    assert out[2].pose.y == pytest.approx(1.0, abs=0.01)


def test_an_improbable_fix_passes_a_gate_the_rules_did_not_set() -> None:
    # no limit, no confirmations (trust-all, a heading merged ungated): the gate is open
    eng = _improbable_engine(Gate())
    out = run(eng, cycles(2))
    assert [e.applied for e in out] == [("fake",), ("fake",)]


def test_improbable_sigmas_are_checked() -> None:
    for bad in (0.0, -1.0, math.inf, math.nan, 31.0):
        with pytest.raises(ValueError, match="improbable_sigmas must be None"):
            EngineOptions(improbable_sigmas=bad)
    assert EngineOptions(improbable_sigmas=30.0).improbable_sigmas == 30.0


def _wrong_across(name: str, t: float, x: float) -> Report:
    """A fix 15 cm off in y, known to 5 mm there and to 2 m along x: precise across the
    direction it is wrong in."""
    cov = np.diag([2.0**2, 0.005**2, math.radians(1) ** 2])
    return Report(name, t, ReportStatus.POSE, Pose(x, 0.15, 0.0), cov)


def _improbable_engine(gate: Gate, options: EngineOptions | None = None) -> Engine:
    fake = Scripted("fake", lambda i, inp: _wrong_across("fake", inp.cycle.t, i * 0.02))
    # the optimal gain (inverse_covariance), as the shipped rules merge a fix
    dec = ScriptedDecider("rules", lambda i: Mode.PASSIVE, gate=gate, spec=MergeSpec())
    eng = Engine(MAP, {"fake": fake}, dec, options)
    eng.reset(initial_pose=Pose(0, 0, 0), cov=np.diag([0.02**2, 0.02**2, math.radians(1) ** 2]))
    return eng


def test_an_improbable_fix_waits_for_confirmations_however_small_its_correction() -> None:
    # the optimal gain moves the estimate 14 cm of the fix's 15 (under the gate's 0.5 m),
    # but the innovation is 7 sigma off in y: a large correction
    eng = _improbable_engine(Gate(max_correction_m=0.5, confirmations=2))
    cs = cycles(4)
    out = [eng.step(cs[0])]
    d2 = innovation(np.array([0.0, 0.0, 0.0]), np.diag([0.02**2, 0.02**2, math.radians(1) ** 2]),
                    Constraint(np.eye(3), np.array([0.0, 0.15, 0.0]),
                               np.diag([4.0, 0.005**2, math.radians(1) ** 2]),
                               np.array([False, False, True]))).mahalanobis2
    assert eng.info.refused["fake"] == (
        f"improbable correction (Mahalanobis^2 {d2:.1f}, beyond 5 sigma): 1 of 3 confirmations")
    out += [eng.step(c) for c in cs[1:]]
    assert [e.applied for e in out[:3]] == [(), (), ("fake",)]
    assert out[1].pose.y == pytest.approx(0.0, abs=1e-9)
    assert out[2].pose.y == pytest.approx(0.15, abs=0.01)


def test_an_improbable_fix_is_refused_by_a_gate_without_confirmations() -> None:
    eng = _improbable_engine(Gate(max_correction_m=0.5))
    out = run(eng, cycles(3))
    assert all(e.applied == () for e in out)
    assert eng.info.refused["fake"].startswith("improbable correction (Mahalanobis^2 ")
    assert eng.info.refused["fake"].endswith(", beyond 5 sigma) over the gate")


def test_the_improbable_gate_follows_the_options() -> None:
    # off: applied at once; at 8 sigma a 7-sigma innovation is probable enough
    for opts in (EngineOptions(improbable_sigmas=None), EngineOptions(improbable_sigmas=8.0)):
        eng = _improbable_engine(Gate(max_correction_m=0.5, confirmations=2), opts)
        out = run(eng, cycles(2))
        assert [e.applied for e in out] == [("fake",), ("fake",)]
        assert out[0].pose.y == pytest.approx(0.15 * 0.02**2 / (0.02**2 + 0.005**2), abs=1e-6)


def test_unknown_start_is_active_until_a_hypothesis_is_confirmed() -> None:
    def script(i: int, inp: LocalizerInput) -> Report:
        p = [1.0 + i * 0.02, -0.5, 0.3]
        mirror = [-p[0], -p[1], p[2] - math.pi]
        return pose_report("fake", inp.cycle.t, p, candidates=[(p, 0.9), (mirror, 0.1)])

    fake = Scripted("fake", script)
    eng = Engine(MAP, {"fake": fake}, FixedDecider("hough", ["fake"], REPLACE))
    eng.reset()
    out = run(eng, cycles(4))
    assert out[0].mode is Mode.ACTIVE
    assert out[0].extra["request"] == LOOK_AROUND
    assert fake.calls[0] == "global"
    # confirmed on the second cycle (confirm_cycles = 2), passive after
    assert out[1].pose.to_list() == pytest.approx([1.02, -0.5, 0.3], abs=1e-9)
    assert out[1].applied == ("fake",)
    assert "request" not in out[2].extra
    assert out[2].mode is Mode.PASSIVE
    assert fake.calls[2:] == ["track", "track"]


def test_a_hypothesis_confirmed_from_partial_reports_is_not_lost_at_once() -> None:
    """One line in view: the report's covariance is huge along the line (an unobserved
    direction). The confirmed hypothesis takes the information of being matched within
    ``hypothesis_match_m`` / ``_deg``, not that huge variance (which made the engine lost
    again on the next cycle, over ``lost_sigma_m``)."""
    def script(i: int, inp: LocalizerInput) -> Report:
        p = [1.0 + i * 0.02, -0.5, 0.3]
        cov = np.diag([0.02**2, 1e6, math.radians(1) ** 2])  # unobserved along y
        return Report("fake", inp.cycle.t, ReportStatus.PARTIAL, Pose.from_array(p), cov,
                      candidates=((Pose.from_array(p), 0.9),))

    opts = EngineOptions()
    eng = Engine(MAP, {"fake": Scripted("fake", script)},
                 FixedDecider("hough", ["fake"], REPLACE), options=opts)
    eng.reset()
    out = run(eng, cycles(2))
    assert out[1].applied == ("fake",)
    assert not eng.lost
    assert out[1].extra == {}
    sd = np.sqrt(np.diag(out[1].cov))
    # along x: the report's 2 cm widened to confirmed_sigma_m (a confirmation places the
    # robot, the tracking fixes after it refine the pose); along y: the match distance,
    # not 1000 m
    assert sd[0] == pytest.approx(opts.confirmed_sigma_m, rel=0.01)
    assert sd[1] == pytest.approx(opts.hypothesis_match_m, rel=1e-6)
    assert sd[1] < opts.lost_sigma_m
    assert math.degrees(sd[2]) < 1.0


def test_ambiguous_hypotheses_are_not_confirmed() -> None:
    def script(i: int, inp: LocalizerInput) -> Report:
        p, mirror = [1.0, -0.5, 0.3], [-1.0, 0.5, 0.3 - math.pi]
        return pose_report("fake", inp.cycle.t, p, candidates=[(p, 0.9), (mirror, 0.9)])

    eng = Engine(MAP, {"fake": Scripted("fake", script)},
                 FixedDecider("hough", ["fake"], REPLACE), EngineOptions())
    eng.reset()
    out = run(eng, cycles(6, step=0.0))
    assert all(e.mode is Mode.ACTIVE for e in out)
    assert all(e.extra.get("request") == LOOK_AROUND for e in out)
    assert eng.info.hypotheses == 2


def test_rules_active_forgets_the_past_and_relocalizes() -> None:
    # a crash at cycle 3 moved the robot by 1 m; the rules say active for cycles 3-5
    def truth(i: int) -> list[float]:
        return [i * 0.02 + (1.0 if i >= 3 else 0.0), 0.0, 0.0]

    def script(i: int, inp: LocalizerInput) -> Report:
        return pose_report("fake", inp.cycle.t, truth(i), candidates=[(truth(i), 1.0)])

    dec = ScriptedDecider("rules", lambda i: Mode.ACTIVE if 3 <= i <= 5 else Mode.PASSIVE,
                          gate=Gate(max_correction_m=0.3))
    fake = Scripted("fake", script)
    eng = Engine(MAP, {"fake": fake}, dec)
    eng.reset(initial_pose=Pose(0, 0, 0))
    out = run(eng, cycles(8))
    assert [e.mode for e in out[2:7]] == [Mode.PASSIVE, Mode.ACTIVE, Mode.ACTIVE,
                                          Mode.ACTIVE, Mode.PASSIVE]
    assert out[3].extra.get("request") == LOOK_AROUND
    assert out[4].pose.x == pytest.approx(truth(4)[0], abs=1e-6)  # confirmed at cycle 4
    # the crash cycle tracks first (the rules decide after the localizers ran), then
    # matches again globally at once; matching stays global while the rules say active,
    # tracking resumes after
    assert fake.calls[3:9] == ["track", "global", "global", "global", "global", "track"]
    assert out[7].pose.x == pytest.approx(truth(7)[0], abs=1e-6)


def displaced_run(truth: Callable[[int], list[float]], active: Callable[[int], bool],
                  n: int, options: EngineOptions | None = None
                  ) -> tuple[list[Estimate], Engine]:
    """The engine under rules that say active where ``active(i)``, fed by a localizer that
    proposes ``truth(i)`` and its mirror image (equal scores) and a compass that tells
    them apart."""
    def script(i: int, inp: LocalizerInput) -> Report:
        p = truth(i)
        mirror = [-p[0], -p[1], p[2] - math.pi]
        return pose_report("fake", inp.cycle.t, p, candidates=[(p, 0.6), (mirror, 0.6)])

    def compass(i: int, inp: LocalizerInput) -> Report:
        c = Constraint(np.array([[0.0, 0.0, 1.0]]), np.array([truth(i)[2]]),
                       np.array([[math.radians(3) ** 2]]), np.array([True]))
        return Report("compass", inp.cycle.t, ReportStatus.PARTIAL, constraint=c)

    dec = ScriptedDecider("rules", lambda i: Mode.ACTIVE if active(i) else Mode.PASSIVE,
                          use=("fake", "compass"))
    eng = Engine(MAP, {"fake": Scripted("fake", script),
                       "compass": Scripted("compass", compass)}, dec, options)
    eng.reset(initial_pose=Pose(0, 0, 0))
    return run(eng, cycles(n)), eng


def settled_from(out: list[Estimate], truth: Callable[[int], list[float]], start: int
                 ) -> list[int]:
    """The cycles from ``start`` on whose estimate is within 5 cm / 0.05 rad of the truth."""
    return [i for i, e in enumerate(out) if i >= start
            and abs(e.pose.x - truth(i)[0]) < 0.05 and abs(e.pose.theta - truth(i)[2]) < 0.05]


def test_a_crash_going_on_after_the_first_confirmation_is_followed() -> None:
    # a crash from cycle 3 on: the robot is pushed 0.6 m in two steps (cycles 3-4 at
    # +0.2 m, from cycle 5 at +0.6 m, 20 degrees); the rules say active for cycles 3-22.
    # The first pose is confirmed at cycle 4, mid-crash; the engine must move to the pose
    # the localizer proposes after the crash within a few cycles, not keep the first one
    # until the rules let go (its prior for new hypotheses stays as wide as on entering
    # active; the support cap is tested below).
    def truth(i: int) -> list[float]:
        if i < 3:
            return [i * 0.02, 0.0, 0.0]
        if i < 5:
            return [i * 0.02 + 0.2, 0.0, 0.0]
        return [i * 0.02 + 0.6, 0.0, math.radians(20)]

    out, _ = displaced_run(truth, lambda i: 3 <= i <= 22, 12)
    assert out[4].pose.x == pytest.approx(truth(4)[0], abs=1e-6)  # first confirmation
    assert all(e.mode is Mode.ACTIVE for e in out[3:])
    # the pose after the crash is confirmed within 5 cycles of its first proposal
    settled = settled_from(out, truth, 5)
    assert settled, settled
    assert settled[0] <= 9, settled
    assert settled == list(range(settled[0], 12))


@pytest.mark.parametrize(("cap", "within"), [(6.0, 4), (1e9, 7)])
def test_the_support_cap_lets_a_new_pose_take_over(cap: float, within: int) -> None:
    # the rules keep the engine active from cycle 3 to the end; the first pose is proposed
    # (and confirmed) for 15 cycles, then the robot is displaced 0.6 m / 20 degrees at
    # cycle 18. With the support capped at max_log_support (6) the new pose is confirmed
    # 4 cycles later; uncapped, the first pose has gathered ~11 and holds out 7 cycles.
    def truth(i: int) -> list[float]:
        return [i * 0.02, 0.0, 0.0] if i < 18 else [i * 0.02 + 0.6, 0.0, math.radians(20)]

    out, eng = displaced_run(truth, lambda i: i >= 3, 34, EngineOptions(max_log_support=cap))
    settled = settled_from(out, truth, 18)
    assert settled[0] == 18 + within, settled
    assert max(h.log_support for h in eng.hypotheses) <= cap  # a ceiling, merges included


def test_repeated_refusals_make_the_engine_lost() -> None:
    far = [3.0, 1.0, 1.0]
    fake = Scripted("fake", lambda i, inp: pose_report("fake", inp.cycle.t, far,
                                                        candidates=[(far, 1.0)]))
    dec = ScriptedDecider("rules", lambda i: Mode.PASSIVE, gate=Gate(max_correction_m=0.3))
    eng = Engine(MAP, {"fake": fake}, dec, EngineOptions(lost_after=3))
    eng.reset(initial_pose=Pose(0, 0, 0))
    out = run(eng, cycles(7, step=0.0))
    assert [dec.seen[i]["estimate.lost"] for i in range(4)] == [False, False, False, True]
    assert out[3].mode is Mode.ACTIVE
    assert out[4].pose.to_list() == pytest.approx(far, abs=1e-6)


def test_initial_pose_record_and_context_hold_until_changed() -> None:
    extra: dict[int, list[Record]] = {
        0: [ContextRecord(0.0, {"task": "attack"})],
        2: [InitialPoseRecord(0.2, Pose(1.0, 1.0, 0.5))],
        3: [ContextRecord(0.3, {"crash": True})],
    }
    dec = ScriptedDecider("rules", lambda i: Mode.PASSIVE, use=())
    eng = Engine(MAP, {}, dec)
    eng.reset(initial_pose=Pose(0, 0, 0))
    out = run(eng, cycles(5, extra=extra))
    assert out[2].pose.to_list() == pytest.approx([1.0, 1.0, 0.5])
    assert out[3].pose.to_list() == pytest.approx(
        [1.0 + 0.02 * math.cos(0.5), 1.0 + 0.02 * math.sin(0.5), 0.5])
    assert dec.seen[4]["task"] == "attack"
    assert dec.seen[4]["crash"] is True
    assert "crash" not in dec.seen[2]


def test_late_sensor_records_are_dropped_late_context_used() -> None:
    late = (RangePointsRecord(0.0, np.zeros((3, 2))), ContextRecord(0.05, {"task": "idle"}))
    cs = cycles(3)
    cs[2] = Cycle(cs[2].t, cs[2].odometry, (), late, 2)
    dec = ScriptedDecider("rules", lambda i: Mode.PASSIVE, use=())
    eng = Engine(MAP, {}, dec)
    eng.reset(initial_pose=Pose(0, 0, 0))
    run(eng, cs)
    assert eng.info.late_dropped == 1
    assert dec.seen[2]["task"] == "idle"


def test_odometry_jump_is_not_integrated() -> None:
    odo = OdometryLocalizer("odometry", OdometryConfig(max_linear_speed_mps=1.0))
    cs = cycles(4)
    # cycle 2: the odometry pose jumps by 3 m in 0.1 s
    cs[2] = Cycle(0.2, OdometryRecord(0.2, Pose(3.04, 0.0, 0.0)), (), (), 2)
    cs[3] = Cycle(0.3, OdometryRecord(0.3, Pose(3.06, 0.0, 0.0)), (), (), 3)
    dec = ScriptedDecider("rules", lambda i: Mode.PASSIVE, use=())
    eng = Engine(MAP, {"odometry": odo}, dec,
                 EngineOptions(alpha=FourAlpha(), process_sigma_m=0.0, process_sigma_deg=0.0))
    eng.reset(initial_pose=Pose(0, 0, 0))
    out = run(eng, cs)
    assert out[2].pose.x == pytest.approx(0.02)  # held
    assert out[3].pose.x == pytest.approx(0.04)  # the next plausible step is integrated
    # grown by the largest plausible motion: 0.1 s at 1 m/s
    assert out[2].cov[0, 0] == pytest.approx(out[1].cov[0, 0] + 0.1**2, rel=1e-6)
    assert dec.seen[2]["odometry.jump"] is True


class _WheelPlugin:
    """A third-party odometry: not an OdometryLocalizer, only the MotionSource protocol
    (it halves every measured step, as a miscalibrated wheel would)."""

    name = "wheels"

    def __init__(self) -> None:
        self.inner = OdometryLocalizer("wheels", OdometryConfig())
        self.fixes: list[float] = []

    def reset(self) -> None:
        self.inner.reset()

    def update(self, inp: LocalizerInput) -> Report:
        return self.inner.update(inp)

    def increment(self) -> OdometryIncrement | None:
        inc = self.inner.increment()
        return None if inc is None else replace(inc, u=inc.u * 0.5)

    def calibration(self) -> CalibrationState:
        return self.inner.calibration()

    def fix_accepted(self, t: float, update: PoseUpdate | None = None) -> None:
        self.fixes.append(t)
        self.inner.fix_accepted(t, update)


class _CorrelatedWheels(_WheelPlugin):
    """The same, keeping something correlated with the pose (PoseCorrelated)."""

    def __init__(self) -> None:
        super().__init__()
        self.decorrelated: list[int] = []
        self.cycle = 0

    def update(self, inp: LocalizerInput) -> Report:
        self.cycle += 1
        return super().update(inp)

    def decorrelate(self) -> None:
        self.decorrelated.append(self.cycle)
        self.inner.decorrelate()


def test_any_motion_source_drives_the_prediction() -> None:
    """The engine predicts with whichever localizer implements MotionSource, runs it
    first, and tells it of every absolute fix: not only the built-in odometry."""
    wheels = _WheelPlugin()
    assert isinstance(wheels, MotionSource)
    fake = Scripted("fake", lambda i, inp: pose_report("fake", inp.cycle.t, [0.1, 0.0, 0.0])
                    if i == 5 else None)
    eng = Engine(MAP, {"wheels": wheels, "fake": fake},
                 FixedDecider("hough", ["fake"], REPLACE))
    eng.reset(initial_pose=Pose(0, 0, 0))
    out = run(eng, cycles(5, step=0.02))
    assert out[4].pose.x == pytest.approx(0.04)  # four steps of 0.02 m, halved
    assert "wheels" in eng.info.reports  # its report reaches the rules
    run(eng, cycles(6, step=0.02)[5:])
    assert wheels.fixes == [0.0, pytest.approx(0.5)]  # the initial pose, the fake's fix


def test_a_pose_set_other_than_by_a_merge_decorrelates_the_motion_source() -> None:
    """Refused fixes make the engine lost in the third cycle, which resets its
    covariance: a motion source that keeps something correlated with the pose hears of
    it then (not at the initial pose, which it is told of as a fix); one that keeps
    nothing (the protocol without ``decorrelate``) still drives the prediction."""
    far = [3.0, 1.0, 1.0]
    for wheels in (_CorrelatedWheels(), _WheelPlugin()):
        fake = Scripted("fake", lambda i, inp: pose_report("fake", inp.cycle.t, far,
                                                            candidates=[(far, 1.0)]))
        dec = ScriptedDecider("rules", lambda i: Mode.PASSIVE, gate=Gate(max_correction_m=0.3))
        eng = Engine(MAP, {"wheels": wheels, "fake": fake}, dec, EngineOptions(lost_after=3))
        eng.reset(initial_pose=Pose(0, 0, 0))
        out = run(eng, cycles(4, step=0.02))
        assert [o.extra.get("lost") is True for o in out] == [False, False, True, True]
        assert out[2].pose.x == pytest.approx(0.02)  # two steps of 0.02 m, halved
        if isinstance(wheels, _CorrelatedWheels):
            assert isinstance(wheels, PoseCorrelated)
            assert wheels.decorrelated == [3]
        else:
            assert isinstance(wheels, MotionSource)
            assert not isinstance(wheels, PoseCorrelated)


def test_the_calibrations_uncertainty_grows_the_predicted_covariance() -> None:
    """Driving 2 m straight along x without a fix, the estimated calibration's prior
    (5 % translation scale, 0.03 rad/m drift) adds its share to the predicted covariance:
    (0.05 * 2 m)^2 along the path and (0.03 * 2 m)^2 in heading, over what the same
    odometry gives with the calibration fixed."""
    base = OdometryConfig()
    fixed = base.model_copy(update={"self_calibrate": base.self_calibrate.model_copy(
        update={"enabled": False})})
    covs = []
    for cfg in (base, fixed):
        eng = Engine(MAP, {"odometry": OdometryLocalizer("odometry", cfg)},
                     FixedDecider("hough", [], REPLACE))
        eng.reset(initial_pose=Pose(0, 0, 0), cov=np.diag([1e-6, 1e-6, 1e-6]))
        covs.append(run(eng, cycles(101, step=0.02))[-1].cov)
    more = covs[0] - covs[1]
    assert more[0, 0] == pytest.approx((0.05 * 2.0) ** 2, rel=0.01)
    assert more[2, 2] == pytest.approx((0.03 * 2.0) ** 2, rel=0.01)
    assert np.linalg.eigvalsh(more)[0] > -1e-12


def test_same_inputs_same_outputs_bit_for_bit() -> None:
    rng = np.random.default_rng(3)
    noise = rng.normal(0, 0.01, size=(20, 3))

    def script(i: int, inp: LocalizerInput) -> Report:
        p = [i * 0.02 + noise[i, 0], noise[i, 1], noise[i, 2]]
        return pose_report("fake", inp.cycle.t, p)

    def once() -> list[tuple[list[float], list[list[float]]]]:
        eng = Engine(MAP, {"fake": Scripted("fake", script)},
                     FixedDecider("ekf", ["fake"], MergeSpec("ekf", "ekf", "ekf")))
        eng.reset(initial_pose=Pose(0, 0, 0))
        return [(e.pose.to_list(), e.cov.tolist()) for e in run(eng, cycles(20))]

    assert once() == once()


def test_ekf_policy_merges_with_the_filter() -> None:
    fake = Scripted("fake", lambda i, inp: pose_report("fake", inp.cycle.t,
                                                        [i * 0.02 + 0.1, 0.0, 0.0], 0.05))
    eng = Engine(MAP, {"fake": fake}, FixedDecider("ekf", ["fake"], MergeSpec("ekf", "ekf", "ekf")))
    eng.reset(initial_pose=Pose(0, 0, 0), cov=np.diag([0.05**2, 0.05**2, 0.01]))
    out = run(eng, cycles(30))
    # the estimate converges towards the report, strictly between prior and report at first
    assert 0.0 < out[0].pose.x < 0.1
    assert out[-1].pose.x == pytest.approx(29 * 0.02 + 0.1, abs=0.01)
    assert out[-1].cov[0, 0] < 0.05**2


def test_process_noise_keeps_the_covariance_from_collapsing() -> None:
    dec = ScriptedDecider("rules", lambda i: Mode.PASSIVE, use=())
    eng = Engine(MAP, {}, dec, EngineOptions(alpha=FourAlpha(0, 0, 0, 0), process_sigma_m=0.1,
                                             process_sigma_deg=1.0))
    eng.reset(initial_pose=Pose(0, 0, 0), cov=np.zeros((3, 3)))
    out = run(eng, cycles(3, step=0.0, dt=0.5))
    # two cycles of 0.5 s: variance 0.1^2 * 1 s on x and y, 1 deg^2 * 1 s on theta
    assert np.diag(out[-1].cov) == pytest.approx([0.01, 0.01, math.radians(1) ** 2])


def heading_report(name: str, t: float, heading: float) -> Report:
    from fusion.types import Constraint

    c = Constraint(np.array([[0.0, 0.0, 1.0]]), np.array([heading]),
                   np.array([[math.radians(3) ** 2]]), np.array([True]))
    return Report(name, t, ReportStatus.PARTIAL, Pose(0, 0, heading),
                  np.diag([1e6, 1e6, math.radians(3) ** 2]), c)


def test_compass_tells_the_mirror_image_apart() -> None:
    p, mirror = [1.0, -0.5, 0.3], [-1.0, 0.5, 0.3 - math.pi]
    hough = Scripted("hough", lambda i, inp: pose_report(
        "hough", inp.cycle.t, p, candidates=[(mirror, 0.9), (p, 0.9)]))
    compass = Scripted("compass", lambda i, inp: heading_report("compass", inp.cycle.t, 0.5))
    eng = Engine(MAP, {"hough": hough, "compass": compass},
                 FixedDecider("hough", ["hough"], REPLACE))
    eng.reset()
    out = run(eng, cycles(4, step=0.0))
    assert out[1].pose.to_list() == pytest.approx(p, abs=1e-9)  # not the mirror
    assert out[2].mode is Mode.PASSIVE


def test_a_trusted_localizer_contradicting_grossly_makes_the_engine_lost() -> None:
    truth = [0.0, 0.0, 0.0]
    far = [3.0, 1.0, math.pi]  # e.g. coloured posts say: the mirror image
    hough = Scripted("hough", lambda i, inp: pose_report("hough", inp.cycle.t, truth))
    posts = Scripted("posts", lambda i, inp: pose_report("posts", inp.cycle.t, far, 0.05,
                                                         candidates=[(far, 1.0)]))
    gate = Gate(max_correction_m=0.3)
    dec = ScriptedDecider("rules", lambda i: Mode.PASSIVE, use=("hough", "posts"), gate=gate)
    eng = Engine(MAP, {"hough": hough, "posts": posts}, dec)
    eng.reset(initial_pose=Pose(0, 0, 0))
    out = run(eng, cycles(5, step=0.0))
    assert [dec.seen[i]["estimate.lost"] for i in range(4)] == [False, False, False, True]
    assert out[2].extra.get("lost") is True
    assert out[3].mode is Mode.ACTIVE


def test_a_localizer_that_fails_its_quality_gate_cannot_make_the_engine_lost() -> None:
    far = [3.0, 1.0, math.pi]
    posts = Scripted("posts", lambda i, inp: pose_report("posts", inp.cycle.t, far, 0.05))
    dec = ScriptedDecider("rules", lambda i: Mode.PASSIVE, use=("posts",),
                          gate=Gate(max_correction_m=0.3, quality_ok=False))
    eng = Engine(MAP, {"posts": posts}, dec)
    eng.reset(initial_pose=Pose(0, 0, 0))
    run(eng, cycles(6, step=0.0))
    assert not any(ns["estimate.lost"] for ns in dec.seen)


def _one_line_localizer(truth: Callable[[int], list[float]],
                        rival: Callable[[int], list[float]]) -> Scripted:
    """A localizer that, from cycle 3 on (after a crash), sees one line only: global
    matching proposes ``truth`` and ``rival`` once (cycle 3), then nothing ("needs two
    lines"); tracking finds a fix when its prior is within 20 cm of the truth and matches
    nothing elsewhere."""
    def script(i: int, inp: LocalizerInput) -> Report:
        t = inp.cycle.t
        p = truth(i)
        if inp.mode == "global":
            if i == 3:
                return pose_report("fake", t, p, candidates=[(p, 0.6), (rival(i), 0.6)])
            return Report("fake", t, ReportStatus.NONE, quality={"lines": 1},
                          reason="global matching needs two lines, found 1",
                          evidence=MatchEvidence(100, found=1))
        prior = inp.prior.pose.to_array()
        if math.hypot(prior[0] - p[0], prior[1] - p[1]) > 0.2:
            return Report("fake", t, ReportStatus.NONE, quality={"lines": 1, "matched": 0},
                          reason="none of the 1 lines found matches the map",
                          evidence=MatchEvidence(100, found=1, matched=0))
        rep = pose_report("fake", t, p)
        return Report("fake", t, ReportStatus.POSE, rep.pose, rep.cov,
                      quality={"lines": 1, "matched": 1, "points": 100, "inliers": 90},
                      evidence=MatchEvidence(100, found=1, matched=1, inliers=90))
    return Scripted("fake", script)


@pytest.mark.parametrize("tracked", [True, False])
def test_tracking_the_hypotheses_confirms_what_global_matching_cannot_see(
        tracked: bool) -> None:
    # a crash at cycle 3 moves the robot 0.5 m; global matching proposes the truth and a
    # rival as far from the old estimate (equal priors, equal scores) once, then sees one
    # line only. Tracked, the truth is found again each cycle and the rival matches
    # nothing: confirmed two cycles later. Untracked, nothing tells them apart.
    def truth(i: int) -> list[float]:
        return [i * 0.02 + (0.5 if i >= 3 else 0.0), 0.0, 0.0]

    def rival(i: int) -> list[float]:
        return [i * 0.02 - 0.5, 0.0, 0.0]

    fake = _one_line_localizer(truth, rival)
    dec = ScriptedDecider("rules", lambda i: Mode.ACTIVE if 3 <= i <= 5 else Mode.PASSIVE,
                          gate=Gate(max_correction_m=0.3))
    opts = EngineOptions(hypothesis_trackers=("fake",), track_hypotheses=3 if tracked else 0)
    eng = Engine(MAP, {"fake": fake}, dec, opts)
    eng.reset(initial_pose=Pose(0, 0, 0))
    out = run(eng, cycles(7))
    if tracked:
        assert [e.mode for e in out[3:7]] == [Mode.ACTIVE] * 3 + [Mode.PASSIVE]
        assert out[4].extra.get("request") == LOOK_AROUND  # margin 2.3 < log(20)
        assert "request" not in out[5].extra  # confirmed
        assert out[5].pose.x == pytest.approx(truth(5)[0], abs=1e-6)
        assert out[6].pose.x == pytest.approx(truth(6)[0], abs=1e-6)
        # cycle 4: the crash cycle's global matching found nothing; each hypothesis is
        # tracked (the truth first: equal supports, first proposed first)
        assert fake.calls[5:8] == ["global", "track", "track"]
    else:
        assert all(e.extra.get("request") == LOOK_AROUND for e in out[3:6])
        # not confirmed: the best guess (equal supports, the first proposed) is shown,
        # moved with odometry, as uncertain as an unknown pose
        assert out[5].pose.x == pytest.approx(truth(5)[0], abs=1e-6)
        assert np.sqrt(np.diag(out[5].cov)[:2]) == pytest.approx([100.0, 100.0], rel=0.01)
        assert "track" not in fake.calls[4:8]


def test_localizers_that_proposed_candidates_do_not_track() -> None:
    # global matching proposes the truth every cycle: its ranking already weighs the
    # hypotheses, the localizer is not asked to track them
    def script(i: int, inp: LocalizerInput) -> Report:
        p = [1.0 + i * 0.02, -0.5, 0.3]
        return pose_report("fake", inp.cycle.t, p, candidates=[(p, 0.6), ([-1, 0.5, 0.3], 0.6)])

    fake = Scripted("fake", script)
    eng = Engine(MAP, {"fake": fake}, FixedDecider("hough", ["fake"], REPLACE),
                 EngineOptions(hypothesis_trackers=("fake",)))
    eng.reset()
    run(eng, cycles(3, step=0.0))
    assert fake.calls == ["global"] * 3


@pytest.mark.parametrize(("off_deg", "factor"), [(50.0, 1.0), (70.0, 0.2), (120.0, 0.2)])
def test_a_compass_over_60_degrees_off_contradicts_a_hypothesis(off_deg: float,
                                                                 factor: float) -> None:
    c = Constraint(np.array([[0.0, 0.0, 1.0]]), np.array([0.0]),
                   np.array([[math.radians(3) ** 2]]), np.array([True]))
    compass = Report("compass", 0.0, ReportStatus.PARTIAL, constraint=c)
    pose = np.array([0.0, 0.0, math.radians(off_deg)])
    seen = _headings({"compass": compass})
    assert evidence(pose, seen, None, cycles(1)[0], MAP, EngineOptions()) == pytest.approx(factor)


@pytest.mark.parametrize("displaced", [None, (3.0, 60.0)])
def test_entering_active_widens_the_prior_by_what_the_rules_say(
    displaced: tuple[float, float] | None,
) -> None:
    """A crash pushes the robot a metre (the engine's active_sigma); a referee may carry
    it anywhere (a rule's ``displaced``): the search prior grows by that."""
    class Decider:
        name = "rules"

        def reset(self) -> None:
            pass

        def decide(self, namespace: Mapping[str, Value], t: float) -> Decision:
            mode = Mode.ACTIVE if t >= 0.2 else Mode.PASSIVE
            return Decision(t, mode, ("fake",), (), {"fake": REPLACE}, {"fake": Gate()},
                            (), None, (), (), displaced if mode is Mode.ACTIVE else None)

    fake = Scripted("fake", lambda i, inp: None)
    opts = EngineOptions()
    eng = Engine(MAP, {"fake": fake}, Decider(), options=opts)
    eng.reset(initial_pose=Pose(0, 0, 0))
    cs = cycles(3)
    eng.step(cs[0])
    eng.step(cs[1])
    before = eng.cov
    eng.step(cs[2])
    assert eng.search_prior is not None
    grown = eng.search_prior[1] - before
    sig_m, sig_deg = displaced or (opts.active_sigma_m, opts.active_sigma_deg)
    # the prediction of the third cycle adds a little process noise too
    assert np.sqrt(np.diag(grown)) == pytest.approx(
        [sig_m, sig_m, math.radians(sig_deg)], rel=1e-3)


def turning_cycles(n: int, turn: float, dt: float = 0.1) -> list[Cycle]:
    """A robot turning in place by ``turn`` rad per cycle (odom frame)."""
    return [Cycle(i * dt, OdometryRecord(i * dt, Pose(0.0, 0.0, i * turn)), (), (), i)
            for i in range(n)]


def compass_report(t: float, heading: float, disturbed: bool = False) -> Report:
    rep = heading_report("compass", t, heading)
    return Report(rep.source, t, rep.status, rep.pose, rep.cov, rep.constraint,
                  quality={"disturbed": disturbed})


def test_a_trusted_compass_heading_is_the_global_matchings_prior_while_active() -> None:
    """No pose known (active): the compass reading of cycle 1 reaches the global matching
    from cycle 2 on, moved with odometry's rotation (0.1 rad a cycle), with the compass's
    sigma raised to ``heading_prior_min_sigma_deg``; a disturbed reading (cycle 4) drops
    it."""
    seen: list[tuple[float, float] | None] = []

    def hough_script(i: int, inp: LocalizerInput) -> Report | None:
        seen.append(inp.heading_prior)
        return None

    compass = Scripted("compass", lambda i, inp: (
        compass_report(inp.cycle.t, 0.5) if i == 1 else
        compass_report(inp.cycle.t, 2.0, disturbed=True) if i == 4 else None))
    eng = Engine(MAP, {"hough": Scripted("hough", hough_script), "compass": compass},
                 FixedDecider("hough", ["hough", "compass"], REPLACE))
    eng.reset()
    run(eng, turning_cycles(7, 0.1))
    assert seen[:2] == [None, None]
    sigma = math.radians(EngineOptions().heading_prior_min_sigma_deg)
    for k in (2, 3, 4):
        prior = seen[k]
        assert prior is not None
        assert prior[0] == pytest.approx(0.5 + 0.1 * (k - 1))
        assert prior[1] == pytest.approx(sigma)
    assert seen[5:] == [None, None]


def test_an_ignored_compass_or_the_option_off_gives_no_heading_prior() -> None:
    seen: list[tuple[float, float] | None] = []

    def hough_script(i: int, inp: LocalizerInput) -> Report | None:
        seen.append(inp.heading_prior)
        return None

    for use, opts in ((["hough"], EngineOptions()),
                      (["hough", "compass"], EngineOptions(heading_prior=False))):
        seen.clear()
        compass = Scripted("compass", lambda i, inp: compass_report(inp.cycle.t, 0.5))
        eng = Engine(MAP, {"hough": Scripted("hough", hough_script), "compass": compass},
                     FixedDecider("hough", use, REPLACE), opts)
        eng.reset()
        run(eng, turning_cycles(4, 0.0))
        assert seen == [None] * 4


def test_no_heading_prior_while_a_hypothesis_is_at_that_heading() -> None:
    """Global matching proposes a pose at the compass's heading: it is tracked; the prior
    is not given again (candidates found at the heading would only compete with it)."""
    seen: list[tuple[float, float] | None] = []

    def hough_script(i: int, inp: LocalizerInput) -> Report | None:
        if inp.mode == "global":  # (it also tracks the hypotheses, in track mode)
            seen.append(inp.heading_prior)
        if i == 3 and inp.mode == "global":
            return pose_report("hough", inp.cycle.t, [1.0, 0.0, 0.52],
                               candidates=[([1.0, 0.0, 0.52], 0.5), ([-1.0, 0.0, 0.52], 0.5)])
        return None

    compass = Scripted("compass", lambda i, inp: compass_report(inp.cycle.t, 0.5))
    eng = Engine(MAP, {"hough": Scripted("hough", hough_script), "compass": compass},
                 FixedDecider("hough", ["hough", "compass"], REPLACE))
    eng.reset()
    run(eng, turning_cycles(6, 0.0))
    assert all(seen[k] is not None for k in (1, 2, 3))
    assert eng.hypotheses  # ambiguous: still active
    assert seen[4:] == [None, None]


def test_the_heading_prior_contradicts_hypotheses_between_compass_readings() -> None:
    """The compass reads at 10 Hz, the camera at 30: in a cycle without a reading the
    kept heading still tells a hypothesis turned by 90 degrees apart."""
    c = Constraint(np.array([[0.0, 0.0, 1.0]]), np.array([0.0]),
                   np.array([[math.radians(3) ** 2]]), np.array([True]))
    compass = Report("compass", 0.0, ReportStatus.PARTIAL, constraint=c)
    opts = EngineOptions()
    turned = np.array([0.0, 0.0, math.pi / 2])
    cycle = cycles(1)[0]
    assert evidence(turned, [], None, cycle, MAP, opts) == pytest.approx(1.0)
    fix = (0.0, math.radians(4.0), 0.0)
    assert evidence(turned, [], fix, cycle, MAP, opts) == pytest.approx(0.2)
    # with a reading in the cycle, the reading alone counts (not twice)
    seen = _headings({"compass": compass})
    assert evidence(turned, seen, fix, cycle, MAP, opts) == pytest.approx(0.2)


def test_entering_active_tells_displaceable_localizers_before_matching_again() -> None:
    """A crash (the rules' word): the compass's turn test must not hold the crash's turn
    against it; ``displaced()`` comes before the cycle's data are matched again."""
    calls: list[str] = []

    @dataclass
    class Sensor:
        name: str = "sensor"

        def reset(self) -> None:
            pass

        def displaced(self) -> None:
            calls.append("displaced")

        def update(self, inp: LocalizerInput) -> Report:
            calls.append(inp.mode)
            return Report(self.name, inp.cycle.t, ReportStatus.NONE, reason="none")

    hough = Scripted("hough", lambda i, inp: pose_report("hough", inp.cycle.t, [0, 0, 0]))
    dec = ScriptedDecider("rules", lambda i: Mode.ACTIVE if i == 2 else Mode.PASSIVE,
                          use=("hough",))
    eng = Engine(MAP, {"hough": hough, "sensor": Sensor()}, dec)
    eng.reset(initial_pose=Pose(0.0, 0.0, 0.0))
    run(eng, cycles(3))
    assert calls == ["track", "track", "track", "displaced", "global"]


# ---------------------------------------------------------------------- fast paths
# Each per-cycle shortcut of the engine against the code it replaced (the reference, kept
# here).


def _reference_engine_figures_floats(cov: np.ndarray) -> tuple[float, float, float, float]:
    sx = math.sqrt(max(0.0, float(cov[0, 0])))
    sy = math.sqrt(max(0.0, float(cov[1, 1])))
    a, b, d = float(cov[0, 0]), float(cov[0, 1]), float(cov[1, 1])
    pos = math.sqrt(max(0.0, 0.5 * (a + d) + math.hypot(0.5 * (a - d), b)))
    st = math.degrees(math.sqrt(max(0.0, float(cov[2, 2]))))
    return sx, sy, pos, st


def _reference_groups(spec: MergeSpec) -> list[tuple[str, list[str]]]:
    order: dict[str, list[str]] = {}
    for comp in ("theta", "x", "y"):
        order.setdefault(getattr(spec, comp), []).append(comp)
    return list(order.items())


def test_finite_state_matches_numpy() -> None:
    from fusion.types import finite_state

    rng = np.random.default_rng(3)
    for bad in (None, math.nan, math.inf, -math.inf):
        for where in range(12):
            mean = rng.normal(size=3)
            cov = rng.normal(size=(3, 3))
            if bad is not None:
                (mean if where < 3 else cov.reshape(-1))[where % 3 if where < 3
                                                         else where - 3] = bad
            expected = bool(np.all(np.isfinite(mean)) and np.all(np.isfinite(cov)))
            assert finite_state(mean, cov) is expected


def test_engine_figures_match_the_array_code() -> None:
    rng = np.random.default_rng(5)
    eng = Engine(MAP, {}, FixedDecider("hough", [], REPLACE))
    for _ in range(200):
        a = rng.normal(size=(3, 3)) * rng.choice([1e-6, 1e-2, 1.0])
        cov = a @ a.T
        if rng.random() < 0.2:
            cov[0, 0] = -abs(cov[0, 0])  # the max(0, .) clamps
        figs = eng._engine_figures(1.5, 0.1, cov)
        sx, sy, pos, st = _reference_engine_figures_floats(cov)
        assert (figs["estimate.sigma_x_m"], figs["estimate.sigma_y_m"],
                figs["estimate.sigma_pos_m"], figs["estimate.sigma_theta_deg"]) == (
                    sx, sy, pos, st)
    for m in Mode:
        eng.mode = m
        assert eng._engine_figures(0.0, 0.0, np.eye(3))["mode"] == m.value


def test_cached_groups_match_the_reference() -> None:
    from fusion.engine.apply import merge_groups

    methods = ("replace", "inverse_covariance", "blend", "ekf")
    for x in methods:
        for y in methods:
            for th in methods:
                spec = MergeSpec(x, y, th)  # type: ignore[arg-type]
                got = merge_groups(spec)
                assert [(m, list(c)) for m, c in got] == _reference_groups(spec)
                assert merge_groups(MergeSpec(x, y, th)) is got  # type: ignore[arg-type]


class _RecordingOdometry(OdometryLocalizer):
    """An odometry localizer that keeps the prior of every input it is given."""

    def __init__(self) -> None:
        super().__init__("odometry", OdometryConfig())
        self.priors: list[Estimate] = []

    def update(self, inp: LocalizerInput) -> Report:
        self.priors.append(inp.prior)
        return super().update(inp)


def test_odometry_input_prior_is_the_filter_state_at_the_start_of_the_step() -> None:
    fake = Scripted("fake", lambda i, inp: pose_report(
        "fake", inp.cycle.t, [i * 0.02 + 0.05, 0.03 * i, 0.01 * i]) if i % 3 else None)
    odo = _RecordingOdometry()
    eng = Engine(MAP, {"odometry": odo, "fake": fake},
                 FixedDecider("hough", ["fake"], MergeSpec()))
    for reset_at in (0, 4):
        eng.reset(initial_pose=Pose(0.1, 0.2, 0.3))
        for k, c in enumerate(cycles(8)):
            if k == reset_at == 4:
                eng.reset()  # a reset in between
            before_pose, before_cov = eng.pose, eng.cov
            odo.priors.clear()
            eng.step(c)
            prior = odo.priors[0]
            assert prior.t == c.t
            assert prior.pose == before_pose
            assert np.array_equal(prior.cov, before_cov)


def test_every_absolute_localizer_gets_the_same_input() -> None:
    seen: list[LocalizerInput] = []

    def keep(i: int, inp: LocalizerInput) -> Report | None:
        seen.append(inp)
        return None

    a, b = Scripted("a", keep), Scripted("b", keep)
    eng = Engine(MAP, {"a": a, "b": b}, FixedDecider("hough", ["a", "b"], REPLACE))
    eng.reset(initial_pose=Pose(0, 0, 0))
    eng.step(cycles(1)[0])
    assert len(seen) == 2
    assert seen[0] is seen[1]  # one LocalizerInput, built once for every localizer
    assert seen[0].mode == "track"
    assert seen[0].prior.pose == Pose(0, 0, 0)


def _reference_merge_spec(mean: np.ndarray, cov: np.ndarray, c: Constraint,
                          spec: MergeSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    from fusion.geometry import wrap_angle
    from fusion.merge import merge

    pose, P = mean.copy(), cov.copy()
    changed = False
    for method, comps in _reference_groups(spec):
        r = merge(pose, P, c, method, components=comps,  # type: ignore[arg-type]
                  factor=spec.factor)
        if r.applied:
            pose, P = r.pose, r.cov
            changed = True
    if not changed:
        return None
    corr = pose - mean
    corr[2] = wrap_angle(float(corr[2]))
    return pose, P, corr


def test_merge_spec_equals_the_reference_bit_for_bit() -> None:
    from fusion.engine.apply import merge_by_spec

    rng = np.random.default_rng(11)
    specs = [MergeSpec(), REPLACE, MergeSpec("ekf", "ekf", "ekf"),
             MergeSpec("blend", "blend", "replace", 0.3), MergeSpec("replace", "ekf", "blend")]
    for k in range(200):
        mean = rng.normal(size=3) * [2.0, 2.0, 3.0]
        a = rng.normal(size=(3, 3)) * 0.1
        cov = a @ a.T + np.eye(3) * 1e-4
        z = mean + rng.normal(size=3) * [0.1, 0.1, 3.0]
        c = Constraint(np.eye(3), z, np.diag([0.01, 0.01, 0.02]),
                       np.array([False, False, True]))
        spec = specs[k % len(specs)]
        mean_before, cov_before = mean.copy(), cov.copy()
        got, ref = merge_by_spec(mean, cov, c, spec), _reference_merge_spec(mean, cov, c, spec)
        assert np.array_equal(mean, mean_before)  # the inputs are not written
        assert np.array_equal(cov, cov_before)
        if ref is None:
            assert got is None
            continue
        assert got is not None
        for g, r in zip((got.pose, got.cov, got.correction), ref, strict=True):
            assert np.array_equal(g, r)
        # the innovation's distance is the whole constraint's against the estimate
        # before the merge, whichever group the spec merges first
        assert got.mahalanobis2 == pytest.approx(innovation(mean, cov, c).mahalanobis2,
                                                 rel=1e-9)


def test_the_engine_says_why_it_is_lost_after_repeated_refusals() -> None:
    far = [3.0, 1.0, 1.0]
    fake = Scripted("fake", lambda i, inp: pose_report("fake", inp.cycle.t, far))
    dec = ScriptedDecider("rules", lambda i: Mode.PASSIVE, gate=Gate(max_correction_m=0.3))
    # gross_count out of reach: the refusals alone make it lost
    eng = Engine(MAP, {"fake": fake}, dec, EngineOptions(lost_after=3, gross_count=100))
    eng.reset(initial_pose=Pose(0.5, -0.2, 0.3))
    eng.step(cycles(1, step=0.0)[0])
    first = eng.info.contradictions
    assert [(c.source, c.kind) for c in first] == [("fake", "far"), ("fake", "gross")]
    # from the estimate, which the refused reports leave where it started
    assert first[0].distance_m == pytest.approx(math.hypot(2.5, 1.2), abs=1e-6)
    assert first[0].angle_deg == pytest.approx(math.degrees(0.7), abs=1e-6)
    assert "over the gate" in first[0].detail
    assert not eng.info.lost
    for c in cycles(4, step=0.0)[1:]:
        eng.step(c)
    info = eng.info
    assert info.lost
    assert info.lost_since == pytest.approx(0.2)
    assert info.lost_cause.startswith("3 cycles in a row")
    assert [c.t for c in info.lost_evidence if c.kind == "far"] == pytest.approx(
        [0.0, 0.1, 0.2])
    assert info.to_dict()["lost_cause"] == info.lost_cause


def lost_since_at_30_hz(eng: Engine) -> float | None:
    """Step ``eng`` from the origin through still cycles at 30 Hz until it is lost (at
    most 40); the time it went lost (None: never)."""
    eng.reset(initial_pose=Pose(0, 0, 0))
    for c in cycles(40, step=0.0, dt=1.0 / 30.0):
        eng.step(c)
        if eng.info.lost:
            return eng.info.lost_since
    return None


@pytest.mark.parametrize(("span_s", "lost_at"), [(0.25, 0.3), (None, 0.8)])
def test_a_slow_sensor_is_found_lost_as_soon_as_a_fast_one(span_s: float | None,
                                                          lost_at: float) -> None:
    """A 10 Hz sensor on a 30 Hz control loop: its refusals are a third as many per
    second; the span rule (three or more over lost_after_s) makes the engine lost 0.3 s
    after the first, where counting nine cycles takes 0.8 s."""
    far = [3.0, 1.0, 1.0]

    def every_third(i: int, inp: LocalizerInput) -> Report | None:
        return pose_report("fake", inp.cycle.t, far) if i % 3 == 0 else None

    dec = ScriptedDecider("rules", lambda i: Mode.PASSIVE, gate=Gate(max_correction_m=0.3))
    eng = Engine(MAP, {"fake": Scripted("fake", every_third)}, dec,
                 EngineOptions(lost_after_s=span_s, gross_count=100))
    assert lost_since_at_30_hz(eng) == pytest.approx(lost_at)


@pytest.mark.parametrize(("between", "lost_at"), [
    ("silent", 8 / 30), ("one line matching nothing", 8 / 30), ("lines matched", 16 / 30)])
def test_only_data_that_fit_between_refusals_end_the_span(between: str,
                                                         lost_at: float) -> None:
    """A 30 Hz sensor refusing every other cycle. Silent between its refusals (a slower
    sensor), the span rule finds it lost once they span lost_after_s (the 5th refusal);
    so it does when what it sees between them is one line that matches nothing at the
    estimate (no sign that the estimate fits: after a silent kidnap, the other frames'
    view). Seeing lines that match between them (a view too poor to give a fix, but one
    that fits), it is lost by the count of lost_after refusals (the 9th)."""
    far = [3.0, 1.0, 1.0]

    def script(i: int, inp: LocalizerInput) -> Report | None:
        t = inp.cycle.t
        if i % 2 == 0:
            return pose_report("fake", t, far)
        if between == "silent":
            return None
        matched = 0 if between.startswith("one line") else 2
        found = max(1, matched)
        return Report("fake", t, ReportStatus.NONE,
                      quality={"lines": found, "matched": matched},
                      reason="too few lines for a fix",
                      evidence=MatchEvidence(100, found=found, matched=matched))

    dec = ScriptedDecider("rules", lambda i: Mode.PASSIVE, gate=Gate(max_correction_m=0.3))
    eng = Engine(MAP, {"fake": Scripted("fake", script)}, dec, EngineOptions(gross_count=100))
    assert lost_since_at_30_hz(eng) == pytest.approx(lost_at)


@pytest.mark.parametrize("gross_count", [3, 100])
def test_landmarks_the_estimate_cannot_explain_make_it_lost_while_fixes_apply(
        gross_count: int) -> None:
    """A line matcher following a pose translated along the field keeps applying its
    fixes; posts of a colour seen where that pose puts none (the localizer's evidence
    ``inconsistent``) count as gross contradictions do: lost at the third."""
    truth = [0.0, 0.0, 0.0]
    hough = Scripted("hough", lambda i, inp: pose_report("hough", inp.cycle.t, truth))
    posts = Scripted("posts", lambda i, inp: Report(
        "posts", inp.cycle.t, ReportStatus.NONE, reason="posts where the prior has none",
        evidence=MatchEvidence(2, found=2, inconsistent=True)))
    dec = ScriptedDecider("rules", lambda i: Mode.PASSIVE, use=("hough", "posts"),
                          gate=Gate(max_correction_m=0.3))
    eng = Engine(MAP, {"hough": hough, "posts": posts}, dec,
                 EngineOptions(gross_count=gross_count))
    eng.reset(initial_pose=Pose(0, 0, 0))
    run(eng, cycles(4, step=0.0))
    if gross_count == 3:
        assert [dec.seen[i]["estimate.lost"] for i in range(4)] == [False] * 3 + [True]
        assert eng.info.lost_cause.startswith("posts grossly off 3 times in 2 s")
        assert "the report says its data contradict the prior" in eng.info.lost_cause
    else:  # the track's fixes go on being applied: nothing else says it is wrong
        assert not any(ns["estimate.lost"] for ns in dec.seen)
        assert eng.info.applied == ["hough"]


def test_the_engine_says_which_trusted_report_was_grossly_off() -> None:
    truth = [0.0, 0.0, 0.0]
    far = [3.0, 1.0, math.pi]
    hough = Scripted("hough", lambda i, inp: pose_report("hough", inp.cycle.t, truth))
    posts = Scripted("posts", lambda i, inp: pose_report("posts", inp.cycle.t, far, 0.05))
    dec = ScriptedDecider("rules", lambda i: Mode.PASSIVE, use=("hough", "posts"),
                          gate=Gate(max_correction_m=0.3))
    eng = Engine(MAP, {"hough": hough, "posts": posts}, dec)
    eng.reset(initial_pose=Pose(0, 0, 0))
    run(eng, cycles(3, step=0.0))
    info = eng.info
    assert info.lost
    assert info.lost_cause.startswith("posts grossly off 3 times in 2 s")
    assert "posts 3.16 m / 180.0 deg from the estimate" in info.lost_cause
    gross = [c for c in info.contradictions if c.kind == "gross"]
    assert [c.source for c in gross] == ["posts"]
    assert "Mahalanobis" in gross[0].detail


def test_match_evidence_says_when_the_data_contradict_the_prior() -> None:
    """Two structures or more and none matched, or the localizer's own word, contradict;
    one unmatched line, or a matched one, does not."""
    assert MatchEvidence(100, found=2, matched=0).contradicts
    assert MatchEvidence(100, found=1, matched=0, inconsistent=True).contradicts
    assert not MatchEvidence(100, found=1, matched=0).contradicts
    assert not MatchEvidence(100, found=3, matched=1).contradicts
    assert MatchEvidence(100, found=3, matched=1, inliers=40).inlier_share == 0.4
    assert MatchEvidence(0).inlier_share is None


def test_usual_fraction_is_a_low_percentile_of_the_recent_values() -> None:
    u = UsualFraction(size=50, min_count=10, percentile=10.0)
    for v in np.linspace(0.5, 0.9, 9):
        u.add(float(v))
    assert u.value() is None  # nine values: not learned yet
    u.add(0.95)
    assert u.value() == pytest.approx(float(np.percentile([*np.linspace(0.5, 0.9, 9), 0.95],
                                                          10.0)))
    for _ in range(50):  # the old values leave: the figure follows the log
        u.add(0.2)
    assert len(u) == 50
    assert u.value() == pytest.approx(0.2)


def _explaining(values: Sequence[float], ignore_from: int | None = None) -> tuple[
        Engine, ScriptedDecider]:
    """An engine whose one localizer reports the pose it is at with ``values[i]`` of its
    points explained; from cycle ``ignore_from`` on the decision ignores it."""
    def script(i: int, inp: LocalizerInput) -> Report:
        rep = pose_report("fake", inp.cycle.t, [i * 0.02, 0.0, 0.0])
        return replace(rep, explained=float(values[i]))

    dec = ScriptedDecider("rules", lambda i: Mode.PASSIVE)
    if ignore_from is not None:
        keep = dec.use

        def decide(namespace: Mapping[str, Value], t: float) -> Decision:
            d = ScriptedDecider.decide(dec, namespace, t)
            return replace(d, use=(), ignore=keep) if len(dec.seen) > ignore_from else d
        dec.decide = decide  # type: ignore[method-assign]
    eng = Engine(MAP, {"fake": Scripted("fake", script)}, dec,
                 EngineOptions(explained_history=40, explained_min=5, explained_percentile=5.0))
    eng.reset(initial_pose=Pose(0, 0, 0))
    return eng, dec


def test_the_rules_read_the_usual_explained_fraction_learned_while_tracking() -> None:
    values = [0.9 - 0.01 * (i % 7) for i in range(30)]
    eng, dec = _explaining(values)
    run(eng, cycles(30))
    assert dec.seen[4]["fake.explained_usual"] is None  # four applied fixes before it
    assert dec.seen[5]["fake.explained_usual"] == pytest.approx(
        float(np.percentile(values[:5], 5.0)))
    assert dec.seen[29]["fake.explained_usual"] == pytest.approx(
        float(np.percentile(values[:29], 5.0)))
    assert dec.seen[29]["fake.explained"] == pytest.approx(values[29])
    eng.reset(initial_pose=Pose(0, 0, 0))  # another log: learned again
    eng.step(cycles(1)[0])
    assert dec.seen[-1].get("fake.explained_usual") is None


def test_only_applied_fixes_teach_the_usual_fraction() -> None:
    """A fix the rules ignore (perhaps a wrong track's) says nothing of a good track."""
    values = [0.9] * 10 + [0.1] * 20
    eng, dec = _explaining(values, ignore_from=10)
    run(eng, cycles(30))
    assert dec.seen[29]["fake.explained_usual"] == pytest.approx(0.9)
