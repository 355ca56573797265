"""``fusion import carmen|rosbag``: convert a CARMEN log or a ROS bag to a log of the contract.

``fusion import carmen IN.log[.gz] --out LOG.jsonl [--poses-are-truth]
[--synthetic-odometry SEED [--odometry-model per-scan|drift]] [--initial-pose]
[--max-range M] [--laser-offset DX] [--beam-offset DEG]``

``fusion import rosbag BAG --odom TOPIC --scan TOPIC [--truth TOPIC] [--compass TOPIC]
--out LOG.jsonl``

A summary goes to stderr: what was written, and the skipped lines (malformed, of unknown
type, out of time order) with their line numbers. Bad lines are not a failure (exit 0);
a missing or unreadable input, or a missing topic, is (exit 2). See docs/real-data.md.
"""

from __future__ import annotations

import argparse
import math
import sys

from fusion.commands.common import add_actions, add_command
from fusion.importers.carmen import CarmenOptions, read_carmen
from fusion.importers.common import SyntheticOdometryModel, write_log
from fusion.importers.odometry_model import DriftModel, ModelOdometry
from fusion.importers.rosbag import RosbagOptions, read_rosbag
from fusion.outputs import safe_outputs
from localizers.motion import FourAlpha

__all__ = ["register", "run"]


def _alphas(text: str) -> tuple[float, float, float, float]:
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a1,a2,a3,a4 (numbers), got {text!r}") from None
    if len(vals) != 4 or not all(math.isfinite(v) and v >= 0.0 for v in vals):
        raise argparse.ArgumentTypeError(f"expected four non-negative numbers, got {text!r}")
    return vals[0], vals[1], vals[2], vals[3]


def _pose(text: str) -> tuple[float, float, float]:
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y,THETA (numbers), got {text!r}") from None
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise argparse.ArgumentTypeError(f"expected three finite numbers, got {text!r}")
    return vals[0], vals[1], vals[2]


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``import`` with its ``carmen`` and ``rosbag`` sub-commands."""
    p = add_command(subparsers, "import", run, "convert a CARMEN log or a ROS bag to a log")
    sub = add_actions(p, "source", "SOURCE")

    c = add_command(sub, "carmen", run_carmen, "a CARMEN log (.log, .clf, gzipped or not)")
    c.add_argument("input", metavar="IN", help="the CARMEN log (.gz is read directly)")
    c.add_argument("--out", required=True, help="the log to write (.jsonl, or .jsonl.gz)")
    c.add_argument("--poses-are-truth", action="store_true",
                   help="write each scan's pose as ground_truth (corrected logs)")
    c.add_argument("--synthetic-odometry", type=int, metavar="SEED", default=None,
                   help="derive odometry from the scans' poses with the seeded four-alpha "
                   "error model instead of the ODOM lines")
    c.add_argument("--odometry-alphas", type=_alphas, metavar="A1,A2,A3,A4", default=None,
                   help="the synthetic odometry's four alphas (default: 0.01,0.0005,0.01,0.0001)")
    c.add_argument("--odometry-scale-error", type=float, default=0.01, metavar="E",
                   help="the synthetic odometry's systematic translation error (default 0.01)")
    c.add_argument("--odometry-model", choices=("per-scan", "drift"), default="per-scan",
                   help="with --synthetic-odometry: 'per-scan' (default) one record per scan "
                   "with the four alphas; 'drift' one record per ODOM line, from the scans' "
                   "poses with a translation scale error within 3 %%, a rotation scale error "
                   "within 2 %% and a heading drift within 0.02 rad/m, drawn from SEED "
                   "(docs/real-data.md)")
    c.add_argument("--initial-pose", action="store_true",
                   help="write an initial_pose from the first scan's pose")
    c.add_argument("--max-range", type=float, default=None, metavar="M",
                   help="readings at or above M metres are no-returns (default: the log's "
                   "own no-return reading, detected)")
    c.add_argument("--laser-offset", type=float, default=0.0, metavar="DX",
                   help="the laser is DX metres ahead of the robot's centre (default 0: the "
                   "robot frame is the laser frame; ROBOTLASER1 lines state their own)")
    c.add_argument("--beam-offset", type=float, default=None, metavar="DEG",
                   help="turn every beam by DEG degrees, counter-clockwise (default: "
                   "estimated from the scans at their poses, applied when significant)")

    r = add_command(sub, "rosbag", run_rosbag, "a ROS 2 bag (sqlite3 or MCAP) or a ROS 1 .bag")
    r.add_argument("input", metavar="BAG", help="ROS 2 bag folder, or ROS 1 .bag file")
    r.add_argument("--out", required=True, help="the log to write")
    r.add_argument("--odom", metavar="TOPIC", help="nav_msgs/Odometry -> odometry")
    r.add_argument("--scan", metavar="TOPIC", help="sensor_msgs/LaserScan -> range_points")
    r.add_argument("--truth", metavar="TOPIC",
                   help="geometry_msgs/PoseStamped (or PoseWithCovarianceStamped, Odometry) "
                   "-> ground_truth")
    r.add_argument("--compass", metavar="TOPIC",
                   help="sensor_msgs/Imu or sensor_msgs/MagneticField -> compass")
    r.add_argument("--laser-pose", type=_pose, default=(0.0, 0.0, 0.0), metavar="X,Y,THETA",
                   help="the laser's pose in the robot frame (default 0,0,0)")
    r.add_argument("--heading-offset", type=float, default=0.0, metavar="RAD",
                   help="added to every compass heading: the direction of magnetic north "
                   "in the map frame for a magnetometer (default 0)")
    r.add_argument("--stamp", choices=("header", "bag"), default="header",
                   help="record times from header.stamp (default) or the bag's receive time")


def run(args: argparse.Namespace) -> int:
    """Convert a CARMEN log or a ROS bag to a log of the contract (JSON Lines)."""
    return run_carmen(args) if args.source == "carmen" else run_rosbag(args)


def run_carmen(args: argparse.Namespace) -> int:
    """Convert a CARMEN log: FLASER/RLASER/ROBOTLASER1/RAWLASER1 to range_points, ODOM to
    odometry, TRUEPOS to ground_truth."""
    model = None
    drift = args.synthetic_odometry is not None and args.odometry_model == "drift"
    if args.synthetic_odometry is not None and not drift:
        alpha = FourAlpha(*args.odometry_alphas) if args.odometry_alphas else FourAlpha()
        model = SyntheticOdometryModel(args.synthetic_odometry, alpha,
                                       args.odometry_scale_error)
    opts = CarmenOptions(
        # the drift model makes the odometry from the scans' poses: it needs them
        poses_are_truth=args.poses_are_truth or drift, synthetic=model,
        initial_pose=args.initial_pose, max_range=args.max_range,
        laser_offset=args.laser_offset,
        beam_offset=None if args.beam_offset is None else math.radians(args.beam_offset),
    )
    with safe_outputs({"--out": args.out}, {"IN": args.input}) as outs:
        reader = read_carmen(args.input, opts)
        out = str(outs["--out"])
        if drift:
            stats = write_log(ModelOdometry(reader, DriftModel(args.synthetic_odometry),
                                            keep_truth=args.poses_are_truth), out)
        else:
            stats = write_log(reader, out)
    print(stats.summary("lines"), file=sys.stderr)
    return 0


def run_rosbag(args: argparse.Namespace) -> int:
    """Convert the given topics of a ROS bag."""
    ropts = RosbagOptions(
        odom=args.odom, scan=args.scan, truth=args.truth, compass=args.compass,
        laser_pose=args.laser_pose, heading_offset=args.heading_offset, stamp=args.stamp,
    )
    with safe_outputs({"--out": args.out}, {"BAG": args.input}) as outs:
        stats = write_log(read_rosbag(args.input, ropts), str(outs["--out"]))
    print(stats.summary("messages"), file=sys.stderr)
    return 0
