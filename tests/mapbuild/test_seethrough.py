"""Walls the scans see through: the crossing counts, the builder's marks, and what they change."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from fusion.mapbuild import Extraction, build_map
from fusion.mapbuild.seethrough import SeeThrough, see_through
from fusion.sim.raycast import cast_rays
from fusion.types import (
    FieldMap,
    GroundTruthRecord,
    OdometryRecord,
    Pose,
    RangePointsRecord,
    Record,
    Segment,
)
from localizers.hough import build_reference
from localizers.hough.scoring import score_pose, wall_crossings

# A 12 x 8 m hall; a 2-m obstacle (a row of people, a cart) stands in it for the first
# fifth of the log only.
HALL = np.array([
    [0.0, 0.0, 12.0, 0.0],
    [12.0, 0.0, 12.0, 8.0],
    [12.0, 8.0, 0.0, 8.0],
    [0.0, 8.0, 0.0, 0.0],
])
OBSTACLE = np.array([[5.0, 3.0, 7.0, 3.0]])


def _scan(pose: np.ndarray, walls: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A 360-beam scan of ``walls`` from ``pose``, 1-cm noise, robot frame."""
    ang = pose[2] + np.linspace(-math.pi, math.pi, 360, endpoint=False)
    r = cast_rays(pose[:2], ang, walls[:, :2], walls[:, 2:], np.zeros((0, 2)), np.zeros(0))
    ok = np.isfinite(r)
    r = r[ok] + rng.normal(0.0, 0.01, int(ok.sum()))
    rel = ang[ok] - pose[2]
    return np.column_stack([r * np.cos(rel), r * np.sin(rel)])


def _hall_log(seed: int = 0) -> list[Record]:
    """80 scans along the hall at y 1.5 and 4.5 (the obstacle between), the obstacle in the
    first 16."""
    rng = np.random.default_rng(seed)
    recs: list[Record] = []
    for k in range(80):
        t = 0.1 * k
        y = 1.5 if k % 2 == 0 else 4.5
        pose = np.array([1.5 + 9.0 * k / 79, y, 0.2 * k])
        walls = np.vstack([HALL, OBSTACLE]) if k < 16 else HALL
        recs.append(OdometryRecord(t=t, pose=Pose(0, 0, 0)))
        recs.append(RangePointsRecord(t=t, points=_scan(pose, walls, rng)))
        recs.append(GroundTruthRecord(t=t, pose=Pose.from_array(pose)))
    return recs


def _near(found: Segment, seg: np.ndarray, tol: float = 0.15) -> bool:
    a, b = np.array(found.start), np.array(found.end)
    ends = [(a, b), (b, a)]
    return any(np.hypot(*(p - seg[:2])) < tol + 0.5 and np.hypot(*(q - seg[2:])) < tol + 0.5
               and abs(p[1] - seg[1]) < tol and abs(q[1] - seg[3]) < tol for p, q in ends)


def test_the_builder_marks_an_obstacle_that_was_gone_and_no_wall() -> None:
    res = build_map(_hall_log(), name="hall", min_hits=3)
    segs = res.field_map.segments
    obstacle = [s for s in segs if _near(s, OBSTACLE[0])]
    assert obstacle, "the obstacle's hits make a segment"
    assert all(s.see_through for s in obstacle)
    hall = [s for s in segs if not _near(s, OBSTACLE[0])]
    assert len(hall) >= 4
    assert not any(s.see_through for s in hall)
    assert res.seen_through == len(obstacle)
    # the mark leaves the segment in the map (its points are explained)...
    assert res.field_map.seg_is_wall.all()
    # ... but not among the walls that block sight
    ref = build_reference(res.field_map)
    assert len(ref.wall_a) == len(segs) - len(obstacle)


def test_a_zero_fraction_marks_nothing() -> None:
    res = build_map(_hall_log(), name="hall", min_hits=3,
                    extraction=Extraction(see_through=SeeThrough(min_hit_fraction=0.0)))
    assert res.seen_through == 0
    assert not any(s.see_through for s in res.field_map.segments)


def test_a_wall_behind_which_points_lie_within_the_margin_blocks() -> None:
    # a wall hit by 10 beams, and 10 beams that end 15 cm behind it (noise, a fit a little
    # off): within the 20-cm margin, no pass
    seg = np.array([[0.0, 2.0, 4.0, 2.0]])
    xs = np.linspace(0.5, 3.5, 10)
    origins = np.column_stack([xs, np.zeros(10)])
    on = np.column_stack([xs, np.full(10, 2.0)])
    behind = np.column_stack([xs, np.full(10, 2.15)])
    blocks, hits, passes = see_through(seg, np.vstack([on, behind]),
                                       np.vstack([origins, origins]), 0.05)
    assert hits[0] == 10
    assert passes[0] == 0
    assert blocks[0]
    far = np.column_stack([xs, np.full(10, 3.0)])  # 1 m behind: passes
    blocks, hits, passes = see_through(seg, np.vstack([on[:1], far]),
                                       np.vstack([origins[:1], origins]), 0.05)
    assert hits[0] == 1
    assert passes[0] == 10
    assert not blocks[0]


def test_a_grazing_beam_onto_the_next_segment_of_a_wall_does_not_pass() -> None:
    # a wall of two segments 1 deg apart; beams from far along it cross the first (its
    # inner part) and end 3-5 cm behind its line on the second, metres beyond along the beam
    first = np.array([[0.0, 0.0, 4.0, 0.0]])
    bend = math.radians(1.0)
    ends = np.column_stack([4.0 + np.linspace(2.0, 3.0, 5) * math.cos(bend),
                            np.linspace(2.0, 3.0, 5) * -math.sin(bend)])
    origins = np.tile([-3.0, 0.1], (5, 1))
    blocks, _, passes = see_through(first, ends, origins, 0.05)
    assert passes[0] == 0
    assert blocks[0]


def _crossings_exact(a: np.ndarray, b: np.ndarray, o: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Every ray against every wall, the exact scoring's test."""
    v = e - o
    w = b - a
    c = a[None, :, :] - o[:, None, :]
    den = v[:, None, 0] * w[None, :, 1] - v[:, None, 1] * w[None, :, 0]
    tn = c[..., 0] * w[None, :, 1] - c[..., 1] * w[None, :, 0]
    un = c[..., 0] * v[:, None, 1] - c[..., 1] * v[:, None, 0]
    sg = np.where(den >= 0.0, 1.0, -1.0)
    den, tn, un = den * sg, tn * sg, un * sg
    hit = (den > 1e-12) & (tn > 1e-6 * den) & (tn < (1 - 1e-6) * den) & (un >= 0) & (un <= den)
    return np.asarray(hit.sum(axis=0))


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_wall_crossings_count_what_the_exact_test_counts(seed: int) -> None:
    rng = np.random.default_rng(seed)
    a = rng.uniform(-5.0, 5.0, (30, 2))
    b = a + rng.uniform(-3.0, 3.0, (30, 2))
    o = rng.uniform(-7.0, 7.0, (200, 2))
    e = rng.uniform(-7.0, 7.0, (200, 2))
    got = wall_crossings(a, b, o, e)
    want = _crossings_exact(a, b, o, e)
    # a ray through a wall's end point may count on one side of rounding or the other
    assert np.abs(got - want).max() <= 1
    assert np.abs(got - want).sum() <= 2


def test_a_seen_through_wall_does_not_count_against_the_right_pose() -> None:
    # the robot at the right pose sees the far wall through a marked obstacle
    hall = [Segment(f"h{k}", "wall", (float(r[0]), float(r[1])), (float(r[2]), float(r[3])))
            for k, r in enumerate(HALL)]
    pose = np.array([6.0, 1.5, 0.0])
    pts = _scan(pose, HALL, np.random.default_rng(1))
    for marked, floor in ((False, None), (True, 0.95)):
        obstacle = Segment("o", "wall", (5.0, 3.0), (7.0, 3.0), see_through=marked)
        ref = build_reference(FieldMap("hall", (*hall, obstacle)))
        score = score_pose(ref, pts, pose, 0.06)
        if floor is None:
            assert score < 0.9  # the beams through the obstacle count against the pose
        else:
            assert score >= floor
