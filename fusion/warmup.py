"""Synthetic cycles for :meth:`fusion.engine.Engine.warmup`: a robot standing on the map.

The compiled kernels (numba) are loaded from their cache, or compiled, on their first
call in a process with each type signature; Python modules that the localizers import on
first use are imported then too. A control loop wants that cost before its first real
cycle, so the engine steps through these cycles first. They are made from the map alone,
whatever the robot: a pose at the centre of the map's extent, the map's segments within
:data:`VIEW_RANGE_M` of it seen from there as range points (every direction, no
occlusion: a 360-degree laser sees them so, a camera a part of them), the map's
landmarks within :data:`LANDMARK_RANGE_M` as landmark observations (with their ids and
colours) and the compass heading. Stepped with the pose known, they run the localizers'
tracking; stepped with it unknown, the global matching of the active mode.

The scans come in the variants a robot gives, one cycle each, in turn: more and fewer
than 256 points, and read-only (as the log readers make them) or writable arrays (as user
code often passes them). The kernels see each in one form (:mod:`localizers.hough._kernel_args`),
so every variant runs the same compiled code; tests/engine/test_engine_loop.py checks that.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fusion.geometry import inverse, transform_points, wrap_angle
from fusion.types import (
    CompassRecord,
    Cycle,
    FieldMap,
    FloatArray,
    LandmarkObservation,
    LandmarksRecord,
    OdometryRecord,
    Pose,
    RangePointsRecord,
    Record,
)

__all__ = ["LANDMARK_RANGE_M", "MAX_POINTS", "VIEW_RANGE_M", "WarmupCycles", "warmup_cycles"]

VIEW_RANGE_M = 4.0
"""Segments are seen up to this far (further ones too when too few points are nearer)."""

VARIANTS = 4
"""Scan variants (see the module's docstring): ``warmup_cycles(count=VARIANTS)`` has each."""

LANDMARK_RANGE_M = 6.0
"""Landmarks are seen up to this far."""

MAX_POINTS = 360
"""The points are thinned evenly to at most this many (a scan's size); the smaller
variant has half of them."""

_SPACING_M = 0.01
_MIN_POINTS = 400
_PERIOD_S = 0.033


@dataclass(frozen=True, slots=True)
class WarmupCycles:
    """What the engine steps through in :meth:`~fusion.engine.Engine.warmup`.

    Attributes
    ----------
    pose : Pose
        Where the robot stands (``field`` frame).
    cycles : tuple of Cycle
        The same scene again and again at :data:`_PERIOD_S` intervals, the robot still
        (odometry at the origin of the ``odom`` frame).
    """

    pose: Pose
    cycles: tuple[Cycle, ...]


def _view_points(field_map: FieldMap, pose: FloatArray) -> FloatArray:
    """Points along the segments near ``pose``, thinned to :data:`MAX_POINTS`, robot frame."""
    parts = []
    for start, end in zip(field_map.seg_start, field_map.seg_end, strict=True):
        n = max(2, math.ceil(float(np.hypot(*(end - start))) / _SPACING_M) + 1)
        s = np.linspace(0.0, 1.0, n)[:, None]
        parts.append(start + s * (end - start))
    pts = np.vstack(parts) if parts else np.zeros((0, 2))
    dist = np.hypot(pts[:, 0] - pose[0], pts[:, 1] - pose[1])
    near = pts[dist <= VIEW_RANGE_M]
    if len(near) < _MIN_POINTS:
        near = pts[np.argsort(dist, kind="stable")[: _MIN_POINTS * 4]]
    if len(near) > MAX_POINTS:
        near = near[:: math.ceil(len(near) / MAX_POINTS)]
    return np.ascontiguousarray(transform_points(inverse(pose), near), dtype=np.float64)


def _variant(points: FloatArray, k: int) -> FloatArray:
    """Scan variant ``k``: every other point or all of them (the first cycle of a global
    search, whose window holds one scan, gets the smaller); read-only or writable."""
    out = np.ascontiguousarray(points[::2] if k % 2 == 0 else points).copy()
    out.flags.writeable = (k // 2) % 2 == 1
    return out


def _observations(field_map: FieldMap, pose: FloatArray) -> tuple[LandmarkObservation, ...]:
    obs = []
    for lm in field_map.landmarks:
        dx, dy = lm.position[0] - pose[0], lm.position[1] - pose[1]
        rng = math.hypot(dx, dy)
        if 0.0 < rng <= LANDMARK_RANGE_M:
            bearing = math.atan2(dy, dx) - float(pose[2])
            bearing = wrap_angle(bearing)
            obs.append(LandmarkObservation(lm.kind, bearing, rng, lm.id, lm.color, lm.shape))
    return tuple(obs)


def warmup_cycles(field_map: FieldMap, count: int = VARIANTS) -> WarmupCycles:
    """``count`` cycles of a robot standing at the centre of ``field_map``'s extent, the
    scan variants in turn.

    Raises
    ------
    ValueError
        For ``count < 1``.
    """
    if count < 1:
        raise ValueError(f"count: expected at least 1 cycle, got {count}")
    ends = np.vstack([field_map.seg_start.reshape(-1, 2), field_map.lm_position.reshape(-1, 2)])
    centre = 0.5 * (ends.min(axis=0) + ends.max(axis=0)) if len(ends) else np.zeros(2)
    pose = np.array([centre[0], centre[1], 0.0])
    points = _view_points(field_map, pose)
    observations = _observations(field_map, pose)
    cycles = []
    for k in range(count):
        t = k * _PERIOD_S
        records: list[Record] = [CompassRecord(t, float(pose[2])),
                                 RangePointsRecord(t, _variant(points, k))]
        if observations:
            records.append(LandmarksRecord(t, observations))
        cycles.append(Cycle(t, OdometryRecord(t, Pose(0.0, 0.0, 0.0)), tuple(records), (), k))
    return WarmupCycles(Pose.from_array(pose), tuple(cycles))
