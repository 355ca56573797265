"""The parts of a log the calibration needs, as arrays: true poses, odometry, sensor readings.

The log is read once (:func:`fusion.logio.read_cycles`). Every reading is paired with the
true pose at its time, interpolated between the ``ground_truth`` records around it (a
reading farther than :data:`MAX_TRUTH_GAP_S` from any is left out). A log without
``ground_truth`` records cannot be calibrated: :func:`read_log` raises
:class:`~fusion.errors.UsageError`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fusion.errors import UsageError
from fusion.geometry import wrap_angle_array
from fusion.logio import read_cycles
from fusion.types import (
    CompassRecord,
    ContextRecord,
    Cycle,
    EventRecord,
    FloatArray,
    GroundTruthRecord,
    LandmarksRecord,
    OdometryRecord,
    RangePointsRecord,
)

__all__ = ["MAX_TRUTH_GAP_S", "LandmarkReadings", "LogData", "RangeCycle", "read_log",
           "relative_many"]

MAX_TRUTH_GAP_S = 0.25
"""A reading farther in time from the nearest ``ground_truth`` record has no true pose."""

DISPLACING_FLAGS = ("crash", "kick_restart")
"""Context flags during which the robot may be moved without odometry seeing it."""


@dataclass(frozen=True, slots=True, eq=False)
class LandmarkReadings:
    """Every landmark observation of the log, one row each, in time order.

    ``record`` numbers the ``landmarks`` record each came from (0-based); ``range`` is NaN
    without a range; ``kind``, ``id``, ``color``, ``shape`` as in the log ("" when absent).
    ``records`` is the number of ``landmarks`` records (empty ones included).
    """

    t: FloatArray
    record: np.ndarray
    bearing: FloatArray
    range: FloatArray
    kind: tuple[str, ...]
    id: tuple[str, ...]
    color: tuple[str, ...]
    shape: tuple[str, ...]
    records: int


@dataclass(frozen=True, slots=True, eq=False)
class RangeCycle:
    """A cycle with range points and the odometry record before it (to bring the points to
    the cycle's time), and the true pose at the cycle's time."""

    cycle: Cycle
    previous: OdometryRecord | None
    truth: FloatArray


@dataclass(frozen=True, slots=True, eq=False)
class LogData:
    """What :func:`read_log` found in a log.

    Attributes
    ----------
    path : str
        The log.
    cycle_t : ndarray (N,)
        Cycle times, s.
    odometry : ndarray (N, 3)
        Cumulative odometry poses, ``odom`` frame.
    truth : ndarray (N, 3)
        True poses at the cycle times, ``field`` frame (NaN where there is none).
    displaced : ndarray of bool (N,)
        Cycles where the robot may have been moved without odometry seeing it: an
        ``event`` record, or a ``crash`` / ``kick_restart`` context flag set.
    compass_t, compass_heading, compass_truth : ndarray (K,)
        Compass readings and the true heading at their times, radians.
    compass_nearest : ndarray (K,)
        ``nearest_robot_m`` context value in force at each reading (NaN when the log has
        none).
    landmarks : LandmarkReadings
    landmark_truth : ndarray (L, 3)
        True pose at each landmark observation's time.
    range_cycles : list of RangeCycle
    """

    path: str
    cycle_t: FloatArray
    odometry: FloatArray
    truth: FloatArray
    displaced: np.ndarray
    compass_t: FloatArray
    compass_heading: FloatArray
    compass_truth: FloatArray
    compass_nearest: FloatArray
    landmarks: LandmarkReadings
    landmark_truth: FloatArray
    range_cycles: list[RangeCycle]


def relative_many(a: FloatArray, b: FloatArray) -> FloatArray:
    """``inverse(a) (+) b`` row by row: (N, 3) poses -> (N, 3), heading wrapped."""
    c, s = np.cos(a[:, 2]), np.sin(a[:, 2])
    dx, dy = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    return np.column_stack([c * dx + s * dy, -s * dx + c * dy,
                            wrap_angle_array(b[:, 2] - a[:, 2])])


class _Truth:
    """The true pose at any time, interpolated between ``ground_truth`` records."""

    def __init__(self, t: FloatArray, pose: FloatArray) -> None:
        order = np.argsort(t, kind="stable")
        self.t = t[order]
        self.pose = pose[order]
        self.unwrapped = np.unwrap(self.pose[:, 2])

    def at(self, t: FloatArray) -> FloatArray:
        """(K,) times -> (K, 3) poses; NaN rows beyond :data:`MAX_TRUTH_GAP_S`."""
        t = np.asarray(t, dtype=np.float64)
        out = np.column_stack([
            np.interp(t, self.t, self.pose[:, 0]),
            np.interp(t, self.t, self.pose[:, 1]),
            wrap_angle_array(np.interp(t, self.t, self.unwrapped)),
        ])
        i = np.clip(np.searchsorted(self.t, t), 1, len(self.t) - 1) if len(self.t) > 1 else \
            np.zeros(len(t), dtype=np.int64)
        gap = np.minimum(np.abs(self.t[i] - t), np.abs(self.t[np.maximum(i - 1, 0)] - t))
        out[gap > MAX_TRUTH_GAP_S] = np.nan
        return out


def read_log(path: str | Path) -> LogData:
    """Read a log for calibration.

    Raises
    ------
    InputError
        The log cannot be read (as :func:`fusion.logio.read_cycles`).
    UsageError
        The log has no ``ground_truth`` records, or no odometry.
    """
    cycle_t: list[float] = []
    odo: list[tuple[float, float, float]] = []
    displaced: list[bool] = []
    gt_t: list[float] = []
    gt: list[tuple[float, float, float]] = []
    c_t: list[float] = []
    c_h: list[float] = []
    c_near: list[float] = []
    lm_rows: list[tuple[float, int, float, float, str, str, str, str]] = []
    lm_records = 0
    ranges: list[tuple[Cycle, OdometryRecord | None]] = []
    nearest = math.nan
    flags = dict.fromkeys(DISPLACING_FLAGS, False)
    previous: OdometryRecord | None = None
    for cycle in read_cycles(path):
        moved = False
        has_points = False
        for rec in (*cycle.late, *cycle.records):
            if isinstance(rec, GroundTruthRecord):
                gt_t.append(rec.t)
                gt.append((rec.pose.x, rec.pose.y, rec.pose.theta))
            elif isinstance(rec, CompassRecord):
                if math.isfinite(rec.heading):
                    c_t.append(rec.t)
                    c_h.append(rec.heading)
                    c_near.append(nearest)
            elif isinstance(rec, ContextRecord):
                v = rec.values.get("nearest_robot_m")
                if isinstance(v, int | float) and not isinstance(v, bool):
                    nearest = float(v)
                for name in DISPLACING_FLAGS:
                    f = rec.values.get(name)
                    if isinstance(f, bool):
                        flags[name] = f
                        moved = moved or f
            elif isinstance(rec, EventRecord):
                moved = True
            elif isinstance(rec, LandmarksRecord):
                for o in rec.observations:
                    lm_rows.append((rec.t, lm_records, o.bearing,
                                    math.nan if o.range is None else o.range, o.kind,
                                    o.id or "", o.color or "", o.shape or ""))
                lm_records += 1
            elif isinstance(rec, RangePointsRecord) and len(rec.points):
                has_points = True
        pose = cycle.odometry.pose
        cycle_t.append(cycle.t)
        odo.append((pose.x, pose.y, pose.theta))
        displaced.append(moved or any(flags.values()))
        if has_points:
            ranges.append((cycle, previous))
        previous = cycle.odometry
    if not gt_t:
        raise UsageError(
            f"{path}: the log holds no ground_truth records; calibration compares every "
            "reading with the true pose (a simulated log, a motion-capture session, or a "
            "corrected log imported with --poses-are-truth)")
    if len(cycle_t) < 2:
        raise UsageError(f"{path}: the log holds fewer than two odometry records")
    truth = _Truth(np.asarray(gt_t), np.asarray(gt, dtype=np.float64))
    ct = np.asarray(cycle_t, dtype=np.float64)
    lt = np.asarray([r[0] for r in lm_rows], dtype=np.float64)
    readings = LandmarkReadings(
        t=lt,
        record=np.asarray([r[1] for r in lm_rows], dtype=np.int64),
        bearing=np.asarray([r[2] for r in lm_rows], dtype=np.float64),
        range=np.asarray([r[3] for r in lm_rows], dtype=np.float64),
        kind=tuple(r[4] for r in lm_rows), id=tuple(r[5] for r in lm_rows),
        color=tuple(r[6] for r in lm_rows), shape=tuple(r[7] for r in lm_rows),
        records=lm_records,
    )
    cycle_truth = truth.at(ct)
    range_truth = truth.at(np.asarray([c.t for c, _ in ranges], dtype=np.float64)) \
        if ranges else np.zeros((0, 3))
    range_cycles = [RangeCycle(c, p, range_truth[i]) for i, (c, p) in enumerate(ranges)
                    if np.all(np.isfinite(range_truth[i]))]
    ctt = np.asarray(c_t, dtype=np.float64)
    return LogData(
        path=str(path),
        cycle_t=ct,
        odometry=np.asarray(odo, dtype=np.float64),
        truth=cycle_truth,
        displaced=np.asarray(displaced, dtype=bool),
        compass_t=ctt,
        compass_heading=np.asarray(c_h, dtype=np.float64),
        compass_truth=truth.at(ctt)[:, 2] if len(ctt) else np.zeros(0),
        compass_nearest=np.asarray(c_near, dtype=np.float64),
        landmarks=readings,
        landmark_truth=truth.at(lt) if len(lt) else np.zeros((0, 3)),
        range_cycles=range_cycles,
    )
