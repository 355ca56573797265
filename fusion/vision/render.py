"""A renderer for the vision range sensor: what the camera sees of a map, with known geometry.

:func:`render_field` draws a :class:`~fusion.types.FieldMap` as the camera would see it
from a robot pose: the ground is green carpet (over the map's extent plus a border) with
the map's ``line`` segments drawn in white, ``wall`` segments stand up as white boards
of a given height (the map itself has no heights), other robots are dark cylinders that
occlude what is behind them, everything else is a grey floor and a dark background. The
image goes through the camera's distortion (every distorted pixel is back-projected
through the model, so the image is exactly what the model predicts) and gets Gaussian
colour noise. :func:`render_stripes` draws the other picture the calibration needs: a
drawing of straight parallel stripes held in front of the camera, for internal
calibration.

Both are vectorized over pixels (one ray a pixel, tested against every segment at once):
no Python loop over pixels.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fusion.geometry import point_segment_distance
from fusion.types import FieldMap, FloatArray
from fusion.vision.camera import Camera

__all__ = [
    "DEFAULT_BOARD_HEIGHT_M",
    "DEFAULT_LINE_WIDTH_M",
    "Palette",
    "RobotObstacle",
    "render_field",
    "render_stripes",
]

DEFAULT_BOARD_HEIGHT_M = 0.5
"""Height of the boards (``wall`` segments), metres: the RoboCup F-2000 boards of 1999."""

DEFAULT_LINE_WIDTH_M = 0.05
"""Width of the field lines (``line`` segments), metres (the SPL's 5 cm)."""


@dataclass(frozen=True, slots=True)
class Palette:
    """Colours of the rendered scene, BGR ``0-255`` (OpenCV's channel order)."""

    field: tuple[int, int, int] = (40, 150, 45)
    line: tuple[int, int, int] = (235, 235, 235)
    board: tuple[int, int, int] = (230, 230, 230)
    robot: tuple[int, int, int] = (25, 25, 25)
    floor: tuple[int, int, int] = (110, 110, 110)
    background: tuple[int, int, int] = (70, 60, 60)


@dataclass(frozen=True, slots=True)
class RobotObstacle:
    """Another robot: a vertical cylinder standing on the ground, ``field`` frame (metres)."""

    x: float
    y: float
    radius: float = 0.25
    height: float = 0.6


def _cross(ax: FloatArray, ay: FloatArray, bx: FloatArray, by: FloatArray) -> FloatArray:
    return np.asarray(ax * by - ay * bx, dtype=np.float64)


def render_field(
    camera: Camera,
    field_map: FieldMap,
    pose: Sequence[float],
    *,
    robots: Sequence[RobotObstacle] = (),
    board_height_m: float = DEFAULT_BOARD_HEIGHT_M,
    line_width_m: float = DEFAULT_LINE_WIDTH_M,
    carpet_margin_m: float = 0.7,
    noise_sigma: float = 0.0,
    palette: Palette | None = None,
    rng: np.random.Generator | None = None,
) -> NDArray[np.uint8]:
    """Render what ``camera`` on a robot at ``pose`` sees of ``field_map``.

    Parameters
    ----------
    camera : Camera
        The camera (internal parameters and mount on the robot).
    field_map : FieldMap
        The map, ``field`` frame: ``line`` segments are drawn on the ground, ``wall``
        segments stand as boards of ``board_height_m``.
    pose : sequence of float, shape (3,)
        The robot's pose ``(x, y, theta)`` in the ``field`` frame, metres and radians.
    robots : sequence of RobotObstacle
        Occluding robots, ``field`` frame.
    board_height_m, line_width_m : float
        Board height and line width, metres.
    carpet_margin_m : float
        The green carpet covers the map's bounding box grown by this margin, metres.
    noise_sigma : float
        Standard deviation of the Gaussian noise added to each colour channel (0-255).
    palette : Palette, optional
        Colours; the default palette matches the shipped camera's colour classes.
    rng : numpy.random.Generator, optional
        Source of the noise (seeded default when None).

    Returns
    -------
    ndarray of uint8, shape (height, width, 3)
        The BGR image.
    """
    pal = palette or Palette()
    x0, y0, th = float(pose[0]), float(pose[1]), float(pose[2])
    c, s = math.cos(th), math.sin(th)
    rays_b = camera.pixel_to_ray(camera.pixel_grid())
    # rays and camera centre in the field frame
    dx = c * rays_b[:, 0] - s * rays_b[:, 1]
    dy = s * rays_b[:, 0] + c * rays_b[:, 1]
    dz = rays_b[:, 2]
    mx, my, mz = camera.mount_xyz
    cx = x0 + c * mx - s * my
    cy = y0 + s * mx + c * my
    cz = mz
    n = len(dz)
    best_t = np.full(n, np.inf)
    kind = np.zeros(n, dtype=np.uint8)  # 0 background, 1 ground, 2 board, 3 robot

    with np.errstate(divide="ignore", invalid="ignore"):
        t_ground = np.where(dz < -1e-12, -cz / dz, np.inf)
    hit = t_ground < best_t
    best_t = np.where(hit, t_ground, best_t)
    kind[hit] = 1

    walls = field_map.seg_is_wall
    if np.any(walls):
        a = field_map.seg_start[walls]
        b = field_map.seg_end[walls]
        ex = (b[:, 0] - a[:, 0])[None, :]
        ey = (b[:, 1] - a[:, 1])[None, :]
        acx = (a[:, 0] - cx)[None, :]
        acy = (a[:, 1] - cy)[None, :]
        with np.errstate(divide="ignore", invalid="ignore"):
            denom = _cross(dx[:, None], dy[:, None], ex, ey)
            t_w = _cross(acx, acy, ex, ey) / denom
            u_w = _cross(acx, acy, dx[:, None], dy[:, None]) / denom
        z_w = cz + t_w * dz[:, None]
        ok = (
            (np.abs(denom) > 1e-12) & (t_w > 1e-9) & (u_w >= 0.0) & (u_w <= 1.0)
            & (z_w >= 0.0) & (z_w <= board_height_m)
        )
        t_w = np.where(ok, t_w, np.inf).min(axis=1)
        hit = t_w < best_t
        best_t = np.where(hit, t_w, best_t)
        kind[hit] = 2

    for rob in robots:
        ox, oy = cx - rob.x, cy - rob.y
        qa = dx * dx + dy * dy
        qb = 2.0 * (ox * dx + oy * dy)
        qc = ox * ox + oy * oy - rob.radius**2
        disc = qb * qb - 4.0 * qa * qc
        with np.errstate(divide="ignore", invalid="ignore"):
            t_side = (-qb - np.sqrt(np.maximum(disc, 0.0))) / (2.0 * qa)
            z_side = cz + t_side * dz
            side_ok = (disc >= 0.0) & (t_side > 1e-9) & (z_side >= 0.0) & (z_side <= rob.height)
            t_top = np.where(np.abs(dz) > 1e-12, (rob.height - cz) / dz, np.inf)
        top_ok = (t_top > 1e-9) & (
            (cx + t_top * dx - rob.x) ** 2 + (cy + t_top * dy - rob.y) ** 2 <= rob.radius**2
        )
        t_r = np.minimum(np.where(side_ok, t_side, np.inf), np.where(top_ok, t_top, np.inf))
        hit = t_r < best_t
        best_t = np.where(hit, t_r, best_t)
        kind[hit] = 3

    out = np.empty((n, 3), dtype=np.float64)
    out[:] = pal.background
    out[kind == 2] = pal.board
    out[kind == 3] = pal.robot
    g = kind == 1
    gx = cx + best_t[g] * dx[g]
    gy = cy + best_t[g] * dy[g]
    xmin, ymin, xmax, ymax = field_map.bounds()
    on_carpet = (
        (gx >= xmin - carpet_margin_m) & (gx <= xmax + carpet_margin_m)
        & (gy >= ymin - carpet_margin_m) & (gy <= ymax + carpet_margin_m)
    )
    ground = np.empty((len(gx), 3), dtype=np.float64)
    ground[:] = pal.floor
    ground[on_carpet] = pal.field
    lines = ~field_map.seg_is_wall
    if np.any(lines) and len(gx):
        dist = point_segment_distance(
            np.column_stack([gx, gy]), field_map.seg_start[lines], field_map.seg_end[lines]
        ).min(axis=1)
        ground[dist <= 0.5 * line_width_m] = pal.line
    out[g] = ground
    if noise_sigma > 0.0:
        gen = rng if rng is not None else np.random.default_rng(0)
        out += gen.normal(0.0, noise_sigma, size=out.shape)
    img = np.clip(np.rint(out), 0, 255).astype(np.uint8)
    return img.reshape(camera.height, camera.width, 3)


def render_stripes(
    camera: Camera,
    angle_rad: float,
    period_mm: float = 0.5,
    width_mm: float = 0.12,
    supersample: int = 3,
    offset_mm: float = 0.0,
) -> NDArray[np.uint8]:
    """Render a drawing of straight parallel black stripes on white paper, seen head-on.

    The drawing is a plane perpendicular to the optical axis, so its stripes are
    straight on the ideal (pinhole) image plane; the camera's distortion bends them. This
    is the picture internal calibration is made from.

    Parameters
    ----------
    camera : Camera
        Only its internal parameters are used.
    angle_rad : float
        Direction of the stripes' normal on the image plane (0: vertical stripes).
    period_mm, width_mm : float
        Stripe period and width, measured on the ideal image plane, millimetres.
    supersample : int
        Samples per pixel along each axis (anti-aliasing).
    offset_mm : float
        Shift of the stripe pattern along its normal, millimetres.

    Returns
    -------
    ndarray of uint8, shape (height, width)
        Grey image: stripes near 20, paper near 235.
    """
    k = max(1, int(supersample))
    offs = (np.arange(k) + 0.5) / k - 0.5
    jj, ii = np.mgrid[0 : camera.height, 0 : camera.width]
    acc = np.zeros(camera.height * camera.width)
    cth, sth = math.cos(angle_rad), math.sin(angle_rad)
    for oj in offs:
        for oi in offs:
            pix = np.stack([ii.ravel() + oi, jj.ravel() + oj], axis=1)
            q = camera.distorted_to_ideal(pix)
            u = q[:, 0] * cth + q[:, 1] * sth + offset_mm
            acc += np.mod(u, period_mm) < width_mm
    dark = acc / (k * k)
    img = 235.0 - 215.0 * dark
    return np.clip(np.rint(img), 0, 255).astype(np.uint8).reshape(camera.height, camera.width)
