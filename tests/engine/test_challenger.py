"""The challenger (fusion.engine.active.challenge, Engine._challenge): while tracking, a scan
explained clearly less than usual is matched globally too, and a pose that explains
clearly more than the track on two scans in a row replaces the estimate.

The scene is a corridor whose walls have door recesses at irregular places: an estimate
set 2 m along it is tracked on the long walls, which still explain about two thirds of
each scan (so neither ``scans-unexplained`` nor ``scans-below-usual`` fires), and only
the recesses and the end wall tell the two poses apart.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from paths import ROBOTS, RULES

from fusion.engine import Engine
from fusion.engine.active import Challenger, challenge
from fusion.engine.options import EngineOptions
from fusion.logio import LogWriter, read_estimates
from fusion.policies import make_policy
from fusion.replay import replay
from fusion.robot import load_robot
from fusion.sim.raycast import cast_rays
from fusion.types import (
    Cycle,
    FieldMap,
    GroundTruthRecord,
    InitialPoseRecord,
    OdometryRecord,
    Pose,
    RangePointsRecord,
    Record,
    Report,
    ReportStatus,
    Segment,
)
from localizers.base import LocalizerInput
from localizers.hough import HoughLocalizer

CARMEN_RULES = RULES / "carmen.yaml"
ROBOT = ROBOTS / "carmen-laser.yaml"
SHIFT_T = 35.0
SHIFT = np.array([2.0, 0.0, 0.0])  # along the corridor
SCAN_DT = 1.0


def corridor() -> FieldMap:
    """A 30 m corridor, 2 m wide, closed at both ends, with door recesses 25 cm deep and
    0.9-1.4 m wide at irregular places on both walls (no period near 2 m)."""
    south = [(2.0, 1.2), (5.5, 0.9), (8.3, 1.4), (12.9, 1.0), (16.1, 1.1), (21.0, 0.9),
             (24.2, 1.3)]
    north = [(3.4, 1.0), (7.1, 1.3), (10.2, 0.9), (14.6, 1.2), (18.5, 1.0), (22.7, 1.4),
             (26.8, 0.9)]
    segs: list[tuple[tuple[float, float], tuple[float, float]]] = []
    for recesses, y, depth in ((south, 0.0, -0.25), (north, 2.0, 0.25)):
        x = 0.0
        for x0, w in recesses:
            segs += [((x, y), (x0, y)), ((x0, y), (x0, y + depth)),
                     ((x0, y + depth), (x0 + w, y + depth)), ((x0 + w, y + depth), (x0 + w, y))]
            x = x0 + w
        segs.append(((x, y), (30.0, y)))
    segs += [((0.0, 0.0), (0.0, 2.0)), ((30.0, 0.0), (30.0, 2.0))]
    return FieldMap("corridor", tuple(Segment(f"w{i}", "wall", a, b)
                                      for i, (a, b) in enumerate(segs)))


def true_pose(t: float) -> np.ndarray:
    """Down the corridor at 0.4 m/s, weaving a little."""
    return np.array([3.0 + 0.4 * t, 1.0 + 0.2 * math.sin(0.2 * t), 0.1 * math.cos(0.2 * t)])


def scan(fm: FieldMap, pose: np.ndarray, rng: np.random.Generator,
         discs: np.ndarray | None = None) -> np.ndarray:
    """A 181-beam, 180-degree laser scan (robot frame, 1 cm noise, 30 m range)."""
    rel = np.linspace(-math.pi / 2, math.pi / 2, 181)
    d = np.zeros((0, 3)) if discs is None else discs
    r = cast_rays(pose[:2], pose[2] + rel, fm.seg_start, fm.seg_end, d[:, :2], d[:, 2])
    ok = np.isfinite(r) & (r < 30.0)
    r = r[ok] + rng.normal(0.0, 0.01, int(ok.sum()))
    return np.column_stack([r * np.cos(rel[ok]), r * np.sin(rel[ok])])


def corridor_log(fm: FieldMap, shift: bool, people: bool = False,
                 duration_s: float = 55.0) -> list[Record]:
    """Odometry (exact) at 10 Hz, a scan every second, the start pose known; with
    ``shift``, an ``initial_pose`` record 2 m off (confident: 5 cm, 2 deg) at ``SHIFT_T``
    (the benchmark's shift); with ``people``, from 36 s on, people walking beside the
    robot hide a third to half of some scans from the map."""
    rng = np.random.default_rng(3)
    recs: list[Record] = []
    every = round(SCAN_DT * 10)
    for k in range(round(duration_s * 10) + 1):
        t = 0.1 * k
        pose = true_pose(t)
        recs.append(OdometryRecord(t=t, pose=Pose.from_array(pose)))
        recs.append(GroundTruthRecord(t=t, pose=Pose.from_array(pose)))
        if k == 0:
            recs.append(InitialPoseRecord(t=t, pose=Pose.from_array(pose),
                                          cov=np.diag([1e-4, 1e-4, 1e-4])))
        if shift and k == round(SHIFT_T * 10):
            recs.append(InitialPoseRecord(
                t=t, pose=Pose.from_array(pose + SHIFT),
                cov=np.diag([0.05**2, 0.05**2, math.radians(2.0) ** 2])))
        if k % every == every // 2:
            discs = None
            if people and t > SHIFT_T + 1.0 and k % (3 * every) == every // 2:
                ahead = pose[:2] + np.array([0.9, 0.0])
                discs = np.array([[ahead[0], ahead[1] + 0.35, 0.25],
                                  [ahead[0], ahead[1] - 0.35, 0.25]])
            recs.append(RangePointsRecord(t=t, points=scan(fm, pose, rng, discs)))
    return recs


LEARNED: dict[float, int] = {}
"""The last :func:`run`'s count of learned explained fractions after each scan, by time."""


def run(records: list[Record], fm: FieldMap, tmp: Path,
        options: EngineOptions | None = None) -> tuple[list[tuple[float, float]], Engine]:
    """Replay under the shipped CARMEN set-up; (time, position error) of every estimate."""
    log = tmp / "log.jsonl"
    with LogWriter(log) as w:
        for r in records:
            w.write(r)
    engine = make_policy(str(CARMEN_RULES), fm, load_robot(ROBOT))
    assert isinstance(engine, Engine)
    if options is not None:
        engine.options = options
    out = tmp / "est.jsonl"
    LEARNED.clear()

    def count(cycle: Cycle, _est: object, _policy: object) -> None:
        if any(isinstance(r, RangePointsRecord) for r in cycle.records):
            usual = engine.usual.get("hough")
            LEARNED[round(cycle.t, 3)] = 0 if usual is None else len(usual)

    replay(log, out, engine, on_cycle=count)
    truth = {r.t: r.pose.to_array() for r in records if isinstance(r, GroundTruthRecord)}
    errs = []
    for row in read_estimates(out):
        g = truth[row.t]
        errs.append((row.t, math.hypot(row.pose[0] - g[0], row.pose[1] - g[1])))
    return errs, engine


def test_the_wrong_track_explains_about_two_thirds_of_each_scan() -> None:
    # what makes the scene a test of the challenger: 2 m off, the scans are explained
    # well under 0.8 of the usual fraction but over the rules' 0.5 (and 0.15)
    fm = corridor()
    loc = make_policy(str(CARMEN_RULES), fm, load_robot(ROBOT)).localizers["hough"]  # type: ignore[attr-defined]
    assert isinstance(loc, HoughLocalizer)
    rng = np.random.default_rng(0)
    none = Report("hough", 0.0, ReportStatus.NONE)
    for t in (SHIFT_T + 0.5, SHIFT_T + 1.5, SHIFT_T + 2.5):
        g = true_pose(t)
        pts = scan(fm, g, rng)
        here, off = loc.explained(pts, g, none), loc.explained(pts, g + SHIFT, none)
        assert here is not None
        assert off is not None
        assert here > 0.95
        assert 0.5 < off / here < 0.8


def test_a_wrong_track_2_m_off_is_replaced_within_two_scans(tmp_path: Path) -> None:
    fm = corridor()
    records = corridor_log(fm, shift=True)
    errs, engine = run(records, fm, tmp_path)
    assert max(e for t, e in errs if t < SHIFT_T) < 0.05
    assert min(e for t, e in errs if SHIFT_T <= t < SHIFT_T + 1.0) > 1.9  # shifted
    # the first scan after the shift (35.5 s) puts the challenger up, the second (36.5 s)
    # confirms it: the track is back there and stays
    assert max(e for t, e in errs if t >= SHIFT_T + 1.5) < 0.05
    # the engine never went active: the challenger, not the rules, found it
    assert engine.known
    assert not engine.lost
    # the two scans of the wrong track taught nothing of what is usual here; the scans
    # before and after them did
    assert LEARNED[SHIFT_T + 0.5] == LEARNED[SHIFT_T - 0.5]
    assert LEARNED[SHIFT_T + 1.5] == LEARNED[SHIFT_T - 0.5]
    assert LEARNED[SHIFT_T + 2.5] > LEARNED[SHIFT_T + 1.5]
    assert LEARNED[SHIFT_T - 0.5] > LEARNED[SHIFT_T - 1.5]
    # without the challenger the wrong track is followed to the end of the log
    off = replace(engine.options, challenge_below=0.0)
    slow, _ = run(records, fm, tmp_path, off)
    assert min(e for t, e in slow if t >= SHIFT_T) > 1.5


def test_scans_hidden_by_people_are_matched_globally_but_never_switch(tmp_path: Path) -> None:
    # tracked, some scans are explained far less than usual (people beside the robot):
    # global matching runs on them, finds no pose explaining clearly more, and the
    # estimate stays where it is
    fm = corridor()
    records = corridor_log(fm, shift=False, people=True)
    calls: list[float] = []
    engine = make_policy(str(CARMEN_RULES), fm, load_robot(ROBOT))
    assert isinstance(engine, Engine)
    hough = engine.localizers["hough"]
    update = hough.update

    def counting(inp: LocalizerInput) -> Report:
        if inp.mode == "global":
            calls.append(inp.cycle.t)
        return update(inp)

    hough.update = counting  # type: ignore[method-assign]
    log = tmp_path / "log.jsonl"
    with LogWriter(log) as w:
        for r in records:
            w.write(r)
    replay(log, tmp_path / "est.jsonl", engine)
    truth = {r.t: r.pose.to_array() for r in records if isinstance(r, GroundTruthRecord)}
    errs = [math.hypot(row.pose[0] - truth[row.t][0], row.pose[1] - truth[row.t][1])
            for row in read_estimates(tmp_path / "est.jsonl")]
    assert len(calls) >= 3  # the hidden scans were challenged
    assert max(errs) < 0.05
    # and they taught the usual fraction (nothing explained them better)
    usual = engine.usual["hough"].value()
    assert usual is not None
    assert usual < 0.9


# --------------------------------------------------------------------------- challenge()

OPTS = EngineOptions()
MEAN = np.array([5.0, 1.0, 0.0])


def global_report(*cands: tuple[tuple[float, float, float], float]) -> Report:
    poses = tuple((Pose(*p), s) for p, s in cands)
    return Report("hough", 0.0, ReportStatus.POSE, pose=poses[0][0],
                  cov=np.diag([1e-3, 1e-3, 1e-4]), candidates=poses)


def test_a_candidate_must_explain_clearly_more_than_the_track_and_look_usual() -> None:
    # track 0.6, usual 0.9: a candidate needs max(0.6 + 0.2, 0.8 * 0.9) = 0.8
    rep = global_report(((7.0, 1.0, 0.0), 0.79))
    assert challenge(None, 0.6, 0.9, rep, MEAN, OPTS) is None
    rep = global_report(((7.0, 1.0, 0.0), 0.81))
    ch = challenge(None, 0.6, 0.9, rep, MEAN, OPTS)
    assert ch is not None
    assert ch.wins == 1
    assert ch.explained == 0.81
    # the usual floor: a track at 0.3 on a log usually at 0.9 needs 0.72, not 0.5
    rep = global_report(((7.0, 1.0, 0.0), 0.6))
    assert challenge(None, 0.3, 0.9, rep, MEAN, OPTS) is None


def test_the_track_itself_is_no_challenger() -> None:
    rep = global_report(((5.1, 1.05, 0.02), 0.99), ((9.0, 1.0, 0.0), 0.85))
    ch = challenge(None, 0.5, 0.9, rep, MEAN, OPTS)
    assert ch is not None
    assert ch.pose[0] == 9.0  # the best candidate is the estimate: the next one


def test_a_challenger_found_again_wins_once_more_else_a_new_one_starts() -> None:
    prev = Challenger(np.array([7.0, 1.0, 0.0]), np.eye(3), 1, 0.9, 0.5)
    rep = global_report(((11.0, 1.0, 0.0), 0.95), ((7.1, 1.0, 0.01), 0.9))
    ch = challenge(prev, 0.5, 0.9, rep, MEAN, OPTS)
    assert ch is not None
    assert ch.wins == 2
    assert abs(ch.pose[0] - 7.1) < 1e-12
    elsewhere = global_report(((11.0, 1.0, 0.0), 0.95))
    ch = challenge(prev, 0.5, 0.9, elsewhere, MEAN, OPTS)
    assert ch is not None
    assert ch.wins == 1
    assert ch.pose[0] == 11.0
    failed = Report("hough", 0.0, ReportStatus.NONE, reason="no pose hypothesis fits the map")
    assert challenge(prev, 0.5, 0.9, failed, MEAN, OPTS) is None


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(4.0, 7.0), st.floats(0.0, 2.0), st.floats(-0.5, 0.5),
                          st.floats(0.0, 1.0)), max_size=6),
       st.floats(0.0, 1.0), st.floats(0.05, 1.0))
def test_a_challenger_is_never_the_estimate_nor_below_what_it_needs(
        cands: list[tuple[float, float, float, float]], track: float, usual: float) -> None:
    if not cands:
        rep = Report("hough", 0.0, ReportStatus.NONE)
    else:
        rep = global_report(*(((x, y, th), s) for x, y, th, s in cands))
    ch = challenge(None, track, usual, rep, MEAN, OPTS)
    if ch is None:
        return
    assert ch.explained >= track + OPTS.challenge_margin
    assert ch.explained >= OPTS.challenge_below * usual
    far = math.hypot(ch.pose[0] - MEAN[0], ch.pose[1] - MEAN[1]) > OPTS.hypothesis_match_m
    turned = abs(math.degrees(math.atan2(math.sin(ch.pose[2]), math.cos(ch.pose[2])))) > (
        OPTS.hypothesis_match_deg)
    assert far or turned
    assert np.all(np.isfinite(ch.pose))
    assert np.all(np.isfinite(ch.cov))


def test_a_cycle_without_a_scan_keeps_the_challenger_moving_with_odometry() -> None:
    # between two scans the challenger is moved by odometry like the estimate
    fm = corridor()
    engine = make_policy(str(CARMEN_RULES), fm, load_robot(ROBOT))
    assert isinstance(engine, Engine)
    engine.reset(initial_pose=Pose(5.0, 1.0, 0.0))
    engine.step(Cycle(0.0, OdometryRecord(0.0, Pose(0.0, 0.0, 0.0)), ()))
    engine.challengers["hough"] = Challenger(np.array([7.0, 1.0, 0.0]), np.eye(3), 1, 0.9, 0.5)
    engine.step(Cycle(0.1, OdometryRecord(0.1, Pose(0.05, 0.0, 0.0)), ()))
    ch = engine.challengers["hough"]
    assert abs(ch.pose[0] - 7.05) < 1e-9
    assert abs(ch.pose[1] - 1.0) < 1e-9
