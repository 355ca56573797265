"""The camera model of the vision range sensor, and the camera file (YAML).

The model is the paper's (Iocchi & Nardi, section 4.1), as the camera file of
``interface.md`` writes it. A *distorted* pixel ``(i, j)`` (column, row; pixel centres at
integer coordinates, ``(0, 0)`` the top-left pixel) maps to an *ideal* image-plane point
``(x, y)`` in millimetres::

    xd = (i - Cx) * Px,  yd = (j - Cy) * Py,  rd2 = xd**2 + yd**2
    x = xd * (1 + k1 * rd2),  y = yd * (1 + k1 * rd2)

and the ideal point is the pinhole image ``x = f * Xc / Zc``, ``y = f * Yc / Zc`` of a
point ``(Xc, Yc, Zc)`` of the *optical* frame (z forward along the optical axis, x right,
y down in the image). The optical frame is fixed to the camera *body* frame (REP-103: x
forward, y left, z up), and the body is mounted on the robot at ``mount.xyz`` (metres,
``base`` frame) with ``mount.rpy`` (roll, pitch, yaw; radians; rotation
``Rz(yaw) @ Ry(pitch) @ Rx(roll)``, so a positive pitch looks down).

The inverse of the distortion (ideal to distorted) solves the cubic
``rd + k1 * rd**3 = ru`` for the radius ``rd`` by Newton's method, vectorized. For
``k1 < 0`` the distortion folds over at ``rd = 1 / sqrt(-3 k1)``: ideal radii beyond
``rd_max * (1 + k1 rd_max**2)`` have no distorted pixel and are reported invalid.

Everything here works on arrays of points, shape ``(N, 2)`` or ``(N, 3)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated

import numpy as np
import yaml
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from fusion.types import FloatArray
from fusion.yamlio import load_yaml, validate

__all__ = [
    "DEFAULT_CAMERA_PATH",
    "R_BODY_OPTICAL",
    "Camera",
    "CameraFile",
    "ColorClass",
    "camera_to_yaml",
    "default_camera",
    "load_camera",
    "rpy_from_matrix",
    "rpy_matrix",
    "save_camera",
]

R_BODY_OPTICAL: FloatArray = np.array(
    [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]], dtype=np.float64
)
"""Rotation taking optical-frame vectors (x right, y down, z forward) to the body frame
(x forward, y left, z up): its columns are the optical axes written in the body frame."""

_NEWTON_ITERATIONS = 30

DEFAULT_CAMERA_PATH = Path(__file__).resolve().parents[2] / "configs" / "cameras" / "default.yaml"
"""The shipped default camera file (in the source tree, beside the maps)."""


def rpy_matrix(roll: float, pitch: float, yaw: float) -> FloatArray:
    """Rotation matrix ``Rz(yaw) @ Ry(pitch) @ Rx(roll)``, shape (3, 3) (radians, REP-103)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    return np.asarray(rz @ ry @ rx, dtype=np.float64)


def rpy_from_matrix(r: ArrayLike) -> tuple[float, float, float]:
    """Roll, pitch, yaw (radians) of a rotation matrix ``Rz(yaw) @ Ry(pitch) @ Rx(roll)``.

    Parameters
    ----------
    r : array_like, shape (3, 3)
        A rotation matrix.

    Returns
    -------
    tuple of float
        ``(roll, pitch, yaw)``, pitch in ``[-pi/2, pi/2]``.
    """
    m = np.asarray(r, dtype=np.float64)
    pitch = math.asin(max(-1.0, min(1.0, -float(m[2, 0]))))
    roll = math.atan2(float(m[2, 1]), float(m[2, 2]))
    yaw = math.atan2(float(m[1, 0]), float(m[0, 0]))
    return (roll, pitch, yaw)


# --------------------------------------------------------------------------- colours


@dataclass(frozen=True, slots=True)
class ColorClass:
    """One colour class of the paper's HSV box filter, OpenCV HSV units.

    A pixel ``(h, s, v)`` belongs to the class when ``h`` lies in ``[h_lo, h_hi]``,
    ``s`` in ``[s_lo, s_hi]`` and ``v`` in ``[v_lo, v_hi]`` (bounds included). This is the
    paper's ``|h - Hi| < dHi, |s - Si| < dSi, |v - Vi| < dVi`` with ``Hi`` the middle of the
    range and ``dHi`` its half width. Hue is circular (0-179): ``h_lo > h_hi`` means the
    range wraps through 0 (``[170, 10]`` is red: 170..179 and 0..10).
    """

    name: str
    h_lo: int
    h_hi: int
    s_lo: int
    s_hi: int
    v_lo: int
    v_hi: int

    @property
    def wraps(self) -> bool:
        """True when the hue range wraps through 0."""
        return self.h_lo > self.h_hi

    def contains(self, hsv: NDArray[np.uint8]) -> NDArray[np.bool_]:
        """Which pixels of ``hsv`` (shape (..., 3), OpenCV HSV) belong to the class."""
        h = hsv[..., 0]
        s = hsv[..., 1]
        v = hsv[..., 2]
        if self.wraps:
            in_h = (h >= self.h_lo) | (h <= self.h_hi)
        else:
            in_h = (h >= self.h_lo) & (h <= self.h_hi)
        return np.asarray(
            in_h & (s >= self.s_lo) & (s <= self.s_hi) & (v >= self.v_lo) & (v <= self.v_hi),
            dtype=bool,
        )

    def to_dict(self) -> dict[str, list[int]]:
        """The camera file's form ``{h: [lo, hi], s: [lo, hi], v: [lo, hi]}``."""
        return {
            "h": [self.h_lo, self.h_hi],
            "s": [self.s_lo, self.s_hi],
            "v": [self.v_lo, self.v_hi],
        }


# --------------------------------------------------------------------------- the camera


@dataclass(frozen=True, slots=True, eq=False)
class Camera:
    """A calibrated camera: internal parameters, mount and colour classes.

    Attributes
    ----------
    width, height : int
        Image size in pixels.
    focal_length_mm : float
        ``f``, millimetres.
    pixel_size_mm : tuple of float
        ``(Px, Py)``, millimetres per pixel.
    k1 : float
        First radial distortion coefficient, 1/mm^2, on distorted image-plane coordinates.
    center_px : tuple of float
        Distortion centre ``(Cx, Cy)``, pixels (the principal point of the model).
    mount_xyz : tuple of float
        Camera body origin in the ``base`` frame, metres.
    mount_rpy : tuple of float
        Camera body orientation in the ``base`` frame, radians (positive pitch looks down).
    colors : tuple of ColorClass
        Colour classes in file order (the first that matches wins, see :meth:`classify`).
    rotation : ndarray, shape (3, 3)
        Derived: takes optical-frame vectors to the ``base`` frame.
    """

    width: int
    height: int
    focal_length_mm: float
    pixel_size_mm: tuple[float, float]
    k1: float
    center_px: tuple[float, float]
    mount_xyz: tuple[float, float, float]
    mount_rpy: tuple[float, float, float]
    colors: tuple[ColorClass, ...] = ()
    rotation: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        r = rpy_matrix(*self.mount_rpy) @ R_BODY_OPTICAL
        r.flags.writeable = False
        object.__setattr__(self, "rotation", r)

    # ----------------------------------------------------------------- derived values

    @property
    def position(self) -> FloatArray:
        """Optical centre in the ``base`` frame, metres, shape (3,)."""
        return np.array(self.mount_xyz, dtype=np.float64)

    @property
    def max_distorted_radius_mm(self) -> float:
        """Largest distorted radius where the distortion is invertible (inf for k1 >= 0)."""
        if self.k1 >= 0.0:
            return math.inf
        return 1.0 / math.sqrt(-3.0 * self.k1)

    def color(self, name: str) -> ColorClass:
        """The colour class called ``name``.

        Raises
        ------
        KeyError
            When the camera has no such class.
        """
        for c in self.colors:
            if c.name == name:
                return c
        raise KeyError(f"the camera has no colour class {name!r}")

    def with_internal(self, k1: float, center_px: tuple[float, float]) -> Camera:
        """A copy with other internal parameters (k1 in 1/mm^2, centre in pixels)."""
        return replace(self, k1=float(k1), center_px=(float(center_px[0]), float(center_px[1])))

    def with_mount(
        self, xyz: tuple[float, float, float], rpy: tuple[float, float, float]
    ) -> Camera:
        """A copy with another mount (``base`` frame; metres and radians)."""
        return replace(
            self,
            mount_xyz=(float(xyz[0]), float(xyz[1]), float(xyz[2])),
            mount_rpy=(float(rpy[0]), float(rpy[1]), float(rpy[2])),
        )

    def with_colors(self, colors: tuple[ColorClass, ...]) -> Camera:
        """A copy with other colour classes."""
        return replace(self, colors=tuple(colors))

    # ----------------------------------------------------------------- distortion

    def distorted_to_ideal(self, pixels: ArrayLike) -> FloatArray:
        """Distorted pixels to ideal image-plane points (the paper's equations).

        Parameters
        ----------
        pixels : array_like, shape (N, 2)
            ``(i, j)``: column and row, pixels.

        Returns
        -------
        ndarray, shape (N, 2)
            ``(x, y)`` on the ideal (pinhole) image plane, millimetres.
        """
        p = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        xd = (p[:, 0] - self.center_px[0]) * self.pixel_size_mm[0]
        yd = (p[:, 1] - self.center_px[1]) * self.pixel_size_mm[1]
        g = 1.0 + self.k1 * (xd * xd + yd * yd)
        return np.stack([xd * g, yd * g], axis=1)

    def ideal_to_distorted(self, ideal: ArrayLike) -> tuple[FloatArray, NDArray[np.bool_]]:
        """Ideal image-plane points to distorted pixels (inverse of the distortion).

        Parameters
        ----------
        ideal : array_like, shape (N, 2)
            ``(x, y)`` in millimetres.

        Returns
        -------
        pixels : ndarray, shape (N, 2)
            ``(i, j)`` in pixels; NaN where invalid.
        valid : ndarray of bool, shape (N,)
            False where the point has no distorted pixel (``k1 < 0`` beyond the fold).
        """
        q = np.asarray(ideal, dtype=np.float64).reshape(-1, 2)
        ru = np.hypot(q[:, 0], q[:, 1])
        k1 = self.k1
        valid = np.isfinite(ru)
        if k1 < 0.0:
            rmax = self.max_distorted_radius_mm
            valid &= ru <= rmax * (1.0 + k1 * rmax * rmax)
        rd = np.where(valid, ru, 0.0)
        if k1 != 0.0:
            target = rd.copy()
            for _ in range(_NEWTON_ITERATIONS):
                fval = rd + k1 * rd**3 - target
                step = fval / (1.0 + 3.0 * k1 * rd * rd)
                rd = rd - step
                if float(np.max(np.abs(step), initial=0.0)) < 1e-13:
                    break
        scale = np.where(ru > 0.0, rd / np.where(ru > 0.0, ru, 1.0), 1.0)
        i = q[:, 0] * scale / self.pixel_size_mm[0] + self.center_px[0]
        j = q[:, 1] * scale / self.pixel_size_mm[1] + self.center_px[1]
        out = np.stack([i, j], axis=1)
        out[~valid] = np.nan
        return out, valid

    # ----------------------------------------------------------------- rays and projection

    def pixel_to_ray(self, pixels: ArrayLike) -> FloatArray:
        """Viewing rays of distorted pixels, unit vectors in the ``base`` frame.

        Parameters
        ----------
        pixels : array_like, shape (N, 2)
            ``(i, j)`` in pixels.

        Returns
        -------
        ndarray, shape (N, 3)
            Unit directions (x forward, y left, z up) from :attr:`position`.
        """
        ideal = self.distorted_to_ideal(pixels)
        f = self.focal_length_mm
        d_opt = np.column_stack([ideal[:, 0], ideal[:, 1], np.full(len(ideal), f)])
        d = d_opt @ self.rotation.T
        norm = np.linalg.norm(d, axis=1, keepdims=True)
        return np.asarray(d / norm, dtype=np.float64)

    def ground_points(
        self, pixels: ArrayLike, max_range_m: float = math.inf
    ) -> tuple[FloatArray, NDArray[np.bool_]]:
        """Project distorted pixels onto the ground (``Z = 0`` in the ``base`` frame).

        Parameters
        ----------
        pixels : array_like, shape (N, 2)
            ``(i, j)`` in pixels.
        max_range_m : float
            Points farther than this from the robot's origin are invalid.

        Returns
        -------
        points : ndarray, shape (N, 2)
            ``(x, y)`` in the ``base`` frame, metres; NaN where invalid.
        valid : ndarray of bool, shape (N,)
            False for rays at or above the horizon and points beyond ``max_range_m``.
        """
        d = self.pixel_to_ray(pixels)
        z0 = self.mount_xyz[2]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -z0 / d[:, 2]
        valid = (d[:, 2] < -1e-9) & np.isfinite(t) & (t > 0.0)
        t = np.where(valid, t, np.nan)
        x = self.mount_xyz[0] + t * d[:, 0]
        y = self.mount_xyz[1] + t * d[:, 1]
        valid &= np.hypot(x, y) <= max_range_m
        pts = np.stack([x, y], axis=1)
        pts[~valid] = np.nan
        return pts, valid

    def project(self, points: ArrayLike) -> tuple[FloatArray, NDArray[np.bool_]]:
        """Project points of the ``base`` frame to distorted pixels.

        Parameters
        ----------
        points : array_like, shape (N, 3) or (N, 2)
            Points in the ``base`` frame, metres; ``(N, 2)`` means on the ground (Z = 0).

        Returns
        -------
        pixels : ndarray, shape (N, 2)
            ``(i, j)`` in pixels (possibly outside the image); NaN where invalid.
        valid : ndarray of bool, shape (N,)
            False behind the camera or beyond the distortion's fold.
        """
        p = np.asarray(points, dtype=np.float64)
        if p.ndim == 1:
            p = p.reshape(1, -1)
        if p.shape[1] == 2:
            p = np.column_stack([p, np.zeros(len(p))])
        rel = p - self.position
        c = rel @ self.rotation  # optical frame: R^T (p - t)
        front = c[:, 2] > 1e-9
        zc = np.where(front, c[:, 2], 1.0)
        f = self.focal_length_mm
        ideal = np.stack([f * c[:, 0] / zc, f * c[:, 1] / zc], axis=1)
        pix, ok = self.ideal_to_distorted(ideal)
        valid = front & ok
        pix[~valid] = np.nan
        return pix, valid

    def pixel_grid(self) -> FloatArray:
        """Every pixel centre ``(i, j)``, row-major (row 0 first), shape (H * W, 2)."""
        jj, ii = np.mgrid[0 : self.height, 0 : self.width]
        return np.stack([ii.ravel(), jj.ravel()], axis=1).astype(np.float64)


# --------------------------------------------------------------------------- the file

_Hue = Annotated[int, Field(ge=0, le=179)]
_Byte = Annotated[int, Field(ge=0, le=255)]
_Pos = Annotated[float, Field(gt=0.0)]
_PosInt = Annotated[int, Field(gt=0)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


class ColorRangeModel(_Strict):
    """``{h: [lo, hi], s: [lo, hi], v: [lo, hi]}``; hue may wrap (lo > hi), s and v may not."""

    h: tuple[_Hue, _Hue]
    s: tuple[_Byte, _Byte]
    v: tuple[_Byte, _Byte]

    @field_validator("s", "v")
    @classmethod
    def _ordered(cls, value: tuple[int, int]) -> tuple[int, int]:
        if value[0] > value[1]:
            raise ValueError(f"the range [{value[0]}, {value[1]}] is empty (lo > hi)")
        return value


class DistortionModel(_Strict):
    """``{k1: float, center_px: [Cx, Cy]}``."""

    k1: float
    center_px: tuple[float, float]


class MountModel(_Strict):
    """``{xyz: [x, y, z], rpy: [roll, pitch, yaw]}`` in the ``base`` frame."""

    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]

    @field_validator("xyz")
    @classmethod
    def _above_ground(cls, value: tuple[float, float, float]) -> tuple[float, float, float]:
        if value[2] <= 0.0:
            raise ValueError("the camera must be above the ground (z > 0)")
        return value


class CameraFile(_Strict):
    """The camera file of ``interface.md``, validated."""

    image_size: tuple[_PosInt, _PosInt]
    focal_length_mm: _Pos
    pixel_size_mm: tuple[_Pos, _Pos]
    distortion: DistortionModel
    mount: MountModel
    colors: dict[str, ColorRangeModel] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _invertible(self) -> CameraFile:
        k1 = self.distortion.k1
        if k1 < 0.0:
            w, h = self.image_size
            cx, cy = self.distortion.center_px
            px, py = self.pixel_size_mm
            corners = [(0.0, 0.0), (w - 1.0, 0.0), (0.0, h - 1.0), (w - 1.0, h - 1.0)]
            r2 = max(((i - cx) * px) ** 2 + ((j - cy) * py) ** 2 for i, j in corners)
            if 1.0 + 3.0 * k1 * r2 <= 0.0:
                raise ValueError(
                    "distortion.k1 is so negative that the distortion folds over inside "
                    "the image (1 + 3 k1 rd^2 <= 0 at a corner)"
                )
        return self

    def to_camera(self) -> Camera:
        """The :class:`Camera` this file describes."""
        colors = tuple(
            ColorClass(name, c.h[0], c.h[1], c.s[0], c.s[1], c.v[0], c.v[1])
            for name, c in self.colors.items()
        )
        return Camera(
            width=self.image_size[0],
            height=self.image_size[1],
            focal_length_mm=self.focal_length_mm,
            pixel_size_mm=self.pixel_size_mm,
            k1=self.distortion.k1,
            center_px=self.distortion.center_px,
            mount_xyz=self.mount.xyz,
            mount_rpy=self.mount.rpy,
            colors=colors,
        )


def load_camera(path: str | Path) -> Camera:
    """Read a camera file.

    Parameters
    ----------
    path : str or Path
        The YAML file (format: ``interface.md``, camera file).

    Returns
    -------
    Camera

    Raises
    ------
    InputError
        On a missing file, bad YAML, unknown or missing keys, or invalid values; each
        problem as ``file:line:col: key: message``.
    """
    doc = load_yaml(path)
    return validate(doc, CameraFile).to_camera()


def default_camera() -> Camera:
    """The shipped default camera (:data:`DEFAULT_CAMERA_PATH`).

    Raises
    ------
    InputError
        When the file is missing (an installation without the ``configs`` folder).
    """
    return load_camera(DEFAULT_CAMERA_PATH)


def _r(x: float, nd: int = 6) -> float:
    return float(round(float(x), nd))


def camera_to_yaml(camera: Camera) -> str:
    """The camera file text of ``camera`` (the format :func:`load_camera` reads)."""
    data: dict[str, object] = {
        "image_size": [camera.width, camera.height],
        "focal_length_mm": _r(camera.focal_length_mm),
        "pixel_size_mm": [_r(camera.pixel_size_mm[0], 8), _r(camera.pixel_size_mm[1], 8)],
        "distortion": {
            "k1": _r(camera.k1, 8),
            "center_px": [_r(camera.center_px[0], 3), _r(camera.center_px[1], 3)],
        },
        "mount": {
            "xyz": [_r(v, 5) for v in camera.mount_xyz],
            "rpy": [_r(v, 6) for v in camera.mount_rpy],
        },
    }
    if camera.colors:
        data["colors"] = {c.name: c.to_dict() for c in camera.colors}
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=None)


def save_camera(camera: Camera, path: str | Path) -> None:
    """Write ``camera`` as a camera file at ``path`` (see :func:`camera_to_yaml`)."""
    Path(path).write_text(camera_to_yaml(camera), encoding="utf-8")
