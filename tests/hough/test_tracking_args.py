"""Tracking's kernel arguments, built once, follow the learned noise; a scan of a
read-only log array is tracked as a writable copy of it is, and neither is changed (the
golden replays check that the arguments built once give the estimates they gave)."""

from __future__ import annotations

import math

import numpy as np

from fusion.sim.hough_scans import simulate_scan
from fusion.types import FieldMap, ReportStatus
from localizers.hough import HoughConfig, HoughLocalizer
from localizers.hough.reports import evidence_of

PRIOR_COV = np.diag([0.05**2, 0.05**2, math.radians(2.0) ** 2])
# free places of the office map (configs/maps/office.yaml)
PLACES = [(3.0, 2.8), (7.0, 2.0), (7.5, 6.5), (2.5, 6.0), (12.0, 3.0), (11.0, 1.5)]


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
