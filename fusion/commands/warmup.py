"""``fusion warmup``: compile the Hough kernels once per machine, before any real run.

Numba compiles each kernel the first time it is called with a new type signature and
caches the machine code beside the source. Left to the first real run, that compilation
(about a minute of CPU on this project's machine) lands in whatever the user started
first, and in every worker process of a parallel comparison at once, since each compiles
until one has written the cache. ``make install`` runs this command instead: it builds the
policy of each shipped set-up (:data:`WARMUP_SETUPS`) and runs its
:meth:`~fusion.engine.Engine.warmup`, whose synthetic cycles (tracking and global
matching, each kind of scan a robot gives) call every kernel with the
signatures a replay uses (tests/test_engine_loop.py replays a log of each set-up after
the warm-up and finds no signature left), so later processes only load the cache.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from fusion.maps import load_map
from fusion.policies import make_policy
from fusion.robot import load_robot

__all__ = ["WARMUP_SETUPS", "register", "run", "warm_up"]

REPO = Path(__file__).resolve().parent.parent.parent

WARMUP_SETUPS: tuple[tuple[str, str, str | None], ...] = (
    # map, rule file, robot file (None: the shipped default)
    ("configs/maps/robocup-f2000-1999.yaml", "configs/rules/robocup.yaml", None),
    ("configs/maps/office.yaml", "configs/rules/office.yaml", "configs/robots/laser-office.yaml"),
    ("configs/maps/office.yaml", "configs/rules/carmen.yaml", "configs/robots/carmen-laser.yaml"),
)
"""What :func:`warm_up` warms: the camera robot on the RoboCup field, and the laser path
on the office map, plain and with the point refinement of the CARMEN robot."""


def warm_up(setups: Sequence[tuple[str, str, str | None]] = WARMUP_SETUPS,
            root: Path = REPO) -> int:
    """Build each set-up's policy (paths relative to ``root``) and warm it up; returns how
    many were warmed.

    Only the side effect matters: every compiled kernel is in numba's cache afterwards.
    """
    warmed = 0
    for map_path, rules, robot in setups:
        robot_cfg = load_robot(root / robot) if robot is not None else None
        policy = make_policy(str(root / rules), load_map(root / map_path), robot_cfg)
        warmup = getattr(policy, "warmup", None)
        if callable(warmup):
            warmup()
            warmed += 1
    return warmed


def register(sub: Any) -> None:
    """Add the ``warmup`` parser to the ``fusion`` sub-parsers."""
    p = sub.add_parser(
        "warmup",
        help="compile the Hough kernels into numba's cache (make install runs it)",
        description="Warm up the engine of each shipped set-up so that every compiled "
        "kernel is in numba's cache; later runs load it instead of compiling.",
    )
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Entry of ``fusion warmup``; returns the exit code."""
    start = time.perf_counter()
    warmed = warm_up()
    print(f"fusion warmup: {warmed} set-ups warmed up, kernels compiled or loaded in "
          f"{time.perf_counter() - start:.1f} s", file=sys.stderr)
    return 0
