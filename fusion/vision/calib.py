"""Calibration of the vision range sensor: internal, external and colour (paper, section 4.1).

- :func:`calibrate_internal` finds the distortion ``k1`` and its centre ``(Cx, Cy)``
  from images of a drawing of straight lines, with no knowledge of the world: edge
  points are found (Canny), grouped per line (connected edge chains), and the three
  parameters minimize the lines' curvature: the least-squares distances of the
  undistorted points of each chain to their best straight line.
- :func:`calibrate_external` finds the six mount parameters (``xyz``, ``rpy``) from
  image points of known ground points, with ``cv2.solvePnP`` for a start and least
  squares on the pixel reprojection error.
- :func:`calibrate_colors` tunes HSV box classes from labelled sample pixels (a mask
  image or rectangles): each box starts at the samples' percentiles and its six bounds
  are then moved one at a time to maximize the F1 score of the class against the
  samples of the other classes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from fusion.types import FloatArray
from fusion.vision.camera import R_BODY_OPTICAL, Camera, ColorClass, rpy_from_matrix

__all__ = [
    "ExternalResult",
    "InternalResult",
    "calibrate_colors",
    "calibrate_external",
    "calibrate_internal",
    "edge_chains",
    "fit_color_class",
]


# --------------------------------------------------------------------------- internal


@dataclass(frozen=True, slots=True, eq=False)
class InternalResult:
    """Result of :func:`calibrate_internal`.

    Attributes
    ----------
    camera : Camera
        The input camera with the new ``k1`` and ``center_px``.
    k1 : float
        1/mm^2.
    center_px : tuple of float
        ``(Cx, Cy)``, pixels.
    chains : int
        Number of edge chains (straight lines) used.
    points : int
        Number of edge points used.
    rms_before_px, rms_after_px : float
        RMS distance of the edge points to their chain's straight line, in pixels, with
        no distortion and with the calibrated one.
    """

    camera: Camera
    k1: float
    center_px: tuple[float, float]
    chains: int
    points: int
    rms_before_px: float
    rms_after_px: float


def edge_chains(
    gray: NDArray[np.uint8], min_points: int = 80, min_extent_px: float = 60.0
) -> list[FloatArray]:
    """Edge points of an image, grouped into chains (one chain per drawn line edge).

    Canny edges (on a lightly blurred image) are split into 8-connected components; a
    component with at least ``min_points`` points spanning ``min_extent_px`` pixels is
    a chain. The drawing's lines must not cross each other (parallel stripes, as
    :func:`~fusion.vision.render.render_stripes` draws them), so that each chain is
    one straight line of the world.

    Parameters
    ----------
    gray : ndarray of uint8, shape (H, W)
    min_points : int
    min_extent_px : float

    Returns
    -------
    list of ndarray, each shape (n, 2)
        ``(i, j)`` pixel coordinates of the chain's edge points.
    """
    blur = cv2.GaussianBlur(gray, (5, 5), 1.0)
    edges = cv2.Canny(blur, 40, 120, L2gradient=True)
    # drop the image border, where the blur and Canny are biased
    edges[:3, :] = 0
    edges[-3:, :] = 0
    edges[:, :3] = 0
    edges[:, -3:] = 0
    gx = cv2.Sobel(blur, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(blur, cv2.CV_32F, 0, 1, ksize=3)
    mag = np.hypot(gx, gy)
    _, lab = cv2.connectedComponents(edges, connectivity=8)
    jj, ii = np.nonzero(lab)
    ids = lab[jj, ii]
    # sub-pixel position: parabola through the gradient magnitude across the edge
    horiz = np.abs(gx[jj, ii]) >= np.abs(gy[jj, ii])
    di = horiz.astype(np.int64)
    dj = 1 - di
    m0 = mag[jj, ii].astype(np.float64)
    mm = mag[jj - dj, ii - di].astype(np.float64)
    mp = mag[jj + dj, ii + di].astype(np.float64)
    den = mm - 2.0 * m0 + mp
    off = np.clip(np.where(den < -1e-9, 0.5 * (mm - mp) / np.where(den < -1e-9, den, -1.0),
                           0.0), -0.5, 0.5)
    fi = ii + off * di
    fj = jj + off * dj
    order = np.argsort(ids, kind="stable")
    ids, fi, fj = ids[order], fi[order], fj[order]
    cuts = np.flatnonzero(np.diff(ids)) + 1
    chains = []
    for ci, cj in zip(np.split(fi, cuts), np.split(fj, cuts), strict=True):
        if len(ci) < min_points:
            continue
        pts = np.stack([ci, cj], axis=1).astype(np.float64)
        extent = float(np.hypot(np.ptp(pts[:, 0]), np.ptp(pts[:, 1])))
        if extent >= min_extent_px:
            chains.append(pts)
    return chains


def _straightness_residuals(
    camera: Camera, chains: Sequence[FloatArray], params: FloatArray
) -> FloatArray:
    """Distances of undistorted chain points to their chain's TLS line, over its spread."""
    cam = camera.with_internal(float(params[0]), (float(params[1]), float(params[2])))
    allp = np.vstack(chains)
    q = cam.distorted_to_ideal(allp)
    sizes = np.array([len(c) for c in chains])
    gid = np.repeat(np.arange(len(chains)), sizes)
    cnt = sizes.astype(np.float64)
    mx = np.bincount(gid, q[:, 0]) / cnt
    my = np.bincount(gid, q[:, 1]) / cnt
    dx = q[:, 0] - mx[gid]
    dy = q[:, 1] - my[gid]
    sxx = np.bincount(gid, dx * dx) / cnt
    syy = np.bincount(gid, dy * dy) / cnt
    sxy = np.bincount(gid, dx * dy) / cnt
    # smallest-eigenvalue direction of each 2x2 scatter matrix = the line's normal
    tr = sxx + syy
    det = sxx * syy - sxy * sxy
    disc = np.sqrt(np.maximum(tr * tr / 4.0 - det, 0.0))
    lam_big = tr / 2.0 + disc
    ang = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)  # direction of the line
    nx, ny = -np.sin(ang), np.cos(ang)
    spread = np.sqrt(np.maximum(lam_big, 1e-30))
    dist = dx * nx[gid] + dy * ny[gid]
    return np.asarray(dist / spread[gid], dtype=np.float64)


def calibrate_internal(
    camera: Camera,
    images: Sequence[NDArray[np.uint8]],
    min_points: int = 80,
) -> InternalResult:
    """Find ``k1`` and ``(Cx, Cy)`` from images of straight lines (the paper's method).

    Parameters
    ----------
    camera : Camera
        Supplies the image size, pixel sizes and the starting values (``k1`` and centre);
        the focal length and the mount play no part.
    images : sequence of ndarray of uint8, shape (H, W) or (H, W, 3)
        Images of a drawing of straight, non-crossing lines (e.g. a sheet of parallel
        stripes, shot in two or more orientations) filling the image.
    min_points : int
        Minimum number of edge points of a chain.

    Returns
    -------
    InternalResult

    Raises
    ------
    ValueError
        When fewer than 3 chains are found, or an image is not the camera's size.
    """
    chains: list[FloatArray] = []
    for img in images:
        if img.shape[:2] != (camera.height, camera.width):
            raise ValueError(
                f"image is {img.shape[1]}x{img.shape[0]}, "
                f"the camera's is {camera.width}x{camera.height}"
            )
        gray = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        chains.extend(edge_chains(np.asarray(gray, dtype=np.uint8), min_points=min_points))
    if len(chains) < 3:
        raise ValueError(f"found {len(chains)} straight-line edge chains, need at least 3")
    x0 = np.array([camera.k1, camera.center_px[0], camera.center_px[1]], dtype=np.float64)
    rmax2 = (0.5 * camera.width * camera.pixel_size_mm[0]) ** 2 + (
        0.5 * camera.height * camera.pixel_size_mm[1]
    ) ** 2
    k1_bound = 1.0 / (3.0 * rmax2)
    lo = np.array([-0.9 * k1_bound, 0.25 * camera.width, 0.25 * camera.height])
    hi = np.array([5.0 * k1_bound, 0.75 * camera.width, 0.75 * camera.height])
    x0 = np.clip(x0, lo + 1e-9, hi - 1e-9)
    # SciPy's optimizer loads with a calibration: reading a camera file needs none
    from scipy.optimize import least_squares  # type: ignore[import-untyped, unused-ignore]

    sol = least_squares(
        lambda p: _straightness_residuals(camera, chains, p),
        x0,
        bounds=(lo, hi),
        x_scale=np.array([0.1 * k1_bound, 10.0, 10.0]),
        method="trf",
        loss="soft_l1",
        f_scale=0.01,
    )
    k1, cx, cy = (float(v) for v in sol.x)
    out = camera.with_internal(k1, (cx, cy))

    def rms_px(cam: Camera) -> float:
        res = _straightness_residuals(cam, chains, np.array([cam.k1, *cam.center_px]))
        # back to pixels: residuals are over the spread; rescale with each chain's spread
        q_sizes = [len(c) for c in chains]
        spreads = np.repeat(
            [float(np.sqrt(np.linalg.eigvalsh(np.cov(c.T)).max())) for c in chains], q_sizes
        )
        return float(np.sqrt(np.mean((res * spreads) ** 2)))

    return InternalResult(
        camera=out,
        k1=k1,
        center_px=(cx, cy),
        chains=len(chains),
        points=int(sum(len(c) for c in chains)),
        rms_before_px=rms_px(camera.with_internal(0.0, camera.center_px)),
        rms_after_px=rms_px(out),
    )


# --------------------------------------------------------------------------- external


@dataclass(frozen=True, slots=True, eq=False)
class ExternalResult:
    """Result of :func:`calibrate_external`.

    Attributes
    ----------
    camera : Camera
        The input camera with the new mount.
    xyz : tuple of float
        Mount position, ``base`` frame, metres.
    rpy : tuple of float
        Mount orientation, radians.
    rms_px : float
        RMS reprojection error of the points, pixels.
    """

    camera: Camera
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    rms_px: float


def _mount_from_pnp(rvec: FloatArray, tvec: FloatArray) -> tuple[FloatArray, FloatArray]:
    r_opt_robot, _ = cv2.Rodrigues(rvec)
    r_robot_opt = np.asarray(r_opt_robot, dtype=np.float64).T
    pos = -r_robot_opt @ np.asarray(tvec, dtype=np.float64).reshape(3)
    r_robot_body = r_robot_opt @ R_BODY_OPTICAL.T
    return pos, np.array(rpy_from_matrix(r_robot_body))


def calibrate_external(
    camera: Camera, pixels: ArrayLike, ground: ArrayLike
) -> ExternalResult:
    """Find the camera mount from image points of known ground points.

    Parameters
    ----------
    camera : Camera
        Its internal parameters (``k1``, centre, focal length, pixel size) are used;
        its mount is the fallback start if ``cv2.solvePnP`` fails.
    pixels : array_like, shape (N, 2)
        Distorted pixel coordinates ``(i, j)`` of the points, ``N >= 4``.
    ground : array_like, shape (N, 2) or (N, 3)
        The same points in the ``base`` frame, metres (``(N, 2)``: on the ground, Z = 0).

    Returns
    -------
    ExternalResult

    Raises
    ------
    ValueError
        With fewer than 4 points, mismatched shapes, or collinear ground points.
    """
    pix = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    g = np.asarray(ground, dtype=np.float64)
    if g.ndim != 2 or g.shape[1] not in (2, 3):
        raise ValueError("ground points must have shape (N, 2) or (N, 3)")
    if g.shape[1] == 2:
        g = np.column_stack([g, np.zeros(len(g))])
    if len(pix) != len(g):
        raise ValueError(f"{len(pix)} pixel points but {len(g)} ground points")
    if len(pix) < 4:
        raise ValueError(f"need at least 4 points, got {len(pix)}")
    centred = g - g.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    if sv[1] < 1e-6 * max(sv[0], 1e-12):
        raise ValueError("the ground points are collinear: the mount is not determined")
    ideal = camera.distorted_to_ideal(pix) / camera.focal_length_mm
    start_xyz = np.array(camera.mount_xyz)
    start_rpy = np.array(camera.mount_rpy)
    ok, rvec, tvec = cv2.solvePnP(
        g.reshape(-1, 1, 3), ideal.reshape(-1, 1, 2), np.eye(3), None,
        flags=cv2.SOLVEPNP_IPPE if len(g) >= 4 else cv2.SOLVEPNP_ITERATIVE,
    )
    if ok:
        xyz_p, rpy_p = _mount_from_pnp(np.asarray(rvec, np.float64), np.asarray(tvec, np.float64))
        if np.all(np.isfinite(xyz_p)) and xyz_p[2] > 0.0:
            start_xyz, start_rpy = xyz_p, rpy_p

    def resid(p: FloatArray) -> FloatArray:
        cam = camera.with_mount((p[0], p[1], p[2]), (p[3], p[4], p[5]))
        proj, valid = cam.project(g)
        r = proj - pix
        r[~valid] = 1e3
        return np.asarray(r.ravel(), dtype=np.float64)

    # SciPy's optimizer loads with a calibration: reading a camera file needs none
    from scipy.optimize import least_squares  # type: ignore[import-untyped, unused-ignore]

    sol = least_squares(resid, np.concatenate([start_xyz, start_rpy]), method="lm")
    p = sol.x
    xyz = (float(p[0]), float(p[1]), float(p[2]))
    rpy = (float(p[3]), float(p[4]), float(p[5]))
    rpy = (
        math.atan2(math.sin(rpy[0]), math.cos(rpy[0])),
        rpy[1],
        math.atan2(math.sin(rpy[2]), math.cos(rpy[2])),
    )
    out = camera.with_mount(xyz, rpy)
    rms = float(np.sqrt(np.mean(resid(np.array([*xyz, *rpy])) ** 2)))
    return ExternalResult(camera=out, xyz=xyz, rpy=rpy, rms_px=rms)


# --------------------------------------------------------------------------- colours


def _hue_range(h: NDArray[np.int64], lo_pct: float, hi_pct: float) -> tuple[int, int]:
    """Circular percentile range of OpenCV hues (0-179); full range when spread out."""
    ang = h.astype(np.float64) * (2.0 * math.pi / 180.0)
    mean = math.atan2(float(np.mean(np.sin(ang))), float(np.mean(np.cos(ang))))
    centre = mean * 180.0 / (2.0 * math.pi)
    dev = np.mod(h.astype(np.float64) - centre + 90.0, 180.0) - 90.0
    a, b = np.percentile(dev, [lo_pct, hi_pct])
    if b - a >= 150.0:
        return (0, 179)
    lo = math.floor(centre + a + 1e-6) % 180
    hi = math.ceil(centre + b - 1e-6) % 180
    return (lo, hi)


def fit_color_class(
    name: str, hsv: NDArray[np.uint8], coverage: float = 0.98
) -> ColorClass:
    """A box class around HSV samples: the central ``coverage`` of each channel.

    Parameters
    ----------
    name : str
    hsv : ndarray of uint8, shape (N, 3)
        OpenCV HSV samples of the class.
    coverage : float
        Share of the samples inside each channel's range (hue taken circularly).

    Returns
    -------
    ColorClass

    Raises
    ------
    ValueError
        With no samples or a coverage outside (0, 1].
    """
    if len(hsv) == 0:
        raise ValueError(f"class {name!r} has no sample pixels")
    if not 0.0 < coverage <= 1.0:
        raise ValueError(f"coverage must be in (0, 1], got {coverage}")
    lo_pct = 50.0 * (1.0 - coverage)
    hi_pct = 100.0 - lo_pct
    h_lo, h_hi = _hue_range(hsv[:, 0].astype(np.int64), lo_pct, hi_pct)
    s_lo, s_hi = (int(v) for v in np.percentile(hsv[:, 1], [lo_pct, hi_pct]))
    v_lo, v_hi = (int(v) for v in np.percentile(hsv[:, 2], [lo_pct, hi_pct]))
    return ColorClass(name, h_lo, h_hi, s_lo, s_hi, v_lo, v_hi)


def _f1(cls: ColorClass, pos: NDArray[np.uint8], neg: NDArray[np.uint8]) -> float:
    tp = float(np.count_nonzero(cls.contains(pos)))
    fp = float(np.count_nonzero(cls.contains(neg)))
    fn = float(len(pos)) - tp
    return 0.0 if tp == 0.0 else 2.0 * tp / (2.0 * tp + fp + fn)


def _refine(
    cls: ColorClass, pos: NDArray[np.uint8], neg: NDArray[np.uint8], rounds: int = 3
) -> ColorClass:
    """Coordinate ascent of the F1 score over the six bounds (never wrapping s or v)."""
    best = cls
    best_f = _f1(best, pos, neg)
    fields = ("h_lo", "h_hi", "s_lo", "s_hi", "v_lo", "v_hi")
    for _ in range(rounds):
        improved = False
        for fname in fields:
            top = 179 if fname.startswith("h") else 255
            cur = int(getattr(best, fname))
            for step in (-24, -12, -6, -3, -1, 1, 3, 6, 12, 24):
                val = cur + step
                if not 0 <= val <= top:
                    continue
                vals = {f: int(getattr(best, f)) for f in fields}
                vals[fname] = val
                if vals["s_lo"] > vals["s_hi"] or vals["v_lo"] > vals["v_hi"]:
                    continue
                if (best.h_lo <= best.h_hi) and vals["h_lo"] > vals["h_hi"]:
                    continue  # do not turn a plain hue range into a wrapping one
                cand = ColorClass(cls.name, **vals)
                f = _f1(cand, pos, neg)
                if f > best_f + 1e-9:
                    best, best_f, improved = cand, f, True
        if not improved:
            break
    return best


def calibrate_colors(
    image_bgr: NDArray[np.uint8],
    samples: Mapping[str, NDArray[np.bool_]],
    coverage: float = 0.98,
    refine: bool = True,
    max_samples: int = 40000,
    seed: int = 0,
    blur_px: int = 0,
) -> tuple[ColorClass, ...]:
    """Tune HSV box classes from labelled pixels of an image.

    Parameters
    ----------
    image_bgr : ndarray of uint8, shape (H, W, 3)
    samples : mapping of str to ndarray of bool, shape (H, W)
        For each class name, the pixels that show it (a region or a mask).
    coverage : float
        Starting box: the central ``coverage`` of the samples' values on each channel.
    refine : bool
        Then move each bound to maximize the class's F1 score against the samples of
        the other classes (the box filter's best separation of the labelled pixels).
    max_samples : int
        At most this many pixels of each class are used (a seeded random subset).
    seed : int
    blur_px : int
        Gaussian blur (odd kernel size, pixels; 0 for none) applied first, as the
        extraction's ``ExtractConfig.blur_px`` will.

    Returns
    -------
    tuple of ColorClass
        In the order of ``samples``.

    Raises
    ------
    ValueError
        When a mask is not the image's size or holds no pixel.
    """
    src = image_bgr
    if blur_px > 1:
        src = np.asarray(cv2.GaussianBlur(image_bgr, (blur_px, blur_px), 0), dtype=np.uint8)
    hsv = np.asarray(cv2.cvtColor(src, cv2.COLOR_BGR2HSV), dtype=np.uint8)
    rng = np.random.default_rng(seed)
    per: dict[str, NDArray[np.uint8]] = {}
    for name, mask in samples.items():
        if mask.shape != hsv.shape[:2]:
            raise ValueError(
                f"class {name!r}: mask is {mask.shape[1]}x{mask.shape[0]}, "
                f"image is {hsv.shape[1]}x{hsv.shape[0]}"
            )
        px = hsv[mask]
        if len(px) == 0:
            raise ValueError(f"class {name!r} has no sample pixels")
        if len(px) > max_samples:
            px = px[rng.choice(len(px), max_samples, replace=False)]
        per[name] = np.asarray(px, dtype=np.uint8)
    out = []
    for name, px in per.items():
        cls = fit_color_class(name, px, coverage)
        if refine and len(per) > 1:
            neg = np.vstack([v for k, v in per.items() if k != name])
            cls = _refine(cls, px, neg)
        out.append(cls)
    return tuple(out)
