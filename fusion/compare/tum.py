"""Export of estimates and ground truth in the TUM trajectory format (for evo and others).

One pose a line, ``timestamp tx ty tz qx qy qz qw``, separated by spaces: the planar pose
``[x, y, theta]`` (``field`` frame, metres, radians) becomes ``tx = x``, ``ty = y``,
``tz = 0`` and the unit quaternion of the rotation by ``theta`` about z,
``(qx, qy, qz, qw) = (0, 0, sin(theta / 2), cos(theta / 2))``. Numbers are written in
their shortest exact form, so the file reads back bit for bit. The first line is a
``#`` comment naming the columns (evo and the TUM tools skip it).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from fusion.compare.metrics import read_trajectory, read_truth
from fusion.errors import InputError
from fusion.types import FloatArray

__all__ = ["HEADER", "export_estimates", "export_ground_truth", "tum_line", "write_tum"]

HEADER = "# timestamp tx ty tz qx qy qz qw"


def tum_line(t: float, pose: FloatArray | list[float]) -> str:
    """One TUM line for time ``t`` (s) and pose ``[x, y, theta]`` (``field`` frame)."""
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    qz, qw = math.sin(th / 2.0), math.cos(th / 2.0)
    return f"{float(t)!r} {x!r} {y!r} 0.0 0.0 0.0 {qz!r} {qw!r}"


def write_tum(path: str | Path, t: FloatArray, pose: FloatArray) -> int:
    """Write times ``t`` (shape (N,), s) and poses ``pose`` (shape (N, 3), ``field``
    frame) as a TUM file; returns N. The folder is created."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    lines = [HEADER, *(tum_line(ti, pi) for ti, pi in zip(t, np.asarray(pose), strict=True))]
    p.write_text("\n".join(lines) + "\n")
    return len(t)


def export_estimates(estimates: str | Path, out: str | Path) -> int:
    """An estimates file (the output of ``fusion run``) to TUM; returns the pose count.

    Raises
    ------
    InputError
        For a missing estimates file or a bad line in it.
    """
    traj = read_trajectory(estimates)
    return write_tum(out, traj.t, traj.pose)


def export_ground_truth(log: str | Path, out: str | Path) -> int:
    """A log's ``ground_truth`` records (sorted by time) to TUM; returns the pose count.

    Raises
    ------
    InputError
        For a missing log, or a log without ground truth.
    """
    truth, _ = read_truth(log)
    if len(truth.t) == 0:
        raise InputError.single(str(log), 0, 0, "ground_truth",
                                "the log has no ground_truth records to export")
    return write_tum(out, truth.t, truth.pose)
