"""Benchmark of the global matching's scoring on a large map (issue 17): grid vs exact.

A synthetic building of 40 m x 30 m, rooms 5 m x 6 m, its walls in pieces of 0.1-0.4 m
(about 2,000 segments, as a map built from real scans has them; Acapulco's has 2,882).
Seeded scans: 360 points, half on the walls of the robot's room (4 cm noise), half
anywhere within 9 m (many seen through walls). Timed in the same run:

- :func:`~localizers.hough.scoring.score_poses` of the shortlist (32 poses x 90 points,
  ``medium_tol`` 0.12 m) and of one pose on every point (``score_tol`` 0.06 m): the cells
  of :class:`~localizers.hough.scoring.ScoreGrids` (compiled) against ``exact=True``
  (every segment and every wall); the largest score difference is printed beside;
- the coarse scoring of 100,000 hypotheses x 60 points on the map's ``NearGrid``: the
  compiled :func:`~localizers.hough.scoring.coarse_scores_at` against the (H, n) array
  lookups of :func:`~localizers.hough.scoring.coarse_scores`.

Run: ``.venv/bin/python -m bench scoring``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from fusion.geometry import transform_points_by
from fusion.sim.scanned_walls import scanned_walls
from fusion.types import FieldMap, FloatArray
from localizers.hough.refmap import ReferenceMap, build_reference
from localizers.hough.scoring import (
    coarse_scores,
    coarse_scores_at,
    near_grid,
    score_grids,
    score_poses,
)

TARGET_SCORE_RATIO = 10.0
"""score_poses on the grid at least this many times faster than exact, on this map."""
TARGET_COARSE_RATIO = 3.0
"""The compiled coarse scoring at least this many times faster than the array lookups."""


def building(width: float = 40.0, depth: float = 30.0, seed: int = 0) -> FieldMap:
    """Rooms of 5 m x 6 m, walls in pieces of 0.1-0.4 m, 3 % of the pieces missing."""
    walls = [((0.0, float(y)), (width, float(y))) for y in np.arange(0.0, depth + 1e-9, 6.0)]
    walls += [((float(x), 0.0), (float(x), depth)) for x in np.arange(0.0, width + 1e-9, 5.0)]
    return FieldMap("building", scanned_walls(walls, np.random.default_rng(seed)))


def scan(rng: np.random.Generator, fm: FieldMap, pose: FloatArray, n: int) -> FloatArray:
    """``n`` points (``base`` frame): half on the segments within 2.6 m (in x and y) of
    ``pose``, 4 cm noise, half at random within 9 m."""
    mid = 0.5 * (fm.seg_start + fm.seg_end)
    near = np.flatnonzero(np.all(np.abs(mid - pose[:2]) <= 2.6, axis=1))
    k = near[rng.integers(0, len(near), n // 2)]
    t = rng.uniform(0.0, 1.0, len(k))[:, None]
    on = fm.seg_start[k] + t * (fm.seg_end[k] - fm.seg_start[k]) + rng.normal(0, 0.04,
                                                                                (len(k), 2))
    ang = rng.uniform(-math.pi, math.pi, n - len(k))
    r = rng.uniform(0.3, 9.0, len(ang))
    anywhere = pose[:2] + np.column_stack([r * np.cos(ang), r * np.sin(ang)])
    p = np.vstack([on, anywhere]) - pose[:2]
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.column_stack([c * p[:, 0] + s * p[:, 1], -s * p[:, 0] + c * p[:, 1]])


def best_of(f: Callable[[], object], repeat: int) -> float:
    """Seconds of the fastest of ``repeat`` calls (the machine is shared)."""
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        f()
        best = min(best, time.perf_counter() - t0)
    return best


def line(name: str, value: str, target: str, ok: bool | None) -> None:
    verdict = "" if ok is None else ("PASS" if ok else "FAIL")
    print(f"  {name:<58} {value:>18}   target {target:<10} {verdict}")


def score_case(ref: ReferenceMap, pts: FloatArray, poses: FloatArray, tol: float,
               label: str) -> bool:
    grid = score_poses(ref, pts, poses, tol)  # compiles or loads the kernel
    exact = score_poses(ref, pts, poses, tol, exact=True)
    t_grid = best_of(lambda: score_poses(ref, pts, poses, tol), 5)
    t_exact = best_of(lambda: score_poses(ref, pts, poses, tol, exact=True), 2)
    ratio = t_exact / t_grid
    ok = ratio >= TARGET_SCORE_RATIO
    line(f"score_poses {label}: exact / grid",
         f"{1e3 * t_exact:.1f} / {1e3 * t_grid:.2f} ms", "", None)
    line("  ratio (same run)", f"{ratio:.1f}x", f">= {TARGET_SCORE_RATIO:.0f}x", ok)
    line("  largest score difference (1 point = 1/N)",
         f"{float(np.max(np.abs(grid - exact))):.4f}", f"<= {1.0 / len(pts):.4f}",
         bool(np.max(np.abs(grid - exact)) <= 1.0 / len(pts) + 1e-12))
    return ok


def main() -> None:
    rng = np.random.default_rng(17)
    fm = building()
    t0 = time.perf_counter()
    ref = build_reference(fm)
    t_ref = time.perf_counter() - t0
    t0 = time.perf_counter()
    score_grids(ref, 0.12)
    t_cells = time.perf_counter() - t0
    print(f"Global matching's scoring on a building of {len(fm.segments)} segments "
          f"(40 m x 30 m); build_reference {t_ref:.1f} s, score grids {1e3 * t_cells:.0f} ms "
          "(first call: includes loading the compiled kernel)")
    truth = np.array([12.5, 9.0, 0.4])
    pts = scan(rng, fm, truth, 360)
    shortlist = np.vstack([truth, np.column_stack([
        rng.uniform(0, 40, 31), rng.uniform(0, 30, 31), rng.uniform(-math.pi, math.pi, 31)])])
    score_case(ref, pts[::4], shortlist, 0.12, "32 poses x 90 points")
    score_case(ref, pts, truth[None, :], 0.06, "1 pose x 360 points")
    grid = near_grid(ref, 0.15)
    hyp = np.column_stack([rng.uniform(-2, 42, 100_000), rng.uniform(-2, 32, 100_000),
                           rng.uniform(-math.pi, math.pi, 100_000)])
    sub = pts[::6]
    coarse_scores_at(ref, hyp[:10], sub, 0.15, grid)  # compiles or loads the kernel

    def arrays() -> None:
        px, py = transform_points_by(hyp, sub)
        coarse_scores(ref, px, py, 0.15, grid)

    t_comp = best_of(lambda: coarse_scores_at(ref, hyp, sub, 0.15, grid), 3)
    t_arr = best_of(arrays, 2)
    ratio = t_arr / t_comp
    line(f"coarse scoring {len(hyp)} hyp x {len(sub)} pts: arrays / compiled",
         f"{1e3 * t_arr:.0f} / {1e3 * t_comp:.0f} ms", "", None)
    line("  ratio (same run)", f"{ratio:.1f}x", f">= {TARGET_COARSE_RATIO:.0f}x",
         ratio >= TARGET_COARSE_RATIO)


if __name__ == "__main__":
    main()
