"""Tests of localizers.hough_match and localizers.hough_localizer: matching, displacement,
partial constraints, global search and the 'no fix' cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fusion.geometry import transform_points, wrap_angle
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
from localizers.hough_localizer import HoughBackend, HoughConfig, HoughLocalizer
from localizers.hough_match import (
    UNOBSERVED_VAR,
    build_reference,
    predict_lines,
    simulate_scan,
    visible_segments,
)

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


def corridor() -> FieldMap:
    """Two long parallel walls only."""
    s = [
        Segment("l", "wall", (-20.0, 1.0), (20.0, 1.0)),
        Segment("r", "wall", (-20.0, -1.0), (20.0, -1.0)),
    ]
    return FieldMap("corridor", tuple(s))


def loc_for(fm: FieldMap, **kw: float) -> HoughLocalizer:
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
