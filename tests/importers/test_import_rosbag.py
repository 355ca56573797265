"""ROS bag import: bags written with rosbags' own writer, read back as records."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from fusion.errors import InputError
from fusion.importers.rosbag import RosbagOptions, quaternion_yaw, read_rosbag
from fusion.types import (
    CompassRecord,
    ContextRecord,
    GroundTruthRecord,
    OdometryRecord,
    RangePointsRecord,
)

TS = get_typestore(Stores.ROS2_HUMBLE)
T0 = 1_700_000_000


def _header(t: float, frame: str = "base_link") -> Any:
    sec = math.floor(t)
    return TS.types["std_msgs/msg/Header"](
        stamp=TS.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=round((t - sec) * 1e9)),
        frame_id=frame,
    )


def _quat(yaw: float) -> Any:
    return TS.types["geometry_msgs/msg/Quaternion"](
        x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
    )


def _pose(x: float, y: float, yaw: float) -> Any:
    return TS.types["geometry_msgs/msg/Pose"](
        position=TS.types["geometry_msgs/msg/Point"](x=x, y=y, z=0.0), orientation=_quat(yaw)
    )


def _odom(t: float, x: float, y: float, yaw: float) -> Any:
    g = TS.types
    return g["nav_msgs/msg/Odometry"](
        header=_header(t, "odom"),
        child_frame_id="base_link",
        pose=g["geometry_msgs/msg/PoseWithCovariance"](
            pose=_pose(x, y, yaw), covariance=np.zeros(36)
        ),
        twist=g["geometry_msgs/msg/TwistWithCovariance"](
            twist=g["geometry_msgs/msg/Twist"](
                linear=g["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                angular=g["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
            ),
            covariance=np.zeros(36),
        ),
    )


def _scan(t: float, ranges: list[float]) -> Any:
    return TS.types["sensor_msgs/msg/LaserScan"](
        header=_header(t, "laser"),
        angle_min=-math.pi / 2,
        angle_max=math.pi / 2,
        angle_increment=math.pi / 2,
        time_increment=0.0,
        scan_time=0.1,
        range_min=0.1,
        range_max=10.0,
        ranges=np.array(ranges, dtype=np.float32),
        intensities=np.zeros(0, dtype=np.float32),
    )


def _truth(t: float, x: float, y: float, yaw: float) -> Any:
    msg = TS.types["geometry_msgs/msg/PoseStamped"]
    return msg(header=_header(t, "map"), pose=_pose(x, y, yaw))


def _imu(t: float, yaw: float) -> Any:
    g = TS.types
    v = g["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
    return g["sensor_msgs/msg/Imu"](
        header=_header(t, "imu"),
        orientation=_quat(yaw),
        orientation_covariance=np.zeros(9),
        angular_velocity=v,
        angular_velocity_covariance=np.zeros(9),
        linear_acceleration=v,
        linear_acceleration_covariance=np.zeros(9),
    )


def _mag(t: float, mx: float, my: float, mz: float) -> Any:
    g = TS.types
    return g["sensor_msgs/msg/MagneticField"](
        header=_header(t, "mag"),
        magnetic_field=g["geometry_msgs/msg/Vector3"](x=mx, y=my, z=mz),
        magnetic_field_covariance=np.zeros(9),
    )


def write_bag(
    path: Path, messages: Sequence[tuple[str, str, float, Any]], plugin: StoragePlugin
) -> None:
    """Write ``(topic, msgtype, bag time, message)`` with rosbags' writer."""
    with Writer(path, version=9, storage_plugin=plugin) as w:
        conns: dict[str, Any] = {}
        for topic, msgtype, _, _ in messages:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msgtype, typestore=TS)
        for topic, msgtype, t, msg in messages:
            w.write(conns[topic], round(t * 1e9), TS.serialize_cdr(msg, msgtype))


def _standard(tmp: Path, plugin: StoragePlugin) -> Path:
    bag = tmp / f"bag-{plugin.name.lower()}"
    msgs: list[tuple[str, str, float, Any]] = []
    for k in range(3):
        t = T0 + 0.1 * k
        msgs.append(("/odom", "nav_msgs/msg/Odometry", t, _odom(t, 0.1 * k, 0.0, 0.05 * k)))
        # right beam 2 m, front beam inf (no return), left beam 1 m; then NaN... at k=2
        msgs.append(("/scan", "sensor_msgs/msg/LaserScan", t + 0.001,
                     _scan(t, [2.0, math.inf, 1.0] if k < 2 else [math.nan, 10.0, 0.05])))
        msgs.append(("/truth", "geometry_msgs/msg/PoseStamped", t + 0.002,
                     _truth(t, 1.0 + 0.1 * k, 2.0, 0.5)))
        msgs.append(("/imu", "sensor_msgs/msg/Imu", t + 0.003, _imu(t, 2.5)))
    write_bag(bag, msgs, plugin)
    return bag


@pytest.mark.parametrize("plugin", [StoragePlugin.SQLITE3, StoragePlugin.MCAP])
def test_roundtrip_all_kinds(tmp_path: Path, plugin: StoragePlugin) -> None:
    bag = _standard(tmp_path, plugin)
    reader = read_rosbag(
        bag, RosbagOptions(odom="/odom", scan="/scan", truth="/truth", compass="/imu")
    )
    recs = list(reader)
    assert isinstance(recs[0], ContextRecord)
    assert recs[0].values == {"source": "rosbag", "odometry": "log"}
    odo = [r for r in recs if isinstance(r, OdometryRecord)]
    scans = [r for r in recs if isinstance(r, RangePointsRecord)]
    truth = [r for r in recs if isinstance(r, GroundTruthRecord)]
    comp = [r for r in recs if isinstance(r, CompassRecord)]
    assert [r.t for r in odo] == pytest.approx([T0, T0 + 0.1, T0 + 0.2], abs=1e-6)
    assert odo[2].pose.x == pytest.approx(0.2)
    assert odo[2].pose.theta == pytest.approx(0.1)
    # header stamps, not bag times: the scan of cycle k is stamped exactly with it
    assert scans[0].t == pytest.approx(T0, abs=1e-6)
    np.testing.assert_allclose(scans[0].points, [[0.0, -2.0], [0.0, 1.0]], atol=1e-6)
    assert scans[2].points.shape == (0, 2)  # NaN, range_max and below range_min dropped
    assert truth[1].pose.x == pytest.approx(1.1)
    assert truth[1].pose.theta == pytest.approx(0.5)
    assert [c.heading for c in comp] == pytest.approx([2.5] * 3)
    times = [r.t for r in recs]
    assert times == sorted(times)
    assert reader.stats.written["odometry"] == 3
    assert reader.stats.read == 12
    assert not reader.stats.malformed


def test_laser_pose_and_magnetometer_convention(tmp_path: Path) -> None:
    bag = tmp_path / "mag"
    # The robot faces 30 deg left of magnetic north: north is seen at -30 deg.
    h = math.radians(30.0)
    msgs = [
        ("/mag", "sensor_msgs/msg/MagneticField", T0, _mag(T0, 2e-5 * math.cos(-h),
                                                           2e-5 * math.sin(-h), -4e-5)),
        ("/scan", "sensor_msgs/msg/LaserScan", T0, _scan(T0, [5.0, 1.0, 5.0])),
    ]
    write_bag(bag, msgs, StoragePlugin.SQLITE3)
    opts = RosbagOptions(scan="/scan", compass="/mag", laser_pose=(0.2, 0.0, math.pi),
                         heading_offset=math.pi / 2)
    recs = list(read_rosbag(bag, opts))
    comp = next(r for r in recs if isinstance(r, CompassRecord))
    assert comp.heading == pytest.approx(h + math.pi / 2)
    assert comp.field_strength == pytest.approx(math.sqrt(2e-5**2 + 4e-5**2))
    scan = next(r for r in recs if isinstance(r, RangePointsRecord))
    # a laser 20 cm ahead, looking backwards: its front beam at 1 m is 0.8 m behind
    np.testing.assert_allclose(scan.points[1], [-0.8, 0.0], atol=1e-6)


def test_reorders_stamps_within_window_and_counts_late(tmp_path: Path) -> None:
    bag = tmp_path / "late"
    msgs = [
        ("/odom", "nav_msgs/msg/Odometry", T0 + 0.0, _odom(T0 + 0.5, 0, 0, 0)),
        ("/odom", "nav_msgs/msg/Odometry", T0 + 0.1, _odom(T0 + 0.2, 0, 0, 0)),  # reordered
        ("/odom", "nav_msgs/msg/Odometry", T0 + 3.0, _odom(T0 + 3.0, 0, 0, 0)),
        ("/odom", "nav_msgs/msg/Odometry", T0 + 3.1, _odom(T0 + 0.3, 0, 0, 0)),  # too late
    ]
    write_bag(bag, msgs, StoragePlugin.MCAP)
    reader = read_rosbag(bag, RosbagOptions(odom="/odom"))
    ts = [r.t - T0 for r in reader if isinstance(r, OdometryRecord)]
    assert ts == pytest.approx([0.2, 0.5, 3.0], abs=1e-6)
    assert reader.stats.out_of_order == [
        (4, f"{bag}:#4: /odom: time {T0 + 0.3:.6f} is earlier than {T0 + 0.5:.6f}, "
            "already written: skipped")
    ]


def test_bag_without_the_topic(tmp_path: Path) -> None:
    bag = _standard(tmp_path, StoragePlugin.SQLITE3)
    with pytest.raises(InputError) as err:
        list(read_rosbag(bag, RosbagOptions(odom="/odom", scan="/base_scan")))
    assert str(err.value) == (
        f"{bag}:0:0: --scan: topic '/base_scan' is not in the bag; its topics: "
        "/imu (sensor_msgs/msg/Imu), /odom (nav_msgs/msg/Odometry), "
        "/scan (sensor_msgs/msg/LaserScan), /truth (geometry_msgs/msg/PoseStamped)"
    )


def test_topic_of_the_wrong_type(tmp_path: Path) -> None:
    bag = _standard(tmp_path, StoragePlugin.SQLITE3)
    with pytest.raises(InputError) as err:
        list(read_rosbag(bag, RosbagOptions(odom="/imu")))
    assert str(err.value) == (
        f"{bag}:0:0: --odom: topic '/imu' has type sensor_msgs/msg/Imu; "
        "--odom reads nav_msgs/msg/Odometry"
    )


def test_no_topic_missing_bag_and_not_a_bag(tmp_path: Path) -> None:
    with pytest.raises(InputError) as err:
        list(read_rosbag(tmp_path, RosbagOptions()))
    assert str(err.value) == (
        f"{tmp_path}:0:0: (options): no topic to read: give at least one of --odom, "
        "--scan, --truth, --compass"
    )
    missing = tmp_path / "nope"
    with pytest.raises(InputError) as err:
        list(read_rosbag(missing, RosbagOptions(odom="/odom")))
    assert str(err.value) == f"{missing}:0:0: (file): no such file or folder"
    junk = tmp_path / "junk"
    junk.mkdir()
    with pytest.raises(InputError) as err:
        list(read_rosbag(junk, RosbagOptions(odom="/odom")))
    assert str(err.value).startswith(f"{junk}:0:0: (file): cannot open as a ROS bag: ")


def test_non_finite_pose_is_skipped_and_counted(tmp_path: Path) -> None:
    bag = tmp_path / "nan"
    write_bag(bag, [
        ("/odom", "nav_msgs/msg/Odometry", T0, _odom(T0, math.nan, 0, 0)),
        ("/odom", "nav_msgs/msg/Odometry", T0 + 0.1, _odom(T0 + 0.1, 1.0, 0, 0)),
    ], StoragePlugin.SQLITE3)
    reader = read_rosbag(bag, RosbagOptions(odom="/odom"))
    recs = [r for r in reader if isinstance(r, OdometryRecord)]
    assert len(recs) == 1
    assert reader.stats.malformed == [(1, f"{bag}:#1: /odom: pose is not finite")]


def test_quaternion_yaw() -> None:
    for yaw in np.linspace(-3.1, 3.1, 13):
        assert quaternion_yaw(0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)) == pytest.approx(yaw)
    # a non-normalized quaternion gives the same yaw
    assert quaternion_yaw(0.0, 0.0, 2 * math.sin(0.3), 2 * math.cos(0.3)) == pytest.approx(0.6)
