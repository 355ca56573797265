"""``fusion simulate``: run a scenario and write a log with ground truth."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from fusion.sim.simulate import simulate_to_file

__all__ = ["register", "run"]


def register(sub: Any) -> None:
    """Add the ``simulate`` parser to the ``fusion`` sub-parsers."""
    p = sub.add_parser(
        "simulate",
        help="simulate a scenario and write its log (with ground truth)",
        description="Simulate SCENARIO (YAML, see docs/simulator.md) and write the log in "
        "the contract's JSON Lines format, with a ground_truth record every cycle. The "
        "same seed gives the same file. A summary line goes to stderr.",
    )
    p.add_argument("scenario", metavar="SCENARIO", help="scenario file (YAML)")
    p.add_argument("--out", required=True, metavar="LOG", help="log file to write (JSON Lines)")
    p.add_argument(
        "--seed", type=int, default=None, metavar="N",
        help="random seed (default: the scenario's seed)",
    )
    p.add_argument(
        "--summary", default=None, metavar="FILE",
        help="also write a JSON summary (record counts, events with their true poses)",
    )
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Entry of ``fusion simulate``; returns the exit code."""
    if args.seed is not None and args.seed < 0:
        print("fusion simulate: error: --seed must be >= 0", file=sys.stderr)
        return 2
    s = simulate_to_file(args.scenario, args.out, seed=args.seed, summary_path=args.summary)
    events = ", ".join(f"{e.kind}@{e.t:.2f}s" for e in s.events) or "none"
    print(
        f"simulated {s.scenario} (seed {s.seed}): {s.cycles} cycles, {s.duration_s:.2f} s, "
        f"{sum(s.records.values())} records, {s.range_points} range points, events: {events}"
        f" -> {s.out}",
        file=sys.stderr,
    )
    return 0
