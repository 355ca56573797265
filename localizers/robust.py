"""Robust statistics of a sensor's residuals, shared by the localizers that learn their noise.

A sensor's residuals against an independent reference are noise plus episodes far larger
than it (another robot's motors near a compass, a landmark taken for another): the clean
ones are those within ``TRIM_SIGMA`` robust standard deviations of the median, and their
own median and median absolute deviation are the figures learnt, over the last samples
of a stream (:class:`Ring`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from fusion.types import FloatArray, IntArray

__all__ = ["MAD_TO_SIGMA", "TRIM_SIGMA", "Clean", "Ring", "clean_spread", "middle"]

MAD_TO_SIGMA = 1.4826
"""A normal's standard deviation per median absolute deviation."""

TRIM_SIGMA = 3.5
"""Samples farther from the median than this many robust standard deviations are not
clean."""


class Clean(NamedTuple):
    """The clean samples of a set and their figures.

    Attributes
    ----------
    members : ndarray of intp, shape (k,)
        The clean samples' indices into the set, in the order of their values.
    center : float
        Their median.
    spread : float
        Their median absolute deviation about it, as a normal's standard deviation.
    """

    members: IntArray
    center: float
    spread: float


def middle(sorted_values: FloatArray) -> float:
    """The median of values sorted ascending (not empty)."""
    k = len(sorted_values)
    return 0.5 * (float(sorted_values[(k - 1) // 2]) + float(sorted_values[k // 2]))


def clean_spread(values: FloatArray) -> Clean:
    """The samples of ``values`` (shape (n,), n >= 1) within ``TRIM_SIGMA`` robust
    standard deviations of their median, with their own median and spread.

    Sorted once: the clean samples are then a slice, their median its middle. The band
    holds the middle samples even when the spread is zero (identical samples)."""
    order = np.argsort(values, kind="stable")
    srt = values[order]
    med = middle(srt)
    cut = TRIM_SIGMA * MAD_TO_SIGMA * middle(np.sort(np.abs(srt - med)))
    lo = int(np.searchsorted(srt, med - cut - 1e-12, side="left"))
    hi = int(np.searchsorted(srt, med + cut + 1e-12, side="right"))
    r = srt[lo:hi]
    mid = middle(r)
    spread = MAD_TO_SIGMA * middle(np.sort(np.abs(r - mid)))
    return Clean(order[lo:hi], mid, spread)


@dataclass
class Ring:
    """The last ``memory`` samples of a stream (mutable; ``count`` counts every sample
    added, kept or not)."""

    memory: int
    values: FloatArray = field(init=False, repr=False)
    count: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        self.values = np.zeros(self.memory)

    def clear(self) -> None:
        """Forget the samples."""
        self.count = 0

    def add(self, values: FloatArray) -> None:
        """Append ``values`` (shape (n,)); more than the memory at once: the last ones
        stay."""
        n = len(values)
        kept = values[-self.memory:]
        slots = (self.count + n - len(kept) + np.arange(len(kept))) % self.memory
        self.values[slots] = kept
        self.count += n

    def add_one(self, value: float) -> None:
        """Append one sample."""
        self.values[self.count % self.memory] = value
        self.count += 1

    def kept(self) -> FloatArray:
        """The samples kept, in storage order (a view; rings of equal ``memory`` and
        ``count`` hold their samples at the same places)."""
        return self.values[: min(self.count, self.memory)]

    def oldest_first(self) -> IntArray:
        """The indices into :meth:`kept` in time order, oldest first."""
        m = min(self.count, self.memory)
        start = self.count % self.memory if self.count > self.memory else 0
        return (start + np.arange(m)) % max(m, 1)
