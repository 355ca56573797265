"""Range data extraction (the paper's section 4.2): image -> points on the ground, robot frame.

The chain, vectorized over the whole image:

1. **Classify** every pixel with the camera's HSV box filter into ``green``, ``white`` or
   neither (:meth:`ColorClass.contains`, done with ``cv2.inRange``).
2. **Correlate** along every image column and every image row with a step template:
   for the gap between pixels ``r`` and ``r + 1`` the score of a green-to-white boundary
   is ``G(r-k+1..r) * W(r+1..r+k) / k**2`` (the share of green pixels in the ``k``
   before times the share of white pixels in the ``k`` after), and the same for
   white-to-green. Boundaries are the local maxima above a threshold, placed to a
   sub-pixel position by a parabola through the score.
3. **Pair** the boundaries of each column (and row): a green-white boundary followed by a
   white-green one within ``max_run_px`` is a white *run*. A run that is a line on the
   ground (its two ends, projected onto the ground, are at most ``max_line_width_m``
   apart) gives one point, the middle of its two ends on the ground: a point on the
   line's centre line. A white-above, green-below boundary of a column that ends no run
   is the base of a board (white board above the green carpet) and gives that point.
4. **Undistort and project** only those boundary points (not the image) with the camera
   model and ``Z = 0``: points in the ``base`` frame, metres.

:func:`image_to_points` runs the chain; :func:`detect` stops after step 3 in pixels
(for the line pixel mask, :func:`line_pixel_mask`, and for figures);
:func:`image_record_points` is the front end the engine calls on an ``image`` log record.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from fusion.types import FloatArray, ImageRecord, RangePointsRecord
from fusion.vision.camera import Camera, ColorClass

__all__ = [
    "Detections",
    "ExtractConfig",
    "classify",
    "detect",
    "field_top",
    "image_record_points",
    "image_to_points",
    "line_pixel_mask",
    "points_from_detections",
    "read_image",
]

IntArray = NDArray[np.int64]


@dataclass(frozen=True, slots=True)
class ExtractConfig:
    """Parameters of the extraction.

    Attributes
    ----------
    window : int
        ``k``, pixels on each side of a boundary in the correlation.
    threshold : float
        Minimum correlation score (0-1) of a boundary.
    max_run_px : float
        Longest white run (pixels along the scan) that can be a line.
    max_line_width_m : float
        Widest white run on the ground (metres) that is taken for a line.
    max_range_m : float
        Points farther from the robot than this are dropped, metres.
    green, white : str
        Names of the camera's colour classes for the carpet and the lines/boards.
    walls : bool
        Emit the base of boards (unpaired white-above-green column boundaries).
    field_boundary : bool
        Keep only boundaries below the field's top edge in each column (the first row,
        from the top, under which ``boundary_fill`` of ``boundary_rows`` pixels are
        green): drops white things beyond the field (walls of the hall, people).
    boundary_rows, boundary_fill : int
        Window (pixels) and the green pixels it needs, for the field boundary.
    blur_px : int
        Size of a Gaussian blur applied before classification (odd, pixels); 0 for
        none. Helps on real, textured carpet (use the same value in calibrate-colors).
    """

    window: int = 3
    threshold: float = 0.5
    max_run_px: float = 80.0
    max_line_width_m: float = 0.3
    max_range_m: float = 8.0
    green: str = "green"
    white: str = "white"
    walls: bool = True
    field_boundary: bool = True
    boundary_rows: int = 8
    boundary_fill: int = 6
    blur_px: int = 0

    def __post_init__(self) -> None:
        if not 1 <= self.window <= 15:
            raise ValueError(f"window must be 1..15 pixels, got {self.window}")
        if not 0.0 < self.threshold < 1.0:
            raise ValueError(f"threshold must be in (0, 1), got {self.threshold}")
        if self.blur_px < 0 or (self.blur_px > 0 and self.blur_px % 2 == 0):
            raise ValueError(f"blur_px must be 0 or odd, got {self.blur_px}")


@dataclass(frozen=True, slots=True, eq=False)
class Detections:
    """Boundaries found in one image, distorted pixel coordinates.

    Attributes
    ----------
    col_runs : ndarray, shape (A, 3)
        White runs along columns: ``(i, j_start, j_end)`` (column, first and last boundary
        row; sub-pixel, boundaries lie between pixel centres).
    row_runs : ndarray, shape (B, 3)
        White runs along rows: ``(j, i_start, i_end)``.
    wall_edges : ndarray, shape (C, 2)
        ``(i, j)`` of white-above-green boundaries that end no run (base of a board).
    """

    col_runs: FloatArray
    row_runs: FloatArray
    wall_edges: FloatArray


def read_image(path: str | Path) -> NDArray[np.uint8]:
    """Read an image file as BGR uint8, shape (H, W, 3).

    Raises
    ------
    FileNotFoundError
        When the file does not exist.
    ValueError
        When it exists but is not an image OpenCV can read.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such image file")
    img = cv2.imread(str(p), cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError(f"{p}: not an image OpenCV can read")
    return np.asarray(img, dtype=np.uint8)


def _in_range(hsv: NDArray[np.uint8], c: ColorClass) -> NDArray[np.uint8]:
    """0/1 uint8 mask of the class (cv2.inRange, with the hue wrap-around)."""
    if c.wraps:
        m1 = cv2.inRange(hsv, (c.h_lo, c.s_lo, c.v_lo), (179, c.s_hi, c.v_hi))
        m2 = cv2.inRange(hsv, (0, c.s_lo, c.v_lo), (c.h_hi, c.s_hi, c.v_hi))
        m = cv2.bitwise_or(m1, m2)
    else:
        m = cv2.inRange(hsv, (c.h_lo, c.s_lo, c.v_lo), (c.h_hi, c.s_hi, c.v_hi))
    return np.asarray(m // 255, dtype=np.uint8)


def classify(image_bgr: NDArray[np.uint8], classes: tuple[ColorClass, ...]) -> NDArray[np.uint8]:
    """Label each pixel with its colour class (the paper's HSV filter).

    Parameters
    ----------
    image_bgr : ndarray of uint8, shape (H, W, 3)
    classes : tuple of ColorClass
        In priority order: a pixel matching several classes gets the first.

    Returns
    -------
    ndarray of uint8, shape (H, W)
        ``0`` for no class, ``k + 1`` for ``classes[k]``.
    """
    hsv = np.asarray(cv2.cvtColor(image_bgr, cv2.COLOR_BGR2HSV), dtype=np.uint8)
    labels = np.zeros(image_bgr.shape[:2], dtype=np.uint8)
    for k in range(len(classes) - 1, -1, -1):
        m = _in_range(hsv, classes[k]).astype(bool)
        labels[m] = k + 1
    return labels


def _green_white(
    image_bgr: NDArray[np.uint8], camera: Camera, cfg: ExtractConfig
) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
    src = image_bgr
    if cfg.blur_px > 1:
        src = np.asarray(cv2.GaussianBlur(image_bgr, (cfg.blur_px, cfg.blur_px), 0), np.uint8)
    hsv = np.asarray(cv2.cvtColor(src, cv2.COLOR_BGR2HSV), dtype=np.uint8)
    green = _in_range(hsv, camera.color(cfg.green))
    white = _in_range(hsv, camera.color(cfg.white))
    white &= 1 - green  # a pixel in both classes is green (the carpet wins)
    return green, white


def _window_sums(a: NDArray[np.uint8], k: int) -> NDArray[np.uint8]:
    """``out[q] = a[q] + ... + a[q + k - 1]`` along axis 0, shape (h - k + 1, w)."""
    h = a.shape[0]
    out = a[0 : h - k + 1].copy()
    for m in range(1, k):
        out += a[m : h - k + 1 + m]
    return out


def _step_edges(
    wa: NDArray[np.uint8], wb: NDArray[np.uint8], k: int, thr: float
) -> tuple[IntArray, FloatArray]:
    """Boundaries from class ``a`` (before) to class ``b`` (after) along axis 0.

    ``wa``, ``wb`` are the window sums (:func:`_window_sums`) of the two class masks.
    The score of the gap ``r`` (between rows r and r+1) is ``wa[r-k+1] * wb[r+1]``, in
    units of ``1 / k**2``. Returns the column of each boundary and its sub-pixel
    coordinate along axis 0 (``r + 0.5 + offset``).
    """
    n = wa.shape[0] - k  # gaps r = k-1 .. h-1-k  ->  n = h - 2k + 1
    if n < 3:
        return np.zeros(0, dtype=np.int64), np.zeros(0)
    score = wa[0:n] * wb[k : k + n]  # uint8: k**2 <= 225
    mid = score[1:-1]
    peak = (mid > np.uint8(min(255, int(thr * k * k)))) & (mid >= score[:-2]) & (mid > score[2:])
    ri, ci = np.nonzero(peak)
    sm = score[ri, ci].astype(np.float64)
    s0 = score[ri + 1, ci].astype(np.float64)
    sp = score[ri + 2, ci].astype(np.float64)
    den = sm - 2.0 * s0 + sp
    safe = np.where(den < -1e-9, den, -1.0)
    off = np.clip(np.where(den < -1e-9, 0.5 * (sm - sp) / safe, 0.0), -0.5, 0.5)
    r = ri + k  # gap index of mid[ri] is (ri + 1) + (k - 1)
    return ci.astype(np.int64), r + 0.5 + off


def _runs(
    green: NDArray[np.uint8], white: NDArray[np.uint8], cfg: ExtractConfig
) -> tuple[FloatArray, FloatArray]:
    """White runs along axis 0 and the unpaired white-to-green boundaries.

    Returns ``runs`` (A, 3) as ``(column, start, end)`` and ``unpaired`` (C, 2) as
    ``(column, position)`` of white-then-green boundaries that close no run.
    """
    k = cfg.window
    wg_sum, ww_sum = _window_sums(green, k), _window_sums(white, k)
    c_gw, p_gw = _step_edges(wg_sum, ww_sum, k, cfg.threshold)
    c_wg, p_wg = _step_edges(ww_sum, wg_sum, k, cfg.threshold)
    col = np.concatenate([c_gw, c_wg])
    pos = np.concatenate([p_gw, p_wg])
    typ = np.concatenate([np.zeros(len(c_gw), np.int8), np.ones(len(c_wg), np.int8)])
    if len(col) == 0:
        return np.zeros((0, 3)), np.zeros((0, 2))
    order = np.lexsort((pos, col))
    col, pos, typ = col[order], pos[order], typ[order]
    pair = (
        (typ[:-1] == 0) & (typ[1:] == 1) & (col[:-1] == col[1:])
        & (pos[1:] - pos[:-1] <= cfg.max_run_px)
    )
    idx = np.nonzero(pair)[0]
    runs = np.stack([col[idx].astype(np.float64), pos[idx], pos[idx + 1]], axis=1)
    closed = np.zeros(len(col), dtype=bool)
    closed[idx + 1] = True
    lone = (typ == 1) & ~closed
    unpaired = np.stack([col[lone].astype(np.float64), pos[lone]], axis=1)
    return runs, unpaired


def field_top(green: NDArray[np.uint8], rows: int = 8, fill: int = 6) -> IntArray:
    """The field's top edge in each column: the first row from the top whose next
    ``rows`` pixels hold at least ``fill`` green ones (the image height when none).

    Parameters
    ----------
    green : ndarray of uint8 (0/1), shape (H, W)

    Returns
    -------
    ndarray of int, shape (W,)
    """
    h = green.shape[0]
    if h < rows:
        return np.full(green.shape[1], h, dtype=np.int64)
    ok = np.ascontiguousarray((_window_sums(green, rows) >= fill).T)
    top: IntArray = np.asarray(np.argmax(ok, axis=1), dtype=np.int64)
    top[~ok.any(axis=1)] = h
    return top


def _detect_masks(
    green: NDArray[np.uint8], white: NDArray[np.uint8], cfg: ExtractConfig
) -> Detections:
    col_runs, col_lone = _runs(green, white, cfg)  # along columns: axis 0 of the image
    row_runs, _ = _runs(np.ascontiguousarray(green.T), np.ascontiguousarray(white.T), cfg)
    walls = col_lone if cfg.walls else np.zeros((0, 2))
    if cfg.field_boundary:
        top = field_top(green, cfg.boundary_rows, cfg.boundary_fill).astype(np.float64)
        margin = cfg.window + 1.0
        col_runs = col_runs[col_runs[:, 1] >= top[col_runs[:, 0].astype(np.int64)] - margin]
        walls = walls[walls[:, 1] >= top[walls[:, 0].astype(np.int64)] - margin]
        if len(row_runs):
            r = row_runs[:, 0].astype(np.int64)
            a = np.clip(np.floor(row_runs[:, 1]).astype(np.int64), 0, green.shape[1] - 1)
            b = np.clip(np.ceil(row_runs[:, 2]).astype(np.int64), 0, green.shape[1] - 1)
            row_runs = row_runs[(r >= top[a] - margin) & (r >= top[b] - margin)]
    return Detections(col_runs=col_runs, row_runs=row_runs, wall_edges=walls)


def detect(
    image_bgr: NDArray[np.uint8], camera: Camera, config: ExtractConfig | None = None
) -> Detections:
    """Steps 1-3 of the chain: green-white boundaries and white runs, in pixels.

    The parameters are those of :func:`image_to_points` (the camera's colour classes
    ``config.green`` and ``config.white`` are used), and so is the ``KeyError`` of a camera
    that lacks one of them; the image's size is not checked.

    Returns
    -------
    Detections
    """
    cfg = config or ExtractConfig()
    green, white = _green_white(image_bgr, camera, cfg)
    return _detect_masks(green, white, cfg)


def line_pixel_mask(det: Detections, shape: tuple[int, int]) -> NDArray[np.bool_]:
    """Pixels inside the white runs of ``det`` (column and row runs), shape ``shape``.

    A run ``(c, a, b)`` covers the pixel centres strictly between its two boundaries.
    """
    h, w = shape
    out = np.zeros((h, w), dtype=bool)
    for runs, transpose in ((det.col_runs, False), (det.row_runs, True)):
        if len(runs) == 0:
            continue
        n_along = w if transpose else h
        n_across = h if transpose else w
        diff = np.zeros((n_along + 1, n_across), dtype=np.int32)
        c = runs[:, 0].astype(np.int64)
        a = np.clip(np.ceil(runs[:, 1]).astype(np.int64), 0, n_along)
        b = np.clip(np.floor(runs[:, 2]).astype(np.int64) + 1, 0, n_along)
        np.add.at(diff, (a, c), 1)
        np.add.at(diff, (b, c), -1)
        filled = np.cumsum(diff[:-1], axis=0) > 0
        out |= filled.T if transpose else filled
    return out


def _run_points(
    runs: FloatArray, camera: Camera, cfg: ExtractConfig, along_columns: bool
) -> FloatArray:
    if len(runs) == 0:
        return np.zeros((0, 2))
    if along_columns:
        pa = np.stack([runs[:, 0], runs[:, 1]], axis=1)
        pb = np.stack([runs[:, 0], runs[:, 2]], axis=1)
    else:
        pa = np.stack([runs[:, 1], runs[:, 0]], axis=1)
        pb = np.stack([runs[:, 2], runs[:, 0]], axis=1)
    ga, va = camera.ground_points(pa)
    gb, vb = camera.ground_points(pb)
    ok = va & vb
    ga, gb = ga[ok], gb[ok]
    width = np.hypot(ga[:, 0] - gb[:, 0], ga[:, 1] - gb[:, 1])
    keep = width <= cfg.max_line_width_m
    return np.asarray(0.5 * (ga[keep] + gb[keep]), dtype=np.float64)


def points_from_detections(
    det: Detections, camera: Camera, config: ExtractConfig | None = None
) -> FloatArray:
    """Step 4: the ground points of ``det`` in the ``base`` frame, metres, shape (N, 2)."""
    cfg = config or ExtractConfig()
    parts = [
        _run_points(det.col_runs, camera, cfg, along_columns=True),
        _run_points(det.row_runs, camera, cfg, along_columns=False),
    ]
    if len(det.wall_edges):
        g, v = camera.ground_points(det.wall_edges)
        parts.append(g[v])
    pts = np.vstack(parts) if parts else np.zeros((0, 2))
    if len(pts) == 0:
        return np.zeros((0, 2))
    r = np.hypot(pts[:, 0], pts[:, 1])
    keep = np.isfinite(r) & (r <= cfg.max_range_m)
    return np.ascontiguousarray(pts[keep], dtype=np.float64)


def image_to_points(
    image_bgr: NDArray[np.uint8], camera: Camera, config: ExtractConfig | None = None
) -> FloatArray:
    """The whole chain: a camera image to range points on the ground.

    Parameters
    ----------
    image_bgr : ndarray of uint8, shape (H, W, 3)
        The image as OpenCV reads it (BGR), of the camera's size.
    camera : Camera
        Calibrated camera with ``green`` and ``white`` colour classes.
    config : ExtractConfig, optional

    Returns
    -------
    ndarray, shape (N, 2)
        Points on field lines (their centre lines) and at the base of boards, ``base``
        frame (x forward, y left), metres. ``N`` may be 0.

    Raises
    ------
    ValueError
        When the image's size is not the camera's.
    KeyError
        When the camera lacks the ``green`` or ``white`` colour class.
    """
    if image_bgr.ndim != 3 or image_bgr.shape[:2] != (camera.height, camera.width):
        raise ValueError(
            f"image is {image_bgr.shape[1]}x{image_bgr.shape[0]}, "
            f"the camera's is {camera.width}x{camera.height}"
        )
    cfg = config or ExtractConfig()
    return points_from_detections(detect(image_bgr, camera, cfg), camera, cfg)


def image_record_points(
    record: ImageRecord,
    log_dir: str | Path,
    camera: Camera,
    config: ExtractConfig | None = None,
) -> RangePointsRecord:
    """The engine's front end: an ``image`` log record to a ``range_points`` record.

    Parameters
    ----------
    record : ImageRecord
        Its ``path`` is relative to ``log_dir`` unless absolute.
    log_dir : str or Path
        The folder of the log file.
    camera : Camera
    config : ExtractConfig, optional

    Returns
    -------
    RangePointsRecord
        Same ``t`` and ``line``; ``points`` in the ``base`` frame, metres, read-only.

    Raises
    ------
    FileNotFoundError, ValueError
        When the image is missing, unreadable or of the wrong size.
    """
    p = Path(record.path)
    if not p.is_absolute():
        p = Path(log_dir) / p
    pts = image_to_points(read_image(p), camera, config)
    pts.flags.writeable = False
    return RangePointsRecord(t=record.t, points=pts, line=record.line)

