"""How often each rule fired and how long each mode lasted, from a run's estimates.

A cycle's mode holds from its time to the next cycle's; the last cycle lasts as long as
the median interval between cycles (a log of one cycle: zero). Counts are cycles: a rule
that fired in 12 cycles counts 12.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np

from fusion.compare.metrics import Trajectory

__all__ = ["RuleStats", "pool_rule_stats", "rule_stats"]


@dataclass(frozen=True, slots=True)
class RuleStats:
    """A run's (or a pool of runs') rule and mode statistics.

    Attributes
    ----------
    cycles : int
    fired : mapping of str to int
        Cycles in which each rule fired, most frequent first (ties by name).
    mode_cycles : mapping of str to int
        Cycles in each mode.
    mode_s : mapping of str to float
        Seconds in each mode.
    """

    cycles: int = 0
    fired: Mapping[str, int] = field(default_factory=dict)
    mode_cycles: Mapping[str, int] = field(default_factory=dict)
    mode_s: Mapping[str, float] = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        """Seconds over every mode."""
        return float(sum(self.mode_s.values()))

    def to_dict(self) -> dict[str, object]:
        """JSON-ready."""
        return {"cycles": self.cycles, "fired": dict(self.fired),
                "mode_cycles": dict(self.mode_cycles), "mode_s": dict(self.mode_s)}


def _sorted(c: Mapping[str, int]) -> dict[str, int]:
    return dict(sorted(c.items(), key=lambda kv: (-kv[1], kv[0])))


def rule_stats(traj: Trajectory) -> RuleStats:
    """The statistics of one run's estimates."""
    n = len(traj)
    if n == 0:
        return RuleStats()
    dt = np.diff(traj.t)
    dt = np.clip(dt, 0.0, None)
    last = float(np.median(dt)) if len(dt) else 0.0
    held = np.append(dt, last)
    modes = np.array(traj.mode)
    mode_s: dict[str, float] = {}
    mode_cycles: dict[str, int] = {}
    for m in dict.fromkeys(traj.mode):
        sel = modes == m
        mode_s[m] = float(held[sel].sum())
        mode_cycles[m] = int(sel.sum())
    fired: Counter[str] = Counter(r for rules in traj.rules for r in set(rules))
    return RuleStats(n, _sorted(fired), mode_cycles, mode_s)


def pool_rule_stats(stats: Iterable[RuleStats]) -> RuleStats:
    """The sums over several runs."""
    cycles = 0
    fired: Counter[str] = Counter()
    mode_cycles: Counter[str] = Counter()
    mode_s: dict[str, float] = {}
    for s in stats:
        cycles += s.cycles
        fired.update(s.fired)
        mode_cycles.update(s.mode_cycles)
        for m, v in s.mode_s.items():
            mode_s[m] = mode_s.get(m, 0.0) + v
    return RuleStats(cycles, _sorted(fired), dict(mode_cycles), mode_s)
