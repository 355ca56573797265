"""Which clock a CARMEN log's records take their times from, and the times themselves.

Every CARMEN line that carries data ends ``ipc_timestamp hostname logger_timestamp``:
two clocks. Logs written by other people's tools break them in several ways, so the
clocks are checked per log, on the data lines in file order, before any record is
written (:func:`assign_times`):

- a stamp that is not finite or not positive has no time (the corrected logs write 0;
  some write left-over memory: ``3.44361e-86``, ``-15572.7``);
- a stamp farther than the reorder window, two of its quanta and ten times the lines'
  median spacing from the median of the eleven stamps around it is an outlier;
- a stamp more than the reorder window earlier than one before it runs backwards;
- consecutive lines of one kind (odometry, laser) with equal stamps are ties: a clock
  printed with six significant digits (``1.13486e+09``) ties every line of a log.

A clock with at most 10 % of its lines (or two) timeless or outliers, at most 2 % (or
two) backwards, and one change at least is *usable*; with at most half its lines tied
also *fine*. The times are then

``logger`` (or ``ipc``)
    the first fine clock, logger first: each line its own stamp; lines without a usable
    stamp are placed between their neighbours by their position in the file.
``logger, interpolated`` (or ``ipc, ...``)
    a usable clock that ties: each change of the stamp marks the instant half-way
    between the two values; lines are spread evenly, in file order, between those
    instants (and extrapolated at the ends). Needs two changes at least.
``record order``
    no clock to go by: the lines are ``nominal_step`` apart in file order, further where
    a line's pose has moved from the previous line of its kind faster than
    ``nominal_speed`` (m/s) or ``nominal_turn`` (rad/s) allow (so that replayed
    odometry stays within a robot's speed limits); times start at 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fusion.geometry import angle_diff
from fusion.types import FloatArray

__all__ = ["ClockCheck", "TimeConfig", "Timing", "assign_times", "check_clock", "token_quantum"]


@dataclass(frozen=True, slots=True)
class TimeConfig:
    """The thresholds of the clock check and the record order's spacing.

    Attributes
    ----------
    window : float
        Seconds a line may be earlier than an earlier one and still be put back in order.
    max_bad : float
        Share of lines without a usable stamp (timeless or outliers) a usable clock allows.
    max_backwards : float
        Share of lines running backwards a usable clock allows.
    max_ties : float
        Share of tied consecutive same-kind lines a fine clock allows.
    nominal_step : float
        Seconds between lines in record order.
    nominal_speed, nominal_turn : float
        m/s and rad/s a line's pose may move from the previous line of its kind in record
        order before the lines are set further apart.
    """

    window: float = 2.0
    max_bad: float = 0.10
    max_backwards: float = 0.02
    max_ties: float = 0.5
    nominal_step: float = 0.1
    nominal_speed: float = 0.5
    nominal_turn: float = math.radians(90.0)


@dataclass(frozen=True, slots=True)
class ClockCheck:
    """What one clock looks like over a log's data lines.

    Attributes
    ----------
    name : str
        ``logger`` or ``ipc``.
    lines : int
        Data lines checked.
    timeless, outliers, backwards : int
        Lines without a time, far from their neighbours, running backwards.
    ties : float
        Share of consecutive same-kind lines with equal stamps (0 when there are none).
    changes : int
        Times the stamp changes between consecutive usable lines.
    resolution : float
        The coarsest quantum of the printed stamps, seconds (``1e4`` for
        ``1.13486e+09``).
    """

    name: str
    lines: int
    timeless: int
    outliers: int
    backwards: int
    ties: float
    changes: int
    resolution: float

    def usable(self, cfg: TimeConfig) -> bool:
        """Whether the clock orders the lines (see the module)."""
        n = self.lines
        return (self.timeless + self.outliers) <= max(2.0, cfg.max_bad * n) and \
            self.backwards <= max(2.0, cfg.max_backwards * n) and self.changes > 0

    def fine(self, cfg: TimeConfig) -> bool:
        """Whether the clock also tells the lines apart (see the module)."""
        return self.usable(cfg) and self.ties <= cfg.max_ties

    def describe(self) -> str:
        """One phrase: what is wrong with the clock, or that nothing is."""
        parts = []
        if self.timeless:
            parts.append(f"{self.timeless} without a time")
        if self.outliers:
            parts.append(f"{self.outliers} far from their neighbours")
        if self.backwards:
            parts.append(f"{self.backwards} running backwards")
        if self.ties > 0.0:
            parts.append(f"{self.ties:.0%} tied with the previous line of their kind")
        what = ", ".join(parts) or "in order"
        return (f"{self.name} stamps: {what} ({self.lines} lines, {self.changes} changes, "
                f"printed to {self.resolution:g} s)")


@dataclass(frozen=True, slots=True)
class Timing:
    """The times of a log's data lines.

    Attributes
    ----------
    source : str
        ``logger``, ``ipc``, ``logger, interpolated``, ``ipc, interpolated`` or
        ``record order``.
    times : ndarray, shape (n,)
        One time per data line, in file order (seconds).
    placed : int
        Lines whose own stamp was not used (given a time by their position).
    checks : tuple of ClockCheck
        The two clocks' checks (logger, ipc).
    warning : str or None
        One sentence saying what was done when the time is not the logger clock's.
    """

    source: str
    times: FloatArray
    placed: int
    checks: tuple[ClockCheck, ...]
    warning: str | None


def token_quantum(token: str) -> float:
    """The value of the last printed digit of a number as written (``'1.13486e+09'``: 1e4)."""
    t = token.strip().lower().lstrip("+-")
    mant, _, exp = t.partition("e")
    try:
        e = int(exp) if exp else 0
    except ValueError:
        return math.nan
    _, dot, frac = mant.partition(".")
    return 10.0 ** (e - (len(frac) if dot else 0))


def _usable_mask(
    s: FloatArray, cfg: TimeConfig, quantum: float
) -> tuple[NDArray[np.bool_], int, int]:
    """Lines with a time that is no outlier; and the counts of the timeless and outliers."""
    has = np.isfinite(s) & (s > 0.0)
    keep = has.copy()
    idx = np.flatnonzero(has)
    outliers = 0
    if len(idx) >= 3:
        v = s[idx]
        pad = np.pad(v, 5, mode="edge")
        med = np.median(np.lib.stride_tricks.sliding_window_view(pad, 11), axis=1)
        spacing = float(np.median(np.abs(np.diff(v))))
        far = np.abs(v - med) > cfg.window + 2.0 * quantum + 10.0 * spacing
        keep[idx[far]] = False
        outliers = int(np.count_nonzero(far))
    return keep, int(np.count_nonzero(~has)), outliers


def check_clock(
    name: str, stamps: FloatArray, kinds: NDArray[np.int64], quanta: FloatArray, cfg: TimeConfig
) -> tuple[ClockCheck, NDArray[np.bool_]]:
    """Check one clock over the data lines; also return which lines have a usable stamp.

    Parameters
    ----------
    name : str
    stamps : ndarray, shape (n,)
        The clock's stamp of each data line in file order (``nan`` when absent).
    kinds : ndarray of int, shape (n,)
        A kind per line (lines of one kind are compared for ties).
    quanta : ndarray, shape (n,)
        :func:`token_quantum` of each stamp as printed.
    cfg : TimeConfig
    """
    s = np.asarray(stamps, dtype=np.float64)
    q = np.asarray(quanta, dtype=np.float64)
    res = float(np.nanmax(q)) if np.any(np.isfinite(q)) else math.nan
    keep, timeless, outliers = _usable_mask(s, cfg, res if math.isfinite(res) else 0.0)
    v = s[keep]
    backwards = int(np.count_nonzero(v < np.maximum.accumulate(v) - cfg.window)) if len(v) else 0
    changes = int(np.count_nonzero(np.diff(v) != 0.0)) if len(v) > 1 else 0
    tied = 0
    pairs = 0
    kk = kinds[keep]
    for k in np.unique(kk):
        vk = v[kk == k]
        if len(vk) > 1:
            tied += int(np.count_nonzero(np.diff(vk) == 0.0))
            pairs += len(vk) - 1
    ties = tied / pairs if pairs else 0.0
    return ClockCheck(name, len(s), timeless, outliers, backwards, ties, changes, res), keep


def _interpolated(s: FloatArray, keep: NDArray[np.bool_]) -> FloatArray | None:
    """Times spread between the changes of a tied clock; None with fewer than two changes."""
    idx = np.flatnonzero(keep)
    v = np.maximum.accumulate(s[idx])
    ch = np.flatnonzero(np.diff(v) > 0.0)
    if len(ch) < 2:
        return None
    pos = 0.5 * (idx[ch] + idx[ch + 1])  # between the last line of a value and the next
    at = 0.5 * (v[ch] + v[ch + 1])
    n = len(s)
    x = np.arange(n, dtype=np.float64)
    t = np.interp(x, pos, at)
    lo = (at[1] - at[0]) / (pos[1] - pos[0])
    hi = (at[-1] - at[-2]) / (pos[-1] - pos[-2])
    t = np.where(x < pos[0], at[0] + (x - pos[0]) * lo, t)
    t = np.where(x > pos[-1], at[-1] + (x - pos[-1]) * hi, t)
    return np.asarray(t, dtype=np.float64)


def _record_order(kinds: NDArray[np.int64], poses: FloatArray, cfg: TimeConfig) -> FloatArray:
    n = len(kinds)
    t = np.zeros(n, dtype=np.float64)
    last: dict[int, int] = {}
    for i in range(n):  # one step per line: the lines' own order, not per point
        ti = t[i - 1] + cfg.nominal_step if i else 0.0
        k = int(kinds[i])
        j = last.get(k)
        if j is not None and np.all(np.isfinite(poses[i])) and np.all(np.isfinite(poses[j])):
            d = math.hypot(poses[i, 0] - poses[j, 0], poses[i, 1] - poses[j, 1])
            turn = abs(angle_diff(float(poses[i, 2]), float(poses[j, 2])))
            ti = max(ti, t[j] + max(d / cfg.nominal_speed, turn / cfg.nominal_turn))
        t[i] = ti
        last[k] = i
    return t


def assign_times(
    logger: FloatArray,
    ipc: FloatArray,
    quanta: tuple[FloatArray, FloatArray],
    kinds: NDArray[np.int64],
    poses: FloatArray,
    cfg: TimeConfig | None = None,
) -> Timing:
    """The time of every data line of a log, from the best clock it has (see the module).

    Parameters
    ----------
    logger, ipc : ndarray, shape (n,)
        The two stamps of each data line, in file order.
    quanta : (ndarray, ndarray)
        :func:`token_quantum` of the logger and ipc stamps as printed.
    kinds : ndarray of int, shape (n,)
        The kind of each line; lines of one kind are compared for ties and motion.
    poses : ndarray, shape (n, 3)
        Each line's pose (``nan`` when it has none), for the record order's spacing.
    cfg : TimeConfig, optional
    """
    cfg = cfg or TimeConfig()
    lg = np.asarray(logger, dtype=np.float64)
    ip = np.asarray(ipc, dtype=np.float64)
    c_lg, k_lg = check_clock("logger", lg, kinds, quanta[0], cfg)
    c_ip, k_ip = check_clock("ipc", ip, kinds, quanta[1], cfg)
    checks = (c_lg, c_ip)
    n = len(lg)
    for c, s, keep in ((c_lg, lg, k_lg), (c_ip, ip, k_ip)):
        if c.fine(cfg):
            idx = np.flatnonzero(keep)
            t = s.copy()
            if len(idx) < n:
                t[~keep] = np.interp(np.flatnonzero(~keep), idx, s[idx])
            warn = None
            if c.name != "logger":
                warn = f"{c_lg.describe()}: times taken from the ipc clock ({c.describe()})"
            return Timing(c.name, t, n - len(idx), checks, warn)
    for c, s, keep in ((c_lg, lg, k_lg), (c_ip, ip, k_ip)):
        if c.usable(cfg):
            t_i = _interpolated(s, keep)
            if t_i is not None:
                warn = (f"{c.describe()}: times spread evenly in file order between the "
                        f"{c.changes} changes of the {c.name} stamp")
                return Timing(f"{c.name}, interpolated", t_i, n, checks, warn)
    t = _record_order(kinds, poses, cfg)
    warn = (f"{c_lg.describe()}; {c_ip.describe()}: neither clock orders the records, so "
            f"their times are the record order, {cfg.nominal_step:g} s a line (more where "
            f"the pose moves faster than {cfg.nominal_speed:g} m/s or "
            f"{math.degrees(cfg.nominal_turn):g} deg/s)")
    return Timing("record order", t, n, checks, warn)
