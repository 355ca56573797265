"""``fusion export tum``: estimates or ground truth in the TUM trajectory format."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from fusion.compare.tum import export_estimates, export_ground_truth
from fusion.outputs import safe_outputs

__all__ = ["register", "run"]


def register(sub: Any) -> None:
    """Add the ``export`` parser to the ``fusion`` sub-parsers."""
    p = sub.add_parser(
        "export",
        help="export estimates or ground truth for other tools (TUM format)",
        description="Write an estimates file (--estimates) or a log's ground truth (--log) "
        "as a TUM trajectory: 'timestamp x y z qx qy qz qw' a line, z = 0, the quaternion "
        "of the heading. evo reads it: evo_ape tum GT.tum EST.tum.",
    )
    p.add_argument("format", choices=("tum",), help="output format")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--estimates", metavar="EST", help="estimates file (fusion run's output)")
    src.add_argument("--log", metavar="LOG", help="log file: export its ground_truth records")
    p.add_argument("--out", required=True, metavar="FILE", help="TUM file to write")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Entry of ``fusion export``; returns the exit code."""
    with safe_outputs({"--out": args.out},
                      {"--estimates": args.estimates, "--log": args.log}) as outs:
        out = outs["--out"]
        assert out is not None  # a required option
        if args.estimates is not None:
            n = export_estimates(args.estimates, out)
            what = args.estimates
        else:
            n = export_ground_truth(args.log, out)
            what = f"ground truth of {args.log}"
    print(f"fusion export: {n} poses of {what} -> {args.out}", file=sys.stderr)
    return 0
