"""Segment maps from real data: scans with trusted poses, or a ROS map_server occupancy grid.

The Hough localizer matches what the robot sees against a map of straight segments; real
robots come with logs and occupancy grids instead. This package turns either into a map
file of the contract (segments of kind ``wall``):

1. **A grid** (:mod:`~fusion.mapbuild.scans`, :mod:`~fusion.mapbuild.grid`). From a log:
   every scan is placed in the ``field`` frame with the robot's trusted pose at its time
   (:func:`place_scans`) and its points are counted in cells of ``resolution`` metres
   (:func:`accumulate`). From a map_server YAML: the image's occupied cells, thresholded
   as map_server does (:func:`read_grid_yaml`, :func:`grid_from_image`).
2. **Segments from a log** (:func:`build_map`, ``Extraction(method="grow")``, the default;
   :mod:`~fusion.mapbuild.grow`): seeded line growing on the hit grid with thresholds
   measured on the log (:func:`grow_segments`); each segment then fitted to the scan
   points it explains and split where they bend or step away
   (:func:`fit_to_points`, :func:`split_to_points`, :mod:`~fusion.mapbuild.fit`), ends
   snapped onto corners, and the coverage of the result on the scans
   (:func:`scan_coverage`, :mod:`~fusion.mapbuild.coverage`).
3. **Segments by Hough** (:func:`extract_segments`, :mod:`~fusion.mapbuild.hough`; a
   map_server grid, or ``Extraction(method="hough")``): the greedy Hough-and-fit loop on
   the occupied cells, then merging (:func:`merge_collinear`), refitting (:func:`refit_segments`),
   corner snapping (:func:`snap_corners`) and the short faces at corners added back
   (:func:`corner_steps`); the segment steps are in :mod:`~fusion.mapbuild.segments`.

:mod:`~fusion.mapbuild.builder` holds the entries (:func:`build_map`,
:func:`build_map_from_log`, :func:`import_grid`), :mod:`~fusion.mapbuild.preview` the PNG
(:func:`save_preview`). Curved walls come out as chains of short chords, or not at all
when the curve is too tight for any chord of ``min_length`` to stay within ``tolerance``.
"""

from fusion.mapbuild.builder import (
    BuildResult,
    Extraction,
    build_map,
    build_map_from_log,
    import_grid,
)
from fusion.mapbuild.coverage import (
    COVERAGE_TOLERANCE,
    DEFAULT_RELIABLE_RANGE,
    Coverage,
    covered_mask,
    distance_to_segments,
    nearest_segment,
    scan_coverage,
)
from fusion.mapbuild.fit import FitParams, fit_to_points, split_to_points
from fusion.mapbuild.grid import (
    Grid,
    GridYaml,
    accumulate,
    grid_from_image,
    read_grid_yaml,
    read_image,
)
from fusion.mapbuild.grow import (
    GrowParams,
    HitGrid,
    beam_step,
    estimate_tolerance,
    grow_segments,
    hit_grid,
)
from fusion.mapbuild.hough import ExtractParams, corner_steps, extract_segments
from fusion.mapbuild.preview import save_preview
from fusion.mapbuild.scans import PlacedScans, place_scans, scan_points
from fusion.mapbuild.segments import (
    merge_collinear,
    refit_segments,
    segments_to_map,
    snap_corners,
    split_bent,
)

__all__ = [
    "COVERAGE_TOLERANCE",
    "DEFAULT_RELIABLE_RANGE",
    "BuildResult",
    "Coverage",
    "ExtractParams",
    "Extraction",
    "FitParams",
    "Grid",
    "GridYaml",
    "GrowParams",
    "HitGrid",
    "PlacedScans",
    "accumulate",
    "beam_step",
    "build_map",
    "build_map_from_log",
    "corner_steps",
    "covered_mask",
    "distance_to_segments",
    "estimate_tolerance",
    "extract_segments",
    "fit_to_points",
    "grid_from_image",
    "grow_segments",
    "hit_grid",
    "import_grid",
    "merge_collinear",
    "nearest_segment",
    "place_scans",
    "read_grid_yaml",
    "read_image",
    "refit_segments",
    "save_preview",
    "scan_coverage",
    "scan_points",
    "segments_to_map",
    "snap_corners",
    "split_bent",
    "split_to_points",
]
