"""``fusion export``: estimates or ground truth in the TUM trajectory format (``tum``), or
a replay as an MCAP file for Foxglove (``mcap``)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from fusion.commands.common import add_command
from fusion.errors import UsageError
from fusion.outputs import safe_outputs

__all__ = ["register", "run"]


def register(sub: Any) -> None:
    """Add the ``export`` parser to the ``fusion`` sub-parsers."""
    p = add_command(sub, "export", run,
                    "export estimates or ground truth for other tools (TUM, MCAP for Foxglove)")
    p.add_argument("format", choices=("tum", "mcap"), help="output format")
    p.add_argument("--estimates", metavar="EST", help="estimates file (fusion run's output)")
    p.add_argument("--log", metavar="LOG", help="log file (tum: export its ground_truth "
                   "records)")
    p.add_argument("--map", metavar="MAP", help="map file (mcap)")
    p.add_argument("--trace", metavar="TRACE", help="fusion run --trace output (mcap)")
    p.add_argument("--out", required=True, metavar="FILE", help="file to write")


def run(args: argparse.Namespace) -> int:
    """tum: write an estimates file (--estimates) or a log's ground truth (--log) as
    a TUM trajectory: 'timestamp x y z qx qy qz qw' a line, z = 0, the quaternion of
    the heading; evo reads it: evo_ape tum GT.tum EST.tum. mcap: write the map, the
    log's ground truth, range points and landmark sightings, and, when given, the
    estimates and the trace of a run of that log as one MCAP file with Foxglove
    schemas (docs/foxglove.md).
    """
    if args.format == "mcap":
        return _mcap(args)
    from fusion.compare.tum import export_estimates, export_ground_truth

    if (args.estimates is None) == (args.log is None) or args.map or args.trace:
        raise UsageError("export tum takes one of --estimates EST or --log LOG")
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


def _mcap(args: argparse.Namespace) -> int:
    from fusion.mcap_export import export_mcap
    from fusion.provenance import provenance

    if args.map is None or args.log is None:
        raise UsageError("export mcap needs --map MAP and --log LOG")
    meta = provenance(map_path=args.map, log=args.log).as_strings()
    done = export_mcap(args.map, args.log, args.out, estimates=args.estimates,
                       trace=args.trace, metadata=meta)
    topics = ", ".join(f"{k} {v}" for k, v in sorted(done.counts.items()))
    print(f"fusion export: {done.cycles} cycles of {args.log} -> {args.out} ({topics}; "
          f"{done.skipped_lines} skipped log lines)", file=sys.stderr)
    return 0
