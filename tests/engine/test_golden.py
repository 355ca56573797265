"""Golden replays: small fixed logs replayed under each policy give the estimates recorded
in tests/golden (regenerate them with tests/golden/make_golden.py after checking that a
change of behaviour is intended)."""

from __future__ import annotations

import gzip
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from paths import GOLDEN, MAPS, ROBOTS

from fusion.compare.metrics import metrics_from_files
from fusion.maps import load_map
from fusion.policies import make_policy
from fusion.replay import replay
from fusion.robot import load_robot

sys.path.insert(0, str(GOLDEN))
import make_golden

CASES = [(name, map_name, pol) for name, _, _, _, map_name in make_golden.CASES
         for pol in make_golden.POLICIES[name]]


def rows(text: str) -> list[dict[str, Any]]:
    return [json.loads(line) for line in text.splitlines()]


@pytest.mark.parametrize(("name", "map_name", "policy"), CASES)
def test_golden_replay(name: str, map_name: str, policy: str, tmp_path: Path) -> None:
    robot = make_golden.ROBOTS.get(name)
    pol = make_policy(make_golden.policy_spec(policy), load_map(MAPS /
                                                                map_name),
                      load_robot(ROBOTS / robot) if robot else None)
    out = tmp_path / "est.jsonl"
    summary = replay(GOLDEN / f"{name}.jsonl.gz", out, pol)
    got = rows(out.read_text())
    with gzip.open(GOLDEN / f"{name}.{policy}.estimates.jsonl.gz", "rt") as f:
        want = rows(f.read())
    assert summary.cycles == len(want) == len(got)
    for g, w in zip(got, want, strict=True):
        assert (g["t"], g["mode"], g["applied"], g["rules"]) == \
            (w["t"], w["mode"], w["applied"], w["rules"])
        assert np.allclose(g["pose"], w["pose"], rtol=0, atol=1e-9)
        assert np.allclose(g["cov"], w["cov"], rtol=1e-9, atol=1e-15)
        assert {k: v for k, v in g.items() if k not in {"pose", "cov"}} == \
            {k: v for k, v in w.items() if k not in {"pose", "cov"}}


def test_the_golden_estimates_are_good_ones(tmp_path: Path) -> None:
    """The recorded behaviour is worth keeping: accurate tracking, a crash recovered."""
    def metrics(name: str, policy: str) -> Any:
        est = tmp_path / f"{name}.{policy}.jsonl"
        with gzip.open(GOLDEN / f"{name}.{policy}.estimates.jsonl.gz", "rb") as f:
            est.write_bytes(f.read())
        return metrics_from_files(est, GOLDEN / f"{name}.jsonl.gz")

    nominal = metrics("nominal", "robocup")
    assert nominal.stats.pos_rmse_m < 0.05
    assert metrics("nominal", "odometry").stats.pos_rmse_m > nominal.stats.pos_rmse_m
    assert metrics("office-laser", "office").stats.pos_rmse_m < 0.01
    crash = metrics("crash", "robocup")
    (rec,) = crash.recoveries
    assert rec.kind == "crash"
    assert rec.seconds is not None
    assert rec.seconds < 1.0
    with gzip.open(GOLDEN / "crash.robocup.estimates.jsonl.gz", "rt") as f:
        modes = {r["mode"] for r in rows(f.read())}
    assert "active" in modes
