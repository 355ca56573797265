"""The point refinement's covariance from the data (localizers.hough.refine.refinement_cov)
and when the default robot refines (``refine: auto``; docs/hough.md, "Point refinement")."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scenes import room

import localizers.hough.localizer as hl
from fusion.geometry import inverse, transform_points
from fusion.sim.hough_scans import simulate_scan
from fusion.types import FieldMap, Segment
from localizers.hough import HoughConfig, HoughLocalizer
from localizers.hough.refine import PointErrors, refine_pose, refinement_cov, segment_field
from localizers.hough.refmap import build_reference

SCHEDULE = (0.3, 0.2, 0.1, 0.1, 0.05, 0.05)
TRUE = np.array([2.5, 1.5, 0.4])
WIDE = 1.0
"""A Huber width no residual reaches: the refinement is plain least squares, the sandwich
exact to first order."""


def wall_samples(fm: FieldMap, per_m: float = 25.0) -> tuple[np.ndarray, np.ndarray]:
    """Points along the inner 90 % of every segment (``field`` frame) and the segment each
    lies on (corners, where a cell's nearer segment may be the other wall's, left out)."""
    pts, seg = [], []
    for m, (a, b) in enumerate(zip(fm.seg_start, fm.seg_end, strict=True)):
        k = max(int(np.hypot(*(b - a)) * per_m), 4)
        f = 0.05 + 0.9 * (np.arange(k) + 0.5) / k
        pts.append(a + f[:, None] * (b - a))
        seg.append(np.full(k, m))
    return np.vstack(pts), np.concatenate(seg)


def monte_carlo(errors: PointErrors, trials: int, seed: int) -> np.ndarray:
    """The refined poses' errors (trials, 3) when every segment's points are moved along
    its normal by a draw of ``map_m``, every point by its own ``constant_m`` and every
    range of the frame scaled by ``1 + scale`` drawn once per frame."""
    fm = room()
    field = segment_field(fm.seg_start, fm.seg_end, reach=max(SCHEDULE))
    world, seg = wall_samples(fm)
    d = fm.seg_end - fm.seg_start
    normal = np.stack([-d[:, 1], d[:, 0]], axis=1) / np.hypot(d[:, 0], d[:, 1])[:, None]
    rng = np.random.default_rng(seed)
    out = np.empty((trials, 3))
    for t in range(trials):
        shift = rng.normal(0.0, errors.map_m, len(fm.seg_start))[seg]
        own = rng.normal(0.0, errors.constant_m, len(world))
        moved = world + (shift + own)[:, None] * normal[seg]
        base = transform_points(inverse(TRUE), moved) * (1.0 + rng.normal(0.0, errors.scale))
        r = refine_pose(field, base, TRUE, SCHEDULE, WIDE, 0.05)
        assert r is not None
        out[t] = r.pose - TRUE
    return out


def predicted(errors: PointErrors) -> np.ndarray:
    fm = room()
    field = segment_field(fm.seg_start, fm.seg_end, reach=max(SCHEDULE))
    world, _ = wall_samples(fm)
    cov = refinement_cov(field, transform_points(inverse(TRUE), world), TRUE, SCHEDULE[-1],
                         WIDE, errors)
    assert cov is not None
    return cov


def xy_correlation(cov: np.ndarray) -> float:
    return float(cov[0, 1] / math.sqrt(cov[0, 0] * cov[1, 1]))


@pytest.mark.parametrize(
    "errors",
    [
        PointErrors(0.01, 0.0, 0.0, 0.0),
        PointErrors(0.01, 0.0, 0.02, 0.0),
        PointErrors(0.001, 0.0, 0.0, 0.002),
    ],
    ids=["own", "map", "scale"],
)
def test_the_covariance_is_the_refined_poses_spread(errors: PointErrors) -> None:
    """Each error's share, and only that, is in the predicted covariance: the standard
    deviations of 300 refinements of perturbed scans match it within 15 %, and the
    correlation of x and y within 0.15."""
    err = monte_carlo(errors, 300, seed=4)
    cov = predicted(errors)
    emp = np.cov(err.T)
    ratio = np.sqrt(np.diag(emp) / np.diag(cov))
    assert np.all((ratio > 0.85) & (ratio < 1.15)), ratio
    assert abs(xy_correlation(emp) - xy_correlation(cov)) < 0.15


def test_a_segment_s_shared_offset_is_not_averaged_away() -> None:
    """With the walls' offsets, the independent model (each point's variance alone) is far
    too confident: the shared part does not shrink with the number of points."""
    shared = predicted(PointErrors(0.01, 0.0, 0.02, 0.0))
    alone = predicted(PointErrors(0.01, 0.0, 0.0, 0.0))
    assert np.all(np.diag(shared)[:2] > 100.0 * np.diag(alone)[:2])
    assert np.diag(shared)[2] > 5.0 * np.diag(alone)[2]
    dense, _ = wall_samples(room(), per_m=100.0)
    fm = room()
    field = segment_field(fm.seg_start, fm.seg_end, reach=max(SCHEDULE))
    more = refinement_cov(field, transform_points(inverse(TRUE), dense), TRUE, SCHEDULE[-1],
                          WIDE, PointErrors(0.01, 0.0, 0.02, 0.0))
    assert more is not None
    # four times the points: the own part a quarter, the shared part the same
    np.testing.assert_allclose(np.diag(more), np.diag(shared), rtol=0.1)


def test_the_own_error_alone_is_sigma_squared_times_the_inverse_information() -> None:
    """Without shared errors and with unit weights, the sandwich is ``sigma^2 inv(J^T J)``,
    the information the refinement itself reports."""
    fm = room()
    field = segment_field(fm.seg_start, fm.seg_end, reach=max(SCHEDULE))
    world, _ = wall_samples(fm)
    base = transform_points(inverse(TRUE), world)
    r = refine_pose(field, base, TRUE, SCHEDULE, WIDE, 0.05)
    assert r is not None
    cov = refinement_cov(field, base, r.pose, SCHEDULE[-1], WIDE,
                         PointErrors(0.02, 0.0, 0.0, 0.0))
    assert cov is not None
    np.testing.assert_allclose(cov, 0.02**2 * np.linalg.inv(r.information), rtol=1e-9,
                               atol=1e-15)


def test_a_map_without_segments_refines_nothing() -> None:
    """A map of landmarks only: the field has no segment, a refinement no pair."""
    field = segment_field(np.zeros((0, 2)), np.zeros((0, 2)), reach=0.3)
    pts = np.array([[1.0, 0.0], [0.0, 1.0], [2.0, 2.0]])
    assert refine_pose(field, pts, TRUE, SCHEDULE, WIDE, 0.05) is None
    assert refinement_cov(field, pts, TRUE, 0.05, WIDE, PointErrors(0.01, 0.0, 0.02, 0.0)) \
        is None


def test_no_pairs_no_covariance() -> None:
    fm = room()
    field = segment_field(fm.seg_start, fm.seg_end, reach=0.3)
    far = np.array([[50.0, 50.0], [51.0, 50.0], [52.0, 50.0]])
    assert refinement_cov(field, far, TRUE, 0.05, WIDE, PointErrors(0.01, 0.0, 0.02, 0.0)) \
        is None


def scans(scale_sigma: float, n: int) -> list[np.ndarray]:
    """``n`` 360-beam laser scans of the room from ``TRUE`` (1 cm noise), each frame's
    ranges scaled by a draw of ``1 + scale_sigma`` (a camera's pitch error shows so)."""
    ref = build_reference(room())
    rng = np.random.default_rng(11)
    return [simulate_scan(ref, TRUE, rng, 360, 0.01, 0.05, 0.2, max_range=30.0, laser=True)
            * (1.0 + rng.normal(0.0, scale_sigma)) for _ in range(n)]


def refined_flags(frames: list[np.ndarray], **kw: object) -> list[bool]:
    loc = HoughLocalizer("hough", HoughConfig(max_range_m=30.0, **kw), room())  # type: ignore[arg-type]
    prior_cov = np.diag([0.05**2, 0.05**2, math.radians(2.0) ** 2])
    return [bool(loc.track(f, TRUE, prior_cov, float(i)).quality.get("refined", False))
            for i, f in enumerate(frames)]


def test_auto_refines_a_laser_once_its_scale_error_is_learnt_small() -> None:
    """``refine: auto`` (the default) with a prior shared scale error of 3 %: the first fix
    is the line match's, and once the learned error of this laser's ranges falls under
    ``refine_auto_max_scale`` every fix is refined."""
    flags = refined_flags(scans(0.0, 12), range_sigma_rel=0.03)
    assert not flags[0]
    assert all(flags[6:])


def test_auto_leaves_frames_of_a_shared_scale_error_to_the_line_match() -> None:
    """Frames whose ranges share a 6 % scale error (a camera's ground projection) are never
    refined; with ``refine: true`` they are."""
    frames = scans(0.06, 12)
    assert not any(refined_flags(frames, range_sigma_rel=0.03))
    assert all(refined_flags(frames, range_sigma_rel=0.03, refine=True)[1:])


def test_auto_waits_for_the_data_not_the_prior() -> None:
    """With no prior scale error (a bare configuration's ``range_sigma_rel`` 0) the frames
    of a 6 % shared scale error are still not refined: ``auto`` decides once the error has
    been learnt from a few frames, and it is large."""
    assert not any(refined_flags(scans(0.06, 12), range_sigma_rel=0.0))
    flags = refined_flags(scans(0.0, 12), range_sigma_rel=0.0)
    assert not any(flags[:hl.REFINE_AUTO_MIN_SCALES])
    assert all(flags[hl.REFINE_AUTO_MIN_SCALES + 1:])


def test_refine_false_never_refines() -> None:
    assert not any(refined_flags(scans(0.0, 8), range_sigma_rel=0.0, refine=False))


def split(fm: FieldMap, pieces: int) -> FieldMap:
    """``fm`` with every segment cut into ``pieces`` collinear parts (a built map's walls)."""
    segs = []
    for s in fm.segments:
        a, b = np.asarray(s.start), np.asarray(s.end)
        for k in range(pieces):
            p, q = a + (b - a) * k / pieces, a + (b - a) * (k + 1) / pieces
            segs.append(Segment(f"{s.id}{k}", s.kind, (float(p[0]), float(p[1])),
                                (float(q[0]), float(q[1]))))
    return FieldMap(fm.name, tuple(segs))


def test_a_wall_cut_into_pieces_shares_one_offset() -> None:
    """The same walls, each cut into four collinear segments: numbered by their reference
    lines the covariance is the uncut map's; taken as independent segments, the position
    would seem about twice as well observed."""
    errors = PointErrors(0.01, 0.0, 0.02, 0.0)
    whole = predicted(errors)
    fm = split(room(), 4)
    field = segment_field(fm.seg_start, fm.seg_end, reach=max(SCHEDULE))
    world, _ = wall_samples(room())
    base = transform_points(inverse(TRUE), world)
    walls = build_reference(fm).seg_line
    by_wall = refinement_cov(field, base, TRUE, SCHEDULE[-1], WIDE, errors, walls)
    apart = refinement_cov(field, base, TRUE, SCHEDULE[-1], WIDE, errors)
    assert by_wall is not None
    assert apart is not None
    np.testing.assert_allclose(np.diag(by_wall), np.diag(whole), rtol=0.05)
    assert np.all(np.diag(apart)[:2] < 0.5 * np.diag(whole)[:2])
    with pytest.raises(ValueError, match="walls must have shape"):
        refinement_cov(field, base, TRUE, SCHEDULE[-1], WIDE, errors, walls[:3])
