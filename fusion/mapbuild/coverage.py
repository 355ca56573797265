"""How much of what the scans see a segment map explains: the coverage figure.

The coverage of a map is the fraction of scan points (``field`` frame) that lie within a
tolerance (5 cm by default) of some segment. A point's distance to the map is computed
exactly for the segment owning the nearest of the samples placed along every segment at
most ``spacing`` apart (a k-d tree over the samples, ``scipy.spatial.cKDTree``): the
sample nearest a point need not lie on the nearest segment, but it is within
``sqrt(d**2 + spacing**2 / 4)`` of the point when the nearest segment is ``d`` away, so a
point at most ``tolerance`` from the map is reported at most
``sqrt(tolerance**2 + spacing**2 / 4) - tolerance`` (0.25 mm for 5 cm and 1 cm) too far.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fusion.types import FloatArray

__all__ = [
    "COVERAGE_TOLERANCE",
    "DEFAULT_RELIABLE_RANGE",
    "Coverage",
    "coverage",
    "covered_mask",
    "distance_to_segments",
    "nearest_segment",
    "scan_coverage",
]

#: A point within this many metres of a segment is explained by the map.
COVERAGE_TOLERANCE = 0.05
#: Points farther than this from the robot are not counted (metres): there a heading
#: error of 0.1 deg in the trusted poses moves a point by 3.5 cm, most of the tolerance,
#: whatever the map.
DEFAULT_RELIABLE_RANGE = 20.0


def nearest_segment(points: FloatArray, segs: FloatArray, limit: float,
                    spacing: float = 0.01) -> tuple[NDArray[np.int64], FloatArray]:
    """The segment nearest each point and the point's distance to it, capped at ``limit``.

    Parameters
    ----------
    points : ndarray, shape (N, 2)
        Metres, any frame.
    segs : ndarray, shape (M, 4)
        ``[x0, y0, x1, y1]``, same frame.
    limit : float
        Distances beyond this are reported as ``limit``, with no segment (``inf`` is not:
        the search is bounded, which keeps it fast on maps of thousands of segments).
    spacing : float
        Largest distance between two samples along a segment, metres.

    Returns
    -------
    owner : ndarray of int, shape (N,)
        The nearest segment's row, -1 when none is within ``limit`` (give or take the
        sampling's ``sqrt(limit**2 + spacing**2 / 4) - limit``).
    distance : ndarray, shape (N,)
        Metres, at most ``limit``.
    """
    from scipy.spatial import cKDTree

    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    s = np.asarray(segs, dtype=np.float64).reshape(-1, 4)
    out = np.full(len(p), float(limit))
    owner_of = np.full(len(p), -1, dtype=np.int64)
    if len(p) == 0 or len(s) == 0:
        return owner_of, out
    length = np.hypot(s[:, 2] - s[:, 0], s[:, 3] - s[:, 1])
    n = np.maximum(np.ceil(length / spacing).astype(np.int64), 1) + 1
    owner = np.repeat(np.arange(len(s)), n)
    start = np.concatenate([[0], np.cumsum(n)[:-1]])
    frac = (np.arange(int(n.sum())) - np.repeat(start, n)) / np.repeat(n - 1, n)
    samples = s[owner, 0:2] + frac[:, None] * (s[owner, 2:4] - s[owner, 0:2])
    reach = float(limit) + spacing
    _, idx = cKDTree(samples).query(p, k=1, distance_upper_bound=reach)
    found = idx < len(samples)
    owner_of[found] = owner[idx[found]]
    out[found] = np.minimum(_exact(p[found], s[owner_of[found]]), limit)
    return owner_of, out


def distance_to_segments(points: FloatArray, segs: FloatArray, limit: float,
                         spacing: float = 0.01) -> FloatArray:
    """Distance of each point to the nearest segment, metres, capped at ``limit``.

    As :func:`nearest_segment`, without the segments.

    Returns
    -------
    ndarray, shape (N,)
    """
    return nearest_segment(points, segs, limit, spacing)[1]


def _exact(p: FloatArray, seg: FloatArray) -> FloatArray:
    """Distance of point ``p[k]`` to segment ``seg[k]`` (row by row)."""
    a, b = seg[:, 0:2], seg[:, 2:4]
    e = b - a
    ll = np.einsum("ij,ij->i", e, e)
    t = np.clip(np.einsum("ij,ij->i", p - a, e) / np.where(ll > 0.0, ll, 1.0), 0.0, 1.0)
    q = a + t[:, None] * e
    return np.asarray(np.hypot(p[:, 0] - q[:, 0], p[:, 1] - q[:, 1]), dtype=np.float64)


def coverage(points: FloatArray, segs: FloatArray, tolerance: float = 0.05) -> float:
    """Fraction of ``points`` (N, 2) within ``tolerance`` metres of a segment (M, 4); 0 for
    no points."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(p) == 0:
        return 0.0
    d = distance_to_segments(p, segs, 2.0 * tolerance)
    return float(np.mean(d <= tolerance))


def covered_mask(points: FloatArray, segs: FloatArray, tolerance: float) -> NDArray[np.bool_]:
    """Which points lie within ``tolerance`` of a segment."""
    return distance_to_segments(points, segs, 2.0 * tolerance) <= tolerance



@dataclass(frozen=True, slots=True)
class Coverage:
    """The coverage of a map on a log's scans.

    Attributes
    ----------
    fraction : float
        Points within ``reliable_range`` of the robot that lie within ``tolerance`` of a
        segment, over all those points (0 when there are none).
    fraction_all : float
        The same over every point, whatever its range.
    points : int
        Points counted in ``fraction`` (every ``stride``-th scan's).
    stride : int
        Every ``stride``-th scan was counted (1: all of them).
    reliable_range, tolerance : float
        Metres.
    """

    fraction: float
    fraction_all: float
    points: int
    stride: int
    reliable_range: float
    tolerance: float


def scan_coverage(points: FloatArray, ranges: FloatArray, scan_index: NDArray[np.int64],
                  segs: FloatArray, reliable_range: float = DEFAULT_RELIABLE_RANGE,
                  tolerance: float = COVERAGE_TOLERANCE, max_points: int = 400_000
                  ) -> Coverage:
    """Coverage of the segments ``segs`` (M, 4) on placed scans.

    ``points`` (N, 2) in the map's frame, ``ranges`` (N,) from the robot, ``scan_index``
    (N,) the scan of each point. At most about ``max_points`` points are counted: every
    ``stride``-th scan, with ``stride`` the smallest that keeps the count below it.
    """
    stride = max(1, math.ceil(len(points) / max_points))
    take = (scan_index % stride) == 0 if stride > 1 else np.ones(len(points), dtype=bool)
    d = distance_to_segments(points[take], segs, 2.0 * tolerance)
    near = ranges[take] <= reliable_range
    hit = d <= tolerance
    frac = float(hit[near].mean()) if near.any() else 0.0
    frac_all = float(hit.mean()) if len(hit) else 0.0
    return Coverage(frac, frac_all, int(near.sum()), stride, reliable_range, tolerance)
