"""``fusion compare``: replay logs under several policies and write a comparison report."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from fusion.commands.common import add_command
from fusion.compare.floor import FLOOR
from fusion.compare.metrics import read_truth
from fusion.compare.report import summary_markdown
from fusion.compare.run import compare
from fusion.compare.runner import expand_logs
from fusion.errors import UsageError
from fusion.outputs import quiet_broken_pipe, refuse_clobber

__all__ = ["register", "run"]


def register(sub: Any) -> None:
    """Add the ``compare`` parser to the ``fusion`` sub-parsers."""
    p = add_command(sub, "compare", run,
                    "compare fusion policies on logs with ground truth and write a report")
    p.add_argument("--logs", required=True, action="append", metavar="GLOB",
                   help="log files (a glob, quoted; ** recursive; may be repeated)")
    p.add_argument("--policy", required=True, action="append", metavar="POLICY",
                   help="a built-in policy or a rule file (repeat for each policy)")
    p.add_argument("--out", required=True, metavar="DIR", help="report folder")
    p.add_argument("--map", default=None, metavar="MAP",
                   help="map for every log (default: each log's LOG.meta.json sidecar)")
    p.add_argument("--robot", default=None, metavar="ROBOT", help="robot configuration (YAML)")
    p.add_argument("--jobs", type=int, default=1, metavar="N",
                   help="local worker processes (default 1)")
    p.add_argument("--executor", choices=("local", "dask"), default="local",
                   help="where the replays run (default local)")
    p.add_argument("--scheduler", default=None, metavar="ADDR",
                   help="dask scheduler address, e.g. tcp://host:8786 (with --executor dask)")
    p.add_argument("--no-plots", action="store_true", help="write the tables only")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--floor", action="store_true",
                   help="add each log's tracking floor as a policy named 'floor': the true "
                   "pose at every sensor record, the odometry between (what no policy "
                   "beats; needs ground truth)")
    p.add_argument("--without-truth", action="store_true",
                   help="accept logs without ground truth: only the metrics that need none "
                   "(cycles, jumps, speed) are computed, the error metrics are '-'")


def run(args: argparse.Namespace) -> int:
    """Replay every log matching GLOB under every POLICY, compute the metrics
    against the logs' ground truth and write tables (markdown, CSV, JSON), plots
    (PNG) and index.html to OUT (see docs/compare.md). Prints the summary table.

    Exit code 2 for a log without ground truth, unless --without-truth (its error
    metrics would all be '-').
    """
    policies = [*args.policy, *([FLOOR] if args.floor else [])]
    if FLOOR in policies and args.without_truth:
        raise UsageError("the tracking floor (--floor) needs the logs' ground truth: leave "
                         "out --without-truth")
    logs = expand_logs(args.logs)
    inputs: dict[str, str | Path | None] = {"--map": args.map, "--robot": args.robot}
    inputs.update({f"--logs ({p})": p for p in logs})
    inputs.update({f"--policy ({p})": p for p in args.policy if Path(p).exists()})
    refuse_clobber({"--out": args.out}, inputs)
    if not args.without_truth:
        for log in logs:
            truth, _ = read_truth(log)
            if len(truth.t) == 0:
                raise UsageError(
                    f"{log} has no ground_truth records: the error metrics need them "
                    "(--without-truth computes only cycles, jumps and speed)")
    cmp = compare(
        args.logs, policies, args.out,
        map_path=args.map, robot=args.robot,
        n_jobs=args.jobs,
        executor="local" if args.executor == "local" else (args.executor, args.scheduler),
        progress=not args.no_progress, plots=not args.no_plots,
    )
    with quiet_broken_pipe():
        print(summary_markdown(cmp))
    print(
        f"fusion compare: {len(cmp.logs)} logs x {len(cmp.policies)} policies in "
        f"{cmp.wall_s:.1f} s -> {cmp.out / 'index.html'}",
        file=sys.stderr,
    )
    return 0
