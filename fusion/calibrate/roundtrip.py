"""The calibration round trip's verdict: each estimate against the figure that made the log.

A figure passes in one of two ways, counted apart:

- **recovered**: the log identifies it and the estimate is within ``rel`` (20 %) of the
  truth or within its stated uncertainty (1 sigma), whichever is larger;
- **flagged**: the log does not identify it (:mod:`fusion.calibrate.identify`; the robot
  file keeps the base's value) and the truth lies in the estimate's 95 % interval
  (``value +- Z sigma``, cut at the figure's bound): the flag is honest, the data do not
  exclude the truth. A flagged figure is not recovered.

Anything else is **missed**: an identified estimate off the truth, or a flag on an
interval that excludes it (a wrong estimate hidden behind the flag).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

from fusion.calibrate.figures import Figure
from fusion.calibrate.identify import Z

__all__ = ["Outcome", "RoundTripCheck", "round_trip"]

Outcome = Literal["recovered", "flagged", "missed"]


@dataclass(frozen=True, slots=True)
class RoundTripCheck:
    """One figure's verdict; ``figure`` is None when the calibration gave no such figure
    (then ``outcome`` is "missed")."""

    name: str
    truth: float
    figure: Figure | None
    outcome: Outcome


def _verdict(f: Figure, truth: float, rel: float) -> Outcome:
    if f.identified:
        return "recovered" if abs(f.value - truth) <= max(rel * abs(truth), f.sigma) else "missed"
    lo = f.value - Z * f.sigma
    if f.bound is not None:
        lo = max(lo, f.bound)
    return "flagged" if lo <= truth <= f.value + Z * f.sigma else "missed"


def round_trip(figures: Sequence[Figure], truth: Mapping[str, float], rel: float = 0.2
               ) -> tuple[RoundTripCheck, ...]:
    """The verdict on every figure of ``truth`` (``name -> value``), in its order."""
    got = {f.name: f for f in figures}
    out = []
    for name, value in truth.items():
        f = got.get(name)
        out.append(RoundTripCheck(name, value, f,
                                  "missed" if f is None else _verdict(f, value, rel)))
    return tuple(out)
