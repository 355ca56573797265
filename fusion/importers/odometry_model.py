"""Odometry with the systematic errors of a real differential drive, at the log's own rate.

The corrected CARMEN logs hold no raw odometry, so a replay needs odometry made from the
corrected poses. :class:`~fusion.importers.common.SyntheticOdometry` makes one record per
scan with a four-alpha model; a real robot's odometry comes many times a second and is
wrong *systematically*: its wheels are a little larger or smaller than stated (a
translation scale error), its wheel base too (a rotation scale error), and the two wheels
differ (a heading drift proportional to the distance travelled). This module makes such
odometry, one record per ``odometry`` record of the log (one per ``ODOM`` line of a CARMEN
log, so several cycles between two scans):

- the true pose at each odometry time is the corrected (``ground_truth``) pose interpolated
  linearly between the two scans around it (the heading along the shorter arc);
- each true increment ``(dx, dy, dtheta)`` (robot frame, from one odometry time to the
  next, travelled distance ``d = hypot(dx, dy)``) is read as
  ``((1 + s) dx + n_x, (1 + s) dy + n_y, (1 + r) dtheta + k d + n_theta)`` with
  ``n_x, n_y ~ N(0, (noise_trans d)^2)`` and
  ``n_theta ~ N(0, (noise_rot dtheta)^2 + noise_drift^2 d)``, integrated from
  ``(0, 0, 0)`` in the ``odom`` frame;
- ``s``, ``r`` and ``k`` are drawn once per log, uniformly within
  ``+-scale_max``, ``+-rotation_scale_max`` and ``+-drift_max`` (rad per metre), from
  ``numpy.random.default_rng(seed)``, which then draws the per-step noise. The same seed
  and the same log give the same odometry, bit for bit.

The draw is written into the log's ``context`` record (:meth:`OdometryDraw.context_values`).
:class:`ModelOdometry` wraps an importer's reader (anything iterable over records with a
``stats``): it replaces the pose of every odometry record by the model's and keeps the
records' order. Odometry after the last scan has no corrected pose to be made from; it is
dropped and counted.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np

from fusion.geometry import compose, relative, wrap_angle
from fusion.types import (
    ContextRecord,
    ContextValue,
    FloatArray,
    GroundTruthRecord,
    OdometryRecord,
    Pose,
    Record,
)

from .common import ImportStats, synthetic_context

__all__ = ["DriftModel", "ModelOdometry", "OdometryDraw", "draw_odometry"]


@dataclass(frozen=True, slots=True)
class DriftModel:
    """The ranges the systematic errors are drawn from, and the per-step noise.

    Attributes
    ----------
    seed : int
        Seed of the numpy generator: the draw, then the noise of every step.
    scale_max : float
        The translation scale error ``s`` is drawn within ``+-scale_max`` (0.03: 3 %).
    rotation_scale_max : float
        The rotation scale error ``r`` within ``+-rotation_scale_max`` (0.02: 2 %).
    drift_max : float
        The heading drift ``k`` within ``+-drift_max`` radians per metre travelled (0.02:
        a 1 % wheel-diameter mismatch on a 0.5 m wheel base).
    noise_trans : float
        Standard deviation of each step's translation noise per metre of the step.
    noise_rot : float
        Standard deviation of each step's rotation noise per radian of the step's turn.
    noise_drift : float
        Standard deviation of the heading's random walk, radians per square root of a
        metre travelled.
    """

    seed: int
    scale_max: float = 0.03
    rotation_scale_max: float = 0.02
    drift_max: float = 0.02
    noise_trans: float = 0.01
    noise_rot: float = 0.01
    noise_drift: float = 0.002

    def __post_init__(self) -> None:
        values = (self.scale_max, self.rotation_scale_max, self.drift_max,
                  self.noise_trans, self.noise_rot, self.noise_drift)
        if not all(math.isfinite(v) and v >= 0.0 for v in values):
            raise ValueError("the odometry model's ranges and noise must be finite and >= 0")
        if self.scale_max >= 1.0 or self.rotation_scale_max >= 1.0:
            raise ValueError("a scale error must be below 1 (100 %)")


@dataclass(frozen=True, slots=True)
class OdometryDraw:
    """One log's systematic odometry errors, drawn from a :class:`DriftModel`.

    Attributes
    ----------
    model : DriftModel
        The ranges and noise the draw is from.
    scale : float
        Translation scale error ``s`` (0.02: the wheels read 2 % long).
    rotation_scale : float
        Rotation scale error ``r``.
    drift_per_m : float
        Heading drift ``k``, radians per metre travelled (counter-clockwise positive).
    """

    model: DriftModel
    scale: float
    rotation_scale: float
    drift_per_m: float

    def describe(self) -> str:
        """One line naming the model, the draw and the seed (the context record's)."""
        m = self.model
        return (
            f"drift scale={self.scale:+.5f} rotation_scale={self.rotation_scale:+.5f} "
            f"drift={self.drift_per_m:+.5f} rad/m (ranges +-{m.scale_max:g}, "
            f"+-{m.rotation_scale_max:g}, +-{m.drift_max:g}; noise {m.noise_trans:g}, "
            f"{m.noise_rot:g}, {m.noise_drift:g}), seed={m.seed}"
        )

    def context_values(self) -> dict[str, ContextValue]:
        """The ``context`` record values that say what the odometry is."""
        return {
            **synthetic_context(self.describe(), self.model.seed),
            "odometry_scale_error": self.scale,
            "odometry_rotation_scale_error": self.rotation_scale,
            "odometry_drift_rad_per_m": self.drift_per_m,
        }


def draw_odometry(model: DriftModel, rng: np.random.Generator) -> OdometryDraw:
    """The systematic errors of one log: three uniform draws from ``rng`` within the
    model's ranges (translation scale, rotation scale, drift, in that order)."""
    u = rng.uniform(-1.0, 1.0, size=3)
    return OdometryDraw(
        model,
        float(u[0]) * model.scale_max,
        float(u[1]) * model.rotation_scale_max,
        float(u[2]) * model.drift_max,
    )


class _Integrator:
    """Cumulative odometry (``odom`` frame) from true poses, one step at a time."""

    def __init__(self, draw: OdometryDraw, rng: np.random.Generator) -> None:
        self.draw = draw
        self._rng = rng
        self._last: FloatArray | None = None
        self._odom = np.zeros(3, dtype=np.float64)

    def step(self, truth: FloatArray) -> Pose:
        if self._last is None:
            self._last = truth
            return Pose(0.0, 0.0, 0.0)
        dx, dy, dth = relative(self._last, truth).tolist()
        self._last = truth
        d, m = self.draw, self.draw.model
        dist = math.hypot(dx, dy)
        e = self._rng.standard_normal(3)
        sd_t = m.noise_trans * dist
        sd_th = math.sqrt((m.noise_rot * dth) ** 2 + m.noise_drift**2 * dist)
        u = np.array([
            (1.0 + d.scale) * dx + sd_t * float(e[0]),
            (1.0 + d.scale) * dy + sd_t * float(e[1]),
            (1.0 + d.rotation_scale) * dth + d.drift_per_m * dist + sd_th * float(e[2]),
        ])
        self._odom = compose(self._odom, u)
        return Pose.from_array(self._odom)


def _interpolate(a: FloatArray, ta: float, b: FloatArray, tb: float, t: float) -> FloatArray:
    """The pose at ``t`` on the straight line from ``a`` (at ``ta``) to ``b`` (at ``tb``)."""
    w = 0.0 if tb <= ta else min(1.0, max(0.0, (t - ta) / (tb - ta)))
    dth = wrap_angle(float(b[2] - a[2]))
    return np.array([a[0] + w * (b[0] - a[0]), a[1] + w * (b[1] - a[1]),
                     wrap_angle(float(a[2]) + w * dth)])


class _Reader(Protocol):
    stats: ImportStats

    def __iter__(self) -> Iterator[Record]: ...


@dataclass
class ModelOdometry:
    """An importer's records with every odometry pose made by a :class:`DriftModel`.

    Parameters
    ----------
    reader : iterable of Record with ``stats``
        An importer's reader that yields ``ground_truth`` records (the corrected poses,
        e.g. :class:`~fusion.importers.carmen.CarmenReader` with ``poses_are_truth``) and
        ``odometry`` records (their times are used, their poses are not).
    model : DriftModel
    keep_truth : bool
        Pass the ``ground_truth`` records on (False: they only make the odometry).

    Attributes
    ----------
    stats : ImportStats
        The reader's, with the dropped odometry counted.
    draw : OdometryDraw
        This log's systematic errors (known once constructed).
    """

    reader: _Reader
    model: DriftModel
    keep_truth: bool = True
    draw: OdometryDraw = field(init=False)
    stats: ImportStats = field(init=False)

    def __post_init__(self) -> None:
        # the same first three numbers of the seed's generator as __iter__ draws
        self.draw = draw_odometry(self.model, np.random.default_rng(self.model.seed))
        self.stats = self.reader.stats

    def __iter__(self) -> Iterator[Record]:
        rng = np.random.default_rng(self.model.seed)
        draw = draw_odometry(self.model, rng)
        integ = _Integrator(draw, rng)
        held: list[Record] = []  # records from the first odometry without a truth after it
        last: tuple[float, FloatArray] | None = None
        context_done = False
        for rec in self.reader:
            self.stats = self.reader.stats  # the reader starts its statistics anew
            if isinstance(rec, ContextRecord) and not context_done:
                context_done = True
                rec = ContextRecord(t=rec.t, values={**rec.values, **draw.context_values()})
            if isinstance(rec, GroundTruthRecord):
                g = rec.pose.to_array()
                yield from self._release(held, last, (rec.t, g), integ)
                held = []
                last = (rec.t, g)
                if self.keep_truth:
                    yield rec
                else:
                    self.stats.written["ground_truth"] -= 1
                continue
            if held or isinstance(rec, OdometryRecord):
                held.append(rec)
            else:
                yield rec
        dropped = sum(isinstance(r, OdometryRecord) for r in held)
        if dropped:
            self.stats.written["odometry"] -= dropped
            self.stats.ignored["odometry records after the last scan (no corrected pose)"] += \
                dropped
        yield from (r for r in held if not isinstance(r, OdometryRecord))

    @staticmethod
    def _release(
        held: Iterable[Record], last: tuple[float, FloatArray] | None,
        nxt: tuple[float, FloatArray], integ: _Integrator,
    ) -> Iterator[Record]:
        """The held records, each odometry pose made from the truth interpolated at its time
        between ``last`` and ``nxt`` (``nxt`` itself before the first truth)."""
        ta, a = last if last is not None else nxt
        tb, b = nxt
        for r in held:
            if isinstance(r, OdometryRecord):
                r = replace(r, pose=integ.step(_interpolate(a, ta, b, tb, r.t)))
            yield r
