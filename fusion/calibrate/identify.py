"""Whether a log determines a figure: the rule that keeps the base robot file's value.

A figure the log cannot pin down is not written: the robot file keeps the base's value
(with a comment saying why) rather than an estimate that is mostly noise, or a boundary
value the data merely fail to exclude. The rule is the same for every figure and rests on
what each estimator already reports, its standard error (Fisher information, profile
likelihood or block bootstrap) and the readings it rests on:

1. **No uncertainty**: the standard error is not finite (the resampled fits failed).
2. **Too few readings in the regime that constrains it** (fewer than
   :data:`MIN_SUPPORT`): for a figure that is one term of a model beside another (a range
   noise's constant term beside its proportional one), only the readings where its term
   is at least the other's carry information on it (:class:`~fusion.calibrate.figures.
   Regime`), at the larger of the estimate and the base value: below the estimate's own
   regime the data bound the figure only from above, and with the base's regime populated
   they can still tell the base is wrong.
3. **At its bound, the base value not excluded**: an estimate within one standard error
   of its least value (a noise figure at 0) whose upper 95 % bound (``value + Z sigma``)
   reaches the base value says only that the figure is small; the data do not tell it from
   the base.
4. **Its uncertainty as large as the value scale it would set**: ``Z sigma >= scale``, the
   95 % interval as wide as the scale (``max(|value|, |base|)``, or the figure's own
   ``scale`` when its zero is a meaningful value: a bias against the noise it sits in, a
   share against 1). A relative standard error of a half or more leaves the figure
   anywhere between about zero and twice its value.
"""

from __future__ import annotations

import math
from dataclasses import replace

from fusion.calibrate.figures import Figure

__all__ = ["MIN_SUPPORT", "Z", "identify", "why_not_identifiable"]

MIN_SUPPORT = 20
"""Fewer readings in a figure's regime (or in all, without one) do not determine it."""

Z = 2.0
"""Standard errors of the two-sided 95 % interval (rounded: the rule is a judgement, the
interval's exact coverage is not the point)."""


def _g(v: float) -> str:
    return f"{v:.3g}"


def why_not_identifiable(fig: Figure, base: float | None) -> str | None:
    """The reason the log does not determine ``fig`` (rules in the module doc), or None.

    ``base`` is the base robot file's value (None for a figure without a key).
    """
    if not (math.isfinite(fig.sigma) and math.isfinite(fig.value)):
        return "no finite uncertainty (the fits on resampled readings failed)"
    upper = fig.value + Z * fig.sigma
    if fig.regime is not None:
        ref = max(fig.value, base) if base is not None else fig.value
        n, t = fig.regime.count(ref)
        if n < MIN_SUPPORT:
            return (f"only {n} {fig.regime.what.format(t=_g(t))}, the regime that constrains"
                    f" it (at least {MIN_SUPPORT} needed)")
    elif fig.samples < MIN_SUPPORT:
        return f"only {fig.samples} readings (at least {MIN_SUPPORT} needed)"
    if (fig.bound is not None and base is not None and base > fig.bound
            and fig.value - fig.bound <= fig.sigma and upper >= base):
        return (f"the estimate {fig.text()} is at its bound {_g(fig.bound)} and its upper 95 %"
                f" bound {_g(upper)} reaches the base value {_g(base)}")
    scale = fig.scale if fig.scale is not None else max(abs(fig.value), abs(base or 0.0))
    if fig.sigma > 0.0 and Z * fig.sigma >= scale:
        return (f"its 95 % interval +- {_g(Z * fig.sigma)} is as wide as the value scale"
                f" {_g(scale)}, the estimate {fig.text()}")
    return None


def identify(fig: Figure, base: float | None) -> Figure:
    """``fig`` with its ``base`` and ``not_identifiable`` fields set."""
    return replace(fig, base=base, not_identifiable=why_not_identifiable(fig, base))
