"""fusion compare end to end on small hand-written logs: planning, report files, CLI, TUM."""

from __future__ import annotations

import argparse
import csv
import json
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest
from paths import F2000_MAP

from fusion.commands import compare as compare_cmd
from fusion.commands import export as export_cmd
from fusion.compare.metrics import metrics_from_files
from fusion.compare.run import compare
from fusion.compare.runner import RunResult, expand_logs, plan, run_jobs, run_local, summarize
from fusion.compare.sidecar import read_sidecar, sidecar_path, write_sidecar
from fusion.compare.tum import export_estimates, export_ground_truth, tum_line
from fusion.errors import InputError, UsageError
from fusion.logio import LogWriter, read_estimates
from fusion.types import EventRecord, GroundTruthRecord, InitialPoseRecord, OdometryRecord, Pose


def write_log(path: Path, n: int = 40, push_at: int | None = None, events: bool = True) -> Path:
    """A robot driving along x at 0.5 m/s, 10 Hz; odometry 5 % long; optionally pushed
    0.6 m sideways at cycle ``push_at`` (a crash that odometry does not see)."""
    with LogWriter(path) as w:
        w.write(InitialPoseRecord(0.0, Pose(-2.0, 0.0, 0.0)))
        y = 0.0
        for i in range(n):
            t = i * 0.1
            if push_at is not None and i == push_at:
                y += 0.6
                if events:
                    w.write(EventRecord(t, "crash", {"flagged": False}))
            w.write(OdometryRecord(t, Pose(0.05 * i * 1.05, 0.0, 0.0)))
            w.write(GroundTruthRecord(t, Pose(-2.0 + 0.05 * i, y, 0.0)))
    return path


def cli(module: object, argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="fusion")
    sub = parser.add_subparsers()
    module.register(sub)  # type: ignore[attr-defined]
    args = parser.parse_args(list(argv))
    code: int = args.run(args)
    return code


@pytest.fixture
def logs(tmp_path: Path) -> Path:
    d = tmp_path / "logs"
    d.mkdir()
    write_log(d / "straight.jsonl")
    write_log(d / "pushed.jsonl", push_at=20)
    for name in ("straight", "pushed"):
        write_sidecar(d / f"{name}.jsonl", map_path=F2000_MAP)
    return d


# --------------------------------------------------------------------------- sidecar


def test_sidecar_path_and_round_trip(tmp_path: Path) -> None:
    assert sidecar_path("a/run.jsonl") == Path("a/run.meta.json")
    assert sidecar_path("a/run.jsonl.gz") == Path("a/run.meta.json")
    log = tmp_path / "run.jsonl"
    write_sidecar(log, map_path=F2000_MAP, events=[{"t": 1.0, "kind": "kidnap"}])
    meta = read_sidecar(log)
    assert meta.map is not None
    assert meta.map.resolve() == F2000_MAP.resolve()
    assert meta.events is not None
    assert [(e.t, e.kind, dict(e.values)) for e in meta.events] == [
        (1.0, "kidnap", {"flagged": False})]
    assert read_sidecar(tmp_path / "other.jsonl").map is None


def test_sidecar_errors_name_file_line_and_key(tmp_path: Path) -> None:
    log = tmp_path / "run.jsonl"
    sidecar_path(log).write_text('{\n  "map": "missing.yaml"\n}\n')
    with pytest.raises(InputError) as err:
        read_sidecar(log)
    assert str(err.value) == f"{sidecar_path(log)}:2:3: map: no such map file: missing.yaml"
    sidecar_path(log).write_text('{"mapp": "x.yaml"}\n')
    with pytest.raises(InputError, match=r"run\.meta\.json:1:2: mapp: .*"):
        read_sidecar(log)


# --------------------------------------------------------------------------- planning


def test_plan_errors(tmp_path: Path, logs: Path) -> None:
    with pytest.raises(UsageError, match=r"^no log file matches '.*nothing\*\.jsonl'$"):
        expand_logs([str(tmp_path / "nothing*.jsonl")])
    bare = write_log(tmp_path / "bare.jsonl", n=3)
    with pytest.raises(UsageError, match=r"bare\.jsonl: no map for this log: give --map MAP, "
                       r"or write its sidecar bare\.meta\.json with a \"map\" key"):
        plan([bare], ["odometry"], tmp_path / "out")
    with pytest.raises(UsageError, match=r"^unknown policy 'odometri'.*did you mean "
                       r"'odometry'\?$"):
        plan([bare], ["odometri"], tmp_path / "out", map_path=F2000_MAP)
    with pytest.raises(UsageError, match=r"^two policies are named 'odometry'"):
        plan([bare], ["odometry", "odometry"], tmp_path / "out", map_path=F2000_MAP)
    with pytest.raises(UsageError, match=r"^give at least one --policy$"):
        plan([bare], [], tmp_path / "out", map_path=F2000_MAP)
    with pytest.raises(UsageError, match=r"^--jobs must be at least 1, got 0$"):
        run_jobs([], n_jobs=0)


def test_expand_logs_skips_sidecars_and_sorts(logs: Path) -> None:
    found = expand_logs([str(logs / "*")])
    assert [p.name for p in found] == ["pushed.jsonl", "straight.jsonl"]


# --------------------------------------------------------------------------- the report


def test_compare_writes_every_report_file(tmp_path: Path, logs: Path) -> None:
    out = tmp_path / "out"
    cmp = compare([str(logs / "*.jsonl")], ["odometry"], out, progress=False)
    assert cmp.logs == ["pushed", "straight"]
    assert cmp.policies == ["odometry"]
    for name in ("summary.csv", "metrics.csv", "recovery.csv", "metrics.json", "report.md",
                 "index.html", "plots/cdf.png", "plots/trajectories-pushed.png",
                 "plots/errors-straight.png", "estimates/pushed/odometry.jsonl"):
        assert (out / name).is_file(), name
    # one estimate per odometry record
    assert len(list(read_estimates(out / "estimates/pushed/odometry.jsonl"))) == 40

    doc = json.loads((out / "metrics.json").read_text())
    runs = {r["log"]: r for r in doc["runs"]}
    # straight: odometry 5 % long, error 0.0025 m per cycle: max 39 * 0.0025
    assert runs["straight"]["pos_max_m"] == pytest.approx(39 * 0.0025)
    assert runs["straight"]["recoveries"] == []
    # pushed: 0.6 m sideways at cycle 20, never recovered by odometry
    assert runs["pushed"]["recoveries"] == [{"t": 2.0, "kind": "crash", "seconds": None}]
    # each run's metrics are those recomputed from its files
    for r in doc["runs"]:
        m = metrics_from_files(r["estimates"], r["log_file"]).to_dict(include_timing=False)
        assert {k: r[k] for k in m} == m
    assert doc["thresholds"]["jump_m"] == 1.0

    with (out / "metrics.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [(r["log"], r["policy"]) for r in rows] == [("pushed", "odometry"),
                                                       ("straight", "odometry")]
    assert float(rows[1]["pos_max_m"]) == pytest.approx(39 * 0.0025)
    with (out / "recovery.csv").open() as f:
        rec = list(csv.DictReader(f))
    assert rec == [{"log": "pushed", "policy": "odometry", "t": "2.0", "kind": "crash",
                    "recovery_s": ""}]

    html = (out / "index.html").read_text()
    assert '<img src="plots/cdf.png"' in html
    assert '<img src="plots/errors-pushed.png"' in html
    assert html.count("<table>") == 5  # summary, per log, recovery, rules, provenance
    md = (out / "report.md").read_text()
    assert "| pushed | 2.00 | crash | never |" in md
    assert "![error CDFs per policy, all logs](plots/cdf.png)" in md


def test_summary_pools_the_logs(tmp_path: Path, logs: Path) -> None:
    cmp = compare([str(logs / "*.jsonl")], ["odometry"], tmp_path / "o", progress=False,
                  plots=False)
    s = cmp.summary["odometry"]
    pos = np.concatenate([r.pos_err for r in cmp.results])
    assert s.cycles == 80
    assert s.stats.matched == 80
    assert s.stats.pos_rmse_m == pytest.approx(float(np.sqrt(np.mean(pos**2))))
    assert s.stats.pos_max_m == pytest.approx(max(r.metrics.stats.pos_max_m or 0
                                                  for r in cmp.results))
    assert len(s.recoveries) == 1
    assert summarize(cmp.results)["odometry"].stats == s.stats
    assert not (tmp_path / "o" / "plots").exists()


def test_events_from_the_sidecar_when_the_log_has_none(tmp_path: Path) -> None:
    log = write_log(tmp_path / "quiet.jsonl", push_at=20, events=False)
    write_sidecar(log, map_path=F2000_MAP, events=[{"t": 2.0, "kind": "crash", "flagged": False}])
    cmp = compare([str(log)], ["odometry"], tmp_path / "o", progress=False, plots=False)
    assert [(r.t, r.kind) for r in cmp.results[0].metrics.recoveries] == [(2.0, "crash")]


def test_local_pool_equals_serial(tmp_path: Path, logs: Path) -> None:
    pattern = [str(logs / "*.jsonl")]
    a = compare(pattern, ["odometry", "hough"], tmp_path / "a", progress=False, plots=False)
    b = compare(pattern, ["odometry", "hough"], tmp_path / "b", n_jobs=2, progress=False,
                plots=False)
    assert [r.metrics.to_dict(False) for r in a.results] == \
        [r.metrics.to_dict(False) for r in b.results]
    for ra, rb in zip(a.results, b.results, strict=True):
        assert Path(ra.job.estimates).read_bytes() == Path(rb.job.estimates).read_bytes()


def _labels(runs: list[RunResult]) -> list[tuple[str, str]]:
    return [(r.job.log_label, r.job.policy_label) for r in runs]


@pytest.mark.parametrize("n_jobs", [1, 2])
def test_run_local_follows_up_each_log_once_with_all_its_runs(tmp_path: Path, logs: Path,
                                                              n_jobs: int) -> None:
    jobs = plan(expand_logs([str(logs / "*.jsonl")]), ["odometry", "hough"], tmp_path / "o")
    results, outputs = run_local(jobs, n_jobs, _labels, progress=False)
    assert _labels(results) == [(j.log_label, j.policy_label) for j in jobs]
    assert sorted(outputs) == sorted({j.log_label for j in jobs})
    for log, labels in outputs.items():
        assert labels == [(log, "odometry"), (log, "hough")]


def test_plots_drawn_in_worker_processes_are_the_serial_ones(tmp_path: Path,
                                                             logs: Path) -> None:
    """With ``n_jobs`` > 1 each log's plots are drawn in a worker: the same files, listed
    in the same order in report.md, and the CDF over every log's errors (the same bytes:
    the same inputs in the same environment)."""
    pattern = [str(logs / "*.jsonl")]
    a = tmp_path / "a"
    b = tmp_path / "b"
    compare(pattern, ["odometry"], a, progress=False)
    compare(pattern, ["odometry"], b, n_jobs=2, progress=False)

    def listed(out: Path) -> list[str]:
        return [ln for ln in (out / "report.md").read_text().splitlines()
                if ln.startswith("![")]

    assert listed(a) == listed(b)
    assert len(listed(a)) == 5  # the CDF, then two per log
    for png in sorted((a / "plots").iterdir()):
        assert (b / "plots" / png.name).read_bytes() == png.read_bytes(), png.name


# --------------------------------------------------------------------------- CLI


def test_cli_compare_prints_the_summary(tmp_path: Path, logs: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    code = cli(compare_cmd, ["compare", "--logs", str(logs / "straight.jsonl"), "--policy",
                             "odometry", "--out", str(tmp_path / "r"), "--map", str(F2000_MAP),
                             "--no-plots", "--no-progress"])
    assert code == 0
    out, err = capsys.readouterr()
    assert out.splitlines()[0].startswith("| policy | pos RMSE (m) | pos p95 (m) |")
    assert out.splitlines()[2].startswith("| odometry | 0.057 |")
    assert "fusion compare: 1 logs x 1 policies in" in err


# --------------------------------------------------------------------------- TUM


def test_tum_line_is_the_yaw_quaternion() -> None:
    line = tum_line(1.5, [1.0, -2.0, math.pi / 2])
    t, x, y, z, qx, qy, qz, qw = (float(v) for v in line.split())
    assert (t, x, y, z, qx, qy) == (1.5, 1.0, -2.0, 0.0, 0.0, 0.0)
    assert qz == pytest.approx(math.sqrt(0.5))
    assert qw == pytest.approx(math.sqrt(0.5))
    assert tum_line(0.0, [0.0, 0.0, 0.0]) == "0.0 0.0 0.0 0.0 0.0 0.0 0.0 1.0"


def test_export_tum_estimates_and_ground_truth(tmp_path: Path, logs: Path) -> None:
    cmp = compare([str(logs / "pushed.jsonl")], ["odometry"], tmp_path / "o",
                  progress=False, plots=False)
    est = cmp.results[0].job.estimates
    assert cli(export_cmd, ["export", "tum", "--estimates", est,
                            "--out", str(tmp_path / "est.tum")]) == 0
    lines = (tmp_path / "est.tum").read_text().splitlines()
    assert lines[0] == "# timestamp tx ty tz qx qy qz qw"
    assert len(lines) == 41
    rows = np.loadtxt(tmp_path / "est.tum")
    assert rows.shape == (40, 8)
    back = list(read_estimates(est))
    assert rows[:, 0].tolist() == [r.t for r in back]
    assert rows[:, 1].tolist() == [float(r.pose[0]) for r in back]
    n = export_ground_truth(logs / "pushed.jsonl", tmp_path / "gt.tum")
    gt = np.loadtxt(tmp_path / "gt.tum")
    assert n == 40
    assert gt[25, 2] == pytest.approx(0.6)
    assert export_estimates(est, tmp_path / "sub" / "e.tum") == 40


def test_export_tum_errors(tmp_path: Path) -> None:
    log = tmp_path / "nogt.jsonl"
    with LogWriter(log) as w:
        w.write(OdometryRecord(0.0, Pose(0, 0, 0)))
    with pytest.raises(InputError) as err:
        export_ground_truth(log, tmp_path / "x.tum")
    assert str(err.value) == (f"{log}:0:0: ground_truth: the log has no ground_truth records "
                              "to export")
    with pytest.raises(InputError, match=r"missing\.jsonl:0:0: \(file\): no such file$"):
        export_estimates(tmp_path / "missing.jsonl", tmp_path / "x.tum")
    with pytest.raises(UsageError, match=r"^export tum takes one of --estimates EST or --log"):
        cli(export_cmd, ["export", "tum", "--out", "x.tum"])  # --estimates or --log needed
