"""Closed-loop simulation: a fusion policy runs inside the simulated world.

Each control cycle the world makes its records (:meth:`~fusion.sim.world.World.step`),
they are grouped into a :class:`~fusion.types.Cycle` by the cycle builder that
:func:`fusion.logio.read_cycles` uses on the same records read back from the log
(:func:`cycle_of`), the policy steps on
that cycle, and its estimate decides what the robot does on the **next** cycle: while the
estimate carries ``extra["request"] == "look_around"`` (the engine localizes actively),
the robot stops and turns in place at a fixed turn rate instead of following its
scenario behaviour; when the request stops, the behaviour resumes where it was.

>>> from fusion.policies import make_policy
>>> from fusion.sim.closedloop import ClosedLoop
>>> from fusion.sim.simulate import load_world
>>> world = load_world("configs/scenarios/robocup-unknown-start.yaml")
>>> loop = ClosedLoop(world, make_policy(None, world.map))  # doctest: +SKIP
>>> while not loop.done:                                    # doctest: +SKIP
...     step = loop.step()  # step.records, step.cycle, step.estimate, step.command

The policy never sees ``ground_truth`` or ``event`` records' meaning (the engine skips
them, as it does in a replay), so a closed-loop log replayed offline through the same
policy gives the same estimates, bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, replace

from fusion.cycles import CycleBuilder
from fusion.engine import LOOK_AROUND
from fusion.replay import Policy
from fusion.sim.behaviour import DEFAULT_TURN_RATE_DPS, Command
from fusion.sim.world import World
from fusion.types import Cycle, Estimate, OdometryRecord, Record

__all__ = [
    "DEFAULT_TURN_RATE_DPS",
    "LOOK_AROUND",
    "ClosedLoop",
    "LoopStep",
    "cycle_of",
    "next_command",
]

@dataclass(frozen=True, slots=True)
class LoopStep:
    """One cycle of a closed-loop run.

    Attributes
    ----------
    records : tuple of Record
        The world's records of the cycle, in log order (what the log holds).
    cycle : Cycle
        The same records as the policy saw them (:func:`cycle_of`).
    estimate : Estimate
        The policy's estimate of the cycle (``field`` frame).
    command : Command
        What the robot did during this cycle (decided by the previous estimate):
        ``Command("behaviour")`` or ``Command("turn", ...)``.
    """

    records: tuple[Record, ...]
    cycle: Cycle
    estimate: Estimate
    command: Command

    @property
    def looking_around(self) -> bool:
        """Whether the estimate asks the robot to look around on the next cycle."""
        return self.estimate.extra.get("request") == LOOK_AROUND


def cycle_of(records: Sequence[Record], index: int) -> Cycle:
    """The :class:`~fusion.types.Cycle` of one world cycle's records.

    The records go through a :class:`~fusion.cycles.CycleBuilder`, the grouping of
    :func:`fusion.logio.read_cycles`: every record of a world cycle carries the cycle's
    time, so the cycle gets its one ``odometry`` record and, in log order, every other
    record of that time (``ground_truth`` and ``event`` records included, which the engine
    never reads), and nothing is late.

    Parameters
    ----------
    records : sequence of Record
        One :meth:`World.step <fusion.sim.world.World.step>` result, in log order.
    index : int
        The cycle's 0-based number in the run.

    Returns
    -------
    Cycle

    Raises
    ------
    ValueError
        When the records do not hold exactly one odometry record or do not all share its
        time (not one world cycle).
    """
    odometry = [r for r in records if type(r) is OdometryRecord]
    if len(odometry) != 1:
        raise ValueError(f"a cycle needs exactly one odometry record, got {len(odometry)}")
    odo = odometry[0]
    for r in records:
        if r.t != odo.t:
            raise ValueError(
                f"a {r.type} record at t={r.t!r} in the cycle at t={odo.t!r}: the records "
                "of one world cycle share its time"
            )
    builder = CycleBuilder()
    for r in records:
        builder.add(r)
    (cycle,) = builder.finish()
    return replace(cycle, index=index)


def next_command(estimate: Estimate | None, turn_rate_rps: float) -> Command:
    """What the robot does on the cycle after ``estimate``.

    Parameters
    ----------
    estimate : Estimate or None
        The last estimate (None before the first cycle).
    turn_rate_rps : float
        The look-around turn rate, rad/s, counter-clockwise positive.

    Returns
    -------
    Command
        ``Command("turn", turn_rate_rps)`` while the estimate requests ``look_around``,
        else ``Command("behaviour")``.
    """
    if estimate is not None and estimate.extra.get("request") == LOOK_AROUND:
        return Command("turn", turn_rate_rps)
    return Command("behaviour")


class ClosedLoop:
    """A world and a policy stepping together, one control cycle at a time.

    Parameters
    ----------
    world : World
        A fresh world (no cycle made yet).
    policy : Policy
        Reset here, before the first cycle.
    turn_rate_dps : float
        The look-around turn rate, degrees per second (counter-clockwise when positive;
        the robot's ``max_turn_dps`` and ``max_turn_accel_dps2`` still limit it).

    Raises
    ------
    ValueError
        When the world has already made cycles, or the turn rate is zero or not finite.
    """

    def __init__(
        self, world: World, policy: Policy, turn_rate_dps: float = DEFAULT_TURN_RATE_DPS
    ) -> None:
        if world.k != -1:
            raise ValueError("a closed loop starts with a fresh world")
        if not math.isfinite(turn_rate_dps) or turn_rate_dps == 0.0:
            raise ValueError(f"the turn rate must be finite and non-zero, got {turn_rate_dps}")
        self.world = world
        self.policy = policy
        self.turn_rate_rps = math.radians(turn_rate_dps)
        self.last: Estimate | None = None
        policy.reset()

    @property
    def done(self) -> bool:
        """True when every cycle of the scenario has been made."""
        return self.world.done

    def step(self) -> LoopStep:
        """Make one cycle: move the robot as the last estimate asks, sense, estimate.

        Returns
        -------
        LoopStep

        Raises
        ------
        RuntimeError
            When called after the last cycle (see :attr:`done`).
        """
        command = next_command(self.last, self.turn_rate_rps)
        records = tuple(self.world.step(command))
        cycle = cycle_of(records, self.world.k)
        estimate = self.policy.step(cycle)
        self.last = estimate
        return LoopStep(records, cycle, estimate, command)

    def __iter__(self) -> Iterator[LoopStep]:
        while not self.done:
            yield self.step()
