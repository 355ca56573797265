"""Reading the JSON-lines files the engine writes (traces, estimates): one object a line.

A line that is not a JSON object is an :class:`~fusion.errors.InputError` at its
``file:line``; blank lines are skipped; a missing or unreadable file is reported by
:func:`fusion.errors.reading`.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import orjson

from fusion.errors import InputError, reading

__all__ = ["json_objects"]


def json_objects(path: str | Path) -> Iterator[tuple[int, dict[str, Any]]]:
    """Each object of the JSON-lines file ``path`` with its 1-based line number.

    Raises
    ------
    InputError
        For a line that is not valid JSON or not an object, or a file that cannot be read.
    """
    with reading(str(path)), open(path, "rb") as f:
        for n, raw in enumerate(f, start=1):
            if not raw.strip():
                continue
            try:
                obj = orjson.loads(raw)
            except orjson.JSONDecodeError as exc:
                raise InputError.single(str(path), n, 0, "(line)",
                                        f"not valid JSON: {exc}") from None
            if not isinstance(obj, dict):
                raise InputError.single(str(path), n, 0, "(line)", "expected an object")
            yield n, obj
