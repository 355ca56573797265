"""Global mode of the Hough matcher: single-line sweep hypotheses and the re-scoring."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from fusion.geometry import inverse, transform_points, wrap_angle
from fusion.maps import load_map
from fusion.types import FieldMap, Segment
from localizers.hough_localizer import HoughConfig, HoughLocalizer
from localizers.hough_match import (
    build_reference,
    global_candidates,
    hypotheses,
    score_pose,
    score_poses,
    simulate_scan,
    sweep_hypotheses,
)

ROOT = Path(__file__).resolve().parent.parent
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


def test_score_poses_is_score_pose_for_each_pose() -> None:
    ref = build_reference(load_map(ROOT / "configs" / "maps" / "office.yaml"))
    rng = np.random.default_rng(1)
    pts = simulate_scan(ref, np.array([3.0, 2.5, 0.7]), rng, laser=True)
    poses = np.array([[3.0, 2.5, 0.7], [3.2, 2.4, 0.75], [8.0, 6.0, -2.0], [1.0, 1.0, 0.0]])
    many = score_poses(ref, pts, poses, 0.06)
    one = [score_pose(ref, pts, p, 0.06) for p in poses]
    assert many.tolist() == np.asarray(one).tolist()
    assert score_poses(ref, pts, np.zeros((0, 3)), 0.06).shape == (0,)


def test_office_scans_whose_cross_walls_are_hidden() -> None:
    """Laser scans of the office (the benchmark's model: 20 % outliers, 30 % of the walls
    in sight hidden behind occluders): the true pose is the top candidate, within 5 cm and
    1 deg, in at least 10 of 12 (7 of 12 with pair hypotheses and coarse ranking only), the
    hidden walls often leaving only parallel lines."""
    fm = load_map(ROOT / "configs" / "maps" / "office.yaml")
    loc = HoughLocalizer("hough", HoughConfig(global_sweep_dirs=2), fm)
    rng = np.random.default_rng(11)
    good = 0
    for _ in range(12):
        true = np.array([rng.uniform(1.0, 4.5), rng.uniform(0.8, 3.5), rng.uniform(-3, 3)])
        pts = simulate_scan(loc.ref, true, rng, 360, 0.02, 0.2, 0.3, laser=True)
        lines = loc.lines(loc.usable(pts))
        cands = global_candidates(loc.ref, lines, loc.usable(pts), 10.0)
        if cands:
            p = cands[0].pose
            good += bool(
                math.hypot(p[0] - true[0], p[1] - true[1]) < 0.05
                and abs(wrap_angle(float(p[2] - true[2]))) < math.radians(1.0)
            )
    assert good >= 10


def test_a_wrong_wall_in_the_refinement_is_dropped_by_the_score() -> None:
    """A benchmark scan (tests/data/office-scan-occluded.json) whose sweep hypothesis is
    within 1 cm of the truth; refining it matches two lines, one to a wrong wall, and the
    joint fit lands 32 cm / 4 deg off. Dropping the line with the worst residual keeps the
    wrong one; dropping the line whose removal explains the scan best finds the pose."""
    data = json.loads((ROOT / "tests" / "data" / "office-scan-occluded.json").read_text())
    true = np.array(data["true_pose"])
    pts = np.array(data["points"])
    fm = load_map(ROOT / "configs" / "maps" / "office.yaml")
    loc = HoughLocalizer("hough", HoughConfig(global_sweep_dirs=2, min_score=0.2), fm)
    rep = loc.search(pts, 0.0, top_k=3)
    assert rep.pose is not None, rep.reason
    assert math.hypot(rep.pose.x - true[0], rep.pose.y - true[1]) < 0.05
    assert abs(wrap_angle(rep.pose.theta - true[2])) < math.radians(1.0)


@pytest.mark.parametrize("swap", [True, False])
def test_a_parallel_occluder_line_is_swapped_for_the_wall(swap: bool) -> None:
    """A benchmark scan (tests/data/office-scan-occluder-line.json) where an occluder 18 cm
    in front of a wall gives the stronger of two parallel scan lines: the refinement
    matches it to the wall and lands 17 cm off; trying the parallel line in its place finds
    the pose within the benchmark's 10 cm (6 cm). Without the swap (``swap=False``) the
    search does not."""
    data = json.loads((ROOT / "tests" / "data" / "office-scan-occluder-line.json").read_text())
    true = np.array(data["true_pose"])
    fm = load_map(ROOT / "configs" / "maps" / "office.yaml")
    config = HoughConfig(
        global_sweep_dirs=2, min_score=0.2, global_swap_candidates=3 if swap else 0
    )
    rep = HoughLocalizer("hough", config, fm).search(np.array(data["points"]), 0.0, top_k=3)
    found = rep.pose is not None and math.hypot(rep.pose.x - true[0], rep.pose.y - true[1]) < 0.1
    assert found is swap
