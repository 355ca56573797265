"""Vectorized visibility geometry for the simulator: sight lines, rays, free space.

All functions take points in the ``field`` frame (metres) as numpy arrays and never loop
in Python over points, walls or robots.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from fusion.geometry import point_segment_distance
from fusion.types import FloatArray

__all__ = [
    "FreeSpace",
    "cast_rays",
    "discs_block",
    "sight_blocked_by_discs",
    "sight_blocked_by_walls",
    "walls_block",
]

_PARALLEL = 1e-12


def _cross(ax: FloatArray, ay: FloatArray, bx: FloatArray, by: FloatArray) -> FloatArray:
    return np.asarray(ax * by - ay * bx, dtype=np.float64)


def walls_block(
    dx: FloatArray, dy: FloatArray, wx: FloatArray, wy: FloatArray, ex: FloatArray,
    ey: FloatArray, tol_m: float,
) -> NDArray[np.bool_]:
    """Core of :func:`sight_blocked_by_walls` on offsets from the eye.

    ``dx, dy`` (N,): targets minus eye; ``wx, wy`` (W,): wall starts minus eye;
    ``ex, ey`` (W,): wall end minus start; metres. Returns bool (N,).
    """
    if len(dx) == 0 or len(wx) == 0:
        return np.zeros(len(dx), dtype=bool)
    dxc = dx[:, None]
    dyc = dy[:, None]
    den = dxc * ey - dyc * ex
    ok = np.abs(den) > _PARALLEL
    safe = np.where(ok, den, 1.0)
    s = (wx * ey - wy * ex) / safe
    u = (wx * dyc - wy * dxc) / safe
    length = np.sqrt(dxc * dxc + dyc * dyc)
    hit = ok & (s > 0.0) & (s * length < length - tol_m) & (u >= 0.0) & (u <= 1.0)
    return np.asarray(hit.any(axis=1), dtype=bool)


def discs_block(
    dx: FloatArray, dy: FloatArray, fx: FloatArray, fy: FloatArray, radii: FloatArray,
    tol_m: float,
) -> NDArray[np.bool_]:
    """Core of :func:`sight_blocked_by_discs` on offsets: ``dx, dy`` (N,) targets minus
    eye, ``fx, fy`` (K,) eye minus disc centres, ``radii`` (K,); metres. Returns bool (N,)."""
    if len(dx) == 0 or len(fx) == 0:
        return np.zeros(len(dx), dtype=bool)
    c = fx * fx + fy * fy - radii * radii
    keep = c > 0.0
    if not keep.any():
        return np.zeros(len(dx), dtype=bool)
    fx, fy, c = fx[keep], fy[keep], c[keep]
    dxc = dx[:, None]
    dyc = dy[:, None]
    dd = dxc * dxc + dyc * dyc
    bb = dxc * fx + dyc * fy
    disc = bb * bb - dd * c
    real = disc > 0.0
    s0 = (-bb - np.sqrt(np.where(real, disc, 0.0))) / np.where(dd > 0.0, dd, 1.0)
    length = np.sqrt(dd)
    hit = real & (s0 > 0.0) & (s0 * length < length - tol_m)
    return np.asarray(hit.any(axis=1), dtype=bool)


def sight_blocked_by_walls(
    eye: FloatArray, points: FloatArray, a: FloatArray, b: FloatArray, tol_m: float = 1e-3
) -> NDArray[np.bool_]:
    """Which sight lines from ``eye`` to ``points`` cross a wall before reaching the point.

    Parameters
    ----------
    eye : ndarray, shape (2,)
        The viewer, field frame, metres.
    points : ndarray, shape (N, 2)
        The targets, field frame, metres.
    a, b : ndarray, shape (W, 2)
        Wall end points, field frame, metres.
    tol_m : float
        A crossing within ``tol_m`` of the target does not block it (a point on the wall
        itself, a corner at the end of two walls).

    Returns
    -------
    ndarray of bool, shape (N,)
    """
    return walls_block(
        points[:, 0] - eye[0], points[:, 1] - eye[1], a[:, 0] - eye[0], a[:, 1] - eye[1],
        b[:, 0] - a[:, 0], b[:, 1] - a[:, 1], tol_m,
    )


def sight_blocked_by_discs(
    eye: FloatArray, points: FloatArray, centres: FloatArray, radii: FloatArray,
    tol_m: float = 1e-3,
) -> NDArray[np.bool_]:
    """Which sight lines from ``eye`` to ``points`` enter a disc before reaching the point.

    A disc that holds the eye is ignored (the viewer cannot be occluded by a robot it
    overlaps). A point on a disc's near outline is not blocked by that disc; a point on
    its far outline is.

    Parameters
    ----------
    eye : ndarray, shape (2,)
        Field frame, metres.
    points : ndarray, shape (N, 2)
        Field frame, metres.
    centres : ndarray, shape (K, 2)
        Disc centres, field frame, metres.
    radii : ndarray, shape (K,)
        Disc radii, metres.
    tol_m : float
        Entries within ``tol_m`` of the target do not block it.

    Returns
    -------
    ndarray of bool, shape (N,)
    """
    return discs_block(
        points[:, 0] - eye[0], points[:, 1] - eye[1], eye[0] - centres[:, 0],
        eye[1] - centres[:, 1], radii, tol_m,
    )


def cast_rays(
    eye: FloatArray, angles: FloatArray, a: FloatArray, b: FloatArray,
    centres: FloatArray, radii: FloatArray,
) -> FloatArray:
    """Distance along rays from ``eye`` to the first wall or disc.

    Parameters
    ----------
    eye : ndarray, shape (2,)
        Ray origin, field frame, metres.
    angles : ndarray, shape (B,)
        Ray directions in the field frame, radians.
    a, b : ndarray, shape (W, 2)
        Wall end points, field frame, metres.
    centres : ndarray, shape (K, 2)
        Disc centres (other robots), field frame, metres; discs holding the eye are ignored.
    radii : ndarray, shape (K,)
        Disc radii, metres.

    Returns
    -------
    ndarray, shape (B,)
        Metres; ``inf`` where a ray hits nothing.
    """
    dx = np.cos(angles)[:, None]
    dy = np.sin(angles)[:, None]
    best = np.full(len(angles), np.inf)
    if len(a):
        ex = (b[:, 0] - a[:, 0])[None, :]
        ey = (b[:, 1] - a[:, 1])[None, :]
        wx = (a[:, 0] - eye[0])[None, :]
        wy = (a[:, 1] - eye[1])[None, :]
        den = _cross(dx, dy, ex, ey)
        ok = np.abs(den) > _PARALLEL
        safe = np.where(ok, den, 1.0)
        s = _cross(wx, wy, ex, ey) / safe
        u = _cross(wx, wy, dx, dy) / safe
        s = np.where(ok & (s > 0.0) & (u >= 0.0) & (u <= 1.0), s, np.inf)
        best = np.minimum(best, s.min(axis=1))
    if len(centres):
        fx = (eye[0] - centres[:, 0])[None, :]
        fy = (eye[1] - centres[:, 1])[None, :]
        c = fx * fx + fy * fy - (radii * radii)[None, :]
        bb = dx * fx + dy * fy
        disc = bb * bb - c
        s0 = -bb - np.sqrt(np.where(disc > 0.0, disc, 0.0))
        s0 = np.where((disc > 0.0) & (c > 0.0) & (s0 > 0.0), s0, np.inf)
        best = np.minimum(best, s0.min(axis=1))
    return best


class FreeSpace:
    """Where a robot may stand: inside an area (by a clearance) and clear of every wall.

    Parameters
    ----------
    area : tuple of float
        ``(xmin, ymin, xmax, ymax)`` in the field frame, metres.
    wall_a, wall_b : ndarray, shape (W, 2)
        Wall end points, field frame, metres.
    """

    def __init__(
        self, area: tuple[float, float, float, float], wall_a: FloatArray, wall_b: FloatArray
    ) -> None:
        self.area = area
        self.wall_a = wall_a
        self.wall_b = wall_b

    def is_free(self, points: FloatArray, clearance: float) -> NDArray[np.bool_]:
        """Which points (shape (N, 2), field frame) lie ``clearance`` metres inside the area
        and from every wall."""
        x0, y0, x1, y1 = self.area
        inside = (
            (points[:, 0] >= x0 + clearance) & (points[:, 0] <= x1 - clearance)
            & (points[:, 1] >= y0 + clearance) & (points[:, 1] <= y1 - clearance)
        )
        if len(self.wall_a) == 0 or len(points) == 0:
            return np.asarray(inside, dtype=bool)
        d = point_segment_distance(points, self.wall_a, self.wall_b).min(axis=1)
        return np.asarray(inside & (d >= clearance), dtype=bool)

    def path_free(self, start: FloatArray, end: FloatArray, clearance: float) -> bool:
        """True when the straight path ``start -> end`` (shape (2,), field) stays free."""
        n = max(2, int(np.ceil(float(np.hypot(*(end - start))) / 0.05)) + 1)
        s = np.linspace(0.0, 1.0, n)[:, None]
        pts = start[None, :] + s * (end - start)[None, :]
        return bool(self.is_free(pts, clearance).all())

    def sample(
        self, rng: np.random.Generator, clearance: float, start: FloatArray | None = None,
        tries: int = 64,
    ) -> FloatArray | None:
        """A random free position (shape (2,), field frame), reachable in a straight line
        from ``start`` when given; None when ``tries`` candidates all fail."""
        x0, y0, x1, y1 = self.area
        cand = np.column_stack(
            [rng.uniform(x0, x1, tries), rng.uniform(y0, y1, tries)]
        )
        free = self.is_free(cand, clearance)
        for i in np.flatnonzero(free):
            if start is None or self.path_free(start, cand[i], clearance):
                return np.asarray(cand[i], dtype=np.float64)
        return None
