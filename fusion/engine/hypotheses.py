"""The pose hypotheses of active (global) localization, and how evidence weighs them.

Pure functions over :class:`Hypothesis` lists and the engine's options: the covariance a
proposal gets, folding duplicates, the search prior's density, and the compass's and the
landmarks' agreement with a pose.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from fusion.engine.options import EngineOptions
from fusion.geometry import angle_diff, wrap_angle, wrap_angle_array
from fusion.types import (
    Constraint,
    Cycle,
    FieldMap,
    FloatArray,
    LandmarksRecord,
    Report,
    ReportStatus,
)
from localizers.landmarks import compatible

__all__ = [
    "MIN_EVIDENCE",
    "Hypothesis",
    "close",
    "confirmed_cov",
    "evidence",
    "heading_reports",
    "hypothesis_cov",
    "log_prior",
    "match_hypothesis",
    "merge_duplicates",
]

MIN_EVIDENCE = 1e-300
"""The smallest evidence factor a cycle gives a hypothesis (its log stays finite)."""


@dataclass
class Hypothesis:
    """A candidate pose while localizing actively (``field`` frame).

    ``log_support`` is the log of the evidence for it: the prior's density at the pose
    when it was first seen, plus, each cycle, ``log(score / score_ref)`` when a localizer
    proposed it (again), ``log(miss_factor)`` when its localizer proposed poses but not
    this one, and ``log(mismatch_factor)`` for each contradiction by the compass or a
    landmark. ``hits`` counts the cycles it was proposed.
    """

    pose: FloatArray
    cov: FloatArray
    log_support: float
    hits: int
    source: str



def close(a: FloatArray, b: FloatArray, dist_m: float, angle_deg: float) -> bool:
    """Poses ``a`` and ``b`` (3,) within ``dist_m`` metres and ``angle_deg`` degrees."""
    return bool(
        math.hypot(float(a[0] - b[0]), float(a[1] - b[1])) <= dist_m
        and abs(math.degrees(angle_diff(float(a[2]), float(b[2])))) <= angle_deg
    )


def hypothesis_cov(cov: FloatArray | None, opts: EngineOptions) -> FloatArray:
    """The covariance (3, 3) of a hypothesis proposed with a report's covariance
    ``cov``: the report's information plus that of being matched, cycle after cycle,
    within ``hypothesis_match_m`` / ``hypothesis_match_deg`` (what confirms a
    hypothesis). A partial report (one line in view) leaves a direction unobserved,
    with a huge variance along it; taken as it is, a hypothesis confirmed from such
    reports would make the estimate lost at once (its position uncertainty over
    ``lost_sigma_m``), though the repeated proposals place it to within the match
    distance. A full pose's covariance, far tighter, is barely changed."""
    match_info = np.diag([opts.hypothesis_match_m**-2, opts.hypothesis_match_m**-2,
                          math.radians(opts.hypothesis_match_deg) ** -2])
    if cov is None:
        return np.array(np.diag([0.05**2, 0.05**2, 0.03**2]))
    try:
        out = np.linalg.inv(np.linalg.inv(np.asarray(cov, dtype=np.float64)) + match_info)
    except np.linalg.LinAlgError:
        return np.array(np.linalg.inv(match_info))
    return np.asarray(0.5 * (out + out.T), dtype=np.float64)


def confirmed_cov(cov: FloatArray, opts: EngineOptions) -> FloatArray:
    """The estimate's covariance (3, 3) on confirming a hypothesis of covariance ``cov``:
    its position block widened to a standard deviation of at least
    ``confirmed_sigma_m`` in every direction, the heading's left as it is.

    Proposals that agree within the match distance confirm the place, not the pose to
    within a proposal's few centimetres: a global candidate may sit in a neighbouring
    basin (a line's end taken 30 cm off), and an estimate that claims 3 cm there
    barely moves for the tracking fixes that follow, however often they disagree.
    """
    out = np.array(cov, dtype=np.float64)
    floor = opts.confirmed_sigma_m**2
    vals, vecs = np.linalg.eigh(out[:2, :2])
    grow = (vecs * np.maximum(floor - vals, 0.0)) @ vecs.T
    out[:2, :2] += 0.5 * (grow + grow.T)  # symmetric to the bit, as the filter's covariance
    return out


def merge_duplicates(hyps: list[Hypothesis], opts: EngineOptions) -> list[Hypothesis]:
    """Sorted by support, with hypotheses closer than the match distance to a better one
    folded into it (their evidence added: log-sum-exp), so that two localizers, or two
    cycles, proposing the same place do not split its support."""
    out: list[Hypothesis] = []
    for h in sorted(hyps, key=lambda h: -h.log_support):
        for k in out:
            if close(k.pose, h.pose, opts.hypothesis_match_m, opts.hypothesis_match_deg):
                hi, lo = max(k.log_support, h.log_support), min(k.log_support, h.log_support)
                k.log_support = hi + math.log1p(math.exp(lo - hi))
                k.hits = max(k.hits, h.hits)
                break
        else:
            out.append(h)
    out.sort(key=lambda h: -h.log_support)
    return out


def match_hypothesis(hyps: Sequence[Hypothesis], pose: FloatArray,
                     opts: EngineOptions) -> int | None:
    """The index of the first hypothesis within the match distance of ``pose``, or None."""
    for i, h in enumerate(hyps):
        if close(h.pose, pose, opts.hypothesis_match_m, opts.hypothesis_match_deg):
            return i
    return None


def log_prior(pose: FloatArray, mean: FloatArray, cov: FloatArray) -> float:
    """Log density (up to a constant) at ``pose`` (3,) of the Gaussian ``(mean, cov)``,
    the squared Mahalanobis distance capped at 100 (a pose far out is as improbable as
    the cap, not minus infinity)."""
    d = pose - mean
    d[2] = wrap_angle(float(d[2]))
    try:
        # a damaged log's pose far out overflows to inf: as improbable as the cap
        with np.errstate(over="ignore", invalid="ignore"):
            m2 = float(d @ np.linalg.solve(cov, d))
    except np.linalg.LinAlgError:
        return 0.0
    return -0.5 * (min(m2, 100.0) if math.isfinite(m2) else 100.0)


def evidence(pose: FloatArray, headings: Sequence[Constraint],
             heading_fix: tuple[float, float, float] | None, cycle: Cycle,
             field_map: FieldMap, opts: EngineOptions) -> float:
    """How well a hypothesis agrees with this cycle's compass and landmarks, in (0, 1].

    A compass heading more than ``compass_mismatch_deg`` from the hypothesis' heading
    multiplies its support by ``mismatch_factor`` (in a cycle without a heading-only
    report, the kept heading prior ``heading_fix`` stands for the compass); so does each
    landmark seen where the hypothesis puts no map landmark it may be (its kind, and its
    id, colour or shape where known: :func:`localizers.landmarks.compatible`) within
    ``landmark_mismatch_deg`` of its bearing and, when it has a range, within
    ``landmark_range_m + landmark_range_frac * range`` of it. An anonymous corner fits
    any map corner there.

    Parameters
    ----------
    pose : ndarray, shape (3,)
        The hypothesis ``field_T_base``, metres and radians.
    headings : sequence of Constraint
        The constraints of the cycle's heading-only reports, in the reports' order
        (:func:`heading_reports`).
    heading_fix : tuple of float, optional
        The engine's kept heading prior: heading (rad), its standard deviation (rad),
        its time (s).
    cycle : Cycle
        The cycle's records (the landmarks seen).
    field_map : FieldMap
        The map (its landmarks).
    opts : EngineOptions
    """
    factor = 1.0
    bad = opts.mismatch_factor
    limit = math.radians(opts.compass_mismatch_deg)
    heading_seen = False
    for c in headings:
        heading_seen = True
        if abs(wrap_angle(float(pose[2]) - float(c.z[0]))) > limit:
            factor *= bad
    if (not heading_seen and heading_fix is not None
            and abs(wrap_angle(float(pose[2]) - heading_fix[0])) > limit):
        factor *= bad
    if not field_map.landmarks:
        return factor
    obs = [ob for rec in cycle.records if isinstance(rec, LandmarksRecord)
           for ob in rec.observations]
    if not obs:
        return factor
    may_be = compatible(obs, field_map)  # (n, L)
    # where each map landmark lies from the hypothesis: (L,) bearings and distances
    d = field_map.lm_position - np.asarray(pose[:2], dtype=np.float64)
    bearing = np.arctan2(d[:, 1], d[:, 0]) - float(pose[2])
    dist = np.hypot(d[:, 0], d[:, 1])
    seen_b = np.array([ob.bearing for ob in obs])
    seen_r = np.array([math.nan if ob.range is None else ob.range for ob in obs])
    # an anonymous corner fits wherever a map corner lies in its direction, a post of a
    # colour wherever one of that colour does; the range, when measured, must fit too
    at_bearing = np.abs(wrap_angle_array(bearing[None, :] - seen_b[:, None])) <= math.radians(
        opts.landmark_mismatch_deg)
    gate_r = opts.landmark_range_m + opts.landmark_range_frac * seen_r
    at_range = np.isnan(seen_r)[:, None] | (
        np.abs(dist[None, :] - seen_r[:, None]) <= gate_r[:, None])
    fits = np.any(may_be & at_bearing & at_range, axis=1)
    # an observation nothing of the map may be says nothing of the pose
    unexplained = int(np.count_nonzero(may_be.any(axis=1) & ~fits))
    return factor * bad**unexplained


def _heading_only(rep: Report) -> Constraint | None:
    """The constraint of ``rep`` when it is a heading-only partial fix (the compass's:
    ``H = [[0, 0, 1]]``), else None."""
    c = rep.constraint
    if (rep.status is ReportStatus.PARTIAL and c is not None and c.H.shape == (1, 3)
            and np.allclose(c.H, [[0.0, 0.0, 1.0]])):
        return c
    return None


def heading_reports(reports: Mapping[str, Report]) -> list[tuple[str, Report, Constraint]]:
    """The heading-only partial fixes among ``reports`` (the compass's: ``H = [[0, 0,
    1]]``), as ``(name, report, constraint)``, in the reports' order."""
    found: list[tuple[str, Report, Constraint]] = []
    for name, rep in reports.items():
        c = _heading_only(rep)
        if c is not None:
            found.append((name, rep, c))
    return found
