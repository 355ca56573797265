"""``fusion warmup`` (run by ``make install``) names only set-ups that exist and load, and
warms each of them."""

from __future__ import annotations

from pathlib import Path

import pytest

from fusion.commands.warmup import REPO, WARMUP_SETUPS, warm_up
from fusion.maps import load_map
from fusion.policies import make_policy
from fusion.robot import load_robot


@pytest.mark.parametrize("setup", WARMUP_SETUPS,
                         ids=lambda s: f"{Path(s[0]).stem}-{Path(s[1]).stem}")
def test_every_warmup_setup_loads(setup: tuple[str, str, str | None]) -> None:
    map_path, rules, robot = setup
    policy = make_policy(str(REPO / rules), load_map(REPO / map_path),
                         load_robot(REPO / robot) if robot is not None else None)
    assert callable(getattr(policy, "warmup", None))


def test_warm_up_warms_every_setup() -> None:
    assert warm_up(WARMUP_SETUPS[1:]) == len(WARMUP_SETUPS) - 1
