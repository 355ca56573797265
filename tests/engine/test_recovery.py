"""Recovery across variety: what confirms a hypothesis, how sure the estimate is once it
is confirmed, and which cycles end or make up a run of evidence of being lost."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_engine import (
    MAP,
    Scripted,
    ScriptedDecider,
    cycles,
    pose_report,
    run,
)

from fusion.engine import Engine, EngineOptions
from fusion.engine.hypotheses import confirmed_cov
from fusion.types import Constraint, MatchEvidence, Mode, Pose, Report, ReportStatus
from localizers.base import LocalizerInput
from rules.decision import Gate


def crash_run(proposed: list[float], options: EngineOptions, n: int = 8) -> list[float]:
    """From a known pose at the origin, the rules say active from cycle 1 on (a flagged
    crash); the one localizer proposes ``proposed`` alone, score 0.5, every cycle. The
    estimate's x of the ``n`` cycles (it jumps to the proposal once that is shown as the
    best guess, or confirmed)."""
    def script(i: int, inp: LocalizerInput) -> Report:
        return pose_report("fake", inp.cycle.t, proposed, candidates=[(proposed, 0.5)])

    dec = ScriptedDecider("rules", lambda i: Mode.ACTIVE if i >= 1 else Mode.PASSIVE,
                          gate=Gate(max_correction_m=0.3))
    eng = Engine(MAP, {"fake": Scripted("fake", script)}, dec, options)
    eng.reset(initial_pose=Pose(0, 0, 0))
    return [e.pose.x for e in run(eng, cycles(n, step=0.0))]


def test_a_lone_hypothesis_far_from_the_prior_is_not_confirmed() -> None:
    """After a crash (prior 1 m / 45 deg), a pose 0.5 m away is shown as the best guess
    at its first proposal, in the crash's cycle, and confirmed at its second; one 5 m
    away, proposed alone with the same score, gathers support too slowly to make up for
    its prior (log density -12.5) within the run: the true pose may not have been
    proposed yet, and the estimate dead-reckons. Without the floor it was confirmed as
    soon."""
    opts = EngineOptions()
    near = crash_run([0.5, 0.0, 0.0], opts)
    assert near == pytest.approx([0.0] + [0.5] * 7, abs=1e-6)
    far = crash_run([5.0, 0.0, 0.0], opts)
    assert far == pytest.approx([0.0] * 8, abs=1e-9)
    old = crash_run([5.0, 0.0, 0.0], EngineOptions(confirm_min_support=-math.inf))
    assert old == pytest.approx([0.0] + [5.0] * 7, abs=1e-6)


def test_confirming_a_hypothesis_places_the_robot_not_the_pose() -> None:
    """The estimate on confirmation: the position's standard deviation widened to
    confirmed_sigma_m (the proposal's 1 cm would let the tracking fixes after it barely
    move the estimate), the heading's left as the proposal had it."""
    p = [1.0, -0.5, 0.3]

    def script(i: int, inp: LocalizerInput) -> Report:
        return pose_report("fake", inp.cycle.t, p, sigma=0.01, candidates=[(p, 0.9)])

    opts = EngineOptions()
    eng = Engine(MAP, {"fake": Scripted("fake", script)},
                 ScriptedDecider("rules", lambda i: Mode.PASSIVE), opts)
    eng.reset()  # unknown start: active until a hypothesis is confirmed
    out = run(eng, cycles(2, step=0.0))
    assert out[1].applied == ("fake",)
    sd = np.sqrt(np.diag(out[1].cov))
    assert sd[:2] == pytest.approx([opts.confirmed_sigma_m] * 2, rel=1e-6)
    assert math.degrees(sd[2]) < 1.0


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=9, max_size=9),
       st.floats(1e-6, 1.0))
def test_confirmed_cov_raises_only_the_position_to_the_floor(
        entries: list[float], scale: float) -> None:
    a = scale * np.array(entries).reshape(3, 3)
    cov = a @ a.T + 1e-9 * np.eye(3)
    cov = 0.5 * (cov + cov.T)
    opts = EngineOptions()
    out = confirmed_cov(cov, opts)
    floor = opts.confirmed_sigma_m**2
    # every direction of the position at least the floor, none lowered
    assert np.linalg.eigvalsh(out[:2, :2]).min() >= floor * (1 - 1e-9)
    assert np.linalg.eigvalsh(out - cov).min() >= -1e-12
    assert np.array_equal(out, out.T)  # symmetric to the bit, as the filter keeps it
    assert out[2, 2] == cov[2, 2]
    assert out[:2, 2] == pytest.approx(cov[:2, 2])
    # a position already as uncertain as the floor is left as it is
    wide = cov + np.diag([1.0, 1.0, 0.0])
    assert confirmed_cov(wide, opts) == pytest.approx(wide, abs=1e-12)


def compass_report(t: float, heading: float) -> Report:
    c = Constraint(np.array([[0.0, 0.0, 1.0]]), np.array([heading]),
                   np.array([[math.radians(3) ** 2]]), np.array([True]))
    return Report("compass", t, ReportStatus.PARTIAL, constraint=c)


@pytest.mark.parametrize("compass_every", [3, 0])
def test_a_compass_fix_does_not_end_a_run_of_refusals(compass_every: int) -> None:
    """A full pose 3 m away refused every cycle, and a compass whose heading fits the
    estimate applied every third cycle: the compass says nothing of where the robot is,
    so the refusals' run goes on to lost_after (9) as without it. Counted as a fix, it
    reset the run every third cycle and the engine was never lost."""
    far = [3.0, 1.0, 0.0]

    def compass(i: int, inp: LocalizerInput) -> Report | None:
        if compass_every and i % compass_every == 0:
            return compass_report(inp.cycle.t, 0.0)
        return None

    dec = ScriptedDecider("rules", lambda i: Mode.PASSIVE, use=("fake", "compass"),
                          gate=Gate(max_correction_m=0.3))
    eng = Engine(MAP, {"fake": Scripted("fake", lambda i, inp: pose_report(
                           "fake", inp.cycle.t, far)),
                       "compass": Scripted("compass", compass)},
                 dec, EngineOptions(lost_after_s=None, gross_count=100))
    eng.reset(initial_pose=Pose(0, 0, 0))
    lost_at = None
    for c in cycles(12, step=0.0):
        eng.step(c)
        if eng.info.lost:
            lost_at = c.index
            break
    assert lost_at == 8  # the ninth refusal


def one_line_unmatched(t: float) -> Report:
    return Report("fake", t, ReportStatus.NONE, quality={"lines": 1, "matched": 0},
                  reason="none of the 1 lines found matches the map",
                  evidence=MatchEvidence(100, found=1, matched=0))


DEFAULT = EngineOptions().lost_unmatched_s


@pytest.mark.parametrize(("fix_every", "unmatched_s", "lost_at"), [
    (0, DEFAULT, 0.5),  # by default: one line matching nothing for 0.5 s is a kidnap's
    (0, 2.0, 2.0),      # one line matching nothing, 2 s on end: lost
    (0, None, None),    # the test off
    (20, 2.0, None),    # a fix every 0.67 s ends each run before it is 2 s long
    (10, DEFAULT, None),  # a fix every 0.33 s ends each run before it is 0.5 s long
])
def test_seconds_of_structure_matching_nothing_make_the_engine_lost(
        fix_every: int, unmatched_s: float | None, lost_at: float | None) -> None:
    """A 30 Hz camera that sees one line, every cycle, that matches nothing at the
    estimate: each cycle is inconclusive (no refusal to count), but lost_unmatched_s of
    them in a row with no position fix applied are a silent kidnap's signature (the
    default 0.5 s: the first view after the kidnap, the robot somewhere else)."""
    def script(i: int, inp: LocalizerInput) -> Report:
        t = inp.cycle.t
        if fix_every and i % fix_every == 0:
            return pose_report("fake", t, [0.0, 0.0, 0.0])
        return one_line_unmatched(t)

    dec = ScriptedDecider("rules", lambda i: Mode.PASSIVE)
    eng = Engine(MAP, {"fake": Scripted("fake", script)}, dec,
                 EngineOptions(lost_unmatched_s=unmatched_s))
    eng.reset(initial_pose=Pose(0, 0, 0))
    got = None
    for c in cycles(90, step=0.0, dt=1.0 / 30.0):
        eng.step(c)
        if eng.info.lost:
            got = eng.info.lost_since
            assert "matched none of it" in eng.info.lost_cause
            assert f"lost_unmatched_s {unmatched_s:g}" in eng.info.lost_cause
            break
    if lost_at is None:
        assert got is None
    else:
        assert got == pytest.approx(lost_at + 1.0 / 30.0, abs=1.0 / 30.0 + 1e-9)


def no_lines(t: float) -> Report:
    return Report("fake", t, ReportStatus.NONE, quality={"lines": 0},
                  reason="no line found in 40 points", evidence=MatchEvidence(40))


def unmatched(t: float, lines: int) -> Report:
    return Report("fake", t, ReportStatus.NONE, quality={"lines": lines, "matched": 0},
                  evidence=MatchEvidence(100, found=lines, matched=0))


def _views_script(views: str) -> Callable[[int, LocalizerInput], Report]:
    """A localizer's reports from a string, one character a cycle: "1"/"2" a view of that
    many lines matching nothing, "o" a view of points without a line, "m" a view of a line
    that matches (no fix: the scripted report has no pose), "-" no data."""
    def script(i: int, inp: LocalizerInput) -> Report:
        t, v = inp.cycle.t, views[i]
        if v == "o":
            return no_lines(t)
        if v == "-":
            return Report("fake", t, ReportStatus.NONE, reason="no range points")
        if v == "m":
            return Report("fake", t, ReportStatus.NONE, quality={"lines": 1, "matched": 1},
                          evidence=MatchEvidence(100, found=1, matched=1))
        return unmatched(t, int(v))
    return script


def _lost_at(localizers: dict[str, str], n: int) -> int | None:
    """The cycle (32 Hz, so that half a second is exact in floats) at which an engine of
    these scripted localizers becomes lost, or None."""
    dec = ScriptedDecider("rules", lambda i: Mode.PASSIVE)
    eng = Engine(MAP, {name: Scripted(name, _views_script(v)) for name, v in localizers.items()},
                 dec, EngineOptions())
    eng.reset(initial_pose=Pose(0, 0, 0))
    for i, c in enumerate(cycles(n, step=0.0, dt=1.0 / 32.0)):
        eng.step(c)
        if eng.info.lost:
            assert "lost_unmatched_min 3" in eng.info.lost_cause
            return i
    return None


@pytest.mark.parametrize(("views", "lost_at"), [
    ("1" + "o" * 7 + "1" + "o" * 7 + "1", None),  # stray lines among views of nothing
    ("1" + "m" * 7 + "1" + "m" * 7 + "1", None),  # stray lines among views that match
    ("1o" * 8 + "1", 16),          # as many views of lines as of nothing: a run
    ("2" + "-" * 15 + "2", 16),    # two views of a room matching nothing (a slow laser)
    ("1" + "-" * 15 + "1", None),  # two stray lines: fewer than lost_unmatched_min (3)
    ("1" + "o" * 5 + "1" * 17, 22),  # a stray line, then a run: lost 0.5 s into the run
    # three stray lines 1.3 s apart, nothing seen between them: the first two are stale
    # (under three lines after four times lost_unmatched_s) when the third comes
    ("1" + "-" * 41 + "1" + "-" * 41 + "1", None),
])
def test_which_runs_of_structure_matching_nothing_make_the_engine_lost(
        views: str, lost_at: int | None) -> None:
    """Views whose lines match nothing at the estimate, with no position fix applied, for
    lost_unmatched_s (0.5 s): lost when they hold lost_unmatched_min (3) lines and are
    not outnumbered by views without a line or with a match (after a kidnap nearly every
    view shows lines that match nothing; with the estimate right, a stray line from
    outliers or another robot's edge comes now and then among views of nothing)."""
    assert _lost_at({"fake": views}, len(views)) == lost_at


def test_a_fast_sensors_views_of_nothing_do_not_hide_a_slow_ones_kidnap() -> None:
    """Each localizer's run is its own: a laser at a third of the cycle rate that sees a
    line matching nothing in every scan is a kidnap, even beside a camera that sees points
    and no line in every cycle."""
    laser = ("1--" * 12)[:33]
    assert _lost_at({"laser": laser}, 33) == 18
    assert _lost_at({"laser": laser, "camera": "o" * 33}, 33) == 18
