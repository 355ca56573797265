"""Landmark triangulation: round trips, degenerate geometry, association, global mode."""

from __future__ import annotations

import math
from statistics import NormalDist

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.stats import chi2 as chi2_dist

from fusion.geometry import compose, inverse, transform_points
from fusion.types import (
    CompassRecord,
    Cycle,
    Estimate,
    FieldMap,
    Landmark,
    LandmarkObservation,
    LandmarksRecord,
    OdometryRecord,
    Pose,
    Record,
    ReportStatus,
    Segment,
)
from localizers.base import LocalizerInput
from localizers.landmarks import (
    GDOP_SINGULAR,
    LandmarksConfig,
    LandmarksLocalizer,
    associate,
    locate_from_snapshot,
    solve,
)
from localizers.landmarks.global_search import chi2_gate, chi2_sf, separation_ratio
from localizers.landmarks.triangulation import (
    _SINGLE_MAX_OBS,
    _classify,
    _obs_arrays,
    _observable,
    _single_batched,
    _solve_single,
)

FIELD = FieldMap(
    "f2000",
    (
        Segment("s", "wall", (-4.5, -2.5), (4.5, -2.5)),
        Segment("n", "wall", (-4.5, 2.5), (4.5, 2.5)),
    ),
    (
        Landmark("goal_yellow_left", "goal_post", (4.5, 1.0), "yellow"),
        Landmark("goal_yellow_right", "goal_post", (4.5, -1.0), "yellow"),
        Landmark("goal_blue_left", "goal_post", (-4.5, 1.0), "blue"),
        Landmark("goal_blue_right", "goal_post", (-4.5, -1.0), "blue"),
        Landmark("corner_ne", "corner", (4.5, 2.5), shape="L"),
        Landmark("corner_se", "corner", (4.5, -2.5), shape="L"),
        Landmark("corner_nw", "corner", (-4.5, 2.5), shape="L"),
        Landmark("corner_sw", "corner", (-4.5, -2.5), shape="L"),
    ),
)
SPREAD = np.array([[3.0, 1.0], [3.0, -1.0], [-1.0, 2.5], [-2.0, -2.0]])


def seen(pose: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact bearings and ranges of field points P from pose (field frame)."""
    loc = transform_points(inverse(pose), P)
    return np.arctan2(loc[:, 1], loc[:, 0]), np.hypot(loc[:, 0], loc[:, 1])


def observe(pose: Pose, ids: list[str], *, ranges: bool = True, with_id: bool = True,
            color: bool = True) -> list[LandmarkObservation]:
    by_id = {lm.id: lm for lm in FIELD.landmarks}
    P = np.array([by_id[i].position for i in ids])
    b, r = seen(pose.to_array(), P)
    return [
        LandmarkObservation(by_id[i].kind, float(b[k]), float(r[k]) if ranges else None,
                            i if with_id else None, by_id[i].color if color else None)
        for k, i in enumerate(ids)
    ]


# --------------------------------------------------------------------------- the solver


def test_exact_range_bearing_two_landmarks() -> None:
    true = np.array([0.5, -0.3, 0.4])
    b, r = seen(true, SPREAD[:2])
    fix = solve(SPREAD[:2], b, r)
    assert fix.ok
    assert fix.degenerate == ""
    assert fix.reason == ""
    np.testing.assert_allclose(fix.pose, true, atol=1e-7)
    assert fix.used == 2
    assert fix.residual < 1e-6
    assert np.all(np.linalg.eigvalsh(fix.cov) > 0)


def test_exact_bearing_only_three_landmarks() -> None:
    true = np.array([0.5, -0.3, 0.4])
    b, _ = seen(true, SPREAD[:3])
    fix = solve(SPREAD[:3], b)
    assert fix.ok
    np.testing.assert_allclose(fix.pose, true, atol=1e-7)
    assert fix.residual == 0.0  # no redundancy: dof = 0
    assert 0.5 < fix.gdop < 10


@settings(max_examples=60, deadline=None)
@given(st.floats(-3.5, 3.5), st.floats(-2.0, 2.0), st.floats(-math.pi, math.pi),
       st.booleans())
def test_round_trip_from_exact_observations(x: float, y: float, th: float,
                                            ranges: bool) -> None:
    true = np.array([x, y, th])
    assume(np.min(np.hypot(SPREAD[:, 0] - x, SPREAD[:, 1] - y)) > 0.3)
    b, r = seen(true, SPREAD)
    fix = solve(SPREAD, b, r if ranges else None)
    assert np.all(np.isfinite(fix.pose))
    assert np.all(np.isfinite(fix.cov))
    if ranges:
        assert fix.ok
    if fix.ok:
        np.testing.assert_allclose(fix.pose[:2], true[:2], atol=1e-6)
        assert abs(math.remainder(fix.pose[2] - th, 2 * math.pi)) < 1e-6


def test_too_few_observations() -> None:
    fix = solve(SPREAD[:2], np.array([0.1, 0.5]))
    assert not fix.ok
    assert fix.degenerate == "too_few"
    assert fix.reason == (
        "need >= 2 range-bearing or >= 3 bearing-only observations"
        " (got 0 range-bearing, 2 bearing-only)"
    )
    fix = solve(SPREAD[:1], np.array([0.1]), heading=0.0)
    assert fix.reason == (
        "need >= 1 range-bearing or >= 2 bearing-only observations with a heading"
        " (got 0 range-bearing, 1 bearing-only)"
    )


def test_danger_circle_is_unobservable() -> None:
    P = SPREAD[:3]
    ax, ay = P[0]
    bx, by = P[1]
    cx, cy = P[2]
    d = 2 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by))
    a2, b2, c2 = ax**2 + ay**2, bx**2 + by**2, cx**2 + cy**2
    ux = (a2 * (by - cy) + b2 * (cy - ay) + c2 * (ay - by)) / d
    uy = (a2 * (cx - bx) + b2 * (ax - cx) + c2 * (bx - ax)) / d
    R = math.hypot(ax - ux, ay - uy)
    true = np.array([ux + R * math.cos(2.0), uy + R * math.sin(2.0), 0.3])
    b, _ = seen(true, P)
    fix = solve(P, b)
    assert not fix.ok
    assert fix.degenerate == "danger_circle"
    assert fix.reason.startswith(
        "unobservable: the robot is on (or near) the circle through the three bearing-only"
        " landmarks (danger circle) (")
    assert np.all(np.isfinite(fix.pose))
    assert fix.gdop > 20
    # with ranges the same geometry is fine
    _, r = seen(true, P)
    assert solve(P, b, r).ok


def test_collinear_with_robot_on_the_line_is_unobservable() -> None:
    P = np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0]])
    b, _ = seen(np.array([-2.0, 0.0, 0.2]), P)
    fix = solve(P, b)
    assert not fix.ok
    assert fix.degenerate == "collinear"
    assert fix.reason == (
        "unobservable: bearing-only landmarks are collinear and the robot is on (or near)"
        " their line (singular geometry)"
    )
    assert fix.gdop == GDOP_SINGULAR
    # off the line, collinear landmarks are fine
    b, _ = seen(np.array([1.0, 2.0, 0.2]), P)
    ok = solve(P, b)
    assert ok.ok
    np.testing.assert_allclose(ok.pose, [1.0, 2.0, 0.2], atol=1e-7)


def test_coincident_landmarks() -> None:
    P = np.array([[1.0, 1.0], [1.0, 1.0]])
    fix = solve(P, np.array([0.2, 0.2]), np.array([2.0, 2.0]))
    assert not fix.ok
    assert fix.degenerate == "coincident"
    assert fix.reason.startswith("unobservable: the observed landmarks are all at one place (")


def test_robot_on_a_landmark_gives_no_nan() -> None:
    P = SPREAD[:3]
    fix = solve(P, np.array([0.0, 1.0, 2.0]), np.array([0.0, 2.0, 3.0]))
    assert np.all(np.isfinite(fix.pose))
    assert np.all(np.isfinite(fix.cov))
    assert math.isfinite(fix.gdop)
    assert math.isfinite(fix.residual)


def test_inconsistent_observations_rejected() -> None:
    true = np.array([0.5, -0.3, 0.4])
    b, r = seen(true, SPREAD)
    b[0] += 0.5
    fix = solve(SPREAD, b, r)
    assert not fix.ok
    assert fix.degenerate == ""
    assert fix.reason.startswith("residual ")
    assert fix.reason.endswith(
        " > max_residual 3 (observations disagree)")


def test_heading_helps_two_bearings() -> None:
    true = np.array([0.5, -0.3, 0.4])
    b, _ = seen(true, SPREAD[:2])
    fix = solve(SPREAD[:2], b, heading=0.4, heading_sigma=math.radians(2.0))
    assert fix.ok
    np.testing.assert_allclose(fix.pose, true, atol=1e-6)


def test_covariance_matches_monte_carlo() -> None:
    rng = np.random.default_rng(3)
    true = np.array([0.5, -0.3, 0.4])
    b0, r0 = seen(true, SPREAD[:3])
    cfg = LandmarksConfig()
    poses = []
    for _ in range(400):
        b = b0 + rng.normal(0, math.radians(cfg.bearing_sigma_deg), 3)
        r = r0 + rng.normal(0, 1, 3) * np.maximum(cfg.range_sigma_min_m, cfg.range_sigma_rel * r0)
        poses.append(solve(SPREAD[:3], b, r, config=cfg).pose)
    emp = np.cov(np.array(poses).T)
    pred = solve(SPREAD[:3], b0, r0, config=cfg).cov
    np.testing.assert_allclose(np.sqrt(np.diag(emp)), np.sqrt(np.diag(pred)), rtol=0.25)



def _random_scene(rng: np.random.Generator, kind: int
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, float | None]:
    """1-6 landmarks on the field seen with noise; kind 0 ranged, 1 some ranges, 2
    bearing-only, 3 ranged with a noisy heading."""
    n = int(rng.integers(1, 7))
    true = np.array([rng.uniform(-4, 4), rng.uniform(-2.5, 2.5), rng.uniform(-math.pi, math.pi)])
    P = rng.uniform([-4.5, -2.5], [4.5, 2.5], size=(n, 2))
    b, r0 = seen(true, P)
    b = b + rng.normal(0, math.radians(1.5), n)
    r: np.ndarray | None = r0 * (1 + rng.normal(0, 0.08, n))
    if kind == 1:
        assert r is not None
        r[rng.random(n) < 0.5] = np.nan
    if kind == 2:
        r = None
    heading = float(true[2] + rng.normal(0, 0.05)) if kind == 3 else None
    return P, b, r, heading


def test_single_path_matches_the_batched_path() -> None:
    """The scalar H = 1 Gauss-Newton gives the batched one's pose and covariance."""
    rng = np.random.default_rng(11)
    cfg = LandmarksConfig()
    hs = math.radians(3.0)
    compared = 0
    for trial in range(600):
        P, b, r, heading = _random_scene(rng, trial % 4)
        obs = _obs_arrays(b, r, cfg.use_ranges)
        if not _observable(obs, heading):
            continue
        one = _solve_single(P, obs, cfg, heading, hs)
        ref = _single_batched(P, obs, cfg, heading, hs)
        assert one.regular == ref.regular
        assert one.m == ref.m
        dof = ref.m - 3
        residual = math.sqrt(ref.chi2 / dof) if dof > 0 else 0.0
        if not (ref.regular and ref.gdop <= cfg.max_gdop and residual <= cfg.max_residual):
            continue  # an unaccepted solution (diverged or ill-conditioned): no figures
        compared += 1
        np.testing.assert_allclose(one.x, ref.x, rtol=0.0, atol=1e-9)
        np.testing.assert_allclose(one.cov, ref.cov, rtol=1e-9, atol=1e-9 * float(
            np.max(np.abs(ref.cov))))
        assert one.chi2 == pytest.approx(ref.chi2, rel=1e-9, abs=1e-12)
        assert one.gdop == pytest.approx(ref.gdop, rel=1e-9)
    assert compared > 400  # the comparison covers most scenes


def test_many_observations_take_the_batched_path() -> None:
    """Beyond _SINGLE_MAX_OBS observations solve() runs the batch: the same fix."""
    rng = np.random.default_rng(5)
    n = _SINGLE_MAX_OBS + 8
    true = np.array([0.3, -0.2, 1.0])
    P = rng.uniform([-4.5, -2.5], [4.5, 2.5], size=(n, 2))
    b, r = seen(true, P)
    b = b + rng.normal(0, math.radians(1.5), n)
    r = r * (1 + rng.normal(0, 0.08, n))
    cfg = LandmarksConfig()
    fix = solve(P, b, r, config=cfg)
    one = _solve_single(P, _obs_arrays(b, r, True), cfg, None, math.radians(3.0))
    assert fix.ok
    assert fix.used == n
    np.testing.assert_allclose(fix.pose, one.x, atol=1e-9)
    np.testing.assert_allclose(fix.cov, one.cov, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(fix.pose, true, atol=0.1)


@pytest.mark.filterwarnings("error::RuntimeWarning")
@pytest.mark.parametrize("n", [3, _SINGLE_MAX_OBS + 8])
@pytest.mark.parametrize("huge", [1e200, 1e308])
def test_ranges_near_the_float_limit_give_no_fix_and_no_warning(n: int, huge: float) -> None:
    """A detector's absurd ranges overflow the solution on both paths (one assignment,
    and the batch beyond _SINGLE_MAX_OBS): the fix is refused, its pose finite, and
    numpy's overflow is not a warning the caller sees."""
    rng = np.random.default_rng(3)
    P = rng.uniform([-4.5, -2.5], [4.5, 2.5], size=(n, 2))
    b = rng.uniform(-math.pi, math.pi, n)
    fix = solve(P, b, np.full(n, huge))
    assert not fix.ok
    assert np.all(np.isfinite(fix.pose))


def _danger_pose(P: np.ndarray) -> np.ndarray:
    """A pose on the circle through the three points P (the danger circle)."""
    (ax, ay), (bx, by), (cx, cy) = P
    d = 2 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by))
    a2, b2, c2 = ax**2 + ay**2, bx**2 + by**2, cx**2 + cy**2
    ux = (a2 * (by - cy) + b2 * (cy - ay) + c2 * (ay - by)) / d
    uy = (a2 * (cx - bx) + b2 * (ax - cx) + c2 * (bx - ax)) / d
    R = math.hypot(ax - ux, ay - uy)
    return np.array([ux + R * math.cos(2.0), uy + R * math.sin(2.0), 0.3])


@pytest.mark.parametrize(("P", "pose", "ranges", "code"), [
    (np.array([[1.0, 1.0], [1.0, 1.0], [1.0, 1.0]]), np.array([0.5, 0.5, 0.5]), True,
     "coincident"),
    (np.array([[1.0, 1.0], [1.0, 1.0], [1.0, 1.0]]), np.array([0.5, 0.5, 0.5]), False,
     "coincident"),
    (np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0]]), np.array([-2.0, 0.0, 0.2]), False,
     "collinear"),
    (SPREAD[:3], _danger_pose(SPREAD[:3]), False, "danger_circle"),
])
def test_degenerate_scenes_agree_on_both_paths(P: np.ndarray, pose: np.ndarray,
                                                ranges: bool, code: str) -> None:
    """Degenerate scenes are rejected alike, with the same explanation, on both paths."""
    cfg = LandmarksConfig()
    hs = math.radians(3.0)
    b, r = seen(pose, P)
    obs = _obs_arrays(b, r if ranges else None, True)
    one = _solve_single(P, obs, cfg, None, hs)
    ref = _single_batched(P, obs, cfg, None, hs)
    assert one.regular == ref.regular
    assert not (one.regular and one.gdop <= cfg.max_gdop)
    assert not (ref.regular and ref.gdop <= cfg.max_gdop)
    assert np.all(np.isfinite(one.x))
    assert _classify(P, one.x, obs, None, cfg)[0] == code
    assert _classify(P, ref.x, obs, None, cfg)[0] == code
    fix = solve(P, b, r if ranges else None, config=cfg)
    assert not fix.ok
    assert fix.degenerate == code

# --------------------------------------------------------------------------- association


def prior_at(pose: Pose, sigma_xy: float = 0.2, sigma_th: float = 0.1) -> Estimate:
    return Estimate(0.0, pose, np.diag([sigma_xy**2, sigma_xy**2, sigma_th**2]))


def test_association_by_id() -> None:
    true = Pose(1.0, 0.5, 0.3)
    obs = observe(true, ["goal_blue_left", "goal_yellow_right"])
    a = associate(obs, FIELD, prior_at(Pose(-2.0, -1.0, 2.0)))  # a bad prior: ids win
    assert [FIELD.landmarks[j].id for j in a.lm_index] == ["goal_blue_left", "goal_yellow_right"]
    assert a.unmatched == 0
    assert not a.ambiguous


def test_unknown_id_is_unmatched() -> None:
    obs = [LandmarkObservation("goal_post", 0.1, 2.0, id="goal_green")]
    a = associate(obs, FIELD, prior_at(Pose(0.0, 0.0, 0.0)))
    assert a.unmatched == 1
    assert len(a.obs_index) == 0


def test_association_by_kind_and_colour_needs_the_prior() -> None:
    true = Pose(2.0, 0.2, 0.1)
    obs = observe(true, ["goal_yellow_left", "goal_yellow_right"], with_id=False)
    a = associate(obs, FIELD, prior_at(Pose(2.1, 0.1, 0.12)))
    assert [FIELD.landmarks[j].id for j in a.lm_index[np.argsort(a.obs_index)]] == [
        "goal_yellow_left", "goal_yellow_right"]
    assert not a.ambiguous


def test_association_by_nearest_prediction_corners() -> None:
    true = Pose(3.0, 0.0, 0.0)
    obs = observe(true, ["corner_ne", "corner_se"], with_id=False)
    a = associate(obs, FIELD, prior_at(Pose(3.05, 0.05, 0.02)))
    got = {int(i): FIELD.landmarks[j].id for i, j in zip(a.obs_index, a.lm_index, strict=True)}
    assert got == {0: "corner_ne", 1: "corner_se"}


def test_association_ambiguous_under_a_vague_prior() -> None:
    true = Pose(3.0, 0.0, 0.0)
    obs = observe(true, ["corner_ne"], with_id=False)
    a = associate(obs, FIELD, prior_at(Pose(0.0, 0.0, 0.0), sigma_xy=5.0, sigma_th=3.0))
    assert a.ambiguous


def test_track_mode_report() -> None:
    true = Pose(2.0, 0.5, 0.2)
    loc = LandmarksLocalizer("landmarks", LandmarksConfig(), FIELD)
    obs = observe(true, ["goal_yellow_left", "goal_yellow_right", "corner_ne"], with_id=False)
    prior = prior_at(Pose(2.1, 0.45, 0.22))
    r = loc.estimate(obs, 1.0, "track", prior)
    assert r.status is ReportStatus.POSE
    assert r.pose is not None
    np.testing.assert_allclose(r.pose.to_array(), true.to_array(), atol=1e-6)
    assert r.quality["used"] == 3
    assert r.quality["count"] == 3
    assert r.quality["ranged"] == 3
    assert r.quality["correction_m"] == pytest.approx(math.hypot(0.1, 0.05), abs=1e-6)
    assert r.constraint is not None
    assert r.constraint.angular.tolist() == [False, False, True]


def test_track_mode_drops_an_outlier() -> None:
    true = Pose(2.0, 0.5, 0.2)
    loc = LandmarksLocalizer("landmarks", LandmarksConfig(), FIELD)
    obs = observe(true, ["goal_yellow_left", "goal_yellow_right", "corner_ne", "corner_se"])
    bad = obs[3]
    obs[3] = LandmarkObservation(bad.kind, bad.bearing + 0.6, bad.range, bad.id)
    r = loc.estimate(obs, 1.0, "track", prior_at(Pose(2.0, 0.5, 0.2)))
    assert r.status is ReportStatus.POSE
    assert r.pose is not None
    np.testing.assert_allclose(r.pose.to_array(), true.to_array(), atol=1e-6)
    assert r.quality["used"] == 3
    assert r.quality["unmatched"] == 1


def test_update_reads_records_and_moves_to_the_cycle() -> None:
    true_at_obs = Pose(2.0, 0.5, 0.2)
    motion = np.array([0.1, 0.0, 0.05])  # base(t_obs)_T_base(cycle)
    obs = tuple(observe(true_at_obs, ["goal_yellow_left", "goal_yellow_right"]))
    cycle = Cycle(1.0, OdometryRecord(1.0, Pose(0, 0, 0)), (LandmarksRecord(0.9, obs),))
    loc = LandmarksLocalizer("lm", LandmarksConfig(), FIELD)
    prior = prior_at(Pose.from_array(compose(true_at_obs.to_array(), motion)))
    r = loc.update(LocalizerInput(cycle, prior, "track", lambda t: motion))
    assert r.status is ReportStatus.POSE
    assert r.pose is not None
    assert r.t == 1.0
    np.testing.assert_allclose(r.pose.to_array(), compose(true_at_obs.to_array(), motion),
                               atol=1e-6)


def test_no_records_and_no_landmarks() -> None:
    loc = LandmarksLocalizer("lm", LandmarksConfig(), FIELD)
    cycle = Cycle(1.0, OdometryRecord(1.0, Pose(0, 0, 0)))
    prior = prior_at(Pose(0, 0, 0))
    r = loc.update(LocalizerInput(cycle, prior, "track", lambda t: np.zeros(3)))
    assert r.status is ReportStatus.NONE
    assert r.reason == "no landmarks record this cycle"
    empty = LandmarksLocalizer("lm", LandmarksConfig(), FieldMap("none", FIELD.segments))
    r = empty.estimate(observe(Pose(0, 0, 0), ["corner_ne"]), 0.0, "track", prior)
    assert r.reason == "the map has no landmarks"
    r = loc.estimate(observe(Pose(0, 0, 0), ["corner_ne"]), 0.0, "track", prior)
    assert r.status is ReportStatus.NONE
    assert r.quality["degenerate"] == "too_few"


# --------------------------------------------------------------------------- global mode


def test_global_with_colours_is_unique() -> None:
    # both posts of each colour: the swapped pairs do not fit (with one blue post only,
    # the other blue post fits at chi2 3.8: not separable under the noise model)
    true = Pose(2.5, 0.8, 0.3)
    obs = observe(true, ["goal_yellow_left", "goal_yellow_right", "goal_blue_left",
                         "goal_blue_right"], with_id=False)
    loc = LandmarksLocalizer("lm", LandmarksConfig(), FIELD)
    r = loc.estimate(obs, 0.0, "global")
    assert r.status is ReportStatus.POSE
    assert r.pose is not None
    np.testing.assert_allclose(r.pose.to_array(), true.to_array(), atol=1e-6)
    assert r.quality["ambiguous"] is False
    assert r.quality["hypotheses"] == 4
    assert r.candidates[0][0] == r.pose


def test_global_corners_are_ambiguous_by_symmetry() -> None:
    true = Pose(2.0, 0.5, 0.3)
    obs = observe(true, ["corner_ne", "corner_se", "corner_nw"], with_id=False)
    loc = LandmarksLocalizer("lm", LandmarksConfig(), FIELD)
    r = loc.estimate(obs, 0.0, "global")
    assert r.status is ReportStatus.POSE
    assert r.quality["ambiguous"] is True
    assert r.quality["hypotheses"] == 24
    poses = [c.to_array() for c, _ in r.candidates]
    assert any(np.allclose(p, true.to_array(), atol=1e-6) for p in poses)
    # the field's point symmetry: (-x, -y, theta + pi) fits as well
    mirror = np.array([-2.0, -0.5, 0.3 - math.pi])
    assert any(np.allclose(p[:2], mirror[:2], atol=1e-6) for p in poses)
    scores = [s for _, s in r.candidates]
    assert scores == sorted(scores, reverse=True)


def test_global_compass_breaks_the_symmetry() -> None:
    true = Pose(2.0, 0.5, 0.3)
    obs = observe(true, ["corner_ne", "corner_se", "corner_nw"], with_id=False)
    records: list[Record] = [LandmarksRecord(0.0, tuple(obs)), CompassRecord(0.0, 0.3)]
    r = locate_from_snapshot(FIELD, records)
    assert r.status is ReportStatus.POSE
    assert r.pose is not None
    np.testing.assert_allclose(r.pose.to_array(), true.to_array(), atol=1e-6)
    assert r.quality["ambiguous"] is False


def test_locate_with_guess_and_bearings_only() -> None:
    true = Pose(2.0, 0.5, 0.3)
    obs = observe(true, ["goal_yellow_left", "goal_yellow_right", "corner_ne"], ranges=False)
    r = locate_from_snapshot(FIELD, [LandmarksRecord(0.0, tuple(obs))],
                             guess=prior_at(Pose(2.2, 0.4, 0.35)))
    assert r.status is ReportStatus.POSE
    assert r.pose is not None
    np.testing.assert_allclose(r.pose.to_array(), true.to_array(), atol=1e-6)
    assert len(r.candidates) == 1
    assert r.candidates[0][0] == r.pose


def test_locate_without_landmarks() -> None:
    r = locate_from_snapshot(FIELD, [CompassRecord(0.0, 0.3)])
    assert r.status is ReportStatus.NONE
    assert r.reason == "no landmark observation this cycle"


# --------------------------------------------------------------------------- association traps


def test_global_mirror_of_a_goal_is_outside_the_field() -> None:
    # the two yellow posts swapped fit exactly as well: the pose turned by 180 degrees
    # about the goal's centre, 0.6 m behind the goal line (inside field_margin_m); only
    # the prior that the robot is on the field tells them apart
    true = Pose(3.9, 0.3, 2.5)
    obs = observe(true, ["goal_yellow_left", "goal_yellow_right"], with_id=False)
    r = LandmarksLocalizer("lm", LandmarksConfig(), FIELD).estimate(obs, 0.0, "global")
    assert r.status is ReportStatus.POSE
    assert r.pose is not None
    np.testing.assert_allclose(r.pose.to_array(), true.to_array(), atol=1e-6)
    assert r.quality["ambiguous"] is False
    assert r.quality["hypotheses"] == 2
    mirror = [c for c, _ in r.candidates[1:]]
    assert len(mirror) == 1
    np.testing.assert_allclose([mirror[0].x, mirror[0].y], [5.1, -0.3], atol=1e-6)
    assert r.candidates[1][1] < 1e-6 * r.candidates[0][1]


def test_global_one_post_of_each_colour_is_ambiguous() -> None:
    # near the centre line, one yellow and one blue post: each of the four assignments
    # fits (the posts are 9.0 or 9.2 m apart, the ranges 8 % of 4.5 m): not a fix
    true = Pose(0.3, 0.2, 1.2)
    obs = observe(true, ["goal_yellow_left", "goal_blue_right"], with_id=False)
    r = LandmarksLocalizer("lm", LandmarksConfig(), FIELD).estimate(obs, 0.0, "global")
    assert r.status is ReportStatus.POSE
    assert r.quality["ambiguous"] is True
    assert r.quality["hypotheses"] == 4
    poses = [c.to_array() for c, _ in r.candidates]
    assert any(np.allclose(p, true.to_array(), atol=1e-6) for p in poses)


def test_global_runner_up_inside_the_separation_is_ambiguous() -> None:
    # two yellow posts and one blue: the other blue post fits at chi2 3.8 (3 degrees of
    # freedom), far less than the chi-square quantile that separates two assignments
    true = Pose(2.5, 0.8, 0.3)
    obs = observe(true, ["goal_yellow_left", "goal_yellow_right", "goal_blue_left"],
                  with_id=False)
    r = LandmarksLocalizer("lm", LandmarksConfig(), FIELD).estimate(obs, 0.0, "global")
    assert r.status is ReportStatus.POSE
    assert r.pose is not None
    np.testing.assert_allclose(r.pose.to_array(), true.to_array(), atol=1e-6)
    assert r.quality["ambiguous"] is True
    assert len(r.candidates) == 2
    assert r.candidates[1][1] < 0.5 * r.candidates[0][1]  # a ratio of 0.5 would pick


def test_separation_ratio_is_the_chi_square_quantile() -> None:
    # the 1-dof chi-square quantile is the square of the normal one at (1 + p) / 2
    for p in (0.99, 0.999):
        q = NormalDist().inv_cdf(0.5 + p / 2) ** 2
        assert separation_ratio(LandmarksConfig(gate_probability=p)) == pytest.approx(
            math.exp(-q / 2), rel=1e-9)
    assert separation_ratio(LandmarksConfig(ambiguity_ratio=0.3)) == 0.3


def test_global_chi_square_gate_follows_the_noise_model() -> None:
    # two yellow posts, one range 30 % long: chi2 of the true (and of the mirror)
    # assignment c with 1 degree of freedom; the gate at probability p passes it when
    # c <= the p quantile, i.e. when p >= P(chi2_1 <= c) = erf(sqrt(c / 2))
    true = Pose(3.0, 0.5, 0.2)
    obs = observe(true, ["goal_yellow_left", "goal_yellow_right"], with_id=False)
    obs[1] = LandmarkObservation("goal_post", obs[1].bearing, (obs[1].range or 0.0) * 1.3,
                                 None, "yellow")
    P = np.array([[4.5, 1.0], [4.5, -1.0]])
    c = solve(P, np.array([o.bearing for o in obs]), np.array([o.range for o in obs])).chi2
    level = math.erf(math.sqrt(c / 2))
    assert 0.9 < level < 0.999  # between the two gates below
    loc = LandmarksLocalizer("lm", LandmarksConfig(gate_probability=level + 1e-4), FIELD)
    assert loc.estimate(obs, 0.0, "global").status is ReportStatus.POSE
    loc = LandmarksLocalizer("lm", LandmarksConfig(gate_probability=level - 1e-4), FIELD)
    r = loc.estimate(obs, 0.0, "global")
    assert r.status is ReportStatus.NONE
    assert "chi-square gate" in r.reason


def test_global_leaves_out_a_bad_range() -> None:
    # four posts, one range 60 % long: no assignment of all four passes the gate; the
    # other three fit exactly
    true = Pose(1.0, -0.5, 0.4)
    obs = observe(true, ["goal_yellow_left", "goal_yellow_right", "goal_blue_left",
                         "goal_blue_right"], with_id=False)
    obs[3] = LandmarkObservation("goal_post", obs[3].bearing, (obs[3].range or 0.0) * 1.6,
                                 None, "blue")
    r = LandmarksLocalizer("lm", LandmarksConfig(), FIELD).estimate(obs, 0.0, "global")
    assert r.status is ReportStatus.POSE
    assert r.pose is not None
    np.testing.assert_allclose(r.pose.to_array(), true.to_array(), atol=1e-6)
    assert r.quality["used"] == 3
    assert r.quality["unmatched"] == 1


def test_global_with_ids_keeps_the_plain_fit() -> None:
    # identified posts: one assignment, nothing to choose; the fit of the four
    # observations of the scene above (chi2 21.0, above the gate's 20.5 at 5 degrees of
    # freedom, below max_residual's 45) is reported as the triangulation gives it
    true = Pose(1.0, -0.5, 0.4)
    ids = ["goal_yellow_left", "goal_yellow_right", "goal_blue_left", "goal_blue_right"]
    obs = observe(true, ids)
    obs[3] = LandmarkObservation("goal_post", obs[3].bearing, (obs[3].range or 0.0) * 1.6,
                                 "goal_blue_right", "blue")
    r = LandmarksLocalizer("lm", LandmarksConfig(), FIELD).estimate(obs, 0.0, "global")
    assert r.status is ReportStatus.POSE
    assert r.quality["hypotheses"] == 1
    assert r.quality["used"] == 4
    P = np.array([lm.position for lm in FIELD.landmarks[:4]])
    fix = solve(P, np.array([o.bearing for o in obs]), np.array([o.range for o in obs]))
    assert fix.chi2 > 20.6
    assert r.pose is not None
    np.testing.assert_allclose(r.pose.to_array(), fix.pose, atol=1e-9)


@given(st.integers(1, 30), st.floats(0.01, 0.99999), st.floats(0.0, 200.0))
@settings(max_examples=100, deadline=None)
def test_chi_square_gate_and_tail_match_scipy(dof: int, p: float, x: float) -> None:
    assert chi2_gate(p, dof) == pytest.approx(float(chi2_dist.ppf(p, dof)), rel=1e-9)
    assert chi2_sf(x, dof) == pytest.approx(float(chi2_dist.sf(x, dof)), rel=1e-9, abs=1e-300)


@pytest.mark.parametrize("color", [True, False])
def test_track_mode_says_when_posts_of_a_colour_fit_nothing_at_the_prior(color: bool) -> None:
    """Yellow posts seen 1.8 m away where the prior, 6 m off along the field, puts none:
    the data contradict the prior (``MatchEvidence.inconsistent``, which the engine counts
    towards being lost); anonymous posts fit too many places to say so."""
    true, prior = Pose(3.0, 0.0, 0.0), Pose(-3.0, 0.0, 0.0)
    obs = observe(true, ["goal_yellow_left", "goal_yellow_right"], with_id=False, color=color)
    loc = LandmarksLocalizer("landmarks", LandmarksConfig(), FIELD)
    r = loc.estimate(obs, 1.0, "track", prior_at(prior))
    assert r.status is ReportStatus.NONE
    if color:
        assert r.evidence is not None
        assert r.evidence.inconsistent
        assert (r.evidence.found, r.evidence.matched) == (2, 0)
        assert r.reason == "2 landmarks of a colour or id seen where the prior puts none of them"
    else:
        assert r.evidence is None
    at_truth = loc.estimate(obs, 1.0, "track", prior_at(true))
    assert at_truth.status is ReportStatus.POSE
    assert at_truth.evidence is None


def test_a_colour_the_map_has_nowhere_says_nothing_of_the_prior() -> None:
    true, prior = Pose(3.0, 0.0, 0.0), Pose(-3.0, 0.0, 0.0)
    obs = [LandmarkObservation(o.kind, o.bearing, o.range, None, "orange")
           for o in observe(true, ["goal_yellow_left", "goal_yellow_right"], with_id=False)]
    loc = LandmarksLocalizer("landmarks", LandmarksConfig(), FIELD)
    r = loc.estimate(obs, 1.0, "track", prior_at(prior))
    assert r.status is ReportStatus.NONE
    assert r.evidence is None
    assert r.reason == "no observation matches a map landmark"
