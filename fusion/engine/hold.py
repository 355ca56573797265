"""The estimate shown while a rule holds, and the held-back correction's release.

While a hold goes on, the engine keeps estimating; the estimate shown moves with odometry
alone, and the corrections of those cycles are held back. After the hold, the held-back
correction is released at the rule file's rate (``hold: {release: blend, rate_mps: ...}``)
or at once (``release: jump``).
"""

from __future__ import annotations

import math

import numpy as np

from fusion.geometry import wrap_angle
from fusion.types import FloatArray
from rules.decision import HoldRelease

__all__ = ["hold_step", "minus", "release_step"]


def minus(a: FloatArray, b: FloatArray) -> FloatArray:
    """``a - b`` of two poses (3,), the heading wrapped (field frame)."""
    (a0, a1, a2), (b0, b1, b2) = a.tolist(), b.tolist()
    return np.array([a0 - b0, a1 - b1, wrap_angle(a2 - b2)])


def hold_step(held: FloatArray | None, mean: FloatArray, prior_mean: FloatArray) -> FloatArray:
    """The held-back correction (3,) after a cycle of hold: this cycle's correction
    ``mean - prior_mean`` added to it, the heading wrapped (the shorter way round: what
    the release turns the estimate shown by)."""
    step = minus(mean, prior_mean)
    if held is None:
        return step
    (h0, h1, h2), (s0, s1, s2) = held.tolist(), step.tolist()
    return np.array([h0 + s0, h1 + s1, wrap_angle(h2 + s2)])


def release_step(held: FloatArray, rel: HoldRelease, dt: float) -> FloatArray | None:
    """The held-back correction (3,) after ``dt`` seconds of release: shrunk towards zero
    at ``rate_mps`` of position and ``rate_dps`` of heading, per second (None once both
    are zero, or at once for ``release: jump``)."""
    if rel.release == "jump":
        return None
    d = math.hypot(float(held[0]), float(held[1]))
    keep = max(0.0, d - rel.rate_mps * dt) / d if d > 0.0 else 0.0
    turn = float(held[2])
    turn_left = max(0.0, abs(turn) - math.radians(rel.rate_dps) * dt)
    if keep == 0.0 and turn_left == 0.0:
        return None
    return np.array([held[0] * keep, held[1] * keep, math.copysign(turn_left, turn)])
