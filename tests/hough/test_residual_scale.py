"""The residual factor of a Hough fix scales the lines' own part of its covariance, not the
part the shared range-scale error adds (docs/hough.md, "Noise from the data", points 2
and 4)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from paths import MAPS, ROBOTS, SCENARIOS
from scenes import corridor

from fusion.logio import LogWriter, read_estimates
from fusion.maps import load_map
from fusion.policies import make_policy
from fusion.replay import replay
from fusion.robot import load_robot
from fusion.sim.hough_scans import simulate_scan
from fusion.sim.scenario import LoadedScenario, load_scenario
from fusion.sim.simulate import simulate
from fusion.types import FieldMap, GroundTruthRecord
from localizers.hough import HoughConfig, HoughLocalizer
from localizers.hough.tracking import Displacement

PRIOR_COV = np.diag([0.05**2, 0.05**2, math.radians(2.0) ** 2])
# free places of the office map (configs/maps/office.yaml)
PLACES = [(3.0, 2.8), (7.0, 2.0), (7.5, 6.5), (2.5, 6.0), (12.0, 3.0), (11.0, 1.5)]


@pytest.fixture(scope="module")
def office() -> FieldMap:
    return load_map(MAPS / "office.yaml")


def _scan(loc: HoughLocalizer, rng: np.random.Generator, i: int,
          sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """A 360-degree laser scan of the office with ``sigma`` range noise, and a prior near
    its true pose."""
    x, y = PLACES[i % len(PLACES)]
    true = np.array([x, y, rng.uniform(-math.pi, math.pi)])
    pts = simulate_scan(loc.ref, true, rng, 360, sigma, 0.1, 0.0, max_range=8.0, laser=True)
    return pts, true + rng.normal(0.0, [0.02, 0.02, 0.01])


def _noisy_fix(office: FieldMap) -> tuple[Displacement, np.ndarray, np.ndarray]:
    """A localizer that learned 1-cm scans and keeps a 10 % shared scale (its prior, worth
    many fixes) gets a scan with 5-cm noise: the displacement of its line match, the
    covariance and the constraint's R it reports."""
    cfg = HoughConfig(range_sigma_rel=0.1, range_noise_prior_fixes=1e6, point_sigma_m=0.08,
                      range_scale="marginal")
    loc = HoughLocalizer("hough", cfg, office)
    rng = np.random.default_rng(11)
    for i in range(30):
        loc.track(*_scan(loc, rng, i, 0.01), PRIOR_COV, 0.0)
    assert loc.noise.rel > 0.09  # the shared scale stays large
    for i in range(30, 60):  # the first of the places whose scan gives a full fix
        pts, prior = _scan(loc, rng, i, 0.05)
        fix = loc._track_lines(pts, prior, PRIOR_COV, 0.0, 0.0)
        disp = fix.displacement
        if disp is None or not disp.full:
            continue
        scaled = loc._noise_step(pts, disp, disp.pose)
        assert scaled.full
        return disp, np.asarray(scaled.cov), np.asarray(scaled.R)
    raise AssertionError("no full fix")


def test_the_factor_scales_the_lines_part_and_adds_the_scale_part(office: FieldMap) -> None:
    """A fix whose residuals are large (5-cm noise against a learned 1 cm) and whose
    learned shared scale is large: its covariance is ``f`` times the lines' own part plus
    the scale's part as it was, not ``f`` times both (the scale marginalised; solved with
    the pose, its part grows as its information shrinks: test_joint_scale.py)."""
    disp, cov, r = _noisy_fix(office)
    u = disp.scale
    scale_part = np.outer(u, u)
    lines_part = disp.cov - scale_part
    assert float(u @ u) > 10.0 * float(np.trace(lines_part))  # the scale part dominates
    f = float((cov - scale_part)[0, 0] / lines_part[0, 0])
    assert f > 3.0  # the frame's residuals are several times the learned noise
    assert np.allclose(cov, f * lines_part + scale_part, rtol=1e-6, atol=1e-12)
    assert np.allclose(r, cov, rtol=1e-9, atol=1e-15)  # a full fix: R is its covariance
    along = u / math.sqrt(float(u @ u))
    # f times both would put f times the scale part along its direction
    assert float(along @ cov @ along) < 0.5 * f * float(along @ disp.cov @ along)


@pytest.mark.parametrize(("where", "full"), [("office", True), ("corridor", False)])
def test_the_solve_returns_the_scale_part_it_adds(office: FieldMap, where: str,
                                                  full: bool) -> None:
    """The displacement's ``scale`` is what the shared scale error adds: the same scan
    solved with ``range_sigma_rel`` 0.05 and 0 differs by ``scale scale^T`` in ``cov`` and
    by ``(H scale) (H scale)^T`` in ``R``, full fix or partial, and ``scale`` is 0 without
    a shared scale."""
    fm = office if where == "office" else corridor()
    true = np.array([3.0, 2.8, 0.4]) if where == "office" else np.array([2.0, 0.3, 0.2])
    fixes = []
    for rel in (0.05, 0.0):
        loc = HoughLocalizer("hough", HoughConfig(range_sigma_rel=rel, range_noise="fixed"), fm)
        pts = simulate_scan(loc.ref, true, np.random.default_rng(3), 360, 0.01, 0.0, 0.0,
                            laser=True)
        disp = loc._track_lines(pts, true + np.array([0.03, -0.02, 0.01]), PRIOR_COV, 0.0,
                                0.0).displacement
        assert disp is not None
        assert disp.full is full
        fixes.append(disp)
    with_scale, without = fixes
    u, hu = with_scale.scale, with_scale.H @ with_scale.scale
    assert float(u @ u) > 1e-6
    assert np.allclose(with_scale.cov - without.cov, np.outer(u, u), rtol=1e-6, atol=1e-12)
    assert np.allclose(with_scale.R - without.R, np.outer(hu, hu), rtol=1e-6, atol=1e-12)
    assert not np.any(without.scale)


def test_a_partial_fix_keeps_the_scale_part_and_the_unobserved_variance() -> None:
    """A partial fix (one direction of lines): ``R``'s lines part times the factor, the
    scale's part along ``H`` and the unobserved direction's variance unchanged."""
    n = np.array([0.6, 0.8])
    H = np.array([[n[0], n[1], 0.0], [0.0, 0.0, 1.0]])
    r_lines = np.array([[4e-4, 1e-5], [1e-5, 3e-5]])
    s = np.array([0.05, 0.002])  # the scale's change of (along the normal, heading)
    R = r_lines + np.outer(s, s)
    along = np.array([-n[1], n[0], 0.0])
    cov = H.T @ R @ H + 1e6 * np.outer(along, along)
    disp = Displacement(np.zeros(3), cov, H, np.zeros(2), R, False, n, 0.0, np.zeros(1),
                        H.T @ s)
    cov9, r9 = disp.residual_scaled(9.0)
    assert np.allclose(r9, 9.0 * r_lines + np.outer(s, s), rtol=1e-12, atol=0.0)
    assert np.allclose(cov9, H.T @ r9 @ H + 1e6 * np.outer(along, along), rtol=1e-9, atol=1e-9)
    assert float(along @ cov9 @ along) == pytest.approx(1e6)
    c1, r1 = disp.residual_scaled(1.0)
    assert np.allclose(c1, cov, rtol=0.0, atol=1e-12)
    assert np.allclose(r1, R, rtol=0.0, atol=1e-15)


def test_hough_policy_stays_on_track_in_a_crowded_match(tmp_path: Path) -> None:
    """The ``hough`` policy (whose estimate is each fix's, with its covariance) on the first
    12 s of the crowded match, six robots and 25 % outliers, with the default robot:
    within 12 cm RMSE and never lost. With the whole covariance scaled by the residual
    factor (the scale part grown past 1 m) it goes lost within 3 s and its global search
    on the symmetric field fixes wrong poses."""
    loaded = load_scenario(SCENARIOS / "robocup-crowded.yaml")
    sc = loaded.scenario.model_copy(update={"duration_s": 12.0})
    assert loaded.map_path is not None
    records = list(simulate(LoadedScenario(sc, loaded.path, loaded.map_path)))
    log = tmp_path / "log.jsonl"
    with LogWriter(log) as w:
        for rec in records:
            w.write(rec)
    policy = make_policy("hough", load_map(loaded.map_path),
                         load_robot(ROBOTS / "paper-f2000.yaml"))
    out = tmp_path / "est.jsonl"
    replay(log, out, policy)
    truth = {r.t: r.pose.to_array() for r in records if isinstance(r, GroundTruthRecord)}
    errs, modes = [], set()
    for row in read_estimates(out):
        g = truth.get(row.t)
        if g is not None:
            errs.append(math.hypot(row.pose[0] - g[0], row.pose[1] - g[1]))
            modes.add(row.mode)
    assert len(errs) > 300
    assert math.sqrt(float(np.mean(np.square(errs)))) < 0.12
    assert "lost" not in modes


def test_the_residuals_of_a_fix_pair_points_with_their_wall(office: FieldMap) -> None:
    """A fix's residuals (the compiled pairing): the signed distance of each point in range
    to its wall at the pose, the point's range, the wall's normal and the point's offset
    from the robot; points beyond ``max_range_m`` (on a wall or not), not finite or
    farther from their wall than the grid's reach are left out, and the median of ``(d /
    sigma(r))^2`` is the model's."""
    loc = HoughLocalizer("hough", HoughConfig(max_range_m=6.0), office)
    pose = np.array([3.0, 2.8, 0.4])
    rng = np.random.default_rng(2)
    pts = simulate_scan(loc.ref, pose, rng, 360, 0.0, 0.0, 0.0, max_range=8.0, laser=True)
    r = np.hypot(pts[:, 0], pts[:, 1])
    inside, beyond = pts[r <= 5.5][:40], pts[(r > 6.2) & (r <= 8.0)][:10]
    assert len(inside) == 40
    assert len(beyond) >= 3  # on walls, but out of range
    # 2 cm off their walls along the ray
    stretched = inside * (1.0 + 0.02 / np.hypot(inside[:, 0], inside[:, 1]))[:, None]
    near = loc._residuals(stretched, pose)
    assert len(near.d) >= 30
    assert np.all(np.abs(near.d) <= 0.021)
    assert np.median(np.abs(near.d)) > 0.01  # the 2 cm along the ray, across the wall
    np.testing.assert_allclose(near.ranges, np.hypot(near.offset[:, 0], near.offset[:, 1]))
    np.testing.assert_allclose(np.hypot(near.normal[:, 0], near.normal[:, 1]), 1.0)
    assert math.isnan(near.median_z2)  # no model learned yet
    # 31 cm in front of the walls of some: beyond the reach (30 cm), within the grid's
    c, s = math.cos(pose[2]), math.sin(pose[2])
    world = pose[:2] + near.offset[:5] - (near.d[:5] + 0.31)[:, None] * near.normal[:5]
    off_wall = (world - pose[:2]) @ np.array([[c, -s], [s, c]])
    odd = np.vstack([beyond, off_wall, [[np.nan, 1.0]]])
    assert len(loc._residuals(np.vstack([stretched, odd]), pose).d) == len(near.d)
    loc.range_noise.constant_m, loc.range_noise.growth = 0.01, 0.004
    z2 = (near.d / np.hypot(0.01, 0.004 * near.ranges)) ** 2
    got = loc._residuals(stretched, pose).median_z2
    assert got == pytest.approx(float(np.sort(z2)[len(z2) // 2]), rel=1e-9)
