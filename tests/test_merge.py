"""Merge methods: replace, blend, inverse covariance, EKF gate; component masks; partial
measurements; equivalence with the filterpy EKF."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fusion.ekf import PoseEKF
from fusion.geometry import wrap_angle
from fusion.merge import (
    _CHI2_99,
    _EYE,
    _FLOAT,
    _IDENTITY,
    _MASK_ROWS,
    _METHODS,
    _ZERO_ROW,
    _ZEROS,
    MergeMethod,
    MergeResult,
    _add,
    _inverse,
    _Mat,
    _merge_small,
    _mul,
    _mul_t,
    _pad,
    _quad,
    _Row,
    _scale,
    _sub,
    _unchanged,
    constraint_of,
    merge,
)
from fusion.types import Constraint, FloatArray, Pose, Report, ReportStatus

PRIOR = np.array([1.0, 2.0, 0.3])
PRIOR_COV = np.diag([0.04, 0.09, 0.01])
ANG = np.array([False, False, True])


def full(z: list[float], R: np.ndarray) -> Constraint:
    return Constraint(np.eye(3), np.array(z), R, ANG)


def test_replace_takes_the_measurement_and_its_variance() -> None:
    R = np.diag([0.0001, 0.0004, 0.0009])
    r = merge(PRIOR, PRIOR_COV, full([1.1, 1.9, 0.25], R), "replace")
    assert r.applied
    assert r.pose == pytest.approx([1.1, 1.9, 0.25])
    assert r.cov == pytest.approx(R, abs=1e-12)
    assert r.correction == pytest.approx([0.1, -0.1, -0.05])


def test_blend_moves_a_fraction() -> None:
    R = np.diag([0.01, 0.01, 0.01])
    r = merge(PRIOR, PRIOR_COV, full([2.0, 2.0, 0.3], R), "blend", factor=0.25)
    assert r.pose == pytest.approx([1.25, 2.0, 0.3])
    # variance (1 - f)^2 P + f^2 R on x
    assert r.cov[0, 0] == pytest.approx(0.75**2 * 0.04 + 0.25**2 * 0.01)
    none = merge(PRIOR, PRIOR_COV, full([2.0, 2.0, 0.3], R), "blend", factor=0.0)
    assert none.pose == pytest.approx(PRIOR)
    with pytest.raises(ValueError, match=r"blend factor must be in \[0, 1\], got 1.5"):
        merge(PRIOR, PRIOR_COV, full([2.0, 2.0, 0.3], R), "blend", factor=1.5)


def test_inverse_covariance_is_information_weighted() -> None:
    R = np.diag([0.04, 0.01, 0.04])
    z = np.array([1.2, 1.8, 0.35])
    r = merge(PRIOR, PRIOR_COV, full(list(z), R), "inverse_covariance")
    info = np.linalg.inv(PRIOR_COV) + np.linalg.inv(R)
    cov = np.linalg.inv(info)
    assert r.cov == pytest.approx(cov, abs=1e-12)
    assert r.pose == pytest.approx(cov @ (np.linalg.inv(PRIOR_COV) @ PRIOR
                                          + np.linalg.inv(R) @ z), abs=1e-12)


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.floats(-0.5, 0.5), min_size=3, max_size=3),
    st.lists(st.floats(0.001, 0.2), min_size=3, max_size=3),
)
def test_inverse_covariance_equals_filterpy_ekf(dz: list[float], sig: list[float]) -> None:
    R = np.diag(np.square(sig))
    c = full(list(PRIOR + np.array(dz)), R)
    r = merge(PRIOR, PRIOR_COV, c, "inverse_covariance")
    ekf = PoseEKF(gate=math.inf)
    ekf.reset(PRIOR, PRIOR_COV)
    ekf.update_constraint(c)
    assert r.pose == pytest.approx(ekf.mean, abs=1e-9)
    assert r.cov == pytest.approx(ekf.cov, abs=1e-9)


def test_ekf_gate_refuses_improbable_measurements() -> None:
    R = np.diag([0.0001, 0.0001, 0.0001])
    r = merge(PRIOR, PRIOR_COV, full([3.0, 2.0, 0.3], R), "ekf")
    assert not r.applied
    assert r.pose == pytest.approx(PRIOR)
    assert r.reason == "gated: Mahalanobis^2 99.8 > 11.3"
    ok = merge(PRIOR, PRIOR_COV, full([1.05, 2.0, 0.3], R), "ekf")
    assert ok.applied


def test_components_limit_what_changes() -> None:
    R = np.diag([0.0001, 0.0001, 0.0001])
    r = merge(PRIOR, PRIOR_COV, full([1.5, 2.5, 0.5], R), "replace", components=["theta"])
    assert r.pose[:2] == pytest.approx(PRIOR[:2])
    assert r.pose[2] == pytest.approx(0.5)
    nothing = merge(PRIOR, PRIOR_COV, full([1.5, 2.5, 0.5], R), "replace", components=[])
    assert not nothing.applied
    assert nothing.reason == "no component may change"


def test_heading_only_measurement_changes_only_heading() -> None:
    c = Constraint(np.array([[0.0, 0.0, 1.0]]), np.array([math.radians(-179)]),
                   np.array([[1e-4]]), np.array([True]))
    prior = np.array([1.0, 2.0, math.radians(179)])
    r = merge(prior, PRIOR_COV, c, "replace")
    assert r.pose[:2] == pytest.approx(prior[:2])
    assert r.pose[2] == pytest.approx(math.radians(-179))
    assert r.correction[2] == pytest.approx(math.radians(2))


def test_line_constraint_moves_only_along_its_normal() -> None:
    n = np.array([math.cos(0.4), math.sin(0.4)])
    c = Constraint(np.array([[n[0], n[1], 0.0]]), np.array([n @ PRIOR[:2] + 0.2]),
                   np.array([[1e-4]]), np.array([False]))
    cov = np.diag([0.04, 0.04, 0.01])  # isotropic: the shift is exactly along n
    r = merge(PRIOR, cov, c, "replace")
    shift = r.pose[:2] - PRIOR[:2]
    assert shift == pytest.approx(0.2 * n, abs=1e-9)
    tangent = np.array([-n[1], n[0]])
    # the variance along the line is untouched, across it becomes the measurement's
    assert tangent @ r.cov[:2, :2] @ tangent == pytest.approx(0.04)
    assert n @ r.cov[:2, :2] @ n == pytest.approx(1e-4, rel=1e-6)


def test_constraint_of_pose_report() -> None:
    rep = Report("hough", 1.0, ReportStatus.POSE, Pose(1, 2, 3), np.eye(3) * 0.01)
    c = constraint_of(rep)
    assert c is not None
    assert c.z == pytest.approx([1, 2, 3])
    assert list(c.angular) == [False, False, True]
    assert constraint_of(Report("hough", 1.0, ReportStatus.NONE, reason="no points")) is None


def test_a_direction_the_estimate_is_certain_of_is_left_alone() -> None:
    # x is known exactly: replace takes y and theta from the measurement, keeps x
    P = np.diag([0.0, 0.09, 0.01])
    R = np.diag([0.0001, 0.0004, 0.0009])
    r = merge(PRIOR, P, full([1.5, 1.9, 0.25], R), "replace")
    assert r.applied
    assert r.pose == pytest.approx([1.0, 1.9, 0.25])
    assert r.cov[0, 0] == pytest.approx(0.0, abs=1e-15)
    assert r.cov[1, 1] == pytest.approx(0.0004)


@pytest.mark.parametrize("method", ["replace", "inverse_covariance", "ekf", "blend"])
def test_every_method_agrees_with_the_textbook_gain(method: str) -> None:
    # K = P H^T (H P H^T [+ R])^-1 computed with a solve, as the reference
    rng = np.random.default_rng(4)
    A = rng.normal(size=(3, 3))
    P = A @ A.T * 0.01 + np.eye(3) * 1e-3
    H = np.array([[0.6, 0.8, 0.0], [0.0, 0.0, 1.0]])
    R = np.diag([0.0004, 0.0009])
    z = H @ PRIOR + np.array([0.01, -0.005])
    inner = H @ P @ H.T + (R if method in ("inverse_covariance", "ekf") else 0.0)
    K = np.linalg.solve(inner, H @ P).T * (0.5 if method == "blend" else 1.0)
    c = Constraint(H, z, R, np.array([False, True]))
    r = merge(PRIOR, P, c, method, factor=0.5)  # type: ignore[arg-type]
    IKH = np.eye(3) - K @ H
    assert r.pose == pytest.approx(PRIOR + K @ (z - H @ PRIOR), abs=1e-12)
    assert r.cov == pytest.approx(IKH @ P @ IKH.T + K @ R @ K.T, abs=1e-12)
    y = z - H @ PRIOR
    assert r.mahalanobis2 == pytest.approx(float(y @ np.linalg.solve(H @ P @ H.T + R, y)))


@settings(max_examples=200, deadline=None)
@given(k=st.integers(1, 4), seed=st.integers(0, 10_000),
       scale=st.sampled_from([1e-6, 1e-2, 1.0, 1e3]))
def test_the_closed_form_inverse_agrees_with_numpy(k: int, seed: int, scale: float) -> None:
    """Up to 3 x 3 the inverse is the adjugate over the determinant (the per-cycle path);
    it agrees with ``numpy.linalg.inv`` to rounding on well-conditioned covariances."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(k, k))
    M = (A @ A.T + 0.1 * np.eye(k)) * scale
    got = _inverse(M)
    assert got is not None
    want = np.linalg.inv(M)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9 * float(np.max(np.abs(want))))
    np.testing.assert_allclose(got @ M, np.eye(k), atol=1e-8)


@pytest.mark.parametrize(
    "M",
    [
        [[1.0, 1.0], [1.0, 1.0]],
        [[1.0, 0.0], [0.0, 1e-13]],
        [[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [3.0, 6.0, 9.5]],
        [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]],
        [[0.0]],
        [[-1.0]],
        [[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 0.0]],
    ],
)
def test_a_singular_matrix_has_no_inverse(M: list[list[float]]) -> None:
    assert _inverse(np.array(M)) is None


# ---------------------------------------------------------------------- the fast path's reference
# _merge_small as it was before its products were fused (_joseph, _inverse_padded, no
# _corner / _sym / _mat_vec / _add_vec), kept here as the reference: the fused code must
# give the same bits on every input (same float operations, same order).



def _ref_merge_small(
    pose: FloatArray,
    cov: FloatArray,
    c: Constraint,
    method: MergeMethod,
    components: Iterable[str],
    factor: float,
    gate: float | None,
) -> MergeResult | None:
    """The fast path as it was before the fused Joseph form (the reference)."""
    if method not in _METHODS or (method == "blend" and not 0.0 <= factor <= 1.0):
        return None
    Hc, zc, Rc, ang = c.H, c.z, c.R, c.angular
    nd = np.ndarray
    if not (type(Hc) is nd and type(zc) is nd and type(Rc) is nd and type(ang) is nd
            and type(pose) is nd and type(cov) is nd):
        return None
    k = len(zc)
    f8 = _FLOAT
    if not (1 <= k <= 3 and Hc.shape == (k, 3) and Rc.shape == (k, k) and zc.shape == (k,)
            and ang.shape == (k,) and pose.shape == (3,) and cov.shape == (3, 3)
            and Hc.dtype == f8 and zc.dtype == f8 and Rc.dtype == f8 and pose.dtype == f8
            and cov.dtype == f8):
        return None
    rows = _MASK_ROWS.get(frozenset(components))
    if rows is None:
        return None
    mask, some, every = rows
    x, P, h = pose.tolist(), cov.tolist(), Hc.tolist()
    H, R = _pad(h), _pad(Rc.tolist())
    x0, x1, x2 = x
    y = [zi - (a * x0 + b * x1 + c2 * x2) for zi, (a, b, c2) in zip(zc.tolist(), h, strict=True)]
    for i, is_angle in enumerate(ang.tolist()):
        if is_angle:
            y[i] = wrap_angle(y[i])
    y3 = (*y, *_ZEROS[k])
    identity = h == _IDENTITY
    PHt = P if identity else _mul_t(P, H)  # H = I: P H^T = H P H^T = P (to a zero's sign)
    HPHt = P if identity else _mul(H, PHt)
    S_inv = _ref_inverse_rows(_ref_corner(_add(HPHt, R), k))
    if S_inv is None:
        return None
    d2 = _quad(y3, _pad(S_inv))
    if not math.isfinite(d2):
        return None
    if not some:
        return _unchanged(pose, cov, d2, "no component may change")
    if method == "ekf":
        limit = gate if gate is not None else _CHI2_99.get(k, _CHI2_99[3])
        if d2 > limit:
            return _unchanged(pose, cov, d2, f"gated: Mahalanobis^2 {d2:.1f} > {limit:.1f}")
    # the optimal gain on S; replace and blend on H P H^T alone
    inner_inv = S_inv if method in ("inverse_covariance", "ekf") else _ref_inverse_rows(
        _ref_corner(HPHt, k))
    if inner_inv is None:
        return None
    K = _mul(PHt, _pad(inner_inv))  # P H^T inner^-1
    if method == "blend":
        K = _scale(factor, K)
    if not every:
        K = (K[0] if mask[0] else _ZERO_ROW, K[1] if mask[1] else _ZERO_ROW,
             K[2] if mask[2] else _ZERO_ROW)
    n0, n1, n2 = _ref_add_vec(x, _ref_mat_vec(K, y3))
    n2 = wrap_angle(n2)
    IKH = _sub(_EYE, K if identity else _mul(K, H))
    new_cov = _ref_sym(_add(_mul_t(_mul(IKH, P), IKH), _mul_t(_mul(K, R), K)))
    size = abs(n0) + abs(n1) + abs(n2) + sum(map(abs, new_cov[0] + new_cov[1] + new_cov[2]))
    if not size < 1e300:
        return None  # non-finite, or a sum that might overflow: the array code decides
    return MergeResult(np.array((n0, n1, n2)), np.array(new_cov), True,
                       np.array((n0 - x0, n1 - x1, wrap_angle(n2 - x2))), d2)


def _ref_corner(M: _Mat, k: int) -> Sequence[Sequence[float]]:
    """The top-left (k, k) block of a 3 x 3 matrix."""
    if k == 3:
        return M
    (a, b, _), (d, e, _), _ = M
    return ((a, b), (d, e)) if k == 2 else ((a,),)


def _ref_sym(A: _Mat) -> _Mat:
    """``0.5 (A + A^T)``: exactly symmetric."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = A
    s01, s02, s12 = 0.5 * (a01 + a10), 0.5 * (a02 + a20), 0.5 * (a12 + a21)
    return ((0.5 * (a00 + a00), s01, s02), (s01, 0.5 * (a11 + a11), s12),
            (s02, s12, 0.5 * (a22 + a22)))


def _ref_mat_vec(A: _Mat, v: Sequence[float]) -> _Row:
    """``A v``."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = A
    v0, v1, v2 = v
    return (a00 * v0 + a01 * v1 + a02 * v2, a10 * v0 + a11 * v1 + a12 * v2,
            a20 * v0 + a21 * v1 + a22 * v2)


def _ref_add_vec(u: Sequence[float], v: Sequence[float]) -> _Row:
    """``u + v``."""
    u0, u1, u2 = u
    v0, v1, v2 = v
    return (u0 + v0, u1 + v1, u2 + v2)


def _ref_inverse_rows(m: Sequence[Sequence[float]]) -> list[list[float]] | None:
    """:func:`_inverse` of a (k, k) matrix given as lists, ``1 <= k <= 3``, as lists."""
    k = len(m)
    if k == 1:
        v = m[0][0]
        return [[1.0 / v]] if v > 0.0 else None
    if k == 2:
        (a, b), (c, d) = m
        scale = 0.5 * (a + d)
        det = a * d - b * c
        if not (scale > 0.0 and det > 1e-12 * scale**2):
            return None
        return [[d / det, -b / det], [-c / det, a / det]]
    (a, b, c), (d, e, f), (g, h, i) = m
    scale = (a + e + i) / 3.0
    A, B, C = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * A + b * B + c * C
    if not (scale > 0.0 and det > 1e-12 * scale**3):
        return None
    return [
        [A / det, (c * h - b * i) / det, (b * f - c * e) / det],
        [B / det, (a * i - c * g) / det, (c * d - a * f) / det],
        [C / det, (b * g - a * h) / det, (a * e - b * d) / det],
    ]


def test_merge_small_equals_the_unfused_reference_bit_for_bit() -> None:
    rng = np.random.default_rng(5)
    methods = ("replace", "inverse_covariance", "blend", "ekf")
    comps_all = (("theta", "x", "y"), ("x", "y"), ("theta",), ("x",), ("y",), (), ["x", "y"],
                 ("x", "y", "theta"))
    seen = 0
    for n in range(1500):
        k = 1 + n % 3
        mean = rng.normal(size=3) * [2.0, 2.0, 4.0]
        a = rng.normal(size=(3, 3)) * 0.2
        cov = a @ a.T + np.eye(3) * 1e-4
        H = (np.eye(3)[:k] if k < 3 else np.eye(3)) if n % 5 == 0 else rng.normal(size=(k, 3))
        b = rng.normal(size=(k, k)) * 0.1
        R = b @ b.T + np.eye(k) * 1e-3
        z = H @ mean + rng.normal(size=k) * 0.3
        ang = rng.random(k) < 0.5
        c = Constraint(H, z, R, ang)
        method = methods[n % 4]
        comps = comps_all[n % len(comps_all)]
        factor = float(rng.random())
        gate = None if n % 2 else 50.0
        got = _merge_small(mean, cov, c, method, comps, factor, gate)  # type: ignore[arg-type]
        ref = _ref_merge_small(mean, cov, c, method, comps, factor,  # type: ignore[arg-type]
                               gate)
        if ref is None:
            assert got is None
            continue
        assert got is not None
        seen += 1
        assert got.applied == ref.applied
        assert got.reason == ref.reason
        assert got.mahalanobis2 == ref.mahalanobis2
        for g, r in ((got.pose, ref.pose), (got.cov, ref.cov), (got.correction, ref.correction)):
            assert g.tobytes() == r.tobytes()
    assert seen > 1000
    # the array path's inverse (via the padded one) equals the reference's on every size
    for k in (1, 2, 3):
        for _ in range(50):
            b = rng.normal(size=(k, k))
            m = b @ b.T + np.eye(k) * 1e-3
            inv = _inverse(m)
            rows = _ref_inverse_rows(m.tolist())
            assert inv is not None
            assert rows is not None
            assert inv.tobytes() == np.array(rows).tobytes()
