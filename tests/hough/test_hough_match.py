"""Tests of localizers.hough.global_search and localizers.hough.localizer: matching, displacement,
partial constraints, global search and the 'no fix' cases."""

from __future__ import annotations

import math
import re
from typing import NamedTuple

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scenes import corridor

from fusion.geometry import transform_points, wrap_angle
from fusion.sim.hough_scans import simulate_scan
from fusion.types import (
    Cycle,
    Estimate,
    FieldMap,
    OdometryRecord,
    Pose,
    RangePointsRecord,
    ReportStatus,
    Segment,
)
from localizers.base import LocalizerInput
from localizers.hough import HoughBackend, HoughConfig, HoughLocalizer
from localizers.hough.refmap import build_reference, predict_lines, visible_segments
from localizers.hough.tracking import UNOBSERVED_VAR, MatchGate, match_tracking

PRIOR_COV = np.diag([0.15**2, 0.15**2, math.radians(7.0) ** 2])


def field() -> FieldMap:
    """An F-2000-like field (walls and lines), built in code."""
    s = [
        Segment("a", "wall", (-4.5, -2.5), (4.5, -2.5)),
        Segment("b", "line", (-3.5, -1.5), (-3.5, 1.5)),
        Segment("c", "line", (0.0, -2.5), (0.0, 2.5)),
        Segment("d", "line", (3.5, -1.5), (3.5, 1.5)),
        Segment("e", "wall", (-4.5, 2.5), (4.5, 2.5)),
        Segment("f", "wall", (4.5, -2.5), (4.5, 2.5)),
        Segment("g", "wall", (-4.5, -2.5), (-4.5, 2.5)),
    ]
    return FieldMap("f2000", tuple(s))


def office() -> FieldMap:
    """A small asymmetric room with a slanted wall and a partition."""
    s = [
        Segment("s", "wall", (0.0, 0.0), (8.0, 0.0)),
        Segment("e", "wall", (8.0, 0.0), (8.0, 4.0)),
        Segment("ne", "wall", (8.0, 4.0), (6.0, 6.0)),
        Segment("n", "wall", (6.0, 6.0), (0.0, 6.0)),
        Segment("w", "wall", (0.0, 6.0), (0.0, 0.0)),
        Segment("p", "wall", (2.0, 2.0), (3.0, 3.7)),
    ]
    return FieldMap("room", tuple(s))


def loc_for(fm: FieldMap, **kw: float | str | bool) -> HoughLocalizer:
    """The line match on ``fm`` with ``kw`` (the point refinement off unless given)."""
    kw.setdefault("refine", False)
    return HoughLocalizer("hough", HoughConfig(**kw), fm)  # type: ignore[arg-type]


def test_backend_contract() -> None:
    assert HoughBackend.kind == "hough"
    assert HoughBackend.Config is HoughConfig
    loc = HoughBackend.create("h1", HoughConfig(), field())
    assert loc.name == "h1"
    with pytest.raises(TypeError, match=r"^hough needs a HoughConfig, got int$"):
        HoughBackend.create("h1", 3, field())  # type: ignore[arg-type]


def test_config_rejects_unknown_keys_and_nan() -> None:
    with pytest.raises(ValueError, match=r"bogus\n  Extra inputs are not permitted"):
        HoughConfig(bogus=1)  # type: ignore[call-arg]
    with pytest.raises(ValueError, match=r"d_rho_m\n  Input should be a finite number"):
        HoughConfig(d_rho_m=math.nan)


def test_reference_lines_are_merged_and_predicted() -> None:
    fm = FieldMap(
        "two", (Segment("a", "line", (0, 1), (1, 1)), Segment("b", "line", (3, 1), (2, 1)))
    )
    ref = build_reference(fm)
    assert ref.n_lines == 1
    assert list(ref.seg_line) == [0, 0]
    th, rh = predict_lines(ref, np.array([0.5, -1.0, math.pi / 2]))
    # line y = 1 seen from (0.5, -1) heading +y: straight ahead, 2 m, normal along x (base)
    assert float(th[0]) % math.pi == pytest.approx(0.0, abs=1e-12)
    assert abs(float(rh[0])) == pytest.approx(2.0)


def test_walls_hide_what_is_behind_them() -> None:
    fm = FieldMap(
        "occ",
        (
            Segment("front", "wall", (1.0, -1.0), (1.0, 1.0)),
            Segment("behind", "wall", (2.0, -0.5), (2.0, 0.5)),
            Segment("side", "line", (0.0, 2.0), (1.0, 2.0)),
        ),
    )
    ref = build_reference(fm)
    vis = visible_segments(ref, np.array([0.0, 0.0]), 10.0)
    assert vis.tolist() == [True, False, True]
    assert visible_segments(ref, np.array([0.0, 0.0]), 0.5).tolist() == [False, False, False]


def test_exact_scan_gives_exact_pose() -> None:
    loc = loc_for(field())
    rng = np.random.default_rng(0)
    true = np.array([1.0, 0.5, 0.3])
    pts = simulate_scan(loc.ref, true, rng, sigma=0.0, outliers=0.0, occluded=0.0)
    rep = loc.track(pts, true + np.array([0.1, -0.1, 0.05]), PRIOR_COV, 1.0)
    assert rep.status is ReportStatus.POSE
    assert rep.pose is not None
    assert rep.pose.to_array() == pytest.approx(true, abs=2e-3)
    assert rep.quality["observable"] == "x,y,theta"
    assert rep.constraint is not None
    assert rep.constraint.H.shape == (3, 3)
    assert rep.quality["correction_m"] == pytest.approx(math.hypot(0.1, 0.1), abs=3e-3)


@settings(max_examples=25, deadline=None)
@given(
    x=st.floats(-3.5, 3.5),
    y=st.floats(-2.0, 2.0),
    th=st.floats(-math.pi, math.pi),
    off_r=st.floats(0.0, 0.2),
    off_a=st.floats(-math.pi, math.pi),
    off_th=st.floats(-math.radians(10), math.radians(10)),
    seed=st.integers(0, 2**31),
)
def test_true_pose_recovered_from_small_offset(
    x: float, y: float, th: float, off_r: float, off_a: float, off_th: float, seed: int
) -> None:
    loc = loc_for(field())
    rng = np.random.default_rng(seed)
    true = np.array([x, y, th])
    pts = simulate_scan(loc.ref, true, rng, sigma=0.02, outliers=0.2, occluded=0.0, max_range=6.0)
    prior = true + np.array([off_r * math.cos(off_a), off_r * math.sin(off_a), off_th])
    rep = loc.track(pts, prior, PRIOR_COV, 0.0)
    assert rep.status in (ReportStatus.POSE, ReportStatus.PARTIAL)
    assert rep.pose is not None
    assert rep.cov is not None
    assert np.all(np.isfinite(rep.cov))
    assert abs(wrap_angle(rep.pose.theta - th)) < math.radians(0.5)
    if rep.status is ReportStatus.POSE:
        assert math.hypot(rep.pose.x - x, rep.pose.y - y) < 0.03


def test_parallel_lines_give_a_partial_constraint() -> None:
    loc = loc_for(corridor())
    rng = np.random.default_rng(1)
    true = np.array([2.0, 0.3, 0.2])
    pts = simulate_scan(loc.ref, true, rng, sigma=0.02, outliers=0.1, occluded=0.0)
    prior = true + np.array([0.15, -0.1, 0.05])
    rep = loc.track(pts, prior, PRIOR_COV, 0.0)
    assert rep.status is ReportStatus.PARTIAL
    assert rep.pose is not None
    assert rep.cov is not None
    assert rep.constraint is not None
    # y and heading corrected, x left exactly as in the prior (never invented)
    assert rep.pose.x == pytest.approx(prior[0], abs=1e-9)
    assert rep.pose.y == pytest.approx(0.3, abs=0.01)
    assert rep.pose.theta == pytest.approx(0.2, abs=math.radians(0.3))
    assert rep.cov[0, 0] >= UNOBSERVED_VAR * 0.99
    assert rep.cov[1, 1] < 1e-3
    assert rep.constraint.H.shape == (2, 3)
    assert np.abs(rep.constraint.H[0]) == pytest.approx([0.0, 1.0, 0.0], abs=1e-9)
    assert rep.constraint.angular.tolist() == [False, True]
    assert rep.quality["observable"] == "normal,theta"
    assert rep.reason.startswith("only parallel lines in view: position observed along the normal")


@pytest.mark.parametrize(
    ("points", "reason"),
    [
        (np.zeros((0, 2)), "no range points"),
        (np.array([[1.0, 0.0]]), "only one range point"),
    ],
)
def test_no_fix_without_points(points: np.ndarray, reason: str) -> None:
    loc = loc_for(field())
    for rep in (loc.track(points, np.zeros(3), PRIOR_COV, 0.0), loc.search(points, 0.0)):
        assert rep.status is ReportStatus.NONE
        assert rep.reason == reason
        assert rep.pose is None


def test_no_fix_for_outliers_only() -> None:
    loc = loc_for(field())
    pts = np.random.default_rng(2).uniform(-4, 4, (300, 2))
    rep = loc.track(pts, np.array([0.0, 0.0, 0.0]), PRIOR_COV, 0.0)
    assert rep.status in (ReportStatus.NONE, ReportStatus.PARTIAL, ReportStatus.POSE)
    if rep.status is ReportStatus.NONE:
        assert rep.reason.startswith(("no line found in 300 points", "none of the "))
    else:  # a chance alignment may match; it must then be finite and small
        assert rep.pose is not None
        assert rep.pose.is_finite()
    rep = loc.search(pts, 0.0)
    assert rep.status is ReportStatus.NONE
    assert rep.reason.startswith(("no pose hypothesis fits the map", "global matching needs"))


def test_nan_prior_is_no_fix() -> None:
    loc = loc_for(field())
    pts = simulate_scan(loc.ref, np.zeros(3), np.random.default_rng(3))
    rep = loc.track(pts, np.array([math.nan, 0.0, 0.0]), PRIOR_COV, 0.0)
    assert rep.status is ReportStatus.NONE
    assert rep.reason == "the prior is not finite"


def test_global_finds_the_pose_in_an_asymmetric_room() -> None:
    loc = loc_for(office())
    rng = np.random.default_rng(4)
    hits = 0
    for _ in range(8):
        true = np.array([rng.uniform(1, 7), rng.uniform(0.5, 1.5), rng.uniform(-3, 3)])
        pts = simulate_scan(loc.ref, true, rng, laser=True, occluded=0.0, outliers=0.1)
        rep = loc.search(pts, 0.0, top_k=3)
        assert rep.status is ReportStatus.POSE
        assert rep.pose is not None
        hits += math.hypot(rep.pose.x - true[0], rep.pose.y - true[1]) < 0.05
        assert rep.candidates[0][0] == rep.pose
    assert hits >= 7


def test_global_on_a_symmetric_field_returns_both_mirrors() -> None:
    loc = loc_for(field())
    rng = np.random.default_rng(5)
    true = np.array([1.5, 0.7, 0.4])
    pts = simulate_scan(loc.ref, true, rng, occluded=0.0, outliers=0.1, max_range=12.0)
    rep = loc.search(pts, 0.0, top_k=4)
    assert rep.status is ReportStatus.POSE
    assert rep.quality["ambiguous"] is True
    assert rep.reason.startswith("ambiguous: ")
    poses = [p.to_array() for p, _ in rep.candidates]
    mirror = np.array([-1.5, -0.7, wrap_angle(0.4 + math.pi)])
    for target in (true, mirror):
        assert any(
            np.hypot(*(p[:2] - target[:2])) < 0.05 and abs(wrap_angle(p[2] - target[2])) < 0.02
            for p in poses
        )


def test_update_brings_records_to_the_cycle_time() -> None:
    """A record 0.1 s old, while the robot moved 0.2 m forward, is moved to the cycle."""
    fm = field()
    loc = loc_for(fm)
    true_now = np.array([1.0, 0.0, 0.0])
    motion = np.array([0.2, 0.0, 0.0])  # base(t)_T_base(now)
    true_then = np.array([0.8, 0.0, 0.0])
    pts_then = simulate_scan(
        loc.ref, true_then, np.random.default_rng(6), sigma=0.0, outliers=0.0, occluded=0.0
    )
    rec = RangePointsRecord(0.9, pts_then)
    cyc = Cycle(1.0, OdometryRecord(1.0, Pose(0, 0, 0)), (rec,))
    prior = Estimate(1.0, Pose(1.05, 0.05, 0.02), PRIOR_COV)
    inp = LocalizerInput(cyc, prior, "track", lambda t: motion if t < 1.0 else np.zeros(3))
    rep = loc.update(inp)
    assert rep.status is ReportStatus.POSE
    assert rep.pose is not None
    assert rep.pose.to_array() == pytest.approx(true_now, abs=3e-3)
    assert rep.t == 1.0
    assert rep.source == "hough"
    # the same points taken as current would give the old pose
    pts_now = transform_points(np.zeros(3), pts_then)
    rep2 = loc.track(pts_now, prior.pose.to_array(), PRIOR_COV, 1.0)
    assert rep2.pose is not None
    assert rep2.pose.x == pytest.approx(0.8, abs=3e-3)


# --------------------------------------------------------------------------- real-map shapes


def broken_room() -> FieldMap:
    """A 12 m x 6 m room whose walls come in short, slightly offset and tilted pieces, as
    a map built from real scans does (door gaps of 0.4 m, +-1.5 cm, +-0.3 deg)."""
    rng = np.random.default_rng(3)
    segs: list[Segment] = []

    def wall(a: tuple[float, float], b: tuple[float, float], pieces: int, tag: str) -> None:
        pa, pb = np.array(a), np.array(b)
        d = pb - pa
        nrm = np.array([-d[1], d[0]]) / np.hypot(*d)
        for k in range(pieces):
            t0, t1 = k / pieces + 0.02, (k + 1) / pieces - 0.02
            off = rng.uniform(-0.015, 0.015)
            tilt = rng.uniform(-0.003, 0.003) * np.hypot(*d) / pieces
            s0 = pa + t0 * d + (off - tilt) * nrm
            s1 = pa + t1 * d + (off + tilt) * nrm
            start = (float(s0[0]), float(s0[1]))
            end = (float(s1[0]), float(s1[1]))
            segs.append(Segment(f"{tag}{k}", "wall", start, end))

    wall((0.0, 0.0), (12.0, 0.0), 8, "s")
    wall((12.0, 0.0), (12.0, 6.0), 4, "e")
    wall((12.0, 6.0), (0.0, 6.0), 8, "n")
    wall((0.0, 6.0), (0.0, 0.0), 4, "w")
    return FieldMap("broken", tuple(segs))


def test_near_collinear_pieces_form_one_reference_line() -> None:
    ref = build_reference(broken_room())
    assert len(ref.seg_alpha) == 24
    assert ref.n_lines == 4
    assert sorted(np.bincount(ref.seg_line).tolist()) == [4, 4, 8, 8]
    assert np.all(ref.line_spread < 0.015)
    assert np.all(ref.line_span > 5.0)
    # merging off: every piece is its own line
    assert build_reference(broken_room(), merge_angle=0.0, merge_distance=0.0).n_lines == 24


def test_parallel_lines_10_cm_apart_stay_apart() -> None:
    fm = FieldMap(
        "two sides",
        (Segment("a", "wall", (0, 0), (4, 0)), Segment("b", "wall", (0, 0.1), (4, 0.1))),
    )
    assert build_reference(fm).n_lines == 2


def test_laser_scan_matches_a_map_of_many_short_pieces() -> None:
    """The freiburg failure: a scan of whole walls against a map of short pieces."""
    fm = broken_room()
    loc = loc_for(fm)
    true = np.array([4.0, 2.5, 0.4])
    ideal = FieldMap(
        "ideal",
        (
            Segment("s", "wall", (0.0, 0.0), (12.0, 0.0)),
            Segment("e", "wall", (12.0, 0.0), (12.0, 6.0)),
            Segment("n", "wall", (12.0, 6.0), (0.0, 6.0)),
            Segment("w", "wall", (0.0, 6.0), (0.0, 0.0)),
        ),
    )
    pts = simulate_scan(
        build_reference(ideal), true, np.random.default_rng(1), 360, 0.01, 0.0, 0.0,
        max_range=10.0, laser=True,
    )
    cov = np.diag([0.05**2, 0.05**2, math.radians(2.0) ** 2])
    rep = loc.track(pts, true + np.array([0.03, -0.02, 0.01]), cov, 0.0)
    assert rep.status is ReportStatus.POSE, rep.reason
    assert rep.pose is not None
    assert np.hypot(rep.pose.x - true[0], rep.pose.y - true[1]) < 0.03
    assert abs(wrap_angle(rep.pose.theta - true[2])) < math.radians(0.5)
    matched = rep.quality["matched"]
    assert isinstance(matched, int)
    assert matched >= 3


def office_scan() -> tuple[FieldMap, np.ndarray, np.ndarray]:
    """The office map, a clean 360-beam laser scan from (4, 3, 0.3) and a prior 5 cm /
    1.1 deg off it."""
    fm = office()
    true = np.array([4.0, 3.0, 0.3])
    pts = simulate_scan(
        build_reference(fm), true, np.random.default_rng(2), 360, 0.01, 0.0, 0.0, laser=True
    )
    return fm, pts, true + np.array([0.05, 0.0, 0.02])


class OfficeFix(NamedTuple):
    """A tracking fix on :func:`office_scan`: its pose, covariance and matched lines."""

    pose: np.ndarray
    cov: np.ndarray
    matched: int


def office_fix(**settings: float | str) -> OfficeFix:
    """Track :func:`office_scan` from its prior (``PRIOR_COV``) with these settings."""
    fm, pts, prior = office_scan()
    rep = loc_for(fm, **settings).track(pts, prior, PRIOR_COV, 0.0)
    assert rep.pose is not None, rep.reason
    assert rep.cov is not None
    matched = rep.quality["matched"]
    assert isinstance(matched, int)
    return OfficeFix(rep.pose.to_array(), rep.cov, matched)


def test_map_sigma_and_range_scale_widen_the_covariance() -> None:
    exact = office_fix(map_sigma_m=0.0)
    floor = office_fix(map_sigma_m=0.02)
    scaled = office_fix(map_sigma_m=0.0, range_sigma_rel=0.02, range_scale="marginal")
    # a common range scale error, marginalised: the variance grows, the fit does not move
    # (test_joint_scale.py: solved with the pose)
    assert np.trace(scaled.cov[:2, :2]) > 10 * np.trace(exact.cov[:2, :2])
    assert scaled.pose == pytest.approx(exact.pose, abs=1e-9)
    assert np.all(np.linalg.eigvalsh(floor.cov - exact.cov) > -1e-12)
    assert math.sqrt(floor.cov[0, 0]) > 0.005


def test_map_sigma_deg_sets_the_heading_variance_of_a_fix() -> None:
    """Each matched line's angular model error is independent: J lines of sigma s give a
    heading variance of about s^2 / J, whatever the number of points per line."""
    exact = office_fix(map_sigma_m=0.0)
    model = office_fix(map_sigma_m=0.0, map_sigma_deg=1.5)
    j = model.matched
    assert j >= 3
    expected = math.radians(1.5) ** 2 / j
    assert exact.cov[2, 2] < 0.05 * expected
    assert model.cov[2, 2] == pytest.approx(expected, rel=0.1)
    # the position is coupled to the heading only through the lines' own theta-rho
    # covariance: its variance grows a little, not by the heading's factor; the fit barely moves
    assert np.trace(model.cov[:2, :2]) < 2.0 * np.trace(exact.cov[:2, :2])
    assert model.pose == pytest.approx(exact.pose, abs=2e-3)


def test_quality_declares_every_figure_of_the_reports() -> None:
    from localizers.hough.reports import QUALITY

    assert HoughBackend.QUALITY is QUALITY
    fm = office()
    loc = loc_for(fm)
    true = np.array([4.0, 3.0, 0.3])
    pts = simulate_scan(loc.ref, true, np.random.default_rng(2), laser=True, occluded=0.0)
    reps = [
        loc.track(pts, true, PRIOR_COV, 0.0),
        loc.search(pts, 0.0),
        loc.track(np.zeros((0, 2)), true, PRIOR_COV, 0.0),
    ]
    for rep in reps:
        for key, value in rep.quality.items():
            assert key in QUALITY
            assert isinstance(value, QUALITY[key]), key
    assert {"lines", "inliers", "residual_m", "correction_m", "correction_deg", "ambiguous"} <= set(
        QUALITY
    )


def test_near_grid_marks_cells_within_the_tolerance() -> None:
    from localizers.hough.scoring import near_grid

    ref = build_reference(office())
    grid = near_grid(ref, 0.15)
    px = np.array([[4.0, 4.0, 4.0, -5.0]])
    py = np.array([[0.05, 0.14, 0.5, 0.0]])
    assert grid.lookup(px, py).tolist() == [[True, True, False, False]]


def test_angle_gate_refuses_lines_too_far_off_in_angle() -> None:
    """With ``max_angle_diff_deg`` a scan line and a reference line whose angles differ by
    more than that at the prior are never matched, however wide the prior's covariance."""
    fm = office()
    true = np.array([4.0, 3.0, 0.3])
    pts = simulate_scan(
        build_reference(fm), true, np.random.default_rng(2), 360, 0.01, 0.0, 0.0, laser=True
    )
    prior = true + np.array([0.0, 0.0, math.radians(6.0)])
    wide = np.diag([0.15**2, 0.15**2, math.radians(10.0) ** 2])
    free = loc_for(fm).track(pts, prior, wide, 0.0)
    loose = loc_for(fm, max_angle_diff_deg=8.0).track(
        pts, prior, wide, 0.0
    )
    tight = loc_for(fm, max_angle_diff_deg=4.0).track(
        pts, prior, wide, 0.0
    )
    assert free.status == loose.status == ReportStatus.POSE
    assert free.pose is not None
    assert loose.pose is not None
    assert abs(wrap_angle(free.pose.theta - float(true[2]))) < math.radians(0.2)
    assert loose.pose.to_array() == pytest.approx(free.pose.to_array(), abs=1e-9)
    assert tight.status == ReportStatus.NONE
    assert re.fullmatch(r"none of the \d+ lines found matches the map", tight.reason)
    assert tight.quality["matched"] == 0


def test_angle_gate_in_match_tracking() -> None:
    fm = office()
    loc = loc_for(fm, map_sigma_m=0.0)
    true = np.array([4.0, 3.0, 0.3])
    pts = simulate_scan(loc.ref, true, np.random.default_rng(4), 360, 0.01, 0.0, 0.0, laser=True)
    lines = loc.lines(pts)
    prior = true + np.array([0.0, 0.0, math.radians(3.0)])
    cov = np.diag([0.1**2, 0.1**2, math.radians(5.0) ** 2])
    vis = visible_segments(loc.ref, prior[:2], 10.0)
    assert len(match_tracking(loc.ref, lines, pts, prior, cov, vis)) >= 3
    wide = match_tracking(
        loc.ref, lines, pts, prior, cov, vis, MatchGate(max_angle_diff=math.radians(4))
    )
    assert len(wide) >= 3
    gated = match_tracking(
        loc.ref, lines, pts, prior, cov, vis, MatchGate(max_angle_diff=math.radians(2))
    )
    assert len(gated) == 0


def test_line_sigma_widens_the_heading_of_a_fix_from_short_lines() -> None:
    """``line_sigma_m`` adds ``2 s^2 / length^2`` to each scan line's angle variance: a fix
    reports a wider heading (more for short lines), at nearly the same pose."""
    base = office_fix(map_sigma_m=0.0)
    model = office_fix(map_sigma_m=0.0, line_sigma_m=0.03)
    assert model.matched == base.matched
    # the office walls seen are 2-8 m long: 2 (0.03)^2 / L^2 over a few lines
    assert model.cov[2, 2] > 5.0 * base.cov[2, 2]
    assert math.degrees(math.sqrt(model.cov[2, 2])) < 1.0
    assert model.pose == pytest.approx(base.pose, abs=3e-3)
