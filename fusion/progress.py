"""Progress bars that tick once per control cycle (``fusion run``, ``fusion compare``).

A bar is drawn on stderr only when stderr is a terminal and the command is not
``--quiet``; otherwise nothing is printed and the log is not scanned for its total.
"""

from __future__ import annotations

import gzip
import re
import sys
from pathlib import Path
from typing import Any, TextIO

__all__ = ["count_cycles", "cycle_bar", "wants_bar"]

_ODOMETRY = re.compile(rb'"type"\s*:\s*"odometry"')
_BLOCK = 1 << 22
"""Bytes read at a time when counting."""


def count_cycles(log: str | Path) -> int | None:
    """How many cycles ``log`` holds, near enough for a progress bar's total: its
    ``odometry`` records, found by a byte scan (no JSON parsing; a malformed line may
    count). None for standard input (``-``) or an unreadable file."""
    if str(log) == "-":
        return None
    try:
        opener = gzip.open if str(log).endswith(".gz") else open
        n = 0
        rest = b""
        with opener(log, "rb") as f:
            for block in iter(lambda: f.read(_BLOCK), b""):
                # whole lines only, so that no record is split between two blocks
                buf = rest + block
                cut = buf.rfind(b"\n") + 1
                n += len(_ODOMETRY.findall(buf, 0, cut))
                rest = buf[cut:]
        return n + len(_ODOMETRY.findall(rest))
    except (OSError, EOFError):
        return None


def wants_bar(quiet: bool, stream: TextIO | None = None) -> bool:
    """True when a bar should be drawn: not quiet, and the stream (stderr) is a
    terminal."""
    s = sys.stderr if stream is None else stream
    return not quiet and bool(getattr(s, "isatty", lambda: False)())


def cycle_bar(total: int | None, desc: str, enabled: bool) -> Any:
    """A tqdm bar in cycles on stderr, or a disabled one (same methods, no output)."""
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="cycle", disable=not enabled, leave=False,
                mininterval=0.2, file=sys.stderr, dynamic_ncols=True)
