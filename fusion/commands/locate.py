"""``fusion locate``: localize from one snapshot and print the pose as JSON.

``fusion locate --map MAP --observations OBS.jsonl [--guess X,Y,THETA] [--top K]``.
With ``--guess``, tracking around it; without, a global search. Prints
``{"pose": [x, y, theta], "cov": [[...]], "ambiguous": bool, "candidates": [...]}`` on
stdout; exit 3 with the reason on stderr when no pose can be found.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

from fusion.commands.common import add_command
from fusion.errors import InputError
from fusion.locate import locate
from fusion.logio import read_records
from fusion.maps import load_map
from fusion.types import Pose

__all__ = ["EXIT_NO_POSE", "parse_guess", "register", "run"]

EXIT_NO_POSE = 3


def parse_guess(text: str) -> Pose:
    """``"X,Y,THETA"`` (metres, metres, radians; ``field`` frame) to a Pose.

    Raises
    ------
    argparse.ArgumentTypeError
        Unless it is three finite numbers separated by commas.
    """
    parts = text.split(",")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        vals = []
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise argparse.ArgumentTypeError(
            f"expected X,Y,THETA (three finite numbers: metres, metres, radians), got {text!r}"
        )
    return Pose(vals[0], vals[1], vals[2])


def _top(text: str) -> int:
    try:
        k = int(text)
    except ValueError:
        k = 0
    if k < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}")
    return k


def register(subparsers: Any) -> None:
    """Add the ``locate`` parser."""
    p = add_command(subparsers, "locate", run,
                    "localize from one snapshot (Hough map matching) and print JSON")
    p.add_argument("--map", required=True, help="map file (YAML)")
    p.add_argument("--observations", required=True, help="snapshot log (JSON Lines)")
    p.add_argument(
        "--guess",
        type=parse_guess,
        default=None,
        metavar="X,Y,THETA",
        help="rough pose in the map frame: metres, metres, radians",
    )
    p.add_argument("--top", type=_top, default=5, metavar="K", help="candidates to print")


def run(args: argparse.Namespace) -> int:
    """Localize from the range_points records of a small log. With --guess, around
    the guess; without, globally. Prints one JSON object; exit 3 when no pose.
    """
    field_map = load_map(args.map)
    try:
        with read_records(args.observations) as reader:
            records = list(reader)
    except OSError as exc:
        raise InputError.single(args.observations, 0, 0, "(file)", str(exc)) from exc
    result = locate(field_map, records, args.guess, args.top)
    if result.pose is None:
        print(f"fusion locate: no pose: {result.reason}", file=sys.stderr)
        return EXIT_NO_POSE
    print(json.dumps(result.to_json()))
    return 0
