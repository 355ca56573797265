"""``fusion run``: replay a log against a map and write the estimates file.

``--log -`` reads the log from stdin and ``--out -`` writes the estimates to stdout, each
line flushed as soon as its cycle is complete (a record with a later ``t``, a ``sync``
record, or the end of the input): the live mode of a robot's control loop. With stdin,
the engine warms up (:meth:`fusion.engine.Engine.warmup`) before the first line is read.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from fusion.commands.common import add_command
from fusion.errors import InputError
from fusion.logio import LogWarning, ReadStats
from fusion.maps import load_map
from fusion.outputs import SafeOutputs, refuse_clobber
from fusion.policies import image_frontend, make_policy, policy_files
from fusion.progress import count_cycles, cycle_bar, wants_bar
from fusion.provenance import provenance
from fusion.replay import Policy, replay
from fusion.robot import load_robot
from fusion.types import Cycle, Estimate

__all__ = ["register", "run"]

MAX_WARNINGS = 20
"""Bad-line warnings printed before the rest are only counted in the summary."""


def register(sub: Any) -> None:
    """Add the ``run`` parser to the ``fusion`` sub-parsers."""
    p = add_command(sub, "run", run, "replay a log and write the estimates file")
    p.add_argument("--map", required=True, metavar="MAP", help="map file (YAML)")
    p.add_argument("--log", required=True, metavar="LOG",
                   help="log file (JSON Lines, .gz ok); '-' reads stdin, live")
    p.add_argument("--out", required=True, metavar="OUT",
                   help="estimates file to write; '-' writes stdout, a line per cycle")
    p.add_argument(
        "--policy",
        default=None,
        metavar="POLICY",
        help="a built-in policy (odometry, hough, ekf) or a rule file "
        "(default: configs/rules/robocup.yaml)",
    )
    p.add_argument(
        "--robot",
        metavar="ROBOT",
        help="robot configuration (YAML; default: configs/robots/paper-f2000.yaml)",
    )
    p.add_argument(
        "--trace", metavar="FILE", help="write every cycle's decision and reports (JSON Lines)"
    )
    p.add_argument(
        "--strict", action="store_true", help="fail at the first bad log line instead of skipping"
    )
    p.add_argument("--mcap", metavar="FILE",
                   help="also write the replay as an MCAP file for Foxglove (docs/foxglove.md)")
    p.add_argument("--quiet", action="store_true",
                   help="no bad-line warnings and no progress bar")


def run(args: argparse.Namespace) -> int:
    """Replay LOG against MAP through a fusion policy and write one estimate per
    odometry record to OUT. A summary line goes to stderr.
    """
    outputs = {"--out": args.out, "--trace": args.trace}
    policy_file = args.policy if args.policy and Path(args.policy).exists() else None
    inputs = {"--map": args.map, "--log": args.log, "--robot": args.robot,
              "--policy": policy_file}
    # before anything is read or written (the MCAP writer renames its own file into place)
    refuse_clobber({**outputs, "--mcap": args.mcap}, inputs)
    field_map = load_map(args.map)
    robot = load_robot(args.robot) if args.robot else None
    policy = make_policy(args.policy, field_map, robot)
    shown = 0

    def warn(w: LogWarning) -> None:
        nonlocal shown
        if args.quiet:
            return
        shown += 1
        if shown <= MAX_WARNINGS:
            print(f"warning: {w.message}", file=sys.stderr)
        elif shown == MAX_WARNINGS + 1:
            print("warning: further bad lines are only counted", file=sys.stderr)

    rules_file, robot_file = policy_files(args.policy, args.robot)
    prov = provenance(map_path=args.map, log=args.log, rules=rules_file, robot=robot_file,
                      policy=args.policy)
    show = wants_bar(args.quiet)
    bar = cycle_bar(count_cycles(args.log) if show else None, "fusion run", show)
    writer = None
    if args.mcap:
        from fusion.foxglove_mcap import McapReplayWriter, check_output, replay_hook

        check_output(args.mcap, [args.map, args.log, args.out, args.trace, args.policy,
                                 args.robot])
        writer = McapReplayWriter(args.mcap, field_map, prov.as_strings())
    mcap_hook = replay_hook(writer) if writer is not None else None

    def on_cycle(cycle: Cycle, est: Estimate, pol: Policy) -> None:
        bar.update(1)
        if mcap_hook is not None:
            mcap_hook(cycle, est, pol)

    log = sys.stdin.buffer if args.log == "-" else args.log
    warmup = getattr(policy, "warmup", None)
    if args.log == "-" and callable(warmup):
        warmup()  # before the robot's first record: its cycle is then as fast as the others
    try:
        with SafeOutputs(outputs) as outs:
            try:
                frontend = image_frontend(robot)
                out = sys.stdout.buffer if args.out == "-" else outs["--out"]
                assert out is not None  # a required option
                summary = replay(log, out, policy, strict=args.strict, on_warning=warn,
                                 trace=outs["--trace"], frontend=frontend, on_cycle=on_cycle,
                                 trace_meta=prov.to_dict())
            except InputError as exc:
                # the map, robot and policy are loaded: this is the log (a missing file, or
                # a bad line under --strict), which the contract counts as "any other
                # failure"
                outs.discard()
                if args.debug:
                    raise
                print(str(exc), file=sys.stderr)
                return 1
            if summary.cycles == 0:
                outs.discard()  # a failure leaves the previous output as it was
                print(f"fusion run: error: {_no_cycle(args.log, summary.stats)}",
                      file=sys.stderr)
                return 1
    finally:
        bar.close()
        if writer is not None:
            writer.close()
            if not writer.counts:  # the log had no cycle: no file rather than an empty one
                writer.path.unlink(missing_ok=True)
    if frontend is not None and frontend.skipped:
        for problem in frontend.problems[:MAX_WARNINGS]:
            print(f"warning: image skipped: {problem}", file=sys.stderr)
        print(f"fusion run: {frontend.skipped} images could not be read", file=sys.stderr)
    if args.quiet and summary.stats.truncated_at is not None:
        # the one warning --quiet keeps: records are missing from the end of the log
        print(f"warning: {args.log}: the compressed file is truncated after byte "
              f"{summary.stats.truncated_at} of its decompressed data", file=sys.stderr)
    print(f"{summary.line()}; {prov.short()}", file=sys.stderr)
    return 0


def _no_cycle(log: str, stats: ReadStats) -> str:
    """Why a log gave no cycle, in one line."""
    bad = stats.bad_lines
    if stats.lines == stats.blank_lines:
        return f"{log} is empty: no valid cycle, nothing written"
    if stats.records == 0 and bad and not stats.unknown_types:
        return f"{log}: every line is bad ({bad} of {stats.lines}): no valid cycle, nothing written"
    return (f"{log}: no valid odometry record ({stats.records} valid records, {bad} bad lines, "
            f"{sum(stats.unknown_types.values())} of unknown types): no valid cycle, "
            "nothing written")
