"""Segments fitted to the scan points they explain, and split where those points bend away.

The line growing (:mod:`~fusion.mapbuild.grow`) fits each wall to the mean positions of
the grid cells within the tolerance of its line. A cell's mean is the mean of all its
hits, and the cells are cut off by the band in whole cells, so a wall whose hits spread
over two or three cells across it comes out a centimetre or two off the middle of its
hits, and a long segment stays on the line of its longest straight stretch where the
wall bends or steps. Both are near misses: points a few centimetres beyond the 5 cm of
the coverage. Here each segment is fitted again, to the scan points themselves:

1. **Refit** (:func:`fit_to_points`). Every point within ``band x tolerance`` of its
   nearest segment (and within that of its span) is given to that segment; each segment
   with at least ``min_points`` of them is refitted by total least squares to them and
   its ends are projected onto the new line. This is repeated ``rounds`` times: the
   points the moved segments now own are the next round's. The band is wider than the
   wall's half-width, so that a segment sitting off its hits sees the ones it misses on
   the far side and moves toward them; it is narrower than the gap between a wall's two
   faces or a wall and furniture beside it (a face that is seen is its own segment).
2. **Split** (:func:`split_to_points`). A segment's points are binned in stretches of
   ``stretch`` metres along it; when the mean offset of some stretch (of at least
   ``min_points`` points) from the segment's line exceeds ``bend x tolerance``, the wall
   bends or steps there: the segment is cut where two lines fit its points best (least
   sum of squared distances, each piece at least ``min_piece`` long), each piece is fitted
   to its own points and checked again, ``depth`` times at most. A wall straight within
   its noise is split only by chance, whatever its length: the tolerance is 2.5 standard
   deviations of the hits, so a stretch's mean has to stray 1.25 of them, 3.5 times the
   scatter of the mean of ``min_points`` (8) points.

The thresholds are multiples of the wall tolerance the builder measures on each log
(:func:`~fusion.mapbuild.grow.estimate_tolerance`), not numbers of a log.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fusion.mapbuild.coverage import nearest_segment
from fusion.mapbuild.segments import segment_rows
from fusion.types import FloatArray

__all__ = ["FitParams", "fit_to_points", "split_to_points"]


@dataclass(frozen=True, slots=True)
class FitParams:
    """Parameters of the fit to the scan points (multiples of the wall tolerance, or
    metres).

    Attributes
    ----------
    band : float
        Points within ``band x tolerance`` of a segment pull it.
    rounds : int
        Refits in a row (each with the points the moved segments then own).
    min_points : int
        A segment (or stretch) with fewer points is left as it is.
    bend : float
        A stretch whose mean offset from its segment's line exceeds ``bend x tolerance``
        splits it.
    stretch : float
        Length of the stretches the offsets are averaged over, metres.
    min_piece : float
        A split leaves pieces at least this long, metres.
    depth : int
        Most splits of one segment in a row.
    max_points : int
        At most about this many points are used (every k-th scan's).
    """

    band: float = 1.5
    rounds: int = 4
    min_points: int = 8
    bend: float = 0.5
    stretch: float = 0.25
    min_piece: float = 0.25
    depth: int = 3
    max_points: int = 800_000


def _owned(segs: FloatArray, points: FloatArray, band: float
           ) -> tuple[NDArray[np.int64], NDArray[np.int64], FloatArray, FloatArray]:
    """The points within ``band`` of their nearest segment and of its span: (their rows
    in ``points``, their segment's row, their position along it from its start, their
    signed offset across it), each of shape (K,)."""
    owner, _ = nearest_segment(points, segs, band)
    rows = np.flatnonzero(owner >= 0)
    o = owner[rows]
    a, b = segs[o, 0:2], segs[o, 2:4]
    e = b - a
    length = np.hypot(e[:, 0], e[:, 1])
    u = e / np.maximum(length, 1e-12)[:, None]
    rel = points[rows] - a
    t = rel[:, 0] * u[:, 0] + rel[:, 1] * u[:, 1]
    d = rel[:, 1] * u[:, 0] - rel[:, 0] * u[:, 1]
    ok = (np.abs(d) <= band) & (t >= -band) & (t <= length + band)
    return rows[ok], o[ok], t[ok], d[ok]


def _tls_rows(o: NDArray[np.int64], q: FloatArray, n: int
              ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Per row ``0..n-1``: the points ``q[o == row]``' count, centroid (n, 2) and TLS
    direction (n, 2), all at once."""
    w = np.bincount(o, minlength=n).astype(np.float64)
    safe = np.maximum(w, 1.0)
    mx = np.bincount(o, weights=q[:, 0], minlength=n) / safe
    my = np.bincount(o, weights=q[:, 1], minlength=n) / safe
    dx, dy = q[:, 0] - mx[o], q[:, 1] - my[o]
    cxx = np.bincount(o, weights=dx * dx, minlength=n)
    cxy = np.bincount(o, weights=dx * dy, minlength=n)
    cyy = np.bincount(o, weights=dy * dy, minlength=n)
    ang = 0.5 * np.arctan2(2.0 * cxy, cxx - cyy)
    return w, np.column_stack([mx, my]), np.column_stack([np.cos(ang), np.sin(ang)])


def _onto(segs: FloatArray, c: FloatArray, u: FloatArray) -> FloatArray:
    """Each segment's ends projected onto the line through ``c`` with direction ``u``
    (rows), the direction turned to keep the segment's."""
    a, b = segs[:, 0:2], segs[:, 2:4]
    flip = ((b - a) * u).sum(axis=1) < 0.0
    u = np.where(flip[:, None], -u, u)
    ta = ((a - c) * u).sum(axis=1)
    tb = ((b - c) * u).sum(axis=1)
    return np.column_stack([c + ta[:, None] * u, c + tb[:, None] * u])


def fit_to_points(segs: FloatArray, points: FloatArray, tolerance: float,
                  prm: FitParams | None = None) -> FloatArray:
    """Segments ``segs`` (M, 4) refitted to the points ``points`` (N, 2, same frame) they
    own (see the module's step 1); their number and order are kept."""
    prm = prm or FitParams()
    s = segment_rows(segs)
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(s) == 0 or len(p) == 0:
        return s
    band = prm.band * tolerance
    for _ in range(prm.rounds):
        rows, o, _, _ = _owned(s, p, band)
        w, c, u = _tls_rows(o, p[rows], len(s))
        ok = w >= prm.min_points
        s[ok] = _onto(s[ok], c[ok], u[ok])
    return s


def split_to_points(segs: FloatArray, points: FloatArray, tolerance: float,
                    prm: FitParams | None = None) -> FloatArray:
    """Segments ``segs`` (M, 4) with those whose points bend or step away from their line
    replaced by straight pieces (see the module's step 2); shape (M', 4), ``M' >= M``,
    the unsplit segments first, in their order."""
    prm = prm or FitParams()
    s = segment_rows(segs)
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if len(s) == 0 or len(p) == 0:
        return s
    rows, o, t, d = _owned(s, p, prm.band * tolerance)
    limit = prm.bend * tolerance
    # the stretches' mean offsets, all segments at once; only the bent ones are looked at
    nb = np.floor(np.maximum(t, 0.0) / prm.stretch).astype(np.int64)
    per = int(nb.max(initial=0)) + 1
    uk, inv, cnt = np.unique(o * per + nb, return_inverse=True, return_counts=True)
    mean = np.bincount(inv, weights=d) / cnt
    bent = np.unique(uk[(cnt >= prm.min_points) & (np.abs(mean) > limit)] // per)
    keep = np.ones(len(s), dtype=bool)
    keep[bent] = False
    out = [s[keep]]
    order = np.argsort(o, kind="stable")
    starts = np.searchsorted(o[order], bent)
    ends = np.searchsorted(o[order], bent, side="right")
    for k, a, b in zip(bent.tolist(), starts.tolist(), ends.tolist(), strict=True):
        out.append(_split_one(s[k], p[rows[order[a:b]]], limit, prm, prm.depth))
    return np.vstack(out).reshape(-1, 4)


def _line(q: FloatArray) -> tuple[FloatArray, FloatArray]:
    """TLS line of points (K, 2): centroid and unit direction."""
    c = q.mean(axis=0)
    _, _, vt = np.linalg.svd(q - c, full_matrices=False)
    return c, vt[0]


def _split_one(seg: FloatArray, q: FloatArray, limit: float, prm: FitParams,
               depth: int) -> FloatArray:
    """One segment and its points (K, 2): itself, or the pieces it splits into (rows)."""
    a, b = seg[0:2], seg[2:4]
    length = float(np.hypot(*(b - a)))
    if depth <= 0 or len(q) < 2 * prm.min_points or length < 2.0 * prm.min_piece:
        return seg[None, :]
    u = (b - a) / length
    c, v = _line(q)
    if v @ u < 0.0:
        v = -v
    t = (q - a) @ u
    d = (q - c) @ np.array([-v[1], v[0]])
    nb = np.clip(np.floor(t / prm.stretch).astype(np.int64), 0, None)
    cnt = np.bincount(nb)
    mean = np.bincount(nb, weights=d) / np.maximum(cnt, 1)
    if not np.any((cnt >= prm.min_points) & (np.abs(mean) > limit)):
        return seg[None, :]
    order = np.argsort(t, kind="stable")
    t, q = t[order], q[order] - c
    # the two lines' costs for every cut at once, from running sums of the points' moments
    cum = np.cumsum(np.column_stack([np.ones(len(q)), q[:, 0], q[:, 1], q[:, 0] ** 2,
                                     q[:, 0] * q[:, 1], q[:, 1] ** 2]), axis=0)
    k = np.arange(prm.min_points, len(q) - prm.min_points + 1)
    k = k[(t[k - 1] - t[0] >= prm.min_piece) & (t[-1] - t[np.minimum(k, len(t) - 1)]
                                                >= prm.min_piece)]
    if len(k) == 0:
        return seg[None, :]
    cost = _scatter_min(cum[k - 1]) + _scatter_min(cum[-1][None, :] - cum[k - 1])
    best = int(k[int(np.argmin(cost))])
    cut = 0.5 * (float(t[best - 1]) + float(t[best]))
    pieces = []
    for lo, hi, part in ((0.0, cut, q[:best]), (cut, length, q[best:])):
        pc, pv = _line(part)
        piece = np.concatenate([a + lo * u, a + hi * u])
        fitted = _onto(piece[None, :], (pc + c)[None, :], pv[None, :])[0]
        pieces.append(_split_one(fitted, part + c, limit, prm, depth - 1))
    return np.vstack(pieces)


def _scatter_min(m: FloatArray) -> FloatArray:
    """From running moments ``(n, x, y, xx, xy, yy)`` (K, 6): the sum of squared distances
    of each set of points to its TLS line (the scatter's smaller eigenvalue)."""
    n = m[:, 0]
    mx, my = m[:, 1] / n, m[:, 2] / n
    cxx = m[:, 3] - n * mx * mx
    cxy = m[:, 4] - n * mx * my
    cyy = m[:, 5] - n * my * my
    tr = 0.5 * (cxx + cyy)
    det = np.sqrt(np.maximum(0.25 * (cxx - cyy) ** 2 + cxy * cxy, 0.0))
    return np.asarray(np.maximum(tr - det, 0.0), dtype=np.float64)
