"""One log record's validation: a JSON object to a typed record of :mod:`fusion.types`.

The log's readers (:mod:`fusion.logio`) and the cycle builder (:mod:`fusion.cycles`)
both take records through :func:`parse_record`, so a record is valid or not the same way
whether it comes from a file, from stdin or from user code. A problem raises
:class:`LineError` (a ``ValueError``) naming the key (a dotted path into the record,
``range_points.points[3][1]``) and what is wrong; the texts are listed in
docs/formats.md, "Bad lines and what happens to them".

Besides the contract's record types there is :class:`SyncRecord`: the live stream's
``sync`` record (``every record up to t has been sent``), which belongs to no cycle.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass
from itertools import chain
from types import MappingProxyType
from typing import Any, Final, Literal

import numpy as np
import orjson

from fusion.types import (
    CompassRecord,
    ContextRecord,
    EventRecord,
    FloatArray,
    GroundTruthRecord,
    ImageRecord,
    InitialPoseRecord,
    LandmarkKind,
    LandmarkObservation,
    LandmarksRecord,
    OdometryRecord,
    Pose,
    RangePointsRecord,
    Record,
    as_covariance,
)

__all__ = [
    "KNOWN_TYPES",
    "LineError",
    "SyncRecord",
    "json_problem",
    "kind_of",
    "number",
    "parse_record",
    "required",
]

KNOWN_TYPES: Final = (
    "initial_pose",
    "odometry",
    "compass",
    "range_points",
    "landmarks",
    "context",
    "ground_truth",
    "image",
    "event",
)
"""The record types that become typed records (``sync`` is known too, see
:class:`SyncRecord`; any other type is skipped and counted)."""

_OBS_KINDS: Final = ("goal_post", "corner")
_pack = struct.pack


@dataclass(frozen=True, slots=True)
class SyncRecord:
    """``{"t": T, "type": "sync"}``: every record up to ``T`` has been sent, so the cycle
    at ``T``, if there is one, is complete (a live stream's way to close a cycle without
    waiting for the next record). It belongs to no cycle.

    Attributes
    ----------
    t : float
        Seconds.
    line : int
        1-based line in the log (0 when not read from one).
    """

    t: float
    line: int = 0
    type: Literal["sync"] = "sync"


class LineError(ValueError):
    """One thing wrong with one record: ``key`` (dotted path), ``text``, and for a JSON
    syntax error the 1-based column ``col`` (else 0)."""

    def __init__(self, key: str, text: str, col: int = 0) -> None:
        super().__init__(f"{key}: {text}")
        self.key = key
        self.text = text
        self.col = col


def kind_of(v: object) -> str:
    """How a JSON value is named in messages."""
    if v is None:
        return "null"
    if v is True:
        return "true"
    if v is False:
        return "false"
    if isinstance(v, str):
        return "a string"
    if isinstance(v, int | float):
        return "a number"
    if isinstance(v, list):
        return f"an array of {len(v)}"
    if isinstance(v, dict):
        return "an object"
    return type(v).__name__  # pragma: no cover - orjson yields only JSON types


_NUMBER_TYPES: Final = frozenset({float, int})
"""The types of JSON numbers as orjson reads them (bool is not one)."""


def _is_num(v: object) -> bool:
    t = type(v)
    return t is float or t is int


def required(d: dict[str, Any], key: str, parent: str) -> Any:
    try:
        return d[key]
    except KeyError:
        raise LineError(parent, f"missing key '{key}'") from None


def number(v: object, key: str) -> float:
    if _is_num(v):
        return float(v)  # type: ignore[arg-type]
    raise LineError(key, f"expected a number, got {kind_of(v)}")


def _optnumber(v: object, key: str) -> float | None:
    if v is None:
        return None
    if _is_num(v):
        return float(v)  # type: ignore[arg-type]
    raise LineError(key, f"expected a number or null, got {kind_of(v)}")


def _opt_string(v: object, key: str) -> str | None:
    if v is None or type(v) is str:
        return v
    raise LineError(key, f"expected a string or null, got {kind_of(v)}")


def _pose(p: object, key: str) -> Pose:
    if type(p) is list and len(p) == 3:
        x, y, th = p
        if type(x) in _NUMBER_TYPES and type(y) in _NUMBER_TYPES and type(th) in _NUMBER_TYPES:
            return Pose(x, y, th)
        for i, v in enumerate(p):
            number(v, f"{key}[{i}]")
    raise LineError(key, f"expected [x, y, theta], got {kind_of(p)}")


def _cov(c: object, key: str) -> FloatArray:
    if type(c) is not list or len(c) != 3:
        raise LineError(key, f"expected a 3x3 array, got {kind_of(c)}")
    for i, row in enumerate(c):
        if type(row) is not list or len(row) != 3:
            raise LineError(f"{key}[{i}]", f"expected an array of 3 numbers, got {kind_of(row)}")
        for j, v in enumerate(row):
            number(v, f"{key}[{i}][{j}]")
    try:
        return as_covariance(c)
    except ValueError:
        raise LineError(key, "negative variance on the diagonal") from None


def _points(pts: object, key: str, no_bools: bool = False) -> FloatArray:
    """``[[x, y], ...]`` as a read-only float64 array, shape (N, 2); ``no_bools``: the line
    holds no ``true``/``false`` literal, so no value in it is a boolean."""
    if type(pts) is list:
        n = len(pts)
        if n == 0:
            arr = np.zeros((0, 2), dtype=np.float64)
            arr.flags.writeable = False
            return arr
        # Fast path, C loops only. zip() takes the points apart into their columns, and
        # there are two columns when every point has length 2 (it refuses numbers and
        # null, and points of unequal lengths). struct's "d" takes exactly the JSON
        # numbers and booleans (as float() converts them, bit for bit), and refuses
        # strings, null, arrays and objects with struct.error (a string or an object of
        # length 2 comes apart into strings); it packs the 2N numbers, xs then ys, twice
        # as fast as two array("d"). Booleans are ruled out by the line's text
        # (``no_bools``), or else by a type test.
        try:
            cols = list(zip(*pts, strict=True))
        except (TypeError, ValueError):
            cols = []
        if len(cols) == 2:
            xs, ys = cols
            try:
                if no_bools or set(map(type, chain(xs, ys))) <= _NUMBER_TYPES:
                    packed = _pack(f"{2 * n}d", *xs, *ys)
                    arr = np.empty((n, 2), dtype=np.float64)
                    arr.T[:] = np.frombuffer(packed, dtype=np.float64).reshape(2, n)
                    arr.flags.writeable = False
                    return arr
            except struct.error:
                pass
        for i, p in enumerate(pts):
            if type(p) is not list or len(p) != 2:
                raise LineError(f"{key}[{i}]", f"expected [x, y], got {kind_of(p)}")
            number(p[0], f"{key}[{i}][0]")
            number(p[1], f"{key}[{i}][1]")
    raise LineError(key, f"expected an array of [x, y] points, got {kind_of(pts)}")


def _observation(o: object, key: str) -> LandmarkObservation:
    if type(o) is not dict:
        raise LineError(key, f"expected an object, got {kind_of(o)}")
    kind = required(o, "kind", key)
    if type(kind) is not str or kind not in _OBS_KINDS:
        got = orjson.dumps(kind).decode() if type(kind) is str else kind_of(kind)
        raise LineError(f"{key}.kind", f'expected "goal_post" or "corner", got {got}')
    bearing = number(required(o, "bearing", key), f"{key}.bearing")
    lk: LandmarkKind = "goal_post" if kind == "goal_post" else "corner"
    return LandmarkObservation(
        lk,
        bearing,
        _optnumber(o.get("range"), f"{key}.range"),
        _opt_string(o.get("id"), f"{key}.id"),
        _opt_string(o.get("color"), f"{key}.color"),
        _opt_string(o.get("shape"), f"{key}.shape"),
    )


_SCALARS: Final = frozenset({bool, int, float, str, type(None)})


# One parser per known type: (object, t, line) -> Record. Required keys missing or
# wrong-typed raise LineError; extra keys are ignored.


def _p_initial_pose(d: dict[str, Any], t: float, line: int) -> Record:
    pose = _pose(required(d, "pose", "initial_pose"), "initial_pose.pose")
    c = d.get("cov")
    cov = None if c is None else _cov(c, "initial_pose.cov")
    return InitialPoseRecord(t, pose, cov, line)


def _p_odometry(d: dict[str, Any], t: float, line: int) -> Record:
    return OdometryRecord(t, _pose(required(d, "pose", "odometry"), "odometry.pose"), line)


def _p_ground_truth(d: dict[str, Any], t: float, line: int) -> Record:
    return GroundTruthRecord(t, _pose(required(d, "pose", "ground_truth"), "ground_truth.pose"),
                             line)


def _p_compass(d: dict[str, Any], t: float, line: int) -> Record:
    heading = number(required(d, "heading", "compass"), "compass.heading")
    strength = _optnumber(d.get("field_strength"), "compass.field_strength")
    return CompassRecord(t, heading, strength, line)


def _p_range_points(d: dict[str, Any], t: float, line: int,
                    raw: bytes | str | None = None) -> Record:
    # every true has a "u", every false an "f" (one memchr each, no substring search)
    no_bools = raw is not None and (
        b"u" not in raw and b"f" not in raw if isinstance(raw, bytes)
        else "u" not in raw and "f" not in raw)
    pts = _points(required(d, "points", "range_points"), "range_points.points", no_bools)
    return RangePointsRecord(t, pts, line)


def _p_landmarks(d: dict[str, Any], t: float, line: int) -> Record:
    obs = required(d, "observations", "landmarks")
    if type(obs) is not list:
        raise LineError("landmarks.observations", f"expected an array, got {kind_of(obs)}")
    return LandmarksRecord(
        t,
        tuple(_observation(o, f"landmarks.observations[{i}]") for i, o in enumerate(obs)),
        line,
    )


def _scalar_values(values: Any, key: str) -> MappingProxyType[str, Any]:
    """``values`` (the record's ``key``) as a read-only mapping of JSON scalars."""
    if type(values) is not dict:
        raise LineError(key, f"expected an object, got {kind_of(values)}")
    for name, v in values.items():
        if type(v) not in _SCALARS:
            raise LineError(
                f"{key}.{name}",
                "expected a JSON scalar (true, false, a number, a string or null), "
                f"got {kind_of(v)}",
            )
    return MappingProxyType(values)


def _p_context(d: dict[str, Any], t: float, line: int) -> Record:
    values = _scalar_values(required(d, "values", "context"), "context.values")
    return ContextRecord(t, values, line)


def _name(d: dict[str, Any], key: str, record: str) -> str:
    """The record's ``key``: a required, non-empty string."""
    value = required(d, key, record)
    if type(value) is not str or not value:
        got = "an empty string" if value == "" else kind_of(value)
        raise LineError(f"{record}.{key}", f"expected a non-empty string, got {got}")
    return value


def _p_image(d: dict[str, Any], t: float, line: int) -> Record:
    return ImageRecord(t, _name(d, "path", "image"), line)


def _p_event(d: dict[str, Any], t: float, line: int) -> Record:
    kind = _name(d, "kind", "event")
    return EventRecord(t, kind, _scalar_values(d.get("values", {}), "event.values"), line)


_PARSERS: Final[dict[str, Callable[[dict[str, Any], float, int], Record]]] = {
    "initial_pose": _p_initial_pose,
    "odometry": _p_odometry,
    "compass": _p_compass,
    "range_points": _p_range_points,
    "landmarks": _p_landmarks,
    "context": _p_context,
    "ground_truth": _p_ground_truth,
    "image": _p_image,
    "event": _p_event,
}
assert tuple(_PARSERS) == KNOWN_TYPES


def json_problem(raw: bytes | str, err: orjson.JSONDecodeError) -> LineError:
    """Turn an orjson error into the reader's message, naming NaN/Infinity and overflow."""
    pos = err.pos
    # 1-based column within the line (in bytes for files); an error at the line end (a
    # truncated line) is one past its last character, not on "the next line".
    end = len(raw.rstrip(b"\r\n")) if isinstance(raw, bytes) else len(raw.rstrip("\r\n"))
    col = min(pos, end) + 1
    msg = err.msg
    for lit in ("NaN", "Infinity"):
        for sign in ("-", "+", ""):
            start = pos - len(sign)
            word = sign + lit
            if start >= 0 and (
                raw.startswith(word.encode(), start)
                if isinstance(raw, bytes)
                else raw.startswith(word, start)
            ):
                return LineError(
                    "(line)",
                    f"non-finite number {word} at column {col - len(sign)} "
                    "(JSON has no NaN or Infinity)",
                    col - len(sign),
                )
    if "infinity when parsed" in msg:
        return LineError("(line)", f"number at column {col} overflows to infinity", col)
    if "UTF-8" in msg and "BOM" not in msg:
        return LineError("(line)", "not valid UTF-8 text", 1)
    return LineError("(line)", f"invalid JSON at column {col}: {msg}", col)


def parse_record(
    d: Any, line: int = 0, raw: bytes | str | None = None
) -> Record | SyncRecord | str:
    """One JSON value (as orjson or json parsed it) as a typed record.

    Parameters
    ----------
    d : object
        The record: a ``dict`` with ``t``, ``type`` and the type's keys (extra keys are
        ignored).
    line : int
        1-based line in the log, stored in the record (0 for none).
    raw : bytes or str, optional
        The line's text: lets range points skip a type test (see :func:`_points`).

    Returns
    -------
    Record, SyncRecord or str
        The typed record, or the name of an unknown type (the caller skips and counts it).

    Raises
    ------
    LineError
        The first problem of the record (a ``ValueError``; ``str(err)`` is
        ``key: what is wrong``).
    """
    if type(d) is not dict:
        raise LineError("(line)", f"expected a JSON object, got {kind_of(d)}")
    try:
        typ = d["type"]
    except KeyError:
        raise LineError("(record)", "missing key 'type'") from None
    if type(typ) is not str:
        raise LineError("type", f"expected a string, got {kind_of(typ)}")
    try:
        t = d["t"]
    except KeyError:
        raise LineError(typ, "missing key 't'") from None
    if type(t) is not float and type(t) is not int:
        raise LineError(f"{typ}.t", f"expected a number, got {kind_of(t)}")
    if typ == "range_points":
        return _p_range_points(d, float(t), line, raw)
    if typ == "sync":
        return SyncRecord(float(t), line)
    parser = _PARSERS.get(typ)
    if parser is None:
        return typ
    return parser(d, float(t), line)
