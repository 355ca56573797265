"""Streaming reading and writing of the contract's JSON Lines logs and estimates files.

A log (``docs/formats.md``) is one JSON object a line, each with ``t`` (seconds) and
``type``. :func:`read_cycles` streams it as control cycles (:class:`fusion.types.Cycle`),
grouping records exactly as the contract says; :func:`read_records` streams the valid
records in file order. Both skip bad lines with a :class:`LogWarning` (or raise
:class:`fusion.errors.InputError` at the first one with ``strict=True``) and count what
they skip in a :class:`ReadStats`.

Cycles are formed by :class:`fusion.cycles.CycleBuilder`, the one implementation of the
contract's cycle rule (docs/formats.md, "Cycles and timestamps"): one cycle per valid
odometry record, complete once a later record, a ``sync`` record or the end of the file
is read; an odometry record stamped earlier than the previous one is a bad line. One
record's validation is :func:`fusion.records.parse_record`'s.

Every valid record ends up in exactly one place: a cycle's ``odometry``, ``records`` or
``late``, or the ``trailing`` count. Memory holds the records of the cycles not yet
emitted (normally one cycle's worth), never the whole file. Lines are read as they come,
so a reader on a pipe (``fusion run --log -``) hands over each cycle as soon as it is
complete.

Parsing uses orjson, which rejects ``NaN``, ``Infinity`` and numbers that overflow to
infinity anywhere in a line, so every number the reader hands over is finite. Writing
uses orjson too: floats are written in their shortest exact form (``repr``), so they
read back bit for bit.
"""

from __future__ import annotations

import gzip
import io
import math
import zlib
from collections.abc import Callable, Generator, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType, TracebackType
from typing import IO, Any, Final, Self, TypeAlias, cast

import numpy as np
import orjson

from fusion.cycles import CycleBuilder, CycleCounts
from fusion.errors import InputError, reading
from fusion.records import (
    LineError,
    SyncRecord,
    json_problem,
    kind_of,
    number,
    parse_record,
    required,
)
from fusion.types import (
    CompassRecord,
    ContextRecord,
    Cycle,
    Estimate,
    EventRecord,
    FloatArray,
    GroundTruthRecord,
    ImageRecord,
    InitialPoseRecord,
    LandmarkObservation,
    LandmarksRecord,
    Mode,
    OdometryRecord,
    RangePointsRecord,
    Record,
    finite_array,
)

__all__ = [
    "MAX_STORED_WARNINGS",
    "Closing",
    "CycleReader",
    "EstimateRow",
    "EstimatesWriter",
    "LogWarning",
    "LogWriter",
    "ReadStats",
    "RecordReader",
    "read_cycles",
    "read_estimates",
    "read_json_lines",
    "read_json_objects",
    "read_records",
    "record_to_dict",
]

Source: TypeAlias = "str | Path | IO[str] | IO[bytes]"
"""A path (``.gz`` is read or written with gzip) or an open text or binary stream."""

MAX_STORED_WARNINGS: Final = 10_000
"""At most this many warnings are kept in :attr:`ReadStats.warnings`; ``on_warning`` is
called for every one and :attr:`ReadStats.bad_lines` counts every one."""

_BOM_BYTES: Final = b"\xef\xbb\xbf"
_BOM_STR: Final = "\ufeff"


# --------------------------------------------------------------------------- stats


@dataclass(frozen=True, slots=True)
class LogWarning:
    """A skipped bad line.

    Attributes
    ----------
    line : int
        1-based line number in the log.
    message : str
        ``file:line: key: what is wrong``, e.g.
        ``log.jsonl:17: odometry: missing key 'pose'``.
    """

    line: int
    message: str

    def __str__(self) -> str:
        return self.message


@dataclass(slots=True)
class ReadStats(CycleCounts):
    """What a reader saw; complete once its iteration has ended: the
    :class:`~fusion.cycles.CycleCounts` of the grouping into cycles, with the counts of
    the lines.

    ``lines == records + syncs + bad_lines + blank_lines + sum(unknown_types.values())``, and
    every valid record is in exactly one cycle (as its ``odometry``, in its ``records``
    or its ``late``) or counted in ``trailing``.

    Attributes
    ----------
    lines : int
        Lines read.
    records : int
        Valid records of a known type other than ``sync``.
    syncs : int
        ``sync`` records (they belong to no cycle).
    cycles : int
        Cycles emitted (one per valid odometry record).
    bad_lines : int
        Lines skipped as bad: invalid JSON, not an object, a missing or wrong-typed field,
        NaN or infinite numbers, and (by :class:`CycleReader`) odometry records stamped
        earlier than the previous one.
    blank_lines : int
        Empty or whitespace-only lines, skipped silently.
    unknown_types : Counter
        Records of an unknown ``type``, skipped, by type name.
    late : int
        Records stamped earlier than the last emitted cycle.
    backwards : int
        Odometry records skipped because they are stamped earlier than the previous one
        (each counted in ``bad_lines`` too).
    late_dropped, late_used : int
        Left at 0 by the reader: the consumer of the cycles (the engine) counts here what
        it did with each record of a cycle's ``late``.
    trailing : int
        Valid records handed to no cycle because no odometry record follows them (late
        records among them are counted in ``late`` too).
    warnings : list of LogWarning
        The bad lines' warnings, the first :data:`MAX_STORED_WARNINGS` of them.
    truncated_at : int or None
        For a compressed log that ends early: the byte offset, in the decompressed data,
        at which it ends (counted as one bad line too). None otherwise.
    """

    lines: int = 0
    records: int = 0
    bad_lines: int = 0
    blank_lines: int = 0
    late_dropped: int = 0
    late_used: int = 0
    warnings: list[LogWarning] = field(default_factory=list)
    truncated_at: int | None = None

    @property
    def skipped(self) -> int:
        """Lines skipped other than blank ones: bad lines and unknown types."""
        return self.bad_lines + sum(self.unknown_types.values())


# --------------------------------------------------------------------------- sources


def _source_name(source: object) -> str:
    if isinstance(source, str | Path):
        return str(source)
    name = getattr(source, "name", None)
    return name if isinstance(name, str) else "<stream>"


def _open_read(source: Source) -> tuple[Iterable[bytes | str], bool]:
    """(line iterable, whether we opened it and must close it)."""
    if isinstance(source, str | Path):
        name = str(source)
        with reading(name):
            if name.endswith(".gz"):
                return gzip.open(source, "rb"), True
            return open(source, "rb"), True
    return source, False


# --------------------------------------------------------------------------- readers


class Closing:
    """A reader or writer that is its own context manager: ``with`` closes it on the way
    out, an exception or not (the file is never left open)."""

    def close(self) -> None:
        """Release what was opened (subclasses say what)."""
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


class RecordReader(Closing, Iterator[Record]):
    """The valid records of a log, in file order, with the :class:`ReadStats` of what was
    skipped. Made by :func:`read_records`; see there. A context manager (closes the file).

    ``stats.cycles``, ``late``, ``backwards`` and ``trailing`` stay 0: grouping is
    :class:`CycleReader`'s.
    ``sync`` records are counted in ``stats.syncs`` and not handed over.
    """

    def __init__(
        self,
        source: Source,
        *,
        strict: bool = False,
        on_warning: Callable[[LogWarning], None] | None = None,
    ) -> None:
        self.file = _source_name(source)
        self.stats = ReadStats()
        self.strict = strict
        self.on_warning = on_warning
        self._lines, self._owned = _open_read(source)
        self._gen = self._run()

    def __iter__(self) -> RecordReader:
        return self

    def __next__(self) -> Record:
        rec = next(self._gen)
        while type(rec) is SyncRecord:
            rec = next(self._gen)
        return rec  # type: ignore[return-value]

    def close(self) -> None:
        """Stop reading and close the file (when the reader opened it)."""
        self._gen.close()
        self._close_source()

    def _close_source(self) -> None:
        if self._owned:
            self._owned = False
            close = getattr(self._lines, "close", None)
            if close is not None:
                close()

    def _bad(self, line: int, bad: LineError) -> None:
        """Count a bad line; warn, or raise in strict mode."""
        stats = self.stats
        stats.bad_lines += 1
        if self.strict:
            raise InputError.single(self.file, line, bad.col, bad.key, bad.text)
        w = LogWarning(line, f"{self.file}:{line}: {bad.key}: {bad.text}")
        if len(stats.warnings) < MAX_STORED_WARNINGS:
            stats.warnings.append(w)
        if self.on_warning is not None:
            self.on_warning(w)

    def _decompressed_offset(self) -> int:
        """How far into the decompressed stream the reader got, in bytes (0 if unknown)."""
        tell = getattr(self._lines, "tell", None)
        try:
            return int(tell()) if tell is not None else 0
        except (OSError, ValueError, EOFError):
            return 0

    def _run(self) -> Generator[Record | SyncRecord, None, None]:
        """Every valid record, ``sync`` records included, as its line is read."""
        stats = self.stats
        loads = orjson.loads
        decode_error = orjson.JSONDecodeError
        lineno = 0
        try:
            for raw in self._lines:
                lineno += 1
                try:
                    d = loads(raw)
                except decode_error as err:
                    if not raw.strip():
                        stats.blank_lines += 1
                        continue
                    if lineno == 1 and (raw[:3] == _BOM_BYTES or raw[:1] == _BOM_STR):
                        # A byte order mark at the start of the file: ignore it.
                        try:
                            d = loads(raw[3:] if isinstance(raw, bytes) else raw[1:])
                        except decode_error as err2:
                            self._bad(lineno, json_problem(raw, err2))
                            continue
                    else:
                        self._bad(lineno, json_problem(raw, err))
                        continue
                try:
                    rec = parse_record(d, lineno, raw)
                except LineError as bad:
                    self._bad(lineno, bad)
                    continue
                if type(rec) is str:
                    stats.unknown_types[rec] += 1
                    continue
                if type(rec) is SyncRecord:
                    stats.syncs += 1
                else:
                    stats.records += 1
                yield rec  # type: ignore[misc]
        except EOFError:
            # gzip: the compressed stream ends early (the robot stopped mid-write).
            lineno += 1
            offset = self._decompressed_offset()
            stats.truncated_at = offset
            self._bad(lineno, LineError(
                "(file)", f"the compressed file is truncated: the log ends after byte "
                f"{offset} of its decompressed data; the rest is lost"))
        except (gzip.BadGzipFile, zlib.error) as exc:
            if lineno == 0:
                raise InputError.single(self.file, 0, 0, "(file)", "not a gzip file") from None
            raise InputError.single(
                self.file, lineno + 1, 0, "(file)",
                f"corrupt compressed data after byte {self._decompressed_offset()} of the "
                f"decompressed log ({exc})") from None
        except UnicodeDecodeError as exc:
            # Only from text streams opened by the caller (files are read as bytes).
            raise InputError.single(
                self.file, lineno + 1, 0, "(file)", f"not UTF-8 text ({exc.reason})"
            ) from None
        finally:
            stats.lines = lineno
            self._close_source()


class CycleReader(Closing, Iterator[Cycle]):
    """The control cycles of a log, streamed, grouped from the records of a
    :class:`RecordReader` (which it closes). Made by :func:`read_cycles`; see there.

    Attributes
    ----------
    file : str
        The log's name as given (``<stream>`` for a stream without a name).
    stats : ReadStats
        Counts of what was read and skipped; complete once iteration has ended.
    """

    def __init__(self, records: RecordReader) -> None:
        self._records = records
        self.file = self._records.file
        self.stats = self._records.stats
        self._gen = self._run()

    def __iter__(self) -> CycleReader:
        return self

    def __next__(self) -> Cycle:
        return next(self._gen)

    def close(self) -> None:
        """Stop reading and close the file (when the reader opened it)."""
        self._gen.close()
        self._records.close()

    def _backwards(self, record: OdometryRecord, message: str) -> None:
        """An odometry record that goes back in time: a bad line (no longer a record)."""
        self.stats.records -= 1
        key, _, text = message.partition(": ")
        self._records._bad(record.line, LineError(key, text))

    def _run(self) -> Generator[Cycle, None, None]:
        stats = self.stats
        builder = CycleBuilder(on_backwards=self._backwards)
        counts = builder.counts
        add = builder.add
        sync = builder.sync
        for rec in self._records._gen:  # the generator itself: one call less a record
            out = sync(rec.t) if type(rec) is SyncRecord else add(rec)  # type: ignore[arg-type]
            if out:
                stats.cycles = counts.cycles
                stats.late = counts.late
                yield from out
        out = builder.finish()
        stats.cycles = counts.cycles
        stats.late = counts.late
        stats.backwards = counts.backwards
        stats.trailing = counts.trailing
        yield from out


def read_cycles(
    path_or_stream: Source,
    *,
    strict: bool = False,
    on_warning: Callable[[LogWarning], None] | None = None,
) -> CycleReader:
    """Stream a log as control cycles.

    Parameters
    ----------
    path_or_stream : str, Path or stream
        The log: a path (a ``.gz`` one is read with gzip) or an open text or binary
        stream (not closed by the reader).
    strict : bool
        Raise :class:`~fusion.errors.InputError` at the first bad line instead of
        skipping it with a warning.
    on_warning : callable, optional
        Called with each :class:`LogWarning` as its line is skipped.

    Returns
    -------
    CycleReader
        An iterator of :class:`fusion.types.Cycle`, one per valid odometry record, in the
        file order of those records, grouped as described in this module's docstring and
        in docs/formats.md. Its ``stats`` is complete once iteration has ended. Poses are
        as in the log: odometry in the ``odom`` frame, ``initial_pose`` and
        ``ground_truth`` in the ``field`` frame, range points (metres, shape (N, 2)) and
        landmark observations in the ``base`` frame.

    Raises
    ------
    InputError
        At once for a missing or unreadable file; during iteration for a file that is not
        gzip (when named ``.gz``), or, with ``strict``, for the first bad line:
        ``file:line:col: key: message`` (``col`` is the JSON error column, else 0).
    """
    return CycleReader(RecordReader(path_or_stream, strict=strict, on_warning=on_warning))


def read_records(
    path_or_stream: Source,
    *,
    strict: bool = False,
    on_warning: Callable[[LogWarning], None] | None = None,
) -> RecordReader:
    """Stream the valid records of a log in file order (ground truth, snapshot files).

    Parameters and errors as :func:`read_cycles`; records of unknown types and bad lines
    are skipped and counted in the returned reader's ``stats``. Each record carries its
    1-based ``line``. Frames as in the log (see :func:`read_cycles`).
    """
    return RecordReader(path_or_stream, strict=strict, on_warning=on_warning)


# --------------------------------------------------------------------------- writing


def _obs_to_dict(o: LandmarkObservation) -> dict[str, Any]:
    d: dict[str, Any] = {"kind": o.kind, "bearing": o.bearing}
    if o.range is not None:
        d["range"] = o.range
    if o.id is not None:
        d["id"] = o.id
    if o.color is not None:
        d["color"] = o.color
    if o.shape is not None:
        d["shape"] = o.shape
    return d


def record_to_dict(record: Record) -> dict[str, Any]:
    """The contract's JSON form of a record: the exact inverse of reading.

    ``{"t", "type", ...fields}``; optional fields that are None are left out. Poses are
    ``[x, y, theta]`` in the record's frame (``odom`` for odometry, ``field`` for
    ``initial_pose`` and ``ground_truth``); points ``[[x, y], ...]`` in the ``base``
    frame. The record's ``line`` is not written.

    Raises
    ------
    TypeError
        If ``record`` is not one of the record types of :mod:`fusion.types`.
    """
    if isinstance(record, OdometryRecord | GroundTruthRecord):
        return {"t": record.t, "type": record.type, "pose": record.pose.to_list()}
    if isinstance(record, RangePointsRecord):
        return {"t": record.t, "type": "range_points", "points": record.points.tolist()}
    if isinstance(record, CompassRecord):
        d: dict[str, Any] = {"t": record.t, "type": "compass", "heading": record.heading}
        if record.field_strength is not None:
            d["field_strength"] = record.field_strength
        return d
    if isinstance(record, LandmarksRecord):
        return {
            "t": record.t,
            "type": "landmarks",
            "observations": [_obs_to_dict(o) for o in record.observations],
        }
    if isinstance(record, ContextRecord):
        return {"t": record.t, "type": "context", "values": dict(record.values)}
    if isinstance(record, InitialPoseRecord):
        d = {"t": record.t, "type": "initial_pose", "pose": record.pose.to_list()}
        if record.cov is not None:
            d["cov"] = np.asarray(record.cov, dtype=np.float64).tolist()
        return d
    if isinstance(record, ImageRecord):
        return {"t": record.t, "type": "image", "path": record.path}
    if isinstance(record, EventRecord):
        return {"t": record.t, "type": "event", "kind": record.kind, "values": dict(record.values)}
    raise TypeError(f"not a log record: {type(record).__name__}")


def _require_finite(obj: object, key: str) -> None:
    """Raise ValueError if a float anywhere in a JSON-ready value is NaN or infinite."""
    if isinstance(obj, float | np.floating):
        if not math.isfinite(obj):
            raise ValueError(f"{key}: non-finite number {obj!r} cannot be written")
    elif isinstance(obj, dict | MappingProxyType):
        for k, v in obj.items():
            _require_finite(v, f"{key}.{k}" if key else str(k))
    elif isinstance(obj, list | tuple):
        for i, v in enumerate(obj):
            _require_finite(v, f"{key}[{i}]")
    elif isinstance(obj, np.ndarray) and obj.dtype.kind in "fc" and not np.all(np.isfinite(obj)):
        raise ValueError(f"{key}: non-finite number cannot be written")


_DUMPS_OPTIONS: Final = orjson.OPT_APPEND_NEWLINE | orjson.OPT_SERIALIZE_NUMPY


class _Sink:
    """An output file or stream taking one JSON object a line."""

    def __init__(self, target: Source) -> None:
        self.file = _source_name(target)
        self._stream: IO[Any]
        if isinstance(target, str | Path):
            name = str(target)
            try:
                if name.endswith(".gz"):
                    self._stream = cast(IO[bytes], gzip.open(target, "wb"))  # noqa: SIM115
                else:
                    self._stream = open(target, "wb")  # noqa: SIM115 - closed by close()
            except OSError as exc:
                raise InputError.single(
                    name, 0, 0, "(file)", f"cannot write: {exc.strerror}"
                ) from None
            self._owned = True
        else:
            self._stream = target
            self._owned = False
        self._text = isinstance(self._stream, io.TextIOBase)
        self.closed = False

    def write_json(self, obj: object) -> None:
        if self.closed:
            raise ValueError(f"{self.file}: write to a closed writer")
        data = orjson.dumps(obj, option=_DUMPS_OPTIONS)
        self._stream.write(data.decode() if self._text else data)

    def flush(self) -> None:
        if not self.closed:
            self._stream.flush()

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        if self._owned:
            self._stream.close()
        else:
            self._stream.flush()


class _JsonLinesWriter(Closing):
    """What both writers share: the output, the count of lines, closing, ``with``."""

    def __init__(self, path_or_stream: Source) -> None:
        self._sink = _Sink(path_or_stream)
        self.file = self._sink.file
        self.count = 0
        """Lines written so far."""

    def close(self) -> None:
        """Flush and close (a stream given by the caller is flushed, not closed)."""
        self._sink.close()

    def flush(self) -> None:
        """Hand what was written to the output now (a live stream's reader waits for it)."""
        self._sink.flush()


class LogWriter(_JsonLinesWriter):
    """Write a log, one record a line (a context manager).

    Parameters
    ----------
    path_or_stream : str, Path or stream
        A path (``.gz`` is written with gzip; the file is replaced) or an open text or
        binary stream (flushed, not closed, by :meth:`close`).

    Examples
    --------
    >>> import io
    >>> from fusion.types import OdometryRecord, Pose
    >>> out = io.StringIO()
    >>> with LogWriter(out) as w:
    ...     w.write(OdometryRecord(0.5, Pose(1.0, 0.0, 0.25)))
    ...     w.write_dict({"t": 0.5, "type": "lidar_status", "ok": True})
    >>> print(out.getvalue(), end="")
    {"t":0.5,"type":"odometry","pose":[1.0,0.0,0.25]}
    {"t":0.5,"type":"lidar_status","ok":true}
    """

    def write(self, record: Record) -> None:
        """Write one record in its contract form (:func:`record_to_dict`).

        Raises
        ------
        ValueError
            If a number in the record is NaN or infinite (nothing is written).
        """
        d = record_to_dict(record)
        if isinstance(record, RangePointsRecord):
            _require_finite(record.t, "range_points.t")
            _require_finite(record.points, "range_points.points")
        else:
            _require_finite(d, record.type)
        self._sink.write_json(d)
        self.count += 1

    def write_dict(self, d: Mapping[str, Any]) -> None:
        """Write any JSON object as one line (records of other types, extra keys).

        Raises
        ------
        ValueError
            If a number in it is NaN or infinite (nothing is written).
        TypeError
            If a value is not JSON-serializable.
        """
        _require_finite(d, "")
        self._sink.write_json(dict(d))
        self.count += 1



_ESTIMATE_KEYS: Final = ("t", "pose", "cov", "mode", "applied", "rules")


class EstimatesWriter(_JsonLinesWriter):
    """Write an estimates file, one :class:`fusion.types.Estimate` a line.

    Each line is ``{"t", "pose", "cov", "mode", "applied", "rules", **extra}`` with the
    pose ``[x, y, theta]`` in the ``field`` frame (metres, radians) and ``cov`` its 3x3
    covariance, row-major. A context manager; paths and streams as :class:`LogWriter`.
    """

    def write(self, estimate: Estimate) -> None:
        """Write one estimate.

        Raises
        ------
        ValueError
            If ``t``, the pose, the covariance or a number in ``extra`` is NaN or
            infinite, if the covariance is not 3x3, or if ``extra`` repeats one of the
            six keys above. Nothing is written then: a non-finite pose never reaches a
            file.
        """
        t = estimate.t
        p = estimate.pose
        pose = [p.x, p.y, p.theta]
        if not (
            math.isfinite(t)
            and math.isfinite(pose[0])
            and math.isfinite(pose[1])
            and math.isfinite(pose[2])
        ):
            raise ValueError(
                f"estimate at t={t!r}: non-finite t or pose {pose!r} cannot be written"
            )
        cov = np.asarray(estimate.cov, dtype=np.float64)
        if cov.shape != (3, 3):
            raise ValueError(f"estimate at t={t!r}: cov must be 3x3, got shape {cov.shape}")
        rows = cov.tolist()
        # the sum of the nine is finite when all are (a C loop each row); when it is not,
        # a NaN or infinity is there, or finite entries overflowed: the exact test decides
        if not (math.isfinite(sum(rows[0]) + sum(rows[1]) + sum(rows[2])) or finite_array(cov)):
            raise ValueError(f"estimate at t={t!r}: non-finite cov cannot be written")
        mode = estimate.mode
        d: dict[str, Any] = {
            "t": t,
            "pose": pose,
            "cov": rows,
            "mode": mode.value if isinstance(mode, Mode) else str(mode),
            "applied": list(estimate.applied),
            "rules": list(estimate.rules),
        }
        if estimate.extra:
            for k, v in estimate.extra.items():
                if k in d:
                    raise ValueError(
                        f"estimate at t={t!r}: extra key {k!r} would override a required key"
                    )
                _require_finite(v, k)
                d[k] = v
        self._sink.write_json(d)
        self.count += 1



# --------------------------------------------------------------------------- estimates


@dataclass(frozen=True, slots=True, eq=False)
class EstimateRow:
    """One line of an estimates file, as read back.

    Attributes
    ----------
    t : float
        Time of the cycle, seconds.
    pose : ndarray, shape (3,)
        ``[x, y, theta]`` in the ``field`` frame, metres and radians (read-only).
    cov : ndarray, shape (3, 3)
        Covariance of the pose over (x, y, theta), m^2 / rad^2 (read-only).
    mode : str
        The cycle's strategy (``passive``, ``active``, ``hold``...).
    applied, rules : tuple of str
        The localizers applied and the rules fired that cycle.
    extra : Mapping
        Every other key of the line, as parsed.
    line : int
        1-based line in the file.
    """

    t: float
    pose: FloatArray
    cov: FloatArray
    mode: str
    applied: tuple[str, ...]
    rules: tuple[str, ...]
    extra: Mapping[str, Any] = field(default_factory=dict)
    line: int = 0


def _strings(v: object, key: str) -> tuple[str, ...]:
    if type(v) is not list:
        raise LineError(key, f"expected an array of strings, got {kind_of(v)}")
    for i, s in enumerate(v):
        if type(s) is not str:
            raise LineError(f"{key}[{i}]", f"expected a string, got {kind_of(s)}")
    return tuple(v)


def _estimate_row(d: Any, line: int) -> EstimateRow:
    if type(d) is not dict:
        raise LineError("(line)", f"expected a JSON object, got {kind_of(d)}")
    t = number(required(d, "t", "(estimate)"), "t")
    pose = required(d, "pose", "(estimate)")
    if not (type(pose) is list and len(pose) == 3):
        raise LineError("pose", f"expected [x, y, theta], got {kind_of(pose)}")
    for i, v in enumerate(pose):
        number(v, f"pose[{i}]")
    pose_arr = np.array(pose, dtype=np.float64)
    pose_arr.flags.writeable = False
    cov = required(d, "cov", "(estimate)")
    if type(cov) is not list or len(cov) != 3:
        raise LineError("cov", f"expected a 3x3 array, got {kind_of(cov)}")
    for i, row in enumerate(cov):
        if type(row) is not list or len(row) != 3:
            raise LineError(f"cov[{i}]", f"expected an array of 3 numbers, got {kind_of(row)}")
        for j, v in enumerate(row):
            number(v, f"cov[{i}][{j}]")
    cov_arr = np.array(cov, dtype=np.float64)
    cov_arr.flags.writeable = False
    mode = required(d, "mode", "(estimate)")
    if type(mode) is not str:
        raise LineError("mode", f"expected a string, got {kind_of(mode)}")
    applied = _strings(required(d, "applied", "(estimate)"), "applied")
    rules = _strings(required(d, "rules", "(estimate)"), "rules")
    extra = {k: v for k, v in d.items() if k not in _ESTIMATE_KEYS}
    return EstimateRow(t, pose_arr, cov_arr, mode, applied, rules, MappingProxyType(extra), line)


def read_estimates(path_or_stream: Source) -> Iterator[EstimateRow]:
    """Stream an estimates file (the output of ``fusion run``).

    Parameters
    ----------
    path_or_stream : str, Path or stream
        The file (``.gz`` read with gzip) or an open text or binary stream.

    Yields
    ------
    EstimateRow
        One per line, in file order; poses in the ``field`` frame. Blank lines are
        skipped.

    Raises
    ------
    InputError
        For a missing file or the first bad line (estimates files are written by this
        project, so a bad line is an error): ``file:line:col: key: message``.
    """
    name = _source_name(path_or_stream)
    for lineno, d in read_json_lines(path_or_stream):
        try:
            yield _estimate_row(d, lineno)
        except LineError as bad:
            raise InputError.single(name, lineno, bad.col, bad.key, bad.text) from None


def read_json_lines(path_or_stream: Source) -> Iterator[tuple[int, Any]]:
    """Each JSON value of a JSON-lines file (plain, ``.gz`` or a stream) with its 1-based
    line number; blank lines are skipped. The one loop of the readers of the files this
    project writes (estimates, traces).

    Raises
    ------
    InputError
        ``file:line:col: (line): ...`` for a line that is not JSON (as the log reader
        says it: :func:`fusion.records.json_problem`), a missing or unreadable file, a
        truncated or broken gzip file.
    """
    name = _source_name(path_or_stream)
    lines, owned = _open_read(path_or_stream)
    lineno = 0
    try:
        for raw in lines:
            lineno += 1
            try:
                d = orjson.loads(raw)
            except orjson.JSONDecodeError as err:
                if not raw.strip():
                    continue
                bad = json_problem(raw, err)
                raise InputError.single(name, lineno, bad.col, bad.key, bad.text) from None
            yield lineno, d
    except EOFError:
        raise InputError.single(
            name, lineno + 1, 0, "(file)", "the compressed file is truncated here"
        ) from None
    except gzip.BadGzipFile:
        raise InputError.single(name, 0, 0, "(file)", "not a gzip file") from None
    finally:
        if owned:
            close = getattr(lines, "close", None)
            if close is not None:
                close()


def read_json_objects(path_or_stream: Source) -> Iterator[tuple[int, dict[str, Any]]]:
    """:func:`read_json_lines` of a file whose every line is an object (a trace).

    Raises
    ------
    InputError
        As :func:`read_json_lines`, and ``file:line:0: (line): expected an object``.
    """
    name = _source_name(path_or_stream)
    for lineno, d in read_json_lines(path_or_stream):
        if not isinstance(d, dict):
            raise InputError.single(name, lineno, 0, "(line)", "expected an object")
        yield lineno, d
