"""What the importers share: their statistics and the synthetic odometry generator.

An importer reads a foreign log (a CARMEN log, a ROS bag) and yields
:mod:`fusion.types` records in time order; :class:`ImportStats` counts what it wrote and
what it skipped (with line numbers, or message indices for bags), and renders the one
summary the CLI prints on stderr.

:class:`SyntheticOdometry` derives a cumulative odometry pose (``odom`` frame) from a
sequence of trusted robot poses (``field`` frame), with a seeded four-alpha error model
(Probabilistic Robotics, ch. 5.4, the same parameters as :class:`localizers.motion.FourAlpha`)
plus a systematic scale error of the translation. It is what a benchmark on a corrected
log (which has no raw odometry) replays against.
"""

from __future__ import annotations

import heapq
import math
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Generic, Protocol, TypeVar

import numpy as np

from fusion.geometry import compose, relative
from fusion.logio import LogWriter
from fusion.types import ContextValue, FloatArray, Pose, Record
from localizers.motion import FourAlpha, decompose

__all__ = [
    "ImportStats",
    "ReorderBuffer",
    "SyntheticOdometry",
    "SyntheticOdometryModel",
    "synthetic_context",
    "write_log",
]

T = TypeVar("T")

MAX_LISTED = 10
"""How many skipped lines the summary lists one by one (all are counted)."""


@dataclass
class ImportStats:
    """Counts of an import, filled in while the records are read.

    Attributes
    ----------
    source : str
        The input's path as given (used in messages).
    read : int
        Lines (CARMEN) or messages (bags) read.
    written : Counter
        Records yielded, by record type (``odometry``, ``range_points``...).
    malformed : list of (int, str)
        ``(line, message)`` of every line skipped because it could not be parsed; the
        message is the full text, ``file:line: TAG: what``.
    unknown : Counter
        Lines skipped because their record type is not one the importer reads, by type.
    out_of_order : list of (int, str)
        ``(line, message)`` of records skipped because their time is earlier than that of
        a record already written (a log is in time order).
    ignored : Counter
        Lines deliberately not converted, by reason (for example ``ODOM`` lines when the
        odometry is synthetic).
    warnings : list of str
        Sentences printed before the summary (a CARMEN log whose clock is not used).
    decided : str
        One line saying what the importer decided about the input (empty when nothing).
    """

    source: str
    read: int = 0
    written: Counter[str] = field(default_factory=Counter)
    malformed: list[tuple[int, str]] = field(default_factory=list)
    unknown: Counter[str] = field(default_factory=Counter)
    out_of_order: list[tuple[int, str]] = field(default_factory=list)
    ignored: Counter[str] = field(default_factory=Counter)
    warnings: list[str] = field(default_factory=list)
    decided: str = ""

    def summary(self, unit: str = "lines") -> str:
        """A multi-line summary: the warnings, one headline, what was decided, then the
        first skipped lines one a line.

        Parameters
        ----------
        unit : str
            What was read: ``lines`` or ``messages``.
        """
        wrote = ", ".join(f"{n} {k}" for k, n in sorted(self.written.items())) or "nothing"
        parts = [
            f"{self.source}: read {self.read} {unit}; wrote {wrote}",
            f"skipped {len(self.malformed)} malformed",
            f"{sum(self.unknown.values())} of unknown type"
            + (
                " (" + ", ".join(f"{k} {n}" for k, n in sorted(self.unknown.items())) + ")"
                if self.unknown
                else ""
            ),
            f"{len(self.out_of_order)} out of time order",
        ]
        if self.ignored:
            parts.append(
                "ignored " + ", ".join(f"{n} {k}" for k, n in sorted(self.ignored.items()))
            )
        lines = [*self.warnings, "; ".join(parts)]
        if self.decided:
            lines.append(self.decided)
        listed = sorted(self.malformed + self.out_of_order)
        lines.extend(msg for _, msg in listed[:MAX_LISTED])
        if len(listed) > MAX_LISTED:
            lines.append(f"... and {len(listed) - MAX_LISTED} more skipped")
        return "\n".join(lines)


@dataclass(frozen=True, slots=True)
class SyntheticOdometryModel:
    """The stated error model of synthetic odometry.

    Each increment between two trusted poses is split into ``(rot1, trans, rot2)``
    (:func:`localizers.motion.decompose`); the odometry reads

    - ``rot1' = rot1 + N(0, a1 rot1^2 + a2 trans^2)``
    - ``trans' = (1 + scale_error) trans + N(0, a3 trans^2 + a4 (rot1^2 + rot2^2))``
    - ``rot2' = rot2 + N(0, a1 rot2^2 + a2 trans^2)``

    and integrates them from ``(0, 0, 0)`` in the ``odom`` frame.

    Attributes
    ----------
    seed : int
        Seed of the numpy generator (``numpy.random.default_rng(seed)``).
    alpha : FourAlpha
        The four variances per squared motion (defaults of :class:`FourAlpha`, the same as
        the shipped motion model).
    scale_error : float
        Systematic relative error of every translation (0.01: the wheels read 1 % long).
    """

    seed: int
    alpha: FourAlpha = field(default_factory=FourAlpha)
    scale_error: float = 0.01

    def describe(self) -> str:
        """One line naming the model and its parameters (written in the context record)."""
        a = self.alpha
        return (
            f"four-alpha a1={a.a1:g} a2={a.a2:g} a3={a.a3:g} a4={a.a4:g}, "
            f"scale_error={self.scale_error:g}, seed={self.seed}"
        )

    def context_values(self) -> dict[str, ContextValue]:
        """The ``context`` record values that say the odometry is synthetic."""
        return synthetic_context(self.describe(), self.seed)


def synthetic_context(model: str, seed: int) -> dict[str, ContextValue]:
    """The ``context`` record values of every synthetic odometry: that it is synthetic,
    its model (one line) and its seed."""
    return {"odometry": "synthetic", "odometry_model": model, "odometry_seed": seed}


class SyntheticOdometry:
    """Turns trusted robot poses into noisy cumulative odometry, one pose at a time.

    Parameters
    ----------
    model : SyntheticOdometryModel
        The error model and its seed. The same model and the same poses give the same
        odometry, bit for bit.
    """

    def __init__(self, model: SyntheticOdometryModel) -> None:
        self.model = model
        self._rng = np.random.default_rng(model.seed)
        self._last_truth: FloatArray | None = None
        self._odom = np.zeros(3, dtype=np.float64)

    def step(self, truth: Pose) -> Pose:
        """The odometry pose for the next trusted pose.

        Parameters
        ----------
        truth : Pose
            The robot's pose, ``field`` frame (metres, radians).

        Returns
        -------
        Pose
            The cumulative odometry pose, ``odom`` frame: ``(0, 0, 0)`` for the first pose,
            then the previous one composed with the noisy increment.
        """
        t = truth.to_array()
        if self._last_truth is None:
            self._last_truth = t
            return Pose(0.0, 0.0, 0.0)
        rot1, trans, rot2 = decompose(relative(self._last_truth, t))
        self._last_truth = t
        a = self.model.alpha
        sd = np.sqrt(
            [
                a.a1 * rot1 * rot1 + a.a2 * trans * trans,
                a.a3 * trans * trans + a.a4 * (rot1 * rot1 + rot2 * rot2),
                a.a1 * rot2 * rot2 + a.a2 * trans * trans,
            ]
        )
        e = self._rng.standard_normal(3) * sd
        r1 = rot1 + float(e[0])
        tr = (1.0 + self.model.scale_error) * trans + float(e[1])
        r2 = rot2 + float(e[2])
        u = np.array([tr * math.cos(r1), tr * math.sin(r1), r1 + r2])
        self._odom = compose(self._odom, u)
        return Pose.from_array(self._odom)


class ReorderBuffer(Generic[T]):
    """Puts items that arrive slightly out of time order back in order, streaming.

    Items are held until an item ``window`` seconds later has arrived, then released in
    time order (arrival order among equal times). An item earlier than one already
    released cannot be put back in order: :meth:`push` returns False for it.

    Parameters
    ----------
    window : float
        Seconds; 0 releases every item at once (no reordering).
    """

    def __init__(self, window: float) -> None:
        self.window = window
        self._heap: list[tuple[float, int, T]] = []
        self._seq = 0
        self._latest = -math.inf
        self.released_t = -math.inf
        """Time of the last item released (``-inf`` before the first)."""

    def push(self, t: float, item: T) -> bool:
        """Hold ``item`` stamped ``t`` (seconds); False if it is too late to be ordered."""
        if t < self.released_t:
            return False
        heapq.heappush(self._heap, (t, self._seq, item))
        self._seq += 1
        self._latest = max(self._latest, t)
        return True

    def pop_ready(self) -> Iterator[tuple[float, T]]:
        """Release, in time order, the items at least ``window`` older than the latest."""
        while self._heap and self._heap[0][0] <= self._latest - self.window:
            t, _, item = heapq.heappop(self._heap)
            self.released_t = t
            yield t, item

    def drain(self) -> Iterator[tuple[float, T]]:
        """Release every item still held, in time order (at the end of the input)."""
        while self._heap:
            t, _, item = heapq.heappop(self._heap)
            self.released_t = t
            yield t, item


class _Reader(Protocol):
    stats: ImportStats

    def __iter__(self) -> Iterator[Record]: ...


def write_log(reader: _Reader, out: str | Path) -> ImportStats:
    """Write every record of an importer's reader to the log ``out`` (JSON Lines).

    Parameters
    ----------
    reader : CarmenReader or RosbagReader
        Any importer's reader (iterable of records with a ``stats``).
    out : str or Path
        The log to write (``.gz`` is gzipped); replaced if it exists.

    Returns
    -------
    ImportStats
        The reader's statistics, complete.
    """
    with LogWriter(out) as w:
        for rec in reader:
            w.write(rec)
    return reader.stats
