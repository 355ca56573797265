"""YAML input that remembers where every value came from, and pydantic errors at file:line:col.

PyYAML's ordinary loaders drop the node marks and silently keep the last of two equal
keys. :func:`load_yaml` composes the node tree itself, builds plain Python values
(dicts, lists, str, int, float, bool, None), rejects duplicate keys, and returns a
:class:`Located` document whose :meth:`Located.where` answers "which line and column does
the key path ``segments[3].start`` stand at?". :func:`validate` runs a pydantic model over
the document and turns every validation error into a :class:`~fusion.errors.Problem` at
the position of the offending key.

Every file format of the project (maps, robot configurations, rule files) is read through
here, so they all report errors the same way.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ValidationError
from pydantic_core import ErrorDetails

from fusion.errors import InputError, Problem, format_key, reading

__all__ = ["Located", "load_yaml", "load_yaml_text", "read_text", "validate"]

_Loader: type[yaml.SafeLoader] = getattr(yaml, "CSafeLoader", yaml.SafeLoader)

M = TypeVar("M", bound=BaseModel)

KeyPath = tuple[str | int, ...]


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
    """

    file: str
    data: Any
    marks: dict[KeyPath, tuple[int, int]]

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


def _pos(node: yaml.Node) -> tuple[int, int]:
    return (node.start_mark.line + 1, node.start_mark.column + 1)


_COLLECTION_TAGS: dict[type[yaml.Node], str] = {
    yaml.MappingNode: "tag:yaml.org,2002:map",
    yaml.SequenceNode: "tag:yaml.org,2002:seq",
}


class _Builder:
    """Turns a composed node tree into plain values, recording marks and duplicate keys."""

    def __init__(self, file: str) -> None:
        self.file = file
        self.marks: dict[KeyPath, tuple[int, int]] = {}
        self.problems: list[Problem] = []
        self._constructor = _Loader("")

    def build(self, node: yaml.Node, path: KeyPath) -> Any:
        expected = _COLLECTION_TAGS.get(type(node))
        if expected is not None and node.tag != expected:
            self.problems.append(
                Problem(self.file, *_pos(node), format_key(path),
                        f"unsupported YAML tag {node.tag!r}")
            )
            return None
        if isinstance(node, yaml.MappingNode):
            out: dict[Any, Any] = {}
            seen: dict[Any, tuple[int, int]] = {}
            for key_node, value_node in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    self.problems.append(
                        Problem(self.file, *_pos(key_node), format_key(path),
                                "YAML merge keys ('<<') are not supported")
                    )
                    continue
                key = self.build(key_node, (*path, "?"))
                if not isinstance(key, str | int | float | bool) and key is not None:
                    self.problems.append(
                        Problem(self.file, *_pos(key_node), format_key(path),
                                "a mapping key must be a plain scalar")
                    )
                    continue
                kpath = (*path, str(key))
                if key in seen:
                    first = seen[key]
                    self.problems.append(
                        Problem(self.file, *_pos(key_node), format_key(kpath),
                                f"duplicate key (first defined at line {first[0]})")
                    )
                    continue
                seen[key] = _pos(key_node)
                self.marks[kpath] = _pos(key_node)
                out[key] = self.build(value_node, kpath)
            self.marks.pop((*path, "?"), None)
            return out
        if isinstance(node, yaml.SequenceNode):
            items = []
            for i, item in enumerate(node.value):
                ipath = (*path, i)
                self.marks[ipath] = _pos(item)
                items.append(self.build(item, ipath))
            return items
        if isinstance(node, yaml.ScalarNode):
            try:
                return self._constructor.construct_object(node, deep=True)
            except yaml.constructor.ConstructorError:
                self.problems.append(
                    Problem(self.file, *_pos(node), format_key(path),
                            f"unsupported YAML tag {node.tag!r}")
                )
                return None
        raise TypeError(f"unexpected YAML node {node!r}")  # pragma: no cover


def load_yaml_text(text: str, file: str) -> Located:
    """Parse YAML ``text`` (named ``file`` in messages) into a :class:`Located` document.

    Raises
    ------
    InputError
        On a syntax error (tabs used for indentation, unbalanced brackets...), an empty
        document, several documents in one file, a duplicate key, or a merge key.
    """
    try:
        node = yaml.compose(text, Loader=_Loader)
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
    except yaml.YAMLError as exc:  # ComposerError for multiple documents lacks marks sometimes
        raise InputError.single(file, 0, 0, "(document)", f"YAML error: {exc}") from None
    if node is None:
        raise InputError.single(file, 1, 1, "(document)", "the file is empty")
    builder = _Builder(file)
    builder.marks[()] = _pos(node)
    data = builder.build(node, ())
    if builder.problems:
        raise InputError(builder.problems)
    return Located(file, data, builder.marks)


def load_yaml(path: str | Path) -> Located:
    """Read and parse a YAML file; see :func:`load_yaml_text`.

    Raises
    ------
    InputError
        When the file is missing or unreadable, not UTF-8, or not valid YAML.
    """
    return load_yaml_text(read_text(path), str(path))


def read_text(path: str | Path) -> str:
    """The UTF-8 text of an input file.

    Raises
    ------
    InputError
        ``file:0:0: (file): ...`` when the file is missing, a directory, not UTF-8, or
        unreadable.
    """
    with reading(str(path)):
        return Path(path).read_text(encoding="utf-8")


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
