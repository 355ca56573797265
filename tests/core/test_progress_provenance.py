"""Progress bars that tick per cycle, provenance in every report and summary, and the
compare report's rule and mode statistics."""

from __future__ import annotations

import gzip
import hashlib
import json
from collections import Counter
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest
from paths import F2000_MAP, ROBOTS, RULES, SCENARIOS

import fusion.commands.run as run_cmd
import fusion.compare.runner as runner
from fusion import progress
from fusion.cli import main
from fusion.compare.metrics import Trajectory
from fusion.compare.rulestats import pool_rule_stats, rule_stats
from fusion.compare.run import compare
from fusion.logio import LogWriter
from fusion.provenance import file_sha256, provenance
from fusion.types import ContextRecord, GroundTruthRecord, InitialPoseRecord, OdometryRecord, Pose

ROBOCUP_RULES = RULES / "robocup.yaml"


def write_log(path: Path, n: int = 30) -> Path:
    """A robot standing still; another robot near it for the first second (a rule fires),
    ground truth each cycle."""
    with LogWriter(path) as w:
        w.write(InitialPoseRecord(0.0, Pose(-2.0, 0.0, 0.0)))
        w.write(ContextRecord(0.0, {"nearest_robot_m": 0.5}))
        for i in range(n):
            t = round(i * 0.1, 6)
            if i == 10:
                w.write(ContextRecord(t, {"nearest_robot_m": 3.0}))
            w.write(OdometryRecord(t, Pose(0.0, 0.0, 0.0)))
            w.write(GroundTruthRecord(t, Pose(-2.0, 0.0, 0.0)))
    return path


class Recorder:
    """Stands in for the tqdm bar: records every update."""

    def __init__(self, total: int | None, desc: str, enabled: bool) -> None:
        self.total, self.enabled = total, enabled
        self.updates: list[int] = []
        BARS.append(self)

    def update(self, n: int) -> None:
        self.updates.append(n)

    def close(self) -> None:
        pass


BARS: list[Recorder] = []


@pytest.fixture
def bars(monkeypatch: pytest.MonkeyPatch) -> list[Recorder]:
    BARS.clear()
    for mod in (run_cmd, runner):
        monkeypatch.setattr(mod, "cycle_bar", Recorder)
        monkeypatch.setattr(mod, "wants_bar", lambda quiet, stream=None: not quiet)
    return BARS


# --------------------------------------------------------------------------- progress


def test_count_cycles_counts_odometry_records(tmp_path: Path,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    log = write_log(tmp_path / "a.jsonl", n=17)
    assert progress.count_cycles(log) == 17
    monkeypatch.setattr(progress, "_BLOCK", 7)  # records split across reads
    assert progress.count_cycles(log) == 17
    gz = tmp_path / "a.jsonl.gz"
    gz.write_bytes(gzip.compress(log.read_bytes()))
    assert progress.count_cycles(gz) == 17
    assert progress.count_cycles("-") is None
    assert progress.count_cycles(tmp_path / "missing.jsonl") is None


def test_no_bar_when_stderr_is_not_a_terminal(capsys: pytest.CaptureFixture[str]) -> None:
    assert not progress.wants_bar(False)  # pytest's captured stderr is no terminal
    assert not progress.wants_bar(True)


def test_fusion_run_ticks_once_per_cycle(tmp_path: Path, bars: list[Recorder]) -> None:
    log = write_log(tmp_path / "a.jsonl", n=12)
    assert main(["run", "--map", str(F2000_MAP), "--log", str(log), "--out",
                 str(tmp_path / "e.jsonl"), "--policy", "odometry"]) == 0
    (bar,) = bars
    assert bar.enabled
    assert bar.total == 12
    assert bar.updates == [1] * 12
    bars.clear()
    assert main(["run", "--map", str(F2000_MAP), "--log", str(log), "--out",
                 str(tmp_path / "e.jsonl"), "--policy", "odometry", "--quiet"]) == 0
    assert not bars[0].enabled


@pytest.mark.parametrize("jobs", [1, 2])
def test_fusion_compare_ticks_per_cycle(tmp_path: Path, bars: list[Recorder],
                                        jobs: int) -> None:
    d = tmp_path / "logs"
    d.mkdir()
    write_log(d / "one.jsonl", n=12)
    write_log(d / "two.jsonl", n=9)
    compare([str(d / "*.jsonl")], ["odometry"], tmp_path / "out", map_path=F2000_MAP,
            n_jobs=jobs, plots=False)
    (bar,) = bars
    assert bar.total == 21
    assert sum(bar.updates) == 21
    if jobs == 1:
        assert bar.updates == [1] * 21


# --------------------------------------------------------------------------- provenance


def test_provenance_hashes_the_files(tmp_path: Path) -> None:
    f = tmp_path / "x.yaml"
    f.write_bytes(b"name: x\n")
    p = provenance(rules=f, log="-", seeds={"simulator": 3})
    assert p.files["rules"].sha256 == hashlib.sha256(b"name: x\n").hexdigest()
    assert "log" not in p.files
    assert p.version == metadata.version("hough-fusion")
    assert p.as_strings()["rules_sha256"] == p.files["rules"].sha256
    assert p.as_strings()["seed.simulator"] == "3"
    assert file_sha256(tmp_path / "missing") == "unreadable"


def test_run_summary_records_version_and_file_hashes(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = write_log(tmp_path / "a.jsonl", n=3)
    assert main(["run", "--map", str(F2000_MAP), "--log", str(log), "--out",
                 str(tmp_path / "e.jsonl"), "--quiet"]) == 0
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert line.startswith("fusion run: policy robocup: 3 cycles")
    assert f"version {metadata.version('hough-fusion')}" in line
    assert f"rules robocup.yaml sha256 {file_sha256(ROBOCUP_RULES)[:12]}" in line
    robot = ROBOTS / "paper-f2000.yaml"
    assert f"robot paper-f2000.yaml sha256 {file_sha256(robot)[:12]}" in line


def test_compare_report_records_provenance_and_rule_statistics(tmp_path: Path) -> None:
    d = tmp_path / "logs"
    d.mkdir()
    log = write_log(d / "near.jsonl", n=30)
    (d / "near.meta.json").write_text(json.dumps({"map": str(F2000_MAP), "seed": 7}))
    out = tmp_path / "out"
    cmp = compare([str(log)], ["odometry", str(ROBOCUP_RULES)], out, plots=False, progress=False)
    doc = json.loads((out / "metrics.json").read_text())
    by = {r["policy"]: r for r in doc["runs"]}
    prov = by["robocup"]["provenance"]
    assert prov["version"] == metadata.version("hough-fusion")
    assert prov["files"]["log"]["sha256"] == hashlib.sha256(log.read_bytes()).hexdigest()
    assert prov["files"]["rules"]["sha256"] == file_sha256(ROBOCUP_RULES)
    assert prov["files"]["map"]["sha256"] == file_sha256(F2000_MAP)
    assert prov["seeds"] == {"simulator": 7}
    assert "rules" not in by["odometry"]["provenance"]["files"]  # a built-in policy

    # the rule counts are those of the estimates file, counted here independently
    rows = [json.loads(x) for x in
            (out / "estimates" / "near" / "robocup.jsonl").read_text().splitlines()]
    fired = Counter(r for row in rows for r in row["rules"])
    assert fired["no-compass-near-robots"] > 0
    assert by["robocup"]["rules"]["fired"] == dict(fired)
    assert by["odometry"]["rules"]["mode_cycles"] == {"hold": 30}
    assert by["odometry"]["rules"]["mode_s"]["hold"] == pytest.approx(3.0)
    assert cmp.rules_by_policy()["robocup"].fired == dict(fired)

    md = (out / "report.md").read_text()
    n = fired["no-compass-near-robots"]
    assert f"| robocup | rule no-compass-near-robots | {n} | {100 * n / 30:.1f} % |" in md
    assert "| odometry | mode hold | 30 | 100.0 % | 3.0 | 100.0 % |" in md
    assert f"near.jsonl {file_sha256(log)[:12]}" in md
    csv_rows = (out / "rules.csv").read_text().splitlines()
    assert f"near,robocup,rule,no-compass-near-robots,{n}," in csv_rows


def _traj(t: list[float], modes: list[str], rules: list[tuple[str, ...]]) -> Trajectory:
    return Trajectory(np.array(t), np.zeros((len(t), 3)), tuple(modes),
                      tuple(() for _ in t), tuple(rules))


def test_rule_stats_of_a_trajectory() -> None:
    st = rule_stats(_traj([0.0, 0.1, 0.3, 0.4], ["passive", "active", "active", "passive"],
                          [("a",), ("a", "b"), (), ("b",)]))
    assert st.cycles == 4
    assert st.fired == {"a": 2, "b": 2}
    assert st.mode_cycles == {"passive": 2, "active": 2}
    # the last cycle lasts the median interval, 0.1 s
    assert st.mode_s["passive"] == pytest.approx(0.2)
    assert st.mode_s["active"] == pytest.approx(0.3)
    pooled = pool_rule_stats([st, rule_stats(_traj([5.0], ["hold"], [("a",)]))])
    assert pooled.fired == {"a": 3, "b": 2}
    assert list(pooled.fired) == ["a", "b"]  # most frequent first
    assert pooled.mode_s == pytest.approx({"passive": 0.2, "active": 0.3, "hold": 0.0})




def test_simulate_summary_records_provenance_and_stays_a_sidecar(tmp_path: Path) -> None:
    from fusion.compare.sidecar import read_sidecar
    from fusion.sim.simulate import simulate_to_file

    text = (SCENARIOS / "robocup-nominal.yaml").read_text()
    scenario = tmp_path / "short.yaml"
    scenario.write_text(text.replace("duration_s: 60.0", "duration_s: 0.3"))
    log = tmp_path / "short.jsonl"
    summary = tmp_path / "short.meta.json"
    simulate_to_file(scenario, log, seed=5, summary_path=summary)
    prov = json.loads(summary.read_text())["provenance"]
    assert prov["version"] == metadata.version("hough-fusion")
    assert prov["seeds"] == {"simulator": 5}
    assert prov["files"]["scenario"]["sha256"] == file_sha256(scenario)
    assert prov["files"]["map"]["sha256"] == file_sha256(F2000_MAP)
    assert "rules" not in prov["files"]  # open loop: no policy
    assert read_sidecar(log).seed == 5  # fusion compare still reads it
