"""The compiled kernels (localizers.hough._kernels) behind their typed wrappers.

The per-cycle line detection (:func:`localizers.hough.transform.find_lines`) gives the
lines of the full grid (:func:`~localizers.hough.transform.detect_lines`) on random scenes
and recorded scans; the kernels' helpers against small numpy references; the buffers,
the cache and the shapes the kernels refuse; tracking's count of the points on its lines.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from paths import GOLDEN, MAPS
from scenes import D_RHO, D_THETA, line_points

from fusion.maps import load_map
from fusion.sim.hough_scans import simulate_scan
from fusion.types import FieldMap, FloatArray
from localizers.hough import HoughConfig, HoughLocalizer
from localizers.hough.refmap import visible_segments
from localizers.hough.tracking import match_tracking, solve_displacement, track_lines
from localizers.hough.transform import HoughTransform, LineParams, Lines, detect_lines, find_lines


def scene(seed: int, n_lines: int, n_outliers: int, sigma: float) -> np.ndarray:
    """Points on ``n_lines`` random segments plus uniform clutter, metres."""
    rng = np.random.default_rng(seed)
    parts = []
    for _ in range(n_lines):
        theta = rng.uniform(0.0, math.pi)
        rho = rng.uniform(-3.0, 3.0)
        centre = rng.uniform(-1.5, 1.5)
        parts.append(line_points(theta, rho, int(rng.integers(10, 80)), 1.0, rng,
                                 centre=centre))
    pts = np.vstack(parts) if parts else np.zeros((0, 2))
    pts = pts + rng.normal(0.0, sigma, pts.shape)
    clutter = rng.uniform(-4.0, 4.0, (n_outliers, 2))
    return np.asarray(np.vstack([pts, clutter]))


def assert_same(a: Lines, b: Lines) -> None:
    assert len(a) == len(b)
    assert np.array_equal(a.inliers, b.inliers)
    assert np.array_equal(a.count, b.count)
    assert np.array_equal(a.votes, b.votes)
    np.testing.assert_allclose(a.theta, b.theta, rtol=0, atol=1e-10)
    np.testing.assert_allclose(a.rho, b.rho, rtol=0, atol=1e-10)
    np.testing.assert_allclose(a.cov, b.cov, rtol=1e-7, atol=1e-18)
    # sigma = sqrt(smallest eigenvalue): rounding of ~1e-16 m^2 shows as ~1e-8 m
    np.testing.assert_allclose(a.sigma, b.sigma, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(a.u_min, b.u_min, rtol=0, atol=1e-10)
    np.testing.assert_allclose(a.u_max, b.u_max, rtol=0, atol=1e-10)


@settings(max_examples=40, deadline=None)
@given(
    seeds=st.lists(st.integers(0, 10_000), min_size=1, max_size=4),
    n_lines=st.integers(0, 6),
    n_outliers=st.integers(0, 80),
    min_votes=st.integers(0, 12),
    min_relative=st.sampled_from([0.0, 0.05, 0.3]),
    scale=st.sampled_from([0.5, 1.0, 2.0]),
)
def test_find_lines_equals_detect_lines_with_a_reused_buffer(
    seeds: list[int], n_lines: int, n_outliers: int, min_votes: int, min_relative: float,
    scale: float,
) -> None:
    """The per-cycle path (votes into the transform's kept buffer, maxima among the cells
    that reached ``min_votes``) gives the lines of the full-grid path, scan after scan of
    different extents on one transform, and leaves its buffer zeroed."""
    ht = HoughTransform(D_THETA, D_RHO)
    params = LineParams(min_votes, min_relative, 2, 30, 0.02, 3.0, 4, 8, 0.2, 0.5, 0.5, 5)
    for i, seed in enumerate(seeds):
        pts = scene(seed, n_lines, n_outliers, 0.01) * (scale if i % 2 else 1.0)
        ln, _, _ = detect_lines(pts, ht, params)
        assert_same(ln, find_lines(pts, ht, params))
        assert not ht.scratch(0, len(pts)).any()


def line_set(ln: Lines) -> np.ndarray:
    """The distinct infinite lines of ``ln`` as (theta in [0, pi), rho) rows: a line at
    theta = pi is the line at theta = 0 with rho negated, and two segments of one line are
    one line."""
    theta = np.asarray(ln.theta, dtype=np.float64).copy()
    rho = np.asarray(ln.rho, dtype=np.float64).copy()
    flip = theta >= math.pi - 1e-9
    theta[flip] -= math.pi
    rho[flip] = -rho[flip]
    out: list[tuple[float, float]] = []
    for th, r in zip(theta, rho, strict=True):
        if not any(abs(th - a) < 1e-6 and abs(r - b) < 1e-6 for a, b in out):
            out.append((float(th), float(r)))
    return np.array(out).reshape(-1, 2)


def assert_same_lines(a: Lines, b: Lines, ht: HoughTransform) -> None:
    """Every line of one set lies within half a cell of a line of the other."""
    sa, sb = line_set(a), line_set(b)
    for x, y in ((sa, sb), (sb, sa)):
        for th, r in x:
            d_th = np.abs(y[:, 0] - th)
            assert np.any((d_th < 0.5 * ht.d_theta) & (np.abs(y[:, 1] - r) < 0.5 * ht.d_rho)), (
                th, r, y)


@pytest.mark.parametrize("step", [0.05, 0.1])
@pytest.mark.parametrize("d_rho", [0.02, 0.1])
def test_points_on_cell_boundaries_vote_alike(step: float, d_rho: float) -> None:
    """Points on a grid (rounded logs, synthetic data) put rho exactly on half-cell
    boundaries: every vote is cast, and both paths find the same lines (the wall among
    them) to within half a cell."""
    rng = np.random.default_rng(7)
    grid = rng.integers(-40, 40, size=(300, 2)) * step
    wall = np.column_stack([np.full(40, 0.3), np.arange(40) * step])
    pts: np.ndarray = np.vstack([grid, wall]).astype(np.float64)
    ht = HoughTransform(D_THETA, d_rho)
    params = LineParams(min_votes=4, min_relative=0.0, nms_radius=2, max_peaks=40)
    ln, an, _ = detect_lines(pts, ht, params)
    np.testing.assert_array_equal(an.votes.sum(axis=1), len(pts))
    for lines in (ln, find_lines(pts, ht, params)):
        assert_same_lines(ln, lines, ht)
        s = line_set(lines)
        assert np.any((np.abs(s[:, 0]) < 0.5 * ht.d_theta) & (np.abs(s[:, 1] - 0.3) < 0.01))


@pytest.mark.parametrize("theta", [0.002, math.pi - 0.002, 0.5 * math.pi])
def test_a_line_at_the_wrap_is_found_once(theta: float) -> None:
    rng = np.random.default_rng(3)
    u = rng.uniform(-1.5, 1.5, 120)
    pts = 1.2 * np.array([math.cos(theta), math.sin(theta)]) + u[:, None] * np.array(
        [-math.sin(theta), math.cos(theta)]
    )
    pts = pts + rng.normal(0.0, 0.01, pts.shape)
    ht = HoughTransform(D_THETA, D_RHO)
    lc, _, pc = detect_lines(pts, ht)
    assert len(pc) >= 1
    assert_same(lc, find_lines(pts, ht))
    assert len(lc) == 1
    assert abs(math.remainder(float(lc.theta[0]) - theta, math.pi)) < math.radians(0.3)


@pytest.mark.parametrize("n", [0, 1])
def test_no_or_one_point_gives_no_line(n: int) -> None:
    pts = np.zeros((n, 2)) + 1.0
    lines, acc, _ = detect_lines(pts, HoughTransform(D_THETA, D_RHO), LineParams(min_votes=1))
    assert len(lines) == 0
    assert lines.inliers.shape == (0, n)
    assert int(acc.votes.sum()) == n * acc.n_theta
    found = find_lines(pts, HoughTransform(D_THETA, D_RHO), LineParams(min_votes=1))
    assert len(found) == 0
    assert found.inliers.shape == (0, n)


@pytest.mark.parametrize("detect", [detect_lines, find_lines])
def test_a_point_that_is_not_finite_is_refused(detect: Callable[..., object]) -> None:
    pts = np.array([[0.0, 1.0], [math.nan, 2.0]])
    with pytest.raises(ValueError, match=r"^every point must be finite to vote$"):
        detect(pts, HoughTransform(D_THETA, D_RHO))


def _random_pose(fm: FieldMap, rng: np.random.Generator) -> np.ndarray:
    xmin, ymin = fm.seg_start.min(axis=0).tolist()
    xmax, ymax = fm.seg_start.max(axis=0).tolist()
    return np.array(
        [
            rng.uniform(xmin + 0.5, xmax - 0.5),
            rng.uniform(ymin + 0.5, ymax - 0.5),
            rng.uniform(-math.pi, math.pi),
        ]
    )


# the tracking keys that change matching and weighting: defaults, and the angle gate (tight
# enough to refuse some of the random priors' lines) with the scan lines' model error
TRACK_KEYS = [{}, {"max_angle_diff_deg": 3.0, "line_sigma_m": 0.02, "map_sigma_deg": 1.0}]


def test_cached_kernels_are_dropped_when_the_geometry_changes(tmp_path: Path) -> None:
    from localizers.hough._kernels import drop_stale_cache

    cached = [tmp_path / "_kernels.vote_kernel-50.py311.nbi",
              tmp_path / "_kernels.vote_kernel-50.py311.1.nbc"]
    other = tmp_path / "geometry.wrap_angle_array-64.py311.nbi"
    # another kernel module's cache (its own stamp) is not this one's
    tracking = tmp_path / "_track_kernels.visible_kernel-90.py311.nbi"
    for f in [*cached, other, tracking]:
        f.write_bytes(b"x")
    assert drop_stale_cache(tmp_path, "_kernels", "digest-1")  # no stamp: unknown code
    assert not any(f.exists() for f in cached)
    assert other.exists()  # numba checks fusion/geometry.py's own cache itself
    assert tracking.exists()
    for f in cached:
        f.write_bytes(b"x")
    assert not drop_stale_cache(tmp_path, "_kernels", "digest-1")  # the same sources: kept
    assert all(f.exists() for f in cached)
    assert drop_stale_cache(tmp_path, "_kernels", "digest-2")  # a source changed: dropped
    assert not any(f.exists() for f in cached)
    assert (tmp_path / "_kernels.source-stamp").read_text() == "digest-2"


def test_the_compiled_matching_refuses_wrong_shapes() -> None:
    """The kernels do not check bounds: a wrong shape is refused before the call."""
    loc = HoughLocalizer("hough", HoughConfig(), load_map(MAPS / "office.yaml"))
    ref, pose = loc.ref, np.array([3.0, 2.5, 0.7])
    pts = simulate_scan(ref, pose, np.random.default_rng(0), laser=True)
    lines = loc.lines(pts)
    vis = visible_segments(ref, pose[:2], 10.0)
    with pytest.raises(ValueError, match=r"^cov must have shape \(3, 3\), got \(2, 2\)$"):
        match_tracking(ref, lines, pts, pose, np.eye(2), vis)
    with pytest.raises(ValueError, match=r"^points must have shape \(\d+, 2\), got \(3, 2\)$"):
        match_tracking(ref, lines, pts[:3], pose, np.eye(3), vis)
    match = match_tracking(ref, lines, pts, pose, np.eye(3) * 0.01, vis)
    assert len(match) > 0
    with pytest.raises(ValueError, match=r"^prior must have shape \(3,\), got \(2,\)$"):
        solve_displacement(ref, lines, match, pose[:2])


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    n_lines=st.integers(0, 5),
    n_outliers=st.integers(0, 60),
    min_votes=st.integers(1, 12),
    shift=st.sampled_from([(0.0, 0.0), (-3.0, 2.0), (5.0, -5.0)]),
)
def test_vote_peaks_kernel_equals_vote_then_find_peaks(
    seed: int, n_lines: int, n_outliers: int, min_votes: int, shift: tuple[float, float]
) -> None:
    """The fused voting (points as the outer loop, maxima among the cells that reached
    ``min_votes``) gives the peaks of the full grid, in the same order, and zeroes its
    buffer (of the transform's type for that many points) again."""

    pts = np.ascontiguousarray(scene(seed, n_lines, n_outliers, 0.01) + np.array(shift))
    fused_peaks_of_full_grid(pts, HoughTransform(D_THETA, D_RHO), (min_votes, 0.05, 3, 3, 40))


def fused_peaks_of_full_grid(pts: FloatArray, ht: HoughTransform,
                             prm: tuple[int, float, int, int, int]) -> tuple[np.ndarray, ...]:
    """The peaks of :func:`vote_peaks_kernel`, checked equal to those of :func:`vote_kernel`
    then :func:`find_peaks_kernel` (cells, order and types) and its buffer zeroed again."""
    from localizers.hough import _kernels as hk

    k = ht.k_rho_for(pts)
    votes = hk.vote_kernel(pts, ht.cos_over_d, ht.sin_over_d, k)
    want = hk.find_peaks_kernel(votes, prm)
    scratch = ht.scratch(k, len(pts))
    got = hk.vote_peaks_kernel(pts, ht.cos_over_d, ht.sin_over_d, k, scratch, prm)
    for a, b in zip(want, got, strict=True):
        assert a.dtype == b.dtype
        assert np.array_equal(a, b)
    assert not scratch.any()
    return tuple(got)


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    n=st.integers(0, 50),
    scale=st.sampled_from([1e-3, 0.37, 1.0, 7.3, 40.0]),
)
def test_lines_kernel_takes_the_grid_of_k_rho_for(seed: int, n: int, scale: float) -> None:
    """The half width the fused kernel computes is :meth:`HoughTransform.k_rho_for`'s,
    and a scratch buffer too small for it is reported, not written."""
    from localizers.hough import _kernels as hk

    rng = np.random.default_rng(seed)
    pts = np.ascontiguousarray(rng.normal(0.0, scale, (n, 2)))
    ht = HoughTransform(D_THETA, D_RHO)
    iprm, fprm = ht.packed_params(LineParams())
    small = np.zeros(5 * ht.n_theta, dtype=np.int32)  # the grid of k_rho = 2
    out = hk.lines_kernel(pts, ht.cos_over_d, ht.sin_over_d, ht.d_theta, ht.d_rho, small,
                          iprm, fprm)
    k = ht.k_rho_for(pts)
    assert out[1] == k
    assert out[0] == (hk.LINES_SCRATCH if k > 2 else hk.LINES_OK)
    assert not small.any()
    if k <= 2:
        assert out[5].shape[1] == n  # (K, N) inliers


def test_a_buffer_that_cannot_count_the_points_is_reported_not_written() -> None:
    """More points than a ``uint16`` counts could put more votes in a cell than it holds:
    such a buffer, large enough for the grid, is refused and left zeroed, and the
    transform hands out ``uint32`` counters for that many points. Up to 65535 points the
    counters are one type (one compilation of each kernel), and 300 points on one line
    put their 300 votes in one cell, as the numpy lines have them."""
    from localizers.hough import _kernels as hk

    ht = HoughTransform(D_THETA, D_RHO)
    iprm, fprm = ht.packed_params(LineParams())
    many = np.column_stack([np.full(70_000, 1.3), np.linspace(-2.0, 2.0, 70_000)])
    k = ht.k_rho_for(many)
    small = ht.scratch(k, 300)
    assert small.dtype == np.uint16
    out = hk.lines_kernel(many, ht.cos_over_d, ht.sin_over_d, ht.d_theta, ht.d_rho, small,
                          iprm, fprm)
    assert (out[0], out[1]) == (hk.LINES_SCRATCH, k)
    assert not small.any()
    assert ht.scratch(k, 255).dtype == np.uint16
    assert ht.scratch(k, 65_535).dtype == np.uint16
    assert ht.scratch(k, 70_000).dtype == np.uint32

    pts = np.ascontiguousarray(np.column_stack([np.full(300, 1.3), np.linspace(-2.0, 2.0, 300)]))
    lines = find_lines(pts, ht)
    want, acc, _ = detect_lines(pts, ht)
    assert int(acc.votes.max()) == 300
    assert_same(want, lines)
    assert int(lines.votes[0]) == 300
    assert not ht.scratch(k, 300).any()


def _log_scans(name: str, loc: HoughLocalizer) -> list[np.ndarray]:
    """The range points (``base`` frame) of a recorded golden log, as the localizer
    votes them (within its range)."""
    from fusion.logio import read_cycles
    from fusion.types import RangePointsRecord

    out = []
    for cycle in read_cycles(GOLDEN / f"{name}.jsonl.gz"):
        for rec in cycle.records:
            if isinstance(rec, RangePointsRecord) and len(rec.points):
                pts = np.asarray(rec.points, dtype=np.float64).reshape(-1, 2)
                out.append(np.ascontiguousarray(loc.usable(pts)))
    return out


@pytest.mark.parametrize(("log", "map_name"), [("nominal", "robocup-f2000-1999"),
                                               ("crash", "robocup-f2000-1999"),
                                               ("office-laser", "office")])
def test_recorded_scans_give_the_full_grid_peaks_and_lines(log: str, map_name: str) -> None:
    """Every scan of a recorded log (up to 148 points; the office laser's 360): the fused
    voting's peaks are those of the whole grid (:func:`vote_kernel` then
    :func:`find_peaks_kernel`), the same cells in the same order, ties included, and the
    per-cycle lines are the full-grid compiled path's bit for bit and the numpy
    reference's to rounding."""

    loc = HoughLocalizer("hough", HoughConfig(), load_map(MAPS / f"{map_name}.yaml"))
    ht, params = loc.transform, loc.line_params
    scans = _log_scans(log, loc)
    assert len(scans) > 30
    n_peaks = 0
    prm = (params.min_votes, params.min_relative, params.nms_radius, params.nms_radius,
           params.max_peaks)
    for pts in scans:
        n_peaks += len(fused_peaks_of_full_grid(pts, ht, prm)[0])
        fast = find_lines(pts, ht, params)
        full, _, _ = detect_lines(pts, ht, params)
        for f in Lines.__slots__:
            a, b = getattr(full, f), getattr(fast, f)
            assert a.dtype == b.dtype, f
            assert a.shape == b.shape, f
            assert np.array_equal(a, b), f
    assert n_peaks > 2 * len(scans)


def in_runs(along: np.ndarray, w: np.ndarray, max_gap: float, min_run: int) -> np.ndarray:
    """The reference: ``[k, i]`` point ``i`` is an inlier of line ``k`` in a run of at
    least ``min_run`` inliers with no gap wider than ``max_gap`` along the line."""
    kk, ii = np.nonzero(w)
    out = np.zeros_like(w)
    if len(kk) == 0:
        return out
    u = along[kk, ii]
    order = np.lexsort((u, kk))
    us, ks, iis = u[order], kk[order], ii[order]
    gap = np.empty(len(us), dtype=bool)
    gap[0] = True
    np.greater(us[1:] - us[:-1], max_gap, out=gap[1:])
    gap[1:] |= ks[1:] != ks[:-1]
    run = np.cumsum(gap) - 1
    good = np.bincount(run)[run] >= min_run
    out[ks[good], iis[good]] = True
    return out


def unshared(w: np.ndarray, votes: np.ndarray, max_shared: float) -> np.ndarray:
    """The reference: the rows of ``w`` (strongest first, by inlier count then votes)
    that do not share more than ``max_shared`` of their inliers with a stronger kept row."""
    count = w.sum(axis=1)
    order = np.lexsort((-votes, -count))
    kept: list[int] = []
    for j in range(len(order)):
        if all(np.count_nonzero(w[order[i]] & w[order[j]]) <= max_shared * count[order[j]]
               for i in kept):
            kept.append(j)
    return order[kept].astype(np.intp)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    k=st.integers(0, 5),
    n=st.integers(0, 60),
    order=st.sampled_from(["ascending", "descending", "shuffled", "ties"]),
    max_gap=st.sampled_from([0.05, 0.2, 1.0]),
    min_run=st.integers(1, 6),
)
def test_in_runs_rows_equals_the_reference(
    seed: int, k: int, n: int, order: str, max_gap: float, min_run: int
) -> None:
    """The runs of the compiled refinement (an insertion sort from the scan order) are
    those of a lexsort, whatever the order of the points along the line."""
    from localizers.hough import _kernels as hk

    rng = np.random.default_rng(seed)
    along = np.cumsum(rng.exponential(0.1, (k, n)), axis=1)
    if order == "descending":
        along = along[:, ::-1]
    elif order == "shuffled":
        along = rng.permuted(along, axis=1)
    elif order == "ties":
        along = np.round(along * 5.0) / 5.0
    along = np.ascontiguousarray(along)
    w = rng.random((k, n)) < 0.7
    want = in_runs(along, w, max_gap, min_run)
    assert np.array_equal(hk._in_runs_rows(along, w, max_gap, min_run), want)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    k=st.integers(0, 7),
    n=st.integers(1, 40),
    max_shared=st.sampled_from([0.0, 0.3, 0.5, 1.0]),
)
def test_unshared_of_equals_the_reference(seed: int, k: int, n: int, max_shared: float) -> None:
    """The side-lobe rule on a subset of rows, without copying them: the reference's
    of ``w[rows]``, ties of inliers and of votes included."""
    from localizers.hough import _kernels as hk

    rng = np.random.default_rng(seed)
    w = rng.random((k, n)) < rng.uniform(0.1, 0.9)
    votes = rng.integers(8, 11, k).astype(np.int64)  # many ties
    rows = np.flatnonzero(rng.random(k) < 0.8).astype(np.int64)
    want = rows[unshared(w[rows], votes[rows], max_shared)]
    assert np.array_equal(hk._unshared_of(w, votes, rows, max_shared), want)


def test_packed_params_follow_the_params_object() -> None:
    """One transform, two parameter sets in turn: each call uses its own."""
    pts = scene(7, 3, 20, 0.01)
    ht = HoughTransform(D_THETA, D_RHO)
    loose = LineParams(8, 0.05, 2, 30, 0.02, 3.0, 4, 8, 0.2, 0.5, 0.5, 5)
    strict = LineParams(8, 0.05, 2, 1, 0.02, 3.0, 4, 8, 0.2, 0.5, 0.5, 5)
    for params in (loose, strict, loose, None):
        want, _, _ = detect_lines(pts, ht, params)
        assert_same(want, find_lines(pts, ht, params))
    assert len(find_lines(pts, ht, strict)) == 1
    assert len(find_lines(pts, ht, loose)) > 1


@settings(max_examples=60, deadline=None)
@given(
    a=st.lists(st.floats(-3.0, 3.0), min_size=9, max_size=9),
    d=st.lists(st.floats(0.1, 5.0), min_size=3, max_size=3),
)
def test_small_inverses_equal_numpy(a: list[float], d: list[float]) -> None:
    """The written-out 3 x 3 and 2 x 2 inverses of the displacement solve are
    ``np.linalg.inv`` to rounding (on well-conditioned matrices, as the solve's are)."""
    from localizers.hough import _track_kernels as hk

    m = np.array(a).reshape(3, 3)
    j = m @ m.T + np.diag(d)  # symmetric positive definite, as the information is
    np.testing.assert_allclose(hk._inv3(j), np.linalg.inv(j), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(hk._inv2(j[:2, :2]), np.linalg.inv(j[:2, :2]), rtol=1e-9,
                               atol=1e-12)


@pytest.mark.parametrize("size", [2, 3])
def test_a_singular_matrix_is_refused_by_the_small_inverses(size: int) -> None:
    from localizers.hough import _track_kernels as hk

    inv = hk._inv3 if size == 3 else hk._inv2
    with pytest.raises(np.linalg.LinAlgError, match="Matrix is singular to machine precision"):
        inv(np.ones((size, size)))


@pytest.mark.parametrize("keys", TRACK_KEYS, ids=["defaults", "angle-gate"])
@pytest.mark.parametrize("map_name", ["spl-2020", "office"])
def test_the_compiled_tracking_counts_the_points_on_its_matched_lines(
    map_name: str, keys: dict[str, float]
) -> None:
    """``track_lines`` counts, in ``track_kernel``, the points on the lines it matched,
    as numpy counts them from the match it returns; and it hands the match back with the
    types of :class:`Match`."""
    fm = load_map(MAPS / f"{map_name}.yaml")
    loc = HoughLocalizer("hough", HoughConfig(**keys), fm)  # type: ignore[arg-type]
    rng = np.random.default_rng(5)
    cov = np.diag([0.15**2, 0.15**2, math.radians(7.0) ** 2])
    seen = set()
    for _ in range(30):
        true = _random_pose(fm, rng)
        pts = simulate_scan(loc.ref, true, rng, 360, 0.02, 0.2, 0.3, max_range=6.0)
        pts = np.ascontiguousarray(loc.usable(pts))
        lines = loc.lines(pts)
        if len(lines) == 0:
            continue
        prior = true + np.array([rng.normal(0, 0.1), rng.normal(0, 0.1), rng.normal(0, 0.07)])
        vis = visible_segments(loc.ref, prior[:2], loc.config.max_range_m)
        got = track_lines(loc.tracking, lines, pts, (prior, cov), vis, loc._pass_params)
        match, disp, n_on = got.match, got.displacement, got.n_on
        assert match.obs.dtype == np.intp
        assert match.flip.dtype == np.bool_
        assert n_on == int(np.count_nonzero(lines.inliers[match.obs].any(axis=0)))
        seen.add("none" if disp is None else "full" if disp.full else "partial")
        if disp is not None:
            assert n_on > 0
    assert {"full", "partial"} <= seen  # real fixes of both kinds were counted


def test_usable_keeps_the_points_in_range() -> None:
    """``usable`` drops the points beyond ``max_range_m`` and hands the array itself back
    when none is."""
    loc = HoughLocalizer("hough", HoughConfig(max_range_m=2.0),
                         load_map(MAPS / "spl-2020.yaml"))
    pts = np.array([[1.0, 1.0], [3.0, 0.0], [0.0, -2.0], [1.5, 1.5]])
    assert loc.usable(pts).tolist() == [[1.0, 1.0], [0.0, -2.0]]
    near = pts[[0, 2]]
    assert loc.usable(near) is near
