"""Segments fitted, merged, split, snapped and named: the steps both extractions share.

Segments are rows ``[x0, y0, x1, y1]`` (metres); the cells they are fitted to are weighted
points (positions (N, 2) in the segments' frame, weights (N,): hits).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from fusion.types import (
    FieldMap,
    FloatArray,
    Segment,
)

__all__ = [
    "merge_collinear",
    "refit_segments",
    "segment_rows",
    "segments_to_map",
    "snap_corners",
    "split_bent",
]


def segment_rows(segs: FloatArray) -> FloatArray:
    """Segments as a new float64 array of rows ``[x0, y0, x1, y1]``, shape (M, 4), that the
    caller may change without changing ``segs``."""
    return np.asarray(segs, dtype=np.float64).reshape(-1, 4).copy()


def _tls(p: FloatArray, w: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
    """Weighted total least squares line of points (N, 2) with weights (N,) or None.

    Returns (the weighted centroid, a point on the line; its unit direction).
    """
    if w is None:
        w = np.ones(len(p))
    c = (w[:, None] * p).sum(axis=0) / w.sum()
    q = (p - c) * np.sqrt(w)[:, None]
    _, _, vt = np.linalg.svd(q, full_matrices=False)
    return c, vt[0]


def refit_segments(segs: FloatArray, pts: FloatArray, wts: FloatArray,
                   tolerance: float) -> FloatArray:
    """Refit every segment's line to the weighted cell points along it; keep its extent.

    A merged segment runs along the length-weighted mean of its pieces, which can sit a
    centimetre or two off the hits. Each segment is refitted by weighted total least
    squares to the points within ``tolerance`` of it and between its ends, twice, the
    second time within ``tolerance / 2`` of the first fit (a thick wall or furniture
    beside it pulls less); its ends are projected onto the new line. A segment with fewer
    than 3 such points is kept as it is.

    Parameters
    ----------
    segs : ndarray, shape (M, 4)
        ``[x0, y0, x1, y1]``, metres, the grid frame of ``pts``.
    pts : ndarray, shape (N, 2)
        Cell points (hit centroids, or cell centres), same frame.
    wts : ndarray, shape (N,)
        Their weights (hits).
    tolerance : float
        Metres.

    Returns
    -------
    ndarray, shape (M, 4)
        The segments in their order, each on its refitted line between its projected ends
        (as it was where fewer than 3 points lie along it).
    """
    s = segment_rows(segs)
    for k in range(len(s)):
        a, b = s[k, 0:2], s[k, 2:4]
        c, u = 0.5 * (a + b), b - a
        half = 0.5 * float(np.hypot(u[0], u[1]))
        if half <= 0.0:
            continue
        u = u / (2.0 * half)
        ok = True
        for band in (tolerance, 0.5 * tolerance):
            t = (pts - c) @ u
            d = (pts - c) @ np.array([-u[1], u[0]])
            m = (np.abs(d) <= band) & (np.abs(t) <= half)
            if int(m.sum()) < 3:
                ok = False
                break
            c_new, u_new = _tls(pts[m], wts[m])
            if u_new @ u < 0:
                u_new = -u_new
            # the new line through c_new; recentre on the old middle's projection
            c = c_new + ((c - c_new) @ u_new) * u_new
            u = u_new
        if ok:
            s[k, 0:2] = c - half * u
            s[k, 2:4] = c + half * u
    return s


def _band(seg: FloatArray, pts: FloatArray, tolerance: float, margin: float = 0.0
          ) -> tuple[FloatArray, FloatArray, NDArray[np.bool_], FloatArray, FloatArray, float]:
    """Cells within ``tolerance`` of a segment ``[x0, y0, x1, y1]`` and between its ends
    (extended by ``margin`` metres at each): (their positions along it from its start,
    across it, the mask; its start, its unit direction; its length)."""
    a, b = seg[0:2], seg[2:4]
    v = b - a
    length = float(np.hypot(v[0], v[1]))
    u = v / length if length > 0.0 else np.array([1.0, 0.0])
    t = (pts - a) @ u
    d = (pts - a) @ np.array([-u[1], u[0]])
    m = (np.abs(d) <= tolerance) & (t >= -margin) & (t <= length + margin)
    return t[m], d[m], m, a, u, length


def _worst_stretch(t: FloatArray, d: FloatArray, w: FloatArray, length: float,
                   stretch: float) -> float:
    """Largest weighted mean of ``|d|`` over the stretches of ``stretch`` metres along ``t``
    (``d`` measured from the cells' own weighted line), metres."""
    n_bins = max(1, int(length / stretch))
    k = np.clip((t / length * n_bins).astype(np.int64), 0, n_bins - 1)
    sw = np.bincount(k, weights=w, minlength=n_bins)
    sd = np.bincount(k, weights=w * d, minlength=n_bins)
    have = sw > 0.0
    return float(np.max(np.abs(sd[have] / sw[have]), initial=0.0))


def split_bent(segs: FloatArray, pts: FloatArray, wts: FloatArray, tolerance: float,
               max_bend: float, min_length: float, depth: int = 3) -> FloatArray:
    """Split segments that are not straight along their cells into straight pieces.

    Merging collinear pieces (:func:`merge_collinear`) can join two walls a step apart
    (a recess, a pillar's face) or the two arms of a slightly bent wall into one segment
    that lies on neither: it crosses from one to the other a few degrees off both, and a
    scan's line along one arm is then matched to it a few degrees off. For each segment,
    the weighted cells within ``tolerance`` of it and between its ends are fitted by one
    line; when the weighted mean offset of the cells from that line over some stretch of
    ``2 * tolerance`` (or more) exceeds ``max_bend``, the segment is cut where two lines
    fit the cells best (the least weighted sum of squared residuals, each piece at least
    ``min_length / 2`` long), each piece is refitted to its own cells, and the pieces are
    checked again (``depth`` times at most). Pieces shorter than ``min_length`` are left
    to the caller's length filter.

    Parameters
    ----------
    segs, pts, wts : ndarray
        The segments and the weighted cell points, as for :func:`refit_segments`.
    tolerance, max_bend, min_length : float
        Metres.
    depth : int
        Most splits of one segment in a row.

    Returns
    -------
    ndarray, shape (M', 4)
        ``M' >= M``: the straight segments as they were, the others replaced by pieces.
    """
    out: list[FloatArray] = []
    todo = [(np.asarray(r, dtype=np.float64), depth)
            for r in np.asarray(segs, dtype=np.float64).reshape(-1, 4)]
    stretch = 2.0 * tolerance
    while todo:
        seg, left = todo.pop()
        t, _, m, a, u, length = _band(seg, pts, tolerance)
        w = wts[m]
        if left <= 0 or len(t) < 6 or length < min_length:
            out.append(seg)
            continue
        c, uu = _tls(pts[m], w)
        off = (pts[m] - c) @ np.array([-uu[1], uu[0]])
        if _worst_stretch(t, off, w, length, stretch) <= max_bend:
            out.append(seg)
            continue
        order = np.argsort(t, kind="stable")
        ts, ps, ws = t[order], pts[m][order], w[order]
        cuts = np.arange(0.5 * min_length, length - 0.5 * min_length + 1e-9, 0.5 * stretch)
        best, best_cost = None, math.inf
        for cut in cuts:
            k = int(np.searchsorted(ts, cut))
            if k < 3 or len(ts) - k < 3:
                continue
            cost = _tls_cost(ps[:k], ws[:k]) + _tls_cost(ps[k:], ws[k:])
            if cost < best_cost:
                best, best_cost = float(cut), cost
        if best is None:
            out.append(seg)
            continue
        p_cut = a + best * u
        for piece in (np.concatenate([a, p_cut]), np.concatenate([p_cut, seg[2:4]])):
            fitted = refit_segments(piece[None, :], pts, wts, tolerance)[0]
            todo.append((fitted, left - 1))
    return np.asarray(out, dtype=np.float64).reshape(-1, 4)


def _tls_cost(p: FloatArray, w: FloatArray) -> float:
    """Weighted sum of squared distances of points (N, 2) to their weighted TLS line."""
    c = (w[:, None] * p).sum(axis=0) / w.sum()
    q = (p - c) * np.sqrt(w)[:, None]
    s = np.linalg.svd(q, compute_uv=False)
    return float(s[-1] ** 2)


def merge_collinear(
    segs: FloatArray, merge_angle: float, merge_distance: float, max_gap: float
) -> FloatArray:
    """Merge segments that continue or overlap one another on (nearly) the same line.

    Parameters
    ----------
    segs : ndarray, shape (M, 4)
        ``[x0, y0, x1, y1]``, metres, any frame.
    merge_angle : float
        Degrees.
    merge_distance, max_gap : float
        Metres (see :class:`~fusion.mapbuild.hough.ExtractParams`).

    Returns
    -------
    ndarray, shape (M', 4)
        ``M' <= M``; a merged segment runs along the length-weighted mean direction,
        through the length-weighted centre, between the extreme projections of the ends.
    """
    s = segment_rows(segs)
    tan = math.radians(merge_angle)
    while len(s) > 1:
        a, b = s[:, 0:2], s[:, 2:4]
        v = b - a
        ln = np.hypot(v[:, 0], v[:, 1])
        u = v / ln[:, None]
        ang = np.arctan2(u[:, 1], u[:, 0])
        dang = np.abs(np.mod(ang[:, None] - ang[None, :] + math.pi / 2, math.pi) - math.pi / 2)
        nrm = np.column_stack([-u[:, 1], u[:, 0]])
        # distance of j's ends to i's line, and the gap along i's direction
        da = np.abs(np.einsum("ik,ijk->ij", nrm, a[None, :, :] - a[:, None, :]))
        db = np.abs(np.einsum("ik,ijk->ij", nrm, b[None, :, :] - a[:, None, :]))
        ta = np.einsum("ik,ijk->ij", u, a[None, :, :] - a[:, None, :])
        tb = np.einsum("ik,ijk->ij", u, b[None, :, :] - a[:, None, :])
        jlo, jhi = np.minimum(ta, tb), np.maximum(ta, tb)
        gap = np.maximum(jlo - ln[:, None], -jhi)  # > 0: apart along the line
        ok = (dang <= tan) & (np.maximum(da, db) <= merge_distance) & (gap <= max_gap)
        ok = ok & ok.T
        np.fill_diagonal(ok, False)
        if not ok.any():
            break
        i, j = np.argwhere(ok)[0]
        ui, uj = u[i], u[j] if u[i] @ u[j] >= 0 else -u[j]
        d = ln[i] * ui + ln[j] * uj
        d /= np.hypot(d[0], d[1])
        centre = (ln[i] * (a[i] + b[i]) / 2 + ln[j] * (a[j] + b[j]) / 2) / (ln[i] + ln[j])
        ends = np.vstack([a[i], b[i], a[j], b[j]])
        t = (ends - centre) @ d
        new = np.concatenate([centre + t.min() * d, centre + t.max() * d])
        keep = np.ones(len(s), dtype=bool)
        keep[[i, j]] = False
        s = np.vstack([s[keep], new])
    return s


def snap_corners(segs: FloatArray, snap: float) -> FloatArray:
    """Move segment ends to the corners they stop short of (or overshoot).

    An end moves to the intersection of its line with another segment's line when the two
    cross at more than 30 degrees, the intersection is within ``snap`` metres of the end,
    and within ``snap`` of the other segment. The extraction leaves ends a cell or two off
    a corner (the first wall found claims the corner's cells); this puts them back.

    Parameters
    ----------
    segs : ndarray, shape (M, 4)
        ``[x0, y0, x1, y1]``, metres.
    snap : float
        Metres.

    Returns
    -------
    ndarray, shape (M, 4)
        The segments in their order, with the ends that snap moved onto their corners.
    """
    s = segment_rows(segs)
    m = len(s)
    if m < 2:
        return s
    a, b = s[:, 0:2].copy(), s[:, 2:4].copy()
    v = b - a
    ln = np.hypot(v[:, 0], v[:, 1])
    u = v / ln[:, None]
    cross = u[:, None, 0] * u[None, :, 1] - u[:, None, 1] * u[None, :, 0]  # sin of angle
    ok_pair = np.abs(cross) > 0.5
    np.fill_diagonal(ok_pair, False)
    w = a[None, :, :] - a[:, None, :]  # a_j - a_i
    with np.errstate(divide="ignore", invalid="ignore"):
        ti = (w[..., 0] * u[None, :, 1] - w[..., 1] * u[None, :, 0]) / cross  # along i
        tj = (w[..., 0] * u[:, None, 1] - w[..., 1] * u[:, None, 0]) / cross  # along j
    for end, t_end in ((0, 0.0), (1, None)):
        t_target = np.zeros(m) if t_end is not None else ln
        dist_i = np.abs(ti - t_target[:, None])
        out_j = np.maximum(np.maximum(-tj, tj - ln[None, :]), 0.0)
        cand = ok_pair & (dist_i <= snap) & (out_j <= snap)
        cand &= np.isfinite(ti)
        score = np.where(cand, dist_i, np.inf)
        best = np.argmin(score, axis=1)
        has = np.isfinite(score[np.arange(m), best])
        t_new = np.where(has, ti[np.arange(m), best], 0.0)  # no NaN where nothing snaps
        pt = a + t_new[:, None] * u
        if end == 0:
            s[has, 0:2] = pt[has]
        else:
            s[has, 2:4] = pt[has]
    return s


def segments_to_map(segs: FloatArray, name: str,
                    see_through: NDArray[np.bool_] | None = None) -> FieldMap:
    """A :class:`FieldMap` of ``wall`` segments ``w001, w002, ...`` from ``[x0, y0, x1, y1]`` rows.

    Coordinates are rounded to the millimetre (``field`` frame, metres); ``see_through``
    (one a row) marks the walls the scans see through.
    """
    seen = np.zeros(len(segs), dtype=bool) if see_through is None else see_through
    out = [
        Segment(f"w{k + 1:03d}", "wall", (round(float(r[0]), 3), round(float(r[1]), 3)),
                (round(float(r[2]), 3), round(float(r[3]), 3)), bool(seen[k]))
        for k, r in enumerate(segs)
    ]
    return FieldMap(name=name, segments=tuple(s for s in out if s.length > 0.0))
