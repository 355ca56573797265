"""``fusion map build|import-grid``: segment maps from real data.

``fusion map build --log LOG.jsonl --out MAP.yaml [--preview MAP.png]``: from a log with
trusted poses (``ground_truth``, or ``--poses odometry``).

``fusion map import-grid GRID.yaml --out MAP.yaml [--preview MAP.png]``: from a ROS
map_server occupancy grid.

Both print the number of segments on stderr and write a PNG preview (segments over the
grid) beside the map unless ``--no-preview``. See docs/real-data.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fusion.mapbuild import ExtractParams, build_map_from_log, import_grid, save_preview
from fusion.maps import save_map
from fusion.outputs import safe_outputs

__all__ = ["register", "run"]


def _extract_args(p: argparse.ArgumentParser) -> None:
    d = ExtractParams()
    p.add_argument("--out", required=True, help="the map file to write (YAML)")
    p.add_argument("--name", default=None, help="the map's name")
    p.add_argument("--preview", default=None, metavar="PNG",
                   help="where to write the preview (default: the map's path with .png)")
    p.add_argument("--no-preview", action="store_true", help="write no preview")
    p.add_argument("--tolerance", type=float, default=d.tolerance, metavar="M",
                   help=f"half-width of a wall (default {d.tolerance})")
    p.add_argument("--max-gap", type=float, default=d.max_gap, metavar="M",
                   help=f"a wider gap splits a segment (default {d.max_gap})")
    p.add_argument("--min-length", type=float, default=d.min_length, metavar="M",
                   help=f"shorter segments are dropped (default {d.min_length})")
    p.add_argument("--min-fill", type=float, default=d.min_fill, metavar="F",
                   help=f"fraction of a segment covered by occupied cells (default {d.min_fill})")
    p.add_argument("--step-length", type=float, default=d.step_length, metavar="M",
                   help="short faces at least this long joining two walls at a corner are "
                   f"added, 0 for none (default {d.step_length})")


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``map`` with its ``build`` and ``import-grid`` sub-commands."""
    p = subparsers.add_parser("map", help="build a segment map from a log or a grid",
                              description="Build a segment map (kind wall) from real data.")
    sub = p.add_subparsers(dest="map_command", metavar="ACTION")
    sub.required = True
    b = sub.add_parser("build", help="from a log's scans and trusted poses",
                       description="Accumulate the scans with the trusted poses into a grid "
                       "and extract straight segments.")
    b.add_argument("--log", required=True, help="the log (JSON Lines)")
    b.add_argument("--poses", choices=("ground_truth", "odometry"), default="ground_truth",
                   help="which records hold the trusted poses (default ground_truth)")
    b.add_argument("--resolution", type=float, default=0.05, metavar="M",
                   help="grid cell side (default 0.05)")
    b.add_argument("--min-hits", type=int, default=10, metavar="N",
                   help="a cell hit N times is occupied (default 10)")
    b.add_argument("--max-range", type=float, default=None, metavar="M",
                   help="leave out points farther than M from the robot")
    _extract_args(b)
    b.set_defaults(run=run)
    g = sub.add_parser("import-grid", help="from a ROS map_server YAML and its image",
                       description="Threshold a map_server grid and extract straight segments.")
    g.add_argument("grid", metavar="GRID.yaml", help="the map_server YAML")
    _extract_args(g)
    g.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Build, write the map and its preview; 0 when done."""
    preview = None if args.no_preview else (
        args.preview or str(Path(args.out).with_suffix(".png")))
    with safe_outputs({"--out": args.out, "--preview": preview},
                      {"LOG": getattr(args, "log", None),
                       "GRID": getattr(args, "grid", None)}) as outs:
        return _build(args, str(outs["--out"]), outs["--preview"], preview)


def _build(args: argparse.Namespace, out: str, preview_to: str | None,
           preview: str | None) -> int:
    """Build the map; write it to ``out`` and its preview to ``preview_to`` (temporary
    files: the messages name ``args.out`` and ``preview``)."""
    params = ExtractParams(tolerance=args.tolerance, max_gap=args.max_gap,
                           min_length=args.min_length, min_fill=args.min_fill,
                           step_length=args.step_length)
    if args.map_command == "build":
        result = build_map_from_log(
            args.log, name=args.name or f"built from {Path(args.log).name}",
            resolution=args.resolution, min_hits=args.min_hits, pose_source=args.poses,
            max_range=args.max_range, params=params,
        )
        what = f"{result.scans_used} scans ({result.scans_without_pose} without a pose)"
        source = args.log
    else:
        result = import_grid(args.grid, params, name=args.name)
        occ = int(result.grid.occupied.sum())
        what = f"{occ} occupied cells"
        source = args.grid
    save_map(result.field_map, out,
             header_comment=f"{len(result.field_map.segments)} wall segments from {source}")
    msg = f"{args.out}: {len(result.field_map.segments)} segments from {what}"
    if preview_to is not None:
        save_preview(result, preview_to)
        msg += f"; preview {preview}"
    print(msg, file=sys.stderr)
    return 0
