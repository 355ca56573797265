"""Every comparison metric, from its definition, in one place.

The metrics of one policy on one log are computed from two things only: the estimates
file the replay wrote (:func:`read_trajectory`) and the log's ``ground_truth`` and
``event`` records (:func:`read_truth`), so anyone can recompute them from the files
(:func:`metrics_from_files`). docs/compare.md states every definition for users; the
docstrings here are the same definitions.

Conventions: poses are ``[x, y, theta]`` in the ``field`` frame (metres, radians).
Position error is the Euclidean distance between the estimated and the true position;
heading error is ``|wrap(theta_est - theta_true)|`` in ``[0, pi]``. Tables give positions
in metres and headings in degrees.
"""

from __future__ import annotations

import io
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np

from fusion.errors import reading
from fusion.geometry import wrap_angle_array
from fusion.logio import EstimateRow, read_estimates, read_records
from fusion.types import EventRecord, FloatArray, GroundTruthRecord

__all__ = [
    "DISPLACEMENT_KINDS",
    "RECOVERY_KINDS",
    "ErrorSeries",
    "ErrorStats",
    "Metrics",
    "Recovery",
    "Thresholds",
    "Trajectory",
    "Truth",
    "compute_metrics",
    "count_jumps",
    "count_wrong_fixes",
    "error_series",
    "error_stats",
    "match_truth",
    "metrics_from_files",
    "read_trajectory",
    "read_truth",
    "recovery_times",
    "trajectory_from_rows",
]

RECOVERY_KINDS: Final = ("crash", "kidnap")
"""Events after which a recovery time is measured."""

DISPLACEMENT_KINDS: Final = ("crash", "kidnap", "kick_restart")
"""Events that move the true pose without odometry seeing it: they end the recovery
window of the event before them and guard the wrong-fix count."""


@dataclass(frozen=True, slots=True)
class Thresholds:
    """The numbers in the metrics' definitions (metres, radians, seconds).

    Attributes
    ----------
    tolerance_s : float
        An estimate at ``t`` is matched to the ground-truth record nearest in time when it
        is at most this far; otherwise the estimate is *unmatched* and left out of every
        error metric.
    fine_m, fine_rad : float
        "Within 10 cm / 5 deg".
    coarse_m, coarse_rad : float
        "Within 20 cm / 10 deg"; also what "recovered" means.
    jump_m : float
        A jump is a change of estimated position between consecutive estimates larger
        than this.
    wrong_m, wrong_rad : float
        An estimate is *bad* when its position error exceeds ``wrong_m`` or its heading
        error exceeds ``wrong_rad`` (wrong fixes).
    recovery_hold_s : float
        Recovered means: within the coarse bounds and staying there this long.
    event_guard_s : float
        A fix less than this long after a displacement event is not counted as wrong.
    """

    tolerance_s: float = 0.02
    fine_m: float = 0.10
    fine_rad: float = math.radians(5.0)
    coarse_m: float = 0.20
    coarse_rad: float = math.radians(10.0)
    jump_m: float = 1.0
    wrong_m: float = 0.5
    wrong_rad: float = math.radians(20.0)
    recovery_hold_s: float = 1.0
    event_guard_s: float = 1.0


# --------------------------------------------------------------------------- inputs


@dataclass(frozen=True, slots=True, eq=False)
class Trajectory:
    """A policy's estimates, as arrays.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Cycle times, seconds, in file order.
    pose : ndarray, shape (N, 3)
        Estimated poses ``[x, y, theta]``, ``field`` frame.
    mode : tuple of str, length N
    applied, rules : tuple of tuple of str, length N
    """

    t: FloatArray
    pose: FloatArray
    mode: tuple[str, ...]
    applied: tuple[tuple[str, ...], ...]
    rules: tuple[tuple[str, ...], ...]

    def __len__(self) -> int:
        return len(self.t)


@dataclass(frozen=True, slots=True, eq=False)
class Truth:
    """The ground truth of a log.

    Attributes
    ----------
    t : ndarray, shape (M,)
        Times, seconds, sorted (stable: file order among equal times).
    pose : ndarray, shape (M, 3)
        True poses ``[x, y, theta]``, ``field`` frame.
    """

    t: FloatArray
    pose: FloatArray

    @classmethod
    def from_records(cls, records: Iterable[GroundTruthRecord]) -> Truth:
        """Sort ``ground_truth`` records by time (stably) into arrays."""
        recs = list(records)
        t = np.array([r.t for r in recs], dtype=np.float64)
        pose = np.array([r.pose.to_list() for r in recs], dtype=np.float64).reshape(-1, 3)
        order = np.argsort(t, kind="stable")
        return cls(t[order], pose[order])


def trajectory_from_rows(rows: Iterable[EstimateRow]) -> Trajectory:
    """Arrays of an estimates file's rows (see :func:`fusion.logio.read_estimates`)."""
    ts: list[float] = []
    poses: list[FloatArray] = []
    modes: list[str] = []
    applied: list[tuple[str, ...]] = []
    rules: list[tuple[str, ...]] = []
    for r in rows:
        ts.append(r.t)
        poses.append(r.pose)
        modes.append(r.mode)
        applied.append(r.applied)
        rules.append(r.rules)
    pose = np.array(poses, dtype=np.float64).reshape(-1, 3)
    return Trajectory(np.array(ts, dtype=np.float64), pose, tuple(modes), tuple(applied),
                      tuple(rules))


def read_trajectory(path: str | Path) -> Trajectory:
    """Read an estimates file (``field`` frame poses) into a :class:`Trajectory`.

    Raises
    ------
    InputError
        For a missing file or a bad line (``file:line:col: key: message``).
    """
    return trajectory_from_rows(read_estimates(path))


def read_truth(log: str | Path) -> tuple[Truth, list[EventRecord]]:
    """The ``ground_truth`` and ``event`` records of a log.

    Only the lines that mention ``ground_truth`` or ``event`` are parsed, by the log
    reader itself (:func:`fusion.logio.read_records`), so the result equals filtering all
    of the log's records by type, at a fraction of the cost. Bad lines are skipped.

    Returns
    -------
    truth : Truth
        Poses in the ``field`` frame.
    events : list of EventRecord
        In file order; empty while the log reader does not know ``event`` records.

    Raises
    ------
    InputError
        For a missing or unreadable log.
    """
    name = str(log)
    opener: Any
    if name.endswith(".gz"):
        import gzip

        opener = gzip.open
    else:
        opener = open
    with reading(name), opener(log, "rb") as f:
        data = b"".join(line for line in f if b"ground_truth" in line or b"event" in line)
    gts: list[GroundTruthRecord] = []
    events: list[EventRecord] = []
    stream = io.BytesIO(data)
    stream.name = name
    for rec in read_records(stream):
        if isinstance(rec, GroundTruthRecord):
            gts.append(rec)
        elif isinstance(rec, EventRecord):
            events.append(rec)
    return Truth.from_records(gts), events


# --------------------------------------------------------------------------- errors


def match_truth(t: FloatArray, truth: Truth, tolerance_s: float) -> np.ndarray[Any, Any]:
    """For each estimate time, the index of its ground-truth record, or -1.

    The match of ``t[i]`` is the ground-truth record nearest in time, when at most
    ``tolerance_s`` away; of two equally near, the earlier; of several with the same
    time, the first in the file.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Estimate times, seconds.
    truth : Truth
    tolerance_s : float

    Returns
    -------
    ndarray of int, shape (N,)
        Indices into ``truth.t`` / ``truth.pose``; -1 for an unmatched estimate.
    """
    n = len(t)
    if len(truth.t) == 0:
        return np.full(n, -1, dtype=np.int64)
    hi = np.searchsorted(truth.t, t, side="left")
    lo = np.clip(hi - 1, 0, len(truth.t) - 1)
    hi_c = np.clip(hi, 0, len(truth.t) - 1)
    d_lo = np.abs(t - truth.t[lo])
    d_hi = np.abs(truth.t[hi_c] - t)
    pick = np.where(d_hi < d_lo, hi_c, lo)
    # the first record of a group with equal times
    pick = np.searchsorted(truth.t, truth.t[pick], side="left")
    dist = np.abs(truth.t[pick] - t)
    return np.where(dist <= tolerance_s, pick, -1).astype(np.int64)


@dataclass(frozen=True, slots=True, eq=False)
class ErrorSeries:
    """Per-estimate errors against the ground truth.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Estimate times, seconds.
    matched : ndarray of bool, shape (N,)
        Whether the estimate has a ground-truth match.
    pos : ndarray, shape (N,)
        Position error, metres (NaN where unmatched).
    head : ndarray, shape (N,)
        Heading error ``|wrap(theta_est - theta_true)|``, radians in ``[0, pi]`` (NaN
        where unmatched).
    """

    t: FloatArray
    matched: np.ndarray[Any, np.dtype[np.bool_]]
    pos: FloatArray
    head: FloatArray


def error_series(traj: Trajectory, truth: Truth, tolerance_s: float) -> ErrorSeries:
    """Position and heading error of every estimate (see :class:`ErrorSeries`)."""
    idx = match_truth(traj.t, truth, tolerance_s)
    matched = idx >= 0
    pos = np.full(len(traj), np.nan)
    head = np.full(len(traj), np.nan)
    if np.any(matched):
        gt = truth.pose[idx[matched]]
        est = traj.pose[matched]
        pos[matched] = np.hypot(est[:, 0] - gt[:, 0], est[:, 1] - gt[:, 1])
        head[matched] = np.abs(wrap_angle_array(est[:, 2] - gt[:, 2]))
    return ErrorSeries(traj.t, matched, pos, head)


@dataclass(frozen=True, slots=True)
class ErrorStats:
    """Statistics of the errors of the matched estimates (None when there are none).

    RMSE is ``sqrt(mean(e^2))``; ``p95`` the 95th percentile (numpy's default linear
    interpolation); ``within_fine`` the fraction of matched estimates whose position error
    is at most ``fine_m`` *and* heading error at most ``fine_rad`` (at a constant cycle
    rate, the fraction of time); ``within_coarse`` likewise. Headings in degrees.
    """

    matched: int
    pos_rmse_m: float | None
    pos_p95_m: float | None
    pos_max_m: float | None
    head_rmse_deg: float | None
    head_p95_deg: float | None
    head_max_deg: float | None
    within_fine: float | None
    within_coarse: float | None


def error_stats(pos: FloatArray, head: FloatArray, th: Thresholds) -> ErrorStats:
    """:class:`ErrorStats` of the matched errors ``pos`` (m) and ``head`` (rad), shape (K,).

    NaN entries (unmatched estimates) are left out.
    """
    ok = np.isfinite(pos) & np.isfinite(head)
    p, h = pos[ok], head[ok]
    k = len(p)
    if k == 0:
        return ErrorStats(0, None, None, None, None, None, None, None, None)
    hd = np.degrees(h)
    return ErrorStats(
        matched=k,
        pos_rmse_m=float(np.sqrt(np.mean(p**2))),
        pos_p95_m=float(np.percentile(p, 95.0)),
        pos_max_m=float(np.max(p)),
        head_rmse_deg=float(np.sqrt(np.mean(hd**2))),
        head_p95_deg=float(np.percentile(hd, 95.0)),
        head_max_deg=float(np.max(hd)),
        within_fine=float(np.mean((p <= th.fine_m) & (h <= th.fine_rad))),
        within_coarse=float(np.mean((p <= th.coarse_m) & (h <= th.coarse_rad))),
    )


def count_jumps(pose: FloatArray, jump_m: float) -> int:
    """Number of consecutive estimate pairs (all estimates, file order) whose positions
    differ by more than ``jump_m`` metres. ``pose`` has shape (N, 3), ``field`` frame."""
    if len(pose) < 2:
        return 0
    step = np.hypot(np.diff(pose[:, 0]), np.diff(pose[:, 1]))
    return int(np.count_nonzero(step > jump_m))


def _displacements(events: Sequence[EventRecord]) -> FloatArray:
    return np.sort(np.array([e.t for e in events if e.kind in DISPLACEMENT_KINDS],
                            dtype=np.float64))


def count_wrong_fixes(
    traj: Trajectory, err: ErrorSeries, events: Sequence[EventRecord], th: Thresholds
) -> int:
    """Number of wrong fixes accepted.

    Estimate ``i`` (``i >= 1``) is a wrong fix when its ``applied`` is non-empty (a
    localizer changed the estimate), it and estimate ``i - 1`` are both matched,
    estimate ``i - 1`` was not bad and estimate ``i`` is bad (bad: position error above
    ``wrong_m`` or heading error above ``wrong_rad``), and no displacement event
    (:data:`DISPLACEMENT_KINDS`) happened in ``(t_i - event_guard_s, t_i]`` (then the
    truth moved, not the fix).
    """
    n = len(traj)
    if n < 2:
        return 0
    bad = (err.pos > th.wrong_m) | (err.head > th.wrong_rad)
    fixed = np.array([len(a) > 0 for a in traj.applied], dtype=bool)
    cand = fixed[1:] & err.matched[1:] & err.matched[:-1] & ~bad[:-1] & bad[1:]
    idx = np.nonzero(cand)[0] + 1
    disp = _displacements(events)
    count = 0
    for i in idx:  # few candidates: a loop over them, not over cycles
        ti = traj.t[i]
        lo = np.searchsorted(disp, ti - th.event_guard_s, side="right")
        hi = np.searchsorted(disp, ti, side="right")
        if hi <= lo:
            count += 1
    return count


@dataclass(frozen=True, slots=True)
class Recovery:
    """The recovery after one event.

    Attributes
    ----------
    t : float
        The event's time, seconds.
    kind : str
        ``crash`` or ``kidnap``.
    seconds : float or None
        Recovery time; None when the policy did not recover before the next displacement
        event or the end of the log.
    """

    t: float
    kind: str
    seconds: float | None


def recovery_times(
    err: ErrorSeries, events: Sequence[EventRecord], th: Thresholds
) -> list[Recovery]:
    """The recovery time after each crash or kidnap (:data:`RECOVERY_KINDS`).

    For an event at ``t_e``, the window is ``[t_e, t_next)`` with ``t_next`` the time of
    the next displacement event (:data:`DISPLACEMENT_KINDS`) after ``t_e``, or the end of
    the log. Over the matched estimates in the window, an estimate at ``t_r`` is *good*
    when its position error is at most ``coarse_m`` and its heading error at most
    ``coarse_rad``. The policy has recovered at the first good ``t_r`` that stays good
    for ``recovery_hold_s``: the next estimate in the window that is not good is at least
    ``recovery_hold_s`` later, or, when none is, the last estimate of the window is at
    least ``recovery_hold_s`` later. The recovery time is ``t_r - t_e`` (0 when the
    policy was right at once). Without such a ``t_r`` the policy did not recover (None).
    """
    disp = _displacements(events)
    out: list[Recovery] = []
    eps = 1e-9
    for ev in events:
        if ev.kind not in RECOVERY_KINDS:
            continue
        later = disp[disp > ev.t]
        t_next = float(later[0]) if len(later) else math.inf
        sel = err.matched & (err.t >= ev.t) & (err.t < t_next)
        t = err.t[sel]
        good = (err.pos[sel] <= th.coarse_m) & (err.head[sel] <= th.coarse_rad)
        seconds: float | None = None
        if len(t):
            # time of the next not-good estimate at or after each one (inf if none)
            bad_t = np.where(good, math.inf, t)
            next_bad = np.minimum.accumulate(bad_t[::-1])[::-1]
            lasts = np.where(np.isfinite(next_bad), next_bad - t, t[-1] - t)
            ok = good & (lasts >= th.recovery_hold_s - eps)
            hits = np.nonzero(ok)[0]
            if len(hits):
                seconds = float(t[hits[0]] - ev.t)
        out.append(Recovery(float(ev.t), ev.kind, seconds))
    return out


# --------------------------------------------------------------------------- all of them


@dataclass(frozen=True, slots=True)
class Metrics:
    """Every metric of one policy on one log (or pooled over logs, see
    :func:`fusion.compare.runner.summarize`).

    Attributes
    ----------
    cycles : int
        Estimates (control cycles).
    stats : ErrorStats
        RMSE, 95th percentile, maximum, fractions within bounds.
    jumps : int
        :func:`count_jumps` with ``jump_m``.
    wrong_fixes : int
        :func:`count_wrong_fixes`.
    recoveries : tuple of Recovery
        :func:`recovery_times`.
    cycles_per_s : float or None
        Replay speed (cycles over the replay's wall time); None when not replayed here.
    """

    cycles: int
    stats: ErrorStats
    jumps: int
    wrong_fixes: int
    recoveries: tuple[Recovery, ...] = field(default_factory=tuple)
    cycles_per_s: float | None = None

    @property
    def recovered(self) -> int:
        """Events recovered from."""
        return sum(1 for r in self.recoveries if r.seconds is not None)

    @property
    def not_recovered(self) -> int:
        """Events not recovered from."""
        return sum(1 for r in self.recoveries if r.seconds is None)

    @property
    def mean_recovery_s(self) -> float | None:
        """Mean recovery time of the events recovered from (None if none)."""
        s = [r.seconds for r in self.recoveries if r.seconds is not None]
        return float(np.mean(s)) if s else None

    def to_dict(self, include_timing: bool = True) -> dict[str, Any]:
        """JSON-ready flat form (with ``recoveries`` as a list of objects)."""
        st = self.stats
        d: dict[str, Any] = {
            "cycles": self.cycles,
            "matched": st.matched,
            "pos_rmse_m": st.pos_rmse_m,
            "pos_p95_m": st.pos_p95_m,
            "pos_max_m": st.pos_max_m,
            "head_rmse_deg": st.head_rmse_deg,
            "head_p95_deg": st.head_p95_deg,
            "head_max_deg": st.head_max_deg,
            "within_10cm_5deg": st.within_fine,
            "within_20cm_10deg": st.within_coarse,
            "jumps_over_1m": self.jumps,
            "wrong_fixes": self.wrong_fixes,
            "recovered": self.recovered,
            "not_recovered": self.not_recovered,
            "mean_recovery_s": self.mean_recovery_s,
            "recoveries": [{"t": r.t, "kind": r.kind, "seconds": r.seconds}
                           for r in self.recoveries],
        }
        if include_timing:
            d["cycles_per_s"] = self.cycles_per_s
        return d


def compute_metrics(
    traj: Trajectory,
    truth: Truth,
    events: Sequence[EventRecord] = (),
    th: Thresholds | None = None,
    cycles_per_s: float | None = None,
) -> Metrics:
    """All metrics of one trajectory against its ground truth and events."""
    th = th or Thresholds()
    err = error_series(traj, truth, th.tolerance_s)
    return Metrics(
        cycles=len(traj),
        stats=error_stats(err.pos, err.head, th),
        jumps=count_jumps(traj.pose, th.jump_m),
        wrong_fixes=count_wrong_fixes(traj, err, events, th),
        recoveries=tuple(recovery_times(err, events, th)),
        cycles_per_s=cycles_per_s,
    )


def metrics_from_files(
    estimates: str | Path,
    log: str | Path,
    events: Sequence[EventRecord] | None = None,
    th: Thresholds | None = None,
) -> Metrics:
    """Recompute the metrics from an estimates file and its log.

    ``events`` overrides the log's ``event`` records (e.g. from a sidecar file, see
    :mod:`fusion.compare.sidecar`); by default they come from the log.
    """
    truth, log_events = read_truth(log)
    return compute_metrics(read_trajectory(estimates), truth,
                           log_events if events is None else events, th)
