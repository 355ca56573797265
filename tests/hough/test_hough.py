"""Tests of localizers.hough: voting, peaks (wrapping at theta = 0 / pi), refinement."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scenes import D_RHO, D_THETA, line_points

from fusion.geometry import normalize_lines
from localizers.hough.transform import (
    HoughTransform,
    LineParams,
    detect_lines,
    find_peaks,
    line_difference,
)


def test_vote_counts_every_point_once_per_theta() -> None:
    ht = HoughTransform(D_THETA, D_RHO)
    pts = np.random.default_rng(0).uniform(-3, 3, (50, 2))
    acc = ht.vote(pts)
    assert acc.votes.shape == (180, 2 * acc.k_rho + 1)
    assert np.all(acc.votes.sum(axis=1) == 50)


def test_vote_matches_a_direct_loop() -> None:
    ht = HoughTransform(math.radians(3.0), 0.1)
    pts = np.random.default_rng(1).uniform(-2, 2, (20, 2))
    acc = ht.vote(pts)
    ref = np.zeros_like(acc.votes)
    for x, y in pts:
        for n in range(ht.n_theta):
            th = n * ht.d_theta
            r = math.floor((x * math.cos(th) + y * math.sin(th)) / 0.1 + acc.k_rho + 0.5)
            ref[n, r] += 1
    assert np.array_equal(acc.votes, ref)


def test_theta_step_closes_at_pi() -> None:
    ht = HoughTransform(math.radians(0.7), D_RHO)
    assert ht.n_theta * ht.d_theta == pytest.approx(math.pi)
    assert ht.n_theta == round(180 / 0.7)


@pytest.mark.parametrize(
    ("d_theta", "d_rho", "message"),
    [
        (0.0, 0.02, "d_theta must be in (0, pi/4] radians, got 0.0"),
        (1.0, 0.02, "d_theta must be in (0, pi/4] radians, got 1.0"),
        (0.01, -1.0, "d_rho must be a positive number of metres, got -1.0"),
        (0.01, math.nan, "d_rho must be a positive number of metres, got nan"),
    ],
)
def test_bad_steps_are_refused(d_theta: float, d_rho: float, message: str) -> None:
    with pytest.raises(ValueError, match=f"^{message.replace('(', '[(]').replace(')', '[)]')}$"):
        HoughTransform(d_theta, d_rho)


def test_k_rho_too_small_is_refused() -> None:
    ht = HoughTransform(D_THETA, D_RHO)
    with pytest.raises(ValueError, match=r"^k_rho=3 is too small for these points \(needs 101\)$"):
        ht.vote(np.array([[2.0, 0.0]]), k_rho=3)


def test_empty_and_single_point() -> None:
    ht = HoughTransform(D_THETA, D_RHO)
    lines, acc, peaks = detect_lines(np.zeros((0, 2)), ht)
    assert len(lines) == 0
    assert len(peaks) == 0
    assert acc.votes.sum() == 0
    lines, _, _ = detect_lines(np.array([[1.0, 2.0]]), ht)
    assert len(lines) == 0


def test_normalize_lines() -> None:
    th, rh = normalize_lines(
        np.array([-0.1, math.pi, 3 * math.pi + 0.2]), np.array([1.0, 2.0, 3.0])
    )
    assert th == pytest.approx([math.pi - 0.1, 0.0, 0.2])
    assert rh == pytest.approx([-1.0, -2.0, -3.0])


def test_line_difference_across_pi() -> None:
    dth, drh, flip = line_difference(0.01, 1.0, math.pi - 0.01, -1.02)
    assert float(dth) == pytest.approx(-0.02)
    assert float(drh) == pytest.approx(0.02)
    assert bool(flip)


def test_peak_near_pi_is_found_once() -> None:
    """A line at theta = 0.3 deg votes at both ends of the grid; NMS keeps one peak."""
    rng = np.random.default_rng(2)
    pts = line_points(math.radians(0.3), 1.5, 100, 2.0, rng)
    ht = HoughTransform(D_THETA, D_RHO)
    acc = ht.vote(pts)
    peaks = find_peaks(acc, min_votes=20, min_relative=0.3)
    assert len(peaks) == 1
    lines, _, _ = detect_lines(pts, ht)
    assert len(lines) == 1
    dth, drh, _ = line_difference(math.radians(0.3), 1.5, lines.theta[0], lines.rho[0])
    assert abs(float(dth)) < 1e-6
    assert abs(float(drh)) < 1e-6


@settings(max_examples=30, deadline=None)
@given(
    theta=st.one_of(
        st.floats(0.0, math.radians(2.0)),
        st.floats(math.pi - math.radians(2.0), math.pi - 1e-9),
        st.floats(0.0, math.pi - 1e-9),
    ),
    rho=st.floats(-4.0, 4.0),
    seed=st.integers(0, 2**31),
)
def test_refinement_beats_the_grid(theta: float, rho: float, seed: int) -> None:
    """Any line, near theta = 0 / pi too: the refined line is far inside the cell."""
    rng = np.random.default_rng(seed)
    pts = line_points(theta, rho, 120, 1.5, rng, sigma=0.01)
    lines, _, _ = detect_lines(pts, HoughTransform(D_THETA, D_RHO), LineParams(point_sigma=0.01))
    assert len(lines) >= 1
    dth, drh, _ = line_difference(theta, rho, lines.theta[0], lines.rho[0])
    assert 0.0 <= lines.theta[0] < math.pi
    assert abs(float(dth)) < math.radians(0.3)  # the cell is 1 deg
    assert abs(float(drh)) < 0.01  # the cell is 2 cm
    sd = np.sqrt(np.diag(lines.cov[0]))
    assert np.all(np.isfinite(sd))
    assert sd[0] < math.radians(0.1)
    assert sd[1] < 0.005
    # the covariance is honest: the error is within 5 of its standard deviations
    assert abs(float(dth)) < 5 * sd[0]
    assert abs(float(drh)) < 5 * sd[1]


def test_two_lines_and_outliers() -> None:
    rng = np.random.default_rng(3)
    a = line_points(0.0, 2.0, 100, 3.0, rng, 0.02)
    b = line_points(math.pi / 2, 1.5, 100, 3.0, rng, 0.02)
    out = rng.uniform(-4, 4, (50, 2))
    lines, _, _ = detect_lines(np.vstack([a, b, out]), HoughTransform(D_THETA, D_RHO))
    assert len(lines) >= 2
    for theta, rho in ((0.0, 2.0), (math.pi / 2, 1.5)):
        dth, drh, _ = line_difference(theta, rho, lines.theta[:2], lines.rho[:2])
        assert np.any((np.abs(dth) < math.radians(0.5)) & (np.abs(drh) < 0.01))
    assert np.all((lines.count[:2] >= 90) & (lines.count[:2] <= 106))


def test_all_outliers_give_no_long_line() -> None:
    pts = np.random.default_rng(4).uniform(-5, 5, (200, 2))
    lines, _, _ = detect_lines(pts, HoughTransform(D_THETA, D_RHO))
    # random points make no line of many inliers
    assert np.all(lines.count < 20)


def test_maxima_agree_with_opencv() -> None:
    """The strongest maxima are the cells cv2.HoughLinesPointSet returns (within a cell)."""
    rng = np.random.default_rng(5)
    pts = np.vstack(
        [
            line_points(math.radians(30.0), 1.0, 80, 2.0, rng, 0.005),
            line_points(math.radians(120.0), -2.0, 60, 2.0, rng, 0.005),
            line_points(math.radians(75.0), 0.5, 40, 1.0, rng, 0.005),
        ]
    )
    ht = HoughTransform(D_THETA, D_RHO)
    acc = ht.vote(pts)
    mine = find_peaks(acc, min_votes=25, min_relative=0.0, radius_theta=3, radius_rho=3)
    half = acc.k_rho * ht.d_rho
    found = cv2.HoughLinesPointSet(
        np.asarray(pts, dtype=np.float32).reshape(-1, 1, 2), 200, 24, -half, half, ht.d_rho,
        0.0, math.pi, ht.d_theta,
    )
    theirs = np.asarray(found, dtype=np.float64).reshape(-1, 3)  # (votes, rho, theta)
    assert len(mine) >= 3
    for n, r, v in zip(mine.n[:3], mine.r[:3], mine.votes[:3], strict=True):
        th, rh = acc.theta_of(n), acc.rho_of(r)
        near = (np.abs(theirs[:, 2] - th) <= ht.d_theta * 1.01) & (
            np.abs(theirs[:, 1] - rh) <= D_RHO * 1.01
        )
        assert np.any(near), (n, r)
        assert np.min(np.abs(theirs[near, 0] - v)) <= 0.1 * v
    # the vote counts agree with OpenCV's at its strongest cell
    n_cv = round(theirs[0, 2] / ht.d_theta)
    r_cv = round(theirs[0, 1] / D_RHO) + acc.k_rho
    assert abs(int(acc.votes[n_cv, r_cv]) - int(theirs[0, 0])) <= 1
