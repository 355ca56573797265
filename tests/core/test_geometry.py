"""SE(2) geometry and angle wrapping: properties over random poses (hypothesis)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fusion.geometry import (
    angle_diff,
    compose,
    interpolate_pose,
    inverse,
    relative,
    rotation,
    transform_points,
    transform_points_by,
    wrap_angle,
    wrap_angle_array,
    wrap_half_turn,
)

angles = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False, allow_infinity=False)
coords = st.floats(min_value=-100.0, max_value=100.0, allow_nan=False, allow_infinity=False)
poses = st.tuples(coords, coords, st.floats(min_value=-math.pi, max_value=math.pi))


def close_pose(a: np.ndarray, b: np.ndarray, tol: float = 1e-9) -> bool:
    return bool(
        np.allclose(a[..., :2], b[..., :2], atol=tol)
        and np.all(np.abs(wrap_angle_array(a[..., 2] - b[..., 2])) < tol)
    )


@given(angles)
def test_wrap_angle_range_and_direction(a: float) -> None:
    w = wrap_angle(a)
    assert -math.pi < w <= math.pi
    assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-9)
    assert math.isclose(math.sin(w), math.sin(a), abs_tol=1e-9)


@given(st.floats(min_value=-math.pi, max_value=math.pi, exclude_min=True))
def test_wrap_angle_leaves_in_range_angles_exact(a: float) -> None:
    assert wrap_angle(a) == a
    assert wrap_angle_array([a])[0] == a


def test_wrap_angle_boundaries() -> None:
    assert wrap_angle(math.pi) == math.pi
    assert wrap_angle(-math.pi) == math.pi
    assert wrap_angle(0.0) == 0.0
    assert wrap_angle(3 * math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-3 * math.pi / 2) == pytest.approx(math.pi / 2)


@given(st.lists(angles, min_size=1, max_size=20))
def test_wrap_angle_array_agrees_with_scalar(values: list[float]) -> None:
    arr = wrap_angle_array(values)
    assert arr.shape == (len(values),)
    for v, w in zip(values, arr, strict=True):
        assert w == pytest.approx(wrap_angle(v), abs=1e-12)


@given(angles)
def test_wrap_half_turn_is_line_direction(a: float) -> None:
    w = float(wrap_half_turn(a))
    assert -math.pi / 2 <= w < math.pi / 2
    # same line direction: angle differs by a multiple of pi
    k = (a - w) / math.pi
    assert abs(k - round(k)) < 1e-9


@given(angles, angles)
def test_angle_diff_is_smallest_signed(a: float, b: float) -> None:
    d = angle_diff(a, b)
    assert -math.pi < d <= math.pi
    # b + d points the same way as a
    assert math.cos(b + d) == pytest.approx(math.cos(a), abs=1e-9)
    assert math.sin(b + d) == pytest.approx(math.sin(a), abs=1e-9)


@given(poses)
def test_compose_with_inverse_is_identity(p: tuple[float, float, float]) -> None:
    a = np.array(p)
    assert close_pose(compose(a, inverse(a)), np.zeros(3))
    assert close_pose(compose(inverse(a), a), np.zeros(3))


@given(poses)
def test_inverse_is_an_involution(p: tuple[float, float, float]) -> None:
    a = np.array(p)
    assert close_pose(inverse(inverse(a)), a)


@given(poses, poses, poses)
def test_compose_is_associative(
    p: tuple[float, float, float], q: tuple[float, float, float], r: tuple[float, float, float]
) -> None:
    a, b, c = np.array(p), np.array(q), np.array(r)
    assert close_pose(compose(compose(a, b), c), compose(a, compose(b, c)), tol=1e-7)


@given(poses, poses)
def test_relative_then_compose_recovers(p: tuple[float, float, float],
                                        q: tuple[float, float, float]) -> None:
    a, c = np.array(p), np.array(q)
    assert close_pose(compose(a, relative(a, c)), c, tol=1e-7)


@given(poses, st.lists(st.tuples(coords, coords), min_size=0, max_size=10))
def test_transform_points_matches_compose(
    p: tuple[float, float, float], pts: list[tuple[float, float]]
) -> None:
    pose = np.array(p)
    arr = np.array(pts, dtype=float).reshape(-1, 2)
    out = transform_points(pose, arr)
    assert out.shape == arr.shape
    for point, moved in zip(arr, out, strict=True):
        expected = compose(pose, np.array([point[0], point[1], 0.0]))
        assert moved == pytest.approx(expected[:2], abs=1e-9)
    back = transform_points(inverse(pose), out)
    assert np.allclose(back, arr, atol=1e-7)


def test_compose_known_values() -> None:
    # robot at (1, 2) facing +y; a point 1 m ahead of it is at (1, 3)
    a = np.array([1.0, 2.0, math.pi / 2])
    assert compose(a, np.array([1.0, 0.0, 0.0])) == pytest.approx([1.0, 3.0, math.pi / 2])
    assert transform_points(a, [[1.0, 0.0]]) == pytest.approx(np.array([[1.0, 3.0]]))
    assert inverse(a) == pytest.approx([-2.0, 1.0, -math.pi / 2])


def test_batch_compose_broadcasts() -> None:
    a = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, math.pi]])
    b = np.array([1.0, 0.0, 0.0])
    out = compose(a, b)
    assert out.shape == (2, 3)
    assert out[0] == pytest.approx([1.0, 0.0, 0.0])
    assert out[1][:2] == pytest.approx([0.0, 0.0], abs=1e-12)


def test_rotation_matrix() -> None:
    r = rotation(math.pi / 2)
    assert r @ np.array([1.0, 0.0]) == pytest.approx([0.0, 1.0], abs=1e-12)
    assert np.allclose(r @ r.T, np.eye(2))


def test_transform_points_empty() -> None:
    out = transform_points(np.array([1.0, 1.0, 1.0]), np.zeros((0, 2)))
    assert out.shape == (0, 2)


def test_interpolate_pose_short_way_round() -> None:
    a = np.array([0.0, 0.0, math.radians(170)])
    b = np.array([2.0, 4.0, math.radians(-170)])
    mid = interpolate_pose(a, b, 0.5)
    assert mid[:2] == pytest.approx([1.0, 2.0])
    assert abs(mid[2]) == pytest.approx(math.pi)
    assert interpolate_pose(a, b, 0.0) == pytest.approx(a)
    assert close_pose(interpolate_pose(a, b, 1.0), b)


@given(st.lists(st.tuples(poses, poses), min_size=1, max_size=8))
def test_batch_and_single_pose_paths_agree(pairs: list[tuple[tuple[float, float, float],
                                                             tuple[float, float, float]]]) -> None:
    a = np.array([p for p, _ in pairs])
    b = np.array([q for _, q in pairs])
    batch_c, batch_i = compose(a, b), inverse(a)
    for k in range(len(pairs)):
        assert close_pose(batch_c[k], compose(a[k], b[k]), tol=1e-9)
        assert close_pose(batch_i[k], inverse(a[k]), tol=1e-9)


@settings(max_examples=50, deadline=None)
@given(
    poses=st.lists(st.tuples(st.floats(-20, 20), st.floats(-20, 20), st.floats(-10, 10)),
                   min_size=1, max_size=6),
    points=st.lists(st.tuples(st.floats(-20, 20), st.floats(-20, 20)), min_size=0, max_size=8),
)
def test_transform_points_by_is_transform_points_for_each_pose(
    poses: list[tuple[float, float, float]], points: list[tuple[float, float]]
) -> None:
    pts = np.array(points, dtype=np.float64).reshape(-1, 2)
    x, y = transform_points_by(np.array(poses), pts)
    assert x.shape == y.shape == (len(poses), len(pts))
    for h, pose in enumerate(poses):
        one = transform_points(np.array(pose), pts)
        np.testing.assert_allclose(x[h], one[:, 0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(y[h], one[:, 1], rtol=0, atol=1e-12)


# ---------------------------------------------------------------------- single-pose fast paths
# The single-pose code that compose / inverse / relative replaced (float(p[i]) reads of
# np.asarray copies, relative as compose(inverse(.)) through an intermediate array), kept
# here as the reference: the plain-float paths must give the same bits.


def _reference_compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    p = np.asarray(a, dtype=np.float64)
    q = np.asarray(b, dtype=np.float64)
    px, py, pt = float(p[0]), float(p[1]), float(p[2])
    qx, qy = float(q[0]), float(q[1])
    cs, sn = math.cos(pt), math.sin(pt)
    return np.array([px + cs * qx - sn * qy, py + sn * qx + cs * qy,
                     wrap_angle(pt + float(q[2]))])


def _reference_inverse(a: np.ndarray) -> np.ndarray:
    p = np.asarray(a, dtype=np.float64)
    px, py, pt = float(p[0]), float(p[1]), float(p[2])
    cs, sn = math.cos(pt), math.sin(pt)
    return np.array([-cs * px - sn * py, sn * px - cs * py, wrap_angle(-pt)])


wide_poses = st.tuples(coords, coords, angles)


@given(wide_poses, wide_poses)
def test_single_pose_paths_equal_the_reference_bit_for_bit(
    p: tuple[float, float, float], q: tuple[float, float, float]
) -> None:
    a, b = np.array(p), np.array(q)
    want_c = _reference_compose(a, b)
    want_i = _reference_inverse(a)
    want_r = _reference_compose(_reference_inverse(a), b)
    for got, want in ((compose(a, b), want_c), (inverse(a), want_i), (relative(a, b), want_r),
                      # other inputs (lists, float32, int arrays) take the asarray path
                      (compose(list(p), list(q)), want_c), (inverse(list(p)), want_i),
                      (relative(list(p), b), want_r)):
        assert got.dtype == np.float64
        assert got.shape == (3,)
        assert got.tobytes() == want.tobytes()
    a32, b32 = a.astype(np.float32), b.astype(np.float32)
    assert compose(a32, b32).tobytes() == _reference_compose(a32, b32).tobytes()
    assert inverse(a32).tobytes() == _reference_inverse(a32).tobytes()
    ints = np.array([3, -2, 1])
    assert compose(ints, b).tobytes() == _reference_compose(ints, b).tobytes()
    assert inverse(ints).tobytes() == _reference_inverse(ints).tobytes()


def test_single_pose_paths_do_not_alias_their_inputs() -> None:
    a, b = np.array([1.0, 2.0, 3.0]), np.array([0.5, -0.5, 1.0])
    for out in (compose(a, b), inverse(a), relative(a, b)):
        assert not np.shares_memory(out, a)
        assert not np.shares_memory(out, b)
    assert a.tolist() == [1.0, 2.0, 3.0]
    assert b.tolist() == [0.5, -0.5, 1.0]
