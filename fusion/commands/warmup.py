"""``fusion warmup``: compile the Hough kernels once per machine, before any real run.

Numba compiles each kernel the first time it is called with a new type signature and
caches the machine code beside the source. Left to the first real run, that compilation
(about a minute of CPU on this project's machine) lands in whatever the user started
first, and in every worker process of a parallel comparison at once, since each compiles
until one has written the cache. ``make install`` runs this command instead: it replays a
few seconds of each shipped scenario under the shipped rule file and robot (tracking,
global matching after a flagged crash, the camera and the 360-degree laser), which calls
every kernel with the signatures a replay uses, so later processes only load the cache.
"""

from __future__ import annotations

import argparse
import io
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from fusion.logio import LogWriter
from fusion.policies import make_policy
from fusion.replay import replay
from fusion.robot import load_robot
from fusion.sim.scenario import LoadedScenario, load_scenario
from fusion.sim.simulate import load_world

__all__ = ["WARMUP_RUNS", "register", "run", "warm_up"]

REPO = Path(__file__).resolve().parent.parent.parent

WARMUP_RUNS: tuple[tuple[str, str, str | None, float], ...] = (
    # scenario, rule file, robot file (None: the shipped default), seconds simulated
    ("configs/scenarios/robocup-crashes.yaml", "configs/rules/robocup.yaml", None, 12.0),
    ("configs/scenarios/robocup-unknown-start.yaml", "configs/rules/robocup.yaml", None, 2.0),
    ("configs/scenarios/office-laser.yaml", "configs/rules/office.yaml",
     "configs/robots/laser-office.yaml", 2.0),
    ("configs/scenarios/office-laser.yaml", "configs/rules/carmen.yaml",
     "configs/robots/carmen-laser.yaml", 2.0),
)
"""What :func:`warm_up` replays: the flagged crash at 10 s of the crashes scenario makes
the engine match globally; the unknown start does so from the first cycle; the office
runs the laser path, plain and with the point refinement of the CARMEN robot."""


def _shortened(path: Path, duration_s: float) -> LoadedScenario:
    loaded = load_scenario(path)
    sc = loaded.scenario
    sc = sc.model_copy(update={"duration_s": min(duration_s, sc.duration_s),
                               "events": [e for e in sc.events if e.t <= duration_s]})
    return LoadedScenario(sc, loaded.path, loaded.map_path)


def warm_up(runs: Sequence[tuple[str, str, str | None, float]] = WARMUP_RUNS,
            root: Path = REPO) -> int:
    """Replay each of ``runs`` (paths relative to ``root``) once; returns the cycles run.

    Only the side effect matters: every compiled kernel is in numba's cache afterwards.
    """
    cycles = 0
    with tempfile.TemporaryDirectory(prefix="fusion-warmup-") as tmp:
        for i, (scenario, rules, robot, seconds) in enumerate(runs):
            loaded = _shortened(root / scenario, seconds)
            log = Path(tmp) / f"warmup-{i}.jsonl"
            world = load_world(loaded)
            with LogWriter(log) as writer:
                while not world.done:
                    for rec in world.step():
                        writer.write(rec)
            field_map = world.map
            robot_cfg = load_robot(root / robot) if robot is not None else None
            policy = make_policy(str(root / rules), field_map, robot_cfg)
            summary = replay(log, io.StringIO(), policy)
            cycles += summary.cycles
    return cycles


def register(sub: Any) -> None:
    """Add the ``warmup`` parser to the ``fusion`` sub-parsers."""
    p = sub.add_parser(
        "warmup",
        help="compile the Hough kernels into numba's cache (make install runs it)",
        description="Replay a few seconds of each shipped scenario so that every compiled "
        "kernel is in numba's cache; later runs load it instead of compiling.",
    )
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Entry of ``fusion warmup``; returns the exit code."""
    start = time.perf_counter()
    cycles = warm_up()
    print(f"fusion warmup: {cycles} cycles replayed, kernels compiled or loaded in "
          f"{time.perf_counter() - start:.1f} s", file=sys.stderr)
    return 0
