"""The sidecar file of a log, ``LOG.meta.json``: which map it needs and what happened.

A log does not name its map, and the log reader may not know ``event`` records, so the
comparison reads, beside ``run.jsonl`` (or ``run.jsonl.gz``), an optional ``run.meta.json``::

    {"map": "../configs/maps/robocup-f2000-1999.yaml",
     "events": [{"t": 10.0, "kind": "crash", "flagged": true}]}

- ``map``: the map file, relative to the sidecar's folder (or absolute).
- ``events``: the log's events, for recovery times and the wrong-fix guard; used only
  when the log itself holds no ``event`` records.

The summary that ``fusion simulate --summary`` writes is a valid sidecar (its other keys
are accepted), so ``fusion simulate S.yaml --out run.jsonl --summary run.meta.json`` gives
the events; add ``map`` (or pass ``--map``) for the map.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict

from fusion.errors import InputError
from fusion.types import ContextValue, EventRecord
from fusion.yamlio import load_yaml, validate

__all__ = ["LogMeta", "SidecarEvent", "SidecarModel", "read_sidecar", "sidecar_path",
           "write_sidecar"]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class SidecarEvent(_Model):
    """One event: ``t`` (s), ``kind``; the simulator's extra keys are accepted."""

    t: float
    kind: str
    flagged: bool = False
    pose_before: list[float] | None = None
    pose_after: list[float] | None = None
    values: dict[str, ContextValue] | None = None


class SidecarModel(_Model):
    """The sidecar file (keys of ``fusion simulate --summary`` allowed too)."""

    map: str | None = None
    events: list[SidecarEvent] | None = None
    scenario: str | None = None
    seed: int | None = None
    cycles: int | None = None
    duration_s: float | None = None
    records: dict[str, int] | None = None
    range_points: int | None = None
    out: str | None = None
    provenance: dict[str, Any] | None = None


@dataclass(frozen=True, slots=True)
class LogMeta:
    """What the comparison knows about one log besides its records.

    Attributes
    ----------
    map : Path or None
        The map file, or None when the sidecar names none.
    events : tuple of EventRecord or None
        The sidecar's events, or None when it lists none.
    seed : int or None
        The simulator's seed, when the sidecar records it.
    """

    map: Path | None = None
    events: tuple[EventRecord, ...] | None = None
    seed: int | None = None


def sidecar_path(log: str | Path) -> Path:
    """``run.jsonl`` / ``run.jsonl.gz`` / ``run.log`` -> ``run.meta.json`` beside it."""
    p = Path(log)
    name = p.name
    if name.endswith(".gz"):
        name = name[:-3]
    stem = name.rsplit(".", 1)[0] if "." in name else name
    return p.with_name(stem + ".meta.json")


def read_sidecar(log: str | Path) -> LogMeta:
    """Read the sidecar of ``log`` (an empty :class:`LogMeta` when there is none).

    Raises
    ------
    InputError
        For an invalid sidecar, or a ``map`` that does not exist
        (``file:line:col: key: message``).
    """
    path = sidecar_path(log)
    if not path.exists():
        return LogMeta()
    doc = load_yaml(path)  # JSON is YAML: keeps every key's line
    model = validate(doc, SidecarModel)
    map_path: Path | None = None
    if model.map is not None:
        map_path = Path(model.map)
        if not map_path.is_absolute():
            map_path = path.parent / map_path
        if not map_path.exists():
            line, col = doc.where(("map",))
            raise InputError.single(str(path), line, col, "map",
                                    f"no such map file: {model.map}")
    events = None
    if model.events is not None:
        events = tuple(
            EventRecord(e.t, e.kind, dict(e.values or {}) | {"flagged": e.flagged})
            for e in model.events
        )
    return LogMeta(map=map_path, events=events, seed=model.seed)


def write_sidecar(
    log: str | Path, map_path: str | Path | None = None, events: list[dict[str, Any]] | None = None
) -> Path:
    """Write ``LOG.meta.json`` with the map (made relative to the sidecar's folder) and the
    events (``{"t", "kind", ...}`` objects, as in the simulator's summary). Returns its path."""
    import json
    import os

    path = sidecar_path(log)
    d: dict[str, Any] = {}
    if map_path is not None:
        d["map"] = os.path.relpath(Path(map_path).resolve(), path.parent.resolve())
    if events is not None:
        d["events"] = events
    path.write_text(json.dumps(d, indent=2) + "\n")
    return path
