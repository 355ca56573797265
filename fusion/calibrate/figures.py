"""A measured figure with its uncertainty, and the block bootstrap that gives most of them.

Successive readings of a log are not independent (a bias that wanders, a robot that stays
near another one), so resampling single readings would understate the uncertainty; the
bootstrap resamples contiguous blocks of readings instead (Künsch's moving blocks, here
non-overlapping ones).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from fusion.types import FloatArray

__all__ = ["Curve", "Figure", "Histogram", "Regime", "block_bootstrap"]


@dataclass(frozen=True, slots=True, eq=False)
class Histogram:
    """What a figure's plot shows: residuals against the fitted model's density.

    Attributes
    ----------
    values : ndarray, shape (N,)
        The residuals, in ``unit`` (or normalized by their modelled sigma: ``unit`` "sigma").
    sigma : float
        The fitted model's standard deviation in the same unit (1 for normalized ones).
    mean : float
        The fitted model's mean.
    unit : str
        Axis label unit.
    """

    values: FloatArray
    sigma: float
    mean: float = 0.0
    unit: str = "sigma"


@dataclass(frozen=True, slots=True, eq=False)
class Curve:
    """What a figure's plot shows when it is a function: readings ``(x, y)`` and the fitted
    model ``(model_x, model_y)``, with axis labels."""

    x: FloatArray
    y: FloatArray
    model_x: FloatArray
    model_y: FloatArray
    x_label: str
    y_label: str


@dataclass(frozen=True, slots=True, eq=False)
class Regime:
    """The readings that constrain a figure which is one term of a model beside another.

    At a reference value ``ref`` of the figure, a reading constrains it where its term is
    at least the competing one: ``ref >= other * x`` for a constant against a term growing
    with ``x`` (``growing`` False: the readings with ``x <= ref / other``), ``ref * x >=
    other`` for a term growing with ``x`` against a constant (``growing`` True: ``x >= other
    / ref``).

    Attributes
    ----------
    x : ndarray, shape (N,)
        Each reading's value of the variable (a landmark's range, the nearest robot's
        distance).
    other : float
        The competing term's coefficient (1 for a plain threshold on ``x``).
    growing : bool
        Whether the figure's term is the one growing with ``x``.
    what : str
        The readings, with ``{t}`` for the threshold: ``"landmark observations nearer
        than {t} m"``.
    at : float or None
        A threshold on ``x`` that does not depend on the figure's value (the compass
        disturbance's size is measured within its radius): ``x <= at``.
    """

    x: FloatArray
    other: float
    growing: bool
    what: str
    at: float | None = None

    def count(self, ref: float) -> tuple[int, float]:
        """Readings in the regime at the reference value ``ref``, and the threshold on
        ``x``."""
        x = self.x[np.isfinite(self.x)]
        if self.at is not None:
            return int(np.sum(x <= self.at)), self.at
        if self.growing:
            t = self.other / ref if ref > 0.0 else math.inf
            return int(np.sum(x >= t)), t
        t = ref / self.other if self.other > 0.0 else math.inf
        return int(np.sum(x <= t)), t


@dataclass(frozen=True, slots=True, eq=False)
class Figure:
    """One calibrated figure.

    Attributes
    ----------
    name : str
        What it is, e.g. ``odometry.a1`` or ``compass.sigma_deg``.
    value : float
        The estimate, in the unit of ``name`` (the robot file's key when there is one).
    sigma : float
        Its standard uncertainty (1 sigma), same unit.
    method : str
        How both were found (``ML, Fisher``, ``robust moments, block bootstrap``...).
    samples : int
        Readings it rests on.
    key : tuple of str
        Where it goes in the robot file (``("odometry", "a1")``, ``("localizers",
        "compass", "sigma_deg")``), or ``()`` for a figure the file has no key for.
    plot : Histogram, Curve or None
        Its residuals against the fitted model, for the report.
    bound : float or None
        The least value the figure can take (0 for a noise figure, a rate), None when it is
        unbounded (a bias, a drift).
    scale : float or None
        The magnitude its uncertainty is judged against when it differs from the value's
        own (a bias: the noise it sits in; a share: 1), None for ``max(|value|, |base|)``.
    regime : Regime or None
        The readings that constrain it when they are not all of them (a range model's
        constant term: the near observations), None when every reading does.
    base : float or None
        The base robot file's value of ``key`` (its default when the file leaves it out),
        None for a figure without a key (:func:`fusion.calibrate.identify.identify` sets it).
    not_identifiable : str or None
        Why the log does not determine the figure (then the robot file keeps ``base``), None
        when it does (:func:`fusion.calibrate.identify.identify` sets it).
    """

    name: str
    value: float
    sigma: float
    method: str
    samples: int
    key: tuple[str, ...] = ()
    plot: Histogram | Curve | None = field(default=None, repr=False)
    bound: float | None = None
    scale: float | None = None
    regime: Regime | None = field(default=None, repr=False)
    base: float | None = None
    not_identifiable: str | None = None

    @property
    def identified(self) -> bool:
        """Whether the log determines the figure (the robot file gets ``value``)."""
        return self.not_identifiable is None

    @property
    def written(self) -> float:
        """The value the robot file gets: the estimate, or the base's when the figure is
        not identifiable and has a base value."""
        if self.not_identifiable is not None and self.base is not None:
            return self.base
        return self.value

    def text(self) -> str:
        """``value +- sigma`` with a precision that suits the uncertainty."""
        return f"{_g(self.value)} +- {_g(self.sigma)}"


def _g(v: float) -> str:
    return f"{v:.4g}"


def block_bootstrap(
    n: int,
    fit: Callable[[np.ndarray], FloatArray],
    *,
    blocks: int = 20,
    reps: int = 100,
    seed: int = 0,
) -> FloatArray:
    """Standard deviations of ``fit``'s results over block-bootstrap resamples.

    Parameters
    ----------
    n : int
        Number of readings (in time order).
    fit : callable
        ``fit(indices) -> ndarray (k,)``: the estimates from the readings at ``indices``
        (an int array, repeats allowed).
    blocks : int
        The readings are cut into this many contiguous blocks (fewer when ``n`` is small).
    reps : int
        Resamples.
    seed : int
        Of the resampling generator (the same seed, the same uncertainties).

    Returns
    -------
    ndarray, shape (k,)
        Sample standard deviations over the resamples (NaN-free: a resample whose fit is
        not finite is dropped; all dropped gives ``inf``).
    """
    nb = max(2, min(blocks, n // 5)) if n >= 10 else 1
    edges = np.linspace(0, n, nb + 1).astype(np.int64)
    parts = [np.arange(edges[i], edges[i + 1]) for i in range(nb)]
    rng = np.random.default_rng(seed)
    out: list[FloatArray] = []
    for _ in range(reps):
        pick = rng.integers(0, nb, nb)
        idx = np.concatenate([parts[i] for i in pick])
        res = np.asarray(fit(idx), dtype=np.float64)
        if np.all(np.isfinite(res)):
            out.append(res)
    if len(out) < 2:
        k = len(np.atleast_1d(fit(np.arange(n))))
        return np.full(k, np.inf)
    return np.asarray(np.std(np.vstack(out), axis=0, ddof=1), dtype=np.float64)
