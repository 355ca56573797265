"""``fusion calibrate``: a robot file's noise figures measured from a log with ground truth."""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

from fusion.calibrate.pipeline import CalibrationOptions, calibrate
from fusion.calibrate.report import summary, write_report
from fusion.calibrate.robotfile import write_robot
from fusion.commands.common import add_command
from fusion.errors import UsageError
from fusion.robot import check_robot, default_robot_path

__all__ = ["register", "run"]


def register(sub: Any) -> None:
    """Add the ``calibrate`` parser to the ``fusion`` sub-parsers."""
    p = add_command(sub, "calibrate", run,
                    "measure a robot file's noise figures from a log with ground truth")
    p.add_argument("--map", required=True, metavar="MAP", help="map file (YAML)")
    p.add_argument("--log", required=True, metavar="LOG", help="log with ground_truth records")
    p.add_argument("--robot", metavar="BASE",
                   help="robot file to start from (default: configs/robots/paper-f2000.yaml)")
    p.add_argument("--out", required=True, metavar="ROBOT.yaml", help="robot file to write")
    p.add_argument("--report", metavar="DIR",
                   help="also write DIR/report.md and one PNG per figure")
    p.add_argument("--max-frames", type=int, default=300, metavar="N",
                   help="range-point frames each localizer configuration is run on (default 300)")
    p.add_argument("--odometry-window-s", type=float, default=0.5, metavar="S",
                   help="length of the windows the alphas are fitted on (default 0.5 s)")
    p.add_argument("--seed", type=int, default=0, help="seed of the bootstrap (default 0)")


def _same(a: str | Path, b: str | Path) -> bool:
    pa, pb = Path(a), Path(b)
    if pa.exists() and pb.exists():
        return os.path.samefile(pa, pb)
    return pa.resolve() == pb.resolve()


def run(args: argparse.Namespace) -> int:
    """Replay LOG (which must hold ground_truth records) against MAP, estimate the
    odometry alphas and systematic error, each range localizer's fix error, the
    compass's noise, bias and disturbance and the landmarks' noise and
    false-detection rate, and write a robot file with BASE's structure and the
    estimated figures, each with a comment giving its uncertainty
    (docs/calibration.md).

    Exit code 2 for bad input, a log without ground truth included.
    """
    if args.max_frames < 20:
        raise UsageError("--max-frames must be at least 20")
    if not args.odometry_window_s > 0.0:
        raise UsageError("--odometry-window-s must be above 0")
    base = args.robot or str(default_robot_path())
    for name, path in (("--log", args.log), ("--map", args.map), ("--robot", base)):
        if _same(args.out, path):
            raise UsageError(f"--out {args.out} is the {name} file: it would be overwritten")
    if args.report and Path(args.report).exists() and not Path(args.report).is_dir():
        raise UsageError(f"--report {args.report} exists and is not a folder")
    result = calibrate(args.map, args.log, args.robot,
                       CalibrationOptions(max_frames=args.max_frames, seed=args.seed,
                                          window_s=args.odometry_window_s))
    # check the text before it replaces anything: a robot file that does not load is a bug
    fd, tmp = tempfile.mkstemp(suffix=".yaml")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(result.robot_text)
        problems = check_robot(tmp)
    finally:
        Path(tmp).unlink(missing_ok=True)
    if problems:
        raise RuntimeError("the calibrated robot file does not validate: "
                           + "; ".join(p.message for p in problems))
    write_robot(args.out, result.robot_text)
    if args.report:
        write_report(args.report, result.figures, result.base_values, args.log, args.out)
    print(summary(result.figures, len(result.data.cycle_t), args.log, args.out),
          file=sys.stderr)
    for s in result.skipped:
        print(f"fusion calibrate: not calibrated: {s}", file=sys.stderr)
    return 0



