"""``fusion explain``: why the engine did what it did at a given time of a log.

It replays the log (through the policy of the run being explained) up to the cycle
nearest the asked time and prints that cycle's account: the strategy, each rule that fired
with the values that made it fire, each localizer's report (status, reason, figures), what
was applied or refused and why, and, when the engine considers itself lost, since when,
why and which reports contradicted it by how much (the engine's own figures). With
``--changes`` it lists every mode change of the run and the first firing of each rule.

The policy is the one given (``--policy``, ``--robot``), else the one the run recorded in
its trace (``--trace``: the first line's ``run``); without either, the default rule file,
and the command says so.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fusion.commands.common import add_command
from fusion.engine import Contradiction, Engine, StepInfo
from fusion.errors import InputError, UsageError
from fusion.logio import read_cycles, read_json_objects
from fusion.maps import load_map
from fusion.policies import default_rules_path, make_policy
from fusion.provenance import file_sha256
from fusion.robot import load_robot
from fusion.types import Estimate

__all__ = [
    "Change",
    "Explanation",
    "RunPolicy",
    "changes",
    "changes_from_trace",
    "explain",
    "format_explanation",
    "policy_of_trace",
    "register",
    "run",
]

EVIDENCE_SHOWN = 6
"""The most recent contradictions shown as the evidence for being lost."""


@dataclass
class Explanation:
    """The account of one cycle."""

    estimate: Estimate
    info: StepInfo
    policy: str
    cycle: int


@dataclass(frozen=True)
class RunPolicy:
    """The policy and robot of the run being explained, and what to tell about them."""

    policy: str | None
    robot: str | None
    notes: tuple[str, ...] = ()


@dataclass(frozen=True)
class Change:
    """A mode change or the first firing of a rule, at cycle ``cycle`` (time ``t``)."""

    t: float
    cycle: int
    text: str


def _build(map_path: str | Path, policy: str | None, robot: str | Path | None) -> Engine:
    field_map = load_map(map_path)
    pol = make_policy(policy, field_map, load_robot(robot) if robot else None)
    if not isinstance(pol, Engine):
        raise UsageError(f"policy {pol.name!r} makes no decisions to explain")
    pol.reset()
    return pol


def explain(log: str | Path, map_path: str | Path, at: float, policy: str | None = None,
            robot: str | Path | None = None) -> Explanation:
    """Replay ``log`` up to the cycle nearest ``at`` (seconds) and return its account.

    Raises
    ------
    UsageError
        When the policy does not run the engine (``odometry`` decides nothing), the log
        has no cycle, or ``at`` is before its first cycle or after its last.
    InputError
        For an invalid map, robot or rule file.
    """
    pol = _build(map_path, policy, robot)
    best: Explanation | None = None
    first: float | None = None
    last = -math.inf
    # the log is closed when the replay stops early (the cycle after ``at``), not when
    # the reader is collected
    with read_cycles(log) as reader:
        for cycle in reader:
            if first is None:
                first = cycle.t
                if at < first:
                    raise UsageError(f"--at {at:g} s is before the log's first cycle "
                                     f"(t = {first:.3f} s)")
            est = pol.step(cycle)
            last = cycle.t
            here = Explanation(est, pol.info, pol.name, cycle.index)
            if best is None or abs(cycle.t - at) < abs(best.estimate.t - at):
                best = here
            if cycle.t > at:
                break
    if best is None:
        raise UsageError(f"{log}: the log has no cycle")
    if at > last:
        raise UsageError(f"--at {at:g} s is after the log's last cycle (t = {last:.3f} s)")
    return best


def _trace_lines(trace: str | Path) -> Iterator[dict[str, Any]]:
    return (obj for _, obj in read_json_objects(trace))


def policy_of_trace(trace: str | Path) -> RunPolicy:
    """The policy and robot a run recorded on its trace's first line (``run``), with a
    note for each rule or robot file that changed since (its sha256 differs).

    Raises
    ------
    InputError
        For a trace without ``run`` (written before runs recorded it, or not a trace).
    """
    first = next(_trace_lines(trace), None)
    meta = first.get("run") if first is not None else None
    if not isinstance(meta, dict):
        raise InputError.single(str(trace), 1, 0, "run", "the trace does not record its "
                                "run's policy: give --policy (and --robot)")
    got = meta.get("files")
    files: dict[str, Any] = got if isinstance(got, dict) else {}
    notes = []
    for role in ("rules", "robot"):
        fh = files.get(role)
        if isinstance(fh, dict) and isinstance(fh.get("path"), str):
            now = file_sha256(fh["path"])
            if now != fh.get("sha256"):
                notes.append(f"the {role} file {fh['path']} changed since the run "
                             f"(sha256 {now[:12]}, the run's {str(fh.get('sha256'))[:12]})")
    policy = meta.get("policy")
    robot = files.get("robot", {}).get("path") if isinstance(files.get("robot"), dict) \
        else None
    return RunPolicy(policy if isinstance(policy, str) else None,
                     robot if isinstance(robot, str) else None, tuple(notes))


def _fired_text(name: str, values: object) -> str:
    if isinstance(values, Mapping) and values:
        return f"{name} because " + ", ".join(f"{k} = {_fmt(v)}" for k, v in values.items())
    return name


def _changes(cycles: Iterable[tuple[float, int, str, Iterable[tuple[str, object]]]]
             ) -> list[Change]:
    out: list[Change] = []
    mode: str | None = None
    seen: set[str] = set()
    for t, index, m, fired in cycles:
        fired = list(fired)
        if mode is not None and m != mode:
            by = ", ".join(name for name, _ in fired) or "no rule (the engine's own state)"
            out.append(Change(t, index, f"mode {mode} -> {m} (rules fired: {by})"))
        elif mode is None:
            out.append(Change(t, index, f"mode {m} at the start"))
        mode = m
        for name, values in fired:
            if name not in seen:
                seen.add(name)
                out.append(Change(t, index, f"rule {_fired_text(name, values)} "
                                            "(first firing)"))
    return out


def changes(log: str | Path, map_path: str | Path, policy: str | None = None,
            robot: str | Path | None = None) -> list[Change]:
    """Replay the whole log: every mode change and the first firing of each rule, in
    time order."""
    pol = _build(map_path, policy, robot)

    def cycles() -> Iterator[tuple[float, int, str, list[tuple[str, object]]]]:
        with read_cycles(log) as reader:
            for cycle in reader:
                est = pol.step(cycle)
                d = pol.info.decision
                fired: list[tuple[str, object]] = (
                    [(f.name, dict(f.values)) for f in d.trace] if d is not None else [])
                yield est.t, cycle.index, est.mode.value, fired

    return _changes(cycles())


def changes_from_trace(trace: str | Path) -> list[Change]:
    """The same list as :func:`changes`, read from a run's trace (no replay)."""

    def cycles() -> Iterator[tuple[float, int, str, list[tuple[str, object]]]]:
        for i, rec in enumerate(_trace_lines(trace)):
            why = {f.get("rule"): f.get("values") for f in rec.get("trace") or ()
                   if isinstance(f, dict)}
            names = rec.get("rules") or rec.get("fired") or []
            yield (float(rec.get("t", math.nan)), i, str(rec.get("mode", "?")),
                   [(str(n), why.get(n)) for n in names])

    return _changes(cycles())


def _fmt(v: object) -> str:
    if isinstance(v, float):
        return "inf" if math.isinf(v) else f"{v:.4g}"
    return "missing" if v is None else str(v)


def _contradiction_text(c: Contradiction) -> str:
    far = ("" if c.distance_m is None or c.angle_deg is None
           else f" {c.distance_m:.2f} m / {c.angle_deg:.1f} deg from the estimate")
    return f"{c.source} {c.kind}{far}" + (f" ({c.detail})" if c.detail else "")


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
    for c in info.contradictions:
        lines.append(f"  contradicted by {_contradiction_text(c)}")
    if not info.known:
        since = "" if info.unknown_since is None else f" since t = {info.unknown_since:.3f} s"
        lines.append(f"  pose unknown{since}: {info.unknown_cause}")
    if info.lost:
        since = "" if info.lost_since is None else f" since t = {info.lost_since:.3f} s"
        lines.append(f"  lost{since}: {info.lost_cause}")
        for c in info.lost_evidence[-EVIDENCE_SHOWN:]:
            lines.append(f"    before: t = {c.t:.3f} s, {_contradiction_text(c)}")
    if info.hypotheses:
        lines.append(f"  pose hypotheses kept: {info.hypotheses}")
    return "\n".join(lines)


def register(sub: Any) -> None:
    """Add the ``explain`` parser to the ``fusion`` sub-parsers."""
    p = add_command(sub, "explain", run, "say why the engine did what it did at a time of a log")
    p.add_argument("--log", required=True, metavar="LOG")
    p.add_argument("--map", required=True, metavar="MAP")
    p.add_argument("--at", type=float, metavar="T", help="time, seconds")
    p.add_argument("--changes", action="store_true",
                   help="list every mode change and the first firing of each rule")
    p.add_argument("--trace", metavar="TRACE", help="the run's trace (fusion run --trace): "
                   "explain under the policy and robot it recorded")
    p.add_argument("--policy", metavar="POLICY", help="as for fusion run (default: the "
                   "trace's, else the shipped rule file)")
    p.add_argument("--robot", metavar="ROBOT", help="robot configuration (YAML; default: "
                   "the trace's, else the shipped one)")


def _run_policy(args: argparse.Namespace) -> RunPolicy:
    if args.policy is not None:
        return RunPolicy(args.policy, args.robot)
    if args.trace is not None:
        got = policy_of_trace(args.trace)
        return RunPolicy(got.policy, args.robot or got.robot, got.notes)
    return RunPolicy(None, args.robot, (
        f"no --policy or --trace: explaining under the default rule file "
        f"{default_rules_path()}",))


def run(args: argparse.Namespace) -> int:
    """Replay LOG up to the cycle nearest time T and print its decision: rules fired
    and why, each localizer's report, what was applied or refused, and why the
    engine is lost when it is. --changes lists every mode change and the first
    firing of each rule instead.
    """
    if args.at is None and not args.changes:
        raise UsageError("give --at T (one cycle) or --changes (the whole run)")
    found: list[Change] | None
    if args.changes and args.trace is not None and args.policy is None:
        found = changes_from_trace(args.trace)
    else:
        rp = _run_policy(args)
        # the notes follow the account, so that a failure stays one line
        if args.changes:
            found = changes(args.log, args.map, rp.policy, rp.robot)
        else:
            ex = explain(args.log, args.map, args.at, rp.policy, rp.robot)
            print(format_explanation(ex), file=sys.stdout)
            found = None
        for note in rp.notes:
            print(f"fusion explain: {note}", file=sys.stderr)
        if found is None:
            return 0
    for c in found:
        print(f"t = {c.t:.3f} s (cycle {c.cycle}): {c.text}", file=sys.stdout)
    return 0
