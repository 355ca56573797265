"""Online estimate of the compass's offset and noise from its readings against other fixes.

A compass reads the heading plus an offset that the robot file may not know (magnetic
declination, the sensor's mounting, the iron of the robot and the building) and with a
noise that depends on the sensor and the place. Each reading that the turn and
field-strength tests pass, in a cycle in which the engine applied another localizer's fix
that measures the heading at least as well as the robot file's ``sigma_deg`` (a full fix,
or a partial one along parallel lines: the engine's heading reference,
:class:`localizers.base.HeadingReferenced`), gives one sample of the offset,
``r = reference heading - reading``, of variance the compass's ``sigma^2`` plus the
reference's. Not the estimate's heading: the compass corrects it, and an offset learnt
from it could drift anywhere along with it.

The last ``memory`` samples are kept. Those within 3.5 robust standard deviations of
their median (:func:`localizers.robust.clean_spread`) are the clean ones. From
``min_readings`` samples on, ``sigma^2`` is the square of the clean samples' own median
absolute deviation (as a normal's standard deviation) less the
reference's mean variance. The offset is their median weighed against the robot file's
``offset_deg``, whose own standard deviation is ``offset_sigma_deg``: with ``k`` clean
samples worth ``k_eff = k (1 - rho) / (1 + rho)`` independent ones (``rho`` their lag-one
autocorrelation: consecutive samples share slow errors), the offset's information is
``1 / offset_sigma_deg^2 + k_eff / (pi / 2 (sigma^2 + var_ref))`` (a median's), and the
offset's standard deviation, the inverse's square root, is added in quadrature to the
noise of every reading the compass reports (a compass whose offset is not known yet is a
vaguer one; one that has no reference stays as vague as its robot file says).

Medians, and trimmed, because what is not noise comes in episodes larger than it:
another robot's motors throwing the compass off for seconds, a track that has gone
wrong. While they take less than two fifths of the memory, the far ones are left out and
the near ones (the tails of a pass) move the medians little; an episode leaves the memory
with its samples, and an offset that moved (a knocked mounting) is learnt again once the
new one holds half of it (when the rules let those readings through: see
docs/localizers.md). The figures are solved at every sample up to ``min_readings``,
then every ``SOLVE_EVERY`` samples (they move slowly). The offset stays within
``max_offset_deg`` of the robot file's ``offset_deg`` (held there, its standard deviation
is at least what the bound cuts off), and ``sigma`` within ``[sigma_min_deg,
sigma_max_deg]``: both are bounded by the robot file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from fusion.geometry import angle_diff, wrap_angle
from fusion.types import IntArray
from localizers.base import require_ordered
from localizers.robust import Ring, clean_spread

__all__ = ["SOLVE_EVERY", "CompassCalibration", "CompassLearnConfig", "CompassLearnState"]

SOLVE_EVERY = 10
"""Past ``min_readings``, the figures are solved again every this many samples (a second
of a 10 Hz compass)."""


class CompassLearnConfig(BaseModel):
    """How the compass's offset and noise are learnt (the ``learn:`` key of a compass).

    ``offset``: learn the offset (else ``offset_deg`` as it is, taken as exact);
    ``sigma``: learn the noise (else ``sigma_deg`` as it is); ``offset_sigma_deg``: the
    standard deviation of the robot file's ``offset_deg``; ``max_offset_deg``: the learnt
    offset stays this close to ``offset_deg``; ``sigma_min_deg``, ``sigma_max_deg``: bounds
    of the learnt noise; ``memory``: samples kept; ``min_readings``: samples before the
    noise is learnt."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    offset: bool = True
    sigma: bool = True
    offset_sigma_deg: float = Field(default=10.0, gt=0.0, le=90.0)
    max_offset_deg: float = Field(default=30.0, ge=0.0, le=90.0)
    sigma_min_deg: float = Field(default=0.5, gt=0.0, le=45.0)
    sigma_max_deg: float = Field(default=15.0, gt=0.0, le=90.0)
    memory: int = Field(default=200, ge=2, le=10_000)
    min_readings: int = Field(default=30, ge=1, le=10_000)

    @model_validator(mode="after")
    def _band_ordered(self) -> CompassLearnConfig:
        require_ordered(self, ("sigma_min_deg", "sigma_max_deg"), ("min_readings", "memory"))
        return self


class CompassLearnState(NamedTuple):
    """What has been learnt (for the report's quality figures).

    Attributes
    ----------
    offset_deg : float
        The offset in use: compass heading + offset = heading in the map frame, degrees.
    offset_sigma_deg : float
        Its standard deviation, degrees (0 when the offset is not learnt).
    sigma_deg : float
        The noise of a clean reading in use, degrees.
    samples : int
        Readings learnt from (the clean ones and the others).
    """

    offset_deg: float
    offset_sigma_deg: float
    sigma_deg: float
    samples: int


@dataclass
class CompassCalibration:
    """The running estimate (mutable: one per compass localizer, cleared by :meth:`reset`).

    ``offset``, ``offset_sigma`` and ``sigma`` are radians; ``prior_offset`` and
    ``prior_sigma`` the robot file's ``offset_deg`` and ``sigma_deg`` in radians, where
    the estimate starts. A reading's standard deviation in use is :meth:`total`."""

    config: CompassLearnConfig
    prior_offset: float
    prior_sigma: float
    offset: float = field(init=False)
    offset_sigma: float = field(init=False)
    sigma: float = field(init=False)
    samples: int = field(init=False, default=0)
    # the last samples less the prior offset, and the reference's variance with each
    _r: Ring = field(init=False, repr=False)
    _v: Ring = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._r = Ring(self.config.memory)
        self._v = Ring(self.config.memory)
        self.reset()

    def reset(self) -> None:
        """Forget everything learnt: back to the robot file's values."""
        c = self.config
        self.offset = self.prior_offset
        self.offset_sigma = math.radians(c.offset_sigma_deg) if c.offset else 0.0
        self.sigma = min(max(self.prior_sigma, math.radians(c.sigma_min_deg)),
                         math.radians(c.sigma_max_deg)) if c.sigma else self.prior_sigma
        self.samples = 0
        self._r.clear()
        self._v.clear()

    def total(self) -> float:
        """A reading's standard deviation in use, radians: the noise and the offset's."""
        return math.hypot(self.sigma, self.offset_sigma)

    def state(self) -> CompassLearnState:
        """The estimate as it stands, in degrees."""
        return CompassLearnState(math.degrees(self.offset), math.degrees(self.offset_sigma),
                                 math.degrees(self.sigma), self.samples)

    def observe(self, sample: float, var_ref: float) -> bool:
        """Learn from one reading: ``sample`` the offset it says (the reference's heading
        less the reading's heading without any offset, radians) and ``var_ref`` the
        reference's heading variance (rad^2). Returns whether it was used."""
        c = self.config
        if not (c.offset or c.sigma) or not (math.isfinite(sample) and 0.0 <= var_ref < math.inf):
            return False
        self._r.add_one(angle_diff(sample, self.prior_offset))
        self._v.add_one(var_ref)
        self.samples = n = self.samples + 1
        if n > c.min_readings and (n - c.min_readings) % SOLVE_EVERY:
            return True
        clean = clean_spread(self._r.kept())
        mid = clean.center
        var_ref_mean = float(np.mean(self._v.kept()[clean.members]))
        if c.sigma and n >= c.min_readings:
            var = clean.spread**2 - var_ref_mean
            self.sigma = min(max(math.sqrt(max(var, 0.0)), math.radians(c.sigma_min_deg)),
                             math.radians(c.sigma_max_deg))
        if c.offset:
            info0 = math.radians(c.offset_sigma_deg) ** -2
            var_sample = max(self.sigma**2 + var_ref_mean, 1e-12)
            info = info0 + self._effective(clean.members) / (0.5 * math.pi * var_sample)
            bound = math.radians(c.max_offset_deg)
            off = (info - info0) * mid / info
            kept = min(max(off, -bound), bound)
            self.offset = wrap_angle(self.prior_offset + kept)
            # an offset held at the robot file's bound is not known to the samples' precision
            self.offset_sigma = max(1.0 / math.sqrt(info), abs(off - kept))
        return True

    def _effective(self, clean: IntArray) -> float:
        """How many independent samples the ``clean`` ones (indices into the kept ones)
        are worth: consecutive samples share slow errors (a disturbance building up, a
        fix's own bias over a stretch of track), so ``k (1 - rho) / (1 + rho)`` for ``k``
        clean samples of lag-one autocorrelation ``rho`` (in time order, not below 0)."""
        k = len(clean)
        if k < 3:
            return float(k)
        kept = self._r.kept()
        mask = np.zeros(len(kept), dtype=np.bool_)
        mask[clean] = True
        order = self._r.oldest_first()
        seq = kept[order][mask[order]]  # oldest first
        d = seq - float(np.mean(seq))
        den = float(d @ d)
        rho = float(d[1:] @ d[:-1]) / den if den > 0.0 else 0.0
        rho = min(max(rho, 0.0), 0.99)
        return k * (1.0 - rho) / (1.0 + rho)
