"""``fusion warmup`` (run by ``make install``) names only files that exist and load, and
replays every cycle it simulates."""

from __future__ import annotations

from pathlib import Path

import pytest

from fusion.commands.warmup import REPO, WARMUP_RUNS, warm_up
from fusion.maps import load_map
from fusion.policies import make_policy
from fusion.robot import load_robot
from fusion.sim.scenario import load_scenario


@pytest.mark.parametrize("run", WARMUP_RUNS, ids=lambda r: f"{Path(r[0]).stem}-{Path(r[1]).stem}")
def test_every_warmup_run_loads(run: tuple[str, str, str | None, float]) -> None:
    scenario, rules, robot, seconds = run
    loaded = load_scenario(REPO / scenario)
    assert loaded.map_path is not None
    assert 0.0 < seconds <= loaded.scenario.duration_s
    make_policy(str(REPO / rules), load_map(loaded.map_path),
                load_robot(REPO / robot) if robot is not None else None)


def test_warm_up_replays_what_it_simulates() -> None:
    runs = (("configs/scenarios/office-laser.yaml", "configs/rules/office.yaml",
             "configs/robots/laser-office.yaml", 0.5),)
    rate = load_scenario(REPO / runs[0][0]).scenario.rate_hz
    assert warm_up(runs) == pytest.approx(0.5 * rate, abs=1)
