"""Synthetic scans of a map for the Hough matcher's tests, benchmarks and the docs' figures.

A vision-like scan (points uniform along the segments in sight) or a 360-degree laser's,
with Gaussian noise, outliers and hidden segments (:func:`simulate_scan`).
"""

from __future__ import annotations

import math

import numpy as np

from fusion.geometry import (
    inverse,
    transform_points,
)
from fusion.types import BoolArray, FloatArray, IntArray
from localizers.hough import ReferenceMap, visible_segments


def simulate_scan(
    ref: ReferenceMap,
    pose: FloatArray,
    rng: np.random.Generator,
    n_points: int = 360,
    sigma: float = 0.02,
    outliers: float = 0.2,
    occluded: float = 0.3,
    max_range: float = 10.0,
    laser: bool = False,
) -> FloatArray:
    """A synthetic scan of the map, for tests, benchmarks and the docs' figures.

    Parameters
    ----------
    ref : ReferenceMap
    pose : ndarray, shape (3,)
        True robot pose, ``field`` frame, metres and radians.
    rng : numpy Generator
        Seeded by the caller.
    n_points : int
        Points in the scan (beams for a laser).
    sigma : float
        Isotropic Gaussian noise of a point, metres.
    outliers : float
        Fraction of points that are not on the map: uniform within ``max_range`` (vision
        noise), or for a laser a beam stopped at a random fraction of its range (an
        unknown obstacle).
    occluded : float
        Fraction of the segments in sight that are hidden (rounded; at random). A laser
        beam towards a hidden segment returns a point on the occluder, at a random
        fraction of the range.
    max_range : float
        Metres.
    laser : bool
        True: ``n_points`` beams evenly over 360 degrees, each returning the nearest
        ``wall``. False (vision-like): points uniform along the segments in sight (walls
        and lines).

    Returns
    -------
    ndarray, shape (M, 2)
        Points in the ``base`` frame, metres (``M <= n_points``).
    """
    p = np.asarray(pose, dtype=np.float64)
    fm = ref.field_map
    vis = visible_segments(ref, p[:2], max_range)
    if laser:
        vis &= fm.seg_is_wall
    seen = np.flatnonzero(vis)
    n_hide = round(occluded * len(seen))
    hidden = np.zeros(len(vis), dtype=bool)
    if n_hide:
        hidden[rng.choice(seen, size=n_hide, replace=False)] = True
    if laser:
        ang = p[2] + np.arange(n_points) * (2 * math.pi / n_points)
        dvec = np.stack([np.cos(ang), np.sin(ang)], axis=1)  # (B, 2)
        a = fm.seg_start
        e = fm.seg_end - a
        ca = a - p[:2]
        den = dvec[:, None, 0] * e[None, :, 1] - dvec[:, None, 1] * e[None, :, 0]
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            tt = (ca[None, :, 0] * e[None, :, 1] - ca[None, :, 1] * e[None, :, 0]) / den
            uu = (ca[None, :, 0] * dvec[:, None, 1] - ca[None, :, 1] * dvec[:, None, 0]) / den
        hit = (np.abs(den) > 1e-12) & (tt > 0) & (uu >= 0) & (uu <= 1) & fm.seg_is_wall[None, :]
        tt = np.where(hit, tt, np.inf)
        first = np.argmin(tt, axis=1)
        rng_b = tt[np.arange(n_points), first]
        ok = np.isfinite(rng_b) & (rng_b <= max_range)
        occl = ok & hidden[first]
        rng_b = np.where(occl, rng_b * rng.uniform(0.2, 0.9, n_points), rng_b)
        pf = p[:2] + dvec[ok] * rng_b[ok, None]
        pts = transform_points(inverse(p), pf)
    else:
        keep = vis & ~hidden
        lengths = np.array([fm.segments[i].length for i in range(len(vis))]) * keep
        if lengths.sum() <= 0:
            pts = np.zeros((0, 2))
        else:
            # dense candidates on the kept segments, then those actually in sight
            m = 4 * n_points
            seg = rng.choice(len(vis), size=m, p=lengths / lengths.sum())
            u = rng.uniform(0, 1, m)
            pf = fm.seg_start[seg] + u[:, None] * (fm.seg_end[seg] - fm.seg_start[seg])
            rel = pf - p[:2]
            in_range = np.einsum("nk,nk->n", rel, rel) <= max_range**2
            sight = in_range & _unblocked(ref, p[:2], pf, seg)
            pf = pf[sight][:n_points]
            pts = transform_points(inverse(p), pf)
    pts = pts + rng.normal(0.0, sigma, pts.shape)
    n_out = round(outliers * len(pts))
    if n_out and laser:  # an unknown obstacle in front of the wall
        idx = rng.choice(len(pts), size=n_out, replace=False)
        pts[idx] *= rng.uniform(0.1, 0.95, n_out)[:, None]
    elif n_out:
        idx = rng.choice(len(pts), size=n_out, replace=False)
        r = max_range * np.sqrt(rng.uniform(0, 1, n_out))
        a_out = rng.uniform(-math.pi, math.pi, n_out)
        pts[idx] = np.stack([r * np.cos(a_out), r * np.sin(a_out)], axis=1)
    return np.asarray(pts, dtype=np.float64)


def _unblocked(ref: ReferenceMap, c: FloatArray, q: FloatArray, seg: IntArray) -> BoolArray:
    """Points ``q`` (M, 2) on segments ``seg`` seen from ``c`` (2,) past every other wall."""
    if len(ref.wall_a) == 0 or len(q) == 0:
        return np.ones(len(q), dtype=bool)
    rel = q - c
    e = ref.wall_b - ref.wall_a
    ca = ref.wall_a - c
    den = rel[:, None, 0] * e[None, :, 1] - rel[:, None, 1] * e[None, :, 0]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        t = (ca[None, :, 0] * e[None, :, 1] - ca[None, :, 1] * e[None, :, 0]) / den
        u = (ca[None, :, 0] * rel[:, None, 1] - ca[None, :, 1] * rel[:, None, 0]) / den
    hit = (np.abs(den) > 1e-12) & (t > 1e-6) & (t < 1.0 - 1e-6) & (u >= 0.0) & (u <= 1.0)
    wall_ids = np.flatnonzero(ref.field_map.seg_is_wall)
    own = wall_ids[None, :] == seg[:, None]
    return np.asarray(~np.any(hit & ~own, axis=1), dtype=bool)
