"""The pose EKF: equivalence with the motion model, a hand-computed linear update, gating,
angle wrapping, landmark updates."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fresh import modules_after

from fusion.ekf import PoseEKF
from fusion.geometry import wrap_angle
from fusion.types import Constraint
from localizers.motion import FourAlpha, predict


def constraint(H: list[list[float]], z: list[float], R: list[list[float]],
               angular: list[bool]) -> Constraint:
    return Constraint(np.array(H), np.array(z), np.array(R), np.array(angular))


def test_predict_equals_motion_model() -> None:
    alpha = FourAlpha(0.02, 0.001, 0.03, 0.002)
    ekf = PoseEKF(alpha)
    pose = np.array([1.0, -2.0, 2.5])
    cov = np.diag([0.01, 0.02, 0.003])
    ekf.reset(pose, cov)
    for u in ([0.1, 0.01, 0.05], [0.2, -0.02, -0.3], [-0.05, 0.0, 0.01]):
        ekf.predict(np.array(u))
        pose, cov = predict(pose, cov, np.array(u), alpha)
        assert ekf.mean == pytest.approx(pose, abs=1e-12)
        assert ekf.cov == pytest.approx(cov, abs=1e-12)


def test_linear_update_hand_computed() -> None:
    # prior x ~ N([0, 0, 0], diag(4, 1, 0.25)); measure x alone: z = 2, R = 4
    ekf = PoseEKF(gate=math.inf)
    ekf.reset(np.zeros(3), np.diag([4.0, 1.0, 0.25]))
    res = ekf.update_constraint(constraint([[1, 0, 0]], [2.0], [[4.0]], [False]))
    assert res.accepted
    # K = 4 / (4 + 4) = 0.5 -> x = 1, var = (1 - 0.5) * 4 = 2
    assert ekf.mean == pytest.approx([1.0, 0.0, 0.0])
    assert ekf.cov == pytest.approx(np.diag([2.0, 1.0, 0.25]))
    assert res.mahalanobis2 == pytest.approx(2.0**2 / 8.0)


def test_full_pose_update_is_inverse_covariance_weighting() -> None:
    ekf = PoseEKF(gate=math.inf)
    P = np.diag([0.04, 0.09, 0.01])
    R = np.diag([0.04, 0.01, 0.04])
    ekf.reset(np.zeros(3), P)
    z = np.array([0.2, -0.1, 0.05])
    ekf.update_constraint(Constraint(np.eye(3), z, R, np.array([False, False, True])))
    info = np.linalg.inv(P) + np.linalg.inv(R)
    expected_cov = np.linalg.inv(info)
    expected_x = expected_cov @ (np.linalg.inv(R) @ z)
    assert ekf.cov == pytest.approx(expected_cov, abs=1e-12)
    assert ekf.mean == pytest.approx(expected_x, abs=1e-12)


def test_heading_residual_is_wrapped() -> None:
    ekf = PoseEKF(gate=math.inf)
    ekf.reset(np.array([0.0, 0.0, math.radians(179)]), np.diag([1.0, 1.0, 0.01]))
    ekf.update_constraint(constraint([[0, 0, 1]], [math.radians(-179)], [[0.01]], [True]))
    # half way between 179 and -179 the short way round is 180 deg, not 0
    assert abs(ekf.mean[2]) == pytest.approx(math.pi, abs=1e-9)


def test_gate_rejects_outlier_and_keeps_state() -> None:
    ekf = PoseEKF()
    ekf.reset(np.zeros(3), np.diag([0.01, 0.01, 0.001]))
    before = (ekf.mean, ekf.cov)
    res = ekf.update_constraint(constraint([[1, 0, 0]], [5.0], [[0.01]], [False]))
    assert not res.accepted
    assert res.mahalanobis2 == pytest.approx(25.0 / 0.02)
    assert ekf.mean == pytest.approx(before[0])
    assert ekf.cov == pytest.approx(before[1])


def test_landmark_range_bearing_update_moves_towards_truth() -> None:
    truth = np.array([1.0, 0.5, 0.2])
    landmarks = [(4.5, 1.0), (4.5, -1.0), (0.0, 3.0)]
    ekf = PoseEKF(gate=math.inf)
    ekf.reset(np.array([1.2, 0.3, 0.25]), np.diag([0.1, 0.1, 0.05]))
    for _ in range(20):
        for lx, ly in landmarks:
            dx, dy = lx - truth[0], ly - truth[1]
            bearing = math.atan2(dy, dx) - truth[2]
            ekf.update_landmark((lx, ly), bearing, math.hypot(dx, dy), 0.02, 0.05)
    assert ekf.mean == pytest.approx(truth, abs=5e-3)


def test_landmark_on_top_of_robot_is_refused() -> None:
    ekf = PoseEKF()
    ekf.reset(np.array([1.0, 1.0, 0.0]), np.eye(3))
    res = ekf.update_landmark((1.0, 1.0), 0.3, 1.0, 0.02, 0.05)
    assert not res.accepted


def test_grow_is_reset_with_the_added_covariance_bit_for_bit() -> None:
    a, b = PoseEKF(), PoseEKF()
    for f in (a, b):
        f.reset(np.array([1.0, -2.0, 3.0]), np.diag([0.01, 0.02, 0.003]))
        f.predict(np.array([0.1, 0.02, 0.3]))  # the heading wraps past pi
    add = np.array([[1e-4, 2e-5, 0.0], [2e-5, 3e-4, 1e-6], [0.0, 1e-6, 5e-5]])
    a.grow(add)
    b.reset(b.mean, b.cov + add)
    assert a.mean.tobytes() == b.mean.tobytes()
    assert a.cov.tobytes() == b.cov.tobytes()


def test_reset_and_grow_fast_paths_equal_the_array_paths_bit_for_bit() -> None:
    """reset() of float64 arrays (3,), (3, 3) reads them as floats, grow() of a float64
    (3, 3) adds it as it is; other inputs (lists, float32, (1, 3)) take the conversions:
    the same state, bit for bit, never aliasing the caller's arrays."""
    rng = np.random.default_rng(3)
    for _ in range(200):
        pose = rng.normal(size=3) * [3.0, 3.0, 6.0]  # headings beyond pi are wrapped
        a = rng.normal(size=(3, 3))
        cov = a @ a.T
        add = np.diag(rng.random(3))
        fast, slow = PoseEKF(), PoseEKF()
        fast.reset(pose, cov)
        # object arrays, a (1, 9) shape: the conversion path
        slow.reset(pose.astype(object), cov.reshape(1, 9).astype(object))
        assert fast.mean.tobytes() == slow.mean.tobytes()
        assert fast.cov.tobytes() == slow.cov.tobytes()
        ref = np.array(pose, dtype=np.float64).reshape(3)
        ref[2] = wrap_angle(float(ref[2]))  # the code replaced
        assert fast.mean.tobytes() == ref.tobytes()
        fast.grow(add)
        slow.grow(add.astype(object))
        assert fast.cov.tobytes() == slow.cov.tobytes() == (cov + add).tobytes()
    pose, cov = np.array([1.0, 2.0, 0.5]), np.eye(3)
    ekf = PoseEKF()
    ekf.reset(pose, cov)
    pose[0], cov[0, 0] = 9.0, 9.0  # the filter keeps its own copies
    assert ekf.mean[0] == 1.0
    assert ekf.cov[0, 0] == 1.0
    ekf.reset(pose.astype(np.float32), cov.astype(np.float32))
    assert ekf.mean.dtype == np.float64
    assert ekf.cov.dtype == np.float64


def _imports_filterpy(code: str) -> bool:
    """Whether running ``code`` in a fresh interpreter imports filterpy."""
    return "filterpy" in modules_after(code)


def test_filterpy_is_imported_by_the_first_measurement_update_only() -> None:
    """Predicting, resetting and growing the covariance need no filterpy (its package
    imports scipy.stats, half a second of a process's start); an update brings it in."""
    setup = ("import numpy as np\nfrom fusion.ekf import PoseEKF\nfrom fusion.types import "
             "Constraint\nekf = PoseEKF()\nekf.reset(np.zeros(3), np.eye(3) * 0.01)\n"
             "ekf.predict(np.array([0.1, 0.0, 0.05]))\nekf.grow(np.eye(3) * 1e-4)\n")
    assert not _imports_filterpy(setup)
    update = ("c = Constraint(H=np.array([[1.0, 0.0, 0.0]]), z=np.array([0.2]), "
              "R=np.array([[0.01]]), angular=np.array([False]))\n"
              "assert ekf.update_constraint(c).accepted\n")
    assert _imports_filterpy(setup + update)


def test_updates_after_resets_use_the_current_state() -> None:
    """filterpy's filter is built once and given the state at every update: an update
    after a reset starts from the reset state, not from the filter's previous one."""
    ekf = PoseEKF()
    c = Constraint(H=np.array([[1.0, 0.0, 0.0]]), z=np.array([1.0]), R=np.array([[1.0]]),
                   angular=np.array([False]))
    ekf.reset(np.zeros(3), np.eye(3))
    assert ekf.update_constraint(c).accepted
    assert ekf.mean[0] == pytest.approx(0.5)  # P = 1, R = 1: half way
    ekf.reset(np.array([4.0, 0.0, 0.0]), np.eye(3) * 3.0)
    assert ekf.update_constraint(c).accepted
    assert ekf.mean[0] == pytest.approx(4.0 + 0.75 * (1.0 - 4.0))  # gain 3 / (3 + 1)
    assert ekf.cov[0, 0] == pytest.approx(0.75)
