"""The tracking floor: the accuracy no policy can beat on a log with ground truth.

Between two records of its absolute sensors a policy has only the odometry to go on, and
the odometry's random error accumulates over that gap whatever the policy does: with a
laser at 5 Hz and the robot turning, a few tenths of a degree of heading. The floor is
what an oracle gets that knows the *true* pose at the cycle of every absolute sensor's
record (range points, landmarks, a compass reading, an image: each reveals the whole pose,
more than any of them measures) and, between them, dead-reckons with the log's own
odometry corrected for its systematic error as fitted on the ground truth of the whole
log (better than any online calibration). Its errors are the odometry's random error
since the last record and nothing else.

A policy's errors come on top of that, so a target below the floor is out of reach of
every policy on that log: the yardstick of a missed accuracy target, as
:mod:`fusion.compare.identifiable` is of a missed recovery. The floor is a bound for
odometry whose systematic error is the one the robot file describes (a translation scale,
a rotation scale and a heading drift per metre, :mod:`localizers.odometry_calib`); one of
another shape is left in the oracle's increments, and a policy that learnt it could beat
the floor by that much.

The result is a :class:`~fusion.compare.metrics.Trajectory` at the odometry's cycles,
scored like any policy's (:func:`~fusion.compare.metrics.error_series`,
:func:`~fusion.compare.metrics.error_stats`); :class:`FloorPlayback` replays it as a
policy, so that ``fusion compare --floor`` reports it beside the policies compared.
"""

from __future__ import annotations

from collections.abc import Sequence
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
from fusion.types import (
    Cycle,
    Estimate,
    EventRecord,
    FloatArray,
    GroundTruthRecord,
    Mode,
    OdometryRecord,
    Pose,
    Record,
)

__all__ = [
    "ABSOLUTE",
    "FloorParams",
    "FloorPlayback",
    "OdometryFit",
    "fit_odometry",
    "floor_stats",
    "tracking_floor",
]

ABSOLUTE: frozenset[str] = frozenset({"range_points", "landmarks", "compass", "image"})
"""The record types of the absolute sensors: each reveals the true pose to the oracle."""


@dataclass(frozen=True, slots=True)
class FloorParams:
    """How the oracle is built.

    Attributes
    ----------
    sensors : frozenset of str
        The record types at whose cycles the oracle takes the true pose.
    tolerance_s : float
        An odometry cycle's ground truth is the record nearest in time within this
        (:func:`~fusion.compare.metrics.match_truth`); a cycle without one is left out.
    """

    sensors: frozenset[str] = ABSOLUTE
    tolerance_s: float = 0.02


@dataclass(frozen=True, slots=True)
class OdometryFit:
    """The odometry's systematic error fitted on the ground truth, in the correction
    parameters of :mod:`localizers.odometry_calib`: ``true (dx, dy) = kt * measured (dx,
    dy)``, ``true dtheta = kr * measured dtheta + kd * measured dx``.

    Attributes
    ----------
    kt, kr, kd : float
        The least-squares fit over the log's increments (1, 1, 0 without motion).
    increments : int
        The increments fitted (those between two matched cycles with no event between).
    """

    kt: float
    kr: float
    kd: float
    increments: int


def fit_odometry(measured: FloatArray, true: FloatArray) -> OdometryFit:
    """The correction parameters that bring ``measured`` increments closest to ``true``
    ones, by least squares.

    Parameters
    ----------
    measured, true : ndarray, shape (N, 3)
        Increments ``(dx, dy, dtheta)``, each in the robot frame at its start (metres,
        radians).

    Returns
    -------
    OdometryFit
        ``kt`` over both translation components; ``kr``, ``kd`` over the rotations (a
        parameter the increments do not determine, as ``kd`` of a robot that never
        drives forward, keeps its neutral value).
    """
    n = len(measured)
    mxy, txy = measured[:, :2].ravel(), true[:, :2].ravel()
    den = float(mxy @ mxy)
    kt = float(mxy @ txy) / den if den > 0.0 else 1.0
    design = np.column_stack([measured[:, 2], measured[:, 0]])
    # solved for (kr - 1, kd): lstsq's minimum-norm solution leaves a parameter the
    # increments do not determine at its neutral value
    delta = (np.linalg.lstsq(design, true[:, 2] - measured[:, 2], rcond=None)[0] if n
             else np.zeros(2))
    return OdometryFit(kt, 1.0 + float(delta[0]), float(delta[1]), n)


def tracking_floor(records: Sequence[Record],
                   params: FloorParams = FloorParams()) -> tuple[Trajectory, OdometryFit]:
    """The oracle's estimates at the log's odometry cycles (module description).

    Parameters
    ----------
    records : sequence of Record
        A whole log, in file order, with ``ground_truth`` records.
    params : FloorParams

    Returns
    -------
    trajectory : Trajectory
        One pose a matched odometry cycle (``field`` frame; mode ``passive``, nothing
        applied, as :class:`FloorPlayback` writes them); empty without odometry or ground
        truth.
    fit : OdometryFit
        The systematic error the oracle corrected.
    """
    truth = Truth.from_records(r for r in records if isinstance(r, GroundTruthRecord))
    odo = [r for r in records if isinstance(r, OdometryRecord)]
    t = np.array([r.t for r in odo], dtype=np.float64)
    idx = match_truth(t, truth, params.tolerance_s)
    keep = idx >= 0
    t, idx = t[keep], idx[keep]
    measured_poses = np.array([r.pose.to_list() for r, k in zip(odo, keep, strict=True) if k],
                              dtype=np.float64).reshape(-1, 3)
    true_poses = truth.pose[idx]
    n = len(t)
    if n == 0:
        return _trajectory(t, np.zeros((0, 3))), OdometryFit(1.0, 1.0, 0.0, 0)
    measured = relative(measured_poses[:-1], measured_poses[1:]).reshape(-1, 3)
    true = relative(true_poses[:-1], true_poses[1:]).reshape(-1, 3)
    # an increment across a displacement (a crash, a kidnap) is not the odometry's error:
    # an event at t_e falls in the increment (t_k-1, t_k] whose end is the first pose the
    # displacement moved
    events = np.array(sorted(r.t for r in records if isinstance(r, EventRecord)))
    across = np.searchsorted(events, t[1:], side="right") > np.searchsorted(
        events, t[:-1], side="right")
    fit = fit_odometry(measured[~across], true[~across])
    corrected = np.column_stack([fit.kt * measured[:, 0], fit.kt * measured[:, 1],
                                 fit.kr * measured[:, 2] + fit.kd * measured[:, 0]])
    dead = _integrate(corrected)
    # the cycle that takes each sensor record: the first at or after its time
    sensed = np.array([r.t for r in records if r.type in params.sensors], dtype=np.float64)
    revealed = np.zeros(n, dtype=bool)
    revealed[0] = True
    at = np.searchsorted(t, sensed, side="left")
    revealed[at[at < n]] = True
    last = np.maximum.accumulate(np.where(revealed, np.arange(n), 0))
    pose = compose(true_poses[last], relative(dead[last], dead))
    return _trajectory(t, pose.reshape(-1, 3)), fit


def floor_stats(records: Sequence[Record], params: FloorParams = FloorParams(),
                thresholds: Thresholds | None = None) -> ErrorStats:
    """The floor's errors against the log's ground truth, as a policy's are scored
    (:func:`tracking_floor`, then :func:`~fusion.compare.metrics.error_series` and
    :func:`~fusion.compare.metrics.error_stats` with ``thresholds``, the metrics'
    defaults when None)."""
    thresholds = thresholds or Thresholds()
    traj, _ = tracking_floor(records, params)
    truth = Truth.from_records(r for r in records if isinstance(r, GroundTruthRecord))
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

    name = "floor"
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
