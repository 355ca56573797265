"""Landmark triangulation: accuracy and speed on three goal posts at 2-4 m; association
on snapshots of the F-2000 goal posts.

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

Snapshots (issue 19): random single snapshots of the goal posts of the shipped F-2000 map
(configs/maps/robocup-f2000-1999.yaml: two yellow, two blue posts, seen with their colour
and no id, so association is measured) from poses uniform on the field (the robot's
centre at least 0.25 m inside the boards, any heading), bearing sigma 1.5 deg, range
sigma 8 %, localized by ``fusion locate``'s entry point without a guess (global mode).
Three visibility models: every post all around; all around with each post hidden with
probability 0.3 (other robots in the way: one post of a pair unseen, one of each colour);
a 90-degree field of view (at most the two posts of one goal). Per scene the Cramer-Rao
bound is the inverse Fisher information of the observations with the TRUE association at
the true pose. Reported: the shares of fixes, ambiguous poses and none; the wrong
associations (a pose that is not the true association's solution, with every
observation or one left out); RMS error / RMS bound over the fixes (target <= 1.2 on the
held-out seeds), the per-scene RMS of error / bound (every scene weighs alike), and the
ratio had the ambiguous poses been taken as fixes. Nothing is tuned on the figures: the
gates are chi-square quantiles of the noise model; the tuning seeds (101, 102) are the
ones looked at while building, the held-out seeds (201, 202) never were.

Run: ``.venv/bin/python -m bench landmarks``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from bench.paths import F2000
from fusion.geometry import compose, wrap_angle
from fusion.maps import load_map
from fusion.types import (
    Estimate,
    FieldMap,
    LandmarkObservation,
    LandmarksRecord,
    Pose,
    ReportStatus,
)
from localizers.landmarks import LandmarksConfig, locate_from_snapshot, triangulate
from localizers.landmarks.triangulation import _obs_arrays, _single_batched

SIGMA_B = math.radians(1.5)
SIGMA_R_REL = 0.08
TRIALS = 3000
TARGET_POS_M = 0.05
TARGET_HEADING_DEG = 1.0
TARGET_US = 200.0
FOV_90 = math.radians(90.0)
ROBOT_RADIUS_M = 0.25
SNAP_TRIALS = 3000
TUNING_SEEDS = (101, 102)
HELD_OUT_SEEDS = (201, 202)
TARGET_RATIO = 1.2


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


def tracked(field_map: FieldMap, detect: float, seeds: tuple[int, ...], trials: int,
            cfg: LandmarksConfig, sigma_m: float, sigma_deg: float
            ) -> tuple[int, int, int, int, int]:
    """Track mode on the same snapshots (all around, posts hidden w.p. ``1 - detect``): the
    guess is the true pose plus an error drawn from its covariance (``sigma_m`` per axis,
    ``sigma_deg``). Returns the scenes with >= 2 posts, the fixes, the ambiguous poses,
    and the wrong associations among each."""
    C = np.diag([sigma_m ** 2, sigma_m ** 2, math.radians(sigma_deg) ** 2])
    scenes = fixed = amb = wrong = wrong_amb = 0
    for seed in seeds:
        rng = np.random.default_rng(seed)
        for _ in range(trials):
            true, idx, obs = _snapshot(rng, field_map, 2 * math.pi, detect)
            if idx.size < 2:
                continue
            scenes += 1
            guess = Estimate(0.0, Pose.from_array(true + rng.multivariate_normal(np.zeros(3), C)),
                             C)
            rep = locate_from_snapshot(field_map, [LandmarksRecord(0.0, tuple(obs))],
                                       config=cfg, guess=guess)
            if rep.status is not ReportStatus.POSE or rep.pose is None:
                continue
            bad = not _true_association(rep.pose.to_array(), field_map.lm_position[idx], obs,
                                        cfg)
            if rep.quality.get("ambiguous"):
                amb += 1
                wrong_amb += bad
            else:
                fixed += 1
                wrong += bad
    return scenes, fixed, amb, wrong, wrong_amb


VISIBILITY = (
    ("all-around, every post", 2 * math.pi, 1.0),
    ("all-around, each post hidden w.p. 0.3", 2 * math.pi, 0.7),
    ("90-deg field of view", FOV_90, 1.0),
)
"""The visibility models of the snapshots: name, field of view, detection probability."""


def _snapshot_figures() -> bool:
    """Print the snapshot figures on the tuning and the held-out seeds; True when the
    held-out fixes are within :data:`TARGET_RATIO` of the bound in every model."""
    field_map = load_map(F2000)
    cfg = LandmarksConfig(bearing_sigma_deg=1.5, range_sigma_rel=SIGMA_R_REL,
                          range_sigma_min_m=1e-3)
    print(f"single snapshots of the goal posts of {field_map.name} (colour, no id; bearing"
          f" sigma 1.5 deg, range sigma 8 %), global mode, {SNAP_TRIALS} poses per seed"
          f" uniform on the field; Cramer-Rao bound of each scene from the true"
          f" association; target on the held-out seeds: RMS <= {TARGET_RATIO:g} x bound")
    ok = True
    for label, seeds in (("tuning", TUNING_SEEDS), ("held-out", HELD_OUT_SEEDS)):
        print(f"  {label} seeds {', '.join(map(str, seeds))}:")
        for name, fov, detect in VISIBILITY:
            f = snapshots(field_map, fov, detect, seeds, SNAP_TRIALS, cfg)
            passed = f.ratio_pos <= TARGET_RATIO and f.ratio_head <= TARGET_RATIO
            if label == "held-out":
                ok = ok and passed
            share = 100.0 / max(f.scenes, 1)
            print(f"    {name}: {f.scenes} scenes with >= 2 posts; fixes"
                  f" {share * f.fixed:.1f} %, ambiguous {share * f.ambiguous:.1f} %,"
                  f" none {share * f.none:.1f} %; wrong association"
                  f" {100 * f.wrong / max(f.fixed, 1):.2f} % of the fixes"
                  f" ({100 * f.wrong_ambiguous / max(f.ambiguous, 1):.1f} % of the ambiguous)")
            print(f"      fixes: RMS {100 * f.rms_pos:.1f} cm / bound {100 * f.bound_pos:.1f} cm"
                  f" = {f.ratio_pos:.2f}, {math.degrees(f.rms_head):.2f} deg / bound"
                  f" {math.degrees(f.bound_head):.2f} deg = {f.ratio_head:.2f}"
                  + (f"  {'PASS' if passed else 'FAIL'}" if label == "held-out" else "")
                  + f"; per scene (error / bound, RMS) {f.norm_pos:.2f}, {f.norm_head:.2f};"
                  f" ambiguous poses taken as fixes: {f.all_ratio_pos:.2f}, {f.all_ratio_head:.2f}")
    print("  (informative, no target) track mode on the held-out snapshots, posts hidden"
          " w.p. 0.3, the guess off by its own sigma (greedy association per observation):")
    for sigma_m, sigma_deg in ((0.1, 3.0), (0.3, 10.0)):
        n, fixed, amb, wrong, wrong_amb = tracked(field_map, 0.7, HELD_OUT_SEEDS, SNAP_TRIALS,
                                                  cfg, sigma_m, sigma_deg)
        print(f"    guess sigma {sigma_m:g} m, {sigma_deg:g} deg: fixes {100 * fixed / n:.1f} %"
              f" (wrong {100 * wrong / max(fixed, 1):.2f} %), ambiguous {100 * amb / n:.1f} %"
              f" (the nearest-prediction pick wrong in {100 * wrong_amb / max(amb, 1):.1f} %)")
    return ok


def _time(fn: Callable[[], object], reps: int) -> float:
    """Best of 5 batches, microseconds per call."""
    best = math.inf
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(reps):
            fn()
        best = min(best, (time.perf_counter() - t0) / reps * 1e6)
    return best

# --------------------------------------------------------------------------- snapshots



@dataclass(frozen=True, slots=True)
class SnapshotFigures:
    """Figures of one set of snapshots (one visibility model, one seed list).

    ``scenes`` counts the snapshots whose true association determines the pose (>= 2
    posts seen); of those, ``fixed`` got a pose not flagged ambiguous, ``ambiguous`` a pose
    flagged ambiguous (a user takes it as a candidate list, not a fix), the rest none.
    ``wrong`` and ``wrong_ambiguous`` count the poses whose association is not the true
    one. The RMS errors and the RMS Cramer-Rao bound are over the same scenes: the fixes
    (``rms_*``, ``bound_*``) and every pose, ambiguous ones included (``all_*``). The
    RMS is dominated by the scenes of weak geometry (far posts), where the bound is loose
    (the estimator is biased there: the pose is known to be on the field); ``norm_*``
    weighs every scene alike, and shows a wrong association wherever it is."""

    scenes: int
    fixed: int
    ambiguous: int
    wrong: int
    wrong_ambiguous: int
    rms_pos: float  # metres
    rms_head: float  # radians
    bound_pos: float
    bound_head: float
    all_ratio_pos: float
    all_ratio_head: float
    norm_pos: float  # sqrt(mean(error^2 / bound)) over the fixes: each scene weighs alike
    norm_head: float

    @property
    def none(self) -> int:
        return self.scenes - self.fixed - self.ambiguous

    @property
    def ratio_pos(self) -> float:
        return self.rms_pos / self.bound_pos if self.bound_pos > 0 else math.inf

    @property
    def ratio_head(self) -> float:
        return self.rms_head / self.bound_head if self.bound_head > 0 else math.inf


def _crb(true: np.ndarray, P: np.ndarray) -> np.ndarray | None:
    """Cramer-Rao bound (3, 3) of ``field_T_base`` from range-bearing observations of the
    posts ``P`` (n, 2) with the true association: the inverse Fisher information
    ``(J^T W J)^-1`` at the true pose, bearing sigma 1.5 deg, range sigma 8 % of the true
    range; None when the information is singular."""
    dx, dy = P[:, 0] - true[0], P[:, 1] - true[1]
    q = dx * dx + dy * dy
    r = np.sqrt(q)
    jb = np.stack([dy / q, -dx / q, -np.ones_like(q)], axis=-1) / SIGMA_B
    jr = np.stack([-dx / r, -dy / r, np.zeros_like(q)], axis=-1) / (SIGMA_R_REL * r)[:, None]
    J = np.vstack([jb, jr])
    info = J.T @ J
    if np.linalg.cond(info) > 1e12:
        return None
    return np.asarray(np.linalg.inv(info))


def _snapshot(rng: np.random.Generator, field_map: FieldMap, fov: float, detect: float
              ) -> tuple[np.ndarray, np.ndarray, list[LandmarkObservation]]:
    """A random pose on the field (the robot's centre at least its radius inside the
    boards), the indices of the goal posts seen (bearing inside ``fov``, each detected
    with probability ``detect``: another robot may hide it), and their noisy
    observations: colour, no id, bearing sigma 1.5 deg, range sigma 8 %."""
    xmin, ymin, xmax, ymax = field_map.bounds()
    m = ROBOT_RADIUS_M
    true = np.array([rng.uniform(xmin + m, xmax - m), rng.uniform(ymin + m, ymax - m),
                     rng.uniform(-math.pi, math.pi)])
    posts = np.array([i for i, lm in enumerate(field_map.landmarks) if lm.kind == "goal_post"])
    xl, yl = _local(true, field_map.lm_position[posts])
    bearing = np.arctan2(yl, xl)
    seen = (np.abs(bearing) <= fov / 2 + 1e-12) & (rng.uniform(size=posts.size) < detect)
    idx = posts[seen]
    b = bearing[seen] + rng.normal(0.0, SIGMA_B, idx.size)
    r = np.hypot(xl, yl)[seen] * (1.0 + rng.normal(0.0, SIGMA_R_REL, idx.size))
    obs = [LandmarkObservation("goal_post", float(bb), float(rr), None,
                               field_map.landmarks[i].color)
           for bb, rr, i in zip(b.tolist(), r.tolist(), idx.tolist(), strict=True)]
    return true, idx, obs


def _true_association(est: np.ndarray, P: np.ndarray, obs: list[LandmarkObservation],
                      cfg: LandmarksConfig) -> bool:
    """Whether the pose ``est`` is the true association's solution: with every
    observation, or with one left out (global mode's outlier rejection)."""
    b = np.array([o.bearing for o in obs])
    r = np.array([o.range for o in obs])
    subsets = [np.ones(len(obs), dtype=bool)]
    if len(obs) >= 3:
        subsets += [np.arange(len(obs)) != i for i in range(len(obs))]
    return any(np.allclose(triangulate(P[k], b[k], r[k], config=cfg).pose, est, atol=1e-6)
               for k in subsets)


def snapshots(field_map: FieldMap, fov: float, detect: float, seeds: tuple[int, ...],
              trials: int, cfg: LandmarksConfig) -> SnapshotFigures:
    """Localize ``trials`` random snapshots per seed with ``fusion locate``'s entry point
    (global mode: no guess) and compare with the Cramer-Rao bound of each scene."""
    rows: list[tuple[float, float, float, float, bool, bool]] = []
    scenes = 0
    for seed in seeds:
        rng = np.random.default_rng(seed)
        for _ in range(trials):
            true, idx, obs = _snapshot(rng, field_map, fov, detect)
            bound = _crb(true, field_map.lm_position[idx]) if idx.size >= 2 else None
            if bound is None:
                continue
            scenes += 1
            rep = locate_from_snapshot(field_map, [LandmarksRecord(0.0, tuple(obs))],
                                       config=cfg)
            if rep.status is not ReportStatus.POSE or rep.pose is None:
                continue
            est = rep.pose.to_array()
            right = _true_association(est, field_map.lm_position[idx], obs, cfg)
            rows.append((math.hypot(est[0] - true[0], est[1] - true[1]),
                         wrap_angle(float(est[2] - true[2])),
                         float(bound[0, 0] + bound[1, 1]), float(bound[2, 2]),
                         bool(rep.quality.get("ambiguous")),
                         not right))
    a = np.array(rows, dtype=np.float64).reshape(-1, 6)
    amb, wrong = a[:, 4] > 0, a[:, 5] > 0
    fix = a[~amb]

    def rms(v: np.ndarray) -> float:
        return float(np.sqrt(np.mean(v * v))) if v.size else math.nan

    def ratios(s: np.ndarray) -> tuple[float, float]:
        return (rms(s[:, 0]) / math.sqrt(float(np.mean(s[:, 2]))) if len(s) else math.nan,
                rms(s[:, 1]) / math.sqrt(float(np.mean(s[:, 3]))) if len(s) else math.nan)

    all_p, all_h = ratios(a)
    return SnapshotFigures(
        scenes, len(fix), int(amb.sum()), int((wrong & ~amb).sum()), int((wrong & amb).sum()),
        rms(fix[:, 0]), rms(fix[:, 1]),
        math.sqrt(float(np.mean(fix[:, 2]))) if len(fix) else math.nan,
        math.sqrt(float(np.mean(fix[:, 3]))) if len(fix) else math.nan,
        all_p, all_h, rms(fix[:, 0] / np.sqrt(fix[:, 2])), rms(fix[:, 1] / np.sqrt(fix[:, 3])))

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

    ok_snap = _snapshot_figures()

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
    print(f"landmarks: {'PASS' if ok_pos and ok_head and ok_t and ok_snap else 'FAIL'}")


if __name__ == "__main__":
    main()
