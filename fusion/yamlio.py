"""YAML input that remembers where every value came from, and pydantic errors at file:line:col.

PyYAML's ordinary loaders drop the node marks and silently keep the last of two equal
keys. :func:`load_yaml` builds plain Python values (dicts, lists, str, int, float, bool,
None) straight from the parser's event stream, rejects duplicate keys, and returns a
:class:`Located` document whose :meth:`Located.where` answers "which line and column does
the key path ``segments[3].start`` stand at?". :func:`validate` runs a pydantic model over
the document and turns every validation error into a :class:`~fusion.errors.Problem` at
the position of the offending key.

Every file format of the project (maps, robot configurations, rule files, scenarios,
cameras, sidecars) is read through here, so they all report errors the same way and share
one set of bounds (:class:`YamlLimits`): the file's size, the number of nodes, the nesting
depth, and no aliases (``*name``) nor merge keys (``<<``). Aliases are refused because
each one repeats a whole subtree: nine lines of nested aliases expand to millions of
nodes. The parser is streamed and stops at the first breach, so a hostile file costs what
its first :attr:`YamlLimits.max_nodes` nodes cost, never more.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final, TypeVar

import yaml
from pydantic import BaseModel, ValidationError
from pydantic_core import ErrorDetails

from fusion.errors import InputError, Problem, format_key, reading

__all__ = [
    "DEFAULT_LIMITS",
    "MAP_LIMITS",
    "Located",
    "ScalarMark",
    "YamlLimits",
    "load_yaml",
    "load_yaml_text",
    "read_text",
    "validate",
]

_Loader: type[yaml.SafeLoader] = getattr(yaml, "CSafeLoader", yaml.SafeLoader)

M = TypeVar("M", bound=BaseModel)

KeyPath = tuple[str | int, ...]


@dataclass(frozen=True, slots=True)
class YamlLimits:
    """Bounds on one YAML input file; a breach is an :class:`~fusion.errors.InputError`.

    Attributes
    ----------
    max_bytes : int
        Size of the file in bytes.
    max_nodes : int
        Scalars, mappings and sequences, keys included.
    max_depth : int
        Nesting of mappings and sequences.
    """

    max_bytes: int = 1024 * 1024
    max_nodes: int = 20_000
    max_depth: int = 32


DEFAULT_LIMITS: Final = YamlLimits()
"""Rule files, robot configurations, cameras, scenarios, sidecars: 1 MiB, 20,000 nodes,
32 levels. The largest shipped one (configs/rules/robocup.yaml) is 6 kB and 177 nodes; a
rule file at the node limit holds some 2,000 rules."""

MAP_LIMITS: Final = YamlLimits(max_bytes=8 * 1024 * 1024, max_nodes=500_000, max_depth=32)
"""Map files: 8 MiB, 500,000 nodes. A map of 20,000 segments is 1.4 MB and 260,000
nodes; the largest shipped one (configs/maps/spl-2020.yaml) 8 kB and 738 nodes."""


@dataclass(frozen=True, slots=True)
class ScalarMark:
    """Where a scalar value stands: its first character (a quote or a block indicator
    included), its last line, and its style (None when plain; ``'``, ``"``, ``|``,
    ``>``). Lines and columns 1-based."""

    line: int
    col: int
    style: str | None
    end_line: int


@dataclass(frozen=True)
class Located:
    """A parsed YAML document with the position of every node.

    Attributes
    ----------
    file : str
        The file's path as given (used in messages).
    data : Any
        The document as plain Python values.
    marks : dict
        ``key path -> (line, col)``, 1-based, for every mapping value and list item; for
        a mapping value the position is that of its key.
    scalars : dict
        ``key path -> ScalarMark`` of every scalar value, when asked for (see
        :func:`load_yaml_text`); empty otherwise.
    """

    file: str
    data: Any
    marks: dict[KeyPath, tuple[int, int]]
    scalars: dict[KeyPath, ScalarMark] = field(default_factory=dict)

    def where(self, path: Sequence[str | int]) -> tuple[int, int]:
        """Position of the deepest known prefix of ``path`` (the document start if none)."""
        p = tuple(path)
        while p:
            if p in self.marks:
                return self.marks[p]
            p = p[:-1]
        return self.marks.get((), (1, 1))

    def problem(self, path: Sequence[str | int], message: str) -> Problem:
        """A :class:`Problem` at ``path`` in this document."""
        line, col = self.where(path)
        return Problem(self.file, line, col, format_key(path), message)


def _pos(event: yaml.Event) -> tuple[int, int]:
    mark = event.start_mark
    return (mark.line + 1, mark.column + 1) if mark is not None else (0, 0)


_MAP_TAG: Final = "tag:yaml.org,2002:map"
_SEQ_TAG: Final = "tag:yaml.org,2002:seq"
_STR_TAG: Final = "tag:yaml.org,2002:str"
_MERGE_TAG: Final = "tag:yaml.org,2002:merge"
_SCALAR_TAGS: Final = frozenset({
    "tag:yaml.org,2002:null", "tag:yaml.org,2002:bool", "tag:yaml.org,2002:int",
    "tag:yaml.org,2002:float", _STR_TAG, "tag:yaml.org,2002:timestamp",
})
_NO_KEY: Final = object()
# plain scalars that YAML 1.1 resolves to int and float, read by Python directly (the
# resolver's general patterns also take '0x1F', '1_000', '.inf'...: the slow path)
_INT: Final = re.compile(r"[-+]?(?:0|[1-9][0-9]*)\Z")
_FLOAT: Final = re.compile(r"[-+]?[0-9]+\.[0-9]*(?:[eE][-+][0-9]+)?\Z")


class _BreachError(Exception):
    """A limit broken: the one problem of the file."""

    def __init__(self, problem: Problem) -> None:
        super().__init__(str(problem))
        self.problem = problem


class _Frame:
    """An open mapping or sequence: its value, key path and, for a mapping, the pending
    key and the keys seen. ``skip`` frames swallow a refused key's value."""

    __slots__ = ("items", "key", "path", "seen", "skip")

    def __init__(self, items: dict[Any, Any] | list[Any] | None, path: KeyPath,
                 skip: bool = False) -> None:
        self.items = items
        self.path = path
        self.key: Any = _NO_KEY
        self.seen: dict[Any, int] = {}
        self.skip = skip


class _Builder:
    """Plain values from the parser's events, with marks, duplicate keys and the limits."""

    def __init__(self, file: str, limits: YamlLimits, scalar_marks: bool) -> None:
        self.file = file
        self.limits = limits
        self.marks: dict[KeyPath, tuple[int, int]] = {}
        self.scalars: dict[KeyPath, ScalarMark] | None = {} if scalar_marks else None
        self.problems: list[Problem] = []
        self.nodes = 0
        self.documents = 0
        self.root: Any = None
        self.has_root = False
        self._loader = _Loader("")
        self._stack: list[_Frame] = []
        self._cache: dict[str, tuple[Any, bool]] = {}

    def problem(self, event: yaml.Event, path: KeyPath, message: str) -> None:
        self.problems.append(Problem(self.file, *_pos(event), format_key(path), message))

    def feed(self, events: Any) -> None:
        """Consume the event stream (raises yaml errors and :class:`_BreachError`)."""
        stack = self._stack
        max_nodes = self.limits.max_nodes
        marks, scalars = self.marks, self.scalars
        plain = self._plain
        scalar_event = yaml.ScalarEvent
        for ev in events:
            cls = type(ev)
            if cls is scalar_event:
                self.nodes += 1
                top = stack[-1] if stack else None
                if (top is not None and ev.tag is None and not top.skip
                        and top.key is not _SKIP and self.nodes <= max_nodes):
                    # the common case, inline: an untagged scalar in an open collection
                    if ev.style or not ev.implicit[0]:
                        value, ok = ev.value, True
                    else:
                        value, ok = plain(ev.value)
                    if ok:
                        items = top.items
                        if type(items) is list:
                            path: KeyPath = (*top.path, len(items))
                            items.append(value)
                        elif top.key is _NO_KEY:
                            self._key(ev, top, value, None)
                            continue
                        else:
                            path = (*top.path, str(top.key))
                            items[top.key] = value  # type: ignore[index]
                            top.key = _NO_KEY
                        mark = ev.start_mark
                        if type(items) is list:
                            marks[path] = (mark.line + 1, mark.column + 1)
                        if scalars is not None:
                            scalars[path] = ScalarMark(mark.line + 1, mark.column + 1,
                                                       ev.style or None, ev.end_mark.line + 1)
                        continue
                self.nodes -= 1
            if cls is scalar_event or cls is yaml.MappingStartEvent or \
                    cls is yaml.SequenceStartEvent or cls is yaml.AliasEvent:
                self.nodes += 1
                if self.nodes > max_nodes:
                    raise _BreachError(Problem(
                        self.file, *_pos(ev), "(document)",
                        f"more than {max_nodes} YAML nodes (the limit of an input file)"))
                if stack and stack[-1].skip:
                    if cls is not yaml.ScalarEvent and cls is not yaml.AliasEvent:
                        stack.append(_Frame(None, (), skip=True))
                    continue
                self._node(ev, cls)
            elif cls is yaml.MappingEndEvent or cls is yaml.SequenceEndEvent:
                stack.pop()
            elif cls is yaml.DocumentStartEvent:
                self.documents += 1
                if self.documents > 1:
                    mark = ev.start_mark
                    raise InputError.single(
                        self.file, mark.line + 1, mark.column + 1, "(document)",
                        "YAML syntax error: a file holds one YAML document, "
                        "found a second one ('---')")

    def _place(self, ev: yaml.Event, value: Any) -> tuple[bool, KeyPath]:
        """Put ``value`` where it goes; returns (placed as a value, its path). A mapping
        key is held until its value arrives."""
        stack = self._stack
        if not stack:
            self.root, self.has_root = value, True
            self.marks[()] = _pos(ev)
            return True, ()
        top = stack[-1]
        if isinstance(top.items, list):
            path = (*top.path, len(top.items))
            self.marks[path] = _pos(ev)
            top.items.append(value)
            return True, path
        assert isinstance(top.items, dict)
        if top.key is _NO_KEY:
            return False, top.path
        key = top.key
        top.key = _NO_KEY
        path = (*top.path, str(key))
        top.items[key] = value
        return True, path

    def _key(self, ev: yaml.Event, top: _Frame, key: Any, tag: str | None) -> None:
        """A mapping key (a scalar): refuse merge keys and duplicates, else hold it."""
        if tag == _MERGE_TAG:
            self.problem(ev, top.path, "YAML merge keys ('<<') are not supported")
            top.key = _SKIP
            return
        if not isinstance(key, str | int | float | bool) and key is not None:
            self.problem(ev, top.path, "a mapping key must be a plain scalar")
            top.key = _SKIP
            return
        kpath = (*top.path, str(key))
        first = top.seen.get(key)
        if first is not None:
            self.problem(ev, kpath, f"duplicate key (first defined at line {first})")
            top.key = _SKIP
            return
        line, col = _pos(ev)
        top.seen[key] = line
        self.marks[kpath] = (line, col)
        top.key = key

    def _node(self, ev: Any, cls: type[yaml.Event]) -> None:
        stack = self._stack
        top = stack[-1] if stack else None
        if top is not None and top.key is _SKIP:
            # the value of a refused key: dropped, and nothing inside it is reported
            top.key = _NO_KEY
            if cls is yaml.MappingStartEvent or cls is yaml.SequenceStartEvent:
                stack.append(_Frame(None, (), skip=True))
            return
        as_key = top is not None and isinstance(top.items, dict) and top.key is _NO_KEY
        if cls is yaml.ScalarEvent:
            value, tag = self._scalar(ev, top.path if top is not None else ())
            if as_key:
                assert top is not None
                self._key(ev, top, value, tag)
                return
            _, path = self._place(ev, value)
            if self.scalars is not None:
                self.scalars[path] = ScalarMark(
                    ev.start_mark.line + 1, ev.start_mark.column + 1, ev.style or None,
                    ev.end_mark.line + 1)
            return
        if cls is yaml.AliasEvent:
            if as_key:
                assert top is not None
                self.problem(ev, top.path, "YAML aliases ('*name') are not supported")
                top.key = _SKIP
                return
            _, path = self._place(ev, None)
            # the first alias ends the parse: a file of aliases reports one line
            raise _BreachError(Problem(self.file, *_pos(ev), format_key(path),
                                       "YAML aliases ('*name') are not supported"))
        # a mapping or a sequence
        if as_key:
            assert top is not None
            self.problem(ev, top.path, "a mapping key must be a plain scalar")
            top.key = _SKIP
            stack.append(_Frame(None, (), skip=True))
            return
        is_map = cls is yaml.MappingStartEvent
        expected = _MAP_TAG if is_map else _SEQ_TAG
        items: dict[Any, Any] | list[Any] = {} if is_map else []
        if ev.tag is not None and ev.tag != "!" and ev.tag != expected:
            _, path = self._place(ev, None)
            self.problem(ev, path, f"unsupported YAML tag {ev.tag!r}")
            stack.append(_Frame(None, (), skip=True))
            return
        _, path = self._place(ev, items)
        if len(stack) >= self.limits.max_depth:
            raise _BreachError(Problem(
                self.file, *_pos(ev), format_key(path),
                f"nested more than {self.limits.max_depth} levels deep "
                "(the limit of an input file)"))
        stack.append(_Frame(items, path))

    def _plain(self, text: str) -> tuple[Any, bool]:
        """The value of an untagged plain scalar, and whether its resolved tag is one of
        the supported ones (a merge key's is not: the slow path reports it)."""
        if _INT.match(text):
            return int(text), True
        if _FLOAT.match(text):
            return float(text), True
        hit = self._cache.get(text)
        if hit is not None:
            return hit
        tag = self._loader.resolve(yaml.ScalarNode, text, (True, False))  # type: ignore[no-untyped-call]
        if tag == _STR_TAG:
            out: tuple[Any, bool] = (text, True)
        elif tag in _SCALAR_TAGS:
            node = yaml.ScalarNode(tag, text)
            out = (self._loader.yaml_constructors[tag](self._loader, node), True)
        else:
            out = (None, False)
        if len(self._cache) < 4096:
            self._cache[text] = out
        return out

    def _scalar(self, ev: Any, path: KeyPath) -> tuple[Any, str | None]:
        """The scalar's value and tag (None when its tag is refused: reported)."""
        tag = ev.tag
        if tag is None or tag == "!":
            if ev.style or not ev.implicit[0]:
                return ev.value, _STR_TAG  # quoted or block: a string
            tag = self._loader.resolve(  # type: ignore[no-untyped-call]
                yaml.ScalarNode, ev.value, ev.implicit)
        if tag == _STR_TAG:
            return ev.value, tag
        if tag == _MERGE_TAG:
            return ev.value, tag
        if tag not in _SCALAR_TAGS:
            line, col = _pos(ev)
            where = path
            top = self._stack[-1] if self._stack else None
            if top is not None and isinstance(top.items, dict) and top.key is not _NO_KEY \
                    and top.key is not _SKIP:
                where = (*path, str(top.key))
            self.problems.append(Problem(self.file, line, col, format_key(where),
                                         f"unsupported YAML tag {tag!r}"))
            return None, None
        node = yaml.ScalarNode(tag, ev.value, ev.start_mark, ev.end_mark, ev.style)
        return self._loader.yaml_constructors[tag](self._loader, node), tag


_SKIP: Final = object()


def load_yaml_text(text: str, file: str, *, limits: YamlLimits = DEFAULT_LIMITS,
                   scalar_marks: bool = False) -> Located:
    """Parse YAML ``text`` (named ``file`` in messages) into a :class:`Located` document.

    Parameters
    ----------
    text : str
        The document.
    file : str
        Its name in messages.
    limits : YamlLimits
        The bounds (size in UTF-8 bytes, nodes, depth).
    scalar_marks : bool
        Also record every scalar value's :class:`ScalarMark` in ``Located.scalars`` (the
        rule loader points into expressions with them).

    Raises
    ------
    InputError
        On a syntax error (tabs used for indentation, unbalanced brackets...), an empty
        document, several documents in one file, a duplicate key, a merge key, an alias,
        an unsupported tag, or a breach of ``limits``.
    """
    if len(text) > limits.max_bytes or len(text.encode("utf-8")) > limits.max_bytes:
        raise InputError.single(file, 1, 1, "(file)", _too_big(len(text.encode()), limits))
    builder = _Builder(file, limits, scalar_marks)
    try:
        builder.feed(yaml.parse(text, Loader=_Loader))
    except _BreachError as exc:
        raise InputError([exc.problem]) from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line, col = (mark.line + 1, mark.column + 1) if mark is not None else (0, 0)
        what = str(exc.problem or exc.context or "invalid YAML")
        lines = text.splitlines()
        if mark is not None and mark.line < len(lines) and "\t" in lines[mark.line]:
            what += " (a tab: YAML is indented with spaces only)"
        if "another document" in what:
            what = "a file holds one YAML document, found a second one ('---')"
        msg = f"YAML syntax error: {what}"
        raise InputError.single(file, line, col, "(document)", msg) from None
    except yaml.YAMLError as exc:
        raise InputError.single(file, 0, 0, "(document)", f"YAML error: {exc}") from None
    if not builder.has_root:
        raise InputError.single(file, 1, 1, "(document)", "the file is empty")
    if builder.problems:
        raise InputError(builder.problems)
    return Located(file, builder.root, builder.marks, builder.scalars or {})


def _too_big(size: int, limits: YamlLimits) -> str:
    return (f"the file is {size / 1e6:.1f} MB, more than the {limits.max_bytes / 1e6:.1f} MB "
            "limit of a YAML input file")


def load_yaml(path: str | Path, *, limits: YamlLimits = DEFAULT_LIMITS,
              scalar_marks: bool = False) -> Located:
    """Read and parse a YAML file; see :func:`load_yaml_text`.

    Raises
    ------
    InputError
        When the file is missing or unreadable, not UTF-8, larger than
        ``limits.max_bytes``, or not valid YAML.
    """
    return load_yaml_text(read_text(path, limits.max_bytes), str(path), limits=limits,
                          scalar_marks=scalar_marks)


def read_text(path: str | Path, max_bytes: int | None = None) -> str:
    """The UTF-8 text of an input file, of at most ``max_bytes`` bytes (default: the YAML
    limit, :attr:`YamlLimits.max_bytes`); only that much is ever read, whatever the file
    (``/dev/zero`` included).

    Raises
    ------
    InputError
        ``file:0:0: (file): ...`` when the file is missing, a directory, not UTF-8, or
        unreadable; ``file:1:1: (file): ...`` when it is larger than ``max_bytes``.
    """
    limit = DEFAULT_LIMITS.max_bytes if max_bytes is None else max_bytes
    with reading(str(path)):
        with open(path, "rb") as f:
            data = f.read(limit + 1)
            if len(data) > limit:
                f.seek(0, 2)
                size = max(f.tell(), len(data))
                raise InputError.single(str(path), 1, 1, "(file)",
                                        _too_big(size, YamlLimits(max_bytes=limit)))
        return data.decode("utf-8")


def _message(err: ErrorDetails) -> str:
    kind = err.get("type", "")
    if kind == "extra_forbidden":
        return "unknown key"
    if kind == "missing":
        return "missing key"
    msg = str(err.get("msg", "invalid value"))
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, "):]
    if kind in {"literal_error", "enum"}:
        return f"{msg}, got {err.get('input')!r}"
    return msg


def validate(doc: Located, model: type[M]) -> M:
    """Validate ``doc.data`` with the pydantic ``model``, reporting errors at their keys.

    Every error pydantic finds is reported, in document order. A missing key is reported
    at its parent mapping, an unknown key at the key itself.

    Raises
    ------
    InputError
        With one :class:`~fusion.errors.Problem` per validation error.
    """
    try:
        return model.model_validate(doc.data, context={"located": doc})
    except ValidationError as exc:
        problems = []
        for err in exc.errors():
            path, known = _document_path(doc.data, err["loc"])
            line, col = doc.where(known)
            problems.append(Problem(doc.file, line, col, format_key(path), _message(err)))
        problems.sort(key=lambda p: (p.line, p.col))
        raise InputError(problems) from None


def _document_path(data: Any, loc: Sequence[Any]) -> tuple[KeyPath, KeyPath]:
    """Map a pydantic error location to a key path of the document.

    Parts that do not index the document (the tags pydantic adds for unions) are left
    out, except the last one, which names a missing or unknown key. Returns the path to
    show and its deepest prefix that exists in the document (where to point).
    """
    cur = data
    path: list[str | int] = []
    known: KeyPath = ()
    parts = [p for p in loc if isinstance(p, str | int)]
    for i, part in enumerate(parts):
        in_dict = isinstance(cur, dict) and part in cur
        in_list = isinstance(cur, list) and isinstance(part, int) and 0 <= part < len(cur)
        if in_dict or in_list:
            cur = cur[part]
            path.append(part)
            known = tuple(path)
        elif i == len(parts) - 1:
            path.append(part)
    return tuple(path), known
