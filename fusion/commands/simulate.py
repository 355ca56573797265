"""``fusion simulate``: run a scenario and write a log with ground truth (open or closed loop)."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from fusion.commands.common import add_command
from fusion.errors import UsageError
from fusion.outputs import safe_outputs
from fusion.sim.behaviour import DEFAULT_TURN_RATE_DPS
from fusion.sim.simulate import simulate_to_file

__all__ = ["register", "run"]


def register(sub: Any) -> None:
    """Add the ``simulate`` parser to the ``fusion`` sub-parsers."""
    p = add_command(sub, "simulate", run,
                    "simulate a scenario and write its log (with ground truth)")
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
    p.add_argument(
        "--policy", default=None, metavar="POLICY",
        help="closed loop: run this policy in the simulation (odometry, hough, ekf or a "
        "rule file, as for fusion run)",
    )
    p.add_argument(
        "--robot", default=None, metavar="ROBOT",
        help="closed loop: robot configuration of the policy (YAML; default: "
        "configs/robots/paper-f2000.yaml)",
    )
    p.add_argument(
        "--estimates", default=None, metavar="EST",
        help="closed loop: also write the policy's estimates (the format of fusion run)",
    )
    p.add_argument(
        "--turn-rate-dps", type=float, default=DEFAULT_TURN_RATE_DPS, metavar="DEG_S",
        help="closed loop: turn rate while looking around, deg/s, counter-clockwise "
        f"(default {DEFAULT_TURN_RATE_DPS:g})",
    )


def run(args: argparse.Namespace) -> int:
    """Simulate SCENARIO (YAML, see docs/simulator.md) and write the log in the
    contract's JSON Lines format, with a ground_truth record every cycle. The same
    seed gives the same file. With --policy the policy runs inside the simulation
    (closed loop): while the engine localizes actively the robot stops and turns in
    place. A summary line goes to stderr.
    """
    if args.seed is not None and args.seed < 0:
        raise UsageError("--seed must be >= 0")
    if args.policy is None:
        for flag, value in (("--estimates", args.estimates), ("--robot", args.robot)):
            if value is not None:
                raise UsageError(f"{flag} needs --policy (closed loop)")
    if not math.isfinite(args.turn_rate_dps) or args.turn_rate_dps == 0.0:
        raise UsageError("--turn-rate-dps must be a non-zero number")
    policy_file = args.policy if args.policy and Path(args.policy).exists() else None
    with safe_outputs(
        {"--out": args.out, "--summary": args.summary, "--estimates": args.estimates},
        {"SCENARIO": args.scenario, "--policy": policy_file, "--robot": args.robot},
    ) as outs:
        out = outs["--out"]
        assert out is not None  # a required option
        s = simulate_to_file(
            args.scenario, out, seed=args.seed, summary_path=outs["--summary"],
            policy=args.policy, robot=args.robot, estimates_path=outs["--estimates"],
            turn_rate_dps=args.turn_rate_dps,
        )
        # the summary names the files as the user gave them, not their temporary names
        s.out = args.out
        if s.closed_loop is not None and s.closed_loop.estimates:
            s.closed_loop.estimates = args.estimates
        if outs["--summary"] is not None:
            Path(str(outs["--summary"])).write_text(json.dumps(s.to_dict(), indent=2) + "\n")
    events = ", ".join(f"{e.kind}@{e.t:.2f}s" for e in s.events) or "none"
    loop = ""
    if s.closed_loop is not None:
        c = s.closed_loop
        episodes = ", ".join(f"{a:.2f}-{b:.2f}s" for a, b in c.episodes) or "none"
        loop = (f", policy {c.policy}: {c.look_around_cycles} look-around cycles "
                f"({episodes})")
        if c.estimates:
            loop += f", estimates -> {c.estimates}"
    print(
        f"simulated {s.scenario} (seed {s.seed}): {s.cycles} cycles, {s.duration_s:.2f} s, "
        f"{sum(s.records.values())} records, {s.range_points} range points, events: {events}"
        f"{loop} -> {s.out}",
        file=sys.stderr,
    )
    return 0
