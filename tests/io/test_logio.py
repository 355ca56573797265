"""fusion.logio: grouping into cycles, bad and late lines, writers, round trips."""

from __future__ import annotations

import gzip
import io
import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from unchecked_values import unchecked

from fusion.errors import InputError
from fusion.logio import (
    CycleReader,
    EstimatesWriter,
    LogWarning,
    LogWriter,
    read_cycles,
    read_estimates,
    read_records,
    record_to_dict,
)
from fusion.types import (
    CompassRecord,
    ContextRecord,
    Cycle,
    Estimate,
    EventRecord,
    GroundTruthRecord,
    ImageRecord,
    InitialPoseRecord,
    LandmarkObservation,
    LandmarksRecord,
    Mode,
    OdometryRecord,
    Pose,
    RangePointsRecord,
    Record,
)


def odo(t: float, x: float = 0.0) -> dict[str, Any]:
    return {"t": t, "type": "odometry", "pose": [x, 0.0, 0.0]}


def compass(t: float, h: float = 0.1) -> dict[str, Any]:
    return {"t": t, "type": "compass", "heading": h}


def text(*rows: dict[str, Any] | str) -> str:
    return "".join((r if isinstance(r, str) else json.dumps(r)) + "\n" for r in rows)


@pytest.fixture
def in_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Run in tmp_path so messages name ``log.jsonl`` as the user gave it."""
    monkeypatch.chdir(tmp_path)
    return tmp_path


def write_log(*rows: dict[str, Any] | str, name: str = "log.jsonl") -> str:
    Path(name).write_text(text(*rows))
    return name


def cycles_of(*rows: dict[str, Any] | str) -> tuple[list[Cycle], CycleReader]:
    reader = read_cycles(io.StringIO(text(*rows)))
    return list(reader), reader


def lines_of(records: tuple[Record, ...]) -> list[int]:
    return [r.line for r in records]


# --------------------------------------------------------------------------- grouping


def test_same_t_records_after_the_odometry_belong_to_its_cycle() -> None:
    cycles, reader = cycles_of(
        odo(1.0),  # line 1
        compass(1.0),  # line 2: same t, after the odometry record in the file
        {"t": 1.0, "type": "range_points", "points": [[1.0, 2.0]]},  # line 3
        odo(2.0),  # line 4
        compass(2.5),  # line 5: after the last cycle: trailing
    )
    assert [c.t for c in cycles] == [1.0, 2.0]
    assert lines_of(cycles[0].records) == [2, 3]
    assert cycles[0].odometry.line == 1
    assert cycles[1].records == ()
    assert [c.index for c in cycles] == [0, 1]
    assert reader.stats.trailing == 1
    assert reader.stats.cycles == 2


def test_records_between_cycles_go_to_the_later_one_sorted_by_t() -> None:
    cycles, _ = cycles_of(
        odo(1.0),  # 1
        compass(1.5),  # 2: between the cycles
        compass(1.2),  # 3: between, earlier stamp but later in the file
        compass(1.5, 0.2),  # 4: same stamp as line 2: file order kept
        odo(2.0),  # 5
        compass(1.7),  # 6: after cycle 2.0 in the file, stamped before it: still its own
        compass(2.0),  # 7
        odo(3.0),  # 8
    )
    assert lines_of(cycles[1].records) == [3, 2, 4, 6, 7]
    assert [r.t for r in cycles[1].records] == [1.2, 1.5, 1.5, 1.7, 2.0]
    assert cycles[1].late == ()
    assert cycles[2].records == ()


def test_records_before_the_first_odometry_join_the_first_cycle() -> None:
    cycles, _ = cycles_of(
        {"t": 0.0, "type": "initial_pose", "pose": [1.0, 2.0, 0.5]},
        compass(0.0),
        odo(0.0),
    )
    assert len(cycles) == 1
    assert [r.type for r in cycles[0].records] == ["initial_pose", "compass"]


def test_late_records_go_to_the_next_cycle_and_are_counted() -> None:
    cycles, reader = cycles_of(
        odo(1.0),  # 1
        odo(2.0),  # 2: closes cycle 1.0 (a later stamp)
        compass(0.5),  # 3: earlier than the emitted cycle 1.0: late
        compass(1.5),  # 4: after 1.0, not late: in cycle 2.0
        odo(3.0),  # 5
    )
    assert lines_of(cycles[1].records) == [4]
    assert lines_of(cycles[1].late) == [3]
    assert cycles[0].late == ()
    assert cycles[2].late == ()
    assert reader.stats.late == 1
    assert reader.stats.late_used == 0
    assert reader.stats.late_dropped == 0


def test_record_at_an_emitted_cycles_time_is_not_late() -> None:
    # Stamped exactly at cycle 1.0 but read after it was emitted: not earlier than the
    # last cycle, so it goes to the next cycle's records.
    cycles, reader = cycles_of(odo(1.0), compass(1.5), compass(1.0), odo(2.0))
    assert lines_of(cycles[1].records) == [3, 2]
    assert reader.stats.late == 0


def test_odometry_going_back_in_time_is_a_bad_line() -> None:
    seen: list[LogWarning] = []
    rows = (
        odo(1.0),  # 1
        odo(2.0),  # 2
        compass(2.0),  # 3
        odo(3.0),  # 4
        compass(3.5),  # 5: closes cycle 3.0
        odo(1.5),  # 6: earlier than the previous odometry record: skipped, a bad line
        compass(0.2),  # 7: late, handed to the next cycle
        odo(4.0),  # 8
    )
    reader = read_cycles(io.StringIO(text(*rows)), on_warning=seen.append)
    cycles = list(reader)
    assert [c.t for c in cycles] == [1.0, 2.0, 3.0, 4.0]
    assert [c.odometry.line for c in cycles] == [1, 2, 4, 8]
    assert lines_of(cycles[3].records) == [5]
    assert lines_of(cycles[3].late) == [7]
    s = reader.stats
    assert (s.cycles, s.late, s.bad_lines, s.records, s.backwards) == (4, 1, 1, 7, 1)
    assert [w.message for w in seen] == [
        "<stream>:6: odometry.t: 1.5 is earlier than the previous odometry record's 3.0 "
        "(the clock does not go back)"
    ]


def test_odometry_going_back_within_the_look_ahead_is_a_bad_line_too() -> None:
    # Line 2 arrives before cycle 1.0 is complete, but is stamped before line 1: skipped;
    # the compass record at 0.99 still belongs to cycle 1.0
    cycles, reader = cycles_of(odo(1.0), odo(0.98), compass(0.99), odo(2.0))
    assert [c.t for c in cycles] == [1.0, 2.0]
    assert lines_of(cycles[0].records) == [3]
    assert (reader.stats.late, reader.stats.bad_lines) == (0, 1)


def test_odometry_going_back_in_time_is_an_error_when_strict() -> None:
    with pytest.raises(InputError, match=r"^<stream>:2:0: odometry\.t: 0\.98 is earlier"):
        list(read_cycles(io.StringIO(text(odo(1.0), odo(0.98), odo(2.0))), strict=True))


def test_two_odometry_records_at_one_t_make_two_cycles_the_first_gets_the_records() -> None:
    cycles, reader = cycles_of(
        compass(0.5),  # 1
        odo(1.0, x=1.0),  # 2
        compass(1.0),  # 3
        odo(1.0, x=2.0),  # 4
        compass(1.0, 0.3),  # 5
        odo(2.0),  # 6
    )
    assert [c.t for c in cycles] == [1.0, 1.0, 2.0]
    assert [c.odometry.pose.x for c in cycles[:2]] == [1.0, 2.0]
    assert lines_of(cycles[0].records) == [1, 3, 5]
    assert cycles[1].records == ()
    assert reader.stats.late == 0


def test_late_records_after_the_last_cycle_are_trailing() -> None:
    cycles, reader = cycles_of(odo(1.0), odo(2.0), compass(2.5), compass(1.5), compass(0.1))
    assert len(cycles) == 2
    assert reader.stats.trailing == 3
    assert reader.stats.late == 2  # 1.5 and 0.1 are earlier than the last cycle 2.0


def test_a_log_without_odometry_makes_no_cycle() -> None:
    cycles, reader = cycles_of(compass(1.0), compass(2.0))
    assert cycles == []
    assert reader.stats.trailing == 2
    assert reader.stats.records == 2


class CountingLines:
    """A text stream that counts the lines handed out, to see how far the reader looked."""

    def __init__(self, content: str) -> None:
        self.lines = content.splitlines(keepends=True)
        self.taken = 0

    def __iter__(self) -> Iterator[str]:
        for line in self.lines:
            self.taken += 1
            yield line


def test_reader_streams_looking_ahead_only_to_the_next_timestamp() -> None:
    rows = []
    for i in range(1000):
        rows += [compass(i + 0.5), odo(i + 1.0), compass(i + 1.0)]
    stream = CountingLines(text(*rows))
    reader = read_cycles(stream)  # type: ignore[arg-type]
    first = next(reader)
    assert first.t == 1.0
    assert lines_of(first.records) == [1, 3]
    assert stream.taken == 4  # up to the first record stamped later than 1.0
    next(reader)
    assert stream.taken == 7
    reader.close()


T_VALUES = st.sampled_from([0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0])
ROW = st.one_of(
    st.builds(odo, T_VALUES),
    st.builds(compass, T_VALUES),
    st.just("{broken"),
    st.just(""),
    st.builds(lambda t: {"t": t, "type": "sonar"}, T_VALUES),
    st.builds(lambda t: {"t": t, "type": "sync"}, T_VALUES),
)


@settings(max_examples=150, deadline=None)
@given(st.lists(ROW, max_size=40))
def test_exactly_one_cycle_per_valid_odometry_record_and_every_record_once(
    rows: list[dict[str, Any] | str],
) -> None:
    cycles, reader = cycles_of(*rows)
    s = reader.stats
    odometry_lines = []  # those not stamped before the previous one taken
    last = -math.inf
    for i, r in enumerate(rows):
        if isinstance(r, dict) and r["type"] == "odometry" and r["t"] >= last:
            odometry_lines.append(i + 1)
            last = r["t"]
    # one cycle per odometry record, in their file order, each at its own t
    assert [c.odometry.line for c in cycles] == odometry_lines
    assert all(c.t == c.odometry.t for c in cycles)
    assert [c.index for c in cycles] == list(range(len(cycles)))
    # every valid record in exactly one place
    placed = [c.odometry.line for c in cycles]
    for c in cycles:
        placed += lines_of(c.records) + lines_of(c.late)
    assert len(placed) == len(set(placed))
    assert len(placed) + s.trailing == s.records
    assert s.lines == (s.records + s.syncs + s.bad_lines + s.blank_lines
                       + sum(s.unknown_types.values()))
    assert s.lines == len(rows)
    assert s.syncs == sum(1 for r in rows if isinstance(r, dict) and r["type"] == "sync")
    # within a cycle: sorted by t, file order among equal stamps; never in the future;
    # never earlier than the clock; late records earlier than the clock
    clock = -math.inf
    for c in cycles:
        keys = [(r.t, r.line) for r in c.records]
        assert keys == sorted(keys)
        assert all(clock <= r.t <= c.t for r in c.records)
        assert all(r.t < clock for r in c.late)
        assert all(not isinstance(r, OdometryRecord) for r in c.records + c.late)
        clock = max(clock, c.t)


# --------------------------------------------------------------------------- bad lines

BAD_LINES = [
    # (line, warning text after "log.jsonl:2: ", strict column)
    ('{"t": 1.0, "type": "odometry", "pose": [1', "(line): invalid JSON at column 42: "
     "unexpected end of data", 42),
    ("{'t': 1.0}", "(line): invalid JSON at column 2: unexpected character, expected a string "
     "key", 2),
    ('{"t": 1.0} {"t": 2.0}', "(line): invalid JSON at column 12: unexpected content after "
     "document", 12),
    ("[1, 2]", "(line): expected a JSON object, got an array of 2", 0),
    ('"odometry"', "(line): expected a JSON object, got a string", 0),
    ("3.5", "(line): expected a JSON object, got a number", 0),
    ("null", "(line): expected a JSON object, got null", 0),
    ('{"t": 1.0, "pose": [0, 0, 0]}', "(record): missing key 'type'", 0),
    ('{"t": 1.0, "type": 3}', "type: expected a string, got a number", 0),
    ('{"type": "odometry", "pose": [0, 0, 0]}', "odometry: missing key 't'", 0),
    ('{"t": "12.5", "type": "odometry", "pose": [0, 0, 0]}',
     "odometry.t: expected a number, got a string", 0),
    ('{"t": true, "type": "odometry", "pose": [0, 0, 0]}',
     "odometry.t: expected a number, got true", 0),
    ('{"t": null, "type": "compass", "heading": 0}', "compass.t: expected a number, got null", 0),
    ('{"t": NaN, "type": "odometry", "pose": [0, 0, 0]}',
     "(line): non-finite number NaN at column 7 (JSON has no NaN or Infinity)", 7),
    ('{"t": 1, "type": "odometry", "pose": [Infinity, 0, 0]}',
     "(line): non-finite number Infinity at column 39 (JSON has no NaN or Infinity)", 39),
    ('{"t": 1, "type": "odometry", "pose": [0, -Infinity, 0]}',
     "(line): non-finite number -Infinity at column 42 (JSON has no NaN or Infinity)", 42),
    ('{"t": 1, "type": "odometry", "pose": [0, 0, 0], "extra": NaN}',
     "(line): non-finite number NaN at column 58 (JSON has no NaN or Infinity)", 58),
    ('{"t": 1, "type": "odometry", "pose": [1e999, 0, 0]}',
     "(line): number at column 39 overflows to infinity", 39),
    ('{"t": 1, "type": "odometry"}', "odometry: missing key 'pose'", 0),
    ('{"t": 1, "type": "odometry", "pose": [0, 0]}',
     "odometry.pose: expected [x, y, theta], got an array of 2", 0),
    ('{"t": 1, "type": "odometry", "pose": {"x": 0}}',
     "odometry.pose: expected [x, y, theta], got an object", 0),
    ('{"t": 1, "type": "ground_truth", "pose": [0, "1", 0]}',
     "ground_truth.pose[1]: expected a number, got a string", 0),
    ('{"t": 1, "type": "initial_pose", "pose": [0, 0, false]}',
     "initial_pose.pose[2]: expected a number, got false", 0),
    ('{"t": 1, "type": "initial_pose", "pose": [0, 0, 0], "cov": [1, 2]}',
     "initial_pose.cov: expected a 3x3 array, got an array of 2", 0),
    ('{"t": 1, "type": "initial_pose", "pose": [0, 0, 0], "cov": [[1,0,0],[0,1],[0,0,1]]}',
     "initial_pose.cov[1]: expected an array of 3 numbers, got an array of 2", 0),
    ('{"t": 1, "type": "initial_pose", "pose": [0, 0, 0], "cov": [[1,0,0],[0,1,0],[0,0,"x"]]}',
     "initial_pose.cov[2][2]: expected a number, got a string", 0),
    ('{"t": 1, "type": "initial_pose", "pose": [0, 0, 0], "cov": [[1,0,0],[0,-1,0],[0,0,1]]}',
     "initial_pose.cov: negative variance on the diagonal", 0),
    ('{"t": 1, "type": "compass"}', "compass: missing key 'heading'", 0),
    ('{"t": 1, "type": "compass", "heading": "north"}',
     "compass.heading: expected a number, got a string", 0),
    ('{"t": 1, "type": "compass", "heading": 0.5, "field_strength": "high"}',
     "compass.field_strength: expected a number or null, got a string", 0),
    ('{"t": 1, "type": "range_points"}', "range_points: missing key 'points'", 0),
    ('{"t": 1, "type": "range_points", "points": {"x": 1}}',
     "range_points.points: expected an array of [x, y] points, got an object", 0),
    ('{"t": 1, "type": "range_points", "points": [[1, 2], [3, 4, 5]]}',
     "range_points.points[1]: expected [x, y], got an array of 3", 0),
    ('{"t": 1, "type": "range_points", "points": [[1, 2], 3]}',
     "range_points.points[1]: expected [x, y], got a number", 0),
    ('{"t": 1, "type": "range_points", "points": [[1, 2], "ab"]}',
     "range_points.points[1]: expected [x, y], got a string", 0),
    ('{"t": 1, "type": "range_points", "points": [[1, 2], [3, "4"]]}',
     "range_points.points[1][1]: expected a number, got a string", 0),
    ('{"t": 1, "type": "range_points", "points": [[1, 2], [true, 4]]}',
     "range_points.points[1][0]: expected a number, got true", 0),
    ('{"t": 1, "type": "range_points", "points": [[1, 2], [null, 4]]}',
     "range_points.points[1][0]: expected a number, got null", 0),
    ('{"t": 1, "type": "range_points", "points": [[1, 2], [[3], 4]]}',
     "range_points.points[1][0]: expected a number, got an array of 1", 0),
    ('{"t": 1, "type": "landmarks"}', "landmarks: missing key 'observations'", 0),
    ('{"t": 1, "type": "landmarks", "observations": {}}',
     "landmarks.observations: expected an array, got an object", 0),
    ('{"t": 1, "type": "landmarks", "observations": [7]}',
     "landmarks.observations[0]: expected an object, got a number", 0),
    ('{"t": 1, "type": "landmarks", "observations": [{"bearing": 0.1}]}',
     "landmarks.observations[0]: missing key 'kind'", 0),
    ('{"t": 1, "type": "landmarks", "observations": [{"kind": "corner", "bearing": 0},'
     ' {"kind": "ball", "bearing": 0.1}]}',
     'landmarks.observations[1].kind: expected "goal_post" or "corner", got "ball"', 0),
    ('{"t": 1, "type": "landmarks", "observations": [{"kind": 1, "bearing": 0.1}]}',
     'landmarks.observations[0].kind: expected "goal_post" or "corner", got a number', 0),
    ('{"t": 1, "type": "landmarks", "observations": [{"kind": "corner"}]}',
     "landmarks.observations[0]: missing key 'bearing'", 0),
    ('{"t": 1, "type": "landmarks", "observations": [{"kind": "corner", "bearing": "0"}]}',
     "landmarks.observations[0].bearing: expected a number, got a string", 0),
    ('{"t": 1, "type": "landmarks", "observations": [{"kind": "corner", "bearing": 0, '
     '"range": [1]}]}',
     "landmarks.observations[0].range: expected a number or null, got an array of 1", 0),
    ('{"t": 1, "type": "landmarks", "observations": [{"kind": "corner", "bearing": 0, '
     '"id": 4}]}',
     "landmarks.observations[0].id: expected a string or null, got a number", 0),
    ('{"t": 1, "type": "landmarks", "observations": [{"kind": "corner", "bearing": 0, '
     '"color": true}]}',
     "landmarks.observations[0].color: expected a string or null, got true", 0),
    ('{"t": 1, "type": "landmarks", "observations": [{"kind": "corner", "bearing": 0, '
     '"shape": {}}]}',
     "landmarks.observations[0].shape: expected a string or null, got an object", 0),
    ('{"t": 1, "type": "context"}', "context: missing key 'values'", 0),
    ('{"t": 1, "type": "context", "values": [1]}',
     "context.values: expected an object, got an array of 1", 0),
    ('{"t": 1, "type": "context", "values": {"task": "kick", "robots": [1, 2]}}',
     "context.values.robots: expected a JSON scalar (true, false, a number, a string or null), "
     "got an array of 2", 0),
    ('{"t": 1, "type": "context", "values": {"pos": {"x": 1}}}',
     "context.values.pos: expected a JSON scalar (true, false, a number, a string or null), "
     "got an object", 0),
    ('{"t": 1, "type": "image"}', "image: missing key 'path'", 0),
    ('{"t": 1, "type": "image", "path": 3}', "image.path: expected a non-empty string, got a "
     "number", 0),
    ('{"t": 1, "type": "image", "path": ""}', "image.path: expected a non-empty string, got an "
     "empty string", 0),
    ('{"t": 1, "type": "event"}', "event: missing key 'kind'", 0),
    ('{"t": 1, "type": "event", "kind": 3}', "event.kind: expected a non-empty string, got a "
     "number", 0),
    ('{"t": 1, "type": "event", "kind": "crash", "values": []}',
     "event.values: expected an object, got an array of 0", 0),
    ('{"t": 1, "type": "event", "kind": "crash", "values": {"dx": [1]}}',
     "event.values.dx: expected a JSON scalar (true, false, a number, a string or null), got "
     "an array of 1", 0),
]


@pytest.mark.parametrize(("line", "message", "col"), BAD_LINES)
def test_bad_line_is_skipped_with_its_warning(in_tmp: Path, line: str, message: str,
                                              col: int) -> None:
    path = write_log(odo(0.0), line, odo(1.0))
    seen: list[LogWarning] = []
    reader = read_cycles(path, on_warning=seen.append)
    cycles = list(reader)
    assert [c.t for c in cycles] == [0.0, 1.0]  # the replay goes on
    expected = LogWarning(2, f"log.jsonl:2: {message}")
    assert reader.stats.warnings == [expected]
    assert seen == [expected]
    assert reader.stats.bad_lines == 1
    assert reader.stats.records == 2
    assert str(expected) == expected.message


@pytest.mark.parametrize(("line", "message", "col"), BAD_LINES)
def test_strict_raises_at_the_first_bad_line(in_tmp: Path, line: str, message: str,
                                             col: int) -> None:
    path = write_log(odo(0.0), line, "also bad", odo(1.0))
    reader = read_cycles(path, strict=True)
    with pytest.raises(InputError) as exc:
        list(reader)
    assert str(exc.value) == f"log.jsonl:2:{col}: {message}"
    (problem,) = exc.value.problems
    assert (problem.file, problem.line, problem.col) == ("log.jsonl", 2, col)


def test_strict_read_records_raises_too(in_tmp: Path) -> None:
    path = write_log(odo(0.0), '{"t": 1, "type": "odometry"}')
    with pytest.raises(InputError, match=r"^log\.jsonl:2:0: odometry: missing key 'pose'$"):
        list(read_records(path, strict=True))


def test_invalid_utf8_is_a_bad_line(in_tmp: Path) -> None:
    Path("log.jsonl").write_bytes(b'{"t": 0, "type": "odometry", "pose": [0, 0, 0]}\n'
                                  b'{"t": 1, "type": "compass", "heading": 0, "n": "\xff"}\n')
    reader = read_records("log.jsonl")
    assert [r.type for r in reader] == ["odometry"]
    assert [w.message for w in reader.stats.warnings] == [
        "log.jsonl:2: (line): not valid UTF-8 text"
    ]


def test_blank_lines_are_skipped_silently_and_counted() -> None:
    cycles, reader = cycles_of(odo(0.0), "", "   ", "\t", odo(1.0), "")
    assert len(cycles) == 2
    assert reader.stats.blank_lines == 4
    assert reader.stats.warnings == []
    assert reader.stats.bad_lines == 0
    assert reader.stats.lines == 6


def test_crlf_line_ends_and_a_byte_order_mark_are_accepted(in_tmp: Path) -> None:
    Path("log.jsonl").write_bytes(
        b'\xef\xbb\xbf{"t": 0, "type": "odometry", "pose": [0, 0, 0]}\r\n'
        b'{"t": 1, "type": "odometry", "pose": [1, 0, 0]}\r\n'
    )
    reader = read_cycles("log.jsonl")
    assert [c.t for c in reader] == [0.0, 1.0]
    assert reader.stats.bad_lines == 0


def test_a_byte_order_mark_after_line_one_is_a_bad_line() -> None:
    reader = read_records(io.BytesIO(b"\n\xef\xbb\xbf" + json.dumps(odo(0.0)).encode()))
    assert list(reader) == []
    assert [w.message for w in reader.stats.warnings] == [
        "<stream>:2: (line): invalid JSON at column 1: UTF-8 byte order mark (BOM) is not "
        "supported"
    ]


def test_unknown_types_are_counted_not_bad_even_when_strict() -> None:
    rows = (odo(0.0), {"t": 0.5, "type": "sonar", "r": [1]}, {"t": 0.6, "type": "sonar"},
            {"t": 0.7, "type": "imu"}, odo(1.0))
    reader = read_cycles(io.StringIO(text(*rows)), strict=True)
    cycles = list(reader)
    assert len(cycles) == 2
    assert cycles[1].records == ()
    assert dict(reader.stats.unknown_types) == {"sonar": 2, "imu": 1}
    assert reader.stats.bad_lines == 0
    assert reader.stats.skipped == 3


def test_unknown_type_with_a_bad_t_is_a_bad_line() -> None:
    reader = read_records(io.StringIO(text({"t": "x", "type": "sonar"})))
    assert list(reader) == []
    assert [w.message for w in reader.stats.warnings] == [
        "<stream>:1: sonar.t: expected a number, got a string"
    ]


def test_extra_keys_are_ignored() -> None:
    (rec,) = read_records(io.StringIO(text(
        {"t": 1, "type": "odometry", "pose": [1, 2, 3], "frame": "odom", "seq": 7,
         "nested": {"deep": [1, None]}}
    )))
    assert isinstance(rec, OdometryRecord)
    assert rec.pose == Pose(1.0, 2.0, 3.0)
    assert rec.t == 1.0
    assert isinstance(rec.t, float)


def test_warnings_name_the_file_and_the_line_and_stats_add_up(in_tmp: Path) -> None:
    path = write_log(odo(0.0), "{", "", compass(0.5), {"t": 1, "type": "x"}, "[]",
                     {"t": 1, "type": "odometry"}, odo(1.0))
    reader = read_cycles(path)
    list(reader)
    s = reader.stats
    assert [w.line for w in s.warnings] == [2, 6, 7]
    assert [w.message for w in s.warnings] == [
        "log.jsonl:2: (line): invalid JSON at column 2: unexpected end of data",
        "log.jsonl:6: (line): expected a JSON object, got an array of 0",
        "log.jsonl:7: odometry: missing key 'pose'",
    ]
    assert (s.lines, s.records, s.bad_lines, s.blank_lines, s.cycles) == (8, 3, 3, 1, 2)
    assert s.unknown_types == {"x": 1}


def test_every_record_carries_its_line() -> None:
    recs = list(read_records(io.StringIO(text(odo(0.0), "", compass(0.1), "{", odo(1.0)))))
    assert [(r.type, r.line) for r in recs] == [("odometry", 1), ("compass", 3), ("odometry", 5)]


def test_optional_fields_and_null_optionals() -> None:
    recs = list(read_records(io.StringIO(text(
        {"t": 0, "type": "initial_pose", "pose": [1, 2, 0.5]},
        {"t": 0, "type": "initial_pose", "pose": [1, 2, 0.5], "cov": None},
        {"t": 0, "type": "compass", "heading": 0.5, "field_strength": 48},
        {"t": 0, "type": "compass", "heading": 0.5, "field_strength": None},
        {"t": 0, "type": "landmarks", "observations": [
            {"kind": "corner", "bearing": 0.2, "range": None, "shape": "L"},
            {"kind": "goal_post", "bearing": -0.2, "range": 3, "id": "gy1", "color": "yellow"},
        ]},
        {"t": 0, "type": "range_points", "points": []},
        {"t": 0, "type": "context", "values": {"task": "kick", "crash": True, "d": 0.6,
                                               "n": 2, "none": None}},
        {"t": 0, "type": "image", "path": "img/0001.png"},
    ))))
    a, b, c, d, lm, rp, ctx, img = recs
    assert isinstance(a, InitialPoseRecord)
    assert a.cov is None
    assert isinstance(b, InitialPoseRecord)
    assert b.cov is None
    assert isinstance(c, CompassRecord)
    assert c.field_strength == 48.0
    assert isinstance(d, CompassRecord)
    assert d.field_strength is None
    assert isinstance(lm, LandmarksRecord)
    assert lm.observations == (
        LandmarkObservation("corner", 0.2, shape="L"),
        LandmarkObservation("goal_post", -0.2, 3.0, "gy1", "yellow"),
    )
    assert isinstance(rp, RangePointsRecord)
    assert rp.points.shape == (0, 2)
    assert isinstance(ctx, ContextRecord)
    assert dict(ctx.values) == {"task": "kick", "crash": True, "d": 0.6, "n": 2, "none": None}
    with pytest.raises(TypeError):
        ctx.values["task"] = "x"  # type: ignore[index]
    assert isinstance(img, ImageRecord)
    assert img.path == "img/0001.png"


def test_points_are_a_read_only_float_array() -> None:
    (rec,) = read_records(io.StringIO(text(
        {"t": 0, "type": "range_points", "points": [[1, 2.5], [-3, 4], [0.25, 0]]}
    )))
    assert isinstance(rec, RangePointsRecord)
    assert rec.points.dtype == np.float64
    np.testing.assert_array_equal(rec.points, [[1.0, 2.5], [-3.0, 4.0], [0.25, 0.0]])
    with pytest.raises(ValueError, match="read-only"):
        rec.points[0, 0] = 9.0


def test_pose_heading_is_wrapped_on_reading() -> None:
    (rec,) = read_records(io.StringIO(text({"t": 0, "type": "odometry",
                                             "pose": [0, 0, 3 * math.pi / 2]})))
    assert isinstance(rec, OdometryRecord)
    assert rec.pose.theta == pytest.approx(-math.pi / 2)


def test_stored_warnings_are_capped_but_all_counted(monkeypatch: pytest.MonkeyPatch) -> None:
    import fusion.logio as logio

    monkeypatch.setattr(logio, "MAX_STORED_WARNINGS", 3)
    seen: list[LogWarning] = []
    reader = read_records(io.StringIO("x\n" * 5), on_warning=seen.append)
    assert list(reader) == []
    assert len(reader.stats.warnings) == 3
    assert len(seen) == 5
    assert reader.stats.bad_lines == 5


# --------------------------------------------------------------------------- files


def test_gz_input(in_tmp: Path) -> None:
    with gzip.open("log.jsonl.gz", "wt") as f:
        f.write(text(odo(0.0), compass(0.5), odo(1.0)))
    reader = read_cycles("log.jsonl.gz")
    cycles = list(reader)
    assert [c.t for c in cycles] == [0.0, 1.0]
    assert lines_of(cycles[1].records) == [2]


def test_truncated_gz_keeps_what_was_read_and_warns(in_tmp: Path) -> None:
    plain = text(*[odo(float(i)) for i in range(2000)]).encode()
    data = gzip.compress(plain)
    Path("log.jsonl.gz").write_bytes(data[: len(data) // 2])
    reader = read_cycles("log.jsonl.gz")
    cycles = list(reader)
    assert 0 < len(cycles) < 2000
    (w,) = reader.stats.warnings
    at = reader.stats.truncated_at
    assert at is not None
    # the offset is where the decompressed data stop: past every line read, within the log
    assert len(b"".join(plain.splitlines(keepends=True)[: len(cycles)])) <= at < len(plain)
    assert w.message == (f"log.jsonl.gz:{w.line}: (file): the compressed file is truncated: "
                         f"the log ends after byte {at} of its decompressed data; the rest "
                         "is lost")
    assert reader.stats.bad_lines == 1
    with pytest.raises(InputError, match=r"^log\.jsonl\.gz:\d+:0: \(file\): the compressed "
                       r"file is truncated: the log ends after byte \d+ "):
        list(read_cycles("log.jsonl.gz", strict=True))
    complete = read_cycles(io.BytesIO(plain))
    list(complete)
    assert complete.stats.truncated_at is None


def test_not_gzip(in_tmp: Path) -> None:
    Path("log.jsonl.gz").write_text(text(odo(0.0)))
    with pytest.raises(InputError, match=r"^log\.jsonl\.gz:0:0: \(file\): not a gzip file$"):
        list(read_cycles("log.jsonl.gz"))


def test_missing_file_and_directory(in_tmp: Path) -> None:
    with pytest.raises(InputError, match=r"^nope\.jsonl:0:0: \(file\): no such file$"):
        read_cycles("nope.jsonl")
    Path("d").mkdir()
    with pytest.raises(InputError, match=r"^d:0:0: \(file\): is a directory, not a file$"):
        read_records("d")


def test_text_and_binary_streams_and_path_objects(in_tmp: Path) -> None:
    content = text(odo(0.0), compass(0.5), odo(1.0))
    Path("log.jsonl").write_text(content)
    for source in (io.StringIO(content), io.BytesIO(content.encode()), Path("log.jsonl")):
        assert [len(c.records) for c in read_cycles(source)] == [0, 1]
    with open("log.jsonl") as f:
        reader = read_cycles(f)
        assert reader.file == "log.jsonl"
        list(reader)
        assert not f.closed  # a caller's stream is left open


def test_reader_closes_the_file_it_opened(in_tmp: Path) -> None:
    write_log(odo(0.0), odo(1.0), odo(2.0))
    with read_cycles("log.jsonl") as reader:
        next(reader)
    f = reader._records._lines
    assert getattr(f, "closed", False)


# --------------------------------------------------------------------------- writing

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
small = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)
poses = st.builds(Pose, finite, finite, small)
names = st.text(st.characters(codec="utf-8", exclude_categories=["Cs"]), max_size=8)
opt_name = st.none() | names
observations = st.builds(
    LandmarkObservation, st.sampled_from(["goal_post", "corner"]), finite,
    st.none() | finite, opt_name, opt_name, opt_name,
)
scalars = st.none() | st.booleans() | st.integers(-(2**63), 2**63 - 1) | finite | names


@st.composite
def covariances(draw: st.DrawFn) -> np.ndarray:
    a = np.array(draw(st.lists(small, min_size=9, max_size=9))).reshape(3, 3)
    return np.asarray(a @ a.T)


@st.composite
def point_arrays(draw: st.DrawFn) -> np.ndarray:
    flat = draw(st.lists(finite, max_size=40))
    return np.array(flat[: len(flat) // 2 * 2], dtype=np.float64).reshape(-1, 2)


records = st.one_of(
    st.builds(InitialPoseRecord, finite, poses, st.none() | covariances()),
    st.builds(OdometryRecord, finite, poses),
    st.builds(CompassRecord, finite, finite, st.none() | finite),
    st.builds(RangePointsRecord, finite, point_arrays()),
    st.builds(LandmarksRecord, finite, st.lists(observations, max_size=4).map(tuple)),
    st.builds(ContextRecord, finite, st.dictionaries(names, scalars, max_size=4)),
    st.builds(GroundTruthRecord, finite, poses),
    st.builds(ImageRecord, finite, names.filter(bool)),
    st.builds(EventRecord, finite, names.filter(bool), st.dictionaries(names, scalars, max_size=3)),
)


@settings(max_examples=200, deadline=None)
@given(finite, finite, st.floats(-math.pi, math.pi, exclude_min=True))
def test_pose_in_range_is_read_bit_for_bit(x: float, y: float, theta: float) -> None:
    line = json.dumps({"t": 0.1, "type": "ground_truth", "pose": [x, y, theta]})
    (rec,) = read_records(io.StringIO(line))
    assert isinstance(rec, GroundTruthRecord)
    assert rec.pose.to_list() == [x, y, theta]
    assert rec.t == 0.1


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(records, max_size=6))
def test_write_then_read_gives_the_same_records_exactly(recs: list[Record]) -> None:
    out = io.BytesIO()
    with LogWriter(out) as w:
        for r in recs:
            w.write(r)
    out.seek(0)
    back = list(read_records(out, strict=True))
    assert len(back) == len(recs)
    for i, (a, b) in enumerate(zip(recs, back, strict=True)):
        assert type(a) is type(b)
        assert b.line == i + 1
        assert a.t == b.t
        if isinstance(a, OdometryRecord | GroundTruthRecord | InitialPoseRecord):
            assert isinstance(b, type(a))
            assert a.pose == b.pose  # bit for bit
        if isinstance(a, InitialPoseRecord) and a.cov is not None:
            assert isinstance(b, InitialPoseRecord)
            assert b.cov is not None
            np.testing.assert_array_equal(a.cov, b.cov)
        if isinstance(a, RangePointsRecord):
            assert isinstance(b, RangePointsRecord)
            np.testing.assert_array_equal(a.points, b.points)
        if isinstance(a, LandmarksRecord | CompassRecord | ImageRecord):
            assert a == b.__class__(**{**_fields(b), "line": 0})
        if isinstance(a, EventRecord):
            assert isinstance(b, EventRecord)
            assert (a.kind, dict(a.values)) == (b.kind, dict(b.values))
        if isinstance(a, ContextRecord):
            assert isinstance(b, ContextRecord)
            assert dict(a.values) == dict(b.values)
            assert [type(v) for v in a.values.values()] == [type(v) for v in b.values.values()]
        assert record_to_dict(a) == record_to_dict(b)


def _fields(r: Record) -> dict[str, Any]:
    return {k: getattr(r, k) for k in r.__slots__}


@settings(max_examples=100, deadline=None)
@given(records)
def test_record_to_dict_is_the_inverse_of_reading(rec: Record) -> None:
    d = record_to_dict(rec)
    (back,) = read_records(io.StringIO(json.dumps(d) + "\n"), strict=True)
    assert record_to_dict(back) == d
    assert list(d)[:2] == ["t", "type"]


def test_record_to_dict_forms() -> None:
    cov = np.diag([1.0, 2.0, 0.5])
    assert record_to_dict(InitialPoseRecord(0.0, Pose(1, 2, 0.5), cov)) == {
        "t": 0.0, "type": "initial_pose", "pose": [1.0, 2.0, 0.5],
        "cov": [[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 0.5]],
    }
    assert record_to_dict(InitialPoseRecord(0.0, Pose(1, 2, 0.5))) == {
        "t": 0.0, "type": "initial_pose", "pose": [1.0, 2.0, 0.5]}
    assert record_to_dict(CompassRecord(1.5, 0.25)) == {
        "t": 1.5, "type": "compass", "heading": 0.25}
    assert record_to_dict(LandmarksRecord(2.0, (LandmarkObservation("corner", 0.1, shape="T"),))
                          ) == {"t": 2.0, "type": "landmarks",
                                "observations": [{"kind": "corner", "bearing": 0.1, "shape": "T"}]}
    assert record_to_dict(RangePointsRecord(3.0, np.array([[1.0, 2.0]]))) == {
        "t": 3.0, "type": "range_points", "points": [[1.0, 2.0]]}
    assert record_to_dict(ImageRecord(4.0, "a.png")) == {"t": 4.0, "type": "image",
                                                         "path": "a.png"}
    with pytest.raises(TypeError, match=r"^not a log record: str$"):
        record_to_dict("odometry")  # type: ignore[arg-type]


def test_log_writer_output_and_gz(in_tmp: Path) -> None:
    pose = Pose(0.1, -0.2, 0.0)
    with LogWriter("out.jsonl.gz") as w:
        w.write(OdometryRecord(0.1, pose))
        w.write_dict({"t": 0.2, "type": "sonar", "ranges": [1.5, 2.5]})
        assert w.count == 2
    with gzip.open("out.jsonl.gz", "rt") as f:
        assert f.read() == (
            '{"t":0.1,"type":"odometry","pose":[0.1,-0.2,0.0]}\n'
            '{"t":0.2,"type":"sonar","ranges":[1.5,2.5]}\n'
        )
    reader = read_records("out.jsonl.gz")
    assert [r.type for r in reader] == ["odometry"]
    assert reader.stats.unknown_types == {"sonar": 1}


def nan_pose(x: float, y: float, theta: float) -> Pose:
    p: Pose = unchecked(Pose, x=x, y=y, theta=theta)
    return p


def test_log_writer_refuses_non_finite_numbers() -> None:
    out = io.StringIO()
    w = LogWriter(out)
    with pytest.raises(ValueError, match=r"^odometry\.pose\[2\]: non-finite number nan cannot "
                       r"be written$"):
        w.write(OdometryRecord(0.0, nan_pose(0.0, 0.0, math.nan)))
    with pytest.raises(ValueError, match=r"^range_points\.points: non-finite number cannot be "
                       r"written$"):
        w.write(unchecked(RangePointsRecord, t=0.0, points=np.array([[1.0, math.inf]]), line=0,
                          type="range_points"))
    with pytest.raises(ValueError, match=r"^range_points\.t: non-finite number inf cannot be "
                       r"written$"):
        w.write(unchecked(RangePointsRecord, t=math.inf, points=np.zeros((0, 2)), line=0,
                          type="range_points"))
    with pytest.raises(ValueError, match=r"^a\.b\[1\]: non-finite number -inf cannot be written$"):
        w.write_dict({"t": 0.0, "type": "x", "a": {"b": [1.0, -math.inf]}})
    w.close()
    assert out.getvalue() == ""
    with pytest.raises(ValueError, match="closed writer"):
        w.write(OdometryRecord(0.0, Pose(0, 0, 0)))


# --------------------------------------------------------------------------- estimates


def estimate(t: float = 1.5, **kw: Any) -> Estimate:
    return Estimate(t, kw.pop("pose", Pose(1.25, -0.5, 0.0)),
                    kw.pop("cov", np.diag([0.01, 0.02, 0.003])), **kw)


def test_estimates_round_trip(in_tmp: Path) -> None:
    cov = np.array([[0.1, 1e-17, 0.0], [1e-17, 0.2, 0.0], [0.0, 0.0, 1 / 3]])
    pose = Pose(1 / 3, -2 / 7, 0.1)
    with EstimatesWriter("est.jsonl") as w:
        w.write(estimate(0.1 + 0.2, pose=pose, cov=cov, mode=Mode.ACTIVE,
                         applied=("hough", "compass"), rules=("r1",),
                         extra={"request": "stop", "score": np.float64(0.5)}))
        w.write(estimate(2.0))
    first = Path("est.jsonl").read_text().splitlines()[0]
    assert json.loads(first) == {
        "t": 0.30000000000000004, "pose": pose.to_list(), "cov": cov.tolist(),
        "mode": "active", "applied": ["hough", "compass"], "rules": ["r1"],
        "request": "stop", "score": 0.5,
    }
    a, b = read_estimates("est.jsonl")
    assert a.t == 0.1 + 0.2
    assert a.pose.tolist() == [1 / 3, -2 / 7, pose.theta]  # bit for bit
    np.testing.assert_array_equal(a.cov, cov)
    assert (a.mode, a.applied, a.rules) == ("active", ("hough", "compass"), ("r1",))
    assert dict(a.extra) == {"request": "stop", "score": 0.5}
    assert (b.mode, b.applied, b.rules, dict(b.extra), b.line) == ("passive", (), (), {}, 2)


@pytest.mark.parametrize(
    ("est", "message"),
    [
        (estimate(pose=nan_pose(math.nan, 0.0, 0.0)),
         "estimate at t=1.5: non-finite t or pose [nan, 0.0, 0.0] cannot be written"),
        (estimate(pose=nan_pose(0.0, math.inf, 0.0)),
         "estimate at t=1.5: non-finite t or pose [0.0, inf, 0.0] cannot be written"),
        (estimate(t=math.nan),
         "estimate at t=nan: non-finite t or pose [1.25, -0.5, 0.0] cannot be written"),
        (estimate(cov=np.full((3, 3), math.nan)),
         "estimate at t=1.5: non-finite cov cannot be written"),
        (estimate(cov=np.eye(2)), "estimate at t=1.5: cov must be 3x3, got shape (2, 2)"),
        (estimate(extra={"t": 3.0}),
         "estimate at t=1.5: extra key 't' would override a required key"),
        (estimate(extra={"score": [0.5, math.nan]}),
         "score[1]: non-finite number nan cannot be written"),
    ],
)
def test_estimates_writer_refuses_non_finite(est: Estimate, message: str) -> None:
    out = io.StringIO()
    with EstimatesWriter(out) as w:
        with pytest.raises(ValueError, match=r"cannot be written|must be|would override") as exc:
            w.write(est)
        assert str(exc.value) == message
        assert w.count == 0
    assert out.getvalue() == ""


def test_estimates_writer_takes_a_finite_cov_whose_sum_overflows() -> None:
    """Nine finite entries of 1e308 sum to infinity: the quick test (the sum) says "maybe
    not finite", and the exact test (each entry) decides: written. One NaN among them is
    refused."""
    big = np.full((3, 3), 1e308)
    out = io.StringIO()
    with EstimatesWriter(out) as w:
        w.write(estimate(cov=big))
        assert w.count == 1
        bad = big.copy()
        bad[2, 1] = math.nan
        with pytest.raises(ValueError, match="non-finite cov cannot be written"):
            w.write(estimate(cov=bad))
    assert json.loads(out.getvalue())["cov"] == big.tolist()


GOOD_EST = '{"t": 1, "pose": [0, 0, 0], "cov": [[1,0,0],[0,1,0],[0,0,1]], "mode": "passive", ' \
           '"applied": [], "rules": []'


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ("{", "(line): invalid JSON at column 2: unexpected end of data"),
        ("[]", "(line): expected a JSON object, got an array of 0"),
        ('{"t": NaN}', "(line): non-finite number NaN at column 7 (JSON has no NaN or Infinity)"),
        ('{"pose": [0, 0, 0]}', "(estimate): missing key 't'"),
        ('{"t": "1"}', "t: expected a number, got a string"),
        ('{"t": 1}', "(estimate): missing key 'pose'"),
        ('{"t": 1, "pose": [0, 0]}', "pose: expected [x, y, theta], got an array of 2"),
        ('{"t": 1, "pose": [0, null, 0]}', "pose[1]: expected a number, got null"),
        ('{"t": 1, "pose": [0, 0, 0], "cov": [[1]]}',
         "cov: expected a 3x3 array, got an array of 1"),
        ('{"t": 1, "pose": [0, 0, 0], "cov": [[1,0,0],[0,1,0],[0,0]]}',
         "cov[2]: expected an array of 3 numbers, got an array of 2"),
        ('{"t": 1, "pose": [0, 0, 0], "cov": [[1,0,0],[0,1,0],[0,0,"1"]]}',
         "cov[2][2]: expected a number, got a string"),
        ('{"t": 1, "pose": [0, 0, 0], "cov": [[1,0,0],[0,1,0],[0,0,1]]}',
         "(estimate): missing key 'mode'"),
        (GOOD_EST.replace('"passive"', "1") + "}", "mode: expected a string, got a number"),
        (GOOD_EST.replace('"applied": []', '"applied": "hough"') + "}",
         "applied: expected an array of strings, got a string"),
        (GOOD_EST.replace('"rules": []', '"rules": ["a", 2]') + "}",
         "rules[1]: expected a string, got a number"),
    ],
)
def test_read_estimates_bad_line_is_an_error(in_tmp: Path, line: str, message: str) -> None:
    Path("est.jsonl").write_text(GOOD_EST + "}\n\n" + line + "\n")
    rows = read_estimates("est.jsonl")
    assert next(rows).line == 1
    with pytest.raises(InputError) as exc:
        next(rows)
    (p,) = exc.value.problems
    assert f"{p.file}:{p.line}: {p.key}: {p.message}" == f"est.jsonl:3: {message}"


def test_read_estimates_missing_file(in_tmp: Path) -> None:
    with pytest.raises(InputError, match=r"^est\.jsonl:0:0: \(file\): no such file$"):
        list(read_estimates("est.jsonl"))


def test_replay_like_use_writes_one_estimate_per_odometry_record(in_tmp: Path) -> None:
    write_log(odo(0.0), "{bad", compass(0.2), odo(0.1, 1.0), {"t": 0.2, "type": "odometry"},
              odo(0.2, 2.0), odo(0.05, 3.0), compass(0.3))
    reader = read_cycles("log.jsonl")
    with EstimatesWriter("est.jsonl") as w:
        for c in reader:
            w.write(Estimate(c.t, c.odometry.pose, np.eye(3)))
    rows = list(read_estimates("est.jsonl"))
    assert [r.t for r in rows] == [0.0, 0.1, 0.2]
    assert [r.pose[0] for r in rows] == [0.0, 1.0, 2.0]
    s = reader.stats
    assert (s.cycles, s.bad_lines, s.late, s.trailing) == (3, 3, 0, 1)


@pytest.mark.parametrize(("line", "message"), [
    ('{"t": 1, "type": "ground_truth"}', "ground_truth: missing key 'pose'"),
    ('{"t": 1, "type": "ground_truth", "pose": null}',
     "ground_truth.pose: expected [x, y, theta], got null"),
    ('{"t": 1, "type": "odometry", "pose": [0, 0, 0, 0]}',
     "odometry.pose: expected [x, y, theta], got an array of 4"),
])
def test_pose_records_bad_lines_pinned(in_tmp: Path, line: str, message: str) -> None:
    path = write_log(odo(0.0), line, odo(1.0))
    reader = read_cycles(path)
    assert [c.t for c in reader] == [0.0, 1.0]
    assert reader.stats.warnings == [LogWarning(2, f"log.jsonl:2: {message}")]
    with pytest.raises(InputError) as err:
        list(read_cycles(path, strict=True))
    assert str(err.value) == f"log.jsonl:2:0: {message}"
