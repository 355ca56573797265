"""What the rules decide each cycle: :class:`Decision`, and its JSON form for traces.

The engine reads a :class:`Decision` every cycle: the strategy (:class:`~fusion.types.Mode`),
the localizers it may apply (``use``), how to merge each one's result component by
component (:class:`MergeSpec`), the gates its results must pass (:class:`Gate`), and which
rules fired with the values that made them fire (:class:`FiredRule`). :meth:`Decision.to_dict`
is the record ``fusion run --trace FILE`` writes, one JSON object a line (docs/rules.md,
"Trace format").
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal, TypeAlias

from fusion.types import Mode
from rules.schema import Value

__all__ = ["DEFAULT_RELEASE", "METHODS", "Decision", "FiredRule", "Gate", "HoldRelease",
           "MergeMethod", "MergeSpec", "json_value"]

MergeMethod: TypeAlias = Literal["replace", "inverse_covariance", "blend", "ekf"]
METHODS: tuple[MergeMethod, ...] = ("replace", "inverse_covariance", "blend", "ekf")
"""The merge methods, per pose component:

* ``replace``: the component takes the localizer's value (and its variance);
* ``inverse_covariance``: inverse-covariance (information) weighting of the estimate and
  the localizer's value;
* ``blend``: ``estimate + factor * (localizer - estimate)`` (angles through the wrapped
  difference), ``factor`` in (0, 1];
* ``ekf``: an extended-Kalman update with the localizer's :class:`~fusion.types.Constraint`.
"""


@dataclass(frozen=True, slots=True)
class MergeSpec:
    """How to merge one localizer's result, per component of the pose.

    Attributes
    ----------
    x, y, theta : {"replace", "inverse_covariance", "blend", "ekf"}
        Method for each component of the ``field``-frame pose (metres, metres, radians).
    factor : float
        The blend factor in (0, 1], used by components whose method is ``blend``.
    """

    x: MergeMethod = "inverse_covariance"
    y: MergeMethod = "inverse_covariance"
    theta: MergeMethod = "inverse_covariance"
    factor: float = 0.5

    def to_dict(self) -> dict[str, object]:
        """``{"x": ..., "y": ..., "theta": ..., "factor": ...}``."""
        return {"x": self.x, "y": self.y, "theta": self.theta, "factor": self.factor}


@dataclass(frozen=True, slots=True)
class HoldRelease:
    """How the correction the engine held back during a hold is applied after it (the
    rule file's ``hold:`` section).

    Attributes
    ----------
    release : {"blend", "jump"}
        ``blend``: at a bounded rate; ``jump``: at once.
    rate_mps : float
        ``blend``: the position part shrinks by at most this many metres per second.
    rate_dps : float
        ``blend``: the heading part shrinks by at most this many degrees per second.
    """

    release: Literal["blend", "jump"] = "blend"
    rate_mps: float = 0.5
    rate_dps: float = 10.0

    def to_dict(self) -> dict[str, object]:
        """``{"release": ..., "rate_mps": ..., "rate_dps": ...}``."""
        return {"release": self.release, "rate_mps": self.rate_mps, "rate_dps": self.rate_dps}


DEFAULT_RELEASE = HoldRelease()
"""The release of a rule file without a ``hold:`` section (and of the built-in policies)."""


@dataclass(frozen=True, slots=True)
class Gate:
    """What one localizer's result must pass before the engine applies it this cycle.

    Attributes
    ----------
    max_correction_m : float or None
        A result that moves the estimate's position by more than this (metres) is a
        *large jump*. None: no limit.
    max_correction_deg : float or None
        Likewise for the heading change, in degrees. None: no limit.
    confirmations : int
        How a large jump is treated: 0 = rejected; ``n >= 1`` = applied once ``n``
        consecutive cycles have reported a consistent large jump (the engine counts).
    quality_ok : bool
        The gate's ``min_quality`` condition held this cycle (True when none is set). When
        False the engine does not apply the result.
    """

    max_correction_m: float | None = None
    max_correction_deg: float | None = None
    confirmations: int = 0
    quality_ok: bool = True

    @property
    def max_correction_rad(self) -> float | None:
        """:attr:`max_correction_deg` in radians (None: no limit)."""
        d = self.max_correction_deg
        return None if d is None else math.radians(d)

    def to_dict(self) -> dict[str, object]:
        """JSON-ready form (None for no limit)."""
        return {"max_correction_m": json_value(self.max_correction_m),
                "max_correction_deg": json_value(self.max_correction_deg),
                "confirmations": self.confirmations, "quality_ok": self.quality_ok}


@dataclass(frozen=True)
class FiredRule:
    """One rule that fired, and why.

    Attributes
    ----------
    name : str
        The rule's name.
    values : Mapping[str, value]
        The value of every name and temporal predicate its ``when`` read this cycle, in
        source order, e.g. ``{"nearest_robot_m": 0.6, "since(crash)": 1.4}``; ``None`` =
        missing.
    """

    name: str
    values: Mapping[str, Value]


@dataclass(frozen=True)
class Decision:
    """The rules' decision for one control cycle.

    Attributes
    ----------
    t : float
        The cycle's time, seconds.
    strategy : Mode
        ``passive``, ``active`` or ``hold`` (dead reckoning only: apply no localizer).
    use : tuple of str
        The localizers whose results the engine may apply this cycle, sorted, ``ignore``
        already removed. The engine still gates each one (:attr:`gates`).
    ignore : tuple of str
        The localizers the firing rules (and defaults) told to ignore, sorted.
    merge : Mapping[str, MergeSpec]
        For every localizer of the rule set, how to merge its result.
    gates : Mapping[str, Gate]
        For every localizer of the rule set, the gate its result must pass.
    fired : tuple of str
        Names of the rules that fired, in file order.
    stopped_by : str or None
        The rule whose ``stop: true`` ended the evaluation, if any.
    trace : tuple of FiredRule
        One entry per fired rule, same order as :attr:`fired`.
    invalid : tuple of str
        Names whose value this cycle had the wrong type (or was NaN) and were treated as
        missing, sorted. Normally empty; a non-empty tuple points at a bad log or a bug.
    release : HoldRelease
        How the correction held back during a hold is applied once it ends (the rule
        file's ``hold:``).
    displaced : tuple of float, or None
        ``(sigma_m, sigma_deg)``: how far the robot may have been moved without odometry
        seeing it (one standard deviation, metres and degrees), the largest of the fired
        rules' ``displaced``; None when no fired rule says (the engine's own
        ``active_sigma_m`` / ``active_sigma_deg`` apply). Read when the engine enters
        active.
    """

    t: float
    strategy: Mode
    use: tuple[str, ...]
    ignore: tuple[str, ...]
    merge: Mapping[str, MergeSpec]
    gates: Mapping[str, Gate]
    fired: tuple[str, ...]
    stopped_by: str | None
    trace: tuple[FiredRule, ...]
    invalid: tuple[str, ...] = ()
    displaced: tuple[float, float] | None = None
    release: HoldRelease = DEFAULT_RELEASE

    @property
    def stop(self) -> bool:
        """True when a rule's ``stop: true`` ended the evaluation."""
        return self.stopped_by is not None

    def considers(self, localizer: str) -> bool:
        """True when the rules let ``localizer``'s result count: not ignored, and in
        :attr:`use` when that is given (an empty :attr:`use` names every localizer)."""
        return localizer not in self.ignore and (not self.use or localizer in self.use)

    def allows(self, localizer: str) -> bool:
        """True when the strategy is not ``hold`` and ``localizer`` is in :attr:`use`."""
        return self.strategy is not Mode.HOLD and localizer in self.use

    def to_dict(self) -> dict[str, object]:
        """The JSON-ready trace record of this cycle (docs/rules.md, "Trace format").

        Missing values are ``null``; infinite numbers (``since`` of a condition never
        true) are the strings ``"inf"`` / ``"-inf"``, so the line stays strict JSON.
        """
        return {
            "t": self.t,
            "strategy": self.strategy.value,
            "use": list(self.use),
            "ignore": list(self.ignore),
            "merge": {k: m.to_dict() for k, m in self.merge.items()},
            "gates": {k: g.to_dict() for k, g in self.gates.items()},
            "fired": list(self.fired),
            "stopped_by": self.stopped_by,
            "trace": [{"rule": f.name,
                       "values": {k: json_value(v) for k, v in f.values.items()}}
                      for f in self.trace],
            "invalid": list(self.invalid),
            "displaced": None if self.displaced is None else list(self.displaced),
        }


def json_value(v: Value) -> Value:
    """``v`` with infinities as the strings ``"inf"``/``"-inf"`` and NaN as None."""
    if isinstance(v, float) and not math.isfinite(v):
        if math.isnan(v):
            return None
        return "inf" if v > 0 else "-inf"
    return v
