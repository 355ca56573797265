"""The map builder's entries: a segment map from a log (:func:`build_map`) or a map_server grid.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from fusion.errors import InputError
from fusion.logio import read_records
from fusion.mapbuild.coverage import DEFAULT_RELIABLE_RANGE, Coverage, scan_coverage
from fusion.mapbuild.fit import FitParams, fit_to_points, split_to_points
from fusion.mapbuild.grid import (
    Grid,
    _cell_of,
    accumulate,
    grid_from_image,
    read_grid_yaml,
    read_image,
)
from fusion.mapbuild.grow import GrowParams, grow_segments, hit_grid
from fusion.mapbuild.hough import ExtractParams, extract_segments
from fusion.mapbuild.scans import PlacedScans, place_scans
from fusion.mapbuild.seethrough import SeeThrough, see_through
from fusion.mapbuild.segments import segments_to_map, snap_corners
from fusion.types import (
    FieldMap,
    FloatArray,
    Record,
)

__all__ = ["BuildResult", "Extraction", "build_map", "build_map_from_log", "import_grid"]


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
    seen_through: int = 0


@dataclass(frozen=True, slots=True)
class Extraction:
    """How :func:`build_map` extracts the segments from the hit grid.

    Attributes
    ----------
    method : {"grow", "hough"}
        ``grow`` (default): seeded line growing on the hit grid, until no seed is left
        (:func:`fusion.mapbuild.grow.grow_segments`); ``hough``: the greedy Hough extraction
        of :func:`~fusion.mapbuild.hough.extract_segments`.
    hough : ExtractParams or None
        Parameters of the ``hough`` extraction.
    grow : GrowParams or None
        Parameters of the ``grow`` extraction (:mod:`fusion.mapbuild.grow`); its
        ``beam_step`` is replaced by the one measured on the scans.
    fit : FitParams or None
        The fit of the ``grow`` segments to the scan points (:mod:`fusion.mapbuild.fit`).
    see_through : SeeThrough
        Which segments are marked ``see_through`` (:mod:`fusion.mapbuild.seethrough`;
        ``SeeThrough(min_hit_fraction=0)`` marks none).
    """

    method: Literal["grow", "hough"] = "grow"
    hough: ExtractParams | None = None
    grow: GrowParams | None = None
    fit: FitParams | None = None
    see_through: SeeThrough = field(default_factory=SeeThrough)


def build_map(
    records: Iterable[Record],
    *,
    name: str = "built from a log",
    resolution: float = 0.05,
    min_hits: int = 1,
    pose_source: Literal["ground_truth", "odometry"] = "ground_truth",
    max_range: float | None = None,
    reliable_range: float = DEFAULT_RELIABLE_RANGE,
    extraction: Extraction = Extraction(),
) -> BuildResult:
    """Build a segment map from a log's scans and trusted poses.

    Parameters
    ----------
    records : iterable of Record
        The log (for a file: ``fusion.logio.read_records(path)``).
    name : str
        The map's name.
    resolution, min_hits : float, int
        The grid (see :func:`~fusion.mapbuild.grid.accumulate`): cells hit at least
        ``min_hits`` times take part.
    pose_source, max_range
        See :func:`~fusion.mapbuild.scans.scan_points`.
    reliable_range : float
        The coverage counts the points at most this far from the robot (metres), and the
        ``grow`` segments are fitted to those points.
    extraction : Extraction
        The method and its parameters.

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
    ex = extraction
    if ex.method == "hough":
        segs = extract_segments(grid, ex.hough)
    else:
        gp = dataclasses.replace(ex.grow or GrowParams(), beam_step=placed.beam_step)
        o = np.array(grid.origin[:2])
        keep = grid.counts[_cell_of(placed.points - o, grid)] >= min_hits
        hits = hit_grid(placed.points[keep] - o, placed.ranges[keep], placed.views[keep],
                        resolution, grid.occupied.shape)
        local, tol = grow_segments(hits, gp)
        local = _fit(local, placed, o, reliable_range, tol, ex.fit or FitParams())
        local = snap_corners(local, tol + 2.0 * resolution)
        local = local[np.argsort(-np.hypot(local[:, 2] - local[:, 0],
                                           local[:, 3] - local[:, 1]), kind="stable")]
        segs = local + np.concatenate([o, o])[None, :]
    origins = placed.points - placed.ranges[:, None] * placed.views
    blocks, _, _ = see_through(segs, placed.points, origins,
                               tol if tol is not None else 2.0 * resolution, ex.see_through)
    field_map = segments_to_map(segs, name, ~blocks)
    cov = scan_coverage(placed.points, placed.ranges, placed.scan_index,
                        np.column_stack([field_map.seg_start, field_map.seg_end]),
                        reliable_range)
    return BuildResult(field_map, grid, placed.trajectory, placed.used, placed.skipped,
                       cov, tol, int(np.count_nonzero(~blocks)))


def _fit(segs: FloatArray, placed: PlacedScans, origin: FloatArray, reliable_range: float,
         tol: float, prm: FitParams) -> FloatArray:
    """The grown segments (grid frame) fitted to the placed points within
    ``reliable_range`` of the robot (every k-th scan's, at most about ``prm.max_points``),
    split where those bend away, and fitted again."""
    near = placed.ranges <= reliable_range
    stride = max(1, math.ceil(int(near.sum()) / prm.max_points))
    if stride > 1:
        near &= (placed.scan_index % stride) == 0
    pts = placed.points[near] - origin
    segs = fit_to_points(segs, pts, tol, prm)
    segs = split_to_points(segs, pts, tol, prm)
    return fit_to_points(segs, pts, tol, prm)


def import_grid(path: str | Path, params: ExtractParams | None = None,
                name: str | None = None) -> BuildResult:
    """Segment map from a map_server YAML and its image; segments in the ``field`` frame.

    Raises
    ------
    InputError
        As :func:`~fusion.mapbuild.grid.read_grid_yaml`, and for an unreadable image.
    """
    spec, image = read_grid_yaml(path)
    grid = grid_from_image(read_image(image), spec)
    segs = extract_segments(grid, params)
    return BuildResult(segments_to_map(segs, name or f"imported from {Path(path).name}"), grid)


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
