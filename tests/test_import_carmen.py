"""CARMEN import on real lines (tests/data/carmen) and on crafted bad lines."""

from __future__ import annotations

import gzip
import math
from pathlib import Path

import numpy as np
import pytest

from fusion.errors import InputError
from fusion.geometry import relative
from fusion.importers.carmen import CarmenOptions, beam_angles, read_carmen
from fusion.importers.common import SyntheticOdometry, SyntheticOdometryModel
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

DATA = Path(__file__).parent / "data" / "carmen"
FREIBURG = DATA / "freiburg-079-head.log"
INTEL = DATA / "intel-head.log"
SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "carmen"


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
    ("FLASER 200 " + "1.0 " * 200 + "0 0 0 0 0 0 1.0 host 1.0",
     "FLASER: unsupported beam count 200 (expected 180, 181, 360 or 361)"),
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
        f"{junk}:0:0: (file): no FLASER, RLASER, ODOM or TRUEPOS line could be read: "
        "not a CARMEN log?"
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
