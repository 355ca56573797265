"""Simulation: a scenario in, a log (records in the contract's format) out.

>>> from fusion.sim.simulate import simulate_to_file
>>> summary = simulate_to_file("configs/scenarios/robocup-nominal.yaml", "out/nominal.jsonl")

:func:`simulate` yields the records one cycle after another (a generator: a long
scenario is never held in memory); :func:`simulate_to_file` writes them through
:class:`fusion.logio.LogWriter` and returns a :class:`SimSummary`. Given a ``policy``,
:func:`simulate_to_file` runs **closed loop** (:mod:`fusion.sim.closedloop`): the policy
estimates every cycle inside the simulation, the robot looks around when the engine asks
for it, and the estimates can be written too.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fusion.errors import InputError
from fusion.logio import EstimatesWriter, LogWriter
from fusion.maps import load_map
from fusion.policies import policy_files
from fusion.provenance import provenance
from fusion.sim.behaviour import DEFAULT_TURN_RATE_DPS
from fusion.sim.events import SimEvent
from fusion.sim.scenario import LoadedScenario, Scenario, load_scenario, resolve_map_path
from fusion.sim.world import World
from fusion.types import FieldMap, RangePointsRecord, Record

if TYPE_CHECKING:  # the engine is imported only for a closed-loop run (it takes a second)
    from fusion.replay import Policy
    from fusion.robot import RobotConfig
    from fusion.sim.closedloop import ClosedLoop

__all__ = ["ClosedLoopSummary", "SimSummary", "load_world", "simulate", "simulate_to_file"]


@dataclass
class ClosedLoopSummary:
    """What the policy did in a closed-loop run.

    Attributes
    ----------
    policy : str
        The policy's name.
    turn_rate_dps : float
        The look-around turn rate, degrees per second.
    look_around_cycles : int
        Cycles the robot spent looking around (turning on the engine's request).
    episodes : list of (float, float)
        Each look-around: the time of the first estimate that asked for it and of the
        first that no longer did (the scenario's end when it never stopped), seconds.
    estimates : str
        The estimates file written ("" when none).
    """

    policy: str
    turn_rate_dps: float
    look_around_cycles: int = 0
    episodes: list[tuple[float, float]] = field(default_factory=list)
    estimates: str = ""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {
            "policy": self.policy,
            "turn_rate_dps": self.turn_rate_dps,
            "look_around_cycles": self.look_around_cycles,
            "episodes": [list(e) for e in self.episodes],
            "estimates": self.estimates,
        }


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
    closed_loop : ClosedLoopSummary or None
        What the policy did, for a closed-loop run (None: open loop).
    map : str
        The map file the scenario names, resolved ("" when a map was given in code), so
        that the summary written with ``--summary LOG.meta.json`` is the sidecar
        ``fusion compare`` reads.
    """

    scenario: str
    seed: int
    cycles: int = 0
    duration_s: float = 0.0
    records: dict[str, int] = field(default_factory=dict)
    range_points: int = 0
    events: list[SimEvent] = field(default_factory=list)
    out: str = ""
    closed_loop: ClosedLoopSummary | None = None
    map: str = ""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (poses as ``[x, y, theta]``, field frame); a ``closed_loop``
        key only for a closed-loop run."""
        d = {
            "scenario": self.scenario,
            "map": self.map,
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
        if self.closed_loop is not None:
            d["closed_loop"] = self.closed_loop.to_dict()
        return d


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
    scenario_path: str | Path | Scenario | LoadedScenario, out_path: str | Path,
    seed: int | None = None, summary_path: str | Path | None = None,
    field_map: FieldMap | None = None, *, policy: str | Policy | None = None,
    robot: str | Path | RobotConfig | None = None, estimates_path: str | Path | None = None,
    turn_rate_dps: float = DEFAULT_TURN_RATE_DPS,
) -> SimSummary:
    """Simulate a scenario and write the log, open loop or closed loop.

    Parameters
    ----------
    scenario_path : str, Path, Scenario or LoadedScenario
        The scenario YAML file (or a scenario already loaded).
    out_path : str or Path
        The JSON Lines log to write (its folder is created).
    seed : int or None
        Overrides the scenario's ``seed``.
    summary_path : str, Path or None
        Also write the summary (with the events' true poses) there as JSON.
    field_map : FieldMap or None
        The map to use instead of the one the scenario names (the world's and the
        policy's).
    policy : str, Policy or None
        None: open loop (the robot follows its behaviour). Otherwise closed loop with this
        policy: a name or rule file for :func:`fusion.policies.make_policy` (``odometry``,
        ``hough``, ``ekf``, or a rule file path), built for the scenario's map, or a
        :class:`~fusion.replay.Policy` object (reset before the first cycle).
    robot : str, Path, RobotConfig or None
        The robot configuration a named policy is built with (default the shipped robot);
        only with a named ``policy``.
    estimates_path : str, Path or None
        Closed loop only: also write the policy's estimates there (the format of
        ``fusion run``; folder created).
    turn_rate_dps : float
        Closed loop: the look-around turn rate, degrees per second.

    Returns
    -------
    SimSummary
        With ``closed_loop`` set for a closed-loop run.

    Raises
    ------
    InputError
        For a bad scenario, map, robot or rule file.
    UsageError
        For an unknown policy name.
    ValueError
        For ``estimates_path`` or ``robot`` without a ``policy``, ``robot`` with a policy
        object, or a zero or non-finite turn rate.
    """
    if policy is None and (estimates_path is not None or robot is not None):
        raise ValueError("estimates and a robot configuration need a policy (closed loop)")
    if robot is not None and not isinstance(policy, str):
        raise ValueError("a robot configuration goes with a policy name, not a policy object")
    loaded = (load_scenario(scenario_path) if isinstance(scenario_path, str | Path)
              else scenario_path)
    world = load_world(loaded, seed, field_map)
    loop: ClosedLoop | None = None
    if policy is not None:
        from fusion.policies import make_policy
        from fusion.robot import load_robot
        from fusion.sim.closedloop import ClosedLoop

        if isinstance(policy, str):
            config = load_robot(robot) if isinstance(robot, str | Path) else robot
            policy = make_policy(policy, world.map, config)
        loop = ClosedLoop(world, policy, turn_rate_dps)
    map_path = loaded.map_path if isinstance(loaded, LoadedScenario) else None
    map_file = str(map_path) if field_map is None and map_path is not None else ""
    summary = SimSummary(world.scenario.name, world.seed, out=str(out_path), map=map_file)
    counts: Counter[str] = Counter()
    Path(out_path).parent.mkdir(parents=True, exist_ok=True)
    with LogWriter(out_path) as writer:
        if loop is None:
            while not world.done:
                for rec in world.step():
                    writer.write(rec)
                    counts[rec.type] += 1
                    if isinstance(rec, RangePointsRecord):
                        summary.range_points += len(rec.points)
        else:
            summary.closed_loop = _run_loop(loop, writer, counts, summary, estimates_path,
                                            turn_rate_dps)
    summary.cycles = counts["odometry"]
    summary.duration_s = world.t
    summary.records = dict(counts)
    summary.events = list(world.events)
    if summary_path is not None:
        doc = summary.to_dict()
        doc["provenance"] = _provenance(scenario_path, summary, policy, robot)
        Path(summary_path).parent.mkdir(parents=True, exist_ok=True)
        Path(summary_path).write_text(json.dumps(doc, indent=2) + "\n")
    return summary


def _provenance(scenario: object, summary: SimSummary, policy: object,
                robot: object) -> dict[str, object]:
    """The summary's provenance: the version, the scenario, map, rule and robot files
    with their sha256 (those given by path), the seed."""
    rules_file = robot_file = None
    if isinstance(policy, str):
        rules_file, robot_file = policy_files(policy, robot if isinstance(robot, str | Path)
                                              else None)
    prov = provenance(map_path=summary.map or None, rules=rules_file, robot=robot_file,
                      scenario=scenario if isinstance(scenario, str | Path) else None,
                      policy=policy if isinstance(policy, str) else None,
                      seeds={"simulator": summary.seed})
    return prov.to_dict()


def _run_loop(
    loop: ClosedLoop, writer: LogWriter, counts: Counter[str], summary: SimSummary,
    estimates_path: str | Path | None, turn_rate_dps: float,
) -> ClosedLoopSummary:
    """Run ``loop`` to the end, writing the log (and the estimates)."""
    result = ClosedLoopSummary(loop.policy.name, turn_rate_dps,
                               estimates="" if estimates_path is None else str(estimates_path))
    est_writer: EstimatesWriter | None = None
    if estimates_path is not None:
        Path(estimates_path).parent.mkdir(parents=True, exist_ok=True)
        est_writer = EstimatesWriter(estimates_path)
    started: float | None = None
    try:
        for step in loop:
            for rec in step.records:
                writer.write(rec)
                counts[rec.type] += 1
                if isinstance(rec, RangePointsRecord):
                    summary.range_points += len(rec.points)
            if est_writer is not None:
                est_writer.write(step.estimate)
            if step.command.kind == "turn":
                result.look_around_cycles += 1
            if step.looking_around and started is None:
                started = step.estimate.t
            elif not step.looking_around and started is not None:
                result.episodes.append((started, step.estimate.t))
                started = None
        if started is not None:
            result.episodes.append((started, loop.world.t))
    finally:
        if est_writer is not None:
            est_writer.close()
    return result
