"""The frame's shared range scale solved with the pose (``range_scale: joint``): where the
lines constrain it the pose is freed of it, where they do not (a corner) the fix's
covariance keeps the shared scale's widening (docs/hough.md, "Noise from the data",
point 5)."""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from paths import MAPS
from scenes import corridor

from fusion.maps import load_map
from fusion.sim.hough_scans import simulate_scan
from fusion.types import FieldMap, Segment
from localizers.hough import HoughConfig, HoughLocalizer
from localizers.hough.tracking import Displacement, ScaleFit

PRIOR_COV = np.diag([0.05**2, 0.05**2, math.radians(2.0) ** 2])
# free places of the office map (configs/maps/office.yaml), whose walls run in four
# directions (0, 90, 30 and 135 degrees)
PLACES = [(3.0, 2.8), (7.0, 2.0), (7.5, 6.5), (2.5, 6.0), (12.0, 3.0), (11.0, 1.5)]
K = 0.05  # the shared scale's prior standard deviation


@pytest.fixture(scope="module")
def office() -> FieldMap:
    return load_map(MAPS / "office.yaml")


Mode = Literal["marginal", "joint"]


def _fix(fm: FieldMap, mode: Mode, true: np.ndarray, scale: float, seed: int,
         sigma: float = 0.01, cap: float = 1e12) -> Displacement:
    """The line match of a 360-degree laser scan taken at ``true`` whose every range is
    ``1 + scale`` times the true one, from a prior a few centimetres off (``cap`` the
    bound of the scale's information from the lines, in units of the prior's; the
    default as good as none)."""
    cfg = HoughConfig(range_sigma_rel=K, range_noise="fixed", range_scale=mode,
                      range_scale_info_cap=cap)
    loc = HoughLocalizer("hough", cfg, fm)
    pts = simulate_scan(loc.ref, true, np.random.default_rng(seed), 360, sigma, 0.0, 0.0,
                        laser=True) * (1.0 + scale)
    disp = loc._track_lines(pts, true + np.array([0.03, -0.02, 0.01]), PRIOR_COV, 0.0,
                            0.0).displacement
    assert disp is not None
    return disp


def _error(disp: Displacement, true: np.ndarray) -> float:
    return float(np.hypot(*(disp.pose[:2] - true[:2])))


@pytest.mark.parametrize("i", range(len(PLACES)))
def test_a_scaled_frame_with_several_line_directions_gives_the_pose_and_the_scale(
        office: FieldMap, i: int) -> None:
    """Every range 5 % too long, walls in three or more directions in view: the pose-only
    fix is decimetres off, the joint one within a centimetre, with the scale (shrunk a
    little towards its prior's 0)."""
    true = np.array([*PLACES[i], 0.3 + i])
    alone = _fix(office, "marginal", true, 0.05, i)
    joint = _fix(office, "joint", true, 0.05, i)
    assert alone.full
    assert joint.full
    assert _error(alone, true) > 0.05
    assert _error(joint, true) < 0.01
    assert _error(joint, true) < 0.1 * _error(alone, true)
    assert abs(math.remainder(float(joint.pose[2] - true[2]), math.tau)) < math.radians(0.3)
    fit = joint.scale_fit
    assert 0.04 < fit.estimate < 0.052
    # the lines constrain it: its variance far below its prior's, and the pose's
    # covariance the joint solve's marginal (smaller than with the scale's full prior)
    assert fit.info > 20.0 / K**2
    assert fit.variance == pytest.approx(1.0 / (1.0 / K**2 + fit.info), rel=1e-9)
    assert np.trace(joint.cov[:2, :2]) < 0.1 * np.trace(alone.cov[:2, :2])
    assert alone.scale_fit == ScaleFit(0.0, K**2, 0.0)


@settings(max_examples=15, deadline=None)
@given(st.floats(-0.04, 0.04), st.integers(0, len(PLACES) - 1))
def test_the_joint_fix_follows_any_scale(scale: float, i: int) -> None:
    """Any frame scale within +-4 % (larger ones move the far walls out of the matching's
    gates): the joint fix's scale follows it (shrunk towards 0 by at most a few percent) and
    its position stays within 1.5 cm."""
    fm = load_map(MAPS / "office.yaml")
    true = np.array([*PLACES[i], 1.0 - 0.7 * i])
    joint = _fix(fm, "joint", true, scale, 100 + i, sigma=0.005)
    assert joint.full
    assert abs(joint.scale_fit.estimate - scale) <= 0.1 * abs(scale) + 0.003
    assert _error(joint, true) < 0.015


def _corner() -> FieldMap:
    """Two walls meeting at a right angle: the position and the scale of every range
    cannot be told apart (a scale moves the robot towards the corner)."""
    s = [Segment("a", "wall", (0.0, 0.0), (6.0, 0.0)),
         Segment("b", "wall", (0.0, 0.0), (0.0, 6.0))]
    return FieldMap("corner", tuple(s))


def test_the_information_cap_bounds_the_covariance_not_the_estimate(office: FieldMap) -> None:
    """With the scale's information from the lines bounded at 3 times its prior's, the
    same frame gives the same pose and scale, and the scale's variance is ``k^2 / 4``:
    the covariance wider than the unbounded joint fix's, narrower than the pose-only's."""
    true = np.array([*PLACES[1], 1.3])
    free = _fix(office, "joint", true, 0.05, 1)
    capped = _fix(office, "joint", true, 0.05, 1, cap=3.0)
    alone = _fix(office, "marginal", true, 0.05, 1)
    assert np.allclose(capped.pose, free.pose, rtol=0.0, atol=1e-9)
    assert capped.scale_fit.estimate == pytest.approx(free.scale_fit.estimate, rel=1e-9)
    assert capped.scale_fit.info == pytest.approx(3.0 / K**2, rel=1e-9)
    assert capped.scale_fit.variance == pytest.approx(K**2 / 4.0, rel=1e-9)
    tr = [float(np.trace(d.cov[:2, :2])) for d in (free, capped, alone)]
    assert tr[0] < tr[1] < tr[2]


def test_a_corner_keeps_the_shared_scale_widening() -> None:
    """A corner of two walls (the scale unseparable from the position): the joint fix
    takes no information on the scale from its lines, and its covariance along the
    direction a scale moves the fix is at least the ``k^2 v v^T`` widening (``v`` from the
    pose-only fix), as wide as the pose-only fix's."""
    fm = _corner()
    true = np.array([2.0, 1.5, 0.8])
    alone = _fix(fm, "marginal", true, 0.03, 7)
    joint = _fix(fm, "joint", true, 0.03, 7)
    assert alone.full
    assert joint.full
    v = alone.scale / K  # the change of the fix per unit scale
    u = v / np.linalg.norm(v)
    assert float(u @ joint.cov @ u) >= K**2 * float(v @ v)
    assert float(u @ joint.cov @ u) >= 0.999 * float(u @ alone.cov @ u)
    assert joint.scale_fit.info * K**2 < 1e-3
    assert joint.scale_fit.variance == pytest.approx(K**2, rel=1e-3)


def test_parallel_lines_at_different_distances_give_the_scale_of_a_partial_fix() -> None:
    """A corridor off its middle (walls 0.4 and 1.6 m away): a partial fix, whose
    position along the walls' normal the joint solve frees of a 5 % scale (the two walls
    move by different amounts) where the pose-only one is several centimetres off."""
    fm = corridor()
    true = np.array([2.0, 0.6, 0.2])
    alone = _fix(fm, "marginal", true, 0.05, 3)
    joint = _fix(fm, "joint", true, 0.05, 3)
    assert not alone.full
    assert not joint.full
    assert abs(alone.pose[1] - true[1]) > 0.02
    assert abs(joint.pose[1] - true[1]) < 0.005
    assert 0.04 < joint.scale_fit.estimate < 0.052


def test_the_residual_factor_divides_the_scales_information_too() -> None:
    """A joint fix's residual factor ``f`` scales the lines' own part by ``f`` and takes
    the scale's variance from ``1 / (prior + info)`` to ``1 / (prior + info / f)``: the
    covariance is ``f P + v v^T / (1 / k^2 + info / f)``."""
    P = np.array([[4e-5, 1e-6, 2e-7], [1e-6, 3e-5, -1e-7], [2e-7, -1e-7, 1e-6]])
    v = np.array([0.8, -0.3, 0.01])  # the change of the pose per unit scale
    info = 3.0 / K**2
    var_s = 1.0 / (1.0 / K**2 + info)
    scale = math.sqrt(var_s) * v
    cov = P + np.outer(scale, scale)
    disp = Displacement(np.zeros(3), cov, np.eye(3), np.zeros(3), cov, True, np.zeros(2),
                        0.0, np.zeros(3), scale, ScaleFit(0.01, var_s, info))
    f = 4.0
    c4, r4 = disp.residual_scaled(f)
    want = f * P + np.outer(v, v) / (1.0 / K**2 + info / f)
    assert np.allclose(c4, want, rtol=1e-9, atol=1e-15)
    assert np.allclose(r4, want, rtol=1e-9, atol=1e-15)
    c1, _ = disp.residual_scaled(1.0)
    assert np.allclose(c1, cov, rtol=1e-12, atol=0.0)


def test_the_learned_scale_counts_what_the_joint_fix_took_out(office: FieldMap) -> None:
    """Every frame 3 % too long: the joint fix takes most of it out of its points before
    the noise step's scale fit, and the shared scale learned is still about 3 % (as with
    the pose-only fix), not what is left of it."""
    learned = []
    for mode in ("marginal", "joint"):
        cfg = HoughConfig(range_sigma_rel=0.01, range_scale=mode)
        loc = HoughLocalizer("hough", cfg, office)
        rng = np.random.default_rng(5)
        for i in range(40):
            x, y = PLACES[i % len(PLACES)]
            true = np.array([x, y, rng.uniform(-math.pi, math.pi)])
            pts = simulate_scan(loc.ref, true, rng, 360, 0.01, 0.0, 0.0, laser=True) * 1.03
            loc.track(pts, true + rng.normal(0.0, [0.02, 0.02, 0.01]), PRIOR_COV, 0.0)
        learned.append(loc.noise.rel)
    alone, joint = learned
    assert 0.025 < alone < 0.04
    assert joint == pytest.approx(alone, abs=0.005)


def test_a_tracking_report_carries_the_frames_scale(office: FieldMap) -> None:
    """The frame's solved scale and its standard deviation are quality figures of a
    tracking report (the trace's and the rules' ``hough.range_scale``): a frame 4 % long
    reads about 0.04, its deviation the prior's narrowed by the information cap (the lines
    constrain it more); a global candidate's solve has no scale."""
    cfg = HoughConfig(range_sigma_rel=K, range_noise="fixed", range_scale="joint")
    loc = HoughLocalizer("hough", cfg, office)
    true = np.array([*PLACES[0], 0.3])
    pts = simulate_scan(loc.ref, true, np.random.default_rng(5), 360, 0.005, 0.0, 0.0,
                        laser=True) * 1.04
    rep = loc.track(pts, true + np.array([0.03, -0.02, 0.01]), PRIOR_COV, 0.0)
    s, sd = rep.quality["range_scale"], rep.quality["range_scale_sd"]
    assert isinstance(s, float)
    assert isinstance(sd, float)
    assert 0.03 < s < 0.045
    assert sd == pytest.approx(K / math.sqrt(1.0 + cfg.range_scale_info_cap), rel=1e-6)
    glob = loc.search(pts, 0.0)
    assert glob.pose is not None
    assert "range_scale" not in glob.quality
