"""``fusion explain``: the cycle's account, the log's bounds, the run's policy, the
changes of a run, and why the engine is lost."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from paths import F2000_MAP, RULES

from fusion.cli import main
from fusion.commands.explain import Explanation, format_explanation
from fusion.engine import Contradiction, StepInfo
from fusion.types import Estimate, Mode, Pose

F2000 = str(F2000_MAP)


def _log(tmp_path: Path, n: int = 6, crash_at: float | None = None) -> str:
    recs = [{"t": 0.0, "type": "initial_pose", "pose": [0.0, 0.0, 0.0]},
            {"t": 0.0, "type": "context", "values": {"nearest_robot_m": 0.5}}]
    for i in range(n):
        t = round(0.1 * i, 6)
        if crash_at is not None and abs(t - crash_at) < 1e-9:
            recs.append({"t": t, "type": "context", "values": {"crash": True}})
        recs.append({"t": t, "type": "odometry", "pose": [0.0, 0.0, 0.0]})
    path = tmp_path / "log.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in recs))
    return str(path)


@pytest.mark.parametrize(("at", "says"), [(0.9, "after the log's last cycle (t = 0.500 s)"),
                                          (-1.0, "before the log's first cycle")])
def test_at_outside_the_log_is_an_error(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                        at: float, says: str) -> None:
    log = _log(tmp_path)
    assert main(["explain", "--log", log, "--map", F2000, "--at", str(at)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert err.startswith("fusion explain: error: --at ")
    assert says in err


def test_without_policy_or_trace_it_says_which_policy(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    log = _log(tmp_path)
    assert main(["explain", "--log", log, "--map", F2000, "--at", "0.5"]) == 0
    out, err = capsys.readouterr()
    assert "no --policy or --trace: explaining under the default rule file" in err
    assert out.splitlines()[0] == "cycle 5 at t = 0.500 s, policy robocup"


def test_the_policy_comes_from_the_trace(tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    log = _log(tmp_path)
    rules = tmp_path / "mine.yaml"
    shutil.copy(RULES / "trust-all.yaml", rules)
    trace = tmp_path / "trace.jsonl"
    assert main(["run", "--map", F2000, "--log", log, "--out", str(tmp_path / "e.jsonl"),
                 "--policy", str(rules), "--trace", str(trace), "--quiet"]) == 0
    capsys.readouterr()
    run_meta = json.loads(trace.read_text().splitlines()[0])["run"]
    assert run_meta["policy"] == str(rules)
    assert len(run_meta["files"]["rules"]["sha256"]) == 64
    assert main(["explain", "--log", log, "--map", F2000, "--at", "0.2",
                 "--trace", str(trace)]) == 0
    out, err = capsys.readouterr()
    assert out.splitlines()[0] == "cycle 2 at t = 0.200 s, policy mine"
    assert err == ""
    rules.write_text(rules.read_text() + "\n# edited\n")
    assert main(["explain", "--log", log, "--map", F2000, "--at", "0.2",
                 "--trace", str(trace)]) == 0
    assert f"the rules file {rules} changed since the run" in capsys.readouterr().err


def test_changes_lists_mode_changes_and_first_firings(tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    log = _log(tmp_path, n=6, crash_at=0.2)
    assert main(["explain", "--log", log, "--map", F2000, "--changes"]) == 0
    replayed = capsys.readouterr().out.splitlines()
    assert replayed[0] == "t = 0.000 s (cycle 0): mode passive at the start"
    assert replayed[1].startswith("t = 0.000 s (cycle 0): rule no-compass-near-robots "
                                  "because ")
    change = [x for x in replayed if "->" in x]
    assert change == ["t = 0.200 s (cycle 2): mode passive -> active (rules fired: "
                      "crash-recovery, no-compass-near-robots)"]
    assert sum("crash-recovery" in x and "first firing" in x for x in replayed) == 1
    assert sum("first firing" in x for x in replayed) == len(
        {x.split("rule ")[1].split(" ")[0] for x in replayed if "first firing" in x})
    trace = tmp_path / "trace.jsonl"
    assert main(["run", "--map", F2000, "--log", log, "--out", str(tmp_path / "e.jsonl"),
                 "--trace", str(trace), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["explain", "--log", log, "--map", F2000, "--changes",
                 "--trace", str(trace)]) == 0
    assert capsys.readouterr().out.splitlines() == replayed


def test_neither_at_nor_changes_is_bad_usage(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["explain", "--log", _log(tmp_path), "--map", F2000]) == 2
    assert "give --at T" in capsys.readouterr().err


def test_the_account_of_a_lost_engine_names_the_contradictions() -> None:
    far = Contradiction("hough", 1.9, "far", 3.162, 57.3, "correction 3.16 m over the gate")
    unmatched = Contradiction("hough", 2.0, "unmatched", None, None,
                              "4 lines found, 0 matched the map")
    info = StepInfo(contradictions=[unmatched], lost=True, lost_since=2.0,
                    lost_cause="9 cycles in a row ...", lost_evidence=(far, unmatched))
    est = Estimate(2.0, Pose(0.0, 0.0, 0.0), np.eye(3), Mode.ACTIVE)
    text = format_explanation(Explanation(est, info, "robocup", 20))
    lines = text.splitlines()
    assert "  contradicted by hough unmatched (4 lines found, 0 matched the map)" in lines
    assert "  lost since t = 2.000 s: 9 cycles in a row ..." in lines
    assert ("    before: t = 1.900 s, hough far 3.16 m / 57.3 deg from the estimate "
            "(correction 3.16 m over the gate)") in lines


def test_the_account_says_why_the_pose_is_unknown(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    log = _log(tmp_path, n=6, crash_at=0.2)
    assert main(["explain", "--log", log, "--map", F2000, "--at", "0.1",
                 "--policy", str(RULES / "robocup.yaml")]) == 0
    assert "pose unknown" not in capsys.readouterr().out
    assert main(["explain", "--log", log, "--map", F2000, "--at", "0.4",
                 "--policy", str(RULES / "robocup.yaml")]) == 0
    out = capsys.readouterr().out
    assert ("  pose unknown since t = 0.200 s: the rules asked for active (crash-recovery, "
            "no-compass-near-robots)") in out
    bare = tmp_path / "bare.jsonl"
    bare.write_text("".join(json.dumps({"t": 0.1 * i, "type": "odometry",
                                        "pose": [0.0, 0.0, 0.0]}) + "\n" for i in range(3)))
    assert main(["explain", "--log", str(bare), "--map", F2000, "--at", "0.1",
                 "--policy", str(RULES / "robocup.yaml")]) == 0
    assert "  pose unknown: no initial pose: the pose is being found globally" in \
        capsys.readouterr().out
