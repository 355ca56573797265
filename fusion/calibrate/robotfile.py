"""Write a robot file: the base file's structure with the calibrated figures in place.

The output keeps the base file's leading comment block and its keys in their order, sets
each calibrated key (adding it where the base leaves it to its default), and writes beside
it a comment with its uncertainty, the method and the log it came from; a figure the log
does not identify keeps the base's value, and its comment says why. Figures without a
robot-file key (the systematic odometry error, the simulator-style noise figures...) go
into comment lines under their section. Comments are written here, not by a YAML library
(the project has none that round-trips comments): the data is emitted in block style with
scalars quoted so that PyYAML reads them back as the same types.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from fusion.calibrate.figures import Figure

__all__ = ["format_scalar", "render_robot", "write_robot"]

Notes = Mapping[tuple[str, ...], Sequence[str]]


def format_scalar(v: Any) -> str:
    """A YAML scalar PyYAML reads back as the same value (floats always with a dot in
    the mantissa: PyYAML reads ``1e-05`` as a string)."""
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"not a finite number: {v}")
        s = f"{v:.6g}"
        mant, _, exp = s.partition("e")
        if "." not in mant:
            mant += ".0"
        return f"{mant}e{exp}" if exp else mant
    if isinstance(v, str):
        return json.dumps(v)
    raise TypeError(f"not a scalar: {type(v).__name__}")


def _flow(v: Any) -> str:
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_flow(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k}: {_flow(x)}" for k, x in v.items()) + "}"
    return format_scalar(v)


def _emit(data: Mapping[str, Any], path: tuple[str, ...], comments: Mapping[tuple[str, ...], str],
          notes: Notes, indent: int, out: list[str]) -> None:
    pad = "  " * indent
    for key, value in data.items():
        here = (*path, str(key))
        if isinstance(value, dict) and value:
            out.append(f"{pad}{key}:")
            _emit(value, here, comments, notes, indent + 1, out)
        else:
            line = f"{pad}{key}: {_flow(value) if not isinstance(value, dict) else '{}'}"
            if here in comments:
                line = f"{line:<40} # {comments[here]}"
            out.append(line)
    for note in notes.get(path, ()):
        out.append(f"{pad}# {note}")


def render_robot(base_text: str, figures: Sequence[Figure], source: str,
                 notes: Notes | None = None, header: Sequence[str] = ()) -> str:
    """The text of the calibrated robot file.

    Parameters
    ----------
    base_text : str
        The base robot file.
    figures : sequence of Figure
        Those with a ``key`` are set there (the key's parents must exist in the base) to
        their ``written`` value: the estimate, or the base's value for a figure the log does
        not identify (its comment then says why).
    source : str
        The log, named in each comment.
    notes : mapping, optional
        ``key path -> comment lines`` written at the end of that mapping.
    header : sequence of str
        Comment lines after the base's leading comments.
    """
    lead: list[str] = []
    for line in base_text.splitlines():
        if line.startswith("#") or not line.strip():
            lead.append(line.rstrip())
        else:
            break
    while lead and not lead[-1]:
        lead.pop()
    data = yaml.safe_load(base_text)
    comments: dict[tuple[str, ...], str] = {}
    for f in figures:
        if not f.key:
            continue
        node = data
        for part in f.key[:-1]:
            if not isinstance(node.get(part), dict):
                node[part] = {}
            node = node[part]
        node[f.key[-1]] = float(f.written)
        if f.not_identifiable is not None:
            kept = "base value kept" if f.base is not None else "estimate written (no base)"
            comments[f.key] = f"{kept}, not identifiable from {source}: {f.not_identifiable}"
        else:
            comments[f.key] = (f"+- {f.sigma:.2g} (1 sigma; {f.method}; {f.samples} readings)"
                               f" from {source}")
    out = list(lead)
    if out:
        out.append("#")
    out += [f"# {h}" if h else "#" for h in header]
    _emit(data, (), comments, notes or {}, 0, out)
    return "\n".join(out) + "\n"


def write_robot(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder (a failed
    write leaves no half file)."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".calibrate-", suffix=".yaml", dir=target.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
