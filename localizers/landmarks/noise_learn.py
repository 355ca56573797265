"""Online estimate of the landmark observations' noise from their residuals at other fixes.

The robot file's ``bearing_sigma_deg`` and ``range_sigma_rel`` are the camera's and the
detector's, not the project's: a detector twice as noisy as the file says makes every
triangulation overconfident. In a cycle in which the engine applied another localizer's
full pose fix (the engine's pose reference, :class:`localizers.base.PoseReferenced`), each
observation of the cycle's landmarks record is paired with the compatible map landmark
(:func:`~localizers.landmarks.association.compatible`) whose predicted bearing from the
reference pose is nearest, within ``gate_sigma`` of the bearing noise in use and the
reference's own bearing uncertainty (``J P J^T``); its bearing residual and its range
residual relative to the predicted range are samples. The last ``memory`` of each are
kept; their clean ones (:func:`localizers.robust.clean_spread`) give, from
``min_samples`` on, their spread, and the noise in use is that times ``inflation``,
within the bounds (the localizer then learns from one record in
:data:`~localizers.landmarks.localizer.LEARN_EVERY`). The reference's share is not taken
out: a fix's reported covariance bounds its error rather than measuring it (on the
``field`` family, Hough fixes report more heading variance than a 1-degree landmark
bearing has, which would leave nothing), and its real error is small beside a
landmark's (centimetres against a degree at metres).

Why inflated: the triangulation takes the observations of a record as independent and
its association as right, neither of which the residuals show. On the ``field`` family's
tuning seeds (landmark noise 1 deg / 5 %), the true figures in the robot file gave a
position RMSE of 1.42 cm against 1.27 with the file's 1.5 deg / 8 %; on the same worlds
with 3 deg / 15 % of noise, the true figures 1.49 and one and a half times them 1.47,
against 1.66 with the file's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from fusion.types import FloatArray
from localizers.base import require_ordered
from localizers.robust import Ring, clean_spread

__all__ = ["SOLVE_EVERY", "LandmarksLearnConfig", "LandmarksNoise", "LandmarksNoiseState"]

SOLVE_EVERY = 10
"""Past ``min_samples``, the figures are solved again every this many samples."""


class LandmarksLearnConfig(BaseModel):
    """How the observations' noise is learnt (the ``learn:`` key of a landmarks localizer).

    ``enabled``: learn it (else the robot file's figures as they are); ``inflation``: the
    noise in use is the learnt spread times this; ``memory``: samples kept of each kind;
    ``min_samples``: samples of a kind before it is learnt; ``gate_sigma``: an observation
    is paired with a landmark within this many bearing sigmas (the noise in use and the
    reference's); ``bearing_min_deg`` .. ``bearing_max_deg`` and ``range_rel_min`` ..
    ``range_rel_max``: bounds of the noise in use."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    enabled: bool = True
    inflation: float = Field(default=1.5, ge=1.0, le=5.0)
    memory: int = Field(default=300, ge=10, le=10_000)
    min_samples: int = Field(default=40, ge=5, le=10_000)
    gate_sigma: float = Field(default=4.0, gt=1.0, le=20.0)
    bearing_min_deg: float = Field(default=0.3, gt=0.0, le=45.0)
    bearing_max_deg: float = Field(default=10.0, gt=0.0, le=45.0)
    range_rel_min: float = Field(default=0.01, gt=0.0, le=1.0)
    range_rel_max: float = Field(default=0.5, gt=0.0, le=1.0)

    @model_validator(mode="after")
    def _ordered(self) -> LandmarksLearnConfig:
        require_ordered(self, ("bearing_min_deg", "bearing_max_deg"),
                        ("range_rel_min", "range_rel_max"), ("min_samples", "memory"))
        return self


class LandmarksNoiseState(NamedTuple):
    """The noise in use and what it was learnt from.

    Attributes
    ----------
    bearing_sigma_deg : float
    range_sigma_rel : float
    bearing_samples, range_samples : int
        Samples learnt from, of each kind.
    """

    bearing_sigma_deg: float
    range_sigma_rel: float
    bearing_samples: int
    range_samples: int


@dataclass
class LandmarksNoise:
    """The running estimate (mutable: one per landmarks localizer, cleared by
    :meth:`reset`); ``prior_bearing`` (radians) and ``prior_rel`` are the robot file's."""

    config: LandmarksLearnConfig
    prior_bearing: float
    prior_rel: float
    bearing: float = field(init=False)
    rel: float = field(init=False)
    _b: Ring = field(init=False, repr=False)
    _r: Ring = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget everything learnt: back to the robot file's figures."""
        self.bearing, self.rel = self.prior_bearing, self.prior_rel
        self._b = Ring(self.config.memory)
        self._r = Ring(self.config.memory)

    def state(self) -> LandmarksNoiseState:
        """The noise in use, in the robot file's terms."""
        return LandmarksNoiseState(math.degrees(self.bearing), self.rel, self._b.count,
                                   self._r.count)

    def observe(self, bearing: FloatArray, rel: FloatArray) -> bool:
        """Learn from one record's residuals: bearing residuals (radians, (k,)) and
        relative range residuals ((j,), range less predicted over predicted). Returns
        whether the noise in use changed."""
        c = self.config
        if not c.enabled:
            return False
        before = (self.bearing, self.rel)
        for ring, values, lo, hi, kind in (
                (self._b, bearing, math.radians(c.bearing_min_deg),
                 math.radians(c.bearing_max_deg), "bearing"),
                (self._r, rel, c.range_rel_min, c.range_rel_max, "rel")):
            ok = np.isfinite(values)
            if not ok.any():
                continue
            n0 = ring.count
            ring.add(values[ok])
            n = ring.count
            # solved when the count first reaches min_samples, then every SOLVE_EVERY
            due = n >= c.min_samples and (n0 < c.min_samples or (
                (n - c.min_samples) // SOLVE_EVERY != (n0 - c.min_samples) // SOLVE_EVERY))
            if due:
                learnt = min(max(c.inflation * clean_spread(ring.kept()).spread, lo), hi)
                if kind == "bearing":
                    self.bearing = learnt
                else:
                    self.rel = learnt
        return (self.bearing, self.rel) != before
