"""A log's scans in the ``field`` frame, placed with the robot's trusted poses.

Every ``range_points`` record is taken to the ``field`` frame with the trusted pose at its
time (``ground_truth`` records, or ``odometry`` when the odometry is itself corrected),
interpolated between the two nearest poses.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from fusion.geometry import transform_points, wrap_angle_array
from fusion.mapbuild.grow import beam_step
from fusion.types import (
    FloatArray,
    GroundTruthRecord,
    OdometryRecord,
    RangePointsRecord,
    Record,
)

__all__ = ["PlacedScans", "place_scans", "scan_points"]


def scan_points(
    records: Iterable[Record],
    pose_source: Literal["ground_truth", "odometry"] = "ground_truth",
    max_range: float | None = None,
    max_pose_gap: float = 0.25,
) -> tuple[FloatArray, FloatArray, int, int]:
    """Place every scan of a log in the ``field`` frame with the trusted poses.

    Parameters
    ----------
    records : iterable of Record
        A log's records (any order of types; time order).
    pose_source : {"ground_truth", "odometry"}
        Which records hold the trusted robot poses (``field`` frame).
    max_range : float or None
        Points farther than this from the robot are left out (metres).
    max_pose_gap : float
        A scan is placed only if trusted poses exist within this many seconds on both
        sides of it (or one at exactly its time); the pose is interpolated linearly (the
        heading along the shorter arc).

    Returns
    -------
    points : ndarray, shape (N, 2)
        All placed points, ``field`` frame, metres.
    trajectory : ndarray, shape (K, 3)
        The trusted poses, ``field`` frame, in time order.
    used, skipped : int
        Scans placed, and scans with no trusted pose near enough in time.
    """
    placed = place_scans(records, pose_source, max_range, max_pose_gap)
    return placed.points, placed.trajectory, placed.used, placed.skipped


@dataclass(frozen=True, slots=True, eq=False)
class PlacedScans:
    """A log's scans in the ``field`` frame (see :func:`place_scans`).

    Attributes
    ----------
    points : ndarray, shape (N, 2)
        Every placed point, ``field`` frame, metres.
    ranges : ndarray, shape (N,)
        Each point's distance from the robot that saw it, metres.
    views : ndarray, shape (N, 2)
        Unit vectors from the robot to each point, ``field`` frame.
    scan_index : ndarray of int, shape (N,)
        Which placed scan (0, 1, ...) each point belongs to.
    beam_step : float
        The angle between neighbouring beams, radians, from the scans themselves
        (:func:`fusion.mapbuild.grow.beam_step`, the median over up to 50 scans).
    trajectory : ndarray, shape (K, 3)
        The trusted poses, ``field`` frame, in time order.
    used, skipped : int
        Scans placed, and scans with no trusted pose near enough in time.
    """

    points: FloatArray
    ranges: FloatArray
    views: FloatArray
    scan_index: NDArray[np.int64]
    beam_step: float
    trajectory: FloatArray
    used: int
    skipped: int


def place_scans(
    records: Iterable[Record],
    pose_source: Literal["ground_truth", "odometry"] = "ground_truth",
    max_range: float | None = None,
    max_pose_gap: float = 0.25,
) -> PlacedScans:
    """As :func:`scan_points`, with each point's range, its scan and the beam step."""
    scans: list[RangePointsRecord] = []
    pose_t: list[float] = []
    poses: list[list[float]] = []
    kind = GroundTruthRecord if pose_source == "ground_truth" else OdometryRecord
    for r in records:
        if isinstance(r, RangePointsRecord):
            scans.append(r)
        elif isinstance(r, kind):
            pose_t.append(r.t)
            poses.append(r.pose.to_list())
    T = np.asarray(pose_t, dtype=np.float64)
    P = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    order = np.argsort(T, kind="stable")
    T, P = T[order], P[order]
    chunks: list[FloatArray] = []
    ranges: list[FloatArray] = []
    views: list[FloatArray] = []
    steps: list[float] = []
    used = skipped = 0
    for s in scans:
        pose = _pose_at(T, P, s.t, max_pose_gap)
        if pose is None:
            skipped += 1
            continue
        pts = s.points
        dist = np.hypot(pts[:, 0], pts[:, 1]) if len(pts) else np.zeros(0)
        if max_range is not None and len(pts):
            keep = dist <= max_range
            pts, dist = pts[keep], dist[keep]
        if len(steps) < 50 and len(pts) > 10:
            steps.append(beam_step(np.arctan2(pts[:, 1], pts[:, 0])))
        field_pts = transform_points(pose, pts)
        chunks.append(field_pts)
        ranges.append(dist)
        views.append((field_pts - pose[None, 0:2]) / np.maximum(dist, 1e-9)[:, None])
        used += 1
    pts_all = np.vstack(chunks) if chunks else np.zeros((0, 2))
    r_all = np.concatenate(ranges) if ranges else np.zeros(0)
    v_all = np.vstack(views) if views else np.zeros((0, 2))
    idx = np.repeat(np.arange(len(chunks)), [len(c) for c in chunks]).astype(np.int64)
    step = float(np.median(steps)) if steps else math.radians(1.0)
    return PlacedScans(pts_all, r_all, v_all, idx, step, P, used, skipped)


def _pose_at(T: FloatArray, P: FloatArray, t: float, gap: float) -> FloatArray | None:
    """Trusted pose at time ``t`` (``field`` frame), shape (3,), or None."""
    if len(T) == 0:
        return None
    k = int(np.searchsorted(T, t))
    if k < len(T) and T[k] == t:
        return np.asarray(P[k], dtype=np.float64)
    if k == 0 or k == len(T):
        return None
    t0, t1 = T[k - 1], T[k]
    if t - t0 > gap or t1 - t > gap:
        return None
    a = (t - t0) / (t1 - t0)
    p0, p1 = P[k - 1], P[k]
    dth = float(wrap_angle_array(p1[2] - p0[2]))
    return np.array([p0[0] + a * (p1[0] - p0[0]), p0[1] + a * (p1[1] - p0[1]), p0[2] + a * dth])
