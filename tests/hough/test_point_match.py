"""The point-to-segment refinement (localizers.hough.refine) and the Hough localizer's
``refine`` step (docs/hough.md, "Point refinement")."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError
from scenes import corridor, room

import localizers.hough.localizer as hl
import localizers.hough.refine as pm
from fusion.geometry import inverse, point_segment_distance, transform_points, wrap_angle
from fusion.sim.hough_scans import simulate_scan
from fusion.types import FieldMap, Pose, Report, ReportStatus, Segment
from localizers.hough import HoughConfig, HoughLocalizer
from localizers.hough.refine import SegmentField, refine_pose, segment_field
from localizers.hough.refmap import build_reference

SCHEDULE = (0.3, 0.2, 0.1, 0.1, 0.05, 0.05)


def wall_points(fm: FieldMap, pose: np.ndarray, n_per_m: float = 20.0) -> np.ndarray:
    """Points along every segment (no occlusion), in the ``base`` frame of ``pose``."""
    pts = []
    for a, b in zip(fm.seg_start, fm.seg_end, strict=True):
        k = max(int(np.hypot(*(b - a)) * n_per_m), 2)
        f = (np.arange(k) + 0.5) / k
        pts.append(a + f[:, None] * (b - a))
    return transform_points(inverse(pose), np.vstack(pts))


def nearest(field: SegmentField, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A point's segment as the compiled pairing takes it (the reference): the nearer of
    its cell's two, its signed distance to that segment's line, and whether the point is
    paired (its cell has a segment and its projection falls between that one's ends)."""
    h, w, _ = field.index.shape
    j = np.floor((points[:, 0] - field.origin[0]) / field.res).astype(np.intp)
    i = np.floor((points[:, 1] - field.origin[1]) / field.res).astype(np.intp)
    inside = (i >= 0) & (i < h) & (j >= 0) & (j < w)
    pair = field.index[np.clip(i, 0, h - 1), np.clip(j, 0, w - 1)].astype(np.intp)
    pair[~inside] = -1
    valid = pair >= 0
    cand = np.where(valid, pair, 0)
    v = points[:, None, :] - field.start[cand]
    along = np.einsum("nck,nck->nc", v, field.direction[cand])
    across = np.einsum("nck,nck->nc", v, field.normal[cand])
    past = along - np.clip(along, 0.0, field.length[cand])
    k = np.argmin(np.where(valid, across * across + past * past, np.inf), axis=1)
    rows = np.arange(len(points))
    return cand[rows, k], across[rows, k], valid[rows, k] & (past[rows, k] == 0.0)


def test_the_field_holds_the_nearest_segment_to_within_a_cell() -> None:
    """A point's segment (its cell's) is within res * sqrt(2) of the nearest one, and no
    segment is found for points farther than the reach from all of them."""
    fm = room()
    field = segment_field(fm.seg_start, fm.seg_end, reach=0.3, res=0.05)
    rng = np.random.default_rng(3)
    p = rng.uniform((-1.0, -1.0), (9.0, 6.0), size=(4000, 2))
    d = point_segment_distance(p, fm.seg_start, fm.seg_end)
    seg, dist, paired = nearest(field, p)
    h, w, _ = field.index.shape
    j = np.floor((p[:, 0] - field.origin[0]) / field.res).astype(int)
    i = np.floor((p[:, 1] - field.origin[1]) / field.res).astype(int)
    inside = (i >= 0) & (i < h) & (j >= 0) & (j < w)
    first = np.where(inside, field.index[np.clip(i, 0, h - 1), np.clip(j, 0, w - 1), 0], -1)
    found = first >= 0
    best = d.min(axis=1)
    # the cell's nearest segment is within a cell diagonal of the point's nearest; the
    # point's own segment (the nearer of the cell's two) is its nearest outright here
    assert np.all(d[found, first[found]] <= best[found] + field.res * math.sqrt(2) + 1e-12)
    assert not np.any(found & (best > 0.3 + 2 * field.res))
    assert np.all(found[best < 0.3 - field.res])
    mine = np.where(found, seg, 0)
    assert np.all(d[found, mine[found]] <= best[found] + 1e-12)
    # a paired point's distance is its signed distance to that segment's line
    a = fm.seg_start[seg[paired]]
    u = fm.seg_end[seg[paired]] - a
    cross = (u[:, 0] * (p[paired, 1] - a[:, 1]) - u[:, 1] * (p[paired, 0] - a[:, 0]))
    np.testing.assert_allclose(dist[paired], cross / np.hypot(u[:, 0], u[:, 1]), atol=1e-12)
    assert not np.any(paired & ~found)


def test_the_fields_distances_are_the_nearest_segments_up_to_the_reach() -> None:
    """The numpy lookup (SegmentField.distances) on points of any shape: the distance to
    the nearest segment where that is within the reach (less a cell), the reach where the
    nearest is farther (beyond a cell's margin), never more."""
    fm = room()
    field = segment_field(fm.seg_start, fm.seg_end, reach=0.3, res=0.05)
    rng = np.random.default_rng(4)
    p = rng.uniform((-1.0, -1.0), (9.0, 6.0), size=(4000, 2))
    best = point_segment_distance(p, fm.seg_start, fm.seg_end).min(axis=1)
    got = field.distances(p[:, 0].reshape(40, 100), p[:, 1].reshape(40, 100)).ravel()
    assert np.all(got <= 0.3)
    near = best < 0.3 - field.res
    far = best > 0.3 + 2 * field.res
    assert near.sum() > 500
    assert far.sum() > 500
    np.testing.assert_allclose(got[near], best[near], atol=1e-12)
    assert np.all(got[far] == 0.3)


def test_a_large_map_gets_coarser_cells(monkeypatch: pytest.MonkeyPatch) -> None:
    fm = room()
    monkeypatch.setattr(pm, "MAX_CELLS", 10_000)
    field = segment_field(fm.seg_start, fm.seg_end, reach=0.3, res=0.01)
    assert field.res > 0.01
    assert field.index.size <= 2 * 1.2 * 10_000  # the margins add a few rows and columns
    assert np.count_nonzero(field.index >= 0) > 0


@settings(max_examples=40, deadline=None)
@given(
    x=st.floats(1.0, 7.0),
    y=st.floats(1.0, 4.0),
    th=st.floats(-math.pi, math.pi),
    dx=st.floats(-0.1, 0.1),
    dy=st.floats(-0.1, 0.1),
    dth=st.floats(-math.radians(4.0), math.radians(4.0)),
)
def test_refinement_recovers_the_pose_from_a_start_off_by_10_cm_and_4_deg(
    x: float, y: float, th: float, dx: float, dy: float, dth: float
) -> None:
    fm = room()
    field = segment_field(fm.seg_start, fm.seg_end, reach=0.3)
    true = np.array([x, y, th])
    pts = wall_points(fm, true)
    r = refine_pose(field, pts, true + np.array([dx, dy, dth]), SCHEDULE + (0.05,) * 4, 0.03, 0.05)
    assert r is not None
    assert abs(r.pose[0] - x) < 1e-6
    assert abs(r.pose[1] - y) < 1e-6
    assert abs(wrap_angle(r.pose[2] - th)) < 1e-7
    assert r.inliers == len(pts)
    assert r.rms < 1e-6


def test_points_off_the_map_do_not_move_the_result() -> None:
    """A blob in the middle of the room (beyond the reach) and a box 12 cm in front of a
    wall (within the first reach, beyond the last): the pose is still found."""
    fm = room()
    field = segment_field(fm.seg_start, fm.seg_end, reach=0.3)
    true = np.array([3.0, 2.0, 0.4])
    rng = np.random.default_rng(1)
    blob = rng.normal((3.5, 3.0), 0.2, size=(150, 2))
    box = np.stack([np.linspace(6.0, 7.0, 40), np.full(40, 0.12)], axis=1)
    clutter_base = transform_points(inverse(true), np.vstack([blob, box]))
    pts = np.vstack([wall_points(fm, true), clutter_base])
    start = true + np.array([0.06, -0.05, math.radians(2.0)])
    r = refine_pose(field, pts, start, SCHEDULE, 0.03, 0.05)
    assert r is not None
    assert np.hypot(*(r.pose[:2] - true[:2])) < 2e-3
    assert abs(wrap_angle(r.pose[2] - true[2])) < math.radians(0.05)
    # the Huber weights are what keeps the box from pulling: least squares moves more
    ls = refine_pose(field, pts, start, (0.3,) * 6, 1e9, 0.05)
    assert ls is not None
    assert np.hypot(*(ls.pose[:2] - true[:2])) > 5e-3


def test_too_few_points_near_the_map_give_no_result() -> None:
    fm = room()
    field = segment_field(fm.seg_start, fm.seg_end, reach=0.3)
    true = np.array([3.0, 2.0, 0.4])
    pts = wall_points(fm, true, n_per_m=20.0)[:9]
    assert refine_pose(field, pts, true, SCHEDULE, 0.03, 0.05) is None
    far = np.array([[100.0, 100.0]] * 50)
    assert refine_pose(field, far, true, SCHEDULE, 0.03, 0.05) is None


def test_a_corridor_leaves_the_position_along_it_unobserved() -> None:
    fm = corridor()
    field = segment_field(fm.seg_start, fm.seg_end, reach=0.3)
    true = np.array([2.0, 0.1, 0.05])
    pts = wall_points(fm, true)
    pts = pts[np.hypot(pts[:, 0], pts[:, 1]) < 10.0]
    r = refine_pose(field, pts, true + np.array([0.3, 0.05, 0.02]), SCHEDULE, 0.03, 0.05)
    assert r is not None
    w, v = np.linalg.eigh(r.information[:2, :2])
    assert w[0] < 1e-9 * w[1]  # along the walls: no information
    assert abs(abs(v[0, 0]) - 1.0) < 1e-6
    assert abs(r.pose[1] - true[1]) < 1e-9
    assert abs(r.pose[2] - true[2]) < 1e-9
    assert abs(r.pose[0] - (true[0] + 0.3)) < 1e-6  # the damping holds x where it was


# ------------------------------------------------------------------ the localizer


def loc_for(fm: FieldMap, **kw: object) -> HoughLocalizer:
    """A localizer on ``fm`` with ``kw``; without ``refine`` in them, the line match alone."""
    kw.setdefault("refine", False)
    cfg = HoughConfig(max_range_m=30.0, **kw)  # type: ignore[arg-type]
    return HoughLocalizer("hough", cfg, fm)


PRIOR_COV = np.diag([0.1**2, 0.1**2, math.radians(5.0) ** 2])


def noisy_scan(fm: FieldMap, pose: np.ndarray, seed: int) -> np.ndarray:
    return simulate_scan(
        build_reference(fm), pose, np.random.default_rng(seed), 360, 0.01, 0.2, 0.3,
        max_range=30.0, laser=True,
    )


@pytest.mark.parametrize("seed", range(6))
def test_the_refined_fix_is_a_full_fix_near_the_truth(seed: int) -> None:
    fm = room()
    true = np.array([2.5, 1.5, 0.3 + seed])
    pts = noisy_scan(fm, true, seed)
    prior = true + np.array([0.08, -0.06, math.radians(3.0)])
    lines = loc_for(fm).track(pts, prior, PRIOR_COV, 0.0)
    refined = loc_for(fm, refine=True).track(pts, prior, PRIOR_COV, 0.0)
    assert "refined" not in lines.quality
    assert refined.quality["refined"] is True
    assert refined.status is ReportStatus.POSE
    assert refined.constraint is None
    assert refined.cov is not None
    assert refined.reason == "the line match refined with the range points near the map's segments"
    assert refined.pose is not None
    assert lines.pose is not None
    err = np.hypot(*(refined.pose.to_array()[:2] - true[:2]))
    assert err < 0.01
    assert abs(wrap_angle(refined.pose.theta - true[2])) < math.radians(0.3)
    # the line match's figures are kept, the correction is the refined pose's
    for key in ("lines", "matched", "inliers", "residual_m"):
        assert refined.quality[key] == lines.quality[key]
    assert refined.quality["correction_m"] == pytest.approx(
        math.hypot(*(refined.pose.to_array()[:2] - prior[:2]))
    )
    n_in = refined.quality["refine_inliers"]
    assert isinstance(n_in, int)
    assert n_in > 100
    # with refine_sigma_m the covariance is that sigma^2 inv(J^T W J): it scales with it
    fixed = [loc_for(fm, refine=True, refine_sigma_m=s).track(pts, prior, PRIOR_COV, 0.0)
             for s in (0.19, 0.095)]
    assert fixed[0].cov is not None
    assert fixed[1].cov is not None
    np.testing.assert_allclose(fixed[1].cov, fixed[0].cov / 4.0, rtol=1e-12)


def room_case() -> tuple[FieldMap, np.ndarray, np.ndarray, np.ndarray]:
    """The room, a true pose, its noisy scan and a prior 6 cm / 2 deg off."""
    fm = room()
    true = np.array([2.5, 1.5, 0.3])
    return fm, true, noisy_scan(fm, true, 0), true + np.array([0.05, 0.04, math.radians(2.0)])


def test_without_a_line_match_the_prior_is_refined() -> None:
    """No line found (``min_votes`` too high): the refinement starts from the prior."""
    fm, true, pts, prior = room_case()
    none = loc_for(fm, min_votes=10_000, min_votes_weak=10_000).track(pts, prior, PRIOR_COV,
                                                                      0.0)
    assert none.status is ReportStatus.NONE
    rep = loc_for(fm, min_votes=10_000, min_votes_weak=10_000, refine=True).track(
        pts, prior, PRIOR_COV, 0.0)
    assert rep.status is ReportStatus.POSE
    assert rep.pose is not None
    assert np.hypot(*(rep.pose.to_array()[:2] - true[:2])) < 0.01
    assert rep.quality["lines"] == 0


def test_a_refinement_of_too_few_inliers_keeps_the_line_match() -> None:
    fm, _, pts, prior = room_case()
    lines = loc_for(fm).track(pts, prior, PRIOR_COV, 0.0)
    rep = loc_for(fm, refine=True, refine_min_inliers=10_000).track(pts, prior, PRIOR_COV, 0.0)
    assert rep.quality["refined"] is False
    n_in = rep.quality["refine_inliers"]
    assert isinstance(n_in, int)
    assert n_in > 100
    assert rep.status is lines.status
    assert rep.pose == lines.pose
    np.testing.assert_array_equal(np.asarray(rep.cov), np.asarray(lines.cov))


def test_the_prior_is_a_second_start_only_when_it_is_not_the_fix(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    fm, _, pts, prior = room_case()
    loc = loc_for(fm, refine=True)
    starts: list[np.ndarray] = []
    real = pm.refine_pose

    def counted(*args: Any, **kw: Any) -> Any:
        starts.append(np.array(args[2]))
        return real(*args, **kw)

    monkeypatch.setattr(hl, "refine_pose", counted)
    fix = Report("hough", 0.0, ReportStatus.POSE, pose=Pose(*prior), cov=PRIOR_COV)
    loc.refine(fix, pts, prior + np.array([0.04, 0.0, 0.0]), 0.0)  # 4 cm: the same start
    assert len(starts) == 1
    starts.clear()
    loc.refine(fix, pts, prior + np.array([0.0, 0.0, math.radians(0.6)]), 0.0)
    assert len(starts) == 2
    np.testing.assert_array_equal(starts[0], prior)


def test_a_prior_that_is_not_finite_is_not_refined() -> None:
    fm = room()
    pts = noisy_scan(fm, np.array([2.5, 1.5, 0.3]), 0)
    prior = np.array([np.nan, 1.5, 0.3])
    rep = loc_for(fm, refine=True).track(pts, prior, PRIOR_COV, 0.0)
    assert rep.status is ReportStatus.NONE
    assert rep.reason == "the prior is not finite"
    assert rep.quality["refined"] is False
    assert rep.quality["refine_inliers"] == 0


def test_the_heading_votes_turned_priors_are_refined_too() -> None:
    """A prior 35 deg off (an in-place turn) is too far for the refinement to start from;
    a start the heading vote turned to near the right heading is not."""
    fm, true, pts, _ = room_case()
    far = true + np.array([0.05, 0.04, math.radians(35.0)])
    loc = loc_for(fm, refine=True)
    none = Report("hough", 0.0, ReportStatus.NONE, quality={"lines": 3}, reason="no match")
    alone = loc.refine(none, pts, far, 0.0)
    assert alone.quality["refined"] is False
    turned = far.copy()
    turned[2] -= math.radians(33.0)  # the vote is good to its tolerance (3 deg)
    rep = loc.refine(none, pts, far, 0.0, [turned])
    assert rep.quality["refined"] is True
    assert rep.pose is not None
    assert np.hypot(*(rep.pose.to_array()[:2] - true[:2])) < 0.01
    assert abs(wrap_angle(rep.pose.theta - true[2])) < math.radians(0.3)
    # the correction is reported from the prior given, not from the turned start
    assert rep.quality["correction_deg"] == pytest.approx(
        math.degrees(abs(wrap_angle(rep.pose.theta - far[2])))
    )


def test_tracking_hands_the_votes_turned_priors_to_the_refinement() -> None:
    fm, true, pts, _ = room_case()
    far = true + np.array([0.05, 0.04, math.radians(35.0)])
    wide = np.diag([0.1**2, 0.1**2, math.radians(20.0) ** 2])
    loc = loc_for(fm, refine=True, heading_vote_sigma_deg=10.0)
    turned = loc._track_lines(pts, far, wide, 0.0, 0.0).turned
    assert turned
    assert min(abs(wrap_angle(float(x[2]) - true[2])) for x in turned) < math.radians(3.0)
    none_turned = loc_for(fm, refine=True)._track_lines(pts, far, wide, 0.0, 0.0).turned
    assert none_turned == []


def test_a_corridor_keeps_the_partial_line_match() -> None:
    """Parallel walls only: the refinement does not observe x; the partial fix stands."""
    fm = corridor()
    true = np.array([2.0, 0.1, 0.05])
    pts = noisy_scan(fm, true, 2)
    prior = true + np.array([0.1, 0.03, math.radians(1.0)])
    rep = loc_for(fm, refine=True).track(pts, prior, PRIOR_COV, 0.0)
    assert rep.status is ReportStatus.PARTIAL
    assert rep.quality["refined"] is False
    n_in = rep.quality["refine_inliers"]
    assert isinstance(n_in, int)
    assert n_in >= 40  # enough inliers: the variance gate, not the count, kept the line fix


def corridor_with_jambs() -> FieldMap:
    """The corridor with three door jambs of 20-25 cm: too few points for a line each."""
    extra = [
        Segment("j1", "wall", (1.0, 1.0), (1.0, 0.75)),
        Segment("j2", "wall", (4.0, -1.0), (4.0, -0.75)),
        Segment("j3", "wall", (-1.5, -1.0), (-1.5, -0.8)),
    ]
    return FieldMap("jambs", corridor().segments + tuple(extra))


@pytest.mark.parametrize("seed", range(4))
def test_points_on_short_jambs_fix_what_the_lines_leave_open(seed: int) -> None:
    """The lines fix the position across the corridor (a partial fix, or a full one from a
    few jamb points); the points on the jambs fix it along, to a few millimetres."""
    fm = corridor_with_jambs()
    true = np.array([2.0, 0.1, 0.05])
    pts = simulate_scan(
        build_reference(fm), true, np.random.default_rng(seed), 360, 0.01, 0.0, 0.0,
        max_range=30.0, laser=True,
    )
    prior = true + np.array([0.08, 0.03, math.radians(1.0)])
    lines = loc_for(fm).track(pts, prior, PRIOR_COV, 0.0)
    rep = loc_for(fm, refine=True).track(pts, prior, PRIOR_COV, 0.0)
    assert lines.pose is not None
    assert rep.pose is not None
    assert rep.status is ReportStatus.POSE
    along_lines = abs(lines.pose.x - true[0])
    along = abs(rep.pose.x - true[0])
    assert along < 2e-3
    assert along < along_lines


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"refine_schedule_m": []}, "refine_schedule_m\n  Tuple should have at least 1 item"),
        (
            {"refine_schedule_m": [0.3, 0.0]},
            "refine_schedule_m.1\n  Input should be greater than 0",
        ),
        (
            {"refine_schedule_m": [3.0]},
            "refine_schedule_m.0\n  Input should be less than or equal to 2",
        ),
        ({"refine_sigma_m": 0.0}, "refine_sigma_m\n  Input should be greater than 0"),
        (
            {"refine_min_inliers": 2},
            "refine_min_inliers\n  Input should be greater than or equal to 3",
        ),
    ],
)
def test_bad_refinement_keys_are_refused(kw: dict[str, object], message: str) -> None:
    with pytest.raises(ValidationError) as e:
        HoughConfig(**kw)  # type: ignore[arg-type]
    assert message in str(e.value)


def bbox_field(start: np.ndarray, end: np.ndarray, reach: float, res: float) -> np.ndarray:
    """The reference: the two nearest segments of every cell, each segment looked at over
    its whole bounding box (the grid as :func:`segment_field` lays it out)."""
    field = segment_field(start, end, reach, res)  # its grid: origin, shape, resolution
    h, w, _ = field.index.shape
    res, origin, limit = field.res, field.origin, reach + field.res
    best = np.full((h, w, 2), np.inf)
    index = np.full((h, w, 2), -1, dtype=np.int32)
    for m in range(len(start)):
        a0 = np.maximum(np.floor((np.minimum(start[m], end[m]) - limit - origin) / res), 0)
        a1 = np.minimum(np.ceil((np.maximum(start[m], end[m]) + limit - origin) / res), (w, h))
        jj, ii = np.meshgrid(np.arange(a0[0], a1[0], dtype=np.intp),
                             np.arange(a0[1], a1[1], dtype=np.intp))
        vx = origin[0] + (jj + 0.5) * res - start[m, 0]
        vy = origin[1] + (ii + 0.5) * res - start[m, 1]
        u, n = field.direction[m], field.length[m]
        t = np.clip(vx * u[0] + vy * u[1], 0.0, n)
        dist = np.hypot(vx - t * u[0], vy - t * u[1])
        near = dist <= limit
        ii, jj, dist = ii[near], jj[near], dist[near]
        first = dist < best[ii, jj, 0]
        second = ~first & (dist < best[ii, jj, 1])
        best[ii[first], jj[first], 1] = best[ii[first], jj[first], 0]
        index[ii[first], jj[first], 1] = index[ii[first], jj[first], 0]
        best[ii[first], jj[first], 0] = dist[first]
        index[ii[first], jj[first], 0] = m
        best[ii[second], jj[second], 1] = dist[second]
        index[ii[second], jj[second], 1] = m
    return index


def test_long_diagonal_walls_are_marked_piece_by_piece_as_over_their_whole_box() -> None:
    """A building turned 35 deg in the map's frame (a CARMEN log's frame is its odometry's)
    with walls of 9-30 m, several pieces each: the same two nearest segments in every cell
    as when each wall's whole bounding box is looked at."""
    rot = np.array([[math.cos(0.61), -math.sin(0.61)], [math.sin(0.61), math.cos(0.61)]])
    corners = np.array([[0.0, 0.0], [30.0, 0.0], [30.0, 9.0], [0.0, 9.0]]) @ rot.T
    start = np.vstack([corners, [[3.0, 4.0]]])
    end = np.vstack([np.roll(corners, -1, axis=0), [[20.0, 11.0]]])
    got = segment_field(start, end, reach=0.3, res=0.1)
    assert float(got.length.max()) > 4 * pm.PIECE_M
    np.testing.assert_array_equal(got.index, bbox_field(start, end, 0.3, 0.1))
