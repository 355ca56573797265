"""fusion compare --floor: each log's tracking floor reported beside the policies."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest
from paths import F2000_MAP

from fusion.commands import compare as compare_cmd
from fusion.compare.floor import FLOOR
from fusion.compare.run import compare
from fusion.compare.runner import plan, run_job
from fusion.compare.sidecar import write_sidecar
from fusion.errors import UsageError
from fusion.logio import LogWriter, read_estimates
from fusion.types import (
    EventRecord,
    GroundTruthRecord,
    InitialPoseRecord,
    OdometryRecord,
    Pose,
    RangePointsRecord,
)


def write_log(path: Path, push_at: int | None = None, scan_at: Sequence[int] = (),
              truth: bool = True, event_in: str = "log") -> Path:
    """40 cycles at 10 Hz along x at 0.5 m/s, odometry 5 % long; pushed 0.3 m forward and
    0.6 m sideways at cycle ``push_at``, with an event in the log or in its sidecar
    (``event_in``); a range-points record at each cycle of ``scan_at``."""
    with LogWriter(path) as w:
        w.write(InitialPoseRecord(0.0, Pose(-2.0, 0.0, 0.0)))
        x = y = 0.0
        for i in range(40):
            t = i * 0.1
            if i == push_at:
                x, y = x + 0.3, y + 0.6
                if event_in == "log":
                    w.write(EventRecord(t, "crash", {"flagged": True}))
            if i in scan_at:
                w.write(RangePointsRecord(t, np.array([[1.0, 0.5], [1.0, -0.5]])))
            w.write(OdometryRecord(t, Pose(0.05 * i * 1.05, 0.0, 0.0)))
            if truth:
                w.write(GroundTruthRecord(t, Pose(-2.0 + 0.05 * i + x, y, 0.0)))
    events = ([{"t": push_at * 0.1, "kind": "crash", "flagged": True}]
              if push_at is not None and event_in == "sidecar" else None)
    write_sidecar(path, map_path=F2000_MAP, events=events)
    return path


def cli(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="fusion")
    compare_cmd.register(parser.add_subparsers())
    args = parser.parse_args(list(argv))
    code: int = args.run(args)
    return code


def test_the_floor_is_a_policy_of_every_log_where_it_is_named(tmp_path: Path) -> None:
    a = write_log(tmp_path / "a.jsonl")
    b = write_log(tmp_path / "b.jsonl")
    jobs = plan([a, b], ["odometry", FLOOR], tmp_path / "out")
    assert [(j.log_label, j.policy_label) for j in jobs] == [
        ("a", "odometry"), ("a", FLOOR), ("b", "odometry"), ("b", FLOOR)]
    assert jobs[1].estimates.endswith("estimates/a/floor.jsonl")
    assert all(j.policy_label != FLOOR for j in plan([a], ["odometry"], tmp_path / "o"))
    rules = tmp_path / "floor.yaml"
    rules.write_text("rules: []\n")
    with pytest.raises(UsageError, match=r"^two policies are named 'floor'"):
        plan([a], [str(rules), FLOOR], tmp_path / "out")


@pytest.mark.parametrize("event_in", ["log", "sidecar"])
def test_the_floor_corrects_the_odometry_and_takes_the_truth_at_each_scan(
        tmp_path: Path, event_in: str) -> None:
    log = write_log(tmp_path / "pushed.jsonl", push_at=20, scan_at=(25,), event_in=event_in)
    cmp = compare([str(log)], ["odometry", FLOOR], tmp_path / "out", progress=False,
                  plots=False)
    assert cmp.policies == ["odometry", FLOOR]
    odo, floor = cmp.results
    # the 5 % scale error is fitted on the truth (the push, flagged by its event, is not)
    # and taken out: no error before the push, the push from it until the scan, none after
    err = floor.pos_err
    assert np.all(err[:20] < 1e-9)
    assert np.allclose(err[20:25], np.hypot(0.3, 0.6))
    assert np.all(err[25:] < 1e-9)
    assert (odo.metrics.stats.pos_rmse_m or 0.0) > (floor.metrics.stats.pos_rmse_m or 1.0)
    # a contract estimates file like any policy's, one line a cycle
    rows = list(read_estimates(floor.job.estimates))
    assert len(rows) == 40
    assert floor.provenance.policy == FLOOR
    assert "rules" not in floor.provenance.files


def test_a_log_without_ground_truth_has_no_floor(tmp_path: Path) -> None:
    log = write_log(tmp_path / "blind.jsonl", truth=False)
    job = plan([log], ["odometry", FLOOR], tmp_path / "out")[1]
    with pytest.raises(UsageError, match=r"blind\.jsonl: the tracking floor needs "
                       r"ground_truth records at the odometry's cycles; this log has none$"):
        run_job(job)


def test_cli_floor_row_and_its_refusal_without_truth(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = write_log(tmp_path / "straight.jsonl", scan_at=(10, 20, 30))
    base = ["compare", "--logs", str(log), "--policy", "odometry", "--no-plots",
            "--no-progress", "--floor"]
    assert cli([*base, "--out", str(tmp_path / "r")]) == 0
    out, _ = capsys.readouterr()
    rows = {ln.split("|")[1].strip(): ln for ln in out.splitlines() if ln.startswith("| ")}
    assert rows["floor"].startswith("| floor | 0.000 |")
    refusal = (r"^the tracking floor \(--floor\) needs the logs' ground truth: leave out "
               r"--without-truth$")
    with pytest.raises(UsageError, match=refusal):
        cli([*base, "--out", str(tmp_path / "s"), "--without-truth"])
    # named as a policy, the same
    with pytest.raises(UsageError, match=refusal):
        cli([*base[:-1], "--policy", "floor", "--out", str(tmp_path / "t"), "--without-truth"])
