"""The heading the engine hands a localizer that learns its heading error: measured by
another localizer's applied fix, never by the learner's own."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np
import pytest
from scenes import ONE_WALL

from fusion.engine import Engine
from fusion.engine.apply import heading_reference, pose_reference
from fusion.types import (
    Constraint,
    Cycle,
    MatchEvidence,
    Mode,
    OdometryRecord,
    Pose,
    Report,
    ReportStatus,
)
from localizers.base import LocalizerInput
from rules.decision import Decision, Gate, MergeSpec
from rules.schema import Value

MAP = ONE_WALL


def fix(name: str, heading: float, var: float, *, partial: bool = False) -> Report:
    """A full fix (``H = I``), or a partial one along a line of normal (0.6, 0.8)."""
    if partial:
        c = Constraint(np.array([[0.6, 0.8, 0.0], [0.0, 0.0, 1.0]]), np.array([1.0, heading]),
                       np.diag([1e-4, var]), np.array([False, True]))
    else:
        c = Constraint(np.eye(3), np.array([1.0, 2.0, heading]), np.diag([1e-4, 1e-4, var]),
                       np.array([False, False, True]))
    status = ReportStatus.PARTIAL if partial else ReportStatus.POSE
    return Report(name, 0.0, status, pose=Pose(1.0, 2.0, heading), cov=np.diag([1e-4] * 3),
                  constraint=c)


def compass(heading: float, var: float) -> Report:
    c = Constraint(np.array([[0.0, 0.0, 1.0]]), np.array([heading]), np.array([[var]]),
                   np.array([True]))
    return Report("compass", 0.0, ReportStatus.PARTIAL, pose=Pose(0.0, 0.0, heading),
                  constraint=c)


def test_the_applied_fix_of_smallest_heading_variance() -> None:
    reports = {"hough": fix("hough", 0.3, 1e-5), "landmarks": fix("landmarks", 0.2, 4e-4),
               "compass": compass(0.1, 1e-6)}
    applied = ["hough", "landmarks", "compass"]
    # the compass learns from the others: never its own reference, however precise
    assert heading_reference(reports, applied, {"compass"}) == ("hough", 0.3, 1e-5)
    assert heading_reference(reports, ["landmarks", "compass"], {"compass"}) == (
        "landmarks", 0.2, 4e-4)
    # without learners, a heading-only report measures the heading as well
    assert heading_reference(reports, applied, set()) == ("compass", 0.1, 1e-6)


def test_a_partial_fix_along_parallel_lines_measures_the_heading() -> None:
    reports = {"hough": fix("hough", -1.2, 2e-5, partial=True)}
    assert heading_reference(reports, ["hough"], {"compass"}) == ("hough", -1.2, 2e-5)


def test_nothing_without_an_applied_heading() -> None:
    line = Constraint(np.array([[0.6, 0.8, 0.0]]), np.array([1.0]), np.array([[1e-4]]),
                      np.array([False]))
    reports = {"hough": fix("hough", 0.3, 1e-5),
               "wall": Report("wall", 0.0, ReportStatus.PARTIAL, constraint=line),
               "none": Report("none", 0.0, ReportStatus.NONE),
               "vague": fix("vague", 0.3, math.inf)}
    assert heading_reference(reports, [], {"compass"}) is None  # hough not applied
    assert heading_reference(reports, ["wall", "none", "vague", "gone"], {"compass"}) is None
    assert heading_reference(reports, ["wall", "hough"], {"compass"}) == pytest.approx(
        ("hough", 0.3, 1e-5))


def test_the_pose_reference_is_an_applied_full_fix_not_a_learners() -> None:
    reports = {"hough": fix("hough", 0.3, 1e-5), "landmarks": fix("landmarks", 0.2, 4e-4),
               "line": fix("line", 0.1, 1e-6, partial=True), "compass": compass(0.1, 1e-6)}
    applied = ["line", "compass", "landmarks", "hough"]
    got = pose_reference(reports, applied, {"landmarks"})
    assert got is not None
    assert got[0] == "hough"
    np.testing.assert_allclose(got[1], [1.0, 2.0, 0.3])
    np.testing.assert_allclose(got[2], np.diag([1e-4, 1e-4, 1e-5]))
    # the landmarks' own fix is a reference for others
    assert pose_reference(reports, ["landmarks", "line"], {"compass"}) is not None
    assert pose_reference(reports, ["landmarks", "line", "compass"], {"landmarks"}) is None


@dataclass
class _Learner:
    """A heading-only localizer that learns from the references it is handed."""

    name: str = "learner"
    got: list[tuple[int, float]] = field(default_factory=list)
    index: int = 0

    def reset(self) -> None:
        self.got.clear()

    def update(self, inp: LocalizerInput) -> Report:
        self.index = inp.cycle.index
        return compass(0.0, 1e-2)

    def heading_reference(self, t: float, heading: float, var: float) -> None:
        self.got.append((self.index, heading))


@dataclass
class _Scripted:
    name: str
    report: Callable[[int, float], Report]

    def reset(self) -> None:
        pass

    def update(self, inp: LocalizerInput) -> Report:
        return self.report(inp.cycle.index, inp.cycle.t)


@dataclass
class _Decider:
    """Passive, but active from cycle ``active_from`` on."""

    active_from: int
    name: str = "rules"
    use: tuple[str, ...] = ("fix", "doubter", "learner")

    def reset(self) -> None:
        pass

    def decide(self, namespace: Mapping[str, Value], t: float) -> Decision:
        i = round(t / 0.1)
        mode = Mode.ACTIVE if i >= self.active_from else Mode.PASSIVE
        return Decision(t, mode, self.use, (), dict.fromkeys(self.use, MergeSpec()),
                        dict.fromkeys(self.use, Gate()), (), None, ())


def test_references_only_while_tracking_in_cycles_without_contradictions() -> None:
    def full_fix(i: int, t: float) -> Report:
        return Report("fix", t, ReportStatus.POSE, Pose(0.01 * i, 0.0, 0.0),
                      np.diag([1e-4, 1e-4, 1e-6]))

    def doubter(i: int, t: float) -> Report:
        # in cycle 3 its data contradict the estimate (the engine doubts the cycle)
        ev = MatchEvidence(50, found=2, matched=2, inconsistent=i == 3)
        return Report("doubter", t, ReportStatus.NONE, reason="scripted", evidence=ev)

    learner = _Learner()
    eng = Engine(MAP, {"fix": _Scripted("fix", full_fix),
                       "doubter": _Scripted("doubter", doubter), "learner": learner},
                 _Decider(active_from=5))
    eng.reset(initial_pose=Pose(0, 0, 0))
    for i in range(8):
        t = round(0.1 * i, 6)
        eng.step(Cycle(t, OdometryRecord(t, Pose(0.01 * i, 0, 0)), (), (), i))
        assert bool(eng.info.contradictions) == (i == 3)
    # not in the contradicted cycle, nor once the rules made the engine search (active)
    assert [i for i, _ in learner.got] == [0, 1, 2, 4]
    assert all(h == pytest.approx(0.0) for _, h in learner.got)
