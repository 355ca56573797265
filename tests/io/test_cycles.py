"""fusion.cycles: the cycle builder fed one record at a time (dicts, typed records, syncs)."""

from __future__ import annotations

import io
import json
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from unchecked_values import unchecked

from fusion.cycles import CycleBuilder
from fusion.logio import read_cycles, read_records
from fusion.records import LineError, SyncRecord
from fusion.types import CompassRecord, Cycle, OdometryRecord, Pose, RangePointsRecord


def odo(t: float, x: float = 0.0) -> dict[str, Any]:
    return {"t": t, "type": "odometry", "pose": [x, 0.0, 0.0]}


def compass(t: float, h: float = 0.1) -> dict[str, Any]:
    return {"t": t, "type": "compass", "heading": h}


def sync(t: float) -> dict[str, Any]:
    return {"t": t, "type": "sync"}


def shape(cycles: list[Cycle] | tuple[Cycle, ...]) -> list[tuple[Any, ...]]:
    """What a cycle is made of, line numbers aside (dicts given to a builder have none)."""
    def recs(rs: tuple[Any, ...]) -> list[tuple[Any, ...]]:
        return [(r.type, r.t, getattr(r, "heading", None)) for r in rs]
    return [(c.index, c.t, c.odometry.pose.x, recs(c.records), recs(c.late)) for c in cycles]


def build(rows: list[dict[str, Any]]) -> tuple[list[Cycle], CycleBuilder]:
    b = CycleBuilder()
    out: list[Cycle] = []
    for r in rows:
        out += b.push(r)
    out += b.finish()
    return out, b


def text(rows: list[dict[str, Any]]) -> str:
    return "".join(json.dumps(r) + "\n" for r in rows)


def test_a_cycle_is_complete_at_a_later_record_and_not_before() -> None:
    b = CycleBuilder()
    assert b.push(compass(0.5)) == ()
    assert b.push(odo(1.0)) == ()
    assert b.push(compass(1.0)) == ()  # same t: the cycle may get more
    (cycle,) = b.push(compass(1.5))  # later: the cycle at 1.0 is complete
    assert (cycle.t, cycle.index) == (1.0, 0)
    assert [r.t for r in cycle.records] == [0.5, 1.0]
    assert b.pending == 1  # the compass record at 1.5 waits for its cycle


def test_sync_completes_the_cycle_at_its_time_at_once() -> None:
    b = CycleBuilder()
    b.push(odo(1.0))
    b.push(compass(1.0))
    assert b.sync(0.9) == ()  # earlier than the pending cycle
    (cycle,) = b.sync(1.0)
    assert [r.type for r in cycle.records] == ["compass"]
    assert b.pending == 0
    # a record at the completed cycle's time, given after it, is not late: the next one's
    b.push(compass(1.0, 0.3))
    b.push(odo(2.0))
    (nxt,) = b.push(SyncRecord(2.5))
    assert [(r.t, r.heading) for r in nxt.records] == [(1.0, 0.3)]  # type: ignore[union-attr]
    assert nxt.late == ()
    assert b.counts.syncs == 3


def test_sync_records_as_dicts_and_typed() -> None:
    b = CycleBuilder()
    b.push(odo(1.0))
    assert len(b.push(sync(1.0))) == 1
    b.push(odo(2.0))
    assert len(b.push(SyncRecord(3.0))) == 1


def test_two_odometry_records_at_one_time_complete_together() -> None:
    b = CycleBuilder()
    b.push(odo(1.0, 1.0))
    b.push(compass(1.0))
    b.push(odo(1.0, 2.0))
    first, second = b.sync(1.0)
    assert [first.odometry.pose.x, second.odometry.pose.x] == [1.0, 2.0]
    assert len(first.records) == 1
    assert second.records == ()
    assert [first.index, second.index] == [0, 1]


def test_dicts_and_typed_records_give_the_same_cycles() -> None:
    rows = [compass(0.2, 0.5), odo(0.5, 1.0), compass(0.4, 0.7), odo(1.0, 2.0), compass(0.1),
            odo(1.5, 3.0)]
    from_dicts, _ = build(rows)
    b = CycleBuilder()
    typed: list[Cycle] = []
    for r in read_records(io.StringIO(text(rows))):
        typed += b.push(r)
    typed += b.finish()
    assert shape(from_dicts) == shape(typed)
    assert shape(from_dicts) == shape(list(read_cycles(io.StringIO(text(rows)))))


def test_odometry_back_in_time_is_skipped_counted_and_reported() -> None:
    seen: list[tuple[float, str]] = []
    b = CycleBuilder(on_backwards=lambda rec, msg: seen.append((rec.t, msg)))
    b.push(odo(1.0))
    cycles = list(b.push(odo(2.0)))
    assert b.push(odo(1.5)) == ()
    cycles += b.finish()
    assert [c.t for c in cycles] == [1.0, 2.0]
    assert b.counts.backwards == 1
    assert seen == [(1.5, "odometry.t: 1.5 is earlier than the previous odometry record's "
                          "2.0 (the clock does not go back)")]


def test_an_exception_from_on_backwards_leaves_the_builder_as_it_was() -> None:
    def refuse(rec: OdometryRecord, msg: str) -> None:
        raise RuntimeError(msg)

    b = CycleBuilder(on_backwards=refuse)
    b.push(odo(2.0))
    b.push(compass(2.0))
    with pytest.raises(RuntimeError, match="earlier than"):
        b.push(odo(1.0))
    assert (b.pending, b.counts.backwards) == (2, 0)
    (cycle,) = b.finish()
    assert (cycle.t, len(cycle.records)) == (2.0, 1)


def test_invalid_dicts_raise_and_unknown_types_are_counted() -> None:
    b = CycleBuilder()
    with pytest.raises(LineError, match=r"^odometry: missing key 'pose'$"):
        b.push({"t": 1.0, "type": "odometry"})
    with pytest.raises(ValueError, match=r"^compass\.heading: expected a number, got a string"):
        b.push({"t": 1.0, "type": "compass", "heading": "north"})
    with pytest.raises(ValueError, match=r"^range_points\.points\[1\]: expected \[x, y\]"):
        b.push({"t": 1.0, "type": "range_points", "points": [[1, 2], [3]]})
    assert b.push({"t": 1.0, "type": "sonar", "ranges": [1.0]}) == ()
    assert b.counts.unknown_types == {"sonar": 1}
    assert b.pending == 0


def test_typed_records_with_a_non_finite_time_and_other_objects_are_refused() -> None:
    b = CycleBuilder()
    with pytest.raises(ValueError, match=r"^CompassRecord\.t: not a finite number \(nan\)$"):
        CompassRecord(math.nan, 0.0)
    # a record built past its validation is still refused by the builder
    with pytest.raises(ValueError, match=r"^compass\.t: expected a finite number, got nan$"):
        b.push(unchecked(CompassRecord, math.nan, 0.0))
    with pytest.raises(ValueError, match=r"^sync\.t: expected a finite number, got inf$"):
        b.sync(math.inf)
    with pytest.raises(TypeError, match="not a log record: str"):
        b.push("odometry")  # type: ignore[arg-type]
    assert b.pending == 0


def test_after_finish_nothing_more_is_taken() -> None:
    b = CycleBuilder()
    b.push(odo(1.0))
    assert len(b.push(compass(2.0))) == 1
    assert b.finish() == ()
    assert b.counts.trailing == 1
    assert b.finish() == ()
    assert b.finished
    with pytest.raises(RuntimeError, match="after finish"):
        b.push(odo(3.0))
    with pytest.raises(RuntimeError, match="after finish"):
        b.sync(3.0)


def test_memory_holds_one_cycle_whatever_the_length_of_the_stream() -> None:
    b = CycleBuilder()
    points = np.zeros((10, 2))
    most = 0
    emitted = 0
    for k in range(20_000):
        t = 0.01 * k
        emitted += len(b.push(RangePointsRecord(t, points)))
        emitted += len(b.push(OdometryRecord(t, Pose(0.0, 0.0, 0.0))))
        most = max(most, b.pending)
    assert emitted == 19_999
    assert most == 2  # the pending cycle: its odometry record and its scan


T_VALUES = st.sampled_from([0.0, 0.5, 1.0, 1.5, 2.0, 2.5])
ROW = st.one_of(st.builds(odo, T_VALUES, st.floats(-5, 5)), st.builds(compass, T_VALUES))


@settings(max_examples=200, deadline=None)
@given(st.lists(ROW, max_size=30), st.data())
def test_syncs_sent_as_the_contract_says_change_nothing(
    rows: list[dict[str, Any]], data: st.DataObject
) -> None:
    # A sync at T after which no record is stamped at or before T (the contract's
    # promise) completes only cycles that the next record would complete anyway.
    with_syncs: list[dict[str, Any]] = []
    for i, r in enumerate(rows):
        with_syncs.append(r)
        later = [q["t"] for q in rows[i + 1:]]
        if data.draw(st.booleans()):
            with_syncs.append(sync(min(later) - 0.25 if later else 99.0))
    plain, _ = build(rows)
    synced, b = build(with_syncs)
    assert shape(synced) == shape(plain)
    assert shape(list(read_cycles(io.StringIO(text(with_syncs))))) == shape(plain)
    assert b.counts.syncs == len(with_syncs) - len(rows)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.one_of(ROW, st.builds(sync, T_VALUES)), max_size=30))
def test_a_builder_fed_one_dict_at_a_time_makes_the_readers_cycles(
    rows: list[dict[str, Any]],
) -> None:
    assert shape(build(rows)[0]) == shape(list(read_cycles(io.StringIO(text(rows)))))


def test_sync_lines_are_counted_not_handed_over_by_read_records() -> None:
    log = text([odo(0.0), sync(0.0), compass(0.5)]) + '{"type": "sync"}\n'
    reader = read_records(io.StringIO(log))
    assert [r.type for r in reader] == ["odometry", "compass"]
    s = reader.stats
    assert (s.records, s.syncs, s.bad_lines) == (2, 1, 1)
    assert s.warnings[0].message == "<stream>:4: sync: missing key 't'"
