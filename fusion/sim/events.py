"""Scripted events of a scenario, as a time-ordered queue of actions for the world.

An event of the scenario becomes one or more actions: a crash pushes the robot (over one
or more cycles) and, when flagged, sets ``crash: true`` in the context and back to
``false`` ``flag_duration_s`` later; a kidnap teleports the robot silently; a kick
restart places the robot (optionally), holds it still for ``wait_s`` and sets
``kick_restart`` true then false; a task change sets ``task``; a context event sets its
values. Actions fire at the first control cycle at or after their time.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass, field

from fusion.sim.scenario import ContextScalar, Event
from fusion.types import Pose

__all__ = ["Action", "EventQueue", "SimEvent"]


@dataclass(frozen=True, slots=True)
class Action:
    """One thing to do at time ``t``.

    Attributes
    ----------
    t : float
        Seconds.
    kind : {"event", "context", "release"}
        ``event``: apply the scenario event ``event``; ``context``: write ``values``;
        ``release``: end a kick restart's wait.
    event : Event or None
    values : dict
        Context values.
    """

    t: float
    kind: str
    event: Event | None = None
    values: dict[str, ContextScalar] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class SimEvent:
    """An event as it happened, for the summary (and later the comparison's recovery times).

    Attributes
    ----------
    t : float
        Time of the cycle it took effect at, seconds.
    kind : str
        ``crash``, ``kidnap``, ``kick_restart``, ``task`` or ``context``.
    pose_before, pose_after : Pose or None
        True poses (field frame) around a displacement; None for context-only events.
    flagged : bool
        Whether the context announced it (``crash: true``, ``kick_restart: true``).
    """

    t: float
    kind: str
    pose_before: Pose | None = None
    pose_after: Pose | None = None
    flagged: bool = False


class EventQueue:
    """Actions in time order (ties in scenario order).

    Parameters
    ----------
    events : list of Event
        The scenario's events.
    """

    def __init__(self, events: list[Event]) -> None:
        self._heap: list[tuple[float, int, Action]] = []
        self._seq = 0
        for ev in events:
            self.push(Action(ev.t, "event", event=ev))

    def push(self, action: Action) -> None:
        """Add an action."""
        heapq.heappush(self._heap, (action.t, self._seq, action))
        self._seq += 1

    def due(self, t: float) -> list[Action]:
        """Pop every action due at or before ``t`` (seconds), in order."""
        out = []
        while self._heap and self._heap[0][0] <= t + 1e-9:
            out.append(heapq.heappop(self._heap)[2])
        return out
