"""Occupancy grids in the ``field`` frame: hits counted from placed scans, or a map_server map.

From a log, the placed scans' points are counted in cells of ``resolution`` metres
(:func:`accumulate`); from a map_server YAML, the image's occupied cells are thresholded as
map_server does (:func:`read_grid_yaml`, :func:`grid_from_image`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

from fusion.errors import InputError
from fusion.types import (
    FloatArray,
)
from fusion.yamlio import load_yaml, validate

__all__ = ["Grid", "GridYaml", "accumulate", "grid_from_image", "read_grid_yaml", "read_image"]


@dataclass(frozen=True, slots=True, eq=False)
class Grid:
    """An occupancy grid in the ``field`` frame.

    Attributes
    ----------
    occupied : ndarray of bool, shape (H, W)
        Row ``i`` is the ``i``-th row from the bottom (``y`` grows with ``i``), column ``j``
        the ``j``-th from the left.
    resolution : float
        Cell side, metres.
    origin : tuple of float
        Pose ``(x, y, yaw)`` of the lower-left corner of cell ``(0, 0)`` in the ``field``
        frame (metres, radians): as map_server's ``origin``.
    counts : ndarray, shape (H, W)
        Hits per cell (a log) or occupancy in ``[0, 1]`` (an image); for the preview.
    centroids : ndarray, shape (H, W, 2), or None
        Mean position of the hits in each cell, grid frame (metres; a log only). The
        segments are fitted to these, weighted by the hits, rather than to the cell
        centres: a wall crossing a cell off its centre, or a wall whose hits spill into the
        next row of cells, would otherwise sit up to half a cell off (the hits, not the
        cells, are the measurement).
    """

    occupied: NDArray[np.bool_]
    resolution: float
    origin: tuple[float, float, float]
    counts: FloatArray
    centroids: FloatArray | None = None

    def cell_centres(self) -> FloatArray:
        """Centres of the occupied cells in the grid's own frame (metres), shape (N, 2).

        Cell ``(i, j)`` covers ``[j res, (j + 1) res) x [i res, (i + 1) res)``: its centre
        is ``((j + 0.5) res, (i + 0.5) res)``.
        """
        i, j = np.nonzero(self.occupied)
        return np.column_stack([(j + 0.5) * self.resolution, (i + 0.5) * self.resolution])

    def cell_points(self) -> tuple[FloatArray, FloatArray]:
        """The occupied cells as weighted points, grid frame: positions (N, 2), weights (N,).

        With hit centroids (a log): each cell's mean hit position, weighted by its hits.
        Without (an image): the cell centres, weight 1. Same order as :meth:`cell_centres`.
        """
        i, j = np.nonzero(self.occupied)
        if self.centroids is None:
            return self.cell_centres(), np.ones(len(i))
        return (np.asarray(self.centroids[i, j], dtype=np.float64),
                np.asarray(self.counts[i, j], dtype=np.float64))

    def extent(self) -> tuple[float, float, float, float]:
        """``(xmin, xmax, ymin, ymax)`` of the grid in the ``field`` frame (yaw ignored)."""
        h, w = self.occupied.shape
        x0, y0 = self.origin[0], self.origin[1]
        return (x0, x0 + w * self.resolution, y0, y0 + h * self.resolution)


def accumulate(points: FloatArray, resolution: float, min_hits: int, margin: float = 1.0) -> Grid:
    """Count points in square cells and threshold them.

    Parameters
    ----------
    points : ndarray, shape (N, 2)
        ``field`` frame, metres.
    resolution : float
        Cell side, metres.
    min_hits : int
        A cell with at least this many points is occupied.
    margin : float
        Empty border around the points, metres.

    Returns
    -------
    Grid
        Axis-aligned (yaw 0), its origin at the points' lower-left corner less ``margin``.
    """
    if len(points) == 0:
        empty = np.zeros((1, 1))
        return Grid(empty.astype(bool), resolution, (0.0, 0.0, 0.0), empty)
    lo = points.min(axis=0) - margin
    hi = points.max(axis=0) + margin
    w = math.ceil((hi[0] - lo[0]) / resolution)
    h = math.ceil((hi[1] - lo[1]) / resolution)
    local = points - lo  # grid frame: cell (i, j) spans [j res, (j+1) res) x [i res, ...)
    j = np.clip(np.floor(local[:, 0] / resolution).astype(np.int64), 0, w - 1)
    i = np.clip(np.floor(local[:, 1] / resolution).astype(np.int64), 0, h - 1)
    flat = i * w + j
    counts = np.bincount(flat, minlength=h * w).astype(np.float64)
    sx = np.bincount(flat, weights=local[:, 0], minlength=h * w)
    sy = np.bincount(flat, weights=local[:, 1], minlength=h * w)
    hit = counts > 0
    cx = (np.arange(w)[None, :] + 0.5) * resolution * np.ones((h, 1))
    cy = (np.arange(h)[:, None] + 0.5) * resolution * np.ones((1, w))
    cen = np.stack([cx, cy], axis=2).reshape(h * w, 2)
    cen[hit, 0] = sx[hit] / counts[hit]
    cen[hit, 1] = sy[hit] / counts[hit]
    counts2 = counts.reshape(h, w)
    return Grid(counts2 >= min_hits, resolution, (float(lo[0]), float(lo[1]), 0.0), counts2,
                cen.reshape(h, w, 2))


def _cell_of(local: FloatArray, grid: Grid) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Row and column of the cell holding each point (grid frame, metres)."""
    h, w = grid.occupied.shape
    res = grid.resolution
    i = np.clip(np.floor(local[:, 1] / res).astype(np.int64), 0, h - 1)
    j = np.clip(np.floor(local[:, 0] / res).astype(np.int64), 0, w - 1)
    return i, j


class GridYaml(BaseModel):
    """A ROS map_server map YAML (``map_server``/``nav2_map_server`` format).

    ``image`` is relative to the YAML's folder; ``origin`` is the pose ``(x, y, yaw)`` of
    the lower-left pixel's corner; a pixel's occupancy is ``(255 - v) / 255``
    (``v / 255`` with ``negate: 1``), occupied above ``occupied_thresh``. ``mode: raw``
    takes ``v`` as a percentage (0..100) instead.
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    image: str
    resolution: Annotated[float, Field(gt=0.0)]
    origin: Annotated[list[float], Field(min_length=3, max_length=3)]
    occupied_thresh: Annotated[float, Field(ge=0.0, le=1.0)]
    free_thresh: Annotated[float, Field(ge=0.0, le=1.0)]
    negate: Literal[0, 1]
    mode: Literal["trinary", "scale", "raw"] = "trinary"


def read_grid_yaml(path: str | Path) -> tuple[GridYaml, Path]:
    """Read and check a map_server YAML; returns it and the image's resolved path.

    Raises
    ------
    InputError
        For a missing or unknown key, a wrong value (``file:line:col: key: message``), or an
        image that does not exist.
    """
    doc = load_yaml(path)
    model = validate(doc, GridYaml)
    image = Path(model.image)
    if not image.is_absolute():
        image = Path(path).parent / image
    if not image.is_file():
        line, col = doc.where(["image"])
        raise InputError.single(str(path), line, col, "image", f"no such image file: {image}")
    return model, image


def read_image(path: Path) -> FloatArray:
    """Grey levels ``0..255`` of a PGM (P2/P5, 8 or 16 bit) or PNG image, shape (H, W).

    Row 0 is the top of the image. Colour images are averaged over R, G, B (as map_server
    does); an alpha channel is ignored.
    """
    data = path.read_bytes()
    if data[:2] in (b"P5", b"P2"):
        return _read_pgm(data, str(path))
    import matplotlib.image as mpimg

    img = np.asarray(mpimg.imread(str(path)), dtype=np.float64)
    if img.ndim == 3:
        img = img[:, :, :3].mean(axis=2)
    if img.max(initial=0.0) <= 1.0:
        img = img * 255.0
    return img


def _read_pgm(data: bytes, name: str) -> FloatArray:
    """Parse a PGM: magic, width, height, maxval (comments allowed), then the pixels."""
    fields: list[bytes] = []
    pos = 2
    while len(fields) < 3:
        while pos < len(data) and data[pos:pos + 1].isspace():
            pos += 1
        if data[pos:pos + 1] == b"#":
            while pos < len(data) and data[pos:pos + 1] not in (b"\n", b"\r"):
                pos += 1
            continue
        start = pos
        while pos < len(data) and not data[pos:pos + 1].isspace():
            pos += 1
        if start == pos:
            raise InputError.single(name, 0, 0, "(file)", "truncated PGM header")
        fields.append(data[start:pos])
    try:
        w, h, maxval = (int(f) for f in fields)
    except ValueError:
        raise InputError.single(name, 0, 0, "(file)", "bad PGM header") from None
    pos += 1  # the single whitespace after maxval
    if data[:2] == b"P2":
        vals = np.array(data[pos:].split(), dtype=np.float64)
    else:
        dtype = np.dtype(">u2") if maxval > 255 else np.dtype(np.uint8)
        vals = np.frombuffer(data, dtype=dtype, count=w * h, offset=pos).astype(np.float64) \
            if len(data) - pos >= w * h * dtype.itemsize else np.zeros(0)
    if len(vals) < w * h:
        raise InputError.single(name, 0, 0, "(file)",
                                f"PGM holds fewer than {w} x {h} pixels")
    return vals[: w * h].reshape(h, w) * (255.0 / maxval)


def grid_from_image(values: FloatArray, spec: GridYaml) -> Grid:
    """The occupancy grid of an image (grey levels, row 0 at the top) per map_server rules."""
    v = np.flipud(values)  # row 0 at the bottom
    if spec.mode == "raw":
        occ = v / 100.0
        occupied = (v <= 100.0) & (occ > spec.occupied_thresh)
    else:
        occ = v / 255.0 if spec.negate else (255.0 - v) / 255.0
        occupied = occ > spec.occupied_thresh
    o = spec.origin
    return Grid(occupied, spec.resolution, (o[0], o[1], o[2]), occ)
