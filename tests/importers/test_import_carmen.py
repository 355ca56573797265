"""CARMEN import on real lines (tests/data/carmen) and on crafted bad lines."""

from __future__ import annotations

import gzip
import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from paths import OFFICE_MAP, SHARED_DATA, TEST_DATA

from fusion.errors import InputError
from fusion.geometry import compose, point_segment_distance, relative, transform_points
from fusion.importers.carmen import CarmenOptions, beam_angles, read_carmen
from fusion.importers.carmen_beams import (
    ScanSample,
    detect_max_range,
    estimate_offsets,
    significant,
    stuck_beams,
)
from fusion.importers.common import SyntheticOdometry, SyntheticOdometryModel
from fusion.maps import load_map
from fusion.sim.raycast import cast_rays
from fusion.types import (
    ContextRecord,
    GroundTruthRecord,
    InitialPoseRecord,
    OdometryRecord,
    Pose,
    RangePointsRecord,
    Record,
)
from localizers.motion import FourAlpha

DATA = TEST_DATA / "carmen"
FREIBURG = DATA / "freiburg-079-head.log"
INTEL = DATA / "intel-head.log"
SHARED = SHARED_DATA / "carmen"


def _of(recs: list[Record], kind: type) -> list:  # type: ignore[type-arg]
    return [r for r in recs if isinstance(r, kind)]


def test_beam_angles_as_provenance_says() -> None:
    for n in (180, 360):
        a = beam_angles(n)
        assert a[0] == pytest.approx(-math.pi / 2)
        assert a[1] - a[0] == pytest.approx(math.pi / n)
        assert a[-1] == pytest.approx(math.pi / 2 - math.pi / n)
    for n in (181, 361):
        a = beam_angles(n)
        assert a[0] == pytest.approx(-math.pi / 2)
        assert a[-1] == pytest.approx(math.pi / 2)
    with pytest.raises(ValueError, match=r"^unsupported beam count 179 \(expected 180, 181"):
        beam_angles(179)


def test_freiburg_scans_poses_and_odometry() -> None:
    reader = read_carmen(FREIBURG, CarmenOptions(poses_are_truth=True))
    recs = list(reader)
    ctx = recs[0]
    assert isinstance(ctx, ContextRecord)
    assert ctx.values["source"] == "carmen"
    assert ctx.values["odometry"] == "log"
    assert ctx.values["carmen_frontlaser_offset_m"] == -0.04
    assert ctx.values["carmen_time_source"] == "logger"
    assert ctx.values["carmen_beams"] == "360 x3"
    assert ctx.values["carmen_repeats_ignored"] == 3
    assert ctx.values["carmen_beam_offset_deg"] == 0.0  # three scans: too few pairs
    scans = _of(recs, RangePointsRecord)
    truth = _of(recs, GroundTruthRecord)
    odo = _of(recs, OdometryRecord)
    assert [s.t for s in scans] == [0.227623, 0.468274, 0.700156]
    # line 195 (FLASER, 360 beams): beam 0 at -90 deg reads 1.65 m; beam 180 straight ahead
    tokens = FREIBURG.read_text().splitlines()[5].split()
    ranges = np.array(tokens[2:362], dtype=float)
    first = scans[0].points
    np.testing.assert_allclose(first[0], [0.0, -1.65], atol=1e-12)
    kept = ranges[ranges < 81.0]  # the no-return reading, 81.91 m, detected
    assert len(first) == len(kept)
    np.testing.assert_allclose(np.hypot(first[:, 0], first[:, 1]), kept)
    straight = int(np.sum(ranges[:180] < 81.0))
    assert first[straight, 1] == pytest.approx(0.0, abs=1e-12)
    assert first[straight, 0] == pytest.approx(ranges[180])
    assert truth[0].pose == Pose(0.00123601, -0.00106807, 2.85e-05)
    # ODOM lines, less the ones repeating the scan's pose (stamped 0 in this log)
    assert [o.t for o in odo] == [0.015885, 0.227623, 0.468274, 0.700156,
                                  0.944296, 1.08649, 1.29218]
    assert reader.stats.ignored == {
        "ODOM lines repeating the scan's pose": 3, "PARAM lines": 1, "comment lines": 2,
    }
    assert reader.stats.unknown == {"NEFF": 3}
    assert not reader.stats.malformed
    assert reader.stats.read == 19
    times = [r.t for r in recs]
    assert times == sorted(times)


def test_no_returns_dropped_at_max_range() -> None:
    recs = list(read_carmen(FREIBURG, CarmenOptions(max_range=1.64)))
    first = _of(recs, RangePointsRecord)[0].points
    assert np.all(np.hypot(first[:, 0], first[:, 1]) < 1.64)
    assert len(first) > 0


def test_gzip_read_directly_and_same_result(tmp_path: Path) -> None:
    gz = tmp_path / "f.log.gz"
    gz.write_bytes(gzip.compress(FREIBURG.read_bytes()))
    a = list(read_carmen(FREIBURG))
    b = list(read_carmen(gz))
    assert [(r.type, r.t) for r in a] == [(r.type, r.t) for r in b]
    for ra, rb in zip(_of(a, RangePointsRecord), _of(b, RangePointsRecord), strict=True):
        np.testing.assert_array_equal(ra.points, rb.points)


def test_intel_jittered_odometry_is_reordered() -> None:
    reader = read_carmen(INTEL)
    recs = list(reader)
    odo = _of(recs, OdometryRecord)
    times = [o.t for o in odo]
    assert times == sorted(times)
    assert len(odo) == 25
    assert not reader.stats.out_of_order
    assert len(_of(recs, RangePointsRecord)) == 2
    assert _of(recs, RangePointsRecord)[0].t == 32.9068


def test_laser_offset_moves_points_and_pose() -> None:
    recs = list(read_carmen(FREIBURG, CarmenOptions(poses_are_truth=True, laser_offset=0.25)))
    base = list(read_carmen(FREIBURG, CarmenOptions(poses_are_truth=True)))
    p0 = _of(base, RangePointsRecord)[0].points
    p1 = _of(recs, RangePointsRecord)[0].points
    np.testing.assert_allclose(p1, p0 + np.array([0.25, 0.0]))
    g0 = _of(base, GroundTruthRecord)[0].pose
    g1 = _of(recs, GroundTruthRecord)[0].pose
    # the robot's centre is 0.25 m behind the laser, along the heading
    np.testing.assert_allclose(relative(g1.to_array(), g0.to_array()), [0.25, 0.0, 0.0],
                               atol=1e-12)


def test_synthetic_odometry_initial_pose_and_context() -> None:
    model = SyntheticOdometryModel(seed=7)
    opts = CarmenOptions(poses_are_truth=True, synthetic=model, initial_pose=True)
    reader = read_carmen(FREIBURG, opts)
    recs = list(reader)
    assert isinstance(recs[0], ContextRecord)
    assert recs[0].values["odometry"] == "synthetic"
    assert recs[0].values["odometry_seed"] == 7
    assert recs[0].values["odometry_model"] == (
        "four-alpha a1=0.01 a2=0.0005 a3=0.01 a4=0.0001, scale_error=0.01, seed=7"
    )
    assert isinstance(recs[1], InitialPoseRecord)
    assert recs[1].pose == _of(recs, GroundTruthRecord)[0].pose
    odo = _of(recs, OdometryRecord)
    assert [o.t for o in odo] == [s.t for s in _of(recs, RangePointsRecord)]
    assert odo[0].pose == Pose(0.0, 0.0, 0.0)
    assert reader.stats.ignored["ODOM lines (synthetic odometry)"] == 7
    assert reader.stats.ignored["ODOM lines repeating the scan's pose"] == 3
    again = _of(list(read_carmen(FREIBURG, opts)), OdometryRecord)
    assert [o.pose for o in again] == [o.pose for o in odo]


def test_synthetic_odometry_error_model_statistics() -> None:
    """Straight 0.1 m steps: mean read length 1 % long, spread sqrt(a3) * 0.1 m."""
    model = SyntheticOdometryModel(seed=3, alpha=FourAlpha(0.01, 0.0005, 0.01, 0.0001),
                                   scale_error=0.01)
    gen = SyntheticOdometry(model)
    odo = np.array([gen.step(Pose(0.1 * k, 0.0, 0.0)).to_array() for k in range(4001)])
    inc = relative(odo[:-1], odo[1:])
    trans = np.hypot(inc[:, 0], inc[:, 1])
    assert trans.mean() == pytest.approx(0.101, abs=0.0005)
    assert trans.std() == pytest.approx(0.1 * math.sqrt(0.01), rel=0.1)
    rot = inc[:, 2]
    # each of rot1, rot2 has variance a2 * trans^2
    assert rot.std() == pytest.approx(math.sqrt(2 * 0.0005) * 0.1, rel=0.1)
    other = SyntheticOdometry(SyntheticOdometryModel(seed=4))
    other_odo = [other.step(Pose(0.1 * k, 0.0, 0.0)) for k in range(5)]
    assert other_odo[4] != Pose.from_array(odo[4])


BAD_LINES = [
    ("FLASER 180 1.0 2.0", "FLASER: expected 191 fields for 180 beams, found 4"),
    ("FLASER 1 1.0 0 0 0 0 0 0 1.0 host 1.0", "FLASER: beam count 1 out of range (2 to 100000)"),
    ("FLASER x 1.0", "FLASER: field 2 (beam count) is not an integer: 'x'"),
    ("FLASER 180 " + "1.0 " * 90 + "abc " + "1.0 " * 89 + "0 0 0 0 0 0 1.0 host 1.0",
     "FLASER: field 93 is not a number: 'abc'"),
    ("FLASER 180 " + "1.0 " * 180 + "nan 0 0 0 0 0 1.0 host 1.0",
     "FLASER: field 183 is not finite: 'nan'"),
    ("ODOM 1 2 3 0 0 0 1.0 host", "ODOM: expected 10 fields, found 9"),
    ("ODOM 1 2 three 0 0 0 1.0 host 1.0", "ODOM: field 4 is not a number: 'three'"),
    ("TRUEPOS 1 2", "TRUEPOS: expected 10 fields, found 3"),
]


def test_malformed_lines_are_skipped_counted_and_named(tmp_path: Path) -> None:
    good = FREIBURG.read_text().splitlines()
    lines = good[:5] + [b for b, _ in BAD_LINES] + ["FOO 1 2 3", "SYNC 3"] + good[5:]
    log = tmp_path / "bad.log"
    log.write_text("\n".join(lines) + "\n")
    reader = read_carmen(log)
    recs = list(reader)
    assert len(_of(recs, RangePointsRecord)) == 3  # reading went on
    assert reader.stats.malformed == [
        (6 + i, f"{log}:{6 + i}: {msg}") for i, (_, msg) in enumerate(BAD_LINES)
    ]
    assert reader.stats.unknown == {"FOO": 1, "SYNC": 1, "NEFF": 3}
    summary = reader.stats.summary()
    assert summary.splitlines()[0] == (
        f"{log}: read {len(lines)} lines; wrote 1 context, 7 odometry, 3 range_points; "
        "skipped 8 malformed; 5 of unknown type (FOO 1, NEFF 3, SYNC 1); 0 out of time order; "
        "ignored 3 ODOM lines repeating the scan's pose, 1 PARAM lines, 2 comment lines"
    )
    assert summary.splitlines()[1].startswith(f"{log}: time from logger; 3 scans of 360 beams")
    assert summary.splitlines()[2] == f"{log}:6: FLASER: expected 191 fields for 180 beams, found 4"


def _flaser_log(path: Path, n: int, params: list[str]) -> list[RangePointsRecord]:
    """A log of one ``FLASER`` scan of ``n`` beams reading 1-2 m, after ``params``."""
    ranges = " ".join(f"{1.0 + 0.02 * (k % 50):.2f}" for k in range(n))
    scan = f"FLASER {n} {ranges} 0 0 0 0 0 0 1.0 host 1.0"
    path.write_text("\n".join([*params, scan, "ODOM 0 0 0 0 0 0 1.1 host 1.1"]) + "\n")
    return _of(list(read_carmen(path)), RangePointsRecord)


def _bearings_of(scan: RangePointsRecord) -> np.ndarray:
    return np.degrees(np.arctan2(scan.points[:, 1], scan.points[:, 0]))


@pytest.mark.parametrize(("params", "first", "last"), [
    (["PARAM laser_front_laser_resolution 0.5 nohost 0"], -49.75, 49.75),
    (["PARAM laser_frontlaser_fov 240 nohost 0"], -120.0, 120.0),
    (["PARAM laser_front_laser_fov 4.18879 nohost 0"], -120.0, 120.0),  # radians
    ([], -90.0, 90.0),
])
def test_other_beam_counts_take_their_layout_from_the_params(
        tmp_path: Path, params: list[str], first: float, last: float) -> None:
    scan, = _flaser_log(tmp_path / "odd.log", 200, params)
    b = _bearings_of(scan)
    assert len(b) == 200
    assert (b[0], b[-1]) == (pytest.approx(first, abs=1e-4), pytest.approx(last, abs=1e-4))
    assert np.allclose(np.diff(b), (last - first) / 199)


def test_an_unstated_layout_is_said_and_a_flipped_laser_left_as_logged(tmp_path: Path) -> None:
    log = tmp_path / "odd.log"
    _flaser_log(log, 200, [])
    reader = read_carmen(log)
    list(reader)
    assert any("FLASER scans of 200 beams: no PARAM states the front laser's resolution or "
               "field of view; the beams are taken to span 180 deg" in w
               for w in reader.stats.warnings)
    # CARMEN's driver reverses a flipped laser's ranges before they are logged
    plain, = _flaser_log(log, 181, [])
    flipped, = _flaser_log(log, 181, ["PARAM laser_front_laser_flipped 1 nohost 0"])
    np.testing.assert_array_equal(flipped.points, plain.points)
    log.write_text("PARAM laser_front_laser_resolution inf nohost 0\n"
                   "ODOM 0 0 0 0 0 0 1.1 host 1.1\n")
    reader = read_carmen(log)
    list(reader)
    assert [m for _, m in reader.stats.malformed] == [
        f"{log}:1: PARAM: laser_front_laser_resolution inf is not in (0, 10]"]


def test_out_of_order_line_skipped_with_its_number(tmp_path: Path) -> None:
    log = tmp_path / "late.log"
    log.write_text(
        "ODOM 0 0 0 0 0 0 10.0 h 10.0\n"
        "ODOM 0 0 0 0 0 0 13.0 h 13.0\n"
        "ODOM 0 0 0 0 0 0 12.5 h 12.5\n"  # within the 2 s window: put back in order
        "ODOM 0 0 0 0 0 0 16.0 h 16.0\n"
        "ODOM 0 0 0 0 0 0 11.0 h 11.0\n"  # 13.0 is already written
        "ODOM 0 0 0 0 0 0 16.0 h 16.0\n"  # a second cycle at 16.0
    )
    reader = read_carmen(log)
    assert [r.t for r in reader if isinstance(r, OdometryRecord)] == [10.0, 12.5, 13.0, 16.0]
    assert reader.stats.out_of_order == [
        (5, f"{log}:5: ODOM: time 11.000000 is earlier than 13.000000, already written: skipped"),
        (6, f"{log}:6: ODOM: time 16.000000 repeats the previous odometry record's: skipped"),
    ]


def test_missing_empty_and_not_carmen(tmp_path: Path) -> None:
    with pytest.raises(InputError) as err:
        list(read_carmen(tmp_path / "nope.log"))
    assert str(err.value) == f"{tmp_path / 'nope.log'}:0:0: (file): no such file"
    junk = tmp_path / "junk.log"
    junk.write_text("hello world\n\n# comment\n")
    with pytest.raises(InputError) as err:
        list(read_carmen(junk))
    assert str(err.value) == (
        f"{junk}:0:0: (file): no FLASER, RLASER, ROBOTLASER1, RAWLASER1, ODOM or TRUEPOS line "
        "could be read: not a CARMEN log?"
    )


def test_truncated_gzip_keeps_what_was_read(tmp_path: Path) -> None:
    data = gzip.compress(FREIBURG.read_bytes())
    gz = tmp_path / "cut.log.gz"
    gz.write_bytes(data[: len(data) * 2 // 3])
    reader = read_carmen(gz)
    recs = list(reader)
    assert recs
    assert len(reader.stats.malformed) == 1
    assert "cannot read further" in reader.stats.malformed[0][1]


@pytest.mark.skipif(not SHARED.is_dir(), reason="shared real data absent")
def test_real_intel_log_synthetic() -> None:
    opts = CarmenOptions(poses_are_truth=True, synthetic=SyntheticOdometryModel(seed=1))
    reader = read_carmen(SHARED / "intel-corrected.log.gz", opts)
    n = sum(1 for r in reader if isinstance(r, RangePointsRecord))
    assert n == 910
    assert not reader.stats.malformed
    assert not reader.stats.out_of_order


def test_beam_offset_turns_every_beam_and_is_reported() -> None:
    off = math.radians(0.25)
    np.testing.assert_allclose(beam_angles(360, off), beam_angles(360) + off, atol=1e-15)
    np.testing.assert_allclose(beam_angles(360, off)[[0, -1]],
                               np.radians([-89.75, 89.75]), atol=1e-12)
    base = list(read_carmen(FREIBURG, CarmenOptions()))
    recs = list(read_carmen(FREIBURG, CarmenOptions(beam_offset=off)))
    p0 = _of(base, RangePointsRecord)[0].points
    p1 = _of(recs, RangePointsRecord)[0].points
    # the same ranges, every bearing turned by the offset
    np.testing.assert_allclose(np.hypot(p1[:, 0], p1[:, 1]), np.hypot(p0[:, 0], p0[:, 1]))
    turned = np.arctan2(p1[:, 1], p1[:, 0]) - np.arctan2(p0[:, 1], p0[:, 0])
    np.testing.assert_allclose(turned, off, atol=1e-12)
    assert isinstance(recs[0], ContextRecord)
    assert recs[0].values["carmen_beam_offset_deg"] == pytest.approx(0.25)
    assert recs[0].values["carmen_beam_offset_source"] == "option"
    assert _of(base, ContextRecord)[0].values["carmen_beam_offset_deg"] == 0.0


# ---------------------------------------------------------------- the logs as they are

POSE_SD = 0.005  # metres: the corrected logs are good to a few mm to cm
CSAIL = DATA / "csail-cut.log"
OREBRO = DATA / "orebro-head.log"
ACAPULCO = DATA / "acapulco-cut.log"


def _times(recs: list[Record], kind: type) -> list[float]:
    return [r.t for r in recs if isinstance(r, kind)]


def _ctx(recs: list[Record]) -> ContextRecord:
    assert isinstance(recs[0], ContextRecord)
    return recs[0]


def test_low_precision_stamps_fall_back_to_the_record_order() -> None:
    """csail: every stamp reads 1.13486e+09 (or 1.13487e+09): one change in the cut."""
    reader = read_carmen(CSAIL, CarmenOptions(poses_are_truth=True))
    recs = list(reader)
    odo = _times(recs, OdometryRecord)
    scans = _times(recs, RangePointsRecord)
    # every ODOM line but the five that repeat a scan's pose, each its own cycle, and one
    # at each scan from the scan line's own odometry pose (the record order's times)
    n_odom = sum(1 for line in CSAIL.read_text().splitlines() if line.startswith("ODOM"))
    assert len(odo) == n_odom - 5 + 5 == 33
    assert len(scans) == 5
    times = [r.t for r in recs]
    assert times == sorted(times)
    assert len(set(odo)) == len(odo)
    assert np.all(np.diff(odo) >= 0.1 - 1e-9)
    assert reader.stats.ignored["ODOM lines repeating the scan's pose"] == 5
    assert not reader.stats.out_of_order
    ctx = recs[0]
    assert isinstance(ctx, ContextRecord)
    assert ctx.values["carmen_time_source"] == "record order"
    assert ctx.values["carmen_frontlaser_offset_m"] == 0.0
    assert len(reader.stats.warnings) == 1
    assert "logger stamps: 94% tied with the previous line of their kind" in \
        reader.stats.warnings[0]
    assert "printed to 10000 s" in reader.stats.warnings[0]
    assert "times are the record order" in reader.stats.warnings[0]
    assert "each FLASER line's own odometry pose is also an odometry record" in \
        reader.stats.warnings[0]
    summary = reader.stats.summary().splitlines()
    assert summary[0] == reader.stats.warnings[0]
    assert summary[2].startswith(f"{CSAIL}: time from record order; 5 scans of 361 beams")


def test_record_order_spacing_keeps_speeds_plausible() -> None:
    recs = list(read_carmen(CSAIL, CarmenOptions(poses_are_truth=True)))
    truth = [r for r in recs if isinstance(r, GroundTruthRecord)]
    for a, b in itertools.pairwise(truth):
        inc = relative(a.pose.to_array(), b.pose.to_array())
        dt = b.t - a.t
        assert math.hypot(inc[0], inc[1]) <= 0.5 * dt + 1e-9
        assert abs(inc[2]) <= math.radians(90.0) * dt + 1e-9


def test_zero_and_garbage_stamps_keep_every_scan() -> None:
    """orebro: every FLASER stamped 0, ODOM stamps left-over memory (3.44361e-86, ...)."""
    reader = read_carmen(OREBRO, CarmenOptions(poses_are_truth=True))
    recs = list(reader)
    scans = _times(recs, RangePointsRecord)
    assert len(scans) == 6  # all of them
    odo = [r for r in recs if isinstance(r, OdometryRecord)]
    # the ODOM after each FLASER repeats its pose; the one stamped 0 before line 18 is real
    kept = [Pose(0.0, 0.0, 0.0), Pose(-0.247197, 5.16477, 1.35245)]
    assert [o.pose for o in odo if o.pose in kept] == kept
    assert reader.stats.ignored["ODOM lines repeating the scan's pose"] == 6
    times = [r.t for r in recs]
    assert times == sorted(times)
    assert isinstance(recs[0], ContextRecord)
    assert recs[0].values["carmen_time_source"] == "record order"
    assert "255" not in reader.stats.warnings[0]
    assert "8 without a time" in reader.stats.warnings[0]


def test_few_odom_lines_take_the_scan_lines_odometry() -> None:
    """orebro: 2 ODOM lines besides the repeats for 6 scans: every scan line's own odometry
    pose is an odometry record at the scan's time, the ODOM lines kept between them; one
    warning says what was done about the clock and the odometry."""
    reader = read_carmen(OREBRO, CarmenOptions(poses_are_truth=True))
    recs = list(reader)
    odo = _of(recs, OdometryRecord)
    scans = _of(recs, RangePointsRecord)
    truth = _of(recs, GroundTruthRecord)
    assert len(odo) == 8
    odo_at = {o.t: o.pose for o in odo}
    # each scan has its cycle: an odometry record at its time, with the line's odom pose
    # (in these corrected lines equal to its pose)
    assert all(s.t in odo_at for s in scans)
    assert [odo_at[g.t] for g in truth] == [g.pose for g in truth]
    assert Pose(-0.247197, 5.16477, 1.35245) in odo_at.values()  # the ODOM of line 17
    assert len(set(odo_at)) == len(odo)
    assert _ctx(recs).values["carmen_odometry_source"] == "ODOM and scan lines"
    assert len(reader.stats.warnings) == 1
    warning = reader.stats.warnings[0]
    assert "times are the record order" in warning
    assert "only 2 ODOM lines besides 6 repeating the scans' poses" in warning
    assert "own odometry pose is also an odometry record" in warning
    assert "own pose (few ODOM lines; 2 ODOM lines)" in reader.stats.decided


def test_record_order_puts_odometry_at_each_scan() -> None:
    """csail's cut (record order, 28 ODOM lines for 5 scans): each scan also gets an
    odometry record at its own time from its line's odometry pose (in these corrected
    lines its pose), so no scan waits for the next ODOM line's cycle."""
    reader = read_carmen(CSAIL, CarmenOptions(poses_are_truth=True))
    recs = list(reader)
    odo_at = {o.t: o.pose for o in _of(recs, OdometryRecord)}
    truth = _of(recs, GroundTruthRecord)
    assert [odo_at.get(g.t) for g in truth] == [g.pose for g in truth]
    assert _ctx(recs).values["carmen_odometry_source"] == "ODOM and scan lines"
    assert "own pose (record order; 28 ODOM lines)" in reader.stats.decided


def test_a_clock_and_enough_odom_lines_keep_the_odom_lines_only() -> None:
    """acapulco's cut: the logger clock, 39 ODOM lines for 3 scans: no odometry from the
    scan lines, no warning."""
    reader = read_carmen(ACAPULCO, CarmenOptions(poses_are_truth=True))
    recs = list(reader)
    assert _ctx(recs).values["carmen_odometry_source"] == "ODOM lines"
    n_odom = sum(1 for line in ACAPULCO.read_text().splitlines() if line.startswith("ODOM"))
    repeats = reader.stats.ignored["ODOM lines repeating the scan's pose"]
    assert len(_of(recs, OdometryRecord)) == n_odom - repeats == 39
    assert not reader.stats.warnings


def test_181_beams_no_returns_at_the_logs_own_maximum() -> None:
    """acapulco: no-returns read 51.09-51.25 m; every scan's last beam reads 50.0 m."""
    reader = read_carmen(ACAPULCO)
    recs = list(reader)
    ctx = recs[0]
    assert isinstance(ctx, ContextRecord)
    assert ctx.values["carmen_time_source"] == "logger"
    assert ctx.values["carmen_beams"] == "181 x3"
    assert ctx.values["carmen_max_range_m"] == 51.15
    assert ctx.values["carmen_max_range_source"] == "detected"
    for scan in _of(recs, RangePointsRecord):
        r = np.hypot(scan.points[:, 0], scan.points[:, 1])
        assert r.max() < 51.0
        assert np.any(r > 20.0)  # far returns are kept
    assert not reader.stats.warnings


def _odom(t_logger: str, t_ipc: str, x: float = 0.0) -> str:
    return f"ODOM {x:g} 0 0 0 0 0 {t_ipc} host {t_logger}"


def test_ipc_clock_when_the_logger_clock_is_broken(tmp_path: Path) -> None:
    log = tmp_path / "ipc.log"
    log.write_text("".join(_odom("0", f"{100 + 0.1 * k:.1f}", 0.01 * k) + "\n"
                           for k in range(30)))
    reader = read_carmen(log)
    recs = list(reader)
    assert _times(recs, OdometryRecord) == pytest.approx([100 + 0.1 * k for k in range(30)])
    assert _ctx(recs).values["carmen_time_source"] == "ipc"
    assert "times taken from the ipc clock" in reader.stats.warnings[0]


def test_coarse_stamps_spread_between_their_changes(tmp_path: Path) -> None:
    """Stamps printed to 1 s, lines 0.25 s apart: runs of four equal stamps."""
    true = [100.0 + 0.25 * k + 0.1 for k in range(40)]
    log = tmp_path / "coarse.log"
    log.write_text("".join(_odom(f"{t:.0f}", f"{t:.0f}", 0.01 * k) + "\n"
                           for k, t in enumerate(true)))
    reader = read_carmen(log)
    recs = list(reader)
    got = _times(recs, OdometryRecord)
    assert len(got) == 40
    assert np.all(np.diff(got) > 0.0)
    np.testing.assert_allclose(got, true, atol=0.3)  # within the stamps' rounding
    assert _ctx(recs).values["carmen_time_source"] == "logger, interpolated"
    assert "spread evenly" in reader.stats.warnings[0]


def test_backwards_and_garbage_stamps_in_a_good_clock_are_placed(tmp_path: Path) -> None:
    lines = [_odom(f"{10 + 0.1 * k:.1f}", f"{10 + 0.1 * k:.1f}", 0.01 * k) for k in range(40)]
    lines[20] = _odom("3.44361e-86", "3.44361e-86", 0.2)  # left-over memory
    lines[30] = _odom("-15572.7", "-15572.7", 0.3)
    log = tmp_path / "garbage.log"
    log.write_text("\n".join(lines) + "\n")
    reader = read_carmen(log)
    recs = list(reader)
    got = _times(recs, OdometryRecord)
    assert len(got) == 40
    assert got[20] == pytest.approx(12.0)
    assert got[30] == pytest.approx(13.0)
    assert _ctx(recs).values["carmen_time_source"] == "logger"
    assert _ctx(recs).values["carmen_lines_placed_by_order"] == 2
    assert not reader.stats.warnings


def test_zero_odom_after_motion_is_ignored(tmp_path: Path) -> None:
    lines = [_odom(f"{1 + k:g}", f"{1 + k:g}", 0.0) for k in range(3)]  # at rest: real
    lines += [_odom(f"{4 + k:g}", f"{4 + k:g}", 0.1 * (k + 1)) for k in range(3)]
    lines.insert(5, "ODOM 0 0 0 0 0 0 5.5 host 5.5")  # a reset between real ones
    log = tmp_path / "zeros.log"
    log.write_text("\n".join(lines) + "\n")
    reader = read_carmen(log)
    odo = [r for r in reader if isinstance(r, OdometryRecord)]
    assert [o.t for o in odo] == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    assert reader.stats.ignored == {"ODOM lines of zeros after the robot moved": 1}


def test_other_kinds_are_counted_not_fatal(tmp_path: Path) -> None:
    text = CSAIL.read_text().splitlines()
    lines = [*text[:6], "SYNC 1 2 3", "ROBOTLASER2 0 -1.57 3.14 0.01", "NEFF 12", *text[6:]]
    log = tmp_path / "kinds.log"
    log.write_text("\n".join(lines) + "\n")
    reader = read_carmen(log)
    assert len(_of(list(reader), RangePointsRecord)) == 5
    assert reader.stats.unknown == {"NEFF": 5, "SYNC": 1, "ROBOTLASER2": 1}
    assert reader.stats.ignored["comment lines"] == 2
    assert reader.stats.ignored["PARAM lines"] == 2
    assert not reader.stats.malformed


def test_detect_max_range() -> None:
    rng = np.random.default_rng(1)
    returns = rng.uniform(0.5, 30.0, 5000)
    spike = np.concatenate([returns, np.full(300, 81.91)])
    found = detect_max_range(spike)
    assert (found.value, found.cutoff, found.count) == (81.91, 81.91, 300)
    noisy = np.concatenate([returns, rng.choice([51.14, 51.15, 51.16], 400)])
    assert detect_max_range(noisy).cutoff == pytest.approx(51.14)
    assert detect_max_range(noisy).value == pytest.approx(51.15, abs=0.011)
    # no spike: the largest readings are returns like the others
    assert math.isinf(detect_max_range(returns).cutoff)
    assert math.isinf(detect_max_range(np.zeros(0)).cutoff)


def test_stuck_beams() -> None:
    rng = np.random.default_rng(2)
    scans = rng.uniform(1.0, 10.0, (60, 181)).round(3)
    scans[:, 180] = 50.0
    scans[:3, 180] = 7.0
    assert list(stuck_beams(scans)) == [180]
    assert list(stuck_beams(scans[:10])) == []  # too few scans to tell
    still = np.repeat(scans[:1], 60, axis=0)  # a robot that never moves: all beams alike
    assert list(stuck_beams(still)) == []


def _office_scans(beam_offset: float, forward: float, seed: int) -> ScanSample:
    """Scans of a 361-beam laser driving loops in the office map, stated convention."""
    fmap = load_map(OFFICE_MAP)
    a, b = fmap.seg_start[fmap.seg_is_wall], fmap.seg_end[fmap.seg_is_wall]
    rng = np.random.default_rng(seed)
    # a loop through the south rooms and the corridor door: straight legs and turns
    way = np.array([[1.0, 3.2], [8.8, 3.2], [8.8, 1.0], [12.5, 1.0], [12.5, 3.3],
                    [5.5, 3.3], [5.5, 5.5], [3.0, 5.5], [1.2, 3.0]])
    poses: list[list[float]] = []
    for p, q in zip(way, np.roll(way, -1, axis=0), strict=True):
        th = math.atan2(q[1] - p[1], q[0] - p[0])
        if poses:  # turn on the spot in 15-degree steps
            th0 = poses[-1][2]
            turn = math.remainder(th - th0, math.tau)
            for k in range(1, int(abs(turn) // math.radians(15)) + 1):
                poses.append([p[0], p[1], th0 + math.copysign(math.radians(15) * k, turn)])
        steps = max(1, int(np.hypot(*(q - p)) / 0.25))
        poses += [[*(p + (q - p) * k / steps), th] for k in range(steps)]
    pose_arr = np.array(poses)
    bearings = beam_angles(361)
    ranges = np.empty((len(pose_arr), 361))
    for i, (x, y, th) in enumerate(pose_arr):
        eye = np.array([x + forward * math.cos(th), y + forward * math.sin(th)])
        ranges[i] = cast_rays(eye, th + bearings + beam_offset, a, b,
                              np.zeros((0, 2)), np.zeros(0))
    ranges += rng.normal(0.0, 0.01, ranges.shape)
    ranges[~np.isfinite(ranges)] = np.nan
    noisy = pose_arr + rng.normal(0.0, 1.0, pose_arr.shape) * [POSE_SD, POSE_SD, math.radians(0.1)]
    return ScanSample(ranges, noisy, bearings)


@pytest.mark.parametrize("offset_deg", [0.0, 0.5, -0.3])
def test_beam_offset_estimator_recovers_a_known_offset(offset_deg: float) -> None:
    """Within 0.1 deg, and within three of its own standard errors (0.04 deg here: the
    poses carry 5 mm and 0.1 deg of noise)."""
    sample = _office_scans(math.radians(offset_deg), 0.0, seed=5)
    est = estimate_offsets(sample)
    assert est.beam_pairs >= 50
    assert math.degrees(est.beam_se) < 0.05
    assert abs(est.beam - math.radians(offset_deg)) <= min(math.radians(0.1), 3 * est.beam_se)
    assert est.forward == pytest.approx(0.0, abs=0.01)
    assert significant(sample, est) == (offset_deg != 0.0)


def test_import_applies_a_significant_beam_offset(tmp_path: Path) -> None:
    """A CARMEN log written from simulated scans whose beams lie 0.5 deg off the convention."""
    sample = _office_scans(math.radians(0.5), 0.0, seed=7)
    lines = []
    for k, (r, (x, y, th)) in enumerate(zip(sample.ranges, sample.poses, strict=True)):
        ranges = " ".join(f"{v:.3f}" for v in np.where(np.isfinite(r), r, 81.91))
        t = 10.0 + 0.5 * k
        lines.append(f"FLASER 361 {ranges} {x:.5f} {y:.5f} {th:.5f} {x:.5f} {y:.5f} {th:.5f} "
                     f"{t:.3f} host {t:.3f}")
    log = tmp_path / "sim.log"
    log.write_text("\n".join(lines) + "\n")
    reader = read_carmen(log, CarmenOptions(poses_are_truth=True))
    ctx = _ctx(list(reader))
    assert ctx.values["carmen_beam_offset_source"] == "estimated"
    assert ctx.values["carmen_beam_offset_deg"] == pytest.approx(0.5, abs=0.1)
    assert "beam offset +0.5" in reader.stats.decided
    # the option overrides the estimate
    ctx = _ctx(list(read_carmen(log, CarmenOptions(beam_offset=0.0))))
    assert ctx.values["carmen_beam_offset_source"] == "option"
    assert ctx.values["carmen_beam_offset_deg"] == 0.0


def test_forward_offset_estimator_recovers_a_known_offset() -> None:
    est = estimate_offsets(_office_scans(0.0, 0.2, seed=6))
    assert est.forward_pairs >= 20
    assert est.forward == pytest.approx(0.2, abs=0.02)
    assert math.degrees(est.beam) == pytest.approx(0.0, abs=0.05)


# ---------------------------------------------------------------- the newer logger's lines

HOKUYO = (-math.radians(135.0), math.radians(0.25), 1081)  # first beam, step, count
MOUNT = np.array([0.22, -0.04, math.radians(3.0)])  # the laser on the robot


def _robotlaser_log(path: Path, raw: bool = True, flaser: bool = False) -> np.ndarray:
    """A robot driving across the office with a 270-degree laser mounted off its centre,
    written as the newer CARMEN logger writes it: each scan as ``RAWLASER1`` and again as
    ``ROBOTLASER1`` with the laser's and the robot's poses (logger stamps at 10 Hz, the
    ipc stamps 13 ms later), then an ``ODOM`` line repeating the robot's pose to the digit
    (stamped 0, as the corrected logs write them) and the odometry's own (optionally an
    old ``FLASER`` line too, its 181 beams the middle ones). The robot poses."""
    fmap = load_map(OFFICE_MAP)
    a, b = fmap.seg_start[fmap.seg_is_wall], fmap.seg_end[fmap.seg_is_wall]
    first, step, n = HOKUYO
    bearings = first + step * np.arange(n)
    robots = np.array([[1.5 + 0.08 * i, 3.2 + 0.005 * i, 0.06 * i] for i in range(36)])
    lines = ["# CARMEN Logfile", "PARAM robot_frontlaser_offset 0.22 nohost 0.0"]
    for i, robot in enumerate(robots):
        laser = compose(robot, MOUNT)
        r = cast_rays(laser[:2], laser[2] + bearings, a, b, np.zeros((0, 2)), np.zeros(0))
        r[~np.isfinite(r)] = 30.0
        t = 100.0 + 0.1 * i
        ranges = " ".join(f"{v:.4f}" for v in r)
        head = f"0 {first:.10f} {math.radians(270.0):.10f} {step:.12f} 30.0 0.01 0 {n} {ranges} 0"
        if raw:
            lines.append(f"RAWLASER1 {head} {t + 0.013:.6f} host {t:.6f}")
        poses = " ".join(f"{v:.8f}" for v in (*laser, *robot))
        lines.append(f"ROBOTLASER1 {head} {poses} 0.2 0.0 0.5 0.3 0.0 {t + 0.013:.6f} host "
                     f"{t:.6f}")
        if flaser:
            mid = " ".join(f"{v:.4f}" for v in r[180:361])
            lines.append(f"FLASER 181 {mid} {' '.join(f'{v:.8f}' for v in (*laser, *laser))} "
                         f"{t:.6f} host {t:.6f}")
        lines.append(f"ODOM {' '.join(f'{v:.8f}' for v in robot)} 0 0 0 0 host 0")
        lines.append(f"ODOM {robot[0]:.6f} {robot[1]:.6f} {robot[2]:.6f} 0 0 0 "
                     f"{t + 0.063:.6f} host {t + 0.05:.6f}")
    path.write_text("\n".join(lines) + "\n")
    return robots


def _to_walls(points: np.ndarray) -> np.ndarray:
    """Each point's distance to the nearest wall of the office map, metres."""
    fmap = load_map(OFFICE_MAP)
    walls = fmap.seg_is_wall
    dist: np.ndarray = point_segment_distance(points, fmap.seg_start[walls],
                                              fmap.seg_end[walls]).min(axis=1)
    return dist


@pytest.mark.parametrize("flaser", [False, True])
def test_robotlaser_lines_put_the_scans_on_the_walls_from_the_robots_pose(
        tmp_path: Path, flaser: bool) -> None:
    """Every beam at the line's own bearing, the points moved from the laser to the robot
    by the mounting the two poses give: at the robot's pose (the ground truth written)
    they lie on the walls they were cast against. The RAWLASER1 repeats (and FLASER lines,
    when a log has both) are ignored, counted."""
    log = tmp_path / "new.log"
    robots = _robotlaser_log(log, flaser=flaser)
    reader = read_carmen(log, CarmenOptions(poses_are_truth=True, laser_offset=0.5))
    recs = list(reader)
    scans, truth = _of(recs, RangePointsRecord), _of(recs, GroundTruthRecord)
    assert len(scans) == len(truth) == len(robots)
    np.testing.assert_allclose([g.pose.to_array() for g in truth], robots, atol=1e-7)
    # the logger clock, not the ipc one
    np.testing.assert_allclose([r.t for r in scans], 100.0 + 0.1 * np.arange(len(robots)))
    for scan, g in zip(scans, truth, strict=True):
        assert len(scan.points) == HOKUYO[2]
        on = transform_points(g.pose.to_array(), scan.points)
        assert np.max(_to_walls(on)) < 1e-3
    assert reader.stats.ignored["RAWLASER1 lines (the ROBOTLASER1 lines hold the same scans)"] \
        == len(robots)
    if flaser:
        assert reader.stats.ignored["FLASER lines (the ROBOTLASER1 lines hold the same scans)"] \
            == len(robots)
    ctx = _of(recs, ContextRecord)[0].values
    assert ctx["carmen_beams"] == f"1081 x{len(robots)}"
    assert ctx["carmen_repeats_ignored"] == len(robots)
    assert ctx["carmen_time_source"] == "logger"
    # matched at the laser's poses (not the robot's, 22 cm behind), the scans show the
    # laser where its pose is
    assert abs(ctx["carmen_forward_offset_estimate_m"]) < 0.005
    assert not reader.stats.malformed
    assert len(_of(recs, OdometryRecord)) == len(robots)


def test_rawlaser_lines_alone_are_scans_in_the_laser_frame(tmp_path: Path) -> None:
    log = tmp_path / "raw.log"
    _robotlaser_log(log)
    # a raw log: no ROBOTLASER1 lines, no ODOM lines repeating their poses
    text = [ln for ln in log.read_text().splitlines()
            if not ln.startswith("ROBOTLASER1") and not ln.endswith("host 0")]
    log.write_text("\n".join(text) + "\n")
    reader = read_carmen(log, CarmenOptions(poses_are_truth=True))
    recs = list(reader)
    scans = _of(recs, RangePointsRecord)
    assert len(scans) == 36
    np.testing.assert_allclose([r.t for r in scans], 100.0 + 0.1 * np.arange(36))  # logger's
    assert not _of(recs, GroundTruthRecord)  # the lines have no pose
    # they carry no odometry either: the ODOM lines are the log's odometry
    ctx = _of(recs, ContextRecord)[0].values
    assert ctx["carmen_odometry_source"] == "ODOM lines"
    # the first beam at -135 deg of the laser, read as the robot frame
    p = scans[0].points
    assert math.atan2(p[0, 1], p[0, 0]) == pytest.approx(-math.radians(135.0), abs=1e-6)


@pytest.mark.parametrize(("line", "message"), [
    ("ROBOTLASER1 0 -1.57 3.14 0.01", "ROBOTLASER1: no beam count in field 9"),
    ("ROBOTLASER1 0 -1.57 3.14 0.01 30 0.01 0 2.5 1 2",
     "ROBOTLASER1: field 9 (beam count) is not a count: '2.5'"),
    ("ROBOTLASER1 0 -1.57 3.14 0.0 30 0.01 0 2 1 2 0 " + "0 " * 11 + "1.0 host 1.0",
     "ROBOTLASER1: beams at -1.57 + k * 0.0 rad: not within a turn (field 3, the first "
     "beam, and field 5, the resolution)"),
    ("ROBOTLASER1 0 -1.57 3.14 0.01 30 0.01 0 1e12 1 2 0",
     "ROBOTLASER1: beam count 1000000000000 out of range (1 to 100000)"),
    ("ROBOTLASER1 0 -1.57 3.14 0.01 30 0.01 0 2 1 2 x",
     "ROBOTLASER1: field 12 (remission count) is not a count"),
    ("ROBOTLASER1 0 -1.57 3.14 0.01 30 0.01 0 2 1 2 0 0 0 0",
     "ROBOTLASER1: expected 26 fields for 2 beams and 0 remissions, found 15"),
    ("RAWLASER1 0 -1.57 3.14 0.01 30 0.01 0 2 1 x 0 1.0 host 1.0",
     "RAWLASER1: field 11 is not a number: 'x'"),
])
def test_malformed_robotlaser_lines_are_named(tmp_path: Path, line: str, message: str) -> None:
    text = CSAIL.read_text().splitlines()
    log = tmp_path / "bad.log"
    log.write_text("\n".join([*text[:6], line, *text[6:]]) + "\n")
    reader = read_carmen(log)
    assert len(_of(list(reader), RangePointsRecord)) == 5
    assert [m for _, m in reader.stats.malformed] == [f"{log}:7: {message}"]


def test_a_second_beam_layout_of_the_same_count_is_refused(tmp_path: Path) -> None:
    log = tmp_path / "two.log"
    _robotlaser_log(log, raw=False)
    text = log.read_text().splitlines()
    i = next(k for k, ln in enumerate(text) if ln.startswith("ROBOTLASER1"))
    tokens = text[i].split()
    tokens[2] = "-2.0"
    text.append(" ".join(tokens))
    log.write_text("\n".join(text) + "\n")
    reader = read_carmen(log)
    list(reader)
    (lineno, msg), = reader.stats.malformed
    assert lineno == len(text)
    assert msg.endswith("ROBOTLASER1: beams at -2 + k * 0.00436332 rad, not as the log's first "
                        "scan of 1081 beams (-2.35619 + k * 0.00436332)")
