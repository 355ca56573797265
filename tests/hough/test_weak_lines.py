"""A scan with no line of ``min_votes`` votes is searched again down to ``min_votes_weak``:
its weak lines support the estimate but never contradict it (``HoughConfig``)."""

from __future__ import annotations

import math

import numpy as np
from scenes import room

from fusion.sim.hough_scans import simulate_scan
from fusion.types import FieldMap, Report, ReportStatus
from localizers.hough import HoughConfig, HoughLocalizer
from localizers.hough.refmap import build_reference

TRUE = np.array([2.5, 1.5, 0.3])
COV = np.diag([0.1**2, 0.1**2, math.radians(5.0) ** 2])


def sparse_scan(fm: FieldMap, beams: int, sigma: float, seed: int) -> np.ndarray:
    """A laser scan of ``beams`` beams, no outliers: the room's walls get a dozen points
    each, spread over several 2 cm cells by ``sigma``."""
    return simulate_scan(build_reference(fm), TRUE, np.random.default_rng(seed), beams, sigma,
                         0.0, 0.0, max_range=30.0, laser=True)


def track(fm: FieldMap, pts: np.ndarray, prior: np.ndarray, cov: np.ndarray,
          **kw: object) -> Report:
    cfg = HoughConfig(max_range_m=30.0, refine=False, **kw)  # type: ignore[arg-type]
    return HoughLocalizer("hough", cfg, fm).track(pts, prior, cov, 0.0)


def test_a_scan_without_a_strong_line_is_matched_with_its_weak_lines() -> None:
    fm = room()
    pts = sparse_scan(fm, 90, 0.03, 0)
    prior = TRUE + np.array([0.05, 0.04, math.radians(2.0)])
    strong_only = track(fm, pts, prior, COV, min_votes_weak=10)
    assert strong_only.status is ReportStatus.NONE
    assert strong_only.reason.startswith("no line found")
    rep = track(fm, pts, prior, COV)
    assert rep.status is ReportStatus.POSE
    assert rep.pose is not None
    assert np.hypot(*(rep.pose.to_array()[:2] - TRUE[:2])) < 0.015
    assert abs(rep.pose.theta - TRUE[2]) < math.radians(0.5)
    assert rep.quality["weak"] is True
    assert rep.evidence is not None
    assert rep.evidence.matched >= 2


def test_weak_lines_that_match_nothing_do_not_contradict_the_estimate() -> None:
    fm = room()
    pts = sparse_scan(fm, 90, 0.03, 0)
    off = TRUE + np.array([0.8, -0.6, math.radians(30.0)])
    tight = np.diag([0.05**2, 0.05**2, math.radians(2.0) ** 2])
    weak = track(fm, pts, off, tight)
    assert weak.status is ReportStatus.NONE
    assert weak.reason == "none of the 3 weak lines found matches the map"
    assert weak.evidence is not None
    assert weak.evidence.found == 0
    assert not weak.evidence.contradicts
    assert weak.evidence.points == weak.quality["points"]
    # the same lines found at min_votes are evidence against the prior
    strong = track(fm, pts, off, tight, min_votes=6)
    assert strong.evidence is not None
    assert strong.evidence.found == 3
    assert strong.evidence.contradicts


def test_a_scan_without_any_line_is_not_weak() -> None:
    """Scattered points: neither search finds a line, and the report says no more."""
    fm = room()
    pts = np.random.default_rng(3).uniform(0.5, 4.0, size=(25, 2))
    rep = track(fm, pts, TRUE, COV)
    assert rep.status is ReportStatus.NONE
    assert rep.reason == "no line found in 25 points"
    assert "weak" not in rep.quality


def test_a_scan_with_a_strong_line_is_not_searched_again() -> None:
    """Two strong (parallel) lines and weaker ones (``min_votes`` 6 finds five): the report is
    the strong line's, whatever ``min_votes_weak`` says."""
    fm = room()
    pts = sparse_scan(fm, 120, 0.02, 0)
    prior = TRUE + np.array([0.05, 0.04, math.radians(2.0)])
    assert track(fm, pts, prior, COV, min_votes=6).quality["lines"] == 5
    reps = [track(fm, pts, prior, COV, min_votes_weak=k) for k in (6, 10)]
    for rep in reps:
        assert rep.status is ReportStatus.PARTIAL
        assert rep.quality["lines"] == 2
        assert "weak" not in rep.quality
    assert reps[0].pose is not None
    assert reps[1].pose is not None
    np.testing.assert_allclose(reps[0].pose.to_array(), reps[1].pose.to_array())
