"""Global mode of the Hough matcher: single-line sweep hypotheses and the re-scoring."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from paths import TEST_DATA

from fusion.geometry import inverse, transform_points, transform_points_by, wrap_angle
from fusion.sim.hough_scans import simulate_scan
from fusion.types import FieldMap, ReportStatus, Segment
from localizers.hough import HoughConfig, HoughLocalizer
from localizers.hough.along import (
    AlongParams,
    _coverage,
    _crossing_intervals,
    _near_intervals,
    search_along,
)
from localizers.hough.global_search import (
    SweepParams,
    global_candidates,
    heading_hypotheses,
    hypotheses,
    sweep_hypotheses,
)
from localizers.hough.refmap import build_reference
from localizers.hough.scoring import coarse_scores, score_pose, score_poses

TRUE = np.array([4.0, 1.2, 0.3])


def corridor_with_jamb() -> FieldMap:
    """A 3 m wide corridor, 12 m long, open at both ends, with a 0.5 m door jamb across
    it at x = 7 on the south wall: the only thing that fixes the position along it."""
    return FieldMap(
        "jamb",
        (
            Segment("south", "wall", (0.0, 0.0), (12.0, 0.0)),
            Segment("north", "wall", (12.0, 3.0), (0.0, 3.0)),
            Segment("jamb", "wall", (7.0, 0.0), (7.0, 0.5)),
        ),
    )


def jamb_scan(rng: np.random.Generator) -> np.ndarray:
    """Points on both long walls within 5 m and 7 points on the jamb (too few for a scan
    line), 2 cm noise, seen from ``TRUE``; ``base`` frame."""
    xs = np.linspace(TRUE[0] - 4.0, TRUE[0] + 2.9, 90)
    south = np.column_stack([xs[xs < 6.95], np.zeros(np.count_nonzero(xs < 6.95))])
    north = np.column_stack([np.linspace(0.5, 8.0, 90), np.full(90, 3.0)])
    jamb = np.column_stack([np.full(7, 7.0), np.linspace(0.05, 0.45, 7)])
    pf = np.vstack([south, north, jamb])
    pts = transform_points(inverse(TRUE), pf)
    return np.asarray(pts + rng.normal(0.0, 0.02, pts.shape))


def test_a_short_cross_wall_fixes_the_pose_along_a_corridor() -> None:
    fm = corridor_with_jamb()
    loc = HoughLocalizer("hough", HoughConfig(global_sweep_dirs=2), fm)
    pts = jamb_scan(np.random.default_rng(0))
    lines = loc.lines(pts)
    assert len(lines) >= 2
    # every scan line is parallel: the pairs give no hypothesis at all
    assert len(hypotheses(loc.ref, lines)) == 0
    swept = sweep_hypotheses(loc.ref, lines, pts)
    err = np.hypot(swept[:, 0] - TRUE[0], swept[:, 1] - TRUE[1])
    dth = np.abs([wrap_angle(float(t - TRUE[2])) for t in swept[:, 2]])
    assert np.any((err < 0.05) & (dth < math.radians(1.0)))
    # and the search returns it first: a partial fix (heading, position across), the
    # position along the corridor from the jamb's votes
    rep = loc.search(pts, 0.0, top_k=3)
    assert rep.pose is not None, rep.reason
    assert math.hypot(rep.pose.x - TRUE[0], rep.pose.y - TRUE[1]) < 0.05
    assert abs(wrap_angle(rep.pose.theta - TRUE[2])) < math.radians(1.0)
    assert rep.quality["observable"] == "normal,theta"
    # without the sweep there is no candidate
    off = HoughLocalizer("hough", HoughConfig(global_sweep_dirs=0), fm).search(pts, 0.0)
    assert off.pose is None
    assert off.reason.startswith("no pose hypothesis fits the map")


def test_score_poses_is_score_pose_for_each_pose(office_map: FieldMap) -> None:
    ref = build_reference(office_map)
    rng = np.random.default_rng(1)
    pts = simulate_scan(ref, np.array([3.0, 2.5, 0.7]), rng, laser=True)
    poses = np.array([[3.0, 2.5, 0.7], [3.2, 2.4, 0.75], [8.0, 6.0, -2.0], [1.0, 1.0, 0.0]])
    many = score_poses(ref, pts, poses, 0.06)
    one = [score_pose(ref, pts, p, 0.06) for p in poses]
    assert many.tolist() == np.asarray(one).tolist()
    assert score_poses(ref, pts, np.zeros((0, 3)), 0.06).shape == (0,)


def test_office_scans_whose_cross_walls_are_hidden(office_map: FieldMap) -> None:
    """Laser scans of the office (the benchmark's model: 20 % outliers, 30 % of the walls
    in sight hidden behind occluders): the true pose is the top candidate, within 5 cm and
    1 deg, in at least 10 of 12 (7 of 12 with pair hypotheses and coarse ranking only), the
    hidden walls often leaving only parallel lines."""
    fm = office_map
    loc = HoughLocalizer("hough", HoughConfig(global_sweep_dirs=2), fm)
    rng = np.random.default_rng(11)
    good = 0
    for _ in range(12):
        true = np.array([rng.uniform(1.0, 4.5), rng.uniform(0.8, 3.5), rng.uniform(-3, 3)])
        pts = simulate_scan(loc.ref, true, rng, 360, 0.02, 0.2, 0.3, laser=True)
        lines = loc.lines(loc.usable(pts))
        cands = global_candidates(loc.ref, lines, loc.usable(pts), loc.config.global_params())
        if cands:
            p = cands[0].pose
            good += bool(
                math.hypot(p[0] - true[0], p[1] - true[1]) < 0.05
                and abs(wrap_angle(float(p[2] - true[2]))) < math.radians(1.0)
            )
    assert good >= 10


def test_a_wrong_wall_in_the_refinement_is_dropped_by_the_score(office_map: FieldMap) -> None:
    """A benchmark scan (tests/data/office-scan-occluded.json) whose sweep hypothesis is
    within 1 cm of the truth; refining it matches two lines, one to a wrong wall, and the
    joint fit lands 32 cm / 4 deg off. Dropping the line with the worst residual keeps the
    wrong one; dropping the line whose removal explains the scan best finds the pose."""
    data = json.loads((TEST_DATA / "office-scan-occluded.json").read_text())
    true = np.array(data["true_pose"])
    pts = np.array(data["points"])
    fm = office_map
    loc = HoughLocalizer("hough", HoughConfig(global_sweep_dirs=2, min_score=0.2), fm)
    rep = loc.search(pts, 0.0, top_k=3)
    assert rep.pose is not None, rep.reason
    assert math.hypot(rep.pose.x - true[0], rep.pose.y - true[1]) < 0.05
    assert abs(wrap_angle(rep.pose.theta - true[2])) < math.radians(1.0)


@pytest.mark.parametrize("swap", [True, False])
def test_a_parallel_occluder_line_is_swapped_for_the_wall(
    office_map: FieldMap, swap: bool
) -> None:
    """A benchmark scan (tests/data/office-scan-occluder-line.json) where an occluder 18 cm
    in front of a wall gives the stronger of two parallel scan lines: the refinement
    matches it to the wall and lands 17 cm off; trying the parallel line in its place finds
    the pose within the benchmark's 10 cm (6 cm). Without the swap (``swap=False``) the
    search does not."""
    data = json.loads((TEST_DATA / "office-scan-occluder-line.json").read_text())
    true = np.array(data["true_pose"])
    fm = office_map
    config = HoughConfig(
        global_sweep_dirs=2, min_score=0.2, global_swap_candidates=3 if swap else 0
    )
    rep = HoughLocalizer("hough", config, fm).search(np.array(data["points"]), 0.0, top_k=3)
    found = rep.pose is not None and math.hypot(rep.pose.x - true[0], rep.pose.y - true[1]) < 0.1
    assert found is swap


def corridor_with_door() -> FieldMap:
    """A 3 m wide corridor, 12 m long, closed at both ends, its south wall broken by a
    1 m door (x from 6 to 7): only the door's edges and the end walls, out of reach of a
    5 m scan, fix the position along it."""
    return FieldMap(
        "door",
        (
            Segment("south_w", "wall", (0.0, 0.0), (6.0, 0.0)),
            Segment("south_e", "wall", (7.0, 0.0), (12.0, 0.0)),
            Segment("north", "wall", (12.0, 3.0), (0.0, 3.0)),
            Segment("west", "wall", (0.0, 0.0), (0.0, 3.0)),
            Segment("east", "wall", (12.0, 3.0), (12.0, 0.0)),
        ),
    )


def door_scan(rng: np.random.Generator) -> np.ndarray:
    """Points every 2 cm on both long walls within 4 m along the corridor of ``TRUE`` (none in the
    door), 2 cm noise; ``base`` frame."""
    xs = np.linspace(TRUE[0] - 4.0, TRUE[0] + 4.0, 401)
    south = xs[(xs < 6.0) | (xs > 7.0)]
    pf = np.vstack(
        [
            np.column_stack([south, np.zeros(len(south))]),
            np.column_stack([xs, np.full(len(xs), 3.0)]),
        ]
    )
    pts = transform_points(inverse(TRUE), pf)
    return np.asarray(pts + rng.normal(0.0, 0.02, pts.shape))


@pytest.mark.parametrize("shift", [-1.5, -0.3, 0.4, 2.0])
def test_search_along_finds_the_door_of_a_corridor(shift: float) -> None:
    """A partial fix (heading and y right, x off by ``shift``): the door's edges fix x."""
    ref = build_reference(corridor_with_door())
    pts = door_scan(np.random.default_rng(2))
    start = TRUE + np.array([shift, 0.0, 0.0])
    before = score_pose(ref, pts, start, 0.06)
    pose, score = search_along(ref, pts, start, np.array([0.0, 1.0]), 0.06)
    assert abs(pose[0] - TRUE[0]) < 0.03
    assert pose[1] == start[1]  # only along the free direction
    assert pose[2] == start[2]
    assert score == score_pose(ref, pts, pose, 0.06)
    assert score > before
    # at the truth already: it stays within the run of best shifts
    pose0, score0 = search_along(ref, pts, TRUE, np.array([0.0, -1.0]), 0.06)
    assert abs(pose0[0] - TRUE[0]) < 0.03
    assert score0 >= score_pose(ref, pts, TRUE, 0.06)


def test_search_along_keeps_the_pose_when_nothing_scores_better() -> None:
    ref = build_reference(corridor_with_door())
    pts = door_scan(np.random.default_rng(3))
    far = np.array([4.0, 1.2, 1.9])
    base = score_pose(ref, pts, far, 0.06)
    # a shift that explains more of the scan is taken, with its own score
    pose, score = search_along(ref, pts, far, np.array([0.0, 1.0]), 0.06, score=base)
    assert score > base
    assert pose.tolist() != far.tolist()
    assert score == score_pose(ref, pts, pose, 0.06)
    # a pose already scoring above any shift is kept, with its score
    kept, kept_score = search_along(ref, pts, far, np.array([0.0, 1.0]), 0.06, score=1.0)
    assert kept.tolist() == far.tolist()
    assert kept_score == 1.0
    empty, sc = search_along(ref, np.zeros((0, 2)), far, np.array([0.0, 1.0]), 0.06)
    assert empty.tolist() == far.tolist()
    assert sc == 0.0


def test_interval_scores_match_scoring_every_shift(office_map: FieldMap) -> None:
    """The intervals along a line give, at every bin centre, the count of points near a
    segment (the line-and-extent test of the coarse score) and of points seen through a
    wall that scoring each shifted pose gives (to a point at a bin on an interval's
    edge)."""
    ref = build_reference(office_map)
    fm = ref.field_map
    rng = np.random.default_rng(4)
    for _ in range(4):
        true = np.array([rng.uniform(1, 13), rng.uniform(1, 8), rng.uniform(-3, 3)])
        pts = simulate_scan(ref, true, rng, 360, 0.02, 0.2, 0.3, laser=True)
        ang = rng.uniform(0, math.pi)
        u = np.array([-math.sin(ang), math.cos(ang)])
        s0, step, n_bins = -2.0, 0.01, 400
        sv = s0 + (np.arange(n_bins) + 0.5) * step
        poses = np.column_stack(
            [true[0] + sv * u[0], true[1] + sv * u[1], np.full(n_bins, true[2])]
        )
        px, py = transform_points_by(poses, pts)
        q = transform_points(true, pts)
        lo, hi = _near_intervals(q, u, fm.seg_start, fm.seg_end, 0.06)
        near = _coverage(lo, hi, s0, step, n_bins)
        assert np.abs(near - coarse_scores(ref, px, py, 0.06) * len(pts)).max() < 1e-9
        # through walls: the capsule count minus score_poses' count
        a, e = fm.seg_start, fm.seg_end - fm.seg_start
        qx, qy = px[:, :, None] - a[:, 0], py[:, :, None] - a[:, 1]
        t = np.clip((qx * e[:, 0] + qy * e[:, 1]) / np.einsum("sk,sk->s", e, e), 0, 1)
        d2 = np.min((qx - t * e[:, 0]) ** 2 + (qy - t * e[:, 1]) ** 2, axis=2)
        brute = (d2 <= 0.06**2).sum(axis=1) - score_poses(ref, pts, poses, 0.06) * len(pts)
        rel = q - true[:2]
        dist = np.hypot(rel[:, 0], rel[:, 1])
        v = rel * (np.maximum(dist - 0.06, 0.0) / dist)[:, None]
        b_lo, b_hi = _crossing_intervals(true[:2], v, u, ref.wall_a, ref.wall_b)
        behind = _coverage(b_lo, b_hi, s0, step, n_bins)
        diff = np.abs(behind - brute)
        assert diff.max() <= 1.0 + 1e-9
        assert np.count_nonzero(diff > 0.5) <= 3
        assert behind.max() > 10  # the test sees points through walls at all


def test_coverage_counts_a_row_once_where_its_intervals_overlap() -> None:
    lo = np.array([[0.0, 0.5, 5.0], [1.0, np.inf, np.inf]])
    hi = np.array([[1.0, 2.0, 4.0], [3.0, -np.inf, -np.inf]])  # [5, 4] is empty
    cov = _coverage(lo, hi, 0.0, 1.0, 4)  # bin centres 0.5, 1.5, 2.5, 3.5
    assert cov.tolist() == [1.0, 2.0, 1.0, 0.0]


def one_line_scan() -> np.ndarray:
    """120 points on one straight wall 1.5 m ahead, ``base`` frame."""
    ys = np.linspace(-1.5, 1.5, 120)
    return np.column_stack([np.full(len(ys), 1.5), ys])


@pytest.mark.parametrize(
    ("sweep", "points", "reason"),
    [
        (0, one_line_scan(), "global matching needs two lines, found 1"),
        (2, np.array([[1.0, 0.0], [1.0, 0.5], [3.0, -2.0]]),
         "global matching needs one line, found 0"),
    ],
)
def test_global_search_needs_two_lines_or_one_with_the_sweep(
    sweep: int, points: np.ndarray, reason: str
) -> None:
    loc = HoughLocalizer("hough", HoughConfig(global_sweep_dirs=sweep), corridor_with_door())
    rep = loc.search(points, 0.0)
    assert rep.reason == reason


def test_with_the_sweep_one_line_is_searched() -> None:
    loc = HoughLocalizer("hough", HoughConfig(global_sweep_dirs=2), corridor_with_door())
    rep = loc.search(one_line_scan(), 0.0)
    assert not rep.reason.startswith("global matching needs")
    assert rep.quality["lines"] == 1


@pytest.mark.parametrize("along", [0, 3])
def test_the_along_search_key_reaches_the_global_search(along: int) -> None:
    """The door corridor's scan (two parallel walls, the sweep on): with
    ``global_along_search`` the top candidate is moved along the corridor to the door's
    place; without, the sweep's vote leaves it 30 cm off."""
    cfg = HoughConfig(global_along_search=along, max_range_m=6.0, global_sweep_dirs=2)
    loc = HoughLocalizer("hough", cfg, corridor_with_door())
    rep = loc.search(door_scan(np.random.default_rng(2)), 0.0, top_k=3)
    assert rep.status is ReportStatus.PARTIAL
    top = rep.candidates[0][0]
    assert abs(top.y - TRUE[1]) < 0.01
    assert bool(abs(top.x - TRUE[0]) < 0.02) is (along > 0)


def test_the_far_parallel_line_is_swept_when_the_strongest_is_an_occluder() -> None:
    """The strongest scan line is an occluder 0.6 m in front of the robot (the south wall
    behind it hidden), parallel to the walls: swept, it puts the robot 0.6 m from a wall,
    where the jamb's points fit nothing. The farther parallel line (the north wall) fixes
    the pose with them."""
    fm = corridor_with_jamb()
    loc = HoughLocalizer("hough", HoughConfig(global_sweep_dirs=2), fm)
    rng = np.random.default_rng(0)
    pf = np.vstack(
        [
            np.column_stack([np.linspace(1.5, 6.5, 120), np.full(120, 0.6)]),  # occluder
            np.column_stack([np.linspace(2.0, 7.0, 60), np.full(60, 3.0)]),  # north wall
            np.column_stack([np.full(7, 7.0), np.linspace(0.05, 0.45, 7)]),  # jamb
        ]
    )
    pts = transform_points(inverse(TRUE), pf) + rng.normal(0.0, 0.02, pf.shape)
    lines = loc.lines(pts)
    assert len(lines) == 2
    assert abs(lines.rho[0]) < abs(lines.rho[1])  # the occluder is the strongest
    assert len(sweep_hypotheses(loc.ref, lines, pts)) == 0
    swept = sweep_hypotheses(loc.ref, lines, pts, SweepParams(far_lines=True))
    err = np.hypot(swept[:, 0] - TRUE[0], swept[:, 1] - TRUE[1])
    dth = np.abs([wrap_angle(float(t - TRUE[2])) for t in swept[:, 2]])
    assert np.any((err < 0.05) & (dth < math.radians(1.0)))
    # a far line is only one farther than the strongest by more than min_rho_sep
    assert len(sweep_hypotheses(
        loc.ref, lines, pts, SweepParams(far_lines=True, min_rho_sep=1.5)
    )) == 0
    # global matching sweeps it by default
    rep = loc.search(pts, 0.0, top_k=3)
    assert rep.pose is not None, rep.reason
    assert math.hypot(rep.pose.x - TRUE[0], rep.pose.y - TRUE[1]) < 0.05
    params = loc.config.global_params(2)
    cands = global_candidates(
        loc.ref, lines, pts,
        dataclasses.replace(params, sweep=dataclasses.replace(params.sweep, far_lines=False))
    )
    assert all(math.hypot(c.pose[0] - TRUE[0], c.pose[1] - TRUE[1]) > 0.3 for c in cands)


def test_search_along_counts_its_runs_within_along_tol() -> None:
    """Twelve occluder points 4.5 cm in front of the door's line, in the door: within the
    6 cm score band they fit the wall east of the door once the robot moves 13 cm east, a
    run that beats the true one; within a 3 cm band they fit nothing and the door's edges
    fix x. The score returned is still the one with ``tol``."""
    ref = build_reference(corridor_with_door())
    rng = np.random.default_rng(5)
    xs = np.linspace(TRUE[0] - 4.0, TRUE[0] + 4.0, 401)
    south = xs[(xs < 6.0) | (xs > 7.0)]
    pf = np.vstack(
        [
            np.column_stack([south, np.zeros(len(south))]),
            np.column_stack([xs, np.full(len(xs), 3.0)]),
            np.column_stack([np.linspace(6.80, 6.98, 12), np.full(12, 0.045)]),
        ]
    )
    pts = transform_points(inverse(TRUE), pf) + rng.normal(0.0, 0.005, pf.shape)
    start = TRUE + np.array([-0.3, 0.0, 0.0])
    wide, _ = search_along(ref, pts, start, np.array([0.0, 1.0]), 0.06)
    assert wide[0] - TRUE[0] > 0.1
    same, _ = search_along(ref, pts, start, np.array([0.0, 1.0]), 0.06, AlongParams(along_tol=0.06))
    assert same.tolist() == wide.tolist()
    pose, score = search_along(ref, pts, start, np.array([0.0, 1.0]), 0.06,
                               AlongParams(along_tol=0.03))
    assert abs(pose[0] - TRUE[0]) < 0.03
    assert pose[1:].tolist() == start[1:].tolist()
    assert score == score_pose(ref, pts, pose, 0.06)
    assert score > score_pose(ref, pts, start, 0.06)


def box_with_line() -> FieldMap:
    """A 12 m x 8 m box and a free-standing 2 m field line across it at y = 4 (x from 5
    to 7), as the F-2000 field's lines stand inside its boards."""
    return FieldMap(
        "box_line",
        (
            Segment("south", "wall", (0.0, 0.0), (12.0, 0.0)),
            Segment("east", "wall", (12.0, 0.0), (12.0, 8.0)),
            Segment("north", "wall", (12.0, 8.0), (0.0, 8.0)),
            Segment("west", "wall", (0.0, 8.0), (0.0, 0.0)),
            Segment("line", "line", (5.0, 4.0), (7.0, 4.0)),
        ),
    )


LINE_TRUE = np.array([6.3, 2.6, math.pi / 2 + 0.05])


def field_line_scan(rng: np.random.Generator, x0: float = 5.0, x1: float = 7.0,
                    y: float = 4.0) -> np.ndarray:
    """Points every 2 cm on the segment ``(x0, y) -> (x1, y)`` only (the boards out of
    the camera's view), 1 cm noise, seen from ``LINE_TRUE``; ``base`` frame."""
    xs = np.linspace(x0, x1, round((x1 - x0) / 0.02) + 1)
    pf = np.column_stack([xs, np.full(len(xs), y)])
    pts = transform_points(inverse(LINE_TRUE), pf)
    return np.asarray(pts + rng.normal(0.0, 0.01, pts.shape))


def test_a_heading_prior_finds_the_pose_from_one_line_and_nothing_else_does() -> None:
    """One field line in view, its two ends too: without a prior global matching needs
    two lines (and the sweep has no point off the line to vote with); with the compass's
    heading the line fixes the position across it and its ends the position along it."""
    loc = HoughLocalizer("hough", HoughConfig(max_range_m=6.0), box_with_line())
    pts = field_line_scan(np.random.default_rng(5))
    assert loc.search(pts, 0.0).reason == "global matching needs two lines, found 1"
    swept = HoughLocalizer("hough", HoughConfig(max_range_m=6.0, global_sweep_dirs=2),
                           box_with_line()).search(pts, 0.0)
    assert swept.status is ReportStatus.NONE
    prior = (float(LINE_TRUE[2]) + math.radians(4.0), math.radians(4.0))  # 4 deg off
    rep = loc.search(pts, 0.0, heading_prior=prior)
    assert rep.status is ReportStatus.PARTIAL
    assert rep.pose is not None
    p = rep.pose.to_array()
    assert math.hypot(p[0] - LINE_TRUE[0], p[1] - LINE_TRUE[1]) < 0.05
    assert abs(wrap_angle(float(p[2] - LINE_TRUE[2]))) < math.radians(1.0)
    assert len(rep.candidates) == 1  # the mirror (heading + pi) is out of the prior
    # the prior's tolerance is 3 sigma: a heading 90 degrees off finds nothing
    off = loc.search(pts, 0.0, heading_prior=(float(LINE_TRUE[2]) + math.pi / 2,
                                              math.radians(4.0)))
    assert off.status is ReportStatus.NONE
    assert off.reason == "no pose hypothesis fits the map"


def test_at_a_heading_prior_a_line_seen_without_its_ends_gives_no_pose() -> None:
    """3 m of the 12 m south board (longer than the field line, which cannot explain
    it): every place along the board fits the points alike; a pose there would be a
    guess, and none is reported."""
    loc = HoughLocalizer("hough", HoughConfig(max_range_m=6.0), box_with_line())
    pts = field_line_scan(np.random.default_rng(6), 4.5, 7.5, 0.0)
    rep = loc.search(pts, 0.0, heading_prior=(float(LINE_TRUE[2]) + math.pi,
                                              math.radians(4.0)))
    assert rep.status is ReportStatus.NONE
    assert rep.quality["lines"] == 1
    assert rep.reason == "no pose hypothesis fits the map"


def test_search_along_with_unique_within_refuses_a_line_whose_ends_are_out_of_view() -> None:
    ref = build_reference(box_with_line())
    long_pts = field_line_scan(np.random.default_rng(7), 4.5, 7.5, 0.0)
    start = np.array([6.0, 2.5, LINE_TRUE[2] + math.pi])
    pose, score = search_along(ref, long_pts, start, np.array([0.0, 1.0]), 0.06,
                               AlongParams(unique_within=0.3))
    assert score == -math.inf
    assert pose.tolist() == start.tolist()
    # without the option the same search returns a shift (one of many)
    _, plain = search_along(ref, long_pts, start, np.array([0.0, 1.0]), 0.06)
    assert math.isfinite(plain)
    # the field line seen whole: its two ends make the shift unique
    pts = field_line_scan(np.random.default_rng(9))
    moved = LINE_TRUE + np.array([0.6, 0.0, 0.0])
    found, sc = search_along(ref, pts, moved, np.array([0.0, 1.0]), 0.06,
                             AlongParams(unique_within=0.3))
    assert abs(found[0] - LINE_TRUE[0]) < 0.03
    assert math.isfinite(sc)


def test_heading_hypotheses_keep_the_heading() -> None:
    ref = build_reference(box_with_line())
    pts = field_line_scan(np.random.default_rng(8))
    loc = HoughLocalizer("hough", HoughConfig(max_range_m=6.0), box_with_line())
    lines = loc.lines(loc.usable(pts))
    tol = math.radians(10.0)
    hyp = heading_hypotheses(ref, lines, pts, (float(LINE_TRUE[2]), tol))
    assert len(hyp) > 0
    assert np.all(np.abs([wrap_angle(float(h - LINE_TRUE[2])) for h in hyp[:, 2]]) <= tol)
    # one of them is on the true line across, 2 cm (the points' noise) off
    across = np.abs(hyp[:, 1] - LINE_TRUE[1])
    assert float(across.min()) < 0.05


def test_a_tracking_report_carries_what_it_found_as_typed_evidence(
    office_map: FieldMap,
) -> None:
    """From the right prior: lines found and matched, the points on them; from a prior
    1.8 m and 20 deg off: the same lines, none matched, which the engine reads as the data
    contradicting its estimate (``MatchEvidence.contradicts``)."""
    true = np.array([3.0, 2.5, 0.7])
    pts = simulate_scan(build_reference(office_map), true, np.random.default_rng(4),
                        laser=True, occluded=0.0, outliers=0.0, max_range=10.0)
    loc = HoughLocalizer("hough", HoughConfig(), office_map)
    cov = np.diag([0.05**2, 0.05**2, math.radians(3.0) ** 2])
    rep = loc.track(pts, true + np.array([0.03, -0.02, 0.01]), cov, 0.0)
    ev = rep.evidence
    assert rep.status is ReportStatus.POSE
    assert ev is not None
    q = rep.quality
    assert (ev.points, ev.found, ev.matched, ev.inliers) == (
        q["points"], q["lines"], q["matched"], q["inliers"])
    assert ev.points == len(pts)
    assert ev.found >= 3
    assert 2 <= ev.matched <= ev.found
    assert 0 < ev.inliers <= ev.points
    assert not ev.contradicts
    loc.reset()
    off = loc.track(pts, true + np.array([1.5, 1.0, 0.35]), cov, 0.0)
    assert off.status is ReportStatus.NONE
    assert off.evidence is not None
    assert off.evidence.found >= 2
    assert off.evidence.matched == 0
    assert off.evidence.contradicts
