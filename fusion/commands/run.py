"""``fusion run``: replay a log against a map and write the estimates file."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from fusion.errors import InputError
from fusion.logio import LogWarning
from fusion.maps import load_map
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
    p = sub.add_parser(
        "run",
        help="replay a log and write the estimates file",
        description="Replay LOG against MAP through a fusion policy and write one estimate "
        "per odometry record to OUT. A summary line goes to stderr.",
    )
    p.add_argument("--map", required=True, metavar="MAP", help="map file (YAML)")
    p.add_argument("--log", required=True, metavar="LOG", help="log file (JSON Lines, .gz ok)")
    p.add_argument("--out", required=True, metavar="OUT", help="estimates file to write")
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
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Entry of ``fusion run``; returns the exit code."""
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

    try:
        frontend = image_frontend(robot)
        summary = replay(args.log, args.out, policy, strict=args.strict, on_warning=warn,
                         trace=args.trace, frontend=frontend, on_cycle=on_cycle,
                         trace_meta=prov.to_dict())
    except InputError as exc:
        # the map, robot and policy are loaded: this is the log (a missing file, or a bad
        # line under --strict), which the contract counts as "any other failure"
        if args.debug:
            raise
        print(str(exc), file=sys.stderr)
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
    print(f"{summary.line()}; {prov.short()}", file=sys.stderr)
    return 0
