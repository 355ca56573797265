"""The cycle builder: the contract's cycle rule, fed one record at a time.

A robot's records (the log's JSON objects, or the typed records of :mod:`fusion.types`)
go in one by one; complete :class:`~fusion.types.Cycle` objects come out as soon as the
rule allows. This is the one implementation of the rule: :func:`fusion.logio.read_cycles`
(files and stdin) feeds it, and so can a control loop written in Python::

    builder = CycleBuilder()
    for cycle in builder.push({"t": 0.0, "type": "odometry", "pose": [0.0, 0.0, 0.0]}):
        engine.step(cycle)          # nothing yet: the cycle at 0.0 may get more records
    for cycle in builder.sync(0.0):  # every record up to 0.0 has been given
        engine.step(cycle)          # the cycle at 0.0
    for cycle in builder.finish():  # the end of the input
        engine.step(cycle)

The rule (docs/formats.md, "Cycles and timestamps"):

- Each ``odometry`` record makes one cycle at its ``t``, in the order the records are
  given. An odometry record stamped earlier than the previous one goes back in time: it
  is skipped, counted in :attr:`CycleCounts.backwards` and reported to ``on_backwards``
  (the log readers count it as a bad line).
- A cycle at ``T`` is complete once a record stamped later than ``T`` is given, a sync at
  ``T`` or later (:meth:`CycleBuilder.sync`, or a ``sync`` record), or at the end
  (:meth:`CycleBuilder.finish`). It takes every record given so far, not yet handed over,
  stamped at or before ``T``, sorted by ``t`` (records of equal ``t`` in the order given).
  Several odometry records at one ``t`` make as many cycles; the first gets the records.
- A record stamped earlier than the last complete cycle is *late*: it goes to the next
  cycle's ``late`` tuple (the engine uses or drops it).
- Records after the last odometry record make no cycle: :meth:`~CycleBuilder.finish`
  counts them as ``trailing``.

Memory holds the records of the cycles not yet complete (normally one cycle's worth).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from operator import attrgetter
from typing import Any, Final

from fusion.records import SyncRecord, parse_record
from fusion.types import (
    CompassRecord,
    ContextRecord,
    Cycle,
    EventRecord,
    GroundTruthRecord,
    ImageRecord,
    InitialPoseRecord,
    LandmarksRecord,
    OdometryRecord,
    RangePointsRecord,
    Record,
)

__all__ = ["CycleBuilder", "CycleCounts"]

_T = attrgetter("t")
_NONE: Final[tuple[Cycle, ...]] = ()
_RECORD_TYPES: Final = frozenset({
    InitialPoseRecord, OdometryRecord, CompassRecord, RangePointsRecord, LandmarksRecord,
    ContextRecord, GroundTruthRecord, ImageRecord, EventRecord,
})


@dataclass(slots=True)
class CycleCounts:
    """What a :class:`CycleBuilder` did with the records it was given (a log reader's
    :class:`~fusion.logio.ReadStats` holds these counts too, beside those of the lines).

    Attributes
    ----------
    cycles : int
        Cycles emitted (one per odometry record not skipped).
    late : int
        Records stamped earlier than the last emitted cycle (handed to the next cycle's
        ``late``, or trailing).
    backwards : int
        Odometry records skipped because they are stamped earlier than the previous one.
    syncs : int
        Syncs given (:meth:`CycleBuilder.sync` calls and ``sync`` records).
    unknown_types : Counter
        Dicts of an unknown ``type``, skipped, by type name.
    trailing : int
        Records handed to no cycle, set by :meth:`CycleBuilder.finish`.
    """

    cycles: int = 0
    late: int = 0
    backwards: int = 0
    syncs: int = 0
    unknown_types: Counter[str] = field(default_factory=Counter)
    trailing: int = 0


class CycleBuilder:
    """Group records into control cycles, incrementally, by the contract's rule.

    Parameters
    ----------
    on_backwards : callable, optional
        ``on_backwards(record, message)`` for each odometry record skipped because it goes
        back in time, before anything else happens (an exception it raises leaves the
        builder as it was). ``message`` reads ``odometry.t: 1.5 is earlier than the
        previous odometry record's 3.0 (the clock does not go back)``.

    Notes
    -----
    Not thread-safe: one builder per input stream. Each method returns the cycles that
    became complete, in order, as a tuple (usually empty or one cycle).
    """

    def __init__(
        self, *, on_backwards: Callable[[OdometryRecord, str], None] | None = None
    ) -> None:
        self.on_backwards = on_backwards
        self.counts = CycleCounts()
        self._queue: list[OdometryRecord] = []  # pending cycles, all at one t
        self._buf: list[Record] = []  # records not late, not handed over yet
        self._late: list[Record] = []  # late records for the next cycle
        self._last_t = -math.inf  # t of the latest emitted cycle
        self._last_odo_t = -math.inf  # t of the latest odometry record taken
        self._finished = False

    @property
    def pending(self) -> int:
        """Records held until their cycle is complete (odometry records included)."""
        return len(self._queue) + len(self._buf) + len(self._late)

    @property
    def finished(self) -> bool:
        """Whether :meth:`finish` was called."""
        return self._finished

    def push(self, record: Record | SyncRecord | Mapping[str, Any]) -> tuple[Cycle, ...]:
        """Give the next record; returns the cycles it completes.

        Parameters
        ----------
        record : Record, SyncRecord or Mapping
            A typed record of :mod:`fusion.types` (its frames as in the log: odometry in
            ``odom``, points and landmarks in ``base``), a
            :class:`~fusion.records.SyncRecord`, or a record as the log's JSON object
            (``{"t": 0.5, "type": "compass", "heading": 0.1}``), validated as a log line
            is. A dict of an unknown ``type`` is skipped and counted.

        Raises
        ------
        ValueError
            For a dict that is not a valid record (:class:`fusion.records.LineError`,
            ``key: what is wrong``, as docs/formats.md lists them) or a record whose
            ``t`` is not finite; nothing is taken then.
        TypeError
            For anything else.
        RuntimeError
            After :meth:`finish`.
        """
        if type(record) in _RECORD_TYPES:
            rec: Any = record
        elif isinstance(record, SyncRecord):
            return self.sync(record.t)
        elif isinstance(record, Mapping):
            parsed = parse_record(dict(record))
            if type(parsed) is str:
                self.counts.unknown_types[parsed] += 1
                return _NONE
            if isinstance(parsed, SyncRecord):
                return self.sync(parsed.t)
            rec = parsed
        else:
            raise TypeError(f"not a log record: {type(record).__name__}")
        if not math.isfinite(rec.t):
            raise ValueError(f"{rec.type}.t: expected a finite number, got {rec.t!r}")
        return self.add(rec)

    def add(self, record: Record) -> tuple[Cycle, ...]:
        """:meth:`push` for a typed record already known to be valid (finite ``t``), as
        the log readers give them: no checks."""
        if self._finished:
            raise RuntimeError("CycleBuilder: a record given after finish()")
        t = record.t
        if type(record) is OdometryRecord:
            if t < self._last_odo_t:
                self._backwards(record)
                return _NONE
            # the queue's odometry records share one t (a later one completes them
            # before it is queued): all of them are complete, or none
            out = self._emit_all() if self._queue and self._queue[0].t < t else _NONE
            self._queue.append(record)
            self._last_odo_t = t
            return out
        out = self._emit_all() if self._queue and self._queue[0].t < t else _NONE
        if t < self._last_t:
            self.counts.late += 1
            self._late.append(record)
        else:
            self._buf.append(record)
        return out

    def sync(self, t: float) -> tuple[Cycle, ...]:
        """Every record up to ``t`` has been given: returns the cycles at or before ``t``.

        Raises
        ------
        ValueError
            For a ``t`` that is not finite.
        RuntimeError
            After :meth:`finish`.
        """
        if self._finished:
            raise RuntimeError("CycleBuilder: sync() after finish()")
        if not math.isfinite(t):
            raise ValueError(f"sync.t: expected a finite number, got {t!r}")
        self.counts.syncs += 1
        if self._queue and self._queue[0].t <= t:
            return self._emit_all()
        return _NONE

    def finish(self) -> tuple[Cycle, ...]:
        """The end of the input: returns the pending cycles and counts what is left over
        as ``trailing``. Calling it again returns nothing."""
        if self._finished:
            return _NONE
        out = self._emit_all() if self._queue else _NONE
        self.counts.trailing = len(self._buf) + len(self._late)
        self._buf, self._late = [], []
        self._finished = True
        return out

    # ------------------------------------------------------------------ internals

    def _backwards(self, record: OdometryRecord) -> None:
        message = (f"odometry.t: {record.t!r} is earlier than the previous odometry "
                   f"record's {self._last_odo_t!r} (the clock does not go back)")
        if self.on_backwards is not None:
            self.on_backwards(record, message)
        self.counts.backwards += 1

    def _emit_all(self) -> tuple[Cycle, ...]:
        queue, self._queue = self._queue, []
        if len(queue) == 1:
            return (self._emit(queue[0]),)
        return tuple(self._emit(odo) for odo in queue)

    def _emit(self, odo: OdometryRecord) -> Cycle:
        t = odo.t
        buf = self._buf
        if buf:
            if _T(buf[-1]) <= t and max(map(_T, buf)) <= t:
                taken, self._buf = buf, []
            else:
                taken = [r for r in buf if _T(r) <= t]
                self._buf = [r for r in buf if _T(r) > t]
            taken.sort(key=_T)
        else:
            taken = buf
        late = self._late
        if late:
            self._late = []
        self._last_t = t
        counts = self.counts
        cycle = Cycle(t, odo, tuple(taken), tuple(late), counts.cycles)
        counts.cycles += 1
        return cycle
