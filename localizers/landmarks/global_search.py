"""Global mode: every consistent assignment solved together, the distinct poses ranked.

The assignments of :func:`~localizers.landmarks.association._assignments` are solved in
one vectorized Gauss-Newton and ranked by their residual; the distinct candidates (poses
farther apart than ``same_pose_m`` or ``same_pose_deg``) are reported, best first.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fusion.geometry import angle_diff
from fusion.types import FieldMap, LandmarkObservation, Pose
from localizers.landmarks.association import _assignments, _compatible
from localizers.landmarks.config import LandmarksConfig
from localizers.landmarks.triangulation import (
    Fix,
    _obs_arrays,
    _observable,
    _residual,
    _solve_assignments,
    solve,
)

__all__ = ["GlobalResult", "search_global"]


@dataclass(frozen=True, slots=True, eq=False)
class GlobalResult:
    """The best fix of global mode (None when nothing was solved), the distinct candidate
    poses with their scores (best first), the assignments solved, the observations left
    out, and whether a second candidate scores close to the best."""

    fix: Fix | None
    candidates: tuple[tuple[Pose, float], ...]
    hypotheses: int
    unmatched: int
    ambiguous: bool


def search_global(observations: Sequence[LandmarkObservation], field_map: FieldMap,
                  cfg: LandmarksConfig, heading: float | None, heading_sigma: float
                  ) -> GlobalResult:
    """Try every consistent assignment; rank the distinct solutions."""
    n = len(observations)
    if n == 0 or not field_map.landmarks:
        return GlobalResult(None, (), 0, n, False)
    compat = _compatible(observations, field_map)
    keep, A, unmatched = _assignments(compat, cfg.max_hypotheses)
    b = np.array([observations[i].bearing for i in keep.tolist()], dtype=np.float64)
    r = np.array([observations[i].range if observations[i].range is not None else np.nan
                  for i in keep.tolist()], dtype=np.float64)
    obs = _obs_arrays(b, r, cfg.use_ranges)
    if len(A) == 0 or not _observable(obs, heading):
        fix = solve(np.zeros((obs.n, 2)), b, r, config=cfg, heading=heading,
                    heading_sigma=heading_sigma) if not _observable(obs, heading) else None
        return GlobalResult(fix, (), len(A), unmatched, False)
    L = field_map.lm_position[A]  # (H, k, 2)
    batch, cov, regular, gdop = _solve_assignments(L, obs, cfg, heading, heading_sigma)
    res = _residual(batch.chi2, batch.m)
    xmin, ymin, xmax, ymax = field_map.bounds()
    mg = cfg.field_margin_m
    inside = ((batch.x[:, 0] >= xmin - mg) & (batch.x[:, 0] <= xmax + mg)
              & (batch.x[:, 1] >= ymin - mg) & (batch.x[:, 1] <= ymax + mg))
    good = regular & (gdop <= cfg.max_gdop) & (res <= cfg.max_residual) & inside & np.all(
        np.isfinite(batch.x), axis=1)
    if not np.any(good):
        # explain with the best-fitting hypothesis
        h = int(np.argmin(np.where(np.isfinite(batch.chi2), batch.chi2, np.inf)))
        fix = solve(L[h], b, r, config=cfg, heading=heading, heading_sigma=heading_sigma)
        if fix.ok:  # it fits but lies outside the map
            fix = Fix(False, fix.pose, fix.cov, fix.chi2, fix.residual, fix.gdop, "",
                      "no assignment gives a pose inside the map", fix.used)
        return GlobalResult(fix, (), len(A), unmatched, False)
    idx = np.flatnonzero(good)
    idx = idx[np.argsort(batch.chi2[idx], kind="stable")]
    # likelihood ratio to the best hypothesis, times the best one's own goodness of fit
    score = np.exp(-0.5 * (batch.chi2[idx] - batch.chi2[idx[0]])) * math.exp(
        -0.5 * float(res[idx[0]]) ** 2)
    chosen: list[int] = []
    scores: list[float] = []
    for h, sc in zip(idx.tolist(), score.tolist(), strict=True):  # distinct poses only
        xh = batch.x[h]
        if any(math.hypot(*(xh[:2] - batch.x[c][:2])) < cfg.same_pose_m
               and abs(angle_diff(float(xh[2]), float(batch.x[c][2])))
               < math.radians(cfg.same_pose_deg) for c in chosen):
            continue
        chosen.append(h)
        scores.append(float(sc))
        if len(chosen) >= cfg.max_candidates:
            break
    best = chosen[0]
    fix = Fix(True, batch.x[best].copy(), cov[best], float(batch.chi2[best]),
              float(res[best]), float(gdop[best]), "", "", obs.n)
    cands = tuple((Pose.from_array(batch.x[h]), s) for h, s in zip(chosen, scores, strict=True))
    ambiguous = len(scores) > 1 and scores[1] >= cfg.ambiguity_ratio * scores[0]
    return GlobalResult(fix, cands, len(A), unmatched, ambiguous)
