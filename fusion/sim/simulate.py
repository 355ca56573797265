"""Open-loop simulation: a scenario in, a log (records in the contract's format) out.

>>> from fusion.sim.simulate import simulate_to_file
>>> summary = simulate_to_file("configs/scenarios/robocup-nominal.yaml", "out/nominal.jsonl")

:func:`simulate` yields the records one cycle after another (a generator: a long
scenario is never held in memory); :func:`simulate_to_file` writes them through
:class:`fusion.logio.LogWriter` and returns a :class:`SimSummary`.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fusion.errors import InputError
from fusion.logio import LogWriter
from fusion.maps import load_map
from fusion.sim.events import SimEvent
from fusion.sim.scenario import LoadedScenario, Scenario, load_scenario, resolve_map_path
from fusion.sim.world import World
from fusion.types import FieldMap, RangePointsRecord, Record

__all__ = ["SimSummary", "load_world", "simulate", "simulate_to_file"]


@dataclass
class SimSummary:
    """What a simulation produced.

    Attributes
    ----------
    scenario : str
        The scenario's ``name``.
    seed : int
        The seed used.
    cycles : int
        Control cycles (odometry records) written.
    duration_s : float
        Time of the last cycle, seconds.
    records : dict
        Number of records of each ``type``.
    range_points : int
        Points in all ``range_points`` records.
    events : list of SimEvent
        The events as they happened (true poses around each displacement).
    out : str
        The log file written ("" when none).
    """

    scenario: str
    seed: int
    cycles: int = 0
    duration_s: float = 0.0
    records: dict[str, int] = field(default_factory=dict)
    range_points: int = 0
    events: list[SimEvent] = field(default_factory=list)
    out: str = ""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (poses as ``[x, y, theta]``, field frame)."""
        return {
            "scenario": self.scenario,
            "seed": self.seed,
            "cycles": self.cycles,
            "duration_s": self.duration_s,
            "records": dict(sorted(self.records.items())),
            "range_points": self.range_points,
            "events": [
                {
                    "t": e.t,
                    "kind": e.kind,
                    "flagged": e.flagged,
                    "pose_before": e.pose_before.to_list() if e.pose_before else None,
                    "pose_after": e.pose_after.to_list() if e.pose_after else None,
                }
                for e in self.events
            ],
            "out": self.out,
        }


def _map_for(scenario: Scenario | LoadedScenario) -> tuple[Scenario, FieldMap]:
    if isinstance(scenario, LoadedScenario):
        sc, path = scenario.scenario, scenario.map_path
    else:
        sc, path = scenario, resolve_map_path(scenario.map, None)
    if path is None:
        raise InputError.single(sc.map, 0, 0, "(file)", "no such map file")
    return sc, load_map(path)


def load_world(
    scenario: Scenario | LoadedScenario | str | Path, seed: int | None = None,
    field_map: FieldMap | None = None,
) -> World:
    """Build the :class:`~fusion.sim.world.World` of a scenario.

    Parameters
    ----------
    scenario : Scenario, LoadedScenario, str or Path
        A validated scenario, or the path of a scenario file.
    seed : int or None
        Overrides the scenario's ``seed``.
    field_map : FieldMap or None
        The map to use instead of the one the scenario names.

    Raises
    ------
    InputError
        For a bad scenario file or map file.
    """
    if isinstance(scenario, str | Path):
        scenario = load_scenario(scenario)
    if field_map is None:
        sc, field_map = _map_for(scenario)
    else:
        sc = scenario.scenario if isinstance(scenario, LoadedScenario) else scenario
    return World(sc, field_map, seed)


def simulate(
    scenario: Scenario | LoadedScenario | str | Path, seed: int | None = None,
    field_map: FieldMap | None = None,
) -> Iterator[Record]:
    """Run a scenario open loop, yielding its log records in time order.

    Parameters
    ----------
    scenario : Scenario, LoadedScenario, str or Path
        See :func:`load_world`.
    seed : int or None
        Overrides the scenario's ``seed``. The same seed gives the same records.
    field_map : FieldMap or None
        The map to use instead of the one the scenario names.

    Yields
    ------
    Record
        Per cycle: ``initial_pose`` (first cycle, unless the start is unknown),
        ``context``, sensor records, ``odometry`` (odom frame), ``ground_truth``
        (field frame).
    """
    world = load_world(scenario, seed, field_map)
    while not world.done:
        yield from world.step()


def simulate_to_file(
    scenario_path: str | Path, out_path: str | Path, seed: int | None = None,
    summary_path: str | Path | None = None, field_map: FieldMap | None = None,
) -> SimSummary:
    """Simulate a scenario file and write the log.

    Parameters
    ----------
    scenario_path : str or Path
        The scenario YAML file.
    out_path : str or Path
        The JSON Lines log to write (its folder is created).
    seed : int or None
        Overrides the scenario's ``seed``.
    summary_path : str, Path or None
        Also write the summary (with the events' true poses) there as JSON.
    field_map : FieldMap or None
        The map to use instead of the one the scenario names.

    Returns
    -------
    SimSummary

    Raises
    ------
    InputError
        For a bad scenario or map file.
    """
    world = load_world(scenario_path, seed, field_map)
    summary = SimSummary(world.scenario.name, world.seed, out=str(out_path))
    counts: Counter[str] = Counter()
    Path(out_path).parent.mkdir(parents=True, exist_ok=True)
    with LogWriter(out_path) as writer:
        while not world.done:
            for rec in world.step():
                writer.write(rec)
                counts[rec.type] += 1
                if isinstance(rec, RangePointsRecord):
                    summary.range_points += len(rec.points)
    summary.cycles = counts["odometry"]
    summary.duration_s = world.t
    summary.records = dict(counts)
    summary.events = list(world.events)
    if summary_path is not None:
        Path(summary_path).parent.mkdir(parents=True, exist_ok=True)
        Path(summary_path).write_text(json.dumps(summary.to_dict(), indent=2) + "\n")
    return summary
