"""The segments fitted to the scan points: bent, stepped and thick walls (fusion.mapbuild.fit)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from test_mapbuild import _found, _length_covered, _on_line, _random_scene, _sim_log

from fusion.geometry import point_segment_distance
from fusion.mapbuild import build_map
from fusion.mapbuild.coverage import distance_to_segments, nearest_segment
from fusion.mapbuild.fit import FitParams, fit_to_points, split_to_points
from fusion.mapbuild.segments import merge_collinear, refit_segments, snap_corners
from fusion.types import FloatArray

K = np.arange(60)
#: The robot drives along the wall 1.5 m from it, a 360-deg scanner, 2-cm range noise
#: (the builder measures a 4-5 cm wall tolerance, as on the real logs).
ALONG = np.column_stack([0.5 + 0.19 * K, np.full(60, 1.5), np.zeros(60)])


def _wall_error(walls: np.ndarray, found: np.ndarray) -> float:
    """90th percentile of the distance from points 1 cm apart along the true walls to the
    found segments, metres."""
    pts = []
    for w in walls:
        n = int(np.hypot(*(w[2:4] - w[0:2])) / 0.01) + 1
        pts.append(np.column_stack([np.linspace(w[0], w[2], n), np.linspace(w[1], w[3], n)]))
    return float(np.quantile(distance_to_segments(np.vstack(pts), found, 0.5), 0.9))


def test_a_bent_wall_is_split_into_its_two_arms() -> None:
    # two 8-m arms 2 deg apart: one straight segment over both lies up to 7 cm off their
    # ends; the pieces lie on the arms
    b = math.radians(2.0)
    walls = np.array([[0.0, 0.0, 8.0, 0.0], [8.0, 0.0, 8.0 + 8 * math.cos(b), 8 * math.sin(b)]])
    poses = np.column_stack([0.5 + 0.25 * K, np.full(60, 1.5), np.zeros(60)])
    res = build_map(_sim_log(walls, poses, noise=0.02, beams=361, fov=2 * math.pi),
                    name="bent")
    found = _found(res)
    assert _wall_error(walls, found) <= 0.005
    for w in walls:
        along = _on_line(found, w[0:2], w[2:4], off=0.01, deg=0.5)
        assert _length_covered(along, w[0:2], w[2:4]) >= 0.9 * 8.0
    assert len(found) <= 6  # pieces, not a chain of fragments
    assert res.coverage is not None
    assert res.coverage.fraction >= 0.99


def test_a_stepped_wall_gets_a_segment_on_each_face() -> None:
    # a 6-cm step at x = 6 (a pilaster, a recess): within the wall's half-width of one
    # line, so the growing makes one segment across both faces
    walls = np.array([[0.0, 0.0, 6.0, 0.0], [6.0, 0.0, 6.0, 0.06], [6.0, 0.06, 12.0, 0.06]])
    res = build_map(_sim_log(walls, ALONG, noise=0.02, beams=361, fov=2 * math.pi),
                    name="step")
    found = _found(res)
    for w in (walls[0], walls[2]):
        along = _on_line(found, w[0:2], w[2:4], off=0.01, deg=0.5)
        assert _length_covered(along, w[0:2], w[2:4]) >= 0.9 * 6.0
    assert _wall_error(walls[[0, 2]], found) <= 0.005
    assert res.coverage is not None
    assert res.coverage.fraction >= 0.99


def test_both_faces_of_a_thin_wall_seen_from_either_side_are_on_their_hits() -> None:
    # a 6-cm thick wall, the robot passing on both sides: each face's segment claims
    # the cells of the other's near side, and from the cells alone one comes out 3 cm off
    walls = np.array([[0.0, 0.0, 10.0, 0.0], [10.0, 0.0, 10.0, 0.06], [10.0, 0.06, 0.0, 0.06],
                      [0.0, 0.06, 0.0, 0.0]])
    below = np.column_stack([0.5 + 0.15 * K, np.full(60, -1.2), np.zeros(60)])
    above = np.column_stack([9.5 - 0.15 * K, np.full(60, 1.3), np.full(60, math.pi)])
    res = build_map(_sim_log(walls, np.vstack([below, above]), noise=0.02, beams=361,
                             fov=2 * math.pi), name="thin wall")
    found = _found(res)
    for w in (walls[0], walls[2]):
        along = _on_line(found, w[0:2], w[2:4], off=0.01, deg=0.3)
        assert _length_covered(along, w[0:2], w[2:4]) >= 0.95 * 10.0
    assert _wall_error(walls[[0, 2]], found) <= 0.005


def test_a_long_straight_noisy_wall_is_not_split() -> None:
    rng = np.random.default_rng(4)
    x = rng.uniform(0.0, 30.0, 20000)
    pts = np.column_stack([x, rng.normal(0.0, 0.02, len(x))])
    segs = np.array([[0.0, 0.01, 30.0, 0.01]])
    out = split_to_points(fit_to_points(segs, pts, 0.05), pts, 0.05)
    assert len(out) == 1
    assert abs(out[0, 1]) < 0.002
    assert abs(out[0, 3]) < 0.002


def test_a_split_needs_a_bend_beyond_the_threshold() -> None:
    # a 6-cm step, the points up to 3 cm off the one line through both faces: split at
    # bend x tolerance = 2.5 cm (tolerance 5 cm), not at 5 cm
    rng = np.random.default_rng(5)
    x = rng.uniform(0.0, 10.0, 8000)
    pts = np.column_stack([x, np.where(x < 5.0, 0.0, 0.06) + rng.normal(0.0, 0.01, len(x))])
    segs = fit_to_points(np.array([[0.0, 0.03, 10.0, 0.03]]), pts, 0.05)
    split = split_to_points(segs, pts, 0.05)
    assert len(split) == 2
    cut = sorted(split[:, [0, 2]].ravel())[1:3]
    assert np.allclose(cut, 5.0, atol=0.1)
    assert len(split_to_points(segs, pts, 0.05, FitParams(bend=1.0))) == 1


@settings(max_examples=30, deadline=None)
@given(st.floats(-math.pi, math.pi), st.floats(-0.05, 0.05), st.floats(-1.0, 1.0),
       st.integers(0, 1000))
def test_fit_moves_a_segment_onto_its_points(angle: float, shift: float, tilt_deg: float,
                                             seed: int) -> None:
    # points on a 5-m wall; the segment starts up to 5 cm off and 1 deg turned (within
    # the band of 1.5 x 5 cm), and ends on the points' line with its extent kept
    rng = np.random.default_rng(seed)
    u = np.array([math.cos(angle), math.sin(angle)])
    n = np.array([-u[1], u[0]])
    a = rng.uniform(-5.0, 5.0, 2)
    t = rng.uniform(0.0, 5.0, 3000)
    pts = a + t[:, None] * u + rng.normal(0.0, 0.015, len(t))[:, None] * n
    tilt = math.radians(tilt_deg)
    v = math.cos(tilt) * u + math.sin(tilt) * n
    start = a + shift * n
    seg = np.concatenate([start, start + 5.0 * v])[None, :]
    out = fit_to_points(seg, pts, 0.05)
    ends = out[0].reshape(2, 2)
    assert np.all(np.abs((ends - a) @ n) <= 0.004)
    assert abs(float(np.hypot(*(ends[1] - ends[0]))) - 5.0) <= 0.01
    assert abs(float((ends[0] - a) @ u)) <= 0.01  # the start stays at the start


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000))
def test_nearest_segment_is_the_nearest(seed: int) -> None:
    segs, pts = _random_scene(seed)
    if len(segs) == 0:
        return
    every = point_segment_distance(pts, segs[:, 0:2], segs[:, 2:4])
    owner, dist = nearest_segment(pts, segs, 0.3)
    near = every.min(axis=1) <= 0.29
    # a point near the map has an owner, and it is (within the sampling's 0.25 mm) the
    # nearest segment; a point beyond the limit has none
    assert np.all(owner[near] >= 0)
    got = every[np.flatnonzero(near), owner[near]]
    assert np.all(got <= every.min(axis=1)[near] + 0.00026)
    assert np.allclose(dist[near], got)
    assert np.all(owner[every.min(axis=1) > 0.31] == -1)


def test_the_band_reaches_beyond_the_wall_half_width() -> None:
    # points spread 1.5 cm about y = 0, a segment 5.5 cm off them (tolerance 5 cm): the
    # band of 1.5 x 5 cm reaches 2 cm beyond them, and one round puts the segment within
    # 5 mm; a band of the half-width alone sees only their far side and stops 1.5 cm off
    rng = np.random.default_rng(6)
    x = rng.uniform(0.0, 6.0, 6000)
    pts = np.column_stack([x, rng.normal(0.0, 0.015, len(x))])
    seg = np.array([[0.0, 0.055, 6.0, 0.055]])
    out = fit_to_points(seg, pts, 0.05, FitParams(rounds=1))
    assert np.all(np.abs(out[0, [1, 3]]) <= 0.005)


def test_the_segment_steps_leave_the_callers_segments_unchanged() -> None:
    """Each step returns new segments: the array it was given is the same afterwards, also
    where the step moved every end."""
    # a 4 m x 3 m room's walls, each 2 cm off its cells and stopping 5 cm short of a corner
    t = np.linspace(0.0, 1.0, 81)[:, None]
    corners = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 3.0], [0.0, 3.0]])
    pts = np.vstack([corners[i] + t * (corners[(i + 1) % 4] - corners[i]) for i in range(4)])
    wts = np.ones(len(pts))
    given_segs = np.array([[0.05, 0.02, 3.95, 0.02], [3.98, 0.05, 3.98, 2.95],
                           [3.95, 3.02, 0.05, 3.02], [-0.02, 2.95, -0.02, 0.05]])
    before = given_segs.copy()
    steps: list[Callable[[FloatArray], FloatArray]] = [
        lambda s: refit_segments(s, pts, wts, 0.1),
        lambda s: snap_corners(s, 0.2),
        lambda s: merge_collinear(s, 2.0, 0.05, 0.5),
        lambda s: fit_to_points(s, pts, 0.1),
        lambda s: split_to_points(s, pts, 0.1),
    ]
    moved = 0
    for step in steps:
        out = step(given_segs)
        np.testing.assert_array_equal(given_segs, before)
        moved += not np.array_equal(out, before)
    assert moved >= 3  # refit, snap and fit move the ends: the check is not of a no-op
