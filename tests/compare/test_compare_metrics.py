"""The comparison metrics against hand-computed values (fusion.compare.metrics)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from fusion.compare.metrics import (
    Thresholds,
    Trajectory,
    Truth,
    compute_metrics,
    count_jumps,
    count_wrong_fixes,
    error_series,
    error_stats,
    match_truth,
    metrics_from_files,
    read_trajectory,
    read_truth,
    recovery_times,
)
from fusion.errors import InputError
from fusion.logio import EstimatesWriter, LogWriter
from fusion.types import Estimate, EventRecord, GroundTruthRecord, OdometryRecord, Pose

TH = Thresholds()


def traj(t: list[float], xy: list[tuple[float, float]], theta: list[float] | None = None,
         applied: list[tuple[str, ...]] | None = None) -> Trajectory:
    n = len(t)
    th = theta if theta is not None else [0.0] * n
    pose = np.array([[x, y, a] for (x, y), a in zip(xy, th, strict=True)], dtype=float)
    return Trajectory(np.array(t, dtype=float), pose, ("passive",) * n,
                      tuple(applied or [()] * n), ((),) * n)


def truth(t: list[float], poses: list[tuple[float, float, float]] | None = None) -> Truth:
    ps = poses if poses is not None else [(0.0, 0.0, 0.0)] * len(t)
    return Truth(np.array(t, dtype=float), np.array(ps, dtype=float).reshape(-1, 3))


# --------------------------------------------------------------------------- matching


def test_match_exact_nearest_and_tolerance() -> None:
    gt = truth([0.0, 1.0, 1.0, 2.0])
    idx = match_truth(np.array([0.0, 0.99, 1.5, 2.6, 1.0]), gt, 0.05)
    # 0.99 -> the first of the two records at 1.0; 1.5 and 2.6 are too far
    assert idx.tolist() == [0, 1, -1, -1, 1]


def test_match_tie_takes_the_earlier_and_empty_truth() -> None:
    assert match_truth(np.array([0.5]), truth([0.0, 1.0]), 1.0).tolist() == [0]
    assert match_truth(np.array([0.5, 1.0]), truth([]), 1.0).tolist() == [-1, -1]


def test_truth_from_records_sorts_stably() -> None:
    recs = [GroundTruthRecord(2.0, Pose(2, 0, 0)), GroundTruthRecord(1.0, Pose(1, 0, 0)),
            GroundTruthRecord(1.0, Pose(1.5, 0, 0))]
    gt = Truth.from_records(recs)
    assert gt.t.tolist() == [1.0, 1.0, 2.0]
    assert gt.pose[:, 0].tolist() == [1.0, 1.5, 2.0]


def test_error_series_position_and_wrapped_heading() -> None:
    tr = traj([0.0, 1.0, 2.0], [(1.0, 0.0), (3.0, 4.0), (0.0, 0.0)], [0.1, 3.1, 0.0])
    gt = truth([0.0, 1.0], [(0.0, 0.0, -0.1), (0.0, 0.0, -3.1)])
    err = error_series(tr, gt, 0.01)
    assert err.matched.tolist() == [True, True, False]
    assert err.pos[:2] == pytest.approx([1.0, 5.0])
    assert err.head[:2] == pytest.approx([0.2, 2 * math.pi - 6.2])
    assert math.isnan(err.pos[2])
    assert math.isnan(err.head[2])


# --------------------------------------------------------------------------- statistics


def test_error_stats_by_hand() -> None:
    pos = np.array([0.05, 0.1, 0.3, 0.4, np.nan])
    head = np.radians([1.0, 6.0, 2.0, 30.0, 0.0])
    s = error_stats(pos, head, TH)
    assert s.matched == 4
    assert s.pos_rmse_m == pytest.approx(math.sqrt((0.0025 + 0.01 + 0.09 + 0.16) / 4))
    assert s.pos_p95_m == pytest.approx(0.3 + 0.85 * 0.1)  # rank 0.95 * 3 = 2.85
    assert s.pos_max_m == pytest.approx(0.4)
    assert s.head_rmse_deg == pytest.approx(math.sqrt((1 + 36 + 4 + 900) / 4))
    assert s.head_p95_deg == pytest.approx(6.0 + 0.85 * 24.0)  # sorted 1, 2, 6, 30
    assert s.head_max_deg == pytest.approx(30.0)
    assert s.within_fine == pytest.approx(0.25)   # only (5 cm, 1 deg)
    assert s.within_coarse == pytest.approx(0.5)  # and (10 cm, 6 deg)


def test_error_stats_bounds_are_inclusive_and_empty_is_none() -> None:
    s = error_stats(np.array([0.10, 0.20]), np.radians([5.0, 10.0]), TH)
    assert s.within_fine == pytest.approx(0.5)
    assert s.within_coarse == pytest.approx(1.0)
    e = error_stats(np.array([np.nan]), np.array([np.nan]), TH)
    assert e.matched == 0
    assert e.pos_rmse_m is None
    assert e.within_fine is None


def test_jumps_count_steps_over_one_metre() -> None:
    pose = np.array([[0, 0, 0], [0.5, 0, 0], [2.0, 0, 0], [2.0, 0, 0], [0.9, 0, 0],
                     [0.9, 1.0, 0]], dtype=float)
    assert count_jumps(pose, 1.0) == 2  # 1.5 and 1.1; exactly 1.0 is not a jump
    assert count_jumps(pose[:1], 1.0) == 0


# --------------------------------------------------------------------------- wrong fixes


def _wrong_fix_case() -> tuple[Trajectory, Truth]:
    t = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]
    x = [0.0, 0.0, 0.8, 0.8, 0.0, 0.9, 0.9, 0.0]
    applied: list[tuple[str, ...]] = [(), (), ("hough",), (), (), ("hough",), ("hough",),
                                      ("hough",)]
    return traj(t, [(v, 0.0) for v in x], applied=applied), truth(t)


def test_wrong_fixes_good_to_bad_with_a_fix() -> None:
    tr, gt = _wrong_fix_case()
    err = error_series(tr, gt, 0.01)
    # i=2: fix, 0 -> 0.8 (wrong); i=3: no fix; i=5: fix, 0 -> 0.9 (wrong);
    # i=6: fix but already bad; i=7: fix, bad -> good
    assert count_wrong_fixes(tr, err, [], TH) == 2


def test_wrong_fixes_heading_counts_too() -> None:
    tr = traj([0.0, 1.0], [(0.0, 0.0), (0.0, 0.0)], [0.0, math.radians(25.0)],
              applied=[(), ("compass",)])
    err = error_series(tr, truth([0.0, 1.0]), 0.01)
    assert count_wrong_fixes(tr, err, [], TH) == 1


def test_wrong_fixes_guarded_after_a_displacement_event() -> None:
    tr, gt = _wrong_fix_case()
    err = error_series(tr, gt, 0.01)
    crash = [EventRecord(4.5, "crash")]
    assert count_wrong_fixes(tr, err, crash, TH) == 1  # i=5 is within 1 s of the crash
    far = [EventRecord(3.9, "crash")]  # 5.0 - 1.0 = 4.0 > 3.9: not guarded
    assert count_wrong_fixes(tr, err, far, TH) == 2
    task = [EventRecord(4.5, "task")]  # not a displacement
    assert count_wrong_fixes(tr, err, task, TH) == 2


# --------------------------------------------------------------------------- recovery


T21 = [i * 0.5 for i in range(21)]  # 0.0 .. 10.0


def _errors_bad_at(bad_times: set[float]) -> tuple[Trajectory, Truth]:
    return traj(T21, [(0.5 if ti in bad_times else 0.0, 0.0) for ti in T21]), truth(T21)


def test_recovery_first_good_that_holds() -> None:
    err = error_series(*_errors_bad_at({2.0, 2.5, 3.0, 3.5, 4.0, 5.0}), 0.01)
    rec = recovery_times(err, [EventRecord(2.0, "crash")], TH)
    # good at 4.5 lasts only until the bad 5.0; good from 5.5 to the end (10.0)
    assert [(r.t, r.kind, r.seconds) for r in rec] == [(2.0, "crash", 3.5)]


def test_recovery_hold_exactly_one_second_counts() -> None:
    err = error_series(*_errors_bad_at({2.0, 2.5, 3.0, 3.5, 4.0, 5.5}), 0.01)
    rec = recovery_times(err, [EventRecord(2.0, "kidnap")], TH)
    assert rec[0].seconds == pytest.approx(2.5)  # good 4.5 .. bad 5.5 = 1.0 s


def test_recovery_window_ends_at_the_next_displacement() -> None:
    err = error_series(*_errors_bad_at({2.0, 2.5, 3.0, 3.5, 4.0, 5.0}), 0.01)
    events = [EventRecord(2.0, "crash"), EventRecord(5.2, "kidnap")]
    rec = recovery_times(err, events, TH)
    assert rec[0].seconds is None  # only 4.5 good in [2.0, 5.2), and not for 1 s
    assert rec[1].seconds == pytest.approx(0.3)  # good from 5.5 on


def test_recovery_kick_restart_ends_windows_but_is_not_measured() -> None:
    err = error_series(*_errors_bad_at({2.0, 2.5, 3.0, 3.5, 4.0, 5.0}), 0.01)
    events = [EventRecord(2.0, "crash"), EventRecord(5.2, "kick_restart")]
    rec = recovery_times(err, events, TH)
    assert [(r.kind, r.seconds) for r in rec] == [("crash", None)]


def test_recovery_at_once_and_not_before_the_log_ends() -> None:
    err = error_series(*_errors_bad_at({9.5, 10.0}), 0.01)
    rec = recovery_times(err, [EventRecord(1.0, "crash"), EventRecord(8.9, "crash")], TH)
    assert rec[0].seconds == 0.0  # right at once, good until the next crash
    assert rec[1].seconds is None  # 9.0 good, then bad to the end


def test_recovery_heading_bound() -> None:
    tr = traj(T21, [(0.0, 0.0)] * 21, [math.radians(11.0) if t < 3.0 else 0.0 for t in T21])
    err = error_series(tr, truth(T21), 0.01)
    assert recovery_times(err, [EventRecord(1.0, "crash")], TH)[0].seconds == 2.0


# --------------------------------------------------------------------------- from files


def _write_case(tmp_path: Path, gz: bool = False) -> tuple[Path, Path]:
    log = tmp_path / ("run.jsonl.gz" if gz else "run.jsonl")
    est = tmp_path / "est.jsonl"
    xs = [0.0, 0.0, 0.8, 0.0, 2.0]
    with LogWriter(log) as w:
        for i in range(5):
            w.write(OdometryRecord(float(i), Pose(0, 0, 0)))
            w.write(GroundTruthRecord(float(i), Pose(0, 0, 0)))
        w.write(EventRecord(1.5, "crash", {"flagged": True}))
        w.write_dict({"t": 4.0, "type": "lidar_status", "ok": True})  # unknown: skipped
    with EstimatesWriter(est) as w:
        for i, x in enumerate(xs):
            w.write(Estimate(float(i), Pose(x, 0.0, 0.0), np.eye(3) * 0.01,
                             applied=("hough",) if i == 2 else ()))
    return log, est


@pytest.mark.parametrize("gz", [False, True])
def test_metrics_from_files_by_hand(tmp_path: Path, gz: bool) -> None:
    log, est = _write_case(tmp_path, gz)
    gt, events = read_truth(log)
    assert gt.t.tolist() == [0.0, 1.0, 2.0, 3.0, 4.0]
    assert [(e.t, e.kind, dict(e.values)) for e in events] == [(1.5, "crash", {"flagged": True})]
    m = metrics_from_files(est, log)
    d = m.to_dict()
    assert d["cycles"] == 5
    assert d["matched"] == 5
    assert d["pos_rmse_m"] == pytest.approx(math.sqrt((0.64 + 4.0) / 5))
    assert d["pos_max_m"] == pytest.approx(2.0)
    assert d["within_20cm_10deg"] == pytest.approx(0.6)
    assert d["jumps_over_1m"] == 1  # 0.0 -> 2.0
    assert d["wrong_fixes"] == 0  # the fix at t=2 is within 1 s of the crash at 1.5
    # crash at 1.5: bad at 2.0, good at 3.0 until the bad 4.0: 1.0 s, so recovered at 3.0
    assert d["recoveries"] == [{"t": 1.5, "kind": "crash", "seconds": 1.5}]
    assert d["recovered"] == 1
    assert d["not_recovered"] == 0
    assert d["mean_recovery_s"] == pytest.approx(1.5)
    no_events = metrics_from_files(est, log, events=[])
    assert no_events.wrong_fixes == 1
    assert no_events.recoveries == ()


def test_compute_metrics_equals_the_parts(tmp_path: Path) -> None:
    log, est = _write_case(tmp_path)
    gt, events = read_truth(log)
    tr = read_trajectory(est)
    m = compute_metrics(tr, gt, events, TH, cycles_per_s=100.0)
    err = error_series(tr, gt, TH.tolerance_s)
    assert m.stats == error_stats(err.pos, err.head, TH)
    assert m.cycles_per_s == 100.0
    assert m.to_dict()["cycles_per_s"] == 100.0
    assert "cycles_per_s" not in m.to_dict(include_timing=False)


def test_read_truth_missing_log_is_an_input_error(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"^.*nope\.jsonl:0:0: \(file\): no such file$"):
        read_truth(tmp_path / "nope.jsonl")


def test_read_truth_skips_bad_lines(tmp_path: Path) -> None:
    log = tmp_path / "bad.jsonl"
    log.write_text('{"t": 0, "type": "ground_truth", "pose": [1, 2, 3]}\n'
                   '{"t": 1, "type": "ground_truth", "pose": [1, 2]}\n'
                   '{"t": 2, "type": "ground_truth", "pose": [4, 5, 0.5]}\n')
    gt, _ = read_truth(log)
    assert gt.t.tolist() == [0.0, 2.0]
    assert gt.pose[1].tolist() == [4.0, 5.0, 0.5]
