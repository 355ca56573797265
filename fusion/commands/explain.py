"""``fusion explain``: why the engine did what it did at a given time of a log.

It replays the log (through the same policy as ``fusion run``) up to the cycle nearest the
asked time and prints that cycle's account: the strategy, each rule that fired with the
values that made it fire, each localizer's report (status, reason, figures), and what was
applied or refused and why.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fusion.engine import Engine, StepInfo
from fusion.errors import UsageError
from fusion.logio import read_cycles
from fusion.maps import load_map
from fusion.policies import make_policy
from fusion.robot import load_robot
from fusion.types import Estimate

__all__ = ["Explanation", "explain", "format_explanation", "register", "run"]


@dataclass
class Explanation:
    """The account of one cycle."""

    estimate: Estimate
    info: StepInfo
    policy: str
    cycle: int


def explain(log: str | Path, map_path: str | Path, at: float, policy: str | None = None,
            robot: str | Path | None = None) -> Explanation:
    """Replay ``log`` up to the cycle nearest ``at`` (seconds) and return its account.

    Raises
    ------
    UsageError
        When the policy does not run the engine (``odometry`` decides nothing) or the log
        has no cycle.
    InputError
        For an invalid map, robot or rule file.
    """
    field_map = load_map(map_path)
    pol = make_policy(policy, field_map, load_robot(robot) if robot else None)
    if not isinstance(pol, Engine):
        raise UsageError(f"policy {pol.name!r} makes no decisions to explain")
    pol.reset()
    best: Explanation | None = None
    for cycle in read_cycles(log):
        est = pol.step(cycle)
        here = Explanation(est, pol.info, pol.name, cycle.index)
        if best is None or abs(cycle.t - at) < abs(best.estimate.t - at):
            best = here
        if cycle.t > at:
            break
    if best is None:
        raise UsageError(f"{log}: the log has no cycle")
    return best


def _fmt(v: object) -> str:
    if isinstance(v, float):
        return "inf" if math.isinf(v) else f"{v:.4g}"
    return "missing" if v is None else str(v)


def format_explanation(ex: Explanation) -> str:
    """The account as text, one fact a line."""
    e, info = ex.estimate, ex.info
    lines = [
        f"cycle {ex.cycle} at t = {e.t:.3f} s, policy {ex.policy}",
        f"  estimate: x {e.pose.x:.3f} m, y {e.pose.y:.3f} m, "
        f"theta {math.degrees(e.pose.theta):.2f} deg; mode {e.mode.value}"
        + (f"; request {e.extra['request']}" if "request" in e.extra else ""),
    ]
    d = info.decision
    if d is not None:
        lines.append(f"  decision: strategy {d.strategy.value}; use {', '.join(d.use) or '-'}; "
                     f"ignore {', '.join(d.ignore) or '-'}")
        if not d.trace:
            lines.append("  no rule fired (the defaults apply)")
        for fired in d.trace:
            values = ", ".join(f"{k} = {_fmt(v)}" for k, v in fired.values.items())
            lines.append(f"  rule {fired.name} fired" + (f" because {values}" if values else ""))
        if d.stopped_by:
            lines.append(f"  evaluation stopped by rule {d.stopped_by}")
    for name, rep in info.reports.items():
        figures = ", ".join(f"{k} {_fmt(v)}" for k, v in rep.quality.items()
                            if k != "time_ms")
        reason = f" ({rep.reason})" if rep.reason else ""
        lines.append(f"  {name}: {rep.status.value}{reason}" + (f"; {figures}" if figures else ""))
    lines.append(f"  applied: {', '.join(info.applied) or 'nothing'}")
    for name, why in info.refused.items():
        lines.append(f"  refused {name}: {why}")
    if info.hypotheses:
        lines.append(f"  pose hypotheses kept: {info.hypotheses}")
    return "\n".join(lines)


def register(sub: Any) -> None:
    """Add the ``explain`` parser to the ``fusion`` sub-parsers."""
    p = sub.add_parser(
        "explain",
        help="say why the engine did what it did at a time of a log",
        description="Replay LOG up to the cycle nearest time T and print its decision: "
        "rules fired and why, each localizer's report, what was applied or refused.",
    )
    p.add_argument("--log", required=True, metavar="LOG")
    p.add_argument("--map", required=True, metavar="MAP")
    p.add_argument("--at", required=True, type=float, metavar="T", help="time, seconds")
    p.add_argument("--policy", metavar="POLICY", help="as for fusion run (default: the "
                   "shipped rule file)")
    p.add_argument("--robot", metavar="ROBOT", help="robot configuration (YAML)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Entry of ``fusion explain``."""
    ex = explain(args.log, args.map, args.at, args.policy, args.robot)
    print(format_explanation(ex), file=sys.stdout)
    return 0
