"""Never lost for good: the fraction of scan points the map explains (Report.explained,
``hough.explained``) and the ``scans-unexplained`` rule of configs/rules/carmen.yaml that
relocalizes globally when it collapses."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from paths import ROBOTS, RULES, SCENARIOS
from scenes import room

from fusion.engine import Engine
from fusion.geometry import inverse, transform_points
from fusion.logio import LogWriter, read_estimates
from fusion.maps import load_map
from fusion.policies import make_policy
from fusion.replay import replay
from fusion.robot import load_robot
from fusion.sim.scenario import CrashEvent, LoadedScenario, load_scenario
from fusion.sim.simulate import simulate
from fusion.types import FieldMap, GroundTruthRecord, Record, Report, ReportStatus
from localizers.hough import HoughConfig, HoughLocalizer
from rules.schema import namespace_from_reports

CARMEN_RULES = RULES / "carmen.yaml"
ROBOT = ROBOTS / "carmen-laser.yaml"
SHIFT_T = 10.0


def wall_points(fm: FieldMap, pose: np.ndarray) -> np.ndarray:
    pts = []
    for a, b in zip(fm.seg_start, fm.seg_end, strict=True):
        k = max(int(np.hypot(*(b - a)) * 20), 2)
        f = (np.arange(k) + 0.5) / k
        pts.append(a + f[:, None] * (b - a))
    return transform_points(inverse(pose), np.vstack(pts))


def test_explain_auto_follows_the_refinement() -> None:
    """``explain: auto`` (the default) carries the explained fraction on refined fixes
    only: a laser's, not a camera's (``refine: auto`` decides from the learned noise)."""
    fm = room(cupboard=False)
    truth = np.array([3.0, 2.5, 0.3])
    scan = wall_points(fm, truth)
    cov = np.diag([0.05**2, 0.05**2, math.radians(2.0) ** 2])
    for refine, carried in ((True, True), (False, False)):
        rep = HoughLocalizer("hough", HoughConfig(refine=refine), fm).track(scan, truth, cov,
                                                                          0.0)
        assert rep.status is ReportStatus.POSE
        assert (rep.explained is not None) is carried
    off = HoughLocalizer("hough", HoughConfig(refine=True, explain=False), fm)
    assert off.track(scan, truth, cov, 0.0).explained is None


@pytest.mark.parametrize("refine", [True, False])
def test_explained_is_high_at_the_pose_and_collapses_two_metres_off(refine: bool) -> None:
    """With the point refinement or without it (the fraction then goes into the line
    match's report as it is made)."""
    fm = room(cupboard=False)
    loc = HoughLocalizer("hough", HoughConfig(explained_tol_m=0.05, refine=refine,
                                              explain=True), fm)
    truth = np.array([3.0, 2.5, 0.3])
    rng = np.random.default_rng(1)
    pts = wall_points(fm, truth) + rng.normal(0.0, 0.01, (1, 2))
    clutter = rng.uniform(-3.0, 3.0, (40, 2))
    scan = np.vstack([pts, clutter])
    cov = np.diag([0.05**2, 0.05**2, math.radians(2.0) ** 2])
    here = loc.track(scan, truth, cov, 0.0)
    assert here.explained is not None
    assert here.explained == pytest.approx(len(pts) / len(scan), abs=0.05)
    # a prior 10 cm and 1 degree off explains little of the scan; its fix, near it, the
    # scan's share on the walls
    near = truth + np.array([0.08, -0.06, math.radians(1.0)])
    at_near = loc.explained(scan, near, Report("hough", 0.0, ReportStatus.NONE))
    assert at_near is not None
    assert at_near < here.explained - 0.2
    fixed = loc.track(scan, near, cov, 0.0)
    assert fixed.explained == pytest.approx(here.explained, abs=0.05)
    shifted = truth + np.array([1.6, -1.2, 0.0])  # 2 m, along no wall
    at_prior = loc.explained(scan, shifted, Report("hough", 0.0, ReportStatus.NONE))
    assert at_prior is not None
    assert at_prior < 0.2
    # tracked from there, the fix found near the wrong prior explains far less too (this
    # room's parallel walls line up a part of the scan 1.2 m off)
    off = loc.track(scan, shifted, cov, 0.0)
    assert off.explained is not None
    assert off.explained < here.explained - 0.3
    # the rules read the typed field as <source>.explained
    ns = namespace_from_reports([off], {}, {})
    assert ns["hough.explained"] == off.explained
    # without the key the figure is not measured
    plain = HoughLocalizer("hough", HoughConfig(), fm).track(scan, truth, cov, 0.0)
    assert plain.explained is None
    assert "hough.explained" not in namespace_from_reports([plain], {}, {})


def test_a_report_without_the_figure_leaves_it_missing() -> None:
    rep = Report("hough", 0.0, ReportStatus.NONE)
    assert "hough.explained" not in namespace_from_reports([rep], {}, {})


def shifted_log() -> tuple[list[Record], Path]:
    """The office scenario with a scan every 2 s (as sparse as the sparse CARMEN logs), no
    walkers, and the robot silently shifted by 2 m at ``SHIFT_T``."""
    loaded = load_scenario(SCENARIOS / "office-laser.yaml")
    sc = loaded.scenario
    laser = sc.sensors.laser
    assert laser is not None
    sensors = sc.sensors.model_copy(update={"laser": laser.model_copy(update={"rate_hz": 0.5})})
    crash = CrashEvent(kind="crash", t=SHIFT_T, displacement_m=2.0, rotation_deg=0.0,
                       flagged=False)
    sc = sc.model_copy(update={
        "sensors": sensors, "rate_hz": 10.0, "duration_s": 26.0, "events": [crash],
        "other_robots": sc.other_robots.model_copy(update={"count": 0}),
    })
    assert loaded.map_path is not None
    return list(simulate(LoadedScenario(sc, loaded.path, loaded.map_path))), loaded.map_path


def replay_errors(records: list[Record], map_path: Path, rules: Path, tmp: Path,
                  lost_unmatched_s: float | None = 2.0) -> list[tuple[float, float, float]]:
    """Each estimate's time, position error (m) and position standard deviation (m)."""
    log = tmp / "log.jsonl"
    with LogWriter(log) as w:
        for r in records:
            w.write(r)
    policy = make_policy(str(rules), load_map(map_path), load_robot(ROBOT))
    assert isinstance(policy, Engine)
    policy.options = replace(policy.options, lost_unmatched_s=lost_unmatched_s)
    out = tmp / "est.jsonl"
    replay(log, out, policy)
    truth = {r.t: r.pose.to_array() for r in records if isinstance(r, GroundTruthRecord)}
    errs = []
    for row in read_estimates(out):
        g = truth.get(row.t)
        if g is not None:
            errs.append((row.t, math.hypot(row.pose[0] - g[0], row.pose[1] - g[1]),
                         math.sqrt(max(row.cov[0, 0], row.cov[1, 1]))))
    return errs


def test_a_pose_shifted_by_2_m_mid_log_is_detected_and_recovered(tmp_path: Path) -> None:
    records, map_path = shifted_log()
    errs = replay_errors(records, map_path, CARMEN_RULES, tmp_path)
    before = [e for t, e, _ in errs if t < SHIFT_T - 0.05]
    assert max(before) < 0.1
    # the shift's first scan: its pose is proposed and shown at once, as a guess (the
    # standard deviation of an unknown pose), and the second scan (2 s later) confirms it
    assert max(e for t, e, _ in errs if t >= SHIFT_T) < 0.1
    assert min(sd for t, _, sd in errs if SHIFT_T <= t < SHIFT_T + 2.0) > 10.0
    assert max(sd for t, _, sd in errs if t >= SHIFT_T + 2.0) < 0.5
    # the rule is what finds it at the first scan. Without it, the engine finds itself
    # lost at the second (two scans whose lines match nothing, lost_unmatched_s = 2 s
    # apart), and is back two scans later, the dead-reckoned pose shown until then (a
    # lost engine's best guess is not shown: being lost is inferred, and may be wrong);
    # without that test too, the EKF refuses nine fixes first (18 s here)
    text = CARMEN_RULES.read_text()
    start = text.index("  - name: scans-unexplained")
    end = text.index("  - name:", start + 10)
    without = tmp_path / "without.yaml"
    without.write_text(text[:start] + text[end:])
    engine_only = replay_errors(records, map_path, without, tmp_path)
    assert min(e for t, e, _ in engine_only if SHIFT_T <= t < SHIFT_T + 6.0) > 1.5
    assert max(e for t, e, _ in engine_only if t >= SHIFT_T + 6.0) < 0.1
    slow = replay_errors(records, map_path, without, tmp_path, lost_unmatched_s=None)
    assert min(e for t, e, _ in slow if SHIFT_T <= t < SHIFT_T + 8.0) > 1.5
