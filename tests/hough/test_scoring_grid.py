"""score_poses on maps of many segments: the cell lists give the exact path's scores."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import localizers.hough.scoring as scoring
from fusion.geometry import point_segment_distance, transform_points_by
from fusion.sim.scanned_walls import scanned_walls
from fusion.types import FieldMap, FloatArray
from localizers.hough._score_kernels import cell_lists
from localizers.hough.refmap import ReferenceMap, build_reference
from localizers.hough.scoring import (
    SCORE_GRID_SEGMENTS,
    coarse_scores,
    coarse_scores_at,
    near_grid,
    score_grids,
    score_poses,
)

ROOMS_X = (0.0, 5.0, 10.0, 15.0, 20.0)
ROOMS_Y = (0.0, 4.0, 10.0, 14.0)
DOOR = (6.0, 7.0)
"""A door in the wall x = 5 (y from 6 to 7 m): rays through it see into the next room."""


def building(seed: int = 0) -> FieldMap:
    """A 20 m x 14 m building of twelve rooms, its walls in pieces of 0.1-0.4 m (a map
    built from real scans), a few of them missing, and a door at ``DOOR`` in x = 5."""
    walls = [((ROOMS_X[0], y), (ROOMS_X[-1], y)) for y in ROOMS_Y]
    for x in ROOMS_X:
        if x == 5.0:
            walls += [((x, ROOMS_Y[0]), (x, DOOR[0])), ((x, DOOR[1]), (x, ROOMS_Y[-1]))]
        else:
            walls.append(((x, ROOMS_Y[0]), (x, ROOMS_Y[-1])))
    return FieldMap("building", scanned_walls(walls, np.random.default_rng(seed)))


@pytest.fixture(scope="module")
def ref() -> ReferenceMap:
    r = build_reference(building())
    assert len(r.seg_alpha) >= 500 > SCORE_GRID_SEGMENTS
    assert len(r.wall_a) == len(r.seg_alpha)
    return r


def scan_points(rng: np.random.Generator, n: int) -> FloatArray:
    """``n`` points around the robot (``base`` frame), up to 9 m: many land on walls
    of a building whose rooms are 5 m wide, others in rooms or through walls."""
    ang = rng.uniform(-math.pi, math.pi, n)
    r = rng.uniform(0.3, 9.0, n)
    return np.column_stack([r * np.cos(ang), r * np.sin(ang)])


def wall_points(rng: np.random.Generator, fm: FieldMap, pose: FloatArray, n: int,
                reach: float = 3.0) -> FloatArray:
    """``n`` points on the map's segments whose middle is within ``reach`` (in x and y) of
    ``pose``, 4 cm noise, in the frame of a robot at ``pose``: points at every distance
    from the segments around the tolerances."""
    mid = 0.5 * (fm.seg_start + fm.seg_end)
    inside = np.flatnonzero(np.all(np.abs(mid - pose[:2]) <= reach, axis=1))
    if len(inside) == 0:
        inside = np.arange(len(fm.segments))
    k = inside[rng.integers(0, len(inside), n)]
    t = rng.uniform(0.0, 1.0, n)[:, None]
    p = fm.seg_start[k] + t * (fm.seg_end[k] - fm.seg_start[k]) + rng.normal(0.0, 0.04, (n, 2))
    c, s = math.cos(pose[2]), math.sin(pose[2])
    d = p - pose[:2]
    return np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])


def random_poses(rng: np.random.Generator, h: int) -> FloatArray:
    """Poses in and around the building (some outside it), any heading."""
    return np.column_stack([rng.uniform(-2.0, 22.0, h), rng.uniform(-2.0, 16.0, h),
                            rng.uniform(-math.pi, math.pi, h)])


@pytest.mark.parametrize("tol", [0.05, 0.06, 0.12, 0.3])
def test_grid_scores_are_the_exact_scores_for_random_poses(ref: ReferenceMap, tol: float) -> None:
    """On 64 random poses with scans of random and on-wall points, the grid path's scores
    are the exact path's: at most one point in a scan may count otherwise (a point at the
    tolerance or a ray through a wall's end, decided by rounding), and almost none do."""
    rng = np.random.default_rng(int(tol * 100))
    poses = random_poses(rng, 64)
    poses[0] = (7.5, 7.0, 0.3)  # in the room (5-10, 4-10): its walls are the on-wall points
    on_walls = wall_points(rng, ref.field_map, poses[0], 150, reach=2.6)
    pts = np.vstack([scan_points(rng, 150), on_walls])
    grid = score_poses(ref, pts, poses, tol)
    # the grid path ran: it built the map's cells, for this tolerance at least
    assert any(m is ref and g.tol >= tol for m, g in scoring._GRIDS.values())
    exact = score_poses(ref, pts, poses, tol, exact=True)
    diff = np.abs(grid - exact)
    assert np.all(diff <= 1.0 / len(pts) + 1e-12)
    assert np.count_nonzero(diff > 1e-12) <= 1
    # the scans do exercise both tests: points near walls, and points seen through them
    assert exact.min() < -0.3
    assert float(score_poses(ref, on_walls, poses[:1], tol, exact=True)[0]) > 0.3


@settings(max_examples=25, deadline=None)
@given(
    x=st.floats(-1.0, 21.0), y=st.floats(-1.0, 15.0), th=st.floats(-math.pi, math.pi),
    seed=st.integers(0, 2**16),
)
def test_grid_score_of_any_pose_is_the_exact_score(
    ref: ReferenceMap, x: float, y: float, th: float, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    pose = np.array([[x, y, th]])
    pts = np.vstack([scan_points(rng, 60), wall_points(rng, ref.field_map, pose[0], 60)])
    grid = score_poses(ref, pts, pose, 0.06)
    exact = score_poses(ref, pts, pose, 0.06, exact=True)
    assert abs(float(grid[0] - exact[0])) <= 1.0 / len(pts) + 1e-12


def test_a_scan_of_the_next_room_is_seen_through_the_wall(ref: ReferenceMap) -> None:
    """From room (0-5, 4-10), points in the middle of the next room (5-10, 4-10), on no
    wall: seen through the wall x = 5 below the door, each counts -1; through the door,
    0; the grid path says so as the exact path does."""
    robot = np.array([[2.5, 5.0, 0.0]])
    behind = np.column_stack([np.full(20, 5.0), np.linspace(-0.6, 0.3, 20)])  # at x 7.5
    through_door = np.column_stack([np.full(5, 5.0), np.linspace(2.8, 3.2, 5)])  # door: y 6.4-6.6
    for pts, want in ((behind, -1.0), (through_door, 0.0)):
        exact = score_poses(ref, pts, robot, 0.06, exact=True)
        grid = score_poses(ref, pts, robot, 0.06)
        assert float(exact[0]) == pytest.approx(want, abs=1e-12)
        assert float(grid[0]) == pytest.approx(want, abs=1e-12)
    # just short of the wall: not through it (the ray is shortened by the tolerance)
    short = np.array([[2.45, -1.0]])  # at x = 4.95, within 6 cm of the wall
    assert float(score_poses(ref, short, robot, 0.06)[0]) >= 0.0


def test_cell_lists_hold_every_segment_within_the_reach(ref: ReferenceMap) -> None:
    """Each cell's list holds the segments within its reach of the cell's centre: every
    segment within ``tol`` of a point is in the list of the point's cell."""
    g = score_grids(ref, 0.12)
    first, items, origin, res, h, w = g.near
    rng = np.random.default_rng(3)
    # anywhere on the grid (its extent depends on the largest tolerance asked so far)
    q = np.column_stack([rng.uniform(origin[0], origin[0] + w * res, 3000),
                         rng.uniform(origin[1], origin[1] + h * res, 3000)])
    d = point_segment_distance(q, ref.field_map.seg_start, ref.field_map.seg_end)
    j = np.floor((q[:, 0] - origin[0]) / res).astype(int)
    i = np.floor((q[:, 1] - origin[1]) / res).astype(int)
    checked = 0
    for n in range(len(q)):
        c = i[n] * w + j[n]
        listed = set(items[first[c]:first[c + 1]].tolist())
        within = set(np.flatnonzero(d[n] <= g.tol).tolist())
        assert within <= listed
        checked += len(within)
    assert checked > 1000


def test_cell_lists_of_one_segment() -> None:
    """A segment from (0, 0) to (1, 0) on cells of 0.5 m from (-1, -1), reach 0.4 m:
    listed in the cells whose centre is within the reach, nowhere else."""
    first, items = cell_lists(np.array([[0.0, 0.0]]), np.array([[1.0, 0.0]]),
                              np.array([-1.0, -1.0]), 0.5, 4, 6, 0.4)
    listed = np.zeros((4, 6), dtype=bool)
    for c in range(24):
        if first[c + 1] > first[c]:
            assert items[first[c]:first[c + 1]].tolist() == [0]
            listed[c // 6, c % 6] = True
    # centres at y = -0.25 and 0.25, x from -0.25 to 1.25 (the ends' cells: 0.35 m from
    # an end); those at y = +-0.75 or x = -0.75, 1.75 are 0.5 m or more from it
    want = np.zeros((4, 6), dtype=bool)
    want[1:3, 1:5] = True
    assert listed.tolist() == want.tolist()


def test_larger_cells_on_a_large_map_keep_the_scores(
    ref: ReferenceMap, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A map too large for :data:`MAX_CELLS` cells of the default size gets larger cells
    (the reaches grow with them): the scores stay the exact ones."""
    big = build_reference(building(seed=1))
    monkeypatch.setattr(scoring, "MAX_CELLS", 2000)
    g = score_grids(big, 0.06)
    assert g.near[3] > 2 * scoring.NEAR_CELL_M
    assert g.walls[3] > scoring.WALL_CELL_M
    rng = np.random.default_rng(5)
    poses = random_poses(rng, 32)
    pts = np.vstack([scan_points(rng, 100), wall_points(rng, big.field_map, poses[0], 100)])
    diff = np.abs(score_poses(big, pts, poses, 0.06) - score_poses(big, pts, poses, 0.06,
                                                                   exact=True))
    assert np.all(diff <= 1.0 / len(pts) + 1e-12)


def test_small_maps_keep_the_exact_path(office_map: FieldMap) -> None:
    """A map of few segments is scored by the exact path: the same numbers, to the bit,
    as ``exact=True`` (one implementation), and no grid is built for it."""
    small = build_reference(office_map)
    assert len(small.seg_alpha) <= SCORE_GRID_SEGMENTS
    rng = np.random.default_rng(7)
    poses = np.column_stack([rng.uniform(0, 8, 16), rng.uniform(0, 6, 16),
                             rng.uniform(-3, 3, 16)])
    pts = scan_points(rng, 100)
    got = score_poses(small, pts, poses, 0.06)
    assert got.tolist() == score_poses(small, pts, poses, 0.06, exact=True).tolist()
    assert all(entry[0] is not small for entry in scoring._GRIDS.values())


def test_coarse_scores_at_are_the_grid_lookups(ref: ReferenceMap) -> None:
    """The compiled coarse scoring (points transformed one at a time) counts the points
    :meth:`NearGrid.lookup` finds near: at most a point in a scan differs (a point on a
    cell's edge, decided by the rounding of the transform), and it scores the true pose
    of on-wall points high."""
    grid = near_grid(ref, 0.15)
    rng = np.random.default_rng(11)
    poses = random_poses(rng, 500)
    poses[0] = (7.5, 7.0, 0.3)
    pts = np.vstack([scan_points(rng, 40),
                     wall_points(rng, ref.field_map, poses[0], 40, reach=2.6)])
    px, py = transform_points_by(poses, pts)
    want = coarse_scores(ref, px, py, 0.15, grid)
    got = coarse_scores_at(ref, poses, pts, 0.15, grid)
    assert got.shape == (500,)
    assert np.all(np.abs(got - want) <= 1.0 / len(pts) + 1e-12)
    assert np.count_nonzero(np.abs(got - want) > 1e-12) <= 2
    assert got[0] >= 0.5 > float(np.median(got))
    # without a grid: the exact coarse scores of the transformed points
    assert coarse_scores_at(ref, poses[:5], pts, 0.15).tolist() == coarse_scores(
        ref, px[:5], py[:5], 0.15).tolist()
