"""Landmark triangulation: accuracy and speed on three goal posts at 2-4 m.

Targets (issue 4): with bearing sigma 1.5 deg and range sigma 8 %, the median position
error <= 5 cm and the median heading error <= 1 deg; one triangulation <= 200 us.

Scenario: for each trial a random robot pose and three posts at independent, uniformly
random bearings all around the robot (the robot turns its camera) and ranges uniform in
2-4 m; ids are known (association is not measured here). A second, informative scenario
puts the three posts inside a 90-degree field of view (no target: the geometry is
weaker). Each scenario also prints the Cramer-Rao bound on the same scenes (errors drawn from the
covariance at the true pose): with three posts at 2-4 m, one bearing at 3 m is already
7.9 cm laterally, and the bound's median is about 10 cm, so the 5 cm position target
cannot be met by any unbiased estimator in this scenario; the figure to watch is the
ratio estimator / bound (1.0 is optimal). Timing: :func:`localizers.landmarks.triangulate`
on one set of observations (the scalar single-hypothesis path), against a reference
measured in the same run, ``numpy.linalg.lstsq`` on a 6x3 system; for information, the
same solve by the batched path global mode uses (H = 1), and a bearing-only
triangulation (its initial heading scan is vectorized numpy).

Run: ``.venv/bin/python -m bench landmarks``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from fusion.geometry import compose, wrap_angle
from localizers.landmarks import LandmarksConfig, triangulate
from localizers.landmarks.triangulation import _obs_arrays, _single_batched

SIGMA_B = math.radians(1.5)
SIGMA_R_REL = 0.08
TRIALS = 3000
TARGET_POS_M = 0.05
TARGET_HEADING_DEG = 1.0
TARGET_US = 200.0


def _scene(rng: np.random.Generator, fov: float) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                          np.ndarray, np.ndarray]:
    """A true pose, the posts' field positions and noisy bearings/ranges (base frame)."""
    true = np.array([rng.uniform(-3, 3), rng.uniform(-2, 2), rng.uniform(-math.pi, math.pi)])
    bearing = rng.uniform(-fov / 2, fov / 2, 3)
    rng_m = rng.uniform(2.0, 4.0, 3)
    local = np.stack([rng_m * np.cos(bearing), rng_m * np.sin(bearing), np.zeros(3)], axis=-1)
    P = compose(true, local)[:, :2]
    b = bearing + rng.normal(0.0, SIGMA_B, 3)
    r = rng_m * (1.0 + rng.normal(0.0, SIGMA_R_REL, 3))
    return true, P, b, r, rng_m


def _accuracy(fov: float, seed: int) -> tuple[float, float, float, float, float, float]:
    """Median position/heading errors, 95th percentile, rejected fraction, and the
    medians a Cramer-Rao-efficient estimator would reach on the same scenes."""
    rng = np.random.default_rng(seed)
    cfg = LandmarksConfig(bearing_sigma_deg=1.5, range_sigma_rel=SIGMA_R_REL,
                          range_sigma_min_m=1e-3)
    pos, head, bound_pos, bound_head = [], [], [], []
    failed = 0
    for _ in range(TRIALS):
        true, P, b, r, _ = _scene(rng, fov)
        fix = triangulate(P, b, r, config=cfg)
        # the bound: the covariance at the true pose, from exact observations
        xl, yl = _local(true, P)
        exact = triangulate(P, np.arctan2(yl, xl), np.hypot(xl, yl), config=cfg)
        e = rng.multivariate_normal(np.zeros(3), exact.cov)
        bound_pos.append(math.hypot(e[0], e[1]))
        bound_head.append(abs(math.degrees(e[2])))
        if not fix.ok:
            failed += 1
            continue
        pos.append(math.hypot(fix.pose[0] - true[0], fix.pose[1] - true[1]))
        head.append(abs(math.degrees(wrap_angle(float(fix.pose[2] - true[2])))))
    return (float(np.median(pos)), float(np.median(head)), float(np.percentile(pos, 95)),
            failed / TRIALS, float(np.median(bound_pos)), float(np.median(bound_head)))


def _local(true: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact robot-frame coordinates (x, y) of the field points ``P`` seen from ``true``."""
    c, s = math.cos(true[2]), math.sin(true[2])
    d = P - true[:2]
    return c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]


def _time(fn: Callable[[], object], reps: int) -> float:
    """Best of 5 batches, microseconds per call."""
    best = math.inf
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(reps):
            fn()
        best = min(best, (time.perf_counter() - t0) / reps * 1e6)
    return best


def main() -> None:
    med_pos, med_head, p95, failed, crb_pos, crb_head = _accuracy(2 * math.pi, seed=1)
    ok_pos, ok_head = med_pos <= TARGET_POS_M, med_head <= TARGET_HEADING_DEG
    print(f"three posts at 2-4 m all around, bearing sigma 1.5 deg, range sigma 8 %,"
          f" {TRIALS} trials:")
    print(f"  median position error  {100 * med_pos:6.2f} cm   (target <= 5 cm)"
          f"   {'PASS' if ok_pos else 'FAIL'}")
    print(f"  median heading error   {med_head:6.3f} deg  (target <= 1 deg)"
          f"  {'PASS' if ok_head else 'FAIL'}")
    print(f"  95th pct position error {100 * p95:5.2f} cm; rejected (unobservable or"
          f" residual) {100 * failed:.2f} %")
    print(f"  Cramer-Rao bound on the same scenes: median {100 * crb_pos:.2f} cm,"
          f" {crb_head:.3f} deg (no unbiased estimator does better); estimator / bound ="
          f" {med_pos / crb_pos:.2f} (position), {med_head / crb_head:.2f} (heading)")
    f_pos, f_head, f_p95, f_failed, _, _ = _accuracy(math.radians(90.0), seed=2)
    print(f"  (informative, no target) posts inside a 90-deg field of view: median"
          f" {100 * f_pos:.2f} cm, {f_head:.3f} deg, 95th pct {100 * f_p95:.1f} cm,"
          f" rejected {100 * f_failed:.2f} %")

    rng = np.random.default_rng(7)
    _, P, b, r, _ = _scene(rng, 2 * math.pi)
    cfg = LandmarksConfig()
    A = rng.normal(size=(6, 3))
    y = rng.normal(size=6)
    reps = 2000
    t_tri = _time(lambda: triangulate(P, b, r, config=cfg), reps)
    t_ref = _time(lambda: np.linalg.lstsq(A, y, rcond=None), reps)
    obs = _obs_arrays(b, r, cfg.use_ranges)
    t_batch = _time(lambda: _single_batched(P, obs, cfg, None, math.radians(3.0)), reps // 4)
    t_bear = _time(lambda: triangulate(P, b, None, config=cfg), reps // 4)
    ok_t = t_tri <= TARGET_US
    print(f"one triangulation        {t_tri:6.1f} us   (target <= 200 us)"
          f"  {'PASS' if ok_t else 'FAIL'}")
    print(f"  reference: numpy.linalg.lstsq 6x3 {t_ref:.1f} us;"
          f" triangulation = {t_tri / t_ref:.1f} x reference")
    print(f"  (informative) the same solve by the batched path (H = 1, global mode's):"
          f" {t_batch:.1f} us = {t_batch / t_tri:.1f} x; bearing-only triangulation"
          f" {t_bear:.1f} us")
    print(f"landmarks: {'PASS' if ok_pos and ok_head and ok_t else 'FAIL'}")


if __name__ == "__main__":
    main()
