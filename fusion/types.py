"""Core value types: poses, covariances, estimates, map elements, log records, reports.

This module is the bottom layer of the project: ``localizers``, ``rules`` and the
``fusion`` engine all import it, and it imports nothing of theirs. Everything here is a
frozen dataclass holding floats, strings, tuples and numpy arrays; validation of outside
input happens before these are built (see :mod:`fusion.maps` and :mod:`fusion.logio`).

Units and frames (REP-103 / REP-105): metres, radians, seconds; angles counter-clockwise
in ``(-pi, pi]``. ``field`` is the map frame, ``base`` the robot frame (x forward,
y left), ``odom`` the frame in which the robot's own odometry integrates.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from math import isfinite
from typing import Any, Literal, TypeAlias, TypeVar

import numpy as np
from numpy.typing import NDArray

from fusion.geometry import wrap_angle

__all__ = [
    "BoolArray",
    "CompassRecord",
    "Constraint",
    "ContextRecord",
    "ContextValue",
    "Cycle",
    "Estimate",
    "EventRecord",
    "FieldMap",
    "FloatArray",
    "GroundTruthRecord",
    "ImageRecord",
    "InitialPoseRecord",
    "IntArray",
    "Landmark",
    "LandmarkKind",
    "LandmarkObservation",
    "LandmarksRecord",
    "Mode",
    "OdometryRecord",
    "Pose",
    "RangePointsRecord",
    "Record",
    "Report",
    "ReportStatus",
    "Segment",
    "SegmentKind",
    "as_covariance",
    "finite_array",
    "finite_state",
    "read_only",
]

FloatArray: TypeAlias = NDArray[np.float64]
IntArray: TypeAlias = NDArray[np.intp]
"""Indices (numpy's index type)."""
BoolArray: TypeAlias = NDArray[np.bool_]
SegmentKind: TypeAlias = Literal["wall", "line"]
LandmarkKind: TypeAlias = Literal["goal_post", "corner"]
ContextValue: TypeAlias = bool | int | float | str | None


# --------------------------------------------------------------------------- poses


@dataclass(frozen=True, slots=True)
class Pose:
    """A planar pose ``(x, y, theta)``.

    Attributes
    ----------
    x, y : float
        Position in metres, in the frame the pose is expressed in (stated by its user:
        ``field`` for estimates and ground truth, ``odom`` for odometry records).
    theta : float
        Heading in radians, counter-clockwise from the frame's x axis, in ``(-pi, pi]``.
        The constructor wraps it.

    Raises
    ------
    ValueError
        When a component is NaN or infinite (``Pose.x: not a finite number (nan)``).
    """

    x: float
    y: float
    theta: float

    def __post_init__(self) -> None:
        x, y, theta = float(self.x), float(self.y), float(self.theta)
        if not (isfinite(x) and isfinite(y) and isfinite(theta)):
            for name, v in (("x", x), ("y", y), ("theta", theta)):
                _finite("Pose", name, v)
        object.__setattr__(self, "x", x)
        object.__setattr__(self, "y", y)
        object.__setattr__(self, "theta", wrap_angle(theta))

    @classmethod
    def from_array(cls, a: FloatArray | list[float] | tuple[float, ...]) -> Pose:
        """Build from a sequence ``[x, y, theta]`` (metres, radians), shape (3,)."""
        if type(a) is np.ndarray:
            x, y, theta = a.tolist()  # the same floats as float(a[i]), in one call
            return cls(x, y, theta)
        return cls(float(a[0]), float(a[1]), float(a[2]))

    def to_array(self) -> FloatArray:
        """The pose as a float64 array ``[x, y, theta]``, shape (3,)."""
        return np.array([self.x, self.y, self.theta], dtype=np.float64)

    def to_list(self) -> list[float]:
        """The pose as ``[x, y, theta]`` (JSON-ready)."""
        return [self.x, self.y, self.theta]

    def is_finite(self) -> bool:
        """True when all three components are finite (always, as the constructor checks)."""
        return math.isfinite(self.x) and math.isfinite(self.y) and math.isfinite(self.theta)


def finite_array(a: NDArray[Any]) -> bool:
    """True when every entry of the numeric array ``a`` (any shape) is finite.

    On plain floats (``math.isfinite`` over ``a.ravel().tolist()``): a few times cheaper
    than ``np.all(np.isfinite(a))`` on the handful of values of a pose or a 3 x 3
    covariance, checked every cycle.
    """
    return all(map(math.isfinite, a.ravel().tolist()))


def finite_state(pose: FloatArray, cov: FloatArray) -> bool:
    """True when every entry of ``pose`` (3,) and ``cov`` (3, 3) is finite (see
    :func:`finite_array`)."""
    return finite_array(pose) and finite_array(cov)


_A = TypeVar("_A", bound=NDArray[Any])


def read_only(a: _A) -> _A:
    """``a`` itself, made read-only (in place): for arrays shared by every report or
    record, which no consumer may change. Returns its argument, for use in expressions."""
    a.flags.writeable = False
    return a


def as_covariance(cov: FloatArray | list[list[float]]) -> FloatArray:
    """Check and copy a 3x3 pose covariance over ``(x, y, theta)``.

    Parameters
    ----------
    cov : array_like, shape (3, 3)
        Covariance in m^2 (x, y), rad^2 (theta) and m*rad (cross terms), row-major.

    Returns
    -------
    ndarray, shape (3, 3)
        A read-only float64 copy, symmetrized as ``(cov + cov.T) / 2``.

    Raises
    ------
    ValueError
        If the shape is not (3, 3), an entry is not finite, or a diagonal entry is negative.
    """
    a = np.array(cov, dtype=np.float64)
    if a.shape != (3, 3):
        raise ValueError(f"covariance must be 3x3, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError("covariance has non-finite entries")
    if np.any(np.diag(a) < 0.0):
        raise ValueError("covariance has a negative variance on its diagonal")
    a = 0.5 * (a + a.T)
    a.flags.writeable = False
    return a


class Mode(StrEnum):
    """The strategy of one cycle, as written in the estimates file's ``mode``."""

    PASSIVE = "passive"
    """Continuous correction alongside odometry."""
    ACTIVE = "active"
    """The past is not trusted; the pose is being found globally."""
    HOLD = "hold"
    """Dead reckoning only: no absolute fix is applied."""


@dataclass(frozen=True, slots=True, eq=False)
class Estimate:
    """The engine's output for one control cycle.

    Attributes
    ----------
    t : float
        Time of the cycle, seconds (the odometry record's ``t``).
    pose : Pose
        Estimated robot pose in the ``field`` frame.
    cov : ndarray, shape (3, 3)
        Covariance of ``pose`` over (x, y, theta); m^2, rad^2.
    mode : Mode
        The strategy of this cycle.
    applied : tuple of str
        Names of the localizers whose results changed the estimate this cycle.
    rules : tuple of str
        Names of the rules that fired this cycle.
    extra : Mapping
        Further JSON-ready keys for the estimates file (for example ``request``, the
        behaviour the engine asks of the robot). Never overrides the keys above.
    """

    t: float
    pose: Pose
    cov: FloatArray
    mode: Mode = Mode.PASSIVE
    applied: tuple[str, ...] = ()
    rules: tuple[str, ...] = ()
    extra: Mapping[str, object] = field(default_factory=dict)


# --------------------------------------------------------------------------- the map


@dataclass(frozen=True, slots=True)
class Segment:
    """A straight segment of the reference map, in the ``field`` frame.

    Attributes
    ----------
    id : str
        Unique within the map.
    kind : {"wall", "line"}
        ``wall`` blocks sight (a board, a wall); ``line`` is drawn on the ground.
    start, end : tuple of float
        End points ``(x, y)`` in metres; distinct.
    see_through : bool
        For a ``wall``: the range sensor's beams were seen to pass it (a moving obstacle,
        a door, glass; a built map marks these, :mod:`fusion.mapbuild.seethrough`). Its
        points are matched as a wall's, but it is not taken to block sight.
    """

    id: str
    kind: SegmentKind
    start: tuple[float, float]
    end: tuple[float, float]
    see_through: bool = False

    @property
    def length(self) -> float:
        """Length in metres."""
        return math.hypot(self.end[0] - self.start[0], self.end[1] - self.start[1])


@dataclass(frozen=True, slots=True)
class Landmark:
    """A point landmark of the reference map, in the ``field`` frame.

    Attributes
    ----------
    id : str
        Unique within the map.
    kind : {"goal_post", "corner"}
        What it is.
    position : tuple of float
        ``(x, y)`` in metres.
    color : str or None
        Colour when it tells landmarks apart (goal posts: ``blue``, ``yellow``...).
    shape : str or None
        For corners: ``L``, ``T`` or ``X`` (the line intersection type), when known.
    """

    id: str
    kind: LandmarkKind
    position: tuple[float, float]
    color: str | None = None
    shape: str | None = None


@dataclass(frozen=True, slots=True, eq=False)
class FieldMap:
    """The reference map: segments and landmarks in the ``field`` frame.

    The array attributes are built once, so the per-cycle code never loops over segments
    in Python.

    Attributes
    ----------
    name : str
        Free text.
    segments : tuple of Segment
    landmarks : tuple of Landmark
    seg_start, seg_end : ndarray, shape (M, 2)
        End points of the ``M`` segments, metres, in ``segments`` order.
    seg_is_wall : ndarray of bool, shape (M,)
        True where the segment is a ``wall``.
    seg_blocks_sight : ndarray of bool, shape (M,)
        True where the segment is a ``wall`` not marked ``see_through``.
    lm_position : ndarray, shape (L, 2)
        Landmark positions, metres, in ``landmarks`` order.
    """

    name: str
    segments: tuple[Segment, ...]
    landmarks: tuple[Landmark, ...] = ()
    seg_start: FloatArray = field(init=False, repr=False)
    seg_end: FloatArray = field(init=False, repr=False)
    seg_is_wall: NDArray[np.bool_] = field(init=False, repr=False)
    seg_blocks_sight: NDArray[np.bool_] = field(init=False, repr=False)
    lm_position: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        starts = np.array([s.start for s in self.segments], dtype=np.float64).reshape(-1, 2)
        ends = np.array([s.end for s in self.segments], dtype=np.float64).reshape(-1, 2)
        walls = np.array([s.kind == "wall" for s in self.segments], dtype=bool)
        blocks = walls & ~np.array([s.see_through for s in self.segments], dtype=bool)
        lms = np.array([lm.position for lm in self.landmarks], dtype=np.float64).reshape(-1, 2)
        for arr in (starts, ends, walls, blocks, lms):
            arr.flags.writeable = False
        object.__setattr__(self, "seg_start", starts)
        object.__setattr__(self, "seg_end", ends)
        object.__setattr__(self, "seg_is_wall", walls)
        object.__setattr__(self, "seg_blocks_sight", blocks)
        object.__setattr__(self, "lm_position", lms)

    def bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` of every segment end and landmark, metres."""
        pts = np.vstack([self.seg_start, self.seg_end, self.lm_position])
        if len(pts) == 0:
            return (0.0, 0.0, 0.0, 0.0)
        lo = pts.min(axis=0)
        hi = pts.max(axis=0)
        return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))


# --------------------------------------------------------------------------- log records
#
# Every record checks its numbers on construction: a NaN or an infinity is a ValueError
# naming the field (``OdometryRecord.t: not a finite number (nan)``), so nothing built
# through the API can carry one into the engine. The reader (fusion.logio) never builds a
# record from such a line: it skips the line with a warning.


def _finite(owner: str, name: str, value: float) -> None:
    if not isfinite(value):
        raise ValueError(f"{owner}.{name}: not a finite number ({value!r})")


def _finite_opt(owner: str, name: str, value: float | None) -> None:
    if value is not None and not isfinite(value):
        raise ValueError(f"{owner}.{name}: not a finite number ({value!r})")


def _finite_values(owner: str, values: Mapping[str, ContextValue]) -> None:
    for key, v in values.items():
        if type(v) is float and not isfinite(v):
            raise ValueError(f"{owner}.values[{key!r}]: not a finite number ({v!r})")


@dataclass(frozen=True, slots=True, eq=False)
class InitialPoseRecord:
    """``initial_pose``: where the robot starts, ``field`` frame.

    ``cov`` (3x3, m^2/rad^2) is None when the log gives none. ``line`` is the record's
    1-based line in its log file (0 when it did not come from a file).
    """

    t: float
    pose: Pose
    cov: FloatArray | None = None
    line: int = 0
    type: Literal["initial_pose"] = "initial_pose"

    def __post_init__(self) -> None:
        _finite("InitialPoseRecord", "t", self.t)
        if self.cov is not None and not finite_array(np.asarray(self.cov, dtype=np.float64)):
            raise ValueError("InitialPoseRecord.cov: not finite")


@dataclass(frozen=True, slots=True)
class OdometryRecord:
    """``odometry``: the robot's cumulative odometry pose, ``odom`` frame. One per cycle."""

    t: float
    pose: Pose
    line: int = 0
    type: Literal["odometry"] = "odometry"

    def __post_init__(self) -> None:
        _finite("OdometryRecord", "t", self.t)


@dataclass(frozen=True, slots=True)
class CompassRecord:
    """``compass``: absolute heading of the robot in the ``field`` frame, radians.

    ``field_strength`` is the optional magnitude of the measured magnetic field (any unit
    the robot's compass uses, consistent within a log), when the log gives it.
    """

    t: float
    heading: float
    field_strength: float | None = None
    line: int = 0
    type: Literal["compass"] = "compass"

    def __post_init__(self) -> None:
        _finite("CompassRecord", "t", self.t)
        _finite("CompassRecord", "heading", self.heading)
        _finite_opt("CompassRecord", "field_strength", self.field_strength)


@dataclass(frozen=True, slots=True, eq=False)
class RangePointsRecord:
    """``range_points``: points on surfaces seen by a range sensor, ``base`` frame.

    ``points`` has shape (N, 2), metres, read-only; ``N`` may be 0.
    """

    t: float
    points: FloatArray
    line: int = 0
    type: Literal["range_points"] = "range_points"

    def __post_init__(self) -> None:
        _finite("RangePointsRecord", "t", self.t)
        if not np.isfinite(self.points).all():
            raise ValueError("RangePointsRecord.points: not finite")


@dataclass(frozen=True, slots=True)
class LandmarkObservation:
    """One landmark seen by the robot, ``base`` frame.

    Attributes
    ----------
    kind : {"goal_post", "corner"}
    bearing : float
        Radians, counter-clockwise from the robot's x axis.
    range : float or None
        Metres, when the sensor measures it.
    id : str or None
        The map landmark's id, when the sensor knows which one it is.
    color : str or None
        Its colour, when seen.
    shape : str or None
        For corners, ``L``/``T``/``X`` when seen.
    """

    kind: LandmarkKind
    bearing: float
    range: float | None = None
    id: str | None = None
    color: str | None = None
    shape: str | None = None

    def __post_init__(self) -> None:
        _finite("LandmarkObservation", "bearing", self.bearing)
        _finite_opt("LandmarkObservation", "range", self.range)


@dataclass(frozen=True, slots=True)
class LandmarksRecord:
    """``landmarks``: the landmarks seen at time ``t``."""

    t: float
    observations: tuple[LandmarkObservation, ...]
    line: int = 0
    type: Literal["landmarks"] = "landmarks"

    def __post_init__(self) -> None:
        _finite("LandmarksRecord", "t", self.t)


@dataclass(frozen=True, slots=True, eq=False)
class ContextRecord:
    """``context``: facts about the situation for the rules; each holds until changed."""

    t: float
    values: Mapping[str, ContextValue]
    line: int = 0
    type: Literal["context"] = "context"

    def __post_init__(self) -> None:
        _finite("ContextRecord", "t", self.t)
        _finite_values("ContextRecord", self.values)


@dataclass(frozen=True, slots=True)
class GroundTruthRecord:
    """``ground_truth``: the true pose, ``field`` frame. For evaluation only."""

    t: float
    pose: Pose
    line: int = 0
    type: Literal["ground_truth"] = "ground_truth"

    def __post_init__(self) -> None:
        _finite("GroundTruthRecord", "t", self.t)


@dataclass(frozen=True, slots=True)
class ImageRecord:
    """``image``: a camera image for the vision range sensor.

    ``path`` is as written in the log: relative paths are relative to the log's folder.
    """

    t: float
    path: str
    line: int = 0
    type: Literal["image"] = "image"

    def __post_init__(self) -> None:
        _finite("ImageRecord", "t", self.t)


@dataclass(frozen=True, slots=True, eq=False)
class EventRecord:
    """``event``: something that happened to the robot, for evaluation only (the engine
    never reads it, like ``ground_truth``).

    ``kind`` is ``crash``, ``kidnap``, ``kick_restart`` or another word a simulator or a
    logger uses; ``values`` holds JSON scalars that describe it (e.g. ``flagged``).
    """

    t: float
    kind: str
    values: Mapping[str, ContextValue] = field(default_factory=dict)
    line: int = 0
    type: Literal["event"] = "event"

    def __post_init__(self) -> None:
        _finite("EventRecord", "t", self.t)
        _finite_values("EventRecord", self.values)


Record: TypeAlias = (
    InitialPoseRecord
    | OdometryRecord
    | CompassRecord
    | RangePointsRecord
    | LandmarksRecord
    | ContextRecord
    | GroundTruthRecord
    | ImageRecord
    | EventRecord
)


_RECORD_TYPES: frozenset[type] = frozenset({
    InitialPoseRecord, OdometryRecord, CompassRecord, RangePointsRecord, LandmarksRecord,
    ContextRecord, GroundTruthRecord, ImageRecord, EventRecord,
})


@dataclass(frozen=True, slots=True)
class Cycle:
    """One control cycle: an odometry record and the records that belong to it.

    Attributes
    ----------
    t : float
        The cycle's time, seconds (its odometry record's ``t``).
    odometry : OdometryRecord
        The record that makes the cycle.
    records : tuple of Record
        Every other record of the cycle in time order (file order among equal times):
        those stamped after the previous cycle and up to ``t``, and those stamped exactly
        ``t`` wherever they stand in the file. Never another odometry record.
    late : tuple of Record
        Records stamped before the previous cycle that arrived after it. The reader hands
        them over so the engine can decide (see docs/formats.md); they are counted.
    index : int
        0-based number of the cycle in its log.
    """

    t: float
    odometry: OdometryRecord
    records: tuple[Record, ...] = ()
    late: tuple[Record, ...] = ()
    index: int = 0

    def __post_init__(self) -> None:
        _finite("Cycle", "t", self.t)
        if type(self.odometry) is not OdometryRecord:
            raise TypeError(f"Cycle.odometry: not an OdometryRecord "
                            f"({type(self.odometry).__name__})")
        for name, recs in (("records", self.records), ("late", self.late)):
            for r in recs:
                if type(r) not in _RECORD_TYPES:
                    raise TypeError(f"Cycle.{name}: not a log record ({type(r).__name__})")


# --------------------------------------------------------------------------- reports


class ReportStatus(StrEnum):
    """What a localizer's report holds."""

    POSE = "pose"
    """A full pose (x, y, theta) with covariance."""
    PARTIAL = "partial"
    """A constraint on some directions only (heading only, the normal of a line...)."""
    NONE = "none"
    """No result this cycle (no data, not enough data, degenerate geometry...)."""


@dataclass(frozen=True, slots=True, eq=False)
class Constraint:
    """A linear(ized) measurement of the robot's pose in the ``field`` frame.

    ``z = H @ [x, y, theta] + v`` with ``v ~ N(0, R)``. A full pose has ``H = I``; a heading
    has ``H = [[0, 0, 1]]``; a line seen along its normal ``n`` has ``H = [[nx, ny, 0]]``.

    Attributes
    ----------
    H : ndarray, shape (k, 3)
        Measurement matrix, ``1 <= k <= 3``.
    z : ndarray, shape (k,)
        Measured values (metres or radians by row).
    R : ndarray, shape (k, k)
        Measurement covariance.
    angular : ndarray of bool, shape (k,)
        Rows that are angles: their residuals are wrapped to ``(-pi, pi]``.
    """

    H: FloatArray
    z: FloatArray
    R: FloatArray
    angular: NDArray[np.bool_]


QualityValue: TypeAlias = bool | int | float | str | None


@dataclass(frozen=True, slots=True)
class MatchEvidence:
    """What a map matcher found in a cycle's data, for the engine (whether the data
    contradict the estimate, how well a hypothesis is supported) and ``fusion locate``.

    The same counts are among the report's ``quality`` figures for the rules; the engine
    reads these typed fields instead.

    Attributes
    ----------
    points : int
        The data points used (range points in range).
    found : int
        The structures found in them (the Hough localizer's lines).
    matched : int
        How many of those matched the map.
    inliers : int
        The points on the matched structures.
    inconsistent : bool
        The localizer judges its data to contradict the prior (the engine counts it as a
        contradiction however many structures matched).
    """

    points: int
    found: int = 0
    matched: int = 0
    inliers: int = 0
    inconsistent: bool = False

    @property
    def contradicts(self) -> bool:
        """Structure found (two or more) of which nothing matched the map, or the
        localizer's own judgement (:attr:`inconsistent`)."""
        return self.inconsistent or (self.found >= 2 and self.matched == 0)

    @property
    def inlier_share(self) -> float | None:
        """:attr:`inliers` over :attr:`points` (None without points)."""
        return self.inliers / self.points if self.points > 0 else None


@dataclass(frozen=True, slots=True, eq=False)
class Report:
    """A localizer's result for one cycle, for the rules and the merge.

    Attributes
    ----------
    source : str
        The localizer's name (as in the robot configuration), e.g. ``hough``.
    t : float
        The cycle's time, seconds.
    status : ReportStatus
        What the report holds.
    pose : Pose or None
        For ``POSE``: the robot's pose in the ``field`` frame. For ``PARTIAL``: the prior
        corrected along the observed directions only (the others left as they were).
    cov : ndarray, shape (3, 3), or None
        Covariance of ``pose``; for ``PARTIAL``, large (1e6) on unobserved directions.
    constraint : Constraint or None
        The same result as a measurement, for the EKF and the merge methods.
    quality : Mapping
        Named figures the rules can read (``lines``, ``inliers``, ``residual_m``,
        ``correction_m``, ``disturbed``...). Documented per localizer in docs/localizers.md.
    reason : str
        Why there is no result, or what the partial result lacks; empty otherwise.
    candidates : tuple of (Pose, float)
        In global mode: ranked pose candidates with their scores, best first.
    explained : float or None
        The fraction (0 to 1) of the cycle's range points that the map explains near the
        estimate (for the Hough localizer: within a few cm of a map segment, at the prior
        or at the reported pose, whichever explains more); None when not measured. Read
        by the rules as ``<source>.explained``: when it collapses, the estimate and the
        scans disagree (a displacement odometry missed, a wrong track).
    evidence : MatchEvidence or None
        What a map matcher found (points, structures, matched, inliers); None from a
        localizer that matches no structure (odometry, compass).
    """

    source: str
    t: float
    status: ReportStatus
    pose: Pose | None = None
    cov: FloatArray | None = None
    constraint: Constraint | None = None
    quality: Mapping[str, QualityValue] = field(default_factory=dict)
    reason: str = ""
    candidates: tuple[tuple[Pose, float], ...] = ()
    explained: float | None = None
    evidence: MatchEvidence | None = None

    @property
    def valid(self) -> bool:
        """True when the report holds a pose or a partial constraint."""
        return self.status is not ReportStatus.NONE
