"""``fusion demo``: the main job on the shipped defaults (what ``make demo`` runs).

It simulates the seeded RoboCup match scenarios of :data:`DEMO_SCENARIOS` (nominal,
crowded, compass interference, crashes) into ``OUT/logs/`` with a sidecar each (the map
and the events, see :mod:`fusion.compare.sidecar`), compares the policies of
:data:`DEMO_POLICIES` on them (:func:`fusion.compare.run.compare`), writes the report
to ``OUT/`` and prints the summary table.

This command joins the simulator and the comparison, which do not import each other, so
its library function :func:`run_demo` lives here.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from fusion.commands.common import add_command
from fusion.compare.report import summary_markdown
from fusion.compare.run import compare
from fusion.compare.runner import Comparison
from fusion.compare.sidecar import write_sidecar
from fusion.errors import UsageError
from fusion.logio import LogWriter
from fusion.sim.scenario import LoadedScenario, load_scenario
from fusion.sim.simulate import simulate

__all__ = ["DEMO_POLICIES", "DEMO_SCENARIOS", "REPO", "register", "run", "run_demo",
           "simulate_with_sidecar"]

REPO = Path(__file__).resolve().parent.parent.parent
"""The project folder (configs/ is there)."""

DEMO_SCENARIOS: tuple[str, ...] = (
    "configs/scenarios/robocup-nominal.yaml",
    "configs/scenarios/robocup-crowded.yaml",
    "configs/scenarios/robocup-compass-interference.yaml",
    "configs/scenarios/robocup-crashes.yaml",
)
"""The scenarios simulated (relative to :data:`REPO`), each with its own seed."""

DEMO_POLICIES: tuple[str, ...] = ("configs/rules/robocup.yaml", "ekf", "hough", "odometry")
"""The policies compared: the default rule file (relative to :data:`REPO`) and built-ins."""


def simulate_with_sidecar(scenario: str | Path, log: str | Path,
                          duration_s: float | None = None) -> Path:
    """Simulate ``scenario`` (with its own seed) into ``log`` and write ``LOG.meta.json``
    naming the scenario's map (the events are in the log). ``duration_s`` shortens the
    scenario (events after it are left out). Returns the log's path."""
    loaded = load_scenario(scenario)
    sc = loaded.scenario
    if duration_s is not None and duration_s < sc.duration_s:
        sc = sc.model_copy(update={"duration_s": duration_s,
                                   "events": [e for e in sc.events if e.t <= duration_s]})
        loaded = LoadedScenario(sc, loaded.path, loaded.map_path)
    Path(log).parent.mkdir(parents=True, exist_ok=True)
    with LogWriter(log) as writer:
        for rec in simulate(loaded):
            writer.write(rec)
    write_sidecar(log, map_path=loaded.map_path)
    return Path(log)


def _repo_path(p: str) -> str:
    q = Path(p)
    if q.is_absolute() or q.exists():
        return str(q)
    r = REPO / q
    return str(r) if r.exists() else p


def run_demo(
    out: str | Path,
    scenarios: Sequence[str] = DEMO_SCENARIOS,
    policies: Sequence[str] = DEMO_POLICIES,
    n_jobs: int = 2,
    progress: bool = True,
    duration_s: float | None = None,
) -> tuple[Comparison, float]:
    """Simulate the scenarios, compare the policies, write the report in ``out``.

    ``duration_s`` shortens every scenario to at most that long (None: as written).
    Returns the comparison and the simulation's wall time (s).
    """
    out_dir = Path(out)
    log_dir = out_dir / "logs"
    log_dir.mkdir(parents=True, exist_ok=True)
    paths = [_repo_path(s) for s in scenarios]
    logs = [str(log_dir / (Path(s).stem + ".jsonl")) for s in paths]
    start = time.perf_counter()
    if n_jobs > 1 and len(paths) > 1:
        with ProcessPoolExecutor(max_workers=min(n_jobs, len(paths))) as pool:
            list(pool.map(simulate_with_sidecar, paths, logs, [duration_s] * len(paths)))
    else:
        for s, log in zip(paths, logs, strict=True):
            simulate_with_sidecar(s, log, duration_s)
    sim_s = time.perf_counter() - start
    cmp = compare(logs, [_repo_path(p) for p in policies], out_dir, n_jobs=n_jobs,
                  progress=progress)
    return cmp, sim_s


def register(sub: Any) -> None:
    """Add the ``demo`` parser to the ``fusion`` sub-parsers."""
    p = add_command(sub, "demo", run,
                    "simulate RoboCup matches and compare the shipped policies (make demo)")
    p.add_argument("--out", default="out/demo", metavar="DIR",
                   help="output folder (default out/demo)")
    p.add_argument("--jobs", type=int, default=2, metavar="N",
                   help="worker processes (default 2)")
    p.add_argument("--scenario", action="append", default=None, metavar="SCENARIO",
                   help="simulate these scenarios instead (repeat)")
    p.add_argument("--policy", action="append", default=None, metavar="POLICY",
                   help="compare these policies instead (repeat)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="shorten every scenario to at most S seconds (default: as written)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    """Simulate the seeded RoboCup scenarios (nominal, crowded, compass
    interference, crashes), compare the default rule file, ekf, hough and odometry
    on them, write the report to OUT (index.html) and print the summary table.
    """
    if args.duration is not None and not args.duration > 0:
        raise UsageError("--duration must be > 0")
    start = time.perf_counter()
    cmp, sim_s = run_demo(
        args.out, args.scenario or DEMO_SCENARIOS, args.policy or DEMO_POLICIES,
        n_jobs=args.jobs, progress=not args.no_progress, duration_s=args.duration,
    )
    print(summary_markdown(cmp))
    print(
        f"fusion demo: {len(cmp.logs)} logs simulated in {sim_s:.1f} s, "
        f"{len(cmp.logs)} x {len(cmp.policies)} replays in {cmp.wall_s:.1f} s, "
        f"total {time.perf_counter() - start:.1f} s -> {Path(args.out) / 'index.html'}",
        file=sys.stderr,
    )
    return 0
