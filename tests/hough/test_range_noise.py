"""The range noise learned from the data (localizers/hough/noise.py) and its use by the
Hough localizer: the fix's covariance scaled by its residuals, the shared scale learned."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from paths import MAPS

from fusion.maps import load_map
from fusion.sim.hough_scans import simulate_scan
from fusion.types import ReportStatus
from localizers.hough import HoughConfig, HoughLocalizer
from localizers.hough.noise import RangeNoise, RangeNoiseParams, frame_scale

PRIOR_COV = np.diag([0.05**2, 0.05**2, math.radians(2.0) ** 2])
# free places of the office map (configs/maps/office.yaml), headings drawn per scan
PLACES = [(3.0, 2.8), (7.0, 2.0), (7.5, 6.5), (2.5, 6.0), (12.0, 3.0), (11.0, 1.5)]


def _residuals(rng: np.random.Generator, n: int,
               sigma: float | Callable[[np.ndarray], Any]) -> tuple[np.ndarray, np.ndarray]:
    r = rng.uniform(0.3, 8.0, n)
    s = np.asarray(sigma(r)) if callable(sigma) else np.full(n, float(sigma))
    d = rng.normal(0.0, 1.0, n) * s
    out = rng.random(n) < 0.1  # clutter in front of the walls
    d[out] = rng.uniform(-0.3, 0.3, int(np.count_nonzero(out)))
    return r, d


def test_constant_noise_is_learned_as_constant() -> None:
    """A laser's 1-cm noise at every range, with 10 % clutter: each bin near 1 cm, no
    growth with range."""
    rng = np.random.default_rng(1)
    model = RangeNoise(RangeNoiseParams())
    for _ in range(60):
        model.observe(*_residuals(rng, 200, 0.01))
    s = model.state()
    assert s.fixes == 60
    assert np.all(np.abs(s.sigma_m - 0.01) < 0.0025)
    assert abs(s.constant_m - 0.01) < 0.0025
    assert s.growth < 0.001


def test_growing_noise_is_learned_as_growth() -> None:
    """A ground projection's noise growing with range: the fitted growth is near the
    true one, the constant part near its floor."""
    rng = np.random.default_rng(2)
    model = RangeNoise(RangeNoiseParams())
    for _ in range(60):
        model.observe(*_residuals(rng, 200, lambda r: np.hypot(0.004, 0.02 * r)))
    s = model.state()
    assert abs(s.growth - 0.02) < 0.005
    assert s.constant_m < 0.01
    # the model's spread at a range follows the truth
    assert np.allclose(model.sigma(np.array([1.0, 6.0])), np.hypot(0.004, [0.02, 0.12]),
                       rtol=0.3)


def test_shared_scale_spread_less_its_estimation_noise() -> None:
    """The shared scale is the spread of the frames' best scales less the variance each
    carries: 3 % of spread gives about 0.03; estimation noise alone about 0."""
    rng = np.random.default_rng(3)
    v = 0.01**2
    shared = RangeNoise(RangeNoiseParams(prior_rel=0.0))
    noise_only = RangeNoise(RangeNoiseParams(prior_rel=0.05))
    for _ in range(400):
        shared.observe_scale(float(rng.normal(0, 0.03) + rng.normal(0, 0.01)), v)
        noise_only.observe_scale(float(rng.normal(0, 0.01)), v)
    assert abs(shared.rel - 0.03) < 0.008
    assert noise_only.rel < 0.006  # the prior of 0.05 is outweighed by the data


def test_frames_that_cannot_tell_their_scale_do_not_cancel_it() -> None:
    """A corner's frame hardly tells its scale from the pose (``var(s)`` of order 1, the
    fit's ``s`` near -1): three of them say little of ``k`` and leave a camera's learned
    scale error of several per cent nearly as it was, instead of wiping the window's
    estimate out (``k`` at 0, which made ``refine: auto`` refine a camera's frames)."""
    rng = np.random.default_rng(5)
    v = 0.005**2
    model = RangeNoise(RangeNoiseParams(prior_rel=0.03))
    for _ in range(200):
        model.observe_scale(float(rng.normal(0, 0.08)), v)
    learned = model.rel
    assert learned > 0.05
    for _ in range(3):
        model.observe_scale(-1.0, 1.5)
    assert model.rel > 0.8 * learned


def test_prior_before_data_and_after_reset() -> None:
    model = RangeNoise(RangeNoiseParams(prior_rel=0.03, max_rel=0.1))
    assert model.rel == 0.03
    assert math.isnan(model.state().constant_m)
    for _ in range(50):
        model.observe_scale(0.0, 1e-6)
    assert model.rel < 0.01
    model.reset()
    assert model.rel == 0.03
    assert model.state().fixes == 0


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(-10.0, 10.0), st.floats(0.0, 1.0)), min_size=1,
                max_size=40))
def test_learned_scale_is_bounded(fits: list[tuple[float, float]]) -> None:
    """Whatever the fixes say (wild scales, huge variances), the learned scale stays in
    ``[0, max_rel]`` and finite."""
    model = RangeNoise(RangeNoiseParams(prior_rel=0.03, max_rel=0.1))
    for s, v in fits:
        model.observe_scale(s, v)
        assert 0.0 <= model.rel <= 0.1


def _bins_fit(count: np.ndarray, var: np.ndarray, r2: np.ndarray, window: int,
              floor: float) -> tuple[float, float, float]:
    """The model's fit as weighted least squares on arrays (``np.linalg.lstsq`` on the
    rows ``sqrt(q) [1, r^2]``): the constant part, the growth, and how far the
    unconstrained growth is from the bound at zero (its share of the variance at the
    largest range; infinite when no fit with growth is made)."""
    have = count > 0
    w = np.minimum(count[have], window).astype(np.float64)
    v, r = var[have], r2[have]
    mean = float(np.average(v, weights=w))
    a, k2 = mean, 0.0
    margin = math.inf
    if len(v) >= 2 and np.ptp(r) > 0.0:
        sq = np.sqrt(w) / v
        (a, k2), *_ = np.linalg.lstsq(np.stack([sq, sq * r], axis=1), sq * v, rcond=None)
        margin = abs(float(k2)) * float(np.max(r)) / mean
        if k2 < 0.0:
            a, k2 = mean, 0.0
        elif a < floor**2:
            k2, a = float(np.sum(w * v * r) / np.sum(w * r * r)), floor**2
    return math.sqrt(max(a, floor**2)), math.sqrt(k2), margin


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 300), st.floats(4e-6, 0.0225),
                          st.floats(0.01, 50.0)), min_size=6, max_size=6),
       st.booleans())
def test_the_fit_is_the_weighted_least_squares_of_the_bins(
        bins: list[tuple[int, float, float]], same_range: bool) -> None:
    """The bins' fit (plain floats) is the weighted least squares of ``var = a + b^2
    r^2`` with its two bounds (no negative growth; a constant part below the floor is
    the floor), as numpy's solver gives it: whatever the counts, variances and ranges
    (one range for every bin: all of it constant)."""
    model = RangeNoise(RangeNoiseParams())
    count = np.array([b[0] for b in bins], dtype=np.int64)
    if not count.any():
        count[0] = 1
    var = np.array([b[1] for b in bins])
    r2 = np.full(6, 9.0) if same_range else np.sort([b[2] ** 2 for b in bins])
    model._count, model._var, model._range = count, var, r2
    model._fit()
    p = model.params
    constant, growth, margin = _bins_fit(count, var, r2, p.window, p.floor_m)
    # a growth within rounding of zero takes either branch (the fits on the two sides of
    # the bound weigh the bins differently): which one is the rounding's, not the fit's
    assume(margin > 1e-9)
    assert model.constant_m == pytest.approx(constant, rel=1e-6, abs=1e-12)
    assert model.growth == pytest.approx(growth, rel=1e-5, abs=1e-9)


def _room_points(rng: np.random.Generator, scale: float,
                 clutter: float = 0.0) -> tuple[np.ndarray, ...]:
    """Points on the four walls of a 6 x 4 m room seen from (1, 0.5, 0.3), every range
    times ``1 + scale``: the Jacobians, levers and residuals at the true pose."""
    pose = np.array([1.0, 0.5, 0.3])
    walls = [((-3, -2), (3, -2)), ((3, -2), (3, 2)), ((3, 2), (-3, 2)), ((-3, 2), (-3, -2))]
    jac, lever, res = [], [], []
    for a, b in walls:
        a_, b_ = np.array(a, float), np.array(b, float)
        t = rng.uniform(0.05, 0.95, 60)
        world = a_ + t[:, None] * (b_ - a_)
        d = (b_ - a_) / np.linalg.norm(b_ - a_)
        n = np.array([-d[1], d[0]])
        q_true = world - pose[:2]
        q = q_true * (1.0 + scale)  # the sensor's ranges too long by the scale
        noise = rng.normal(0, 0.005, 60)
        off = rng.random(60) < clutter  # points on things in front of the wall
        noise[off] = -rng.uniform(0.05, 0.3, int(np.count_nonzero(off)))
        res.append((q + pose[:2] - a_) @ n + noise)
        jac.append(np.stack([np.full(60, n[0]), np.full(60, n[1]),
                             n[1] * q[:, 0] - n[0] * q[:, 1]], axis=1))
        lever.append(q @ n)
    return np.vstack(jac), np.concatenate(lever), np.concatenate(res)


@pytest.mark.parametrize(("scale", "clutter"), [(-0.04, 0.0), (0.0, 0.0), (0.03, 0.0),
                                                (0.03, 0.2)])
def test_frame_scale_finds_the_scale_of_the_ranges(scale: float, clutter: float) -> None:
    """The scale that fits a frame best, also with 20 % of its points on clutter a few
    centimetres to decimetres in front of the walls (left out by the robust gate)."""
    rng = np.random.default_rng(4)
    jac, lever, res = _room_points(rng, scale, clutter)
    fit = frame_scale(jac, lever, res, 0.002)
    assert fit is not None
    s, v = fit
    # ranges (1 + scale) too long: times 1 + s with (1 + s)(1 + scale) = 1 fits them
    assert abs(s - (1.0 / (1.0 + scale) - 1.0)) < 4.0 * math.sqrt(v) + 1e-3
    assert 0.0 < v < 0.003**2


def test_frame_scale_without_points_is_none() -> None:
    assert frame_scale(np.zeros((3, 3)), np.zeros(3), np.zeros(3), 0.002) is None


Scan = tuple[np.ndarray, np.ndarray, np.ndarray]


def _scans(loc: HoughLocalizer, rng: np.random.Generator, count: int, sigma: float,
           scale_sigma: float) -> list[Scan]:
    """(points, prior, truth) of ``count`` laser scans of the office, each frame's ranges
    scaled by ``1 + N(0, scale_sigma)``."""
    out = []
    for i in range(count):
        x, y = PLACES[i % len(PLACES)]
        true = np.array([x, y, rng.uniform(-math.pi, math.pi)])
        pts = simulate_scan(loc.ref, true, rng, 360, sigma, 0.1, 0.0, max_range=8.0,
                            laser=True)
        pts = pts * (1.0 + rng.normal(0.0, scale_sigma))
        prior = true + rng.normal(0.0, [0.02, 0.02, 0.01])
        out.append((pts, prior, true))
    return out


def _track_all(loc: HoughLocalizer, scans: list[Scan]) -> list[float]:
    """Each scan's fix's position standard deviation (metres, sqrt of the trace; NaN
    without a POSE fix)."""
    sd = []
    for pts, prior, _ in scans:
        rep = loc.track(pts, prior, PRIOR_COV, 0.0)
        ok = rep.status is ReportStatus.POSE and rep.cov is not None
        sd.append(math.sqrt(float(rep.cov[0, 0] + rep.cov[1, 1])) if ok else math.nan)  # type: ignore[index]
    return sd


@pytest.fixture(scope="module")
def office() -> object:
    return load_map(MAPS / "office.yaml")


def test_laser_takes_the_camera_prior_down(office: object) -> None:
    """The default robot's camera prior (a 3 % shared scale) on a laser's scans: the
    learned scale falls well below it, the point noise is the laser's."""
    loc = HoughLocalizer("hough", HoughConfig(range_sigma_rel=0.03), office)  # type: ignore[arg-type]
    fixed = HoughLocalizer("hough", HoughConfig(range_sigma_rel=0.03, range_noise="fixed"),
                           office)  # type: ignore[arg-type]
    rng = np.random.default_rng(5)
    _track_all(loc, _scans(loc, rng, 160, 0.01, 0.0))
    s = loc.noise
    assert s.fixes >= 30  # one full fix in four learns
    assert s.rel < 0.012
    assert 0.006 < s.constant_m < 0.016
    # the fixes' covariances no longer carry the camera's 3 % scale error
    more = _scans(loc, rng, 6, 0.01, 0.0)
    assert np.nanmedian(np.divide(_track_all(loc, more), _track_all(fixed, more))) < 0.7
    loc.reset()
    assert loc.noise.rel == 0.03
    assert loc.noise.fixes == 0


def test_shared_scale_error_is_learned(office: object) -> None:
    """Frames whose ranges share a 3 % scale error (a camera's pitch): learned from no
    prior at all, the scale comes out at a few percent."""
    loc = HoughLocalizer("hough", HoughConfig(range_sigma_rel=0.0), office)  # type: ignore[arg-type]
    rng = np.random.default_rng(6)
    _track_all(loc, _scans(loc, rng, 160, 0.01, 0.03))
    assert 0.015 < loc.noise.rel < 0.06


def test_fix_covariance_follows_its_residuals(office: object) -> None:
    """After 1-cm scans, a scan with 4-cm noise gets a covariance several times that of
    the fixed figures (which know nothing of its residuals); a 1-cm scan about the same."""
    cfg = {"range_sigma_rel": 0.0, "point_sigma_m": 0.05, "refine": False}
    learned = HoughLocalizer("hough", HoughConfig(**cfg), office)  # type: ignore[arg-type]
    fixed = HoughLocalizer("hough", HoughConfig(**cfg, range_noise="fixed"), office)  # type: ignore[arg-type]
    rng = np.random.default_rng(7)
    _track_all(learned, _scans(learned, rng, 30, 0.01, 0.0))
    calm = _scans(learned, rng, 6, 0.01, 0.0)
    noisy = _scans(learned, rng, 6, 0.04, 0.0)
    ratio_calm = np.nanmedian(np.divide(_track_all(learned, calm), _track_all(fixed, calm)))
    ratio_noisy = np.nanmedian(np.divide(_track_all(learned, noisy), _track_all(fixed, noisy)))
    assert ratio_calm < 1.5
    assert ratio_noisy > 2.0


def test_every_full_fix_learns_until_the_model_holds_a_window(office: object) -> None:
    """A new model learns from every full fix until it holds ``range_noise_window`` of
    them, then from one in four: learning one fix in four from the start leaves it on a
    handful of fixes for seconds (on the demo's nominal camera log its point noise stayed
    at the 2 mm floor for 9 s, each fix's covariance was scaled up to the cap against it,
    and the ``hough`` policy, taking that covariance, became lost while on track)."""
    window = 12
    cfg = HoughConfig(range_sigma_rel=0.03, range_noise_window=window)
    loc = HoughLocalizer("hough", cfg, office)  # type: ignore[arg-type]
    rng = np.random.default_rng(8)
    scans = _scans(loc, rng, 48, 0.01, 0.0)
    full = np.isfinite(_track_all(loc, scans[:window]))
    assert int(full.sum()) >= window - 2  # the office's laser scans give full fixes
    assert loc.noise.fixes == int(full.sum())
    learned = loc.noise.fixes
    later = int(np.isfinite(_track_all(loc, scans[window:])).sum())
    assert later >= 30
    # after the window: one in four (the learning's cost), give or take the phase
    assert abs((loc.noise.fixes - learned) - (later + 3) // 4) <= 2


def test_refined_fix_covariance_follows_its_residuals(office: object) -> None:
    """The point refinement's covariance takes each point's error from the learned noise
    scaled by the frame's own residuals: after 1-cm scans, scans with 4-cm noise get a
    position standard deviation several times that of 1-cm scans (the walls' offsets
    made negligible here, so that the points' own errors decide it). Before anything is
    learnt, the refinement's inlier RMS stands for the point noise."""
    cfg = {"range_sigma_rel": 0.0, "refine": True, "map_sigma_m": 0.0005}
    loc = HoughLocalizer("hough", HoughConfig(**cfg), office)  # type: ignore[arg-type]
    rng = np.random.default_rng(8)
    first = _scans(loc, rng, 1, 0.01, 0.0)
    rep = loc.track(first[0][0], first[0][1], PRIOR_COV, 0.0)
    assert rep.quality["refined"] is True
    assert rep.cov is not None
    assert np.all(np.isfinite(rep.cov))
    _track_all(loc, _scans(loc, rng, 30, 0.01, 0.0))
    calm = np.nanmedian(_track_all(loc, _scans(loc, rng, 6, 0.01, 0.0)))
    noisy = np.nanmedian(_track_all(loc, _scans(loc, rng, 6, 0.04, 0.0)))
    assert noisy > 2.5 * calm
