"""The four-alpha odometry model: decomposition, mean motion, covariance growth."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from fusion.geometry import compose, wrap_angle
from localizers.motion import ARC_TRANS_M, FourAlpha, decompose, increment_cov, predict

small = st.floats(min_value=-0.5, max_value=0.5, allow_nan=False)


@given(small, small, small)
def test_decompose_recomposes(dx: float, dy: float, dth: float) -> None:
    rot1, trans, rot2 = decompose(np.array([dx, dy, dth]))
    assert wrap_angle(rot1 + rot2) == pytest.approx(wrap_angle(dth), abs=1e-9)
    assert dx == pytest.approx(trans * math.cos(rot1), abs=1e-9)
    assert dy == pytest.approx(trans * math.sin(rot1), abs=1e-9)


def test_backwards_is_negative_translation() -> None:
    rot1, trans, rot2 = decompose(np.array([-0.2, 0.0, 0.0]))
    assert (rot1, trans, rot2) == pytest.approx((0.0, -0.2, 0.0))


def test_pure_rotation() -> None:
    assert decompose(np.array([0.0, 0.0, 0.3])) == pytest.approx((0.0, 0.0, 0.3), abs=1e-15)


def test_predict_mean_is_composition() -> None:
    pose = np.array([1.0, 2.0, 0.5])
    u = np.array([0.3, 0.05, 0.1])
    new, _ = predict(pose, np.zeros((3, 3)), u, FourAlpha())
    assert new == pytest.approx(compose(pose, u))


def test_no_motion_no_growth() -> None:
    cov = np.diag([0.01, 0.02, 0.03])
    _, new = predict(np.zeros(3), cov, np.zeros(3), FourAlpha())
    assert new == pytest.approx(cov)


def test_covariance_along_track() -> None:
    # driving 1 m straight along +x: translation variance a3 * 1^2 on x, rotation on theta
    a = FourAlpha(a1=0.0, a2=0.01, a3=0.04, a4=0.0)
    _, cov = predict(np.zeros(3), np.zeros((3, 3)), np.array([1.0, 0.0, 0.0]), a)
    assert cov[0, 0] == pytest.approx(0.04)
    assert cov[2, 2] == pytest.approx(2 * 0.01)  # rot1 and rot2 each get a2 * trans^2
    # the first rotation's noise swings the end point sideways: var_y = var_rot1 * 1^2
    assert cov[1, 1] == pytest.approx(0.01)
    assert np.allclose(cov, cov.T)
    assert np.all(np.linalg.eigvalsh(cov) >= -1e-15)


def test_heading_uncertainty_grows_position_uncertainty() -> None:
    cov = np.diag([0.0, 0.0, 0.1])
    a = FourAlpha(0.0, 0.0, 0.0, 0.0)
    _, new = predict(np.zeros(3), cov, np.array([2.0, 0.0, 0.0]), a)
    assert new[1, 1] == pytest.approx(4 * 0.1)  # lateral variance = d^2 * var_theta
    assert new[0, 0] == pytest.approx(0.0)


@given(small, small, small)
def test_increment_cov_is_predict_at_the_origin_bit_for_bit(
    dx: float, dy: float, dth: float
) -> None:
    """(``small`` draws -0.0 too: a zero's sign must come out as predict's.)"""
    alpha = FourAlpha(0.02, 0.001, 0.03, 0.0005)
    u = np.array([dx, dy, dth])
    _, want = predict(np.zeros(3), np.zeros((3, 3)), u, alpha)
    got = increment_cov(u, alpha)
    assert got.tobytes() == want.tobytes()


@given(st.tuples(small, small, st.floats(min_value=-7.0, max_value=7.0)))
def test_decompose_of_a_float64_array_equals_the_element_path(
        u: tuple[float, float, float]) -> None:
    """A float64 array (3,) is read with tolist(), anything else element by element (an
    object array here): the same floats, so the same decomposition bit for bit."""
    a = np.array(u)
    other = a.astype(object)
    assert decompose(a) == decompose(other)
    for x, y in zip(decompose(a), decompose(other), strict=True):
        assert math.copysign(1.0, x) == math.copysign(1.0, y)


@given(st.floats(0.0, 2.0 * math.pi), st.floats(-0.05, 0.05))
def test_a_micrometre_step_in_any_direction_adds_no_heading_variance(
        bearing: float, dth: float) -> None:
    """A robot starting to move or turning in place reports steps of micrometres whose
    direction is anything: the heading's variance is the turn's (``a1 dth^2 / 2``, half the
    turn in each rotation, and ``2 a2 trans^2``), not ``a1`` times the square of the step's
    bearing (up to ten degrees' standard deviation from nothing)."""
    alpha = FourAlpha(0.02, 0.001, 0.02, 0.0005)
    u = np.array([5e-6 * math.cos(bearing), 5e-6 * math.sin(bearing), dth])  # 5 um
    var_theta = float(increment_cov(u, alpha)[2, 2])
    want = alpha.a1 * dth * dth / 2.0 + 2.0 * alpha.a2 * 5e-6**2
    assert var_theta == pytest.approx(want, rel=1e-6)


def test_a_short_arc_has_the_same_noise_on_either_side_of_the_threshold() -> None:
    """An arc's chord points half its turn ahead, so half the turn in each rotation is what
    the decomposition gives a longer step of the same arc: the noise does not jump where
    the rule switches."""
    alpha = FourAlpha(0.02, 0.001, 0.02, 0.0005)
    turn = 0.04
    covs = []
    for length in (0.99 * ARC_TRANS_M, 1.01 * ARC_TRANS_M):
        # a chord of that length at half the turn: the arc's end
        u = np.array([length * math.cos(turn / 2), length * math.sin(turn / 2), turn])
        covs.append(increment_cov(u, alpha))
    np.testing.assert_allclose(covs[0], covs[1], rtol=0.05)
