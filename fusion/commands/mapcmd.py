"""``fusion map build|import-grid``: segment maps from real data.

``fusion map build --log LOG.jsonl --out MAP.yaml [--preview MAP.png]``: from a log with
trusted poses (``ground_truth``, or ``--poses odometry``).

``fusion map import-grid GRID.yaml --out MAP.yaml [--preview MAP.png]``: from a ROS
map_server occupancy grid.

Both print the number of segments on stderr (``build`` also the fraction of the scans'
points within the reliable range that lie within 5 cm of a segment) and write a PNG
preview (segments over the grid) beside the map unless ``--no-preview``. See
docs/real-data.md.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

from fusion.commands.common import add_actions, add_command
from fusion.mapbuild import (
    DEFAULT_RELIABLE_RANGE,
    BuildResult,
    Extraction,
    ExtractParams,
    GrowParams,
    build_map_from_log,
    import_grid,
    save_preview,
)
from fusion.maps import save_map
from fusion.outputs import safe_outputs

__all__ = ["register", "run"]


def _common_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, help="the map file to write (YAML)")
    p.add_argument("--name", default=None, help="the map's name")
    p.add_argument("--preview", default=None, metavar="PNG",
                   help="where to write the preview (default: the map's path with .png)")
    p.add_argument("--no-preview", action="store_true", help="write no preview")


def _extract_args(p: argparse.ArgumentParser, *, auto_tolerance: bool = False) -> None:
    d = ExtractParams()
    g = GrowParams()
    if auto_tolerance:
        p.add_argument("--tolerance", type=float, default=None, metavar="M",
                       help="half-width of a wall (default: from the data)")
    else:
        p.add_argument("--tolerance", type=float, default=d.tolerance, metavar="M",
                       help=f"half-width of a wall (default {d.tolerance})")
    p.add_argument("--max-gap", type=float, default=None, metavar="M",
                   help=f"a wider gap splits a segment (default {d.max_gap}; with --method "
                   f"grow, {g.max_gap} or the beams' spacing at the wall's range)")
    p.add_argument("--min-length", type=float, default=None, metavar="M",
                   help=f"shorter segments are dropped (default {d.min_length}; with --method "
                   f"grow, {g.min_length}, half of it in the coverage pass)")
    p.add_argument("--min-fill", type=float, default=None, metavar="F",
                   help=f"fraction of a segment covered by occupied cells (default "
                   f"{d.min_fill}; with --method grow, {g.min_fill})")
    p.add_argument("--step-length", type=float, default=d.step_length, metavar="M",
                   help="short faces at least this long joining two walls at a corner are "
                   f"added, 0 for none (default {d.step_length}; --method hough only)")


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``map`` with its ``build`` and ``import-grid`` sub-commands."""
    p = add_command(subparsers, "map", run, "build a segment map from a log or a grid")
    sub = add_actions(p, "map_command", "ACTION")
    b = add_command(sub, "build", run_build, "from a log's scans and trusted poses")
    b.add_argument("--log", required=True, help="the log (JSON Lines)")
    b.add_argument("--poses", choices=("ground_truth", "odometry"), default="ground_truth",
                   help="which records hold the trusted poses (default ground_truth)")
    b.add_argument("--resolution", type=float, default=0.05, metavar="M",
                   help="grid cell side (default 0.05)")
    b.add_argument("--min-hits", type=int, default=1, metavar="N",
                   help="only cells hit N times take part (default 1)")
    b.add_argument("--max-range", type=float, default=None, metavar="M",
                   help="leave out points farther than M from the robot")
    b.add_argument("--method", choices=("grow", "hough"), default="grow",
                   help="seeded line growing on the hit grid (default), or the greedy Hough "
                   "extraction")
    b.add_argument("--reliable-range", type=float, default=DEFAULT_RELIABLE_RANGE,
                   metavar="M", help="the coverage counts points at most M from the robot "
                   f"(default {DEFAULT_RELIABLE_RANGE:g})")
    _common_args(b)
    _extract_args(b, auto_tolerance=True)
    g = add_command(sub, "import-grid", run_import_grid,
                    "from a ROS map_server YAML and its image")
    g.add_argument("grid", metavar="GRID.yaml", help="the map_server YAML")
    _common_args(g)
    _extract_args(g)


def _hough_params(args: argparse.Namespace) -> ExtractParams:
    """The Hough extraction's parameters: the defaults, with the options given."""
    d = ExtractParams()
    return ExtractParams(
        tolerance=d.tolerance if args.tolerance is None else args.tolerance,
        max_gap=d.max_gap if args.max_gap is None else args.max_gap,
        min_length=d.min_length if args.min_length is None else args.min_length,
        min_fill=d.min_fill if args.min_fill is None else args.min_fill,
        step_length=args.step_length,
    )


def _grow_params(args: argparse.Namespace) -> GrowParams:
    """The line growing's parameters: the defaults, with the options given."""
    d = GrowParams()
    return GrowParams(
        tolerance=args.tolerance,
        max_gap=d.max_gap if args.max_gap is None else args.max_gap,
        min_length=d.min_length if args.min_length is None else args.min_length,
        min_fill=d.min_fill if args.min_fill is None else args.min_fill,
    )


def run(args: argparse.Namespace) -> int:
    """Build a segment map (kind wall) from real data."""
    return run_build(args) if args.map_command == "build" else run_import_grid(args)


def run_build(args: argparse.Namespace) -> int:
    """Accumulate the scans with the trusted poses into a grid and extract straight
    segments."""
    def build() -> tuple[BuildResult, str]:
        result = build_map_from_log(
            args.log, name=args.name or f"built from {Path(args.log).name}",
            resolution=args.resolution, min_hits=args.min_hits, pose_source=args.poses,
            max_range=args.max_range, reliable_range=args.reliable_range,
            extraction=Extraction(args.method, _hough_params(args), _grow_params(args)),
        )
        return result, f"{result.scans_used} scans ({result.scans_without_pose} without a pose)"
    return _write_map(args, "LOG", args.log, build)


def run_import_grid(args: argparse.Namespace) -> int:
    """Threshold a map_server grid and extract straight segments."""
    def build() -> tuple[BuildResult, str]:
        result = import_grid(args.grid, _hough_params(args), name=args.name)
        return result, f"{int(result.grid.occupied.sum())} occupied cells"
    return _write_map(args, "GRID", args.grid, build)


def _write_map(args: argparse.Namespace, key: str, source: str,
               build: Callable[[], tuple[BuildResult, str]]) -> int:
    """Build the map from ``source`` (the input named ``key`` in messages) and write it to
    ``--out`` with its preview; ``build`` returns the result and what it was built from."""
    preview = None if args.no_preview else (
        args.preview or str(Path(args.out).with_suffix(".png")))
    with safe_outputs({"--out": args.out, "--preview": preview}, {key: source}) as outs:
        out, preview_to = str(outs["--out"]), outs["--preview"]
        result, what = build()
        save_map(result.field_map, out,
                 header_comment=f"{len(result.field_map.segments)} wall segments from {source}")
        msg = f"{args.out}: {len(result.field_map.segments)} segments from {what}"
        cov = result.coverage
        if cov is not None:
            msg += (f"; coverage {100.0 * cov.fraction:.1f} % of {cov.points} points "
                    f"within {cov.reliable_range:g} m lie within {100.0 * cov.tolerance:g} cm "
                    f"of a segment ({100.0 * cov.fraction_all:.1f} % of all points)")
        if result.tolerance is not None:
            msg += f"; wall tolerance {100.0 * result.tolerance:.1f} cm"
        if result.seen_through:
            msg += f"; {result.seen_through} seen through (see_through: true)"
        if preview_to is not None:
            save_preview(result, preview_to)
            msg += f"; preview {preview}"
        print(msg, file=sys.stderr)
        return 0
