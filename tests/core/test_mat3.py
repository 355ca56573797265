"""The plain-float 3 x 3 helpers (fusion.mat3) against numpy."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from fusion.mat3 import Mat, eigenvalues_above, inverse, mul, plus, transposed

entries = st.floats(-3.0, 3.0, allow_nan=False)
matrices = st.lists(entries, min_size=9, max_size=9).map(lambda v: np.array(v).reshape(3, 3))


def as_mat(a: np.ndarray) -> Mat:
    (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = a.tolist()
    return ((a0, a1, a2), (b0, b1, b2), (c0, c1, c2))


@settings(max_examples=300, deadline=None)
@given(matrices, st.floats(-2.0, 2.0))
def test_eigenvalues_above_is_the_smallest_eigenvalue_compared(a: np.ndarray,
                                                               low: float) -> None:
    """Symmetric matrices whose smallest eigenvalue is clear of ``low`` by 1e-6: the
    principal minors say what numpy's eigenvalues say."""
    sym = a @ a.T - 2.0 * np.eye(3)  # eigenvalues from -2 up, some negative
    lam = float(np.linalg.eigvalsh(sym)[0])
    if abs(lam - low) < 1e-6:
        return
    assert eigenvalues_above(as_mat(sym), low) is (lam > low)


def test_eigenvalues_above_is_false_with_a_nan() -> None:
    m = ((1.0, 0.0, 0.0), (0.0, math.nan, 0.0), (0.0, 0.0, 1.0))
    assert not eigenvalues_above(m, -1.0)


def test_a_negative_off_diagonal_minor_is_seen() -> None:
    """Every diagonal entry and the determinant can be positive while a 2 x 2 minor is
    not: two negative eigenvalues."""
    m = np.array([[1.0, 3.0, 3.0], [3.0, 1.0, 3.0], [3.0, 3.0, 1.0]])  # 7, -2, -2
    assert float(np.linalg.det(m)) > 0.0
    assert not eigenvalues_above(as_mat(m), 0.0)


@settings(max_examples=100, deadline=None)
@given(matrices, matrices)
def test_products_sums_and_inverse_match_numpy(a: np.ndarray, b: np.ndarray) -> None:
    A, B = as_mat(a), as_mat(b)
    np.testing.assert_allclose(mul(A, B), a @ b, atol=1e-12)
    np.testing.assert_allclose(transposed(A), a.T)
    np.testing.assert_allclose(plus(A, -0.5, B), a - 0.5 * b, atol=1e-12)
    spd = a @ a.T + np.eye(3)
    inv = inverse(as_mat(spd), 3)
    assert inv is not None
    np.testing.assert_allclose(np.array(inv) @ spd, np.eye(3), atol=1e-9)


def joseph(P: np.ndarray, H: np.ndarray, R: np.ndarray) -> np.ndarray:
    """The Joseph-form covariance after a Kalman update with rows ``H`` and noise ``R``."""
    K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
    A = np.eye(3) - K @ H
    out: np.ndarray = A @ P @ A.T + K @ R @ K.T
    return out


@settings(max_examples=300, deadline=None)
@given(matrices, st.integers(0, 2), st.floats(1e-6, 1.0))
def test_a_single_row_update_shrinks_by_a_rank_one_matrix_it_accepts(
        a: np.ndarray, row: int, r: float) -> None:
    """``P - P+`` of a one-row update has rank one: two eigenvalues at zero, within
    rounding, which a tolerance of 1e-9 of the largest variance must accept (the odometry
    calibration's check; the determinant of ``A - low I`` loses their product to
    rounding, the factorization's pivots do not)."""
    P = a @ a.T + 1e-3 * np.eye(3)
    H = np.eye(3)[row:row + 1]
    shrink = P - joseph(P, H, np.array([[r]]))
    top = float(np.max(np.diag(P)))
    assert eigenvalues_above(as_mat(shrink), -1e-9 * top)
    # the pose a millionth of its largest variance less certain elsewhere: refused
    assert not eigenvalues_above(as_mat(shrink - 1e-6 * top * np.eye(3)), -1e-9 * top)
