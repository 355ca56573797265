"""Global mode: every consistent assignment solved together, the distinct poses ranked.

The assignments of :func:`~localizers.landmarks.association._assignments` are solved in
one vectorized Gauss-Newton. When there is more than one, each is weighed by its
probability given the observations (:func:`_log_evidence`): those whose residual fails
the chi-square gate are dropped, the others ranked by the Laplace approximation of their
marginal likelihood (the fit's ``chi2``, the volume of its covariance) times the
probability that the pose lies inside the map's bounds. Mirror images of a pair of
same-coloured posts fit exactly alike, and one post of each colour fits up to four ways;
only these weights tell them apart, and the cycle is ``ambiguous`` when they do not by
the margin the chi-square quantile sets. The distinct candidates (poses farther apart
than ``same_pose_m`` or ``same_pose_deg``) are reported, best first; the assignments of
one candidate add their probabilities.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fusion.geometry import angle_diff
from fusion.types import FieldMap, FloatArray, LandmarkObservation, Pose
from localizers.landmarks.association import _assignments, compatible
from localizers.landmarks.config import LandmarksConfig
from localizers.landmarks.triangulation import (
    Fix,
    _obs_arrays,
    _observable,
    _residual,
    _solve_assignments,
    solve,
)

__all__ = ["GlobalResult", "chi2_gate", "chi2_sf", "search_global", "separation_ratio"]


def chi2_sf(x: float, dof: int) -> float:
    """``P(X > x)`` for ``X`` chi-square with ``dof`` >= 1 degrees of freedom (integer).

    The closed forms of the integer case (Abramowitz & Stegun 26.4.4-26.4.5): a finite
    series times ``exp(-x / 2)``, plus ``erfc(sqrt(x / 2))`` for an odd ``dof``; with no
    scipy import (``scipy.stats`` costs half a second at a process' start)."""
    if not x > 0.0:
        return 1.0
    half = 0.5 * x
    if dof % 2 == 0:
        term = total = 1.0
        for i in range(1, dof // 2):
            term *= half / i
            total += term
        return min(math.exp(-half) * total, 1.0)
    total = 0.0
    if dof > 1:
        term = math.sqrt(2.0 * x / math.pi)
        total = term
        for i in range(1, (dof - 1) // 2):
            term *= x / (2 * i + 1)
            total += term
    return min(math.erfc(math.sqrt(half)) + math.exp(-half) * total, 1.0)


@functools.lru_cache(maxsize=256)
def chi2_gate(probability: float, dof: int) -> float:
    """The ``probability`` quantile of the chi-square distribution with ``dof`` degrees of
    freedom (infinite without any: an exact fit has no residual to test), by bisection
    of :func:`chi2_sf` to a relative 1e-12."""
    if dof <= 0:
        return math.inf
    tail = 1.0 - probability
    lo, hi = 0.0, float(dof) + 10.0
    while chi2_sf(hi, dof) > tail:
        hi *= 2.0
    while hi - lo > 1e-12 * hi:
        mid = 0.5 * (lo + hi)
        if chi2_sf(mid, dof) > tail:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _normal_cdf(z: FloatArray) -> FloatArray:
    """The standard normal distribution function, elementwise (``erfc`` per element: the
    candidates are few)."""
    flat = [0.5 * math.erfc(-v / math.sqrt(2.0)) if v == v else 0.0
            for v in np.asarray(z, dtype=np.float64).reshape(-1).tolist()]
    return np.array(flat, dtype=np.float64).reshape(np.shape(z))


def separation_ratio(cfg: LandmarksConfig) -> float:
    """The runner-up's score, as a fraction of the best's, from which a cycle is
    ambiguous: ``ambiguity_ratio``, or ``exp(-q / 2)`` with ``q`` the chi-square quantile
    of ``gate_probability`` with one degree of freedom."""
    if cfg.ambiguity_ratio is not None:
        return cfg.ambiguity_ratio
    return math.exp(-0.5 * chi2_gate(cfg.gate_probability, 1))


def _log_evidence(chi2: FloatArray, cov: FloatArray, x: FloatArray,
                  bounds: tuple[float, float, float, float]) -> FloatArray:
    """Log of each assignment's probability given the observations, up to a constant.

    The Laplace approximation of the marginal likelihood, ``-chi2 / 2 + log sqrt(det
    cov)`` (a fit of weak geometry spreads over more poses), times the prior: the robot
    is inside the map's ``bounds`` ``(xmin, ymin, xmax, ymax)``, its position Gaussian
    with the fit's covariance (the mass inside, per axis). Shapes (H,), (H, 3, 3), (H, 3).
    """
    det = np.maximum(np.linalg.det(cov), 1e-300)
    xmin, ymin, xmax, ymax = bounds
    sx = np.sqrt(np.maximum(cov[:, 0, 0], 1e-18))
    sy = np.sqrt(np.maximum(cov[:, 1, 1], 1e-18))
    inside = ((_normal_cdf((xmax - x[:, 0]) / sx) - _normal_cdf((xmin - x[:, 0]) / sx))
              * (_normal_cdf((ymax - x[:, 1]) / sy) - _normal_cdf((ymin - x[:, 1]) / sy)))
    return np.asarray(-0.5 * chi2 + 0.5 * np.log(det)
                      + np.log(np.maximum(inside, 1e-300)), dtype=np.float64)


@dataclass(frozen=True, slots=True, eq=False)
class GlobalResult:
    """The best fix of global mode (None when nothing was solved), the distinct candidate
    poses with their scores (best first), the assignments solved, the observations left
    out, whether a second candidate scores close to the best, whether every
    assignment failed the chi-square gate, and the fit's degrees of freedom."""

    fix: Fix | None
    candidates: tuple[tuple[Pose, float], ...]
    hypotheses: int
    unmatched: int
    ambiguous: bool
    inconsistent: bool = False
    dof: int = 0


def search_global(observations: Sequence[LandmarkObservation], field_map: FieldMap,
                  cfg: LandmarksConfig, heading: float | None, heading_sigma: float
                  ) -> GlobalResult:
    """Try every consistent assignment; rank the distinct solutions.

    When no assignment passes the chi-square gate, one observation may be an outlier (a
    range or bearing off by more than its noise): the search is repeated without each
    observation in turn, and the result that fits best (the largest chi-square tail
    probability) is taken, the observation left out counted in ``unmatched``."""
    g = _search(observations, field_map, cfg, heading, heading_sigma)
    if not g.inconsistent or len(observations) < 3:
        return g
    best: GlobalResult | None = None
    best_p = -1.0
    solved = g.hypotheses
    for i in range(len(observations)):
        sub = _search([o for j, o in enumerate(observations) if j != i], field_map, cfg,
                      heading, heading_sigma)
        solved += sub.hypotheses
        if sub.fix is None or not sub.fix.ok or sub.inconsistent:
            continue
        p = chi2_sf(sub.fix.chi2, sub.dof) if sub.dof > 0 else 1.0
        if p > best_p:
            best, best_p = sub, p
    if best is None:
        return g
    return GlobalResult(best.fix, best.candidates, solved, best.unmatched + 1,
                        best.ambiguous, False, best.dof)


def _search(observations: Sequence[LandmarkObservation], field_map: FieldMap,
            cfg: LandmarksConfig, heading: float | None, heading_sigma: float
            ) -> GlobalResult:
    """:func:`search_global` with every observation kept."""
    n = len(observations)
    if n == 0 or not field_map.landmarks:
        return GlobalResult(None, (), 0, n, False)
    compat = compatible(observations, field_map)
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
    if len(A) > 1:
        # which assignment is in question: weigh each by its probability
        good &= batch.chi2 <= chi2_gate(cfg.gate_probability, batch.m - 3)
        if not np.any(good):
            h = int(np.argmin(np.where(np.isfinite(batch.chi2), batch.chi2, np.inf)))
            fix = solve(L[h], b, r, config=cfg, heading=heading, heading_sigma=heading_sigma)
            fix = Fix(False, fix.pose, fix.cov, fix.chi2, fix.residual, fix.gdop,
                      fix.degenerate, "no assignment passes the chi-square gate"
                      f" ({cfg.gate_probability:g}): the observations disagree", fix.used)
            return GlobalResult(fix, (), len(A), unmatched, False, True)
        logp = np.full(len(A), -np.inf)
        logp[good] = _log_evidence(batch.chi2[good], cov[good], batch.x[good],
                                   field_map.bounds())
    else:
        logp = -0.5 * batch.chi2
    idx = np.flatnonzero(good)
    idx = idx[np.argsort(-logp[idx], kind="stable")]
    weight = np.exp(logp[idx] - logp[idx[0]])
    chosen: list[int] = []
    mass: list[float] = []
    for h, w in zip(idx.tolist(), weight.tolist(), strict=True):  # distinct poses only
        xh = batch.x[h]
        same = [k for k, c in enumerate(chosen)
                if math.hypot(*(xh[:2] - batch.x[c][:2])) < cfg.same_pose_m
                and abs(angle_diff(float(xh[2]), float(batch.x[c][2])))
                < math.radians(cfg.same_pose_deg)]
        if same:
            mass[same[0]] += w
            continue
        if len(chosen) < cfg.max_candidates:
            chosen.append(h)
            mass.append(w)
    best = chosen[0]
    # the probability ratio to the best candidate, times the best one's own goodness of fit
    fit = math.exp(-0.5 * float(res[best]) ** 2)
    scores = [m / mass[0] * fit for m in mass]
    order = sorted(range(len(chosen)), key=lambda k: -scores[k])
    chosen, scores = [chosen[k] for k in order], [scores[k] for k in order]
    best = chosen[0]
    fix = Fix(True, batch.x[best].copy(), cov[best], float(batch.chi2[best]),
              float(res[best]), float(gdop[best]), "", "", obs.n)
    cands = tuple((Pose.from_array(batch.x[h]), s) for h, s in zip(chosen, scores, strict=True))
    ambiguous = len(scores) > 1 and scores[1] >= separation_ratio(cfg) * scores[0]
    return GlobalResult(fix, cands, len(A), unmatched, ambiguous, False, batch.m - 3)
