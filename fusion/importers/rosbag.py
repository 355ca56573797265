"""ROS bags (ROS 2 sqlite3 or MCAP, and ROS 1 ``.bag``) to records of the project's log format.

Read with the pure-Python ``rosbags`` library: no ROS installation is needed. Messages
are deserialized with the bag's own message definitions, falling back on the ROS 2
Humble standard types.

========================================  =================  ==================================
topic type                                option             record
========================================  =================  ==================================
``nav_msgs/msg/Odometry``                 ``odom``           ``odometry`` (``pose.pose``, odom)
``sensor_msgs/msg/LaserScan``             ``scan``           ``range_points`` (robot frame)
``geometry_msgs/msg/PoseStamped``         ``truth``          ``ground_truth`` (map frame)
(also ``PoseWithCovarianceStamped``,
``nav_msgs/msg/Odometry``)
``sensor_msgs/msg/Imu``                   ``compass``        ``compass``: yaw of ``orientation``
``sensor_msgs/msg/MagneticField``         ``compass``        ``compass``: see below
========================================  =================  ==================================

Conventions, stated once:

- **Time.** A record takes its message's ``header.stamp`` (the time the data were
  measured), or the bag's receive time when the stamp is zero or ``stamp="bag"``. The
  stamps of different topics are not in bag order: records within ``reorder_window``
  seconds are put back in time order, earlier ones are skipped and counted.
- **Scans.** Beam ``i`` lies at ``angle_min + i * angle_increment`` in the laser frame;
  a reading is kept when finite and ``range_min <= r < range_max`` (drivers that clamp
  no-returns to ``range_max`` are thereby handled too). The laser frame is placed in the
  robot frame by ``laser_pose`` (the bag's ``/tf_static`` is not read).
- **Heading from an IMU**: the yaw of its orientation quaternion, taken to be in the map
  frame, plus ``heading_offset``.
- **Heading from a magnetometer** (``MagneticField``, robot frame, REP-103 axes): the
  horizontal field points to magnetic north, seen from the robot at ``atan2(my, mx)``;
  the robot's heading with respect to magnetic north is therefore ``atan2(-my, mx)``,
  and in the map frame ``atan2(-my, mx) + heading_offset``, where ``heading_offset`` is
  the direction of magnetic north in the map frame (``pi/2`` for an ENU map whose y axis
  points north). ``field_strength`` is the norm of the whole field vector (tesla).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from fusion.errors import InputError
from fusion.geometry import transform_points, wrap_angle
from fusion.importers.common import ImportStats, ReorderBuffer
from fusion.types import (
    CompassRecord,
    ContextRecord,
    GroundTruthRecord,
    OdometryRecord,
    Pose,
    RangePointsRecord,
    Record,
)

__all__ = ["RosbagOptions", "RosbagReader", "quaternion_yaw", "read_rosbag"]

ODOMETRY = "nav_msgs/msg/Odometry"
LASER_SCAN = "sensor_msgs/msg/LaserScan"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POSE_COV_STAMPED = "geometry_msgs/msg/PoseWithCovarianceStamped"
IMU = "sensor_msgs/msg/Imu"
MAGNETIC_FIELD = "sensor_msgs/msg/MagneticField"

_ACCEPTED: dict[str, tuple[str, ...]] = {
    "odom": (ODOMETRY,),
    "scan": (LASER_SCAN,),
    "truth": (POSE_STAMPED, POSE_COV_STAMPED, ODOMETRY),
    "compass": (IMU, MAGNETIC_FIELD),
}


def quaternion_yaw(x: float, y: float, z: float, w: float) -> float:
    """Yaw (rotation about z) of a unit quaternion, radians in ``(-pi, pi]``.

    The ZYX Euler yaw ``atan2(2 (w z + x y), w^2 + x^2 - y^2 - z^2)`` (equal to
    ``atan2(2 (w z + x y), 1 - 2 (y^2 + z^2))`` for a unit quaternion); a quaternion that is
    not normalized gives the same yaw.
    """
    return wrap_angle(math.atan2(2.0 * (w * z + x * y), w * w + x * x - y * y - z * z))


@dataclass(frozen=True, slots=True)
class RosbagOptions:
    """Which topics to read and how.

    Attributes
    ----------
    odom, scan, truth, compass : str or None
        Topic names (None: not read). At least one must be given.
    laser_pose : tuple of float
        Pose of the laser in the robot frame ``(x, y, theta)``, metres and radians.
    heading_offset : float
        Radians added to every compass heading (see the module docs).
    stamp : {"header", "bag"}
        Which time a record takes.
    reorder_window : float
        Seconds of reordering (see the module docs).
    """

    odom: str | None = None
    scan: str | None = None
    truth: str | None = None
    compass: str | None = None
    laser_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    heading_offset: float = 0.0
    stamp: Literal["header", "bag"] = "header"
    reorder_window: float = 1.0


class RosbagReader:
    """Iterate over the records converted from a bag, counting what is skipped.

    Parameters
    ----------
    path : str or Path
        A ROS 2 bag folder (``metadata.yaml`` with ``.db3`` or ``.mcap`` files), or a ROS 1
        ``.bag`` file.
    options : RosbagOptions

    Attributes
    ----------
    stats : ImportStats
        Complete when the iteration ends; ``malformed`` names messages as ``bag:#N``
        (``N`` the message's 1-based index among those read).

    Raises
    ------
    InputError
        When iteration starts: the bag is missing or unreadable, no topic is asked for, a
        topic is not in the bag (the message lists the bag's topics) or has a type its
        option cannot read.
    """

    def __init__(self, path: str | Path, options: RosbagOptions) -> None:
        self.path = Path(path)
        self.name = str(path)
        self.options = options
        self.stats = ImportStats(self.name)

    def _topics(self) -> dict[str, str]:
        o = self.options
        wanted = {"odom": o.odom, "scan": o.scan, "truth": o.truth, "compass": o.compass}
        out = {k: v for k, v in wanted.items() if v is not None}
        if not out:
            raise InputError.single(
                self.name, 0, 0, "(options)",
                "no topic to read: give at least one of --odom, --scan, --truth, --compass",
            )
        return out

    def __iter__(self) -> Iterator[Record]:
        from rosbags.highlevel import AnyReader, AnyReaderError
        from rosbags.typesys import Stores, get_typestore

        self.stats = ImportStats(self.name)
        wanted = self._topics()
        if not self.path.exists():
            raise InputError.single(self.name, 0, 0, "(file)", "no such file or folder")
        try:
            reader = AnyReader([self.path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
            reader.open()
        except (AnyReaderError, OSError) as exc:
            raise InputError.single(
                self.name, 0, 0, "(file)", f"cannot open as a ROS bag: {exc}"
            ) from None
        try:
            yield from self._read(reader, wanted)
        finally:
            reader.close()

    def _read(self, reader: Any, wanted: dict[str, str]) -> Iterator[Record]:
        types = {c.topic: c.msgtype for c in reader.connections}
        role_of: dict[str, str] = {}
        for role, topic in wanted.items():
            if topic not in types:
                listing = ", ".join(f"{t} ({m})" for t, m in sorted(types.items())) or "none"
                raise InputError.single(
                    self.name, 0, 0, f"--{role}",
                    f"topic {topic!r} is not in the bag; its topics: {listing}",
                )
            if types[topic] not in _ACCEPTED[role]:
                raise InputError.single(
                    self.name, 0, 0, f"--{role}",
                    f"topic {topic!r} has type {types[topic]}; --{role} reads "
                    + " or ".join(_ACCEPTED[role]),
                )
            role_of[topic] = role
        started = False
        for r in self._in_time_order(reader, role_of):
            if not started:
                started = True
                yield self._context(r.t)
            self.stats.written[r.type] += 1
            yield r

    def _in_time_order(self, reader: Any, role_of: dict[str, str]) -> Iterator[Record]:
        """The converted records of the wanted topics, through the reorder buffer."""
        conns = [c for c in reader.connections if c.topic in role_of]
        buf: ReorderBuffer[tuple[int, Record]] = ReorderBuffer(self.options.reorder_window)
        for conn, bag_ns, raw in reader.messages(connections=conns):
            self.stats.read += 1
            index = self.stats.read
            role = role_of[conn.topic]
            try:
                msg = reader.deserialize(raw, conn.msgtype)
            except Exception as exc:  # rosbags raises several kinds on corrupt data
                self._bad(index, conn.topic, f"cannot deserialize {conn.msgtype}: {exc}")
                continue
            t = self._time(msg, bag_ns)
            rec = self._convert(index, conn.topic, role, conn.msgtype, msg, t)
            if rec is None:
                continue
            if not buf.push(t, (index, rec)):
                self.stats.out_of_order.append(
                    (index, f"{self.name}:#{index}: {conn.topic}: time {t:.6f} is earlier "
                            f"than {buf.released_t:.6f}, already written: skipped")
                )
                continue
            yield from (r for _, (_, r) in buf.pop_ready())
        yield from (r for _, (_, r) in buf.drain())

    def _context(self, t: float) -> ContextRecord:
        self.stats.written["context"] += 1
        return ContextRecord(t=t, values={"source": "rosbag", "odometry": "log"})

    def _bad(self, index: int, topic: str, message: str) -> None:
        self.stats.malformed.append((index, f"{self.name}:#{index}: {topic}: {message}"))

    def _time(self, msg: Any, bag_ns: int) -> float:
        if self.options.stamp == "header":
            header = getattr(msg, "header", None)
            if header is not None:
                st = header.stamp
                if st.sec != 0 or st.nanosec != 0:
                    return float(st.sec) + 1e-9 * float(st.nanosec)
        return 1e-9 * float(bag_ns)

    def _convert(
        self, index: int, topic: str, role: str, msgtype: str, msg: Any, t: float
    ) -> Record | None:
        if role == "scan":
            return self._scan(index, topic, msg, t)
        if role == "compass":
            if msgtype == IMU:
                q = msg.orientation
                vals = [q.x, q.y, q.z, q.w]
                if not self._finite(index, topic, vals, "orientation"):
                    return None
                heading = quaternion_yaw(*vals) + self.options.heading_offset
                return CompassRecord(t=t, heading=wrap_angle(heading))
            m = msg.magnetic_field
            vals = [m.x, m.y, m.z]
            if not self._finite(index, topic, vals, "magnetic_field"):
                return None
            if math.hypot(m.x, m.y) == 0.0:
                self._bad(index, topic, "magnetic_field has no horizontal component")
                return None
            heading = math.atan2(-m.y, m.x) + self.options.heading_offset
            return CompassRecord(
                t=t, heading=wrap_angle(heading), field_strength=math.sqrt(m.x**2 + m.y**2 + m.z**2)
            )
        pose_msg = msg.pose.pose if msgtype in (ODOMETRY, POSE_COV_STAMPED) else msg.pose
        p, q = pose_msg.position, pose_msg.orientation
        vals = [p.x, p.y, q.x, q.y, q.z, q.w]
        if not self._finite(index, topic, vals, "pose"):
            return None
        pose = Pose(p.x, p.y, quaternion_yaw(q.x, q.y, q.z, q.w))
        if role == "odom":
            return OdometryRecord(t=t, pose=pose)
        return GroundTruthRecord(t=t, pose=pose)

    def _finite(self, index: int, topic: str, vals: list[float], what: str) -> bool:
        if all(math.isfinite(v) for v in vals):
            return True
        self._bad(index, topic, f"{what} is not finite")
        return False

    def _scan(self, index: int, topic: str, msg: Any, t: float) -> Record | None:
        head = [msg.angle_min, msg.angle_increment, msg.range_min, msg.range_max]
        if not self._finite(index, topic, head, "angle_min/angle_increment/range_min/range_max"):
            return None
        r = np.asarray(msg.ranges, dtype=np.float64)
        a = msg.angle_min + msg.angle_increment * np.arange(len(r), dtype=np.float64)
        with np.errstate(invalid="ignore"):
            keep = np.isfinite(r) & (r >= msg.range_min) & (r < msg.range_max)
        rk, ak = r[keep], a[keep]
        pts = np.column_stack([rk * np.cos(ak), rk * np.sin(ak)])
        if any(v != 0.0 for v in self.options.laser_pose):
            pts = transform_points(np.asarray(self.options.laser_pose), pts)
        pts.flags.writeable = False
        return RangePointsRecord(t=t, points=pts)


def read_rosbag(path: str | Path, options: RosbagOptions) -> RosbagReader:
    """A :class:`RosbagReader` over ``path``: iterate it for the records, then read ``stats``.

    Records come in time order: ``odometry`` in the ``odom`` frame, ``range_points`` in the
    ``base`` frame (metres), ``ground_truth`` in the ``field`` frame, ``compass`` headings
    in the ``field`` frame (radians).
    """
    return RosbagReader(path, options)
