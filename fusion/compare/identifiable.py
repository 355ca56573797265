"""Whether a log's data could tell the true pose after a displacement: the ceiling of a
recovery target.

A recovery target (a flagged crash found again within 0.5 s) asks more than any policy can
give when the views of that half second fit another pose as well as the true one: a view
of one field line, or of parallel ones, fits every pose along them. This module scores,
with the ground truth's own motion between the frames (better than any odometry), every
pose of a grid around the search region against the window's range points and
landmarks, and compares the best pose near the true one with the best one elsewhere.
A positive margin says that the data single out the true pose; a negative one that a pose
``rival`` away fits them better, whatever the policy.

The score of a pose is a sum over the window's records: each range-points frame adds the
mean over its points of ``log(exp(-d^2 / 2 s^2) + outlier)`` (``d`` a point's distance to
the nearest map segment, ``s`` growing with its range); each landmark observation adds the
same of its bearing and range errors to the best map landmark it may be. A frame counts
once, however many points it has: a camera's pitch error shifts all of them together.
It is a yardstick of what the data hold, not an estimator: the grid, the frame weights
and the noise figures are set to favour no policy (docs/compare.md, "Could the data tell").
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fusion.compare.metrics import Truth, match_truth
from fusion.geometry import (
    compose,
    relative,
    transform_points,
    transform_points_by,
    wrap_angle_array,
)
from fusion.types import (
    FieldMap,
    FloatArray,
    GroundTruthRecord,
    LandmarkObservation,
    LandmarksRecord,
    OdometryRecord,
    RangePointsRecord,
    Record,
)
from localizers.hough import SegmentField, segment_field
from localizers.landmarks import compatible

__all__ = ["Identifiability", "IdentifyParams", "View", "identifiability", "window_views"]


@dataclass(frozen=True, slots=True)
class IdentifyParams:
    """How the views are scored and where the poses are searched.

    Attributes
    ----------
    box_m, box_deg : float
        Half-widths of the searched region around its centre, metres and degrees
        (``None`` centre: the whole map, every heading).
    step_m, step_deg : float
        The grid's steps; the best pose away from the truth is refined on a grid four
        times finer around it, so a rival is not missed between the nodes.
    near_m, near_deg : float
        A pose within both of the truth counts as the truth (a recovery's coarse bounds).
    apart : float
        A rival is a pose farther than ``apart`` times ``near_m`` or ``near_deg`` from the
        truth: a pose just outside the bounds is the same place seen less sharply (the
        position along a line the views end on), not another one.
    refine : int
        The best rivals refined (the best of as many headings of the grid).
    prior_m, prior_deg : float
        With a centre: the search prior's standard deviations (how far a displacement
        odometry misses may take the robot), whose log density is part of a pose's score.
    min_margin : float
        The margin above which the data single out the truth: one frame's worth.
    sigma_m, sigma_rel : float
        A range point's noise: ``s = hypot(sigma_m, sigma_rel * range)``.
    outlier : float
        The floor of a point's likelihood (robots, clutter: a point the map does not
        explain costs at most ``-log(outlier)``).
    frame_points : int
        Points taken of a frame at most (evenly).
    bearing_deg, range_rel : float
        A landmark observation's noise: bearing, and range as a fraction of it.
    """

    box_m: float = 1.5
    box_deg: float = 60.0
    step_m: float = 0.1
    step_deg: float = 2.0
    near_m: float = 0.2
    near_deg: float = 10.0
    apart: float = 2.0
    refine: int = 5
    prior_m: float = 1.0
    prior_deg: float = 45.0
    min_margin: float = 1.0
    sigma_m: float = 0.04
    sigma_rel: float = 0.04
    outlier: float = 0.05
    frame_points: int = 20
    bearing_deg: float = 2.0
    range_rel: float = 0.1


@dataclass(frozen=True, slots=True)
class View:
    """One record of the window, with the true motion to the window's last time.

    Attributes
    ----------
    motion : ndarray, shape (3,)
        ``base(t_end)_T_base(t)``: the robot at the record's time in the robot frame at the
        window's end (metres, radians), from the ground truth.
    points : ndarray, shape (N, 2)
        Range points, robot frame at the record's time (N may be 0).
    landmarks : tuple of LandmarkObservation
    """

    motion: FloatArray
    points: FloatArray
    landmarks: tuple[LandmarkObservation, ...] = ()


@dataclass(frozen=True, slots=True)
class Identifiability:
    """What the window's data say about the true pose.

    Attributes
    ----------
    margin : float
        Score of the best pose near the truth minus that of the best pose elsewhere in the
        region (> 0: the data single out the truth).
    rival_m, rival_deg : float
        Where the best pose elsewhere is, from the truth (metres, degrees, signed).
    frames, observations : int
        Range-points frames and landmark observations in the window.
    identified : bool
        ``margin`` above the parameters' ``min_margin``: the data single out the truth.
    """

    margin: float
    rival_m: float
    rival_deg: float
    frames: int
    observations: int
    identified: bool


@dataclass(frozen=True, slots=True, eq=False)
class _Evidence:
    """A window's data as the score reads them.

    Attributes
    ----------
    segments : SegmentField
        The map's nearest-segment grid.
    points : ndarray, shape (N, 2)
        Every frame's (thinned) points, robot frame at the window's end.
    frame_of : ndarray of intp, shape (N,)
        Each point's frame; ``per_frame`` (shape (frames,)) its frame's point count.
    observations : list of LandmarkObservation
    obs_motion : ndarray, shape (n, 3)
        Each observation's ``base(t_end)_T_base(t)``.
    mask : ndarray of bool, shape (n, L)
        Which map landmarks each observation may be.
    landmarks : ndarray, shape (L, 2)
        The map's landmark positions.
    """

    segments: SegmentField
    points: FloatArray
    frame_of: NDArray[np.intp]
    per_frame: FloatArray
    observations: list[LandmarkObservation]
    obs_motion: FloatArray
    mask: NDArray[np.bool_]
    landmarks: FloatArray


def window_views(records: Sequence[Record], t0: float, t1: float
                 ) -> tuple[list[View], FloatArray | None, FloatArray | None]:
    """The range-points and landmark records stamped in ``[t0, t1]``, with their true
    motion to the last of them; that last record's true pose; and the search prior's
    centre then (the true pose just before ``t0`` moved with odometry to that time: what a
    policy knows when a displacement odometry misses begins). ``None`` poses: no record,
    or no ground truth around them."""
    truth = Truth.from_records(r for r in records if isinstance(r, GroundTruthRecord))
    odom = Truth.from_records(  # the same time series: odometry poses by time
        GroundTruthRecord(r.t, r.pose) for r in records if isinstance(r, OdometryRecord))
    data = [r for r in records if isinstance(r, RangePointsRecord | LandmarksRecord)
            and t0 <= r.t <= t1]
    if len(truth.t) == 0 or not data:
        return [], None, None

    def at(series: Truth, t: float) -> FloatArray:
        """The pose of the record nearest in time (as estimates meet the ground truth)."""
        pose: FloatArray = series.pose[int(match_truth(np.array([t]), series, math.inf)[0])]
        return pose

    t_end = max(r.t for r in data)
    end = at(truth, t_end)
    views = []
    for r in data:
        motion = relative(end, at(truth, r.t))
        if isinstance(r, RangePointsRecord):
            pts = np.asarray(r.points, dtype=np.float64).reshape(-1, 2)
            views.append(View(motion, pts[np.isfinite(pts).all(axis=1)]))
        else:
            views.append(View(motion, np.zeros((0, 2)), tuple(r.observations)))
    earlier = np.flatnonzero(truth.t < t0)
    t_before = float(truth.t[earlier[-1] if len(earlier) else 0])
    centre = None
    if len(odom.t):
        moved = relative(at(odom, t_before), at(odom, t_end))
        centre = compose(at(truth, t_before), moved)
    return views, end, centre


def identifiability(field_map: FieldMap, views: Sequence[View], truth: FloatArray,
                    centre: FloatArray | None, params: IdentifyParams) -> Identifiability:
    """Score every pose of the region against ``views`` and compare the truth's best with
    the best elsewhere.

    Parameters
    ----------
    field_map : FieldMap
    views : sequence of View
        The window's records (:func:`window_views`).
    truth : ndarray, shape (3,)
        The true pose at the window's end, ``field`` frame.
    centre : ndarray, shape (3,), or None
        The region's centre (the search prior's); None: the whole map, every heading.
    params : IdentifyParams

    Returns
    -------
    Identifiability
    """
    ev = _evidence(field_map, views, params)
    p = params
    if centre is None:
        lo = np.minimum(field_map.seg_start.min(axis=0), field_map.seg_end.min(axis=0))
        hi = np.maximum(field_map.seg_start.max(axis=0), field_map.seg_end.max(axis=0))
        xs = np.arange(lo[0], hi[0] + 1e-9, p.step_m)
        ys = np.arange(lo[1], hi[1] + 1e-9, p.step_m)
        ths = np.radians(np.arange(-180.0, 180.0, p.step_deg))
    else:
        span = np.arange(-p.box_m, p.box_m + 1e-9, p.step_m)
        xs, ys = centre[0] + span, centre[1] + span
        ths = centre[2] + np.radians(np.arange(-p.box_deg, p.box_deg + 1e-9, p.step_deg))
    gx, gy = (a.ravel() for a in np.meshgrid(xs, ys, indexing="ij"))

    def scored(poses: FloatArray) -> FloatArray:
        out = _score(poses, ev, p)
        if centre is not None:
            dxy = np.hypot(poses[:, 0] - centre[0], poses[:, 1] - centre[1]) / p.prior_m
            dth = wrap_angle_array(poses[:, 2] - centre[2]) / math.radians(p.prior_deg)
            out = out - 0.5 * (dxy**2 + dth**2)
        return out

    near_best = -np.inf
    rivals: list[tuple[float, FloatArray]] = []  # the best far pose of each heading
    for th in ths:
        poses = np.column_stack([gx, gy, np.full(len(gx), th)])
        s = scored(poses)
        near = _near(poses, truth, p, 1.0)
        if near.any():
            near_best = max(near_best, float(s[near].max()))
        far = np.where(_near(poses, truth, p, p.apart), -np.inf, s)
        k = int(np.argmax(far))
        rivals.append((float(far[k]), poses[k]))
    # the truth itself, and a finer grid around the best rivals: neither side loses by
    # falling between the nodes
    near_best = max(near_best, float(scored(truth[None, :])[0]))
    fine = np.array(np.meshgrid(*(np.linspace(-1.0, 1.0, 9) * d for d in (
        p.step_m, p.step_m, math.radians(p.step_deg))), indexing="ij")).reshape(3, -1).T
    far_best, far_at = -np.inf, truth
    for score, pose in sorted(rivals, key=lambda r: -r[0])[: p.refine]:
        cand = pose + fine
        s = scored(cand)
        s = np.where(_near(cand, truth, p, p.apart), -np.inf, s)
        k = int(np.argmax(s))
        for value, at in ((score, pose), (float(s[k]), cand[k])):
            if value > far_best:
                far_best, far_at = value, at
    d = far_at - truth
    return Identifiability(
        margin=near_best - far_best, rival_m=float(math.hypot(d[0], d[1])),
        rival_deg=float(math.degrees(wrap_angle_array(d[2]))), frames=len(ev.per_frame),
        observations=len(ev.observations), identified=near_best - far_best > p.min_margin)


def _near(poses: FloatArray, truth: FloatArray, p: IdentifyParams, times: float
          ) -> NDArray[np.bool_]:
    """Poses within ``times`` the near bounds of the truth."""
    d = np.hypot(poses[:, 0] - truth[0], poses[:, 1] - truth[1])
    a = np.abs(wrap_angle_array(poses[:, 2] - truth[2]))
    out: NDArray[np.bool_] = (d <= times * p.near_m) & (a <= math.radians(times * p.near_deg))
    return out


def _evidence(field_map: FieldMap, views: Sequence[View], p: IdentifyParams) -> _Evidence:
    """The window's points (each frame thinned to ``frame_points``, moved to the robot
    frame at the window's end) and landmark observations, with the map's grids."""
    parts, idx = [], []
    obs, motion = [], []
    for v in views:
        for o in v.landmarks:
            obs.append(o)
            motion.append(v.motion)
        if len(v.points) == 0:
            continue
        q = v.points[:: max(1, math.ceil(len(v.points) / p.frame_points))]
        parts.append(transform_points(v.motion, q))
        idx.append(np.full(len(q), len(parts) - 1, dtype=np.intp))
    frame_of = np.concatenate(idx) if idx else np.zeros(0, dtype=np.intp)
    mask = (compatible(obs, field_map) if obs
            else np.zeros((0, len(field_map.landmarks)), dtype=bool))
    return _Evidence(
        segments=segment_field(field_map.seg_start, field_map.seg_end, reach=1.0, res=0.05),
        points=np.vstack(parts) if parts else np.zeros((0, 2)), frame_of=frame_of,
        per_frame=np.bincount(frame_of, minlength=len(parts)).astype(np.float64),
        observations=obs, obs_motion=np.array(motion, dtype=np.float64).reshape(-1, 3),
        mask=mask, landmarks=field_map.lm_position)


def _score(poses: FloatArray, ev: _Evidence, p: IdentifyParams) -> FloatArray:
    """Score of each pose (P, 3) at the window's end: the frames' mean point terms plus the
    landmark observations' terms, shape (P,)."""
    total = np.zeros(len(poses))
    pts = ev.points
    if len(pts):
        x, y = transform_points_by(poses, pts)
        sig = np.hypot(p.sigma_m, p.sigma_rel * np.hypot(pts[:, 0], pts[:, 1]))
        term = np.log(np.exp(-0.5 * (ev.segments.distances(x, y) / sig) ** 2) + p.outlier)
        total += (term / ev.per_frame[ev.frame_of]).sum(axis=1)
    for k, o in enumerate(ev.observations):
        if not ev.mask[k].any():
            continue
        at = compose(poses, np.broadcast_to(ev.obs_motion[k], poses.shape))
        dx = ev.landmarks[ev.mask[k], 0][None, :] - at[:, 0][:, None]
        dy = ev.landmarks[ev.mask[k], 1][None, :] - at[:, 1][:, None]
        db = wrap_angle_array(np.arctan2(dy, dx) - at[:, 2][:, None] - o.bearing)
        e2 = (db / math.radians(p.bearing_deg)) ** 2
        if o.range is not None:
            e2 = e2 + ((np.hypot(dx, dy) - o.range) / max(p.range_rel * o.range, 0.02)) ** 2
        total += np.log(np.exp(-0.5 * e2).max(axis=1) + p.outlier)
    return total
