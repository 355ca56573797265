"""Merge methods: replace, blend, inverse covariance, EKF gate; component masks; partial
measurements; equivalence with the filterpy EKF."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fusion.ekf import PoseEKF
from fusion.merge import (
    _inverse,
    chi2_as_improbable,
    constraint_of,
    innovation,
    merge,
)
from fusion.types import Constraint, Pose, Report, ReportStatus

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


# ---------------------------------------------------------------------- the singular threshold


@pytest.mark.parametrize("method", ["ekf", "inverse_covariance"])
def test_two_nearly_parallel_lines_are_near_singular_yet_merged(method: str) -> None:
    """Two line normals 1 mrad apart with tight variances: ``S = H P H^T + R`` has
    ``det S / (mean diagonal)^2 = 1.5e-6``, near-singular but above the ``1e-12`` of the
    singular test, so it is inverted: a finite Mahalanobis distance, under the gate, and
    the optimal update. (Were the threshold 1e-3, ``S`` would count as singular: an
    infinite distance, and the ekf gate would refuse the update.)"""
    b = 1e-3
    H = np.array([[1.0, 0.0, 0.0], [math.cos(b), math.sin(b), 0.0]])
    P = np.diag([0.04, 0.04, 0.01])
    R = np.diag([1e-8, 1e-8])
    z = H @ (PRIOR + np.array([0.05, -0.1, 0.0]))
    S = H @ P @ H.T + R
    ratio = float(np.linalg.det(S)) / (0.5 * float(np.trace(S))) ** 2
    assert 1e-12 < ratio < 1e-3
    assert ratio == pytest.approx(1.5e-6, rel=1e-3)
    r = merge(PRIOR, P, Constraint(H, z, R, np.array([False, False])), method)  # type: ignore[arg-type]
    assert (r.applied, r.reason) == (True, "")
    assert r.mahalanobis2 == pytest.approx(0.229125003, rel=1e-6)
    assert r.pose == pytest.approx([1.0499833229, 1.9333416602, 0.3], abs=1e-9)
    y = z - H @ PRIOR  # the textbook gain, by a solve
    assert r.pose == pytest.approx(PRIOR + np.linalg.solve(S, H @ P).T @ y, abs=1e-9)


def test_innovation_wraps_the_angle_rows_and_says_when_s_is_singular() -> None:
    """A heading of pi - 0.01 measured at a prior of -pi + 0.01 is 0.02 rad off, not
    2 pi - 0.02; a constraint the prior is certain of and that is exact has no inverse."""
    c = Constraint(np.array([[0.0, 0.0, 1.0]]), np.array([math.pi - 0.01]),
                   np.array([[1e-4]]), np.array([True]))
    inn = innovation(np.array([0.0, 0.0, -math.pi + 0.01]), np.diag([1.0, 1.0, 1e-4]), c)
    assert inn.y[0] == pytest.approx(-0.02)
    assert inn.S[0, 0] == pytest.approx(2e-4)
    assert inn.mahalanobis2 == pytest.approx(0.02**2 / 2e-4)
    exact = Constraint(np.array([[1.0, 0.0, 0.0]]), np.array([0.5]), np.zeros((1, 1)),
                       np.array([False]))
    none = innovation(np.zeros(3), np.diag([0.0, 1.0, 1.0]), exact)
    assert none.S_inv is None
    assert none.mahalanobis2 == math.inf


@settings(max_examples=60, deadline=None)
@given(st.floats(0.1, 30.0), st.sampled_from([1, 2, 3]))
def test_improbable_distances_are_the_chi_square_quantiles_of_the_gaussian_tail(
        s: float, dof: int) -> None:
    from scipy.special import chdtri  # the reference (not imported on the run path)

    p = math.erfc(s / math.sqrt(2))
    assert chi2_as_improbable(s, dof) == pytest.approx(float(chdtri(dof, p)), rel=1e-7)
    # 2.5758 sigma is the 99 % two-sided tail: the 99 % chi-square quantiles
    for k, q99 in ((1, 6.635), (2, 9.210), (3, 11.345)):
        assert chi2_as_improbable(2.5758293, k) == pytest.approx(q99, abs=2e-3)


@settings(max_examples=50, deadline=None)
@given(st.floats(0.5, 8.0), st.floats(0.01, 1.0))
def test_improbable_distances_grow_with_the_sigmas_and_the_rows(s: float, more: float) -> None:
    for dof in (1, 2, 3):
        assert chi2_as_improbable(s + more, dof) > chi2_as_improbable(s, dof)
    assert chi2_as_improbable(s, 1) < chi2_as_improbable(s, 2) < chi2_as_improbable(s, 3)


def test_improbable_distances_have_one_to_three_rows_and_a_tail_double_precision_holds(
) -> None:
    with pytest.raises(ValueError, match="dof must be 1, 2 or 3, got 4"):
        chi2_as_improbable(5.0, 4)
    for bad in (0.0, -2.0, math.inf, math.nan, 30.5):
        with pytest.raises(ValueError, match=r"sigmas must be in \(0, 30\]"):
            chi2_as_improbable(bad, 2)
    # at the largest, the quantiles are finite and ordered by the rows
    assert 900.0 == chi2_as_improbable(30.0, 1) < chi2_as_improbable(30.0, 2) < (
        chi2_as_improbable(30.0, 3)) < math.inf
