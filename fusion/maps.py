"""Map files: read, check and write the reference map (segments and point landmarks).

A map file is YAML in the format of the contract (``/work/shared/interface.md``, "Map
file"); docs/maps.md documents it for users. Everything here goes through
:mod:`fusion.yamlio`, so every problem reads ``file:line:col: key: message`` with a key
path such as ``segments[2].end``, and every problem of a file is reported at once, in line
order.

What is checked
---------------
By the pydantic models (:class:`MapFileModel` and friends): unknown keys, missing keys,
wrong types (a point is exactly two numbers; ``true`` is not a number; an id is a
non-empty string), non-finite numbers (YAML ``.nan``, ``.inf``), unknown ``kind`` and
``shape`` values (the message lists the allowed ones).

By :func:`map_problems`, on the parsed document (pydantic cannot see across items):
an empty ``segments`` list, a segment shorter than :data:`MIN_SEGMENT_LENGTH` (zero
length), duplicate ids (one namespace for segments and landmarks together: an id names
one element of the map; the problem names the line of the first definition), and a
``shape`` on a landmark that is not a corner.

Public API: :func:`load_map`, :func:`map_from_located`, :func:`check_map`,
:func:`map_to_dict`, :func:`save_map`. All positions are in the ``field`` frame, metres.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any, Literal, TypeAlias, get_args

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Strict,
    StrictBool,
    model_validator,
)

from fusion.errors import InputError, Problem, problems_of
from fusion.types import FieldMap, Landmark, LandmarkKind, Segment, SegmentKind
from fusion.yamlio import MAP_LIMITS, Located, load_yaml, load_yaml_text, validate

__all__ = [
    "LANDMARK_KINDS",
    "LANDMARK_SHAPES",
    "MIN_SEGMENT_LENGTH",
    "SEGMENT_KINDS",
    "LandmarkModel",
    "LandmarkShape",
    "MapFileModel",
    "SegmentModel",
    "check_map",
    "load_map",
    "map_from_located",
    "map_problems",
    "map_to_dict",
    "map_to_yaml",
    "save_map",
]

LandmarkShape: TypeAlias = Literal["L", "T", "X"]

SEGMENT_KINDS: tuple[str, ...] = get_args(SegmentKind)
"""Allowed segment kinds: ``wall`` blocks sight, ``line`` is drawn on the ground."""
LANDMARK_KINDS: tuple[str, ...] = get_args(LandmarkKind)
"""Allowed landmark kinds."""
LANDMARK_SHAPES: tuple[str, ...] = get_args(LandmarkShape)
"""Allowed ``shape`` values of a corner (the type of line intersection)."""
MIN_SEGMENT_LENGTH = 1e-6
"""Metres. A segment shorter than this is reported as zero-length."""


# --------------------------------------------------------------------------- models


def _describe(value: object) -> str:
    """A short user-facing name of a YAML value's type ("a string", "a mapping"...)."""
    if value is None:
        return "nothing (null)"
    if isinstance(value, bool):
        return f"a boolean ({str(value).lower()})"
    if isinstance(value, int | float):
        return f"a single number ({value!r})"
    if isinstance(value, str):
        return f"a string ({value!r})"
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list | tuple):
        return f"a list of {len(value)} item{'s' if len(value) != 1 else ''}"
    return type(value).__name__  # pragma: no cover - YAML builds only the types above


def _point_shape(value: object) -> object:
    """Before-validator of a point: it must be a list of exactly two items."""
    if isinstance(value, list | tuple) and len(value) == 2:
        return value
    raise ValueError(f"a point is [x, y] (two numbers), got {_describe(value)}")


_NUMBER_AS_TEXT = re.compile(r"[-+]?([0-9]+\.?[0-9]*|\.[0-9]+)[eE][-+]?[0-9]+")
"""What a user means as a number but PyYAML reads as text (``1e-6``, ``2.5E3``)."""


def _number(value: object) -> object:
    """Before-validator of a coordinate: a finite int or float, never a bool or a string."""
    if (
        isinstance(value, str)
        and _NUMBER_AS_TEXT.fullmatch(value.strip())
        and math.isfinite(float(value))
    ):
        raise ValueError(
            f"a coordinate is a number, got a string ({value!r}): YAML 1.1 reads a number "
            f"with an exponent only with a dot and a sign, write {_yaml_float(float(value))}"
        )
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"a coordinate is a number, got {_describe(value)}")
    if not math.isfinite(value):
        raise ValueError(f"a coordinate must be a finite number, got {_yaml_special(value)}")
    return value


def _yaml_special(value: float) -> str:
    """How YAML spells a non-finite float (``.nan``, ``.inf``, ``-.inf``)."""
    if math.isnan(value):
        return ".nan"
    return ".inf" if value > 0 else "-.inf"


def _string(value: object) -> object:
    """Before-validator of a string value: YAML ``1`` or ``yes`` is not a string."""
    if not isinstance(value, str):
        hint = " (quote it)" if isinstance(value, int | float) else ""
        raise ValueError(f"expected a string, got {_describe(value)}{hint}")
    return value


def _nonempty_string(value: object) -> object:
    """Before-validator of an id or a colour: a string, not empty."""
    if _string(value) == "":
        raise ValueError("must not be empty")
    return value


def _list_of(what: str, hint: str = "") -> BeforeValidator:
    """A before-validator of a list field: YAML must give a list there."""

    def check(value: object) -> object:
        if not isinstance(value, list):
            raise ValueError(f"expected a list of {what}, got {_describe(value)}{hint}")
        return value

    return BeforeValidator(check)


def _require_mapping(value: object, what: str) -> object:
    """Before-validator body of a model: the item must be a YAML mapping."""
    if not isinstance(value, dict):
        raise ValueError(f"{what}, got {_describe(value)}")
    return value


_Number = Annotated[float, BeforeValidator(_number), Strict()]
"""A finite float; a YAML int is accepted, a bool or a string is not."""
Point = Annotated[tuple[_Number, _Number], BeforeValidator(_point_shape)]
"""``[x, y]`` in metres, ``field`` frame: exactly two finite numbers."""
Id = Annotated[str, BeforeValidator(_nonempty_string)]
"""A non-empty string, unique in the map across segments and landmarks."""
Text = Annotated[str, BeforeValidator(_string)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


class SegmentModel(_Model):
    """One item of ``segments``: a straight segment, ``field`` frame, metres."""

    @model_validator(mode="before")
    @classmethod
    def _is_mapping(cls, value: object) -> object:
        return _require_mapping(value, "a segment is a mapping {id, kind, start, end}")

    id: Id
    kind: SegmentKind
    start: Point
    end: Point
    see_through: StrictBool = False


class LandmarkModel(_Model):
    """One item of ``landmarks``: a point landmark, ``field`` frame, metres."""

    @model_validator(mode="before")
    @classmethod
    def _is_mapping(cls, value: object) -> object:
        return _require_mapping(
            value, "a landmark is a mapping {id, kind, position[, color][, shape]}"
        )

    id: Id
    kind: LandmarkKind
    position: Point
    color: Annotated[str, BeforeValidator(_nonempty_string)] | None = None
    shape: LandmarkShape | None = None


class MapFileModel(_Model):
    """A whole map file (the contract's keys plus the optional ``description``)."""

    name: Text
    description: Text | None = None
    segments: Annotated[list[SegmentModel], _list_of("segments")]
    landmarks: Annotated[
        list[LandmarkModel], _list_of("landmarks", " (leave the key out for none)")
    ] = []


# --------------------------------------------------------------------------- checks


def _finite_point(value: object) -> tuple[float, float] | None:
    """``value`` as a point when it is two finite non-bool numbers, else None."""
    if not isinstance(value, list) or len(value) != 2:
        return None
    out = []
    for v in value:
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            return None
        out.append(float(v))
    return (out[0], out[1])


def map_problems(doc: Located) -> list[Problem]:
    """The checks pydantic cannot make, on a parsed (possibly otherwise invalid) map.

    Malformed items are skipped here (the pydantic validation reports them), so the two
    together report every problem once.

    Parameters
    ----------
    doc : Located
        A map document from :func:`fusion.yamlio.load_yaml`.

    Returns
    -------
    list of Problem
        Empty ``segments``; zero-length segments (at ``segments[i].end``); duplicate ids
        across segments and landmarks (at the later ``id``, naming the first one's line);
        ``shape`` on a landmark that is not a corner. In document order.
    """
    data = doc.data
    problems: list[Problem] = []
    if not isinstance(data, dict):
        return problems
    first_line: dict[str, int] = {}

    def check_id(path: tuple[str | int, ...], item: dict[Any, Any]) -> None:
        ident = item.get("id")
        if not isinstance(ident, str) or not ident:
            return
        if ident in first_line:
            problems.append(doc.problem(
                (*path, "id"),
                f"duplicate id {ident!r} (first defined at line {first_line[ident]})",
            ))
        else:
            first_line[ident] = doc.where((*path, "id"))[0]

    segments = data.get("segments")
    if isinstance(segments, list):
        if not segments:
            problems.append(doc.problem(("segments",), "a map needs at least one segment"))
        for i, seg in enumerate(segments):
            if not isinstance(seg, dict):
                continue
            check_id(("segments", i), seg)
            start, end = _finite_point(seg.get("start")), _finite_point(seg.get("end"))
            if (
                start is not None
                and end is not None
                and math.hypot(end[0] - start[0], end[1] - start[1]) < MIN_SEGMENT_LENGTH
            ):
                problems.append(doc.problem(
                    ("segments", i, "end"),
                    f"zero-length segment: start and end are less than "
                    f"{MIN_SEGMENT_LENGTH:g} m apart",
                ))
            if seg.get("see_through") is True and seg.get("kind") == "line":
                problems.append(doc.problem(
                    ("segments", i, "see_through"),
                    "see_through is only for kind 'wall': a line blocks no sight",
                ))
    landmarks = data.get("landmarks")
    if isinstance(landmarks, list):
        for i, lm in enumerate(landmarks):
            if not isinstance(lm, dict):
                continue
            check_id(("landmarks", i), lm)
            if lm.get("shape") is not None and "kind" in lm and lm["kind"] != "corner":
                problems.append(doc.problem(
                    ("landmarks", i, "shape"),
                    f"a shape is only for kind 'corner', this is {lm['kind']!r}",
                ))
    return problems


def _sorted(problems: Sequence[Problem]) -> list[Problem]:
    """Problems in document order (stable), without exact repeats."""
    seen: set[Problem] = set()
    out = []
    for p in sorted(problems, key=lambda p: (p.line, p.col)):
        if p not in seen:
            seen.add(p)
            out.append(p)
    return out


# --------------------------------------------------------------------------- reading


def map_from_located(doc: Located) -> FieldMap:
    """Validate a parsed map document and build the :class:`~fusion.types.FieldMap`.

    Parameters
    ----------
    doc : Located
        From :func:`fusion.yamlio.load_yaml` / :func:`fusion.yamlio.load_yaml_text`.

    Returns
    -------
    FieldMap
        Segments and landmarks in file order; positions in metres, ``field`` frame.
        The optional ``description`` is not kept (FieldMap has no field for it).

    Raises
    ------
    InputError
        With every problem of the document, in line order.
    """
    if not isinstance(doc.data, dict):
        raise InputError([doc.problem(
            (), f"a map file is a mapping with keys name, segments, landmarks; "
                f"got {_describe(doc.data)}",
        )])
    problems = map_problems(doc)
    try:
        model = validate(doc, MapFileModel)
    except InputError as err:
        raise InputError(_sorted([*err.problems, *problems])) from None
    if problems:
        raise InputError(_sorted(problems))
    return FieldMap(
        name=model.name,
        segments=tuple(
            Segment(s.id, s.kind, (float(s.start[0]), float(s.start[1])),
                    (float(s.end[0]), float(s.end[1])), s.see_through)
            for s in model.segments
        ),
        landmarks=tuple(
            Landmark(lm.id, lm.kind, (float(lm.position[0]), float(lm.position[1])),
                     lm.color, lm.shape)
            for lm in model.landmarks
        ),
    )


def load_map(path: str | Path) -> FieldMap:
    """Read a map file.

    Parameters
    ----------
    path : str or Path
        The YAML map file; it is named as given in messages.

    Returns
    -------
    FieldMap
        The map, ``field`` frame, metres.

    Raises
    ------
    InputError
        Every problem of the file (missing file, YAML syntax, duplicate YAML keys,
        unknown or missing keys, bad values, zero-length segments, duplicate ids...),
        each as ``file:line:col: key: message``, in line order.
    """
    return map_from_located(load_yaml(path, limits=MAP_LIMITS))


def check_map(path: str | Path) -> list[Problem]:
    """Every problem of the map file at ``path``, in line order; empty when it is valid."""
    return problems_of(load_map, path)


# --------------------------------------------------------------------------- writing


_PLAIN = re.compile(r"[A-Za-z_][A-Za-z0-9_.\-]*")
_YAML_WORDS = frozenset({"y", "n", "yes", "no", "true", "false", "on", "off", "null"})


def _printable(o: int) -> bool:
    """True for a code point YAML holds as is (printable, not a line break, not a BOM)."""
    return 0x20 <= o <= 0x7E or o >= 0x10000 or (
        0xA0 <= o <= 0xFFFD and not 0xD800 <= o <= 0xDFFF and o not in (0x2028, 0x2029, 0xFEFF)
    )


def _yaml_str(s: str) -> str:
    """``s`` as a YAML scalar that reads back as exactly ``s`` (plain when safe)."""
    if _PLAIN.fullmatch(s) and s.lower() not in _YAML_WORDS:
        return s
    out = ['"']
    for ch in s:
        o = ord(ch)
        if ch in '"\\':
            out.append("\\" + ch)
        elif _printable(o):
            out.append(ch)
        elif o <= 0xFF:
            out.append(f"\\x{o:02x}")
        else:
            out.append(f"\\u{o:04x}")
    out.append('"')
    return "".join(out)


def _yaml_float(v: float) -> str:
    """A finite float as a YAML 1.1 float that reads back bit-identical."""
    if not math.isfinite(v):
        raise ValueError(f"a map holds only finite numbers, got {v!r}")
    s = repr(float(v))
    mantissa, e, exponent = s.partition("e")
    if e and "." not in mantissa:  # PyYAML reads '1e-07' as a string: it needs the dot
        s = f"{mantissa}.0e{exponent}"
    return s


def _yaml_point(p: Sequence[float]) -> str:
    return f"[{_yaml_float(p[0])}, {_yaml_float(p[1])}]"


def map_to_dict(field_map: FieldMap) -> dict[str, Any]:
    """The map as plain data in the map-file format (JSON/YAML-ready).

    Parameters
    ----------
    field_map : FieldMap
        Positions in metres, ``field`` frame.

    Returns
    -------
    dict
        ``{"name", "segments": [{id, kind, start, end[, see_through]}], "landmarks": [{id,
        kind, position[, color][, shape]}]}``; points as ``[x, y]`` lists of floats.
        ``see_through``, ``color`` and ``shape`` appear only when set.
    """
    landmarks = []
    for lm in field_map.landmarks:
        item: dict[str, Any] = {
            "id": lm.id, "kind": lm.kind, "position": [lm.position[0], lm.position[1]]
        }
        if lm.color is not None:
            item["color"] = lm.color
        if lm.shape is not None:
            item["shape"] = lm.shape
        landmarks.append(item)
    segments = []
    for s in field_map.segments:
        seg: dict[str, Any] = {"id": s.id, "kind": s.kind, "start": [s.start[0], s.start[1]],
                               "end": [s.end[0], s.end[1]]}
        if s.see_through:
            seg["see_through"] = True
        segments.append(seg)
    return {"name": field_map.name, "segments": segments, "landmarks": landmarks}


def map_to_yaml(field_map: FieldMap, header_comment: str | None = None) -> str:
    """The text of a map file for ``field_map``, one flow-style item a line.

    Parameters
    ----------
    field_map : FieldMap
        Positions in metres, ``field`` frame.
    header_comment : str, optional
        Written first, each line as a ``# `` comment.

    Returns
    -------
    str
        YAML that :func:`load_map` reads back into an equal map (same name, segments and
        landmarks, floats bit-identical).

    Raises
    ------
    ValueError
        If the map is not valid (the problems are in the message: zero-length segment,
        duplicate id, non-finite number, unknown kind, no segments...), or the header
        comment holds a character a YAML file cannot hold.
    """
    lines: list[str] = []
    if header_comment is not None:
        for text in header_comment.splitlines() or [""]:
            if any(not _printable(ord(ch)) and ch != "\t" for ch in text):
                raise ValueError(f"header comment has a non-printable character: {text!r}")
            lines.append(f"# {text}".rstrip())
    data = map_to_dict(field_map)
    lines.append(f"name: {_yaml_str(data['name'])}")
    lines.append("segments:" if data["segments"] else "segments: []")
    for s in data["segments"]:
        lines.append(
            f"  - {{id: {_yaml_str(s['id'])}, kind: {_yaml_str(s['kind'])}, "
            f"start: {_yaml_point(s['start'])}, end: {_yaml_point(s['end'])}"
            f"{', see_through: true' if s.get('see_through') else ''}}}"
        )
    if data["landmarks"]:
        lines.append("landmarks:")
        for lm in data["landmarks"]:
            extra = "".join(
                f", {key}: {_yaml_str(lm[key])}" for key in ("color", "shape") if key in lm
            )
            lines.append(
                f"  - {{id: {_yaml_str(lm['id'])}, kind: {_yaml_str(lm['kind'])}, "
                f"position: {_yaml_point(lm['position'])}{extra}}}"
            )
    text = "\n".join(lines) + "\n"
    try:
        back = map_from_located(load_yaml_text(text, "<map being saved>", limits=MAP_LIMITS))
    except InputError as err:
        raise ValueError(f"not a valid map, not written:\n{err}") from None
    if map_to_dict(back) != data:  # pragma: no cover - a bug in this writer
        raise RuntimeError("map_to_yaml: the written map does not read back identically")
    return text


def save_map(field_map: FieldMap, path: str | Path, header_comment: str | None = None) -> None:
    """Write ``field_map`` as a map file that :func:`load_map` reads back identically.

    Parameters
    ----------
    field_map : FieldMap
        Positions in metres, ``field`` frame.
    path : str or Path
        The file to (over)write, UTF-8.
    header_comment : str, optional
        Written at the top, each line as a ``# `` comment (where the map comes from...).

    Raises
    ------
    ValueError
        If the map is not valid; nothing is written then (see :func:`map_to_yaml`).
    """
    text = map_to_yaml(field_map, header_comment)
    Path(path).write_text(text, encoding="utf-8")
