"""Errors for bad input: every problem names its file, line, column and key.

A :class:`Problem` is one thing wrong with one input file; an :class:`InputError` carries
all the problems found in a file at once, so ``fusion check`` reports them together. The
message format is fixed (tests pin it): ``file:line:col: key: message``, with lines and
columns 1-based, and ``key`` a dotted path such as ``segments[3].start``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TypeVar

__all__ = ["InputError", "Problem", "UsageError", "format_key", "problems_of", "reading"]


def format_key(path: Sequence[str | int]) -> str:
    """Render a key path ``("segments", 3, "start")`` as ``segments[3].start``.

    An empty path (the whole document) renders as ``(document)``.
    """
    out = ""
    for part in path:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out or "(document)"


@dataclass(frozen=True, slots=True)
class Problem:
    """One problem in one input file.

    Attributes
    ----------
    file : str
        The file's path as the user gave it.
    line, col : int
        1-based position; 0 when unknown (a missing file has neither).
    key : str
        Dotted key path (see :func:`format_key`), or ``(document)``, or ``(file)``.
    message : str
        What is wrong, in one line.
    """

    file: str
    line: int
    col: int
    key: str
    message: str

    def __str__(self) -> str:
        return f"{self.file}:{self.line}:{self.col}: {self.key}: {self.message}"


class InputError(Exception):
    """One or more problems in an input file (map, rule file, robot configuration, log).

    ``str(err)`` is one problem a line. The CLI turns it into exit code 2.
    """

    def __init__(self, problems: Iterable[Problem]) -> None:
        self.problems: tuple[Problem, ...] = tuple(problems)
        if not self.problems:
            raise ValueError("InputError needs at least one problem")
        super().__init__("\n".join(str(p) for p in self.problems))

    @classmethod
    def single(cls, file: str, line: int, col: int, key: str, message: str) -> InputError:
        """An error with one problem."""
        return cls([Problem(file, line, col, key, message)])


class UsageError(Exception):
    """A bad command-line value that is not a file (an unknown policy name, a malformed
    ``--guess``). The CLI prints ``fusion COMMAND: error: MESSAGE`` and exits with 2."""


P = TypeVar("P")


def problems_of(load: Callable[[P], object], path: P) -> list[Problem]:
    """Every problem ``load(path)`` finds (the :class:`InputError` it raises), in its
    order; empty when the file loads: a loader as a checker (``fusion check``)."""
    try:
        load(path)
    except InputError as exc:
        return list(exc.problems)
    return []


@contextmanager
def reading(name: str) -> Iterator[None]:
    """Turn the errors of opening or reading the file ``name`` into an :class:`InputError`
    ``name:0:0: (file): ...``: no such file, a directory, not UTF-8 text, or any other
    OS error (its ``strerror``). The one place these messages are written."""
    try:
        yield
    except FileNotFoundError:
        raise InputError.single(name, 0, 0, "(file)", "no such file") from None
    except IsADirectoryError:
        raise InputError.single(name, 0, 0, "(file)", "is a directory, not a file") from None
    except UnicodeDecodeError as exc:
        raise InputError.single(name, 0, 0, "(file)", f"not UTF-8 text ({exc.reason})") from None
    except OSError as exc:
        raise InputError.single(name, 0, 0, "(file)", f"cannot read: {exc.strerror}") from None
