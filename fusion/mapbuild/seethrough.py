"""Segments the scans see through: walls of a built map that do not block sight.

A hit grid counts where the scans' points fell, not where their beams passed. People
standing in a hall, a door left open, a cart moved between two visits: each gathers
enough hits in some scans to become a segment, and every other scan's beams then pass
through it. In the map such a segment is a wall where there is none. Tracking barely
notices, but the global search's score (:func:`localizers.hough.scoring.score_poses`)
takes a point whose beam crosses a wall as seen through it, and at the right pose much of
a scan then counts against the pose (docs/real-data.md, "Walls the scans see through",
has the measurements).

The test is the one occupancy mapping makes per cell, made per segment: the fraction of
the beams that reach a segment and end on it (``hits``, points within the extraction's
tolerance of it) rather than pass through (``passes``: beams that cross it and end more
than ``margin_m`` behind its line). A static wall is passed through by no beam, up to
grazing beams near its ends (left out by ``end_margin_m``); a transient obstacle by every beam of
the scans it was absent from. Segments with ``hits / (hits + passes)`` below
``min_hit_fraction`` are marked ``see_through``: their points are still matched (the
obstacle was there for some scans, and its hits count in the map's coverage), but they are
not taken to block sight in the global search's score, the visibility of segments and the
search along a line.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fusion.mapbuild.coverage import nearest_segment
from fusion.types import FloatArray
from localizers.hough.scoring import wall_crossings

__all__ = ["SeeThrough", "see_through"]


@dataclass(frozen=True, slots=True)
class SeeThrough:
    """The parameters of :func:`see_through`.

    Attributes
    ----------
    min_hit_fraction : float
        A segment blocks sight when at least this fraction of the beams that reach it end
        on it; 0: every segment does.
    margin_m : float
        A beam passes through a segment when it crosses it and ends more than this behind
        its line (metres): the points' noise, the segments' fit and a wall's next segment,
        which a grazing beam reaches just behind the line of the one it crossed, stay
        inside.
    end_margin_m : float
        The segment's ends, this long, do not count a passing beam (beams grazing a
        corner, and segments that end a few centimetres past it).
    """

    min_hit_fraction: float = 0.9
    margin_m: float = 0.2
    end_margin_m: float = 0.1


def see_through(segs: FloatArray, points: FloatArray, origins: FloatArray, tol: float,
                params: SeeThrough = SeeThrough()) -> tuple[NDArray[np.bool_], NDArray[np.int64],
                                                            NDArray[np.int64]]:
    """Which segments block sight: the scans do not see through them.

    Parameters
    ----------
    segs : ndarray, shape (K, 4)
        ``[x0, y0, x1, y1]``, metres.
    points, origins : ndarray, shape (N, 2)
        Every beam's end point and the robot position it was seen from, same frame.
    tol : float
        A point within this of a segment is a hit on it (the extraction's tolerance).
    params : SeeThrough

    Returns
    -------
    blocks : ndarray of bool, shape (K,)
    hits, passes : ndarray of int, shape (K,)
        The beams that end on each segment and those that pass through it.
    """
    segs = np.asarray(segs, dtype=np.float64).reshape(-1, 4)
    k = len(segs)
    if k == 0 or len(points) == 0 or params.min_hit_fraction <= 0.0:
        zero = np.zeros(k, dtype=np.int64)
        return np.ones(k, dtype=bool), zero, zero
    owner, _ = nearest_segment(points, segs, tol)
    hits = np.bincount(owner[owner >= 0], minlength=k).astype(np.int64)
    a, b = segs[:, :2], segs[:, 2:]
    d = b - a
    length = np.hypot(d[:, 0], d[:, 1])
    inner = length > 2.0 * params.end_margin_m
    u = d / np.maximum(length, 1e-12)[:, None]
    a_in = a + params.end_margin_m * u
    b_in = b - params.end_margin_m * u
    passes = np.zeros(k, dtype=np.int64)
    if inner.any():
        passes[inner] = wall_crossings(a_in[inner], b_in[inner], origins, points,
                                       params.margin_m)
    blocks = hits >= params.min_hit_fraction * (hits + passes)
    return blocks, hits, passes
