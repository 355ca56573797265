"""The point refinement (localizers.hough.refine.refine_pose, compiled in
localizers.hough._point_kernels) on a room whose corners give two candidate segments per
cell: its pairs and its refusals."""

from __future__ import annotations

import numpy as np

from fusion.geometry import inverse, transform_points
from localizers.hough.refine import Refinement, refine_pose, segment_field

SCHEDULE = (0.3, 0.2, 0.15, 0.1, 0.07, 0.05, 0.05)

# an 8 m x 5 m room with a pillar, a slanted cupboard and a wall touching a corner: points
# near corners have two candidate segments in their cell
SEGMENTS = np.array([
    [0.0, 0.0, 8.0, 0.0], [8.0, 0.0, 8.0, 5.0], [8.0, 5.0, 0.0, 5.0], [0.0, 5.0, 0.0, 0.0],
    [5.0, 2.0, 5.6, 2.0], [5.6, 2.0, 5.6, 2.5], [1.0, 4.2, 2.5, 4.6], [3.0, 0.0, 3.0, 1.2],
])
FIELD = segment_field(SEGMENTS[:, :2], SEGMENTS[:, 2:], max(SCHEDULE))


def scan(rng: np.random.Generator, pose: np.ndarray, clutter: int) -> np.ndarray:
    """Noisy points along every segment and ``clutter`` random points, ``base`` frame."""
    pts = []
    for a, b in zip(SEGMENTS[:, :2], SEGMENTS[:, 2:], strict=True):
        f = rng.uniform(0.0, 1.0, (40, 1))
        pts.append(a + f * (b - a))
    pts.append(rng.uniform((0.0, 0.0), (8.0, 5.0), (clutter, 2)))
    world = np.vstack(pts) + rng.normal(0.0, 0.01, (40 * len(SEGMENTS) + clutter, 2))
    return transform_points(inverse(pose), world)


def agree(a: Refinement | None, b: Refinement | None) -> None:
    assert (a is None) == (b is None)
    if a is None or b is None:
        return
    assert a.inliers == b.inliers
    np.testing.assert_allclose(b.pose, a.pose, atol=1e-9)
    np.testing.assert_allclose(b.information, a.information, rtol=1e-9, atol=1e-9)
    assert abs(a.rms - b.rms) < 1e-9


def test_too_few_pairs_give_no_result() -> None:
    """The 40 points of one segment pair with it: a refinement needs ``min_pairs`` of
    them at every step (one segment leaves the position along it open; the damping
    keeps it where it is)."""
    rng = np.random.default_rng(3)
    truth = np.array([4.0, 2.5, 0.2])
    pts = scan(rng, truth, 0)[:40]  # the first segment's points only
    for min_pairs in (5, 40):
        got = refine_pose(FIELD, pts, truth, SCHEDULE, 0.03, 0.05, min_pairs=min_pairs)
        assert got is not None
        assert got.inliers == 40
    assert refine_pose(FIELD, pts, truth, SCHEDULE, 0.03, 0.05, min_pairs=41) is None


def test_points_outside_the_grid_are_not_paired() -> None:
    truth = np.array([4.0, 2.5, 0.0])
    rng = np.random.default_rng(5)
    pts = scan(rng, truth, 0)
    far = np.vstack([pts, np.full((50, 2), 1e4)])  # beyond the grid on every side
    ref = refine_pose(FIELD, pts, truth, SCHEDULE, 0.03, 0.05)
    got = refine_pose(FIELD, far, truth, SCHEDULE, 0.03, 0.05)
    agree(ref, got)
    assert got is not None
    np.testing.assert_allclose(got.pose[:2], truth[:2], atol=0.01)
