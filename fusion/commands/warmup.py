"""``fusion warmup``: compile the Hough kernels once per machine, before any real run.

Numba compiles each kernel the first time it is called with a new type signature and
caches the machine code beside the source. Left to the first real run, that compilation
(about a minute of CPU on this project's machine) lands in whatever the user started
first, and in every worker process of a parallel comparison at once, since each compiles
until one has written the cache. ``make install`` runs this command instead: it builds the
policy of each shipped set-up (:data:`WARMUP_SETUPS`) and runs its
:meth:`~fusion.engine.Engine.warmup`, whose synthetic cycles (tracking and global
matching, each kind of scan a robot gives) call every kernel with the
signatures a replay uses (tests/engine/test_engine_loop.py replays a log of each set-up after
the warm-up and finds no signature left), so later processes only load the cache.
"""

from __future__ import annotations

import argparse
import contextlib
import multiprocessing
import os
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from fusion.commands.common import add_command
from fusion.maps import load_map
from fusion.policies import build_engine, make_policy
from fusion.robot import load_robot
from fusion.types import FloatArray, RangePointsRecord
from fusion.warmup import warmup_cycles
from localizers.hough import HoughLocalizer

__all__ = ["WARMUP_SETUPS", "compile_lines", "compile_passes", "compile_scoring", "register",
           "run", "warm_up"]

REPO = Path(__file__).resolve().parent.parent.parent

WARMUP_SETUPS: tuple[tuple[str, str, str | None], ...] = (
    # map, rule file, robot file (None: the shipped default)
    ("configs/maps/robocup-f2000-1999.yaml", "configs/rules/robocup.yaml", None),
    ("configs/maps/office.yaml", "configs/rules/office.yaml", "configs/robots/laser-office.yaml"),
    ("configs/maps/office.yaml", "configs/rules/carmen.yaml", "configs/robots/carmen-laser.yaml"),
)
"""What :func:`warm_up` warms: the camera robot on the RoboCup field, and the laser path
on the office map, plain and with the point refinement of the CARMEN robot."""


def _hough_scan(setup: tuple[str, str, str | None], root: Path
                ) -> tuple[list[HoughLocalizer], FloatArray, FloatArray]:
    """The Hough localizers of ``setup``'s engine, a synthetic scan of its map and the
    pose it was seen from."""
    map_path, rules, robot = setup
    field_map = load_map(root / map_path)
    robot_cfg = load_robot(root / robot) if robot is not None else None
    engine = build_engine(str(root / rules), field_map, robot_cfg)
    scene = warmup_cycles(field_map, 2)
    scan = next(r.points for r in scene.cycles[1].records if isinstance(r, RangePointsRecord))
    locs = [loc for loc in engine.localizers.values() if isinstance(loc, HoughLocalizer)]
    return locs, scan, scene.pose.to_array()


def compile_passes(setup: tuple[str, str, str | None], root: Path = REPO) -> int:
    """Load or compile the kernels of the Hough localizers' matching passes on
    ``setup``'s map (:meth:`~localizers.hough.localizer.HoughLocalizer.compile_passes`);
    returns how many localizers did.

    :func:`warm_up` runs this in a second process while the first compiles the line
    kernel and the point refinement (:func:`compile_lines`): they are the two halves of
    the compilation (the passes' the longer), and the fused tracking kernel, which calls the
    passes and the line kernel, then finds them in the cache.
    """
    locs, scan, pose = _hough_scan(setup, root)
    for loc in locs:
        loc.compile_passes(scan, pose, np.diag([1e-4, 1e-4, 3e-4]))
    return len(locs)


def compile_lines(setup: tuple[str, str, str | None], root: Path = REPO) -> int:
    """Load or compile the line kernel (:meth:`HoughLocalizer.lines` on a scan of
    ``setup``'s map), then the point refinement (:meth:`HoughLocalizer.
    compile_refinement`); returns how many localizers did."""
    locs, scan, pose = _hough_scan(setup, root)
    for loc in locs:
        loc.lines(scan)
        loc.compile_refinement(scan, pose)
    return len(locs)


def compile_scoring(setup: tuple[str, str, str | None], root: Path = REPO) -> int:
    """Load or compile global matching's scoring kernels for maps of many segments
    (:meth:`~localizers.hough.localizer.HoughLocalizer.compile_scoring` on ``setup``'s
    map: the shipped maps are too small to call them); returns how many localizers did."""
    locs, scan, pose = _hough_scan(setup, root)
    for loc in locs:
        loc.compile_scoring(scan, pose)
    return len(locs)


def warm_up(setups: Sequence[tuple[str, str, str | None]] = WARMUP_SETUPS,
            root: Path = REPO, parallel: bool = True) -> int:
    """Build each set-up's policy (paths relative to ``root``) and warm it up; returns how
    many were warmed.

    Only the side effect matters: every compiled kernel is in numba's cache afterwards.
    With ``parallel`` and more than one CPU, :func:`compile_passes` of the last set-up
    runs in a second process meanwhile (numba compiles in one thread per process), then
    :func:`compile_scoring` while this process compiles the fused tracking kernel.
    """
    with contextlib.ExitStack() as stack:
        second = scoring = None
        if parallel and setups and (os.cpu_count() or 1) > 1:
            pool = stack.enter_context(ProcessPoolExecutor(
                1, mp_context=multiprocessing.get_context("spawn")))
            second = pool.submit(compile_passes, setups[-1], root)
            # after the passes, beside this process's fused tracking kernel
            scoring = pool.submit(compile_scoring, setups[-1], root)
        if second is not None:
            # the other half meanwhile; the set-ups' fused tracking kernel must find both
            # halves in the cache, or this process would compile the passes again
            compile_lines(setups[-1], root)
            second.result()  # its errors are this command's
        warmed = 0
        for map_path, rules, robot in setups:
            robot_cfg = load_robot(root / robot) if robot is not None else None
            policy = make_policy(str(root / rules), load_map(root / map_path), robot_cfg)
            warmup = getattr(policy, "warmup", None)
            if callable(warmup):
                warmup()
                warmed += 1
        if scoring is not None:
            scoring.result()
        elif setups:
            compile_scoring(setups[-1], root)
    return warmed


def register(sub: Any) -> None:
    """Add the ``warmup`` parser to the ``fusion`` sub-parsers."""
    add_command(sub, "warmup", run,
                "compile the Hough kernels into numba's cache (make install runs it)")


def run(args: argparse.Namespace) -> int:
    """Warm up the engine of each shipped set-up so that every compiled kernel is in
    numba's cache; later runs load it instead of compiling.
    """
    start = time.perf_counter()
    warmed = warm_up()
    print(f"fusion warmup: {warmed} set-ups warmed up, kernels compiled or loaded in "
          f"{time.perf_counter() - start:.1f} s", file=sys.stderr)
    return 0
