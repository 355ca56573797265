"""The drift odometry model (fusion.importers.odometry_model) and ``fusion import carmen
--odometry-model drift``."""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fusion.cli import main as cli_main
from fusion.importers.common import ImportStats
from fusion.importers.odometry_model import DriftModel, ModelOdometry, draw_odometry
from fusion.types import (
    ContextRecord,
    GroundTruthRecord,
    OdometryRecord,
    Pose,
    RangePointsRecord,
    Record,
)

QUIET = {"noise_trans": 0.0, "noise_rot": 0.0, "noise_drift": 0.0}


class FakeReader:
    """An importer's reader over given records."""

    def __init__(self, records: list[Record]) -> None:
        self.records = records
        self.stats = ImportStats("fake")

    def __iter__(self) -> Iterator[Record]:
        self.stats = ImportStats("fake")
        for r in self.records:
            self.stats.written[r.type] += 1
            yield r


def path_log(scan_poses: list[tuple[float, float, float]], per_scan: int) -> list[Record]:
    """A context record, then for each scan ``per_scan`` odometry records (poses unused:
    zeros, as in some logs) up to and including the scan's time, the scan and its truth."""
    out: list[Record] = [ContextRecord(t=0.0, values={"source": "carmen"})]
    pts = np.zeros((0, 2))
    for k, p in enumerate(scan_poses):
        t = float(k)
        for j in range(per_scan):
            if k == 0 and j < per_scan - 1:
                continue
            out.append(OdometryRecord(t=t - 1.0 + (j + 1) / per_scan, pose=Pose(0.0, 0.0, 0.0)))
        out.append(RangePointsRecord(t=t, points=pts))
        out.append(GroundTruthRecord(t=t, pose=Pose(*p)))
    return out


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_the_draw_lies_within_the_ranges_and_follows_the_seed(seed: int) -> None:
    m = DriftModel(seed)
    d = draw_odometry(m, np.random.default_rng(seed))
    assert abs(d.scale) <= 0.03
    assert abs(d.rotation_scale) <= 0.02
    assert abs(d.drift_per_m) <= 0.02
    assert draw_odometry(m, np.random.default_rng(seed)) == d
    assert ModelOdometry(FakeReader([]), m).draw == d


def test_draws_of_different_seeds_differ_and_span_the_ranges() -> None:
    draws = [draw_odometry(DriftModel(s), np.random.default_rng(s)) for s in range(200)]
    scales = np.array([d.scale for d in draws])
    drifts = np.array([d.drift_per_m for d in draws])
    assert len(set(scales.tolist())) == 200
    assert scales.min() < -0.025
    assert scales.max() > 0.025
    assert drifts.min() < -0.015
    assert drifts.max() > 0.015


def test_without_noise_the_errors_are_the_drawn_scale_rotation_and_drift() -> None:
    # 10 m straight east, then a quarter turn on the spot, then 4 m north
    poses = [(0.5 * k, 0.0, 0.0) for k in range(21)]
    poses += [(10.0, 0.0, 0.5 * math.pi * k / 6) for k in range(1, 7)]
    poses += [(10.0, 0.5 * k, 0.5 * math.pi) for k in range(1, 9)]
    m = DriftModel(7, **QUIET)
    wrapped = ModelOdometry(FakeReader(path_log(poses, 3)), m)
    recs = list(wrapped)
    d = wrapped.draw
    odo = [r for r in recs if isinstance(r, OdometryRecord)]
    assert len(odo) == 3 * (len(poses) - 1) + 1  # one record per odometry record in
    o = np.array([r.pose.to_array() for r in odo])
    steps = np.hypot(*np.diff(o[:, :2], axis=0).T)
    assert float(np.sum(steps)) == pytest.approx(14.0 * (1 + d.scale), rel=1e-9)
    total_turn = float(np.unwrap(o[:, 2])[-1] - o[0, 2])
    assert total_turn == pytest.approx((1 + d.rotation_scale) * 0.5 * math.pi
                                       + d.drift_per_m * 14.0, abs=1e-9)
    # the first 10 m: the heading drifts by k per metre, linearly
    at_10m = odo[3 * 20]
    assert at_10m.pose.theta == pytest.approx(d.drift_per_m * 10.0, abs=1e-9)


def test_records_keep_their_order_and_the_context_says_what_was_drawn() -> None:
    poses = [(0.1 * k, 0.0, 0.0) for k in range(5)]
    log = path_log(poses, 4)
    log.append(OdometryRecord(t=4.5, pose=Pose(0.0, 0.0, 0.0)))  # after the last scan
    log.append(OdometryRecord(t=4.7, pose=Pose(0.0, 0.0, 0.0)))
    reader = FakeReader(log)
    wrapped = ModelOdometry(reader, DriftModel(3))
    out = list(wrapped)
    kept = [r for r in log if not (isinstance(r, OdometryRecord) and r.t > 4.0)]
    assert [(r.type, r.t) for r in out] == [(r.type, r.t) for r in kept]
    ctx = out[0]
    assert isinstance(ctx, ContextRecord)
    assert ctx.values["source"] == "carmen"
    assert ctx.values["odometry_scale_error"] == wrapped.draw.scale
    assert ctx.values["odometry_drift_rad_per_m"] == wrapped.draw.drift_per_m
    assert ctx.values["odometry_seed"] == 3
    assert wrapped.stats.written["odometry"] == 4 * 4 + 1
    assert wrapped.stats.ignored[
        "odometry records after the last scan (no corrected pose)"] == 2
    # an odometry record at a scan's time carries the scan's true pose: the first one
    # is the odometry frame's origin
    first = next(r for r in out if isinstance(r, OdometryRecord))
    assert first.pose.to_array().tolist() == [0.0, 0.0, 0.0]


def test_the_same_seed_gives_the_same_odometry_and_another_seed_another() -> None:
    poses = [(0.2 * k, 0.05 * k * k, 0.1 * k) for k in range(30)]

    def odo(seed: int) -> np.ndarray:
        recs = list(ModelOdometry(FakeReader(path_log(poses, 5)), DriftModel(seed)))
        return np.array([r.pose.to_array() for r in recs if isinstance(r, OdometryRecord)])

    a, b, c = odo(11), odo(11), odo(12)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)


def test_truth_can_be_left_out() -> None:
    poses = [(0.1 * k, 0.0, 0.0) for k in range(4)]
    wrapped = ModelOdometry(FakeReader(path_log(poses, 2)), DriftModel(1), keep_truth=False)
    out = list(wrapped)
    assert not any(isinstance(r, GroundTruthRecord) for r in out)
    assert wrapped.stats.written["ground_truth"] == 0


@pytest.mark.parametrize("kw", [{"scale_max": -0.1}, {"drift_max": math.nan},
                                {"scale_max": 1.0}])
def test_bad_ranges_are_refused(kw: dict[str, Any]) -> None:
    with pytest.raises(ValueError, match="must be"):
        dataclasses.replace(DriftModel(1), **kw)


def _carmen_lines() -> str:
    """Four scans of a robot driving along x, as a corrected CARMEN log has them: a timed
    ODOM before and after each scan, and right after the scan the untimed repeat of its
    pose (which the importer leaves out); varied
    ranges and microsecond stamps, so that the importer's survey keeps the logger clock."""
    ranges = " ".join(f"{1.5 + 0.01 * (i % 50):.2f}" for i in range(180))
    lines = ["PARAM robot_frontlaser_offset 0.0 nohost 0 0"]
    t = 1000.123457
    for k in range(4):
        x = 0.2 * k
        lines.append(f"ODOM {x - 0.1:.3f} 0 0 0 0 0 {t - 0.1:.6f} host {t - 0.1:.6f}")
        lines.append(f"FLASER 180 {ranges} {x} 0 0 {x} 0 0 {t:.6f} host {t:.6f}")
        lines.append(f"ODOM {x} 0 0 0 0 0 0 host 0")  # the corrected logs' repeat, no time
        lines.append(f"ODOM {x + 0.01:.3f} 0 0 0 0 0 {t + 0.05:.6f} host {t + 0.05:.6f}")
        t += 1.0
    return "\n".join(lines) + "\n"


def test_fusion_import_writes_one_odometry_record_per_odom_line(tmp_path: Path) -> None:
    src = tmp_path / "tiny.log"
    src.write_text(_carmen_lines())
    out = tmp_path / "tiny.jsonl"
    code = cli_main(["import", "carmen", str(src), "--out", str(out), "--poses-are-truth",
                     "--synthetic-odometry", "5", "--odometry-model", "drift"])
    assert code == 0
    recs = [json.loads(line) for line in out.read_text().splitlines()]
    odo = [r for r in recs if r["type"] == "odometry"]
    # 8 timed ODOM lines; the last one follows the last scan (no corrected pose after it)
    assert len(odo) == 8 - 1
    assert recs[0]["type"] == "context"
    assert recs[0]["values"]["odometry_seed"] == 5
    assert "odometry_scale_error" in recs[0]["values"]
    assert sum(r["type"] == "ground_truth" for r in recs) == 4
    # without --poses-are-truth the scans' poses only make the odometry
    code = cli_main(["import", "carmen", str(src), "--out", str(out),
                     "--synthetic-odometry", "5", "--odometry-model", "drift"])
    assert code == 0
    recs = [json.loads(line) for line in out.read_text().splitlines()]
    assert sum(r["type"] == "ground_truth" for r in recs) == 0
    assert sum(r["type"] == "odometry" for r in recs) == 8 - 1
