"""Tracking's kernel arguments built once (``PassParams.kernel_args``,
``TrackingSetup.line_args`` / ``hough_args``) are those its parts give, and follow the
learned noise: a scan of a read-only log array is tracked as a writable copy of it is,
and neither is changed."""

from __future__ import annotations

import math

import numpy as np

from fusion.sim.hough_scans import simulate_scan
from fusion.types import FieldMap, ReportStatus
from localizers.hough import HoughConfig, HoughLocalizer
from localizers.hough.reports import evidence_of
from localizers.hough.tracking import MatchGate, PassParams, SolveParams

PRIOR_COV = np.diag([0.05**2, 0.05**2, math.radians(2.0) ** 2])
# free places of the office map (configs/maps/office.yaml)
PLACES = [(3.0, 2.8), (7.0, 2.0), (7.5, 6.5), (2.5, 6.0), (12.0, 3.0), (11.0, 1.5)]


def test_pass_params_kernel_args_are_the_parts_args_in_order() -> None:
    coarse = MatchGate(gate_chi2=11.0, extent_margin=0.4, min_on_extent=0.3)
    fine = MatchGate(gate_chi2=9.0, extent_margin=0.1, min_on_extent=0.7, max_angle_diff=0.2)
    solve = SolveParams(range_sigma_rel=0.03, joint_scale=True, scale_info_cap=2.0)
    gates, solve_args = PassParams(coarse, fine, solve).kernel_args
    assert gates == (coarse.args(), fine.args())
    assert solve_args == solve.args()


def test_the_localizers_passes_follow_its_learned_scale_error(f2000_map: FieldMap) -> None:
    c = HoughConfig()
    loc = HoughLocalizer("hough", c, f2000_map)
    (coarse, fine), solve = loc._pass_params.kernel_args
    assert solve[2] == c.range_sigma_rel
    assert coarse[1] == c.extent_margin_m
    assert fine[1] == c.extent_margin_fine_m
    loc._set_range_rel(0.037)
    (coarse2, fine2), solve2 = loc._pass_params.kernel_args
    assert solve2[2] == 0.037
    assert (coarse2, fine2) == (coarse, fine)
    loc.reset()
    assert loc._pass_params.kernel_args[1][2] == c.range_sigma_rel


def test_the_setup_holds_the_transforms_line_arguments(f2000_map: FieldMap) -> None:
    c = HoughConfig(line_sigma_m=0.02)
    setup = HoughLocalizer("hough", c, f2000_map).tracking
    iprm, fprm, wall = setup.line_args
    want_i, want_f = setup.transform.packed_params(setup.line_params)
    np.testing.assert_array_equal(iprm, want_i)
    np.testing.assert_array_equal(fprm, want_f)
    assert wall == 2.0 * 0.02**2
    tr = setup.transform
    assert setup.hough_args[2:] == (tr.d_theta, tr.d_rho)
    np.testing.assert_array_equal(setup.hough_args[0], tr.cos_over_d)
    np.testing.assert_array_equal(setup.hough_args[1], tr.sin_over_d)


def test_a_read_only_scan_tracks_as_its_writable_copy(office_map: FieldMap) -> None:
    a = HoughLocalizer("hough", HoughConfig(), office_map)
    b = HoughLocalizer("hough", HoughConfig(), office_map)
    rng = np.random.default_rng(5)
    full = 0
    for i in range(12):  # the learned noise scales the covariances from the second fix on
        x, y = PLACES[i % len(PLACES)]
        true = np.array([x, y, rng.uniform(-math.pi, math.pi)])
        pts = simulate_scan(a.ref, true, rng, 360, 0.01, 0.1, 0.0, max_range=8.0, laser=True)
        prior = true + rng.normal(0.0, [0.02, 0.02, 0.01])
        frozen, before = pts.copy(), pts.copy()
        frozen.flags.writeable = False
        ra = a.track(frozen, prior, PRIOR_COV, 0.0)
        rb = b.track(pts, prior, PRIOR_COV, 0.0)
        assert ra.status is rb.status
        assert ra.pose == rb.pose
        np.testing.assert_array_equal(ra.cov, rb.cov)
        assert ra.evidence == rb.evidence
        assert ra.evidence == evidence_of(ra.quality)  # the counts the rules read
        # neither scan is changed: the caller's arrays are read, never written
        np.testing.assert_array_equal(pts, before)
        np.testing.assert_array_equal(frozen, before)
        assert not frozen.flags.writeable
        full += ra.status is ReportStatus.POSE
    assert full >= 6
    assert a.noise.fixes == b.noise.fixes >= 6
    assert a.noise.rel == b.noise.rel
