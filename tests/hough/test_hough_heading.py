"""The heading vote of Hough tracking (``heading_vote_sigma_deg``): the heading found first
from the lines' angles when the prior's heading is very uncertain (docs/hough.md)."""

from __future__ import annotations

import itertools
import math
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scenes import corridor

import localizers.hough.localizer as hl
from fusion.geometry import wrap_angle
from fusion.sim.hough_scans import simulate_scan
from fusion.types import FieldMap, ReportStatus, Segment
from localizers.hough import HoughConfig, HoughLocalizer
from localizers.hough.refmap import build_reference, visible_segments
from localizers.hough.tracking import Match, Passes, ScanTrack, vote_heading

TRUE = np.array([0.5, 0.8, 0.3])
WIDE = np.diag([0.1**2, 0.1**2, math.radians(20.0) ** 2])
"""A prior after an in-place turn: position known to 10 cm, heading to 20 deg."""


def open_area() -> FieldMap:
    """Short wall pieces scattered around the robot (the open middle of a building): from a
    prior turned by 25-40 deg the scan lines' points miss the pieces' extents."""
    s = [
        Segment("a", "wall", (3.0, 1.0), (4.5, 1.0)),
        Segment("b", "wall", (5.5, 2.0), (5.5, 3.5)),
        Segment("c", "wall", (1.0, 4.5), (2.5, 4.5)),
        Segment("d", "wall", (-2.0, 1.5), (-2.0, 3.0)),
        Segment("e", "wall", (-1.0, -2.5), (0.5, -2.5)),
        Segment("f", "wall", (2.5, -2.0), (3.7, -3.2)),
    ]
    return FieldMap("open", tuple(s))


def scan(fm: FieldMap, pose: np.ndarray, seed: int, outliers: float = 0.0) -> np.ndarray:
    return simulate_scan(
        build_reference(fm), pose, np.random.default_rng(seed), 360, 0.01, outliers, 0.0,
        max_range=30.0, laser=True,
    )


def loc_for(fm: FieldMap, **kw: float) -> HoughLocalizer:
    cfg = HoughConfig(max_range_m=30.0, **kw)  # type: ignore[arg-type]
    return HoughLocalizer("hough", cfg, fm)


@pytest.mark.parametrize(("seed", "off_deg"), [(0, 35.0), (1, 35.0), (2, 40.0), (1, 25.0)])
def test_a_prior_35_deg_off_is_recovered_with_the_vote_only(seed: int, off_deg: float) -> None:
    fm = open_area()
    pts = scan(fm, TRUE, seed)
    prior = TRUE + np.array([0.05, -0.04, math.radians(off_deg)])
    off = loc_for(fm).track(pts, prior, WIDE, 0.0)
    assert off.status is ReportStatus.NONE
    assert re.fullmatch(r"none of the \d+ lines found matches the map", off.reason)
    on = loc_for(fm, heading_vote_sigma_deg=10.0).track(pts, prior, WIDE, 0.0)
    assert on.status is ReportStatus.POSE
    assert on.pose is not None
    assert abs(wrap_angle(on.pose.theta - float(TRUE[2]))) < math.radians(0.3)
    assert math.hypot(on.pose.x - TRUE[0], on.pose.y - TRUE[1]) < 0.03
    # the report's correction is from the prior given, not from the turned one
    assert on.quality["correction_deg"] == pytest.approx(off_deg, abs=0.3)
    matched = on.quality["matched"]
    assert isinstance(matched, int)
    assert matched >= 3


def test_a_small_heading_sigma_never_runs_the_vote(monkeypatch: pytest.MonkeyPatch) -> None:
    """At or below ``heading_vote_sigma_deg`` the report is the one without the key."""

    def boom(*args: object, **kwargs: object) -> list[tuple[float, float]]:
        raise AssertionError("the vote ran")

    monkeypatch.setattr(hl, "vote_heading", boom)
    fm = open_area()
    pts = scan(fm, TRUE, 0)
    prior = TRUE + np.array([0.05, -0.04, math.radians(35.0)])
    for sigma_deg in (5.0, 10.0):
        cov = np.diag([0.1**2, 0.1**2, math.radians(sigma_deg) ** 2])
        off = loc_for(fm).track(pts, prior, cov, 0.0)
        on = loc_for(fm, heading_vote_sigma_deg=10.0).track(pts, prior, cov, 0.0)
        assert on.status is off.status
        assert on.reason == off.reason
    # and with a wide prior the vote does run
    with pytest.raises(AssertionError, match="the vote ran"):
        loc_for(fm, heading_vote_sigma_deg=10.0).track(pts, prior, WIDE, 0.0)


def test_a_turn_whose_fix_is_only_partial_is_not_taken() -> None:
    """In a corridor every turn by which the walls line up again gives a partial fix as
    good as the right one: the vote's turns are taken only for full fixes, even when the
    passes from the prior found nothing."""
    fm = corridor()
    true = np.array([0.0, 0.2, 0.1])
    pts = scan(fm, true, 3)
    prior = true + np.array([0.02, 0.03, math.radians(35.0)])
    loc = loc_for(fm, heading_vote_sigma_deg=10.0)
    points = loc.usable(pts)
    lines = loc.lines(points)
    vis = visible_segments(loc.ref, prior[:2], 30.0)
    # the vote does find the turn, and tracking from it gives a partial fix ...
    peaks = vote_heading(loc.ref, lines, prior, WIDE[:2, :2], vis, 1.0, math.radians(3.0))
    assert min(abs(c + math.radians(35.0)) for c, _ in peaks) < math.radians(0.5)
    turned = prior - np.array([0.0, 0.0, math.radians(35.0)])
    near = loc.track(pts, turned, np.diag([0.1**2, 0.1**2, math.radians(3.0) ** 2]), 0.0)
    assert near.status is ReportStatus.PARTIAL
    # ... which does not replace "nothing matched" from the prior
    empty = Match(np.zeros(0, np.intp), np.zeros(0, np.intp), np.zeros(0, bool))
    scan_at_prior = ScanTrack(len(points), lines, vis, Passes(empty, None, 0))
    best, _ = loc._heading_first(scan_at_prior, points, prior, WIDE)
    assert best.displacement is None
    assert len(best.match) == 0
    assert best.n_on == 0
    off = loc_for(fm).track(pts, prior, WIDE, 0.0)
    on = loc_for(fm, heading_vote_sigma_deg=10.0).track(pts, prior, WIDE, 0.0)
    assert on.status is off.status
    assert on.reason == off.reason
    assert off.pose is not None
    assert on.pose is not None
    assert on.pose.to_array() == pytest.approx(off.pose.to_array(), abs=1e-12)


@settings(max_examples=30, deadline=None)
@given(
    th=st.floats(-math.pi, math.pi),
    off_deg=st.floats(-60.0, 60.0),
    seed=st.integers(0, 2**31),
)
def test_vote_finds_the_heading_error(th: float, off_deg: float, seed: int) -> None:
    fm = open_area()
    ref = build_reference(fm)
    true = np.array([0.5, 0.8, th])
    loc = loc_for(fm)
    lines = loc.lines(loc.usable(scan(fm, true, seed % 1000, outliers=0.1)))
    prior = true + np.array([0.0, 0.0, math.radians(off_deg)])
    vis = visible_segments(ref, prior[:2], 30.0)
    tol = math.radians(3.0)
    peaks = vote_heading(ref, lines, prior, WIDE[:2, :2], vis, math.radians(65.0), tol)
    assert 1 <= len(peaks) <= 3
    # the right correction is among the peaks, refined to within a fraction of the tolerance
    errs = [abs(wrap_angle(c + math.radians(off_deg))) for c, _ in peaks]
    assert min(errs) < 0.3 * tol
    assert all(0.0 < s <= 1.0 for _, s in peaks)
    assert peaks[0][1] == max(s for _, s in peaks)
    # the peaks lie more than two tolerances apart
    cs = sorted(c for c, _ in peaks)
    assert all(b - a > 1.5 * tol for a, b in itertools.pairwise(cs))


def test_vote_needs_a_map_line_at_the_scan_line_distance() -> None:
    """One wall 2 m ahead; a scan line at its angle pairs with it only when its distance
    agrees within the distance gate (the position's, the line's and the map's spread)."""
    fm = FieldMap("wall", (Segment("w", "wall", (2.0, -3.0), (2.0, 3.0)),))
    ref = build_reference(fm)
    loc = loc_for(fm)
    true = np.array([0.0, 0.0, 0.0])
    lines = loc.lines(loc.usable(scan(fm, true, 0)))
    assert len(lines) == 1
    vis = visible_segments(ref, true[:2], 30.0)
    tol = math.radians(3.0)
    turned = np.array([0.0, 0.0, math.radians(-30.0)])
    peaks = vote_heading(ref, lines, turned, np.diag([0.05**2] * 2), vis, 1.0, tol)
    assert len(peaks) == 1
    assert peaks[0][0] == pytest.approx(math.radians(30.0), abs=0.2 * tol)
    assert peaks[0][1] == 1.0
    # the prior 1 m short of the truth, known to 5 cm: no pair, no peak
    short = np.array([-1.0, 0.0, math.radians(-30.0)])
    assert vote_heading(ref, lines, short, np.diag([0.05**2] * 2), vis, 1.0, tol) == []
    # known to 50 cm, the 1 m is within three standard deviations
    wide = vote_heading(ref, lines, short, np.diag([0.5**2] * 2), vis, 1.0, tol)
    assert len(wide) == 1
    assert wide[0][0] == pytest.approx(math.radians(30.0), abs=0.2 * tol)
    # the half range bounds the corrections tried
    assert vote_heading(ref, lines, turned, np.diag([0.05**2] * 2), vis, 0.4, tol) == []


def test_vote_of_nothing_is_empty() -> None:
    fm = open_area()
    ref = build_reference(fm)
    loc = loc_for(fm)
    lines = loc.lines(loc.usable(scan(fm, TRUE, 0)))
    vis = visible_segments(ref, TRUE[:2], 30.0)
    cov = WIDE[:2, :2]
    none = lines.select(np.zeros(0, dtype=np.intp))
    assert vote_heading(ref, none, TRUE, cov, vis, 1.0, 0.05) == []
    assert vote_heading(ref, lines, TRUE, cov, np.zeros_like(vis), 1.0, 0.05) == []
    assert vote_heading(ref, lines, TRUE, cov, vis, 1.0, 0.05, max_peaks=0) == []
    one = vote_heading(ref, lines, TRUE, cov, vis, 1.0, 0.05, max_peaks=1)
    assert len(one) == 1
    assert abs(one[0][0]) < 0.01


def test_config_bounds_of_the_vote_keys() -> None:
    assert HoughConfig().heading_vote_sigma_deg == 0.0
    with pytest.raises(
        ValueError, match=r"heading_vote_sigma_deg\n  Input should be greater than or equal to 0"
    ):
        HoughConfig(heading_vote_sigma_deg=-1.0)
    with pytest.raises(ValueError, match=r"heading_vote_tol_deg\n  Input should be greater than 0"):
        HoughConfig(heading_vote_tol_deg=0.0)
