"""3 x 3 matrices in plain floats: tuples of three rows.

For the per-cycle arithmetic of a pose filter (:mod:`fusion.merge`, the odometry's
calibration in :mod:`localizers.odometry_calib`): at this size each product written out
costs less than the calls of numpy, whose BLAS may round the last bit otherwise. A (k, 3)
or (k, k) matrix, ``k < 3``, is padded with zeros (:func:`pad`), which add nothing to a
sum.
"""

from __future__ import annotations

from collections.abc import Sequence

__all__ = ["EYE", "ZERO", "ZERO_ROW", "Mat", "Row", "eigenvalues_above", "inverse", "mul",
           "pad", "plus", "quad", "scale", "times", "transposed"]

Row = tuple[float, float, float]
Mat = tuple[Row, Row, Row]
ZERO_ROW: Row = (0.0, 0.0, 0.0)
ZERO: Mat = (ZERO_ROW, ZERO_ROW, ZERO_ROW)
EYE: Mat = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


def pad(m: Sequence[Sequence[float]]) -> Mat:
    """A (k, 3) or (k, k) matrix, ``1 <= k <= 3``, as 3 x 3: zeros beyond its rows and
    columns."""
    k = len(m)
    if k == 3:
        (a, b, c), (d, e, f), (g, h, i) = m
        return ((a, b, c), (d, e, f), (g, h, i))
    if k == 2:
        r0, r1 = m
        if len(r0) == 2:
            return ((r0[0], r0[1], 0.0), (r1[0], r1[1], 0.0), ZERO_ROW)
        (a, b, c), (d, e, f) = r0, r1
        return ((a, b, c), (d, e, f), ZERO_ROW)
    (r0,) = m
    if len(r0) == 1:
        return ((r0[0], 0.0, 0.0), ZERO_ROW, ZERO_ROW)
    a, b, c = r0
    return ((a, b, c), ZERO_ROW, ZERO_ROW)


def mul(A: Mat, B: Mat) -> Mat:
    """``A B``."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = A
    (b00, b01, b02), (b10, b11, b12), (b20, b21, b22) = B
    return (
        (a00 * b00 + a01 * b10 + a02 * b20, a00 * b01 + a01 * b11 + a02 * b21,
         a00 * b02 + a01 * b12 + a02 * b22),
        (a10 * b00 + a11 * b10 + a12 * b20, a10 * b01 + a11 * b11 + a12 * b21,
         a10 * b02 + a11 * b12 + a12 * b22),
        (a20 * b00 + a21 * b10 + a22 * b20, a20 * b01 + a21 * b11 + a22 * b21,
         a20 * b02 + a21 * b12 + a22 * b22),
    )


def transposed(A: Mat) -> Mat:
    """``A^T``."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = A
    return ((a00, a10, a20), (a01, a11, a21), (a02, a12, a22))


def plus(A: Mat, s: float, B: Mat) -> Mat:
    """``A + s B``; with ``s = 1`` or ``-1`` exactly ``A + B`` or ``A - B`` (a product by
    one or minus one is exact)."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = A
    (b00, b01, b02), (b10, b11, b12), (b20, b21, b22) = B
    return ((a00 + s * b00, a01 + s * b01, a02 + s * b02),
            (a10 + s * b10, a11 + s * b11, a12 + s * b12),
            (a20 + s * b20, a21 + s * b21, a22 + s * b22))


def scale(s: float, A: Mat) -> Mat:
    """``s A``."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = A
    return ((s * a00, s * a01, s * a02), (s * a10, s * a11, s * a12),
            (s * a20, s * a21, s * a22))


def quad(v: Sequence[float], A: Mat) -> float:
    """``v^T A v``, as ``(v^T A) v``."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = A
    v0, v1, v2 = v
    return ((v0 * a00 + v1 * a10 + v2 * a20) * v0 + (v0 * a01 + v1 * a11 + v2 * a21) * v1
            + (v0 * a02 + v1 * a12 + v2 * a22) * v2)


def inverse(m: Mat, k: int) -> Mat | None:
    """The inverse of the top-left (k, k) block of the symmetric 3 x 3 ``m``, ``1 <= k <= 3``
    (padded with zeros, as :func:`pad` pads it), by its adjugate; None when the block is
    (numerically) singular: its determinant at most ``1e-12`` times the ``k``-th power of
    its mean diagonal."""
    if k == 1:
        v = m[0][0]
        return ((1.0 / v, 0.0, 0.0), ZERO_ROW, ZERO_ROW) if v > 0.0 else None
    if k == 2:
        (a, b, _), (c, d, _), _ = m
        scale = 0.5 * (a + d)
        det = a * d - b * c
        if not (scale > 0.0 and det > 1e-12 * scale**2):
            return None
        return ((d / det, -b / det, 0.0), (-c / det, a / det, 0.0), ZERO_ROW)
    (a, b, c), (d, e, f), (g, h, i) = m
    scale = (a + e + i) / 3.0
    A, B, C = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * A + b * B + c * C
    if not (scale > 0.0 and det > 1e-12 * scale**3):
        return None
    return (
        (A / det, (c * h - b * i) / det, (b * f - c * e) / det),
        (B / det, (a * i - c * g) / det, (c * d - a * f) / det),
        (C / det, (b * g - a * h) / det, (a * e - b * d) / det),
    )


def times(A: Mat, v: Sequence[float]) -> Row:
    """``A v``."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = A
    v0, v1, v2 = v
    return (a00 * v0 + a01 * v1 + a02 * v2, a10 * v0 + a11 * v1 + a12 * v2,
            a20 * v0 + a21 * v1 + a22 * v2)


def eigenvalues_above(A: Mat, low: float) -> bool:
    """Whether every eigenvalue of the symmetric ``A`` exceeds ``low`` (up to rounding):
    the pivots of the ``L D L^T`` factorization of ``A - low I`` are all positive (False
    when any entry is NaN). Only the upper triangle is read.

    The pivots stay accurate where the principal minors do not: ``A`` of rank one (the
    covariance a single-row update removes) minus a ``low`` just below zero has two
    eigenvalues near zero, whose product the 3 x 3 determinant loses to rounding."""
    a = A[0][0] - low
    if not a > 0.0:
        return False
    xy, xz = A[0][1], A[0][2]
    d1 = (A[1][1] - low) - xy * xy / a
    if not d1 > 0.0:
        return False
    e = A[1][2] - xz * xy / a
    return bool((A[2][2] - low) - xz * xz / a - e * e / d1 > 0.0)
