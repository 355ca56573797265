"""Segment maps from real data: scans with trusted poses, or a ROS map_server occupancy grid.

The Hough localizer matches what the robot sees against a map of straight segments; real
robots come with logs and occupancy grids instead. This module turns either into a map
file of the contract (segments of kind ``wall``):

1. **A grid.** From a log: every ``range_points`` record is taken to the ``field`` frame
   with the robot's trusted pose at its time (``ground_truth`` records, or ``odometry``
   when the odometry is itself corrected), interpolated between the two nearest poses, and
   its points are counted in cells of ``resolution`` metres (:func:`place_scans`,
   :func:`accumulate`). From a map_server YAML: the image's occupied cells, thresholded
   as map_server does (:func:`read_grid_yaml`).
2. **Segments from a log** (:func:`build_map`, ``method="grow"``, the default): seeded line
   growing on the hit grid with thresholds measured on the log
   (:func:`fusion.mapextract.grow_segments`), ends snapped onto corners, and the coverage
   of the result on the scans (:func:`fusion.mapcoverage.scan_coverage`).
2b. **Segments by Hough** (:func:`extract_segments`; a map_server grid, or
   ``method="hough"``), fully in numpy: each occupied cell (hit ``min_hits`` times) is
   the mean position of its hits, weighted by their number (:meth:`Grid.cell_points`; the
   cell's centre, weight 1, for an image), and votes in a Hough accumulator
   (``angle_step`` by one cell of distance); the strongest line's nearby cells are split
   into runs wherever a gap is wider than ``max_gap``; each long enough run is refitted by
   weighted total least squares on its cells within ``tolerance`` of it, accepted when at
   least ``min_fill`` of its length is covered, and its cells are removed (their votes
   subtracted). This repeats until no line has the votes of a ``min_length`` segment.
3. **Merging** (Hough; :func:`merge_collinear`): segments at most ``merge_angle`` apart in
   direction, within ``merge_distance`` of each other's line and separated by at most
   ``max_gap`` along it (or overlapping) become one, and is refitted to the weighted cells
   along it (:func:`refit_segments`); ends that stop short of (or overshoot) a corner by a
   cell or two are moved onto it (:func:`snap_corners`); then segments shorter than
   ``min_length`` are dropped; short faces between two walls at a corner (a recess's
   step) are added back (:func:`corner_steps`, ``step_length``).

Curved walls come out as chains of short chords, or not at all when the curve is too tight
for any chord of ``min_length`` to stay within ``tolerance``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

from fusion.errors import InputError
from fusion.geometry import transform_points, wrap_angle_array
from fusion.logio import read_records
from fusion.mapcoverage import DEFAULT_RELIABLE_RANGE, Coverage, scan_coverage
from fusion.mapextract import GrowParams, beam_step, grow_segments, hit_grid
from fusion.types import (
    FieldMap,
    FloatArray,
    GroundTruthRecord,
    OdometryRecord,
    RangePointsRecord,
    Record,
    Segment,
)
from fusion.yamlio import load_yaml, validate

__all__ = [
    "BuildResult",
    "ExtractParams",
    "Grid",
    "GridYaml",
    "PlacedScans",
    "accumulate",
    "build_map",
    "build_map_from_log",
    "corner_steps",
    "extract_segments",
    "grid_from_image",
    "import_grid",
    "merge_collinear",
    "place_scans",
    "read_grid_yaml",
    "read_image",
    "refit_segments",
    "save_preview",
    "scan_points",
    "segments_to_map",
    "snap_corners",
    "split_bent",
]


# --------------------------------------------------------------------------- parameters


@dataclass(frozen=True, slots=True)
class ExtractParams:
    """Parameters of the segment extraction (metres and degrees).

    Attributes
    ----------
    tolerance : float
        Half-width of a wall: cells farther than this from a line are not on it.
    max_gap : float
        A gap along a line wider than this (a door) splits it into two segments.
    min_length : float
        Shorter segments are dropped.
    min_fill : float
        Fraction of a segment's length that must be covered by occupied cells.
    angle_step : float
        Hough accumulator step, degrees (the fit refines the angle afterwards).
    merge_angle : float
        Segments at most this many degrees apart may be merged.
    merge_distance : float
        ... when each one's ends are within this of the other's line.
    max_lines : int
        Safety bound on the number of lines tried.
    max_bend : float
        A segment whose cells stray more than this (metres) from its line, averaged over a
        stretch of ``2 * tolerance`` or more, is split where two straight pieces fit best
        (:func:`split_bent`): a wall with a step or a bend, or two offset walls merged into
        one slanted segment. 0 (the default) turns the split off: measured on the real
        logs it did not help (docs/real-data.md, section 4).
    step_length : float
        Short pieces at least this long (metres; 0 turns it off) that join two segments at
        a corner are added (:func:`corner_steps`): the face of a recess or a pillar between
        two offset parallel walls, which the greedy extraction never finds (the walls on
        either side claim its cells). 0.15 by default: on the Intel log a 30-cm step
        between two corridor walls (its cells left after the walls' claims span about
        20 cm) was missing, and scans matched their line of it to a wall 60 cm away
        (docs/real-data.md, section 4, item 7).
    """

    tolerance: float = 0.06
    max_gap: float = 0.3
    min_length: float = 0.5
    min_fill: float = 0.7
    angle_step: float = 1.0
    merge_angle: float = 3.0
    merge_distance: float = 0.1
    max_lines: int = 4000
    max_bend: float = 0.0
    step_length: float = 0.15


@dataclass(frozen=True, slots=True, eq=False)
class Grid:
    """An occupancy grid in the ``field`` frame.

    Attributes
    ----------
    occupied : ndarray of bool, shape (H, W)
        Row ``i`` is the ``i``-th row from the bottom (``y`` grows with ``i``), column ``j``
        the ``j``-th from the left.
    resolution : float
        Cell side, metres.
    origin : tuple of float
        Pose ``(x, y, yaw)`` of the lower-left corner of cell ``(0, 0)`` in the ``field``
        frame (metres, radians): as map_server's ``origin``.
    counts : ndarray, shape (H, W)
        Hits per cell (a log) or occupancy in ``[0, 1]`` (an image); for the preview.
    centroids : ndarray, shape (H, W, 2), or None
        Mean position of the hits in each cell, grid frame (metres; a log only). The
        segments are fitted to these, weighted by the hits, rather than to the cell
        centres: a wall crossing a cell off its centre, or a wall whose hits spill into the
        next row of cells, would otherwise sit up to half a cell off (the hits, not the
        cells, are the measurement).
    """

    occupied: NDArray[np.bool_]
    resolution: float
    origin: tuple[float, float, float]
    counts: FloatArray
    centroids: FloatArray | None = None

    def cell_centres(self) -> FloatArray:
        """Centres of the occupied cells in the grid's own frame (metres), shape (N, 2).

        Cell ``(i, j)`` covers ``[j res, (j + 1) res) x [i res, (i + 1) res)``: its centre
        is ``((j + 0.5) res, (i + 0.5) res)``.
        """
        i, j = np.nonzero(self.occupied)
        return np.column_stack([(j + 0.5) * self.resolution, (i + 0.5) * self.resolution])

    def cell_points(self) -> tuple[FloatArray, FloatArray]:
        """The occupied cells as weighted points, grid frame: positions (N, 2), weights (N,).

        With hit centroids (a log): each cell's mean hit position, weighted by its hits.
        Without (an image): the cell centres, weight 1. Same order as :meth:`cell_centres`.
        """
        i, j = np.nonzero(self.occupied)
        if self.centroids is None:
            return self.cell_centres(), np.ones(len(i))
        return (np.asarray(self.centroids[i, j], dtype=np.float64),
                np.asarray(self.counts[i, j], dtype=np.float64))

    def extent(self) -> tuple[float, float, float, float]:
        """``(xmin, xmax, ymin, ymax)`` of the grid in the ``field`` frame (yaw ignored)."""
        h, w = self.occupied.shape
        x0, y0 = self.origin[0], self.origin[1]
        return (x0, x0 + w * self.resolution, y0, y0 + h * self.resolution)


@dataclass(frozen=True, slots=True, eq=False)
class BuildResult:
    """A map built from data, with what it was built from.

    Attributes
    ----------
    field_map : FieldMap
        The segments (kind ``wall``), ``field`` frame.
    grid : Grid
    trajectory : ndarray, shape (K, 3)
        The trusted robot poses the scans were placed with (``field`` frame; empty for a
        grid file).
    scans_used, scans_without_pose : int
        Scans placed in the grid, and scans skipped because no trusted pose was close
        enough in time.
    """

    field_map: FieldMap
    grid: Grid
    trajectory: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))
    scans_used: int = 0
    scans_without_pose: int = 0
    coverage: Coverage | None = None
    tolerance: float | None = None


# --------------------------------------------------------------------------- from a log


def scan_points(
    records: Iterable[Record],
    pose_source: Literal["ground_truth", "odometry"] = "ground_truth",
    max_range: float | None = None,
    max_pose_gap: float = 0.25,
) -> tuple[FloatArray, FloatArray, int, int]:
    """Place every scan of a log in the ``field`` frame with the trusted poses.

    Parameters
    ----------
    records : iterable of Record
        A log's records (any order of types; time order).
    pose_source : {"ground_truth", "odometry"}
        Which records hold the trusted robot poses (``field`` frame).
    max_range : float or None
        Points farther than this from the robot are left out (metres).
    max_pose_gap : float
        A scan is placed only if trusted poses exist within this many seconds on both
        sides of it (or one at exactly its time); the pose is interpolated linearly (the
        heading along the shorter arc).

    Returns
    -------
    points : ndarray, shape (N, 2)
        All placed points, ``field`` frame, metres.
    trajectory : ndarray, shape (K, 3)
        The trusted poses, ``field`` frame, in time order.
    used, skipped : int
        Scans placed, and scans with no trusted pose near enough in time.
    """
    placed = place_scans(records, pose_source, max_range, max_pose_gap)
    return placed.points, placed.trajectory, placed.used, placed.skipped


@dataclass(frozen=True, slots=True, eq=False)
class PlacedScans:
    """A log's scans in the ``field`` frame (see :func:`place_scans`).

    Attributes
    ----------
    points : ndarray, shape (N, 2)
        Every placed point, ``field`` frame, metres.
    ranges : ndarray, shape (N,)
        Each point's distance from the robot that saw it, metres.
    views : ndarray, shape (N, 2)
        Unit vectors from the robot to each point, ``field`` frame.
    scan_index : ndarray of int, shape (N,)
        Which placed scan (0, 1, ...) each point belongs to.
    beam_step : float
        The angle between neighbouring beams, radians, from the scans themselves
        (:func:`fusion.mapextract.beam_step`, the median over up to 50 scans).
    trajectory : ndarray, shape (K, 3)
        The trusted poses, ``field`` frame, in time order.
    used, skipped : int
        Scans placed, and scans with no trusted pose near enough in time.
    """

    points: FloatArray
    ranges: FloatArray
    views: FloatArray
    scan_index: NDArray[np.int64]
    beam_step: float
    trajectory: FloatArray
    used: int
    skipped: int


def place_scans(
    records: Iterable[Record],
    pose_source: Literal["ground_truth", "odometry"] = "ground_truth",
    max_range: float | None = None,
    max_pose_gap: float = 0.25,
) -> PlacedScans:
    """As :func:`scan_points`, with each point's range, its scan and the beam step."""
    scans: list[RangePointsRecord] = []
    pose_t: list[float] = []
    poses: list[list[float]] = []
    kind = GroundTruthRecord if pose_source == "ground_truth" else OdometryRecord
    for r in records:
        if isinstance(r, RangePointsRecord):
            scans.append(r)
        elif isinstance(r, kind):
            pose_t.append(r.t)
            poses.append(r.pose.to_list())
    T = np.asarray(pose_t, dtype=np.float64)
    P = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    order = np.argsort(T, kind="stable")
    T, P = T[order], P[order]
    chunks: list[FloatArray] = []
    ranges: list[FloatArray] = []
    views: list[FloatArray] = []
    steps: list[float] = []
    used = skipped = 0
    for s in scans:
        pose = _pose_at(T, P, s.t, max_pose_gap)
        if pose is None:
            skipped += 1
            continue
        pts = s.points
        dist = np.hypot(pts[:, 0], pts[:, 1]) if len(pts) else np.zeros(0)
        if max_range is not None and len(pts):
            keep = dist <= max_range
            pts, dist = pts[keep], dist[keep]
        if len(steps) < 50 and len(pts) > 10:
            steps.append(beam_step(np.arctan2(pts[:, 1], pts[:, 0])))
        field_pts = transform_points(pose, pts)
        chunks.append(field_pts)
        ranges.append(dist)
        views.append((field_pts - pose[None, 0:2]) / np.maximum(dist, 1e-9)[:, None])
        used += 1
    pts_all = np.vstack(chunks) if chunks else np.zeros((0, 2))
    r_all = np.concatenate(ranges) if ranges else np.zeros(0)
    v_all = np.vstack(views) if views else np.zeros((0, 2))
    idx = np.repeat(np.arange(len(chunks)), [len(c) for c in chunks]).astype(np.int64)
    step = float(np.median(steps)) if steps else math.radians(1.0)
    return PlacedScans(pts_all, r_all, v_all, idx, step, P, used, skipped)


def _pose_at(T: FloatArray, P: FloatArray, t: float, gap: float) -> FloatArray | None:
    """Trusted pose at time ``t`` (``field`` frame), shape (3,), or None."""
    if len(T) == 0:
        return None
    k = int(np.searchsorted(T, t))
    if k < len(T) and T[k] == t:
        return np.asarray(P[k], dtype=np.float64)
    if k == 0 or k == len(T):
        return None
    t0, t1 = T[k - 1], T[k]
    if t - t0 > gap or t1 - t > gap:
        return None
    a = (t - t0) / (t1 - t0)
    p0, p1 = P[k - 1], P[k]
    dth = float(wrap_angle_array(p1[2] - p0[2]))
    return np.array([p0[0] + a * (p1[0] - p0[0]), p0[1] + a * (p1[1] - p0[1]), p0[2] + a * dth])


def accumulate(points: FloatArray, resolution: float, min_hits: int, margin: float = 1.0) -> Grid:
    """Count points in square cells and threshold them.

    Parameters
    ----------
    points : ndarray, shape (N, 2)
        ``field`` frame, metres.
    resolution : float
        Cell side, metres.
    min_hits : int
        A cell with at least this many points is occupied.
    margin : float
        Empty border around the points, metres.

    Returns
    -------
    Grid
        Axis-aligned (yaw 0), its origin at the points' lower-left corner less ``margin``.
    """
    if len(points) == 0:
        empty = np.zeros((1, 1))
        return Grid(empty.astype(bool), resolution, (0.0, 0.0, 0.0), empty)
    lo = points.min(axis=0) - margin
    hi = points.max(axis=0) + margin
    w = math.ceil((hi[0] - lo[0]) / resolution)
    h = math.ceil((hi[1] - lo[1]) / resolution)
    local = points - lo  # grid frame: cell (i, j) spans [j res, (j+1) res) x [i res, ...)
    j = np.clip(np.floor(local[:, 0] / resolution).astype(np.int64), 0, w - 1)
    i = np.clip(np.floor(local[:, 1] / resolution).astype(np.int64), 0, h - 1)
    flat = i * w + j
    counts = np.bincount(flat, minlength=h * w).astype(np.float64)
    sx = np.bincount(flat, weights=local[:, 0], minlength=h * w)
    sy = np.bincount(flat, weights=local[:, 1], minlength=h * w)
    hit = counts > 0
    cx = (np.arange(w)[None, :] + 0.5) * resolution * np.ones((h, 1))
    cy = (np.arange(h)[:, None] + 0.5) * resolution * np.ones((1, w))
    cen = np.stack([cx, cy], axis=2).reshape(h * w, 2)
    cen[hit, 0] = sx[hit] / counts[hit]
    cen[hit, 1] = sy[hit] / counts[hit]
    counts2 = counts.reshape(h, w)
    return Grid(counts2 >= min_hits, resolution, (float(lo[0]), float(lo[1]), 0.0), counts2,
                cen.reshape(h, w, 2))


def build_map(
    records: Iterable[Record],
    *,
    name: str = "built from a log",
    resolution: float = 0.05,
    min_hits: int = 1,
    pose_source: Literal["ground_truth", "odometry"] = "ground_truth",
    max_range: float | None = None,
    params: ExtractParams | None = None,
    grow: GrowParams | None = None,
    method: Literal["grow", "hough"] = "grow",
    reliable_range: float = DEFAULT_RELIABLE_RANGE,
) -> BuildResult:
    """Build a segment map from a log's scans and trusted poses.

    Parameters
    ----------
    records : iterable of Record
        The log (for a file: ``fusion.logio.read_records(path)``).
    name : str
        The map's name.
    resolution, min_hits : float, int
        The grid (see :func:`accumulate`): cells hit at least ``min_hits`` times take part.
    pose_source, max_range
        See :func:`scan_points`.
    params : ExtractParams or None
        Parameters of the ``hough`` extraction.
    grow : GrowParams or None
        Parameters of the ``grow`` extraction (:mod:`fusion.mapextract`); its
        ``beam_step`` is replaced by the one measured on the scans.
    method : {"grow", "hough"}
        ``grow`` (default): seeded line growing on the hit grid, until no seed is left
        (:func:`fusion.mapextract.grow_segments`); ``hough``: the greedy Hough extraction
        of :func:`extract_segments`.
    reliable_range : float
        The coverage counts the points at most this far from the robot (metres).

    Returns
    -------
    BuildResult
        Segments in the ``field`` frame, with their coverage of the scans.

    Raises
    ------
    ValueError
        When no scan could be placed (the log has no scans, or no trusted poses).
    """
    placed = place_scans(records, pose_source, max_range)
    if placed.used == 0:
        raise ValueError(
            f"no scan could be placed: the log needs range_points and {pose_source} records "
            f"at the same times ({placed.skipped} scans had no {pose_source} pose near them)"
        )
    grid = accumulate(placed.points, resolution, min_hits)
    tol: float | None = None
    if method == "hough":
        segs = extract_segments(grid, params)
    else:
        gp = dataclasses.replace(grow or GrowParams(), beam_step=placed.beam_step)
        o = np.array(grid.origin[:2])
        keep = grid.counts[_cell_of(placed.points - o, grid)] >= min_hits
        hits = hit_grid(placed.points[keep] - o, placed.ranges[keep], placed.views[keep],
                        resolution, grid.occupied.shape)
        local, tol = grow_segments(hits, gp)
        local = snap_corners(local, tol + 2.0 * resolution)
        local = local[np.argsort(-np.hypot(local[:, 2] - local[:, 0],
                                           local[:, 3] - local[:, 1]), kind="stable")]
        segs = local + np.concatenate([o, o])[None, :]
    field_map = segments_to_map(segs, name)
    cov = scan_coverage(placed.points, placed.ranges, placed.scan_index,
                        np.column_stack([field_map.seg_start, field_map.seg_end]),
                        reliable_range)
    return BuildResult(field_map, grid, placed.trajectory, placed.used, placed.skipped,
                       cov, tol)


def _cell_of(local: FloatArray, grid: Grid) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Row and column of the cell holding each point (grid frame, metres)."""
    h, w = grid.occupied.shape
    res = grid.resolution
    i = np.clip(np.floor(local[:, 1] / res).astype(np.int64), 0, h - 1)
    j = np.clip(np.floor(local[:, 0] / res).astype(np.int64), 0, w - 1)
    return i, j


# --------------------------------------------------------------------------- extraction


def _votes(pts: FloatArray, cos: FloatArray, sin: FloatArray, rho0: float, res: float,
           n_rho: int) -> NDArray[np.int64]:
    """Hough votes of ``pts`` (N, 2): counts over (angle, distance) bins, flattened."""
    n_th = len(cos)
    out = np.zeros(n_th * n_rho, dtype=np.int64)
    for start in range(0, len(pts), 20000):
        p = pts[start:start + 20000]
        rho = p[:, :1] * cos[None, :] + p[:, 1:] * sin[None, :]
        ri = np.clip(((rho - rho0) / res).astype(np.int64), 0, n_rho - 1)
        idx = ri + (np.arange(n_th, dtype=np.int64) * n_rho)[None, :]
        out += np.bincount(idx.ravel(), minlength=n_th * n_rho)
    return out


def _tls(p: FloatArray, w: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
    """Weighted total least squares line of points (N, 2) with weights (N,) or None.

    Returns (the weighted centroid, a point on the line; its unit direction).
    """
    if w is None:
        w = np.ones(len(p))
    c = (w[:, None] * p).sum(axis=0) / w.sum()
    q = (p - c) * np.sqrt(w)[:, None]
    _, _, vt = np.linalg.svd(q, full_matrices=False)
    return c, vt[0]


def _runs(t: FloatArray, max_gap: float) -> list[tuple[int, int]]:
    """Index ranges ``[a, b)`` of sorted positions ``t`` split at gaps wider than max_gap."""
    if len(t) == 0:
        return []
    cuts = np.flatnonzero(np.diff(t) > max_gap) + 1
    bounds = np.concatenate([[0], cuts, [len(t)]])
    return [(int(bounds[k]), int(bounds[k + 1])) for k in range(len(bounds) - 1)]


def extract_segments(grid: Grid, params: ExtractParams | None = None) -> FloatArray:
    """Straight segments along the occupied cells of a grid.

    Parameters
    ----------
    grid : Grid
    params : ExtractParams or None

    Returns
    -------
    ndarray, shape (M, 4)
        ``[x0, y0, x1, y1]`` per segment, ``field`` frame, metres, merged and at least
        ``min_length`` long, longest first.
    """
    prm = params or ExtractParams()
    res = grid.resolution
    pts, wts = grid.cell_points()
    raw = _extract_local(pts, wts, res, prm)
    if len(raw) == 0:
        return np.zeros((0, 4))
    merged = merge_collinear(raw, prm.merge_angle, prm.merge_distance, prm.max_gap)
    merged = refit_segments(merged, pts, wts, prm.tolerance)
    if prm.max_bend > 0.0:
        merged = split_bent(merged, pts, wts, prm.tolerance, prm.max_bend, prm.min_length)
    merged = snap_corners(merged, prm.tolerance + 2.0 * res)
    length = np.hypot(merged[:, 2] - merged[:, 0], merged[:, 3] - merged[:, 1])
    merged = merged[length >= prm.min_length]
    if prm.step_length > 0.0:
        merged = corner_steps(merged, pts, wts, res, prm)
    merged = merged[np.argsort(-np.hypot(merged[:, 2] - merged[:, 0],
                                         merged[:, 3] - merged[:, 1]), kind="stable")]
    o = np.asarray(grid.origin, dtype=np.float64)
    a = transform_points(o, merged[:, 0:2])
    b = transform_points(o, merged[:, 2:4])
    return np.column_stack([a, b])


def corner_steps(segs: FloatArray, pts: FloatArray, wts: FloatArray, res: float,
                 prm: ExtractParams) -> FloatArray:
    """Add the short faces between walls that the greedy extraction leaves out.

    Two parallel walls a step apart (a recess, a pillar, a door frame) are joined by a face
    of a few cells that no segment takes: the walls on either side claim the cells within
    ``tolerance + res`` of them, and what is left is shorter than ``min_length``. A scan
    sees that face as a short line, and with no map segment for it the localizer matches
    it to the nearest parallel wall instead, which may be tens of centimetres away. Here
    the cells farther than ``tolerance`` from every segment are extracted again with
    ``step_length`` as the shortest length; each piece found is extended to the corners
    it stops short of (the segments it meets at more than 30 degrees, within
    ``tolerance + 2 res``, as :func:`snap_corners` does) and kept only when **both** of
    its ends reach a segment that way, and it is then at least ``step_length`` long.

    Parameters
    ----------
    segs : ndarray, shape (M, 4)
        ``[x0, y0, x1, y1]``, metres, the grid frame of ``pts``.
    pts, wts : ndarray, shapes (N, 2) and (N,)
        Cell points and their weights (hits), same frame.
    res : float
        Cell side, metres.
    prm : ExtractParams

    Returns
    -------
    ndarray, shape (M + K, 4)
        ``segs`` (unchanged) followed by the ``K`` pieces.
    """
    s = np.asarray(segs, dtype=np.float64).reshape(-1, 4)
    if len(s) < 2 or len(pts) == 0:
        return s
    explained = np.zeros(len(pts), dtype=bool)
    for k in range(len(s)):
        explained |= _band(s[k], pts, prm.tolerance, margin=res)[2]
    left = np.flatnonzero(~explained)
    if len(left) < 3:
        return s
    short = dataclasses.replace(prm, min_length=prm.step_length)
    cand = _extract_local(pts[left], wts[left], res, short)
    if len(cand) == 0:
        return s
    snap = prm.tolerance + 2.0 * res
    snapped = snap_corners(np.vstack([s, cand]), snap)[len(s):]
    length = np.hypot(snapped[:, 2] - snapped[:, 0], snapped[:, 3] - snapped[:, 1])
    keep = _ends_on_segments(snapped, s, snap).all(axis=1) & (length >= prm.step_length)
    return np.vstack([s, snapped[keep]])


def _ends_on_segments(cand: FloatArray, segs: FloatArray, snap: float) -> NDArray[np.bool_]:
    """For each candidate's two ends, whether it lies within ``snap`` / 4 of a segment that
    crosses the candidate at more than 30 degrees (shape (K, 2))."""
    a, b = segs[:, 0:2], segs[:, 2:4]
    v = b - a
    ln = np.hypot(v[:, 0], v[:, 1])
    u = v / ln[:, None]
    cu = cand[:, 2:4] - cand[:, 0:2]
    cu = cu / np.maximum(np.hypot(cu[:, 0], cu[:, 1]), 1e-12)[:, None]
    cross = np.abs(cu[:, None, 0] * u[None, :, 1] - cu[:, None, 1] * u[None, :, 0])
    out = np.zeros((len(cand), 2), dtype=bool)
    for e in range(2):
        p = cand[:, 2 * e:2 * e + 2]
        w = p[:, None, :] - a[None, :, :]
        t = np.einsum("jk,ijk->ij", u, w)
        d = np.abs(w[..., 0] * u[None, :, 1] - w[..., 1] * u[None, :, 0])
        on = (d <= 0.25 * snap) & (t >= -snap) & (t <= ln[None, :] + snap) & (cross > 0.5)
        out[:, e] = on.any(axis=1)
    return out


def _extract_local(pts: FloatArray, wts: FloatArray, res: float,
                   prm: ExtractParams) -> FloatArray:
    """The greedy Hough-and-fit loop on cell points ``pts`` (grid frame), weights ``wts``."""
    n = len(pts)
    if n < 2:
        return np.zeros((0, 4))
    thetas = np.arange(0.0, math.pi, math.radians(prm.angle_step))
    cos, sin = np.cos(thetas), np.sin(thetas)
    reach = float(np.hypot(*pts.max(axis=0))) + res
    rho0 = -reach
    n_rho = math.ceil(2 * reach / res) + 1
    acc = _votes(pts, cos, sin, rho0, res, n_rho)
    alive = np.ones(n, dtype=bool)
    min_votes = max(3, int(prm.min_length * prm.min_fill / res))
    band = prm.tolerance + res  # the coarse band around a Hough line
    out: list[list[float]] = []
    for _ in range(prm.max_lines):
        k = int(np.argmax(acc))
        if acc[k] < min_votes:
            break
        ti, ri = divmod(k, n_rho)
        normal = np.array([cos[ti], sin[ti]])
        rho = rho0 + (ri + 0.5) * res
        d = pts @ normal - rho
        cand = np.flatnonzero(alive & (np.abs(d) <= band))
        accepted = False
        if len(cand) >= min_votes:
            direction = np.array([-normal[1], normal[0]])
            tpos = pts[cand] @ direction
            order = np.argsort(tpos, kind="stable")
            cand, tpos = cand[order], tpos[order]
            for a, b in _runs(tpos, prm.max_gap):
                if tpos[b - 1] - tpos[a] < prm.min_length * prm.min_fill or b - a < min_votes:
                    continue
                seg, members = _fit_run(pts, wts, alive, cand[a:b], res, prm)
                if seg is None:
                    continue
                out.append(seg)
                removed = members[alive[members]]
                alive[removed] = False
                acc -= _votes(pts[removed], cos, sin, rho0, res, n_rho)
                accepted = True
        if not accepted:
            acc[k] = 0
    return np.asarray(out, dtype=np.float64).reshape(-1, 4)


def _fit_run(
    pts: FloatArray, wts: FloatArray, alive: NDArray[np.bool_], run: NDArray[np.int64],
    res: float, prm: ExtractParams,
) -> tuple[list[float] | None, NDArray[np.int64]]:
    """Refit one run of cells (weighted by their hits); returns the segment (or None) and
    the cells it claims."""
    c, u = _tls(pts[run], wts[run])
    for _ in range(2):
        t = (pts - c) @ u
        d = (pts - c) @ np.array([-u[1], u[0]])
        t_run = (pts[run] - c) @ u
        lo, hi = float(t_run.min()) - prm.max_gap, float(t_run.max()) + prm.max_gap
        near = np.flatnonzero(alive & (np.abs(d) <= prm.tolerance) & (t >= lo) & (t <= hi))
        if len(near) < 3:
            return None, run
        # keep the run of inliers that contains the original run's middle
        order = np.argsort(t[near], kind="stable")
        near = near[order]
        tn = t[near]
        mid = 0.5 * (float(t_run.min()) + float(t_run.max()))
        best = None
        for a, b in _runs(tn, prm.max_gap):
            if tn[a] - prm.max_gap <= mid <= tn[b - 1] + prm.max_gap and (
                best is None or b - a > best[1] - best[0]
            ):
                best = (a, b)
        if best is None:
            return None, run
        run = near[best[0]:best[1]]
        c, u = _tls(pts[run], wts[run])
    t = (pts[run] - c) @ u
    t0, t1 = float(t.min()), float(t.max())
    length = t1 - t0 + res  # cells cover half a cell beyond their centres
    covered = len(np.unique(np.floor(t / res))) * res
    if length < prm.min_length or covered < prm.min_fill * length:
        return None, run
    p0 = c + (t0 - 0.5 * res) * u
    p1 = c + (t1 + 0.5 * res) * u
    # claim the wall's thickness too: every live cell within the band along the segment
    tt = (pts - c) @ u
    dd = (pts - c) @ np.array([-u[1], u[0]])
    claim = np.flatnonzero(alive & (np.abs(dd) <= prm.tolerance + res) & (tt >= t0 - res)
                           & (tt <= t1 + res))
    return [float(p0[0]), float(p0[1]), float(p1[0]), float(p1[1])], claim


def refit_segments(segs: FloatArray, pts: FloatArray, wts: FloatArray,
                   tolerance: float) -> FloatArray:
    """Refit every segment's line to the weighted cell points along it; keep its extent.

    A merged segment runs along the length-weighted mean of its pieces, which can sit a
    centimetre or two off the hits. Each segment is refitted by weighted total least
    squares to the points within ``tolerance`` of it and between its ends, twice, the
    second time within ``tolerance / 2`` of the first fit (a thick wall or furniture
    beside it pulls less); its ends are projected onto the new line. A segment with fewer
    than 3 such points is kept as it is.

    Parameters
    ----------
    segs : ndarray, shape (M, 4)
        ``[x0, y0, x1, y1]``, metres, the grid frame of ``pts``.
    pts : ndarray, shape (N, 2)
        Cell points (hit centroids, or cell centres), same frame.
    wts : ndarray, shape (N,)
        Their weights (hits).
    tolerance : float
        Metres.

    Returns
    -------
    ndarray, shape (M, 4)
    """
    s = np.asarray(segs, dtype=np.float64).reshape(-1, 4).copy()
    for k in range(len(s)):
        a, b = s[k, 0:2], s[k, 2:4]
        c, u = 0.5 * (a + b), b - a
        half = 0.5 * float(np.hypot(u[0], u[1]))
        if half <= 0.0:
            continue
        u = u / (2.0 * half)
        ok = True
        for band in (tolerance, 0.5 * tolerance):
            t = (pts - c) @ u
            d = (pts - c) @ np.array([-u[1], u[0]])
            m = (np.abs(d) <= band) & (np.abs(t) <= half)
            if int(m.sum()) < 3:
                ok = False
                break
            c_new, u_new = _tls(pts[m], wts[m])
            if u_new @ u < 0:
                u_new = -u_new
            # the new line through c_new; recentre on the old middle's projection
            c = c_new + ((c - c_new) @ u_new) * u_new
            u = u_new
        if ok:
            s[k, 0:2] = c - half * u
            s[k, 2:4] = c + half * u
    return s


def _band(seg: FloatArray, pts: FloatArray, tolerance: float, margin: float = 0.0
          ) -> tuple[FloatArray, FloatArray, NDArray[np.bool_], FloatArray, FloatArray, float]:
    """Cells within ``tolerance`` of a segment ``[x0, y0, x1, y1]`` and between its ends
    (extended by ``margin`` metres at each): (their positions along it from its start,
    across it, the mask; its start, its unit direction; its length)."""
    a, b = seg[0:2], seg[2:4]
    v = b - a
    length = float(np.hypot(v[0], v[1]))
    u = v / length if length > 0.0 else np.array([1.0, 0.0])
    t = (pts - a) @ u
    d = (pts - a) @ np.array([-u[1], u[0]])
    m = (np.abs(d) <= tolerance) & (t >= -margin) & (t <= length + margin)
    return t[m], d[m], m, a, u, length


def _worst_stretch(t: FloatArray, d: FloatArray, w: FloatArray, length: float,
                   stretch: float) -> float:
    """Largest weighted mean of ``|d|`` over the stretches of ``stretch`` metres along ``t``
    (``d`` measured from the cells' own weighted line), metres."""
    n_bins = max(1, int(length / stretch))
    k = np.clip((t / length * n_bins).astype(np.int64), 0, n_bins - 1)
    sw = np.bincount(k, weights=w, minlength=n_bins)
    sd = np.bincount(k, weights=w * d, minlength=n_bins)
    have = sw > 0.0
    return float(np.max(np.abs(sd[have] / sw[have]), initial=0.0))


def split_bent(segs: FloatArray, pts: FloatArray, wts: FloatArray, tolerance: float,
               max_bend: float, min_length: float, depth: int = 3) -> FloatArray:
    """Split segments that are not straight along their cells into straight pieces.

    Merging collinear pieces (:func:`merge_collinear`) can join two walls a step apart
    (a recess, a pillar's face) or the two arms of a slightly bent wall into one segment
    that lies on neither: it crosses from one to the other a few degrees off both, and a
    scan's line along one arm is then matched to it a few degrees off. For each segment,
    the weighted cells within ``tolerance`` of it and between its ends are fitted by one
    line; when the weighted mean offset of the cells from that line over some stretch of
    ``2 * tolerance`` (or more) exceeds ``max_bend``, the segment is cut where two lines
    fit the cells best (the least weighted sum of squared residuals, each piece at least
    ``min_length / 2`` long), each piece is refitted to its own cells, and the pieces are
    checked again (``depth`` times at most). Pieces shorter than ``min_length`` are left
    to the caller's length filter.

    Parameters
    ----------
    segs : ndarray, shape (M, 4)
        ``[x0, y0, x1, y1]``, metres, the grid frame of ``pts``.
    pts : ndarray, shape (N, 2)
        Cell points (hit centroids, or cell centres), same frame.
    wts : ndarray, shape (N,)
        Their weights (hits).
    tolerance, max_bend, min_length : float
        Metres.
    depth : int
        Most splits of one segment in a row.

    Returns
    -------
    ndarray, shape (M', 4)
        ``M' >= M``: the straight segments as they were, the others replaced by pieces.
    """
    out: list[FloatArray] = []
    todo = [(np.asarray(r, dtype=np.float64), depth)
            for r in np.asarray(segs, dtype=np.float64).reshape(-1, 4)]
    stretch = 2.0 * tolerance
    while todo:
        seg, left = todo.pop()
        t, _, m, a, u, length = _band(seg, pts, tolerance)
        w = wts[m]
        if left <= 0 or len(t) < 6 or length < min_length:
            out.append(seg)
            continue
        c, uu = _tls(pts[m], w)
        off = (pts[m] - c) @ np.array([-uu[1], uu[0]])
        if _worst_stretch(t, off, w, length, stretch) <= max_bend:
            out.append(seg)
            continue
        order = np.argsort(t, kind="stable")
        ts, ps, ws = t[order], pts[m][order], w[order]
        cuts = np.arange(0.5 * min_length, length - 0.5 * min_length + 1e-9, 0.5 * stretch)
        best, best_cost = None, math.inf
        for cut in cuts:
            k = int(np.searchsorted(ts, cut))
            if k < 3 or len(ts) - k < 3:
                continue
            cost = _tls_cost(ps[:k], ws[:k]) + _tls_cost(ps[k:], ws[k:])
            if cost < best_cost:
                best, best_cost = float(cut), cost
        if best is None:
            out.append(seg)
            continue
        p_cut = a + best * u
        for piece in (np.concatenate([a, p_cut]), np.concatenate([p_cut, seg[2:4]])):
            fitted = refit_segments(piece[None, :], pts, wts, tolerance)[0]
            todo.append((fitted, left - 1))
    return np.asarray(out, dtype=np.float64).reshape(-1, 4)


def _tls_cost(p: FloatArray, w: FloatArray) -> float:
    """Weighted sum of squared distances of points (N, 2) to their weighted TLS line."""
    c = (w[:, None] * p).sum(axis=0) / w.sum()
    q = (p - c) * np.sqrt(w)[:, None]
    s = np.linalg.svd(q, compute_uv=False)
    return float(s[-1] ** 2)


def merge_collinear(
    segs: FloatArray, merge_angle: float, merge_distance: float, max_gap: float
) -> FloatArray:
    """Merge segments that continue or overlap one another on (nearly) the same line.

    Parameters
    ----------
    segs : ndarray, shape (M, 4)
        ``[x0, y0, x1, y1]``, metres, any frame.
    merge_angle : float
        Degrees.
    merge_distance, max_gap : float
        Metres (see :class:`ExtractParams`).

    Returns
    -------
    ndarray, shape (M', 4)
        ``M' <= M``; a merged segment runs along the length-weighted mean direction,
        through the length-weighted centre, between the extreme projections of the ends.
    """
    s = np.asarray(segs, dtype=np.float64).reshape(-1, 4).copy()
    tan = math.radians(merge_angle)
    while len(s) > 1:
        a, b = s[:, 0:2], s[:, 2:4]
        v = b - a
        ln = np.hypot(v[:, 0], v[:, 1])
        u = v / ln[:, None]
        ang = np.arctan2(u[:, 1], u[:, 0])
        dang = np.abs(np.mod(ang[:, None] - ang[None, :] + math.pi / 2, math.pi) - math.pi / 2)
        nrm = np.column_stack([-u[:, 1], u[:, 0]])
        # distance of j's ends to i's line, and the gap along i's direction
        da = np.abs(np.einsum("ik,ijk->ij", nrm, a[None, :, :] - a[:, None, :]))
        db = np.abs(np.einsum("ik,ijk->ij", nrm, b[None, :, :] - a[:, None, :]))
        ta = np.einsum("ik,ijk->ij", u, a[None, :, :] - a[:, None, :])
        tb = np.einsum("ik,ijk->ij", u, b[None, :, :] - a[:, None, :])
        jlo, jhi = np.minimum(ta, tb), np.maximum(ta, tb)
        gap = np.maximum(jlo - ln[:, None], -jhi)  # > 0: apart along the line
        ok = (dang <= tan) & (np.maximum(da, db) <= merge_distance) & (gap <= max_gap)
        ok = ok & ok.T
        np.fill_diagonal(ok, False)
        if not ok.any():
            break
        i, j = np.argwhere(ok)[0]
        ui, uj = u[i], u[j] if u[i] @ u[j] >= 0 else -u[j]
        d = ln[i] * ui + ln[j] * uj
        d /= np.hypot(d[0], d[1])
        centre = (ln[i] * (a[i] + b[i]) / 2 + ln[j] * (a[j] + b[j]) / 2) / (ln[i] + ln[j])
        ends = np.vstack([a[i], b[i], a[j], b[j]])
        t = (ends - centre) @ d
        new = np.concatenate([centre + t.min() * d, centre + t.max() * d])
        keep = np.ones(len(s), dtype=bool)
        keep[[i, j]] = False
        s = np.vstack([s[keep], new])
    return s


def snap_corners(segs: FloatArray, snap: float) -> FloatArray:
    """Move segment ends to the corners they stop short of (or overshoot).

    An end moves to the intersection of its line with another segment's line when the two
    cross at more than 30 degrees, the intersection is within ``snap`` metres of the end,
    and within ``snap`` of the other segment. The extraction leaves ends a cell or two off
    a corner (the first wall found claims the corner's cells); this puts them back.

    Parameters
    ----------
    segs : ndarray, shape (M, 4)
        ``[x0, y0, x1, y1]``, metres.
    snap : float
        Metres.

    Returns
    -------
    ndarray, shape (M, 4)
    """
    s = np.asarray(segs, dtype=np.float64).reshape(-1, 4).copy()
    m = len(s)
    if m < 2:
        return s
    a, b = s[:, 0:2].copy(), s[:, 2:4].copy()
    v = b - a
    ln = np.hypot(v[:, 0], v[:, 1])
    u = v / ln[:, None]
    cross = u[:, None, 0] * u[None, :, 1] - u[:, None, 1] * u[None, :, 0]  # sin of angle
    ok_pair = np.abs(cross) > 0.5
    np.fill_diagonal(ok_pair, False)
    w = a[None, :, :] - a[:, None, :]  # a_j - a_i
    with np.errstate(divide="ignore", invalid="ignore"):
        ti = (w[..., 0] * u[None, :, 1] - w[..., 1] * u[None, :, 0]) / cross  # along i
        tj = (w[..., 0] * u[:, None, 1] - w[..., 1] * u[:, None, 0]) / cross  # along j
    for end, t_end in ((0, 0.0), (1, None)):
        t_target = np.zeros(m) if t_end is not None else ln
        dist_i = np.abs(ti - t_target[:, None])
        out_j = np.maximum(np.maximum(-tj, tj - ln[None, :]), 0.0)
        cand = ok_pair & (dist_i <= snap) & (out_j <= snap)
        cand &= np.isfinite(ti)
        score = np.where(cand, dist_i, np.inf)
        best = np.argmin(score, axis=1)
        has = np.isfinite(score[np.arange(m), best])
        t_new = np.where(has, ti[np.arange(m), best], 0.0)  # no NaN where nothing snaps
        pt = a + t_new[:, None] * u
        if end == 0:
            s[has, 0:2] = pt[has]
        else:
            s[has, 2:4] = pt[has]
    return s


def segments_to_map(segs: FloatArray, name: str) -> FieldMap:
    """A :class:`FieldMap` of ``wall`` segments ``w001, w002, ...`` from ``[x0, y0, x1, y1]`` rows.

    Coordinates are rounded to the millimetre (``field`` frame, metres).
    """
    out = [
        Segment(f"w{k + 1:03d}", "wall", (round(float(r[0]), 3), round(float(r[1]), 3)),
                (round(float(r[2]), 3), round(float(r[3]), 3)))
        for k, r in enumerate(segs)
    ]
    return FieldMap(name=name, segments=tuple(s for s in out if s.length > 0.0))


# --------------------------------------------------------------------------- map_server grids


class GridYaml(BaseModel):
    """A ROS map_server map YAML (``map_server``/``nav2_map_server`` format).

    ``image`` is relative to the YAML's folder; ``origin`` is the pose ``(x, y, yaw)`` of
    the lower-left pixel's corner; a pixel's occupancy is ``(255 - v) / 255``
    (``v / 255`` with ``negate: 1``), occupied above ``occupied_thresh``. ``mode: raw``
    takes ``v`` as a percentage (0..100) instead.
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    image: str
    resolution: Annotated[float, Field(gt=0.0)]
    origin: Annotated[list[float], Field(min_length=3, max_length=3)]
    occupied_thresh: Annotated[float, Field(ge=0.0, le=1.0)]
    free_thresh: Annotated[float, Field(ge=0.0, le=1.0)]
    negate: Literal[0, 1]
    mode: Literal["trinary", "scale", "raw"] = "trinary"


def read_grid_yaml(path: str | Path) -> tuple[GridYaml, Path]:
    """Read and check a map_server YAML; returns it and the image's resolved path.

    Raises
    ------
    InputError
        For a missing or unknown key, a wrong value (``file:line:col: key: message``), or an
        image that does not exist.
    """
    doc = load_yaml(path)
    model = validate(doc, GridYaml)
    image = Path(model.image)
    if not image.is_absolute():
        image = Path(path).parent / image
    if not image.is_file():
        line, col = doc.where(["image"])
        raise InputError.single(str(path), line, col, "image", f"no such image file: {image}")
    return model, image


def read_image(path: Path) -> FloatArray:
    """Grey levels ``0..255`` of a PGM (P2/P5, 8 or 16 bit) or PNG image, shape (H, W).

    Row 0 is the top of the image. Colour images are averaged over R, G, B (as map_server
    does); an alpha channel is ignored.
    """
    data = path.read_bytes()
    if data[:2] in (b"P5", b"P2"):
        return _read_pgm(data, str(path))
    import matplotlib.image as mpimg

    img = np.asarray(mpimg.imread(str(path)), dtype=np.float64)
    if img.ndim == 3:
        img = img[:, :, :3].mean(axis=2)
    if img.max(initial=0.0) <= 1.0:
        img = img * 255.0
    return img


def _read_pgm(data: bytes, name: str) -> FloatArray:
    """Parse a PGM: magic, width, height, maxval (comments allowed), then the pixels."""
    fields: list[bytes] = []
    pos = 2
    while len(fields) < 3:
        while pos < len(data) and data[pos:pos + 1].isspace():
            pos += 1
        if data[pos:pos + 1] == b"#":
            while pos < len(data) and data[pos:pos + 1] not in (b"\n", b"\r"):
                pos += 1
            continue
        start = pos
        while pos < len(data) and not data[pos:pos + 1].isspace():
            pos += 1
        if start == pos:
            raise InputError.single(name, 0, 0, "(file)", "truncated PGM header")
        fields.append(data[start:pos])
    try:
        w, h, maxval = (int(f) for f in fields)
    except ValueError:
        raise InputError.single(name, 0, 0, "(file)", "bad PGM header") from None
    pos += 1  # the single whitespace after maxval
    if data[:2] == b"P2":
        vals = np.array(data[pos:].split(), dtype=np.float64)
    else:
        dtype = np.dtype(">u2") if maxval > 255 else np.dtype(np.uint8)
        vals = np.frombuffer(data, dtype=dtype, count=w * h, offset=pos).astype(np.float64) \
            if len(data) - pos >= w * h * dtype.itemsize else np.zeros(0)
    if len(vals) < w * h:
        raise InputError.single(name, 0, 0, "(file)",
                                f"PGM holds fewer than {w} x {h} pixels")
    return vals[: w * h].reshape(h, w) * (255.0 / maxval)


def grid_from_image(values: FloatArray, spec: GridYaml) -> Grid:
    """The occupancy grid of an image (grey levels, row 0 at the top) per map_server rules."""
    v = np.flipud(values)  # row 0 at the bottom
    if spec.mode == "raw":
        occ = v / 100.0
        occupied = (v <= 100.0) & (occ > spec.occupied_thresh)
    else:
        occ = v / 255.0 if spec.negate else (255.0 - v) / 255.0
        occupied = occ > spec.occupied_thresh
    o = spec.origin
    return Grid(occupied, spec.resolution, (o[0], o[1], o[2]), occ)


def import_grid(path: str | Path, params: ExtractParams | None = None,
                name: str | None = None) -> BuildResult:
    """Segment map from a map_server YAML and its image; segments in the ``field`` frame.

    Raises
    ------
    InputError
        As :func:`read_grid_yaml`, and for an unreadable image.
    """
    spec, image = read_grid_yaml(path)
    grid = grid_from_image(read_image(image), spec)
    segs = extract_segments(grid, params)
    return BuildResult(segments_to_map(segs, name or f"imported from {Path(path).name}"), grid)


# --------------------------------------------------------------------------- preview


def save_preview(result: BuildResult, path: str | Path, title: str | None = None,
                 trajectory: FloatArray | None = None, dpi: int = 110) -> None:
    """Write a PNG of the segments (red) over the grid (grey), with the trajectory (blue).

    Parameters
    ----------
    result : BuildResult
    path : str or Path
        The PNG to write.
    title : str or None
    trajectory : ndarray, shape (K, 3), or None
        Poses to draw (``field`` frame); default: ``result.trajectory``.
    dpi : int
        Resolution of the 10-inch-wide figure.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g = result.grid
    traj = result.trajectory if trajectory is None else trajectory
    x0, x1, y0, y1 = g.extent()
    aspect = (y1 - y0) / max(x1 - x0, 1e-9)
    fig, ax = plt.subplots(figsize=(10, max(3.0, min(14.0, 10 * aspect))), dpi=dpi)
    shown = np.log1p(g.counts) if g.counts.max(initial=0.0) > 1.0 else g.counts
    ax.imshow(shown, origin="lower", extent=(x0, x1, y0, y1), cmap="Greys",
              interpolation="nearest", alpha=0.8)
    if len(traj):
        ax.plot(traj[:, 0], traj[:, 1], "-", color="tab:blue", lw=0.8, label="trajectory")
    fm = result.field_map
    for k in range(len(fm.segments)):
        s, e = fm.seg_start[k], fm.seg_end[k]
        ax.plot([s[0], e[0]], [s[1], e[1]], "-", color="tab:red", lw=1.4,
                label="segments" if k == 0 else None)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    cov = result.coverage
    ax.set_title(title or f"{fm.name}: {len(fm.segments)} segments" + (
        "" if cov is None else f", coverage {100.0 * cov.fraction:.1f} %"))
    if len(traj) or len(fm.segments):
        ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(str(path))
    plt.close(fig)


def build_map_from_log(path: str | Path, **kwargs: Any) -> BuildResult:
    """:func:`build_map` on the records of the log file ``path`` (JSON Lines, or ``.gz``).

    Keyword arguments are those of :func:`build_map`. Bad log lines are skipped (as
    :func:`fusion.logio.read_records` does).

    Raises
    ------
    InputError
        When the log is missing or unreadable, or no scan could be placed.
    """
    try:
        return build_map(read_records(path), **kwargs)
    except ValueError as exc:
        raise InputError.single(str(path), 0, 0, "(file)", str(exc)) from None
