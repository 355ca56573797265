"""What a localizer's data usually look like on this log, learned while the track is good.

A fixed threshold on the fraction of a scan's points the map explains holds for the
buildings it was chosen on: a clean office is explained to 80-95 % while tracked, a
cluttered hall to 20-40 %. The engine learns the usual fraction of each localizer instead
(:class:`UsualFraction`) and gives it to the rules as ``<localizer>.explained_usual``, so
that a rule can say "far below usual" (``configs/rules/carmen.yaml``) on any building.
"""

from __future__ import annotations

from collections import deque

import numpy as np

__all__ = ["UsualFraction"]


class UsualFraction:
    """A low percentile of the recent values of a fraction, learned from good cycles.

    Parameters
    ----------
    size : int
        How many recent values are kept.
    min_count : int
        Below this many, :meth:`value` is None (not learned yet).
    percentile : float
        Which percentile of the kept values :meth:`value` is, in [0, 100].
    """

    __slots__ = ("_dirty", "_min", "_pct", "_value", "_values")

    def __init__(self, size: int, min_count: int, percentile: float) -> None:
        self._values: deque[float] = deque(maxlen=size)
        self._min = min_count
        self._pct = percentile
        self._value: float | None = None
        self._dirty = False

    def add(self, value: float) -> None:
        """Keep ``value`` (a finite fraction from a cycle whose fix was applied while
        tracking); the oldest goes when ``size`` are kept."""
        self._values.append(float(value))
        self._dirty = True

    def value(self) -> float | None:
        """The percentile of the kept values, or None with fewer than ``min_count``."""
        if self._dirty:
            self._dirty = False
            self._value = (float(np.percentile(np.fromiter(self._values, np.float64),
                                               self._pct))
                           if len(self._values) >= self._min else None)
        return self._value

    def __len__(self) -> int:
        return len(self._values)
