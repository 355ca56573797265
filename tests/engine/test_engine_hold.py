"""Hold without drift: while a rule holds, the estimate shown moves with odometry alone and
the engine keeps estimating; once the hold ends, the held-back correction is applied at the
rule file's rate."""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from paths import F2000_MAP, SCENARIOS
from scenes import ONE_WALL
from schemas import STANDARD

from fusion.engine import Engine, EngineOptions
from fusion.engine.hold import hold_step
from fusion.errors import InputError
from fusion.geometry import compose
from fusion.logio import read_cycles, read_records
from fusion.maps import load_map
from fusion.policies import build_engine
from fusion.sim.scenario import TaskEvent, load_scenario
from fusion.sim.simulate import simulate_to_file
from fusion.types import (
    Cycle,
    GroundTruthRecord,
    Mode,
    OdometryRecord,
    Pose,
    Report,
    ReportStatus,
)
from localizers.base import LocalizerInput
from rules.decision import DEFAULT_RELEASE, Decision, Gate, HoldRelease, MergeSpec
from rules.loader import load_rules
from rules.schema import Value

MAP = ONE_WALL
REPLACE = MergeSpec("replace", "replace", "replace")
STEP, DT = 0.02, 0.1


class Truth:
    """A localizer reporting the true pose: the odometry pose plus an offset that grows by
    2 cm a cycle from cycle 5 on (the odometry under-reads)."""

    name = "fake"

    def reset(self) -> None:
        """Stateless."""

    def update(self, inp: LocalizerInput) -> Report:
        i = inp.cycle.index
        x = i * STEP + 0.02 * max(0, i - 4)
        cov = np.diag([0.01**2, 0.01**2, math.radians(1) ** 2])
        return Report("fake", inp.cycle.t, ReportStatus.POSE, Pose(x, 0.0, 0.0), cov)


class Scripted:
    """Hold from cycle 5 to 14, passive otherwise."""

    name = "rules"

    def __init__(self, release: HoldRelease) -> None:
        self.release = release
        self.seen: list[Mapping[str, Value]] = []

    def reset(self) -> None:
        self.seen.clear()

    def decide(self, namespace: Mapping[str, Value], t: float) -> Decision:
        i = len(self.seen)
        self.seen.append(dict(namespace))
        mode = Mode.HOLD if 5 <= i < 15 else Mode.PASSIVE
        return Decision(t, mode, ("fake",), (), {"fake": REPLACE}, {"fake": Gate()}, (),
                        None, (), release=self.release)


def run(release: HoldRelease, n: int = 40) -> tuple[list[float], list[float], Engine,
                                                    list[Mapping[str, Value]]]:
    dec = Scripted(release)
    eng = Engine(MAP, {"fake": Truth()}, dec)
    eng.reset(initial_pose=Pose(0, 0, 0))
    shown, internal = [], []
    for i in range(n):
        t = i * DT
        est = eng.step(Cycle(t, OdometryRecord(t, Pose(i * STEP, 0.0, 0.0)), (), (), i))
        shown.append(est.pose.x)
        internal.append(float(eng.ekf.mean[0]))
    return shown, internal, eng, dec.seen


def test_the_hold_shows_dead_reckoning_while_the_engine_keeps_estimating() -> None:
    shown, internal, _, seen = run(DEFAULT_RELEASE)
    truth = [i * STEP + 0.02 * max(0, i - 4) for i in range(40)]
    assert internal[14] == pytest.approx(truth[14])  # the engine went on estimating
    # the estimate shown moved with odometry alone during the hold
    np.testing.assert_allclose(np.diff(shown[4:15]), STEP, atol=1e-9)
    held = internal[14] - shown[14]
    assert held == pytest.approx(0.02 * 10)
    assert seen[14]["estimate.held_m"] == pytest.approx(0.02 * 9)


def test_the_held_back_correction_is_applied_at_the_rule_files_rate() -> None:
    rate = 0.5
    shown, internal, _, _ = run(HoldRelease("blend", rate_mps=rate))
    gap = [b - a for a, b in zip(shown, internal, strict=True)]
    # after the hold the gap shrinks by rate * dt a cycle (the new corrections, 2 cm a
    # cycle, are shown at once: only the held-back part is released at the rate)
    for k in range(15, 19):
        assert gap[k] == pytest.approx(max(0.0, gap[k - 1] - rate * DT), abs=1e-9)
    closed = next(k for k in range(15, 40) if gap[k] < 1e-9)
    assert closed == 15 + math.ceil(gap[14] / (rate * DT) - 1e-9) - 1
    assert shown[-1] == pytest.approx(internal[-1])


def test_release_jump_applies_it_at_once() -> None:
    shown, internal, _, _ = run(HoldRelease("jump"))
    assert shown[15] == pytest.approx(internal[15])
    assert shown[14] < internal[14] - 0.1


def test_the_trace_shows_the_held_back_correction_and_the_rate() -> None:
    dec = Scripted(HoldRelease("blend", rate_mps=0.25, rate_dps=5.0))
    eng = Engine(MAP, {"fake": Truth()}, dec)
    eng.reset(initial_pose=Pose(0, 0, 0))
    for i in range(10):
        t = i * DT
        eng.step(Cycle(t, OdometryRecord(t, Pose(i * STEP, 0.0, 0.0)), (), (), i))
    d = eng.info.to_dict()
    held = d["held_back"]
    assert isinstance(held, list)
    assert held[0] == pytest.approx(0.02 * 5)
    assert d["release"] == {"release": "blend", "rate_mps": 0.25, "rate_dps": 5.0}
    assert d["held_applied"] == ["fake"]
    assert d["applied"] == []


RULES = """\
name: test
hold: {release: blend, rate_mps: 0.25, rate_dps: 4}
rules:
  - name: kick
    when: task == 'kick_positioning'
    then: {strategy: hold}
"""


def test_the_rule_files_hold_section_is_loaded_and_checked(tmp_path: Path) -> None:
    path = tmp_path / "r.yaml"
    path.write_text(RULES)
    rs = load_rules(path, STANDARD)
    assert rs.hold == HoldRelease("blend", 0.25, 4.0)
    path.write_text(RULES.replace("rate_mps: 0.25", "rate_mps: -1"))
    with pytest.raises(InputError) as err:
        load_rules(path, STANDARD)
    assert f"{path}:2:" in str(err.value)
    assert "rate_mps" in str(err.value)
    path.write_text(RULES.replace("release: blend", "release: jump"))
    with pytest.raises(InputError) as err:
        load_rules(path, STANDARD)
    assert "a rate is for release: blend" in str(err.value)
    path.write_text(RULES.replace("release: blend", "release: smooth"))
    with pytest.raises(InputError) as err:
        load_rules(path, STANDARD)
    assert "release" in str(err.value)


def _kick_log(tmp: Path) -> Path:
    loaded = load_scenario(SCENARIOS / "robocup-nominal.yaml")
    sc = loaded.scenario
    events = [TaskEvent(kind="task", t=12.0, task="kick_positioning"),
              TaskEvent(kind="task", t=17.0, task="play")]
    log = tmp / "kick.jsonl"
    simulate_to_file(dataclasses.replace(
        loaded, scenario=sc.model_copy(update={"duration_s": 22.0, "events": events})),
        log, seed=202)
    return log


def test_a_simulated_kick_positioning_hold_neither_jumps_nor_drifts_away(
        tmp_path: Path) -> None:
    log = _kick_log(tmp_path)
    engine = build_engine(None, load_map(F2000_MAP))
    truth = {r.t: r.pose.to_array() for r in read_records(log)
             if isinstance(r, GroundTruthRecord)}
    engine.reset()
    rows: list[tuple[float, Mode, np.ndarray, np.ndarray, np.ndarray]] = []
    odo_prev = None
    for c in read_cycles(log):
        est = engine.step(c)
        odo = c.odometry.pose.to_array()
        inc = np.zeros(3) if odo_prev is None else odo - odo_prev
        odo_prev = odo
        rows.append((c.t, est.mode, est.pose.to_array(), truth[c.t], inc))
    held = [r for r in rows if r[1] is Mode.HOLD]
    assert len(held) > 30  # the rule held for a while
    err = [float(np.hypot(*(r[2][:2] - r[3][:2]))) for r in rows if r[0] > 2.0]
    assert max(err) < 0.10
    # while the rule holds, the estimate shown moves by its odometry step, no more
    for a, b in itertools.pairwise(rows):
        if a[1] is Mode.HOLD and b[1] is Mode.HOLD:
            move = float(np.hypot(*(b[2][:2] - a[2][:2])))
            step = float(np.hypot(*b[4][:2]))
            assert move <= step * 1.1 + 1e-3
    after = [float(np.hypot(*(r[2][:2] - r[3][:2]))) for r in rows if 18.0 < r[0] < 22.0]
    assert max(after) < 0.04


class Offsets:
    """A localizer reporting the odometry pose plus a drawn offset each cycle."""

    name = "fake"

    def __init__(self, offsets: list[tuple[float, float, float]]) -> None:
        self.offsets = offsets

    def reset(self) -> None:
        """Stateless."""

    def update(self, inp: LocalizerInput) -> Report:
        i = inp.cycle.index
        dx, dy, dth = self.offsets[i]
        cov = np.diag([0.01**2, 0.01**2, math.radians(1) ** 2])
        return Report("fake", inp.cycle.t, ReportStatus.POSE,
                      Pose(i * STEP + dx, dy, dth), cov)


class Drawn:
    """The strategies drawn for each cycle."""

    name = "rules"

    def __init__(self, modes: list[Mode], release: HoldRelease) -> None:
        self.modes, self.release, self.i = modes, release, 0

    def reset(self) -> None:
        self.i = 0

    def decide(self, namespace: Mapping[str, Value], t: float) -> Decision:
        mode = self.modes[min(self.i, len(self.modes) - 1)]
        self.i += 1
        return Decision(t, mode, ("fake",), (), {"fake": REPLACE}, {"fake": Gate()}, (),
                        None, (), release=self.release)


@settings(max_examples=40, deadline=None)
@given(modes=st.lists(st.sampled_from([Mode.PASSIVE, Mode.HOLD]), min_size=30, max_size=30),
       offsets=st.lists(st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3),
                                  st.floats(-0.5, 0.5)), min_size=30, max_size=30),
       rate=st.floats(0.05, 2.0), rate_dps=st.floats(1.0, 90.0))
def test_a_hold_moves_the_estimate_shown_by_odometry_then_releases_at_the_rate(
        modes: list[Mode], offsets: list[tuple[float, float, float]], rate: float,
        rate_dps: float) -> None:
    release = HoldRelease("blend", rate, rate_dps)
    # every drawn offset is merged (the improbable-innovation gate is tested on its own)
    eng = Engine(MAP, {"fake": Offsets(offsets)}, Drawn(modes, release),
                 EngineOptions(improbable_sigmas=None))
    eng.reset(initial_pose=Pose(0, 0, 0))
    prev_held = np.zeros(3)
    prev_shown: np.ndarray | None = None
    prev_inner = np.zeros(3)
    for i in range(30):
        t = i * DT
        est = eng.step(Cycle(t, OdometryRecord(t, Pose(i * STEP, 0.0, 0.0)), (), (), i))
        shown = est.pose.to_array()
        assert np.all(np.isfinite(shown))
        assert np.all(np.isfinite(est.cov))
        held = np.zeros(3) if eng.held is None else eng.held
        inner = eng.ekf.mean
        gap = inner - shown
        gap[2] = (gap[2] + math.pi) % (2 * math.pi) - math.pi
        np.testing.assert_allclose(gap, held, atol=1e-9)
        if i > 0 and est.mode is Mode.HOLD:
            # dead reckoning: the odometry step along the shown heading, nothing else
            assert prev_shown is not None
            expect = compose(prev_shown, np.array([STEP, 0.0, 0.0]))
            np.testing.assert_allclose(shown[:2], expect[:2], atol=1e-9)
        elif i > 0:
            # released at the rate: from what is held back after the prediction (each
            # estimate moved by the odometry step along its own heading)
            assert prev_shown is not None
            u = np.array([STEP, 0.0, 0.0])
            before = compose(prev_inner, u) - compose(prev_shown, u)
            assert math.hypot(*held[:2]) == pytest.approx(
                max(0.0, math.hypot(*before[:2]) - rate * DT), abs=1e-9)
            assert abs(held[2]) == pytest.approx(
                max(0.0, abs(prev_held[2]) - math.radians(rate_dps) * DT), abs=1e-9)
        prev_held, prev_shown, prev_inner = held.copy(), shown, inner


def test_the_held_back_turn_is_the_shorter_way_round() -> None:
    """Holds whose corrections add up past half a turn hold back the shorter rotation:
    the release turns the estimate shown by 2.81 rad one way, not 3.47 the other (found
    by the property test above with the latest packages' hypothesis)."""
    held = None
    for heading in (0.0, 1.0, 2.0, 3.0):
        held = hold_step(held, np.array([0.0, 0.0, heading]),
                         np.array([0.0, 0.0, heading - 0.8684550153]))
    assert held is not None
    assert float(held[2]) == pytest.approx(3.473820061 - 2.0 * math.pi, abs=1e-6)
    assert -math.pi < float(held[2]) <= math.pi
