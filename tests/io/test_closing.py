"""The commands that read a log close it when they stop early (a failing front end, an
explanation's last cycle, a failed export), not when the reader is collected."""

from __future__ import annotations

import contextlib
import gc
import json
import warnings
from collections.abc import Callable
from pathlib import Path

import pytest
from paths import F2000_MAP

from fusion.commands.explain import explain
from fusion.errors import InputError
from fusion.maps import load_map
from fusion.mcap_export import export_mcap
from fusion.policies import make_policy
from fusion.replay import replay
from fusion.types import Cycle


def _log(tmp_path: Path) -> Path:
    lines = [json.dumps({"t": 0.0, "type": "initial_pose", "pose": [0.0, 0.0, 0.0]})]
    for i in range(20):
        lines.append(json.dumps({"t": 0.1 * i, "type": "odometry", "pose": [0.01 * i, 0, 0]}))
    path = tmp_path / "log.jsonl"
    path.write_text("\n".join(lines) + "\n")
    return path


def _unclosed(run: Callable[[], object]) -> list[str]:
    """The ResourceWarnings of files left open by ``run`` (raising or not), once the
    garbage it left is collected."""
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always", ResourceWarning)
        with contextlib.suppress(InputError):
            run()
        gc.collect()
    return [str(w.message) for w in seen if issubclass(w.category, ResourceWarning)]


def test_an_explanation_closes_the_log_it_stops_reading(tmp_path: Path) -> None:
    log = _log(tmp_path)
    assert _unclosed(lambda: explain(log, F2000_MAP, 0.5)) == []


def test_a_replay_stopped_early_closes_the_log(tmp_path: Path) -> None:
    log = _log(tmp_path)
    policy = make_policy("odometry", load_map(F2000_MAP), None)

    def frontend(cycle: Cycle, _: Path) -> Cycle:
        if cycle.index == 5:  # a front end (or a policy) that fails mid-log
            raise InputError.single(str(log), 7, 0, "image", "unreadable")
        return cycle

    def run() -> object:
        return replay(log, tmp_path / "est.jsonl", policy, frontend=frontend)

    with pytest.raises(InputError, match="unreadable"):
        run()
    assert _unclosed(run) == []


def test_a_failed_export_closes_the_log(tmp_path: Path) -> None:
    log = _log(tmp_path)
    short = tmp_path / "short.jsonl"  # fewer estimates than the log has cycles
    short.write_text(json.dumps({"t": 0.0, "pose": [0, 0, 0], "mode": "passive"}) + "\n")
    out = tmp_path / "out.mcap"
    assert _unclosed(lambda: export_mcap(F2000_MAP, log, out, estimates=short)) == []
    assert not out.exists()
