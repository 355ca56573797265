"""The tracking floor: the accuracy no policy reaches, on average, on a log with ground truth.

Between two records of its absolute sensors a policy has only the odometry to go on, and
the odometry's random error accumulates over that gap whatever the policy does: with a
laser at 5 Hz and the robot turning, about a tenth of a degree of heading. The floor is
what an oracle gets that knows the *true* pose at the cycle that takes each record of an
absolute sensor (range points, landmarks, a compass reading, an image: each reveals the
whole pose, more than any of them measures) or an ``initial_pose`` record, and, between
them, dead-reckons with the log's own odometry corrected for its systematic error as
fitted on the ground truth of the whole log (:func:`fusion.systematic.fit_systematic`,
the calibration's fit, which trims the increments a push spoilt). Its errors are the
odometry's random error since the last such record, and a displacement odometry missed,
until the next one.

A policy's errors come on top of that: under the odometry's model, a target below the
floor is out of reach of every policy on average (a run may still meet it by the luck of
its noise, by a few per cent of the RMSE); the yardstick of a missed accuracy target, as
:mod:`fusion.compare.identifiable` is of a missed recovery. It holds for odometry whose
systematic error has the robot file's shape and stays the same through the log (a
translation scale, a rotation scale and a heading drift per metre,
:mod:`localizers.odometry_calib`); an error of another shape, or one that changes, is left
in the oracle's increments, and a policy that learnt it could beat the floor by that
much. The worst error is not bounded by the floor's worst: one noisy run is not another.

The floor is built from the log's cycles (:func:`fusion.logio.read_cycles`: the replay's
own cycle rule) into a :class:`~fusion.compare.metrics.Trajectory` at the odometry's
cycles, scored like any policy's (:func:`floor_stats`); :class:`FloorPlayback` replays it
as a policy, so that ``fusion compare --floor`` reports it beside the policies compared.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from fusion.compare.metrics import (
    ErrorStats,
    Thresholds,
    Trajectory,
    Truth,
    error_series,
    error_stats,
    match_truth,
)
from fusion.geometry import compose, relative, wrap_angle_array
from fusion.records import KNOWN_TYPES
from fusion.systematic import fit_systematic
from fusion.types import (
    Cycle,
    Estimate,
    EventRecord,
    FloatArray,
    GroundTruthRecord,
    Mode,
    Pose,
)
from localizers.odometry_calib import correction_params

__all__ = [
    "FLOOR",
    "REVEALING",
    "FloorFit",
    "FloorParams",
    "FloorPlayback",
    "floor_stats",
    "tracking_floor",
]

FLOOR = "floor"
"""The floor's name as a policy (:class:`FloorPlayback`, ``fusion compare --floor``)."""

REVEALING: frozenset[str] = frozenset(
    {"range_points", "landmarks", "compass", "image", "initial_pose"})
"""The record types whose cycle reveals the true pose to the oracle: the absolute sensors',
and a pose given to the robot."""


_TOLERANCE_S = Thresholds().tolerance_s


@dataclass(frozen=True, slots=True)
class FloorParams:
    """How the oracle is built.

    Attributes
    ----------
    revealing : frozenset of str
        The record types at whose cycles the oracle takes the true pose (record types of
        the log format; others raise ``ValueError``).
    """

    revealing: frozenset[str] = REVEALING

    def __post_init__(self) -> None:
        unknown = sorted(set(self.revealing) - set(KNOWN_TYPES))
        if unknown:
            raise ValueError(f"FloorParams.revealing: not a record type: {', '.join(unknown)}"
                             f" (the log's types: {', '.join(KNOWN_TYPES)})")


@dataclass(frozen=True, slots=True)
class FloorFit:
    """The odometry's systematic error the oracle corrected, in the robot file's terms
    (``systematic:``; :mod:`localizers.odometry_calib`).

    Attributes
    ----------
    trans_scale, rot_scale, drift_per_m : float
        :func:`fusion.systematic.fit_systematic`'s, over the log's increments; 1, 1, 0
        (no correction) when fewer than three increments translate.
    increments : int
        The increments offered to the fit: between two cycles with ground truth and no
        ``event`` record in between (the fit trims the other pushes itself).
    """

    trans_scale: float
    rot_scale: float
    drift_per_m: float
    increments: int


def tracking_floor(cycles: Iterable[Cycle], params: FloorParams = FloorParams(),
                   events: Sequence[EventRecord] = (),
                   tolerance_s: float = _TOLERANCE_S) -> tuple[Trajectory, FloorFit]:
    """The oracle's estimates at a log's cycles (the module's description).

    Parameters
    ----------
    cycles : iterable of Cycle
        A whole log's, in order (:func:`fusion.logio.read_cycles`), with ``ground_truth``
        records among their records.
    params : FloorParams
    events : sequence of EventRecord
        Displacements besides the log's own ``event`` records (a sidecar's).
    tolerance_s : float
        A cycle's true pose is the ``ground_truth`` record nearest in time within this
        (:func:`~fusion.compare.metrics.match_truth`); a cycle without one is left out.

    Returns
    -------
    trajectory : Trajectory
        One pose a cycle with ground truth (``field`` frame; mode ``passive``, nothing
        applied, as :class:`FloorPlayback` writes them); empty when no cycle has one.
    fit : FloorFit
    """
    t_list: list[float] = []
    odo: list[tuple[float, float, float]] = []
    revealed_list: list[bool] = []
    truths: list[GroundTruthRecord] = []
    moved = [e.t for e in events]
    for cycle in cycles:
        p = cycle.odometry.pose
        t_list.append(cycle.t)
        odo.append((p.x, p.y, p.theta))
        seen = False
        for rec in (*cycle.late, *cycle.records):
            if isinstance(rec, GroundTruthRecord):
                truths.append(rec)
            elif isinstance(rec, EventRecord):
                moved.append(rec.t)
            seen = seen or rec.type in params.revealing
        revealed_list.append(seen)
    t = np.array(t_list, dtype=np.float64)
    truth = Truth.from_records(truths)
    idx = match_truth(t, truth, tolerance_s)
    keep = idx >= 0
    n = int(keep.sum())
    if n == 0:
        return _trajectory(t[:0], np.zeros((0, 3))), FloorFit(1.0, 1.0, 0.0, 0)
    t = t[keep]
    measured_poses = np.array(odo, dtype=np.float64).reshape(-1, 3)[keep]
    true_poses = truth.pose[idx[keep]]
    revealed = np.array(revealed_list, dtype=bool)[keep]
    measured = relative(measured_poses[:-1], measured_poses[1:]).reshape(-1, 3)
    true = relative(true_poses[:-1], true_poses[1:]).reshape(-1, 3)
    # an event at t_e displaced the increment (t_k-1, t_k] whose end is the first pose it
    # moved
    ev = np.sort(np.array(moved, dtype=np.float64))
    across = np.searchsorted(ev, t[1:], side="right") > np.searchsorted(ev, t[:-1],
                                                                         side="right")
    fit = _fit(measured[~across], true[~across])
    kt, kr, kd = correction_params(fit.trans_scale, fit.rot_scale, fit.drift_per_m)
    # the robot file's correction (localizers.odometry_calib), for every increment at once
    corrected = np.column_stack([kt * measured[:, 0], kt * measured[:, 1],
                                 kr * measured[:, 2] + kd * measured[:, 0]])
    dead = _integrate(corrected)
    # the latest revealing cycle at or before each (the first cycle until there is one)
    last = np.maximum.accumulate(np.where(revealed, np.arange(n), 0))
    pose = compose(true_poses[last], relative(dead[last], dead))
    return _trajectory(t, pose.reshape(-1, 3)), fit


def floor_stats(cycles: Iterable[Cycle], params: FloorParams = FloorParams(),
                thresholds: Thresholds | None = None) -> ErrorStats:
    """The floor's errors against the log's ground truth, as a policy's are scored
    (:func:`tracking_floor`, then :func:`~fusion.compare.metrics.error_series` and
    :func:`~fusion.compare.metrics.error_stats` with ``thresholds``, the metrics'
    defaults when None)."""
    thresholds = thresholds or Thresholds()
    cycles = list(cycles)
    traj, _ = tracking_floor(cycles, params, tolerance_s=thresholds.tolerance_s)
    truth = Truth.from_records(r for c in cycles for r in (*c.late, *c.records)
                               if isinstance(r, GroundTruthRecord))
    es = error_series(traj, truth, thresholds.tolerance_s)
    return error_stats(es.pos, es.head, thresholds)


class FloorPlayback:
    """The floor as a policy (:class:`fusion.replay.Policy`): each cycle's estimate is the
    oracle's pose at the cycle's odometry time, or at the latest cycle before it that the
    trajectory holds (a cycle without ground truth is not in it); zero covariance, mode
    ``passive``, nothing applied. For ``fusion compare --floor``.

    Parameters
    ----------
    trajectory : Trajectory
        :func:`tracking_floor`'s, of the log to be replayed; not empty.
    """

    name = FLOOR
    late_dropped = 0

    def __init__(self, trajectory: Trajectory) -> None:
        if len(trajectory) == 0:
            raise ValueError("FloorPlayback: an empty trajectory (a log without ground truth)")
        self._t = trajectory.t
        self._pose = trajectory.pose

    def reset(self) -> None:
        """Nothing to forget: the trajectory is the whole log's."""

    def step(self, cycle: Cycle) -> Estimate:
        t = cycle.odometry.t
        i = max(int(np.searchsorted(self._t, t, side="right")) - 1, 0)
        return Estimate(t, Pose.from_array(self._pose[i]), np.zeros((3, 3)), Mode.PASSIVE)


def _fit(measured: FloatArray, true: FloatArray) -> FloorFit:
    """:func:`fusion.systematic.fit_systematic` as a :class:`FloorFit`; no correction
    where it cannot fit."""
    s = fit_systematic(measured, true)[:3]
    if not np.all(np.isfinite(s)):
        return FloorFit(1.0, 1.0, 0.0, len(measured))
    return FloorFit(float(s[0]), float(s[1]), float(s[2]), len(measured))


def _integrate(increments: FloatArray) -> FloatArray:
    """The poses (N + 1, 3) reached from the origin by composing ``increments`` (N, 3) in
    turn: headings by a cumulative sum, positions by summing each increment turned by the
    heading it starts from (headings unwrapped)."""
    theta = np.concatenate([[0.0], np.cumsum(increments[:, 2])])
    c, s = np.cos(theta[:-1]), np.sin(theta[:-1])
    dx = c * increments[:, 0] - s * increments[:, 1]
    dy = s * increments[:, 0] + c * increments[:, 1]
    x = np.concatenate([[0.0], np.cumsum(dx)])
    y = np.concatenate([[0.0], np.cumsum(dy)])
    return np.column_stack([x, y, wrap_angle_array(theta)])


def _trajectory(t: FloatArray, pose: FloatArray) -> Trajectory:
    n = len(t)
    return Trajectory(t, pose, (Mode.PASSIVE.value,) * n, ((),) * n, ((),) * n)
