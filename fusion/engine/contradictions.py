"""When a report contradicts the estimate: the tests the engine's lost detection counts.

A refused full pose far from the estimate (:func:`disagrees`), a report whose data match
nothing or say they contradict the prior (:func:`contradicts`), a full pose improbable
under both covariances (:func:`grossly_off`); and which applied fixes end a run of such
cycles (:func:`places`); the run of views whose structure matches nothing
(:class:`UnmatchedRun`). Pure functions and frozen records; the engine keeps the counts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fusion.engine.hypotheses import close
from fusion.engine.info import Contradiction
from fusion.engine.options import EngineOptions
from fusion.geometry import wrap_angle
from fusion.types import Constraint, FloatArray, Report, ReportStatus

__all__ = [
    "GROSS_CHI2", "UNMATCHED_STALE", "UnmatchedRun", "contradicts", "describe", "disagrees",
    "grossly_off", "matches_nothing", "places", "sees_structure",
]

GROSS_CHI2 = 16.27
"""The 99.9 % quantile of the chi-square distribution with 3 degrees of freedom."""


def contradicts(rep: Report) -> bool:
    """A report whose data contradicts the prior (:attr:`MatchEvidence.contradicts`): it
    says so (``inconsistent``), or, without a result, it found structure (two lines or
    more) of which nothing matched the map."""
    ev = rep.evidence
    if ev is None:
        return False
    return ev.inconsistent or (rep.status is ReportStatus.NONE and ev.contradicts)


def matches_nothing(rep: Report | None) -> bool:
    """A report without a result whose localizer found structure (one line or more) of
    which nothing matched the map at the estimate."""
    return (rep is not None and rep.status is ReportStatus.NONE and rep.evidence is not None
            and rep.evidence.found >= 1 and rep.evidence.matched == 0)


def places(c: Constraint) -> bool:
    """An applied fix of constraint ``c`` that says where the robot is: it observes the
    position (``H``'s x or y columns), not the heading alone. Only such a fix ends a run of
    contradicted cycles: a compass reading fits a robot carried across the field as well as
    one that stayed, and, applied every few cycles, it would reset the count each time
    before it reaches ``lost_after``.
    """
    return bool(np.any(c.H[:, :2] != 0.0))


def sees_structure(rep: Report | None) -> bool:
    """A report whose localizer found structure in its data this cycle (one line or more):
    a sensor that spoke, whatever it said. A report without data (no scan this cycle, too
    few points) is silence."""
    return rep is not None and rep.evidence is not None and rep.evidence.found >= 1


def disagrees(rep: Report, mean: FloatArray, opts: EngineOptions) -> bool:
    """A full-pose report farther than ``lost_min_m`` / ``lost_min_deg`` from the estimate
    ``mean`` (3,): a sign of being lost when repeated."""
    if rep.status is not ReportStatus.POSE or rep.pose is None:
        return False
    return not close(mean, rep.pose.to_array(), opts.lost_min_m, opts.lost_min_deg)


def grossly_off(rep: Report, mean: FloatArray, cov: FloatArray,
                opts: EngineOptions) -> float | None:
    """A full pose more than ``gross_m`` / ``gross_deg`` from the estimate ``(mean, cov)``
    and improbable under both covariances (squared Mahalanobis distance over
    :data:`GROSS_CHI2`): a report that knows itself to be poor (a wide covariance) does
    not count. Returns that squared distance when the report is grossly off, else None."""
    if rep.status is not ReportStatus.POSE or rep.pose is None or rep.cov is None:
        return None
    p = rep.pose.to_array()
    if close(mean, p, opts.gross_m, opts.gross_deg):
        return None
    d = p - mean
    d[2] = wrap_angle(float(d[2]))
    try:
        m2 = float(d @ np.linalg.solve(cov + np.asarray(rep.cov), d))
    except np.linalg.LinAlgError:
        return None
    return m2 if m2 > GROSS_CHI2 else None


def describe(c: Contradiction) -> str:
    """``hough 1.23 m / 4.5 deg from the estimate`` (or the detail without a pose)."""
    if c.distance_m is None or c.angle_deg is None:
        return f"{c.source}: {c.detail}"
    return f"{c.source} {c.distance_m:.2f} m / {c.angle_deg:.1f} deg from the estimate"


UNMATCHED_STALE = 4.0
"""A run of views matching nothing that holds fewer than ``lost_unmatched_min`` lines
after this many times ``lost_unmatched_s`` starts again at its next such view: stray
lines far apart in time, with no data between them, are not a run either."""


@dataclass(frozen=True, slots=True)
class UnmatchedRun:
    """One localizer's run of views, with no position fix applied, whose structure matches
    nothing at the estimate (the engine's ``lost_unmatched_s`` test).

    Attributes
    ----------
    since : float
        The time of the run's first view of such structure.
    lines : int
        The structures (a Hough localizer's lines) found in the run, none matching the map.
    views : int
        The reports of such structure.
    quiet : int
        The reports since ``since`` that do not speak for a kidnap: data without structure
        (points, no line), or structure that matched the map without a fix being applied.
        After a kidnap nearly every view shows lines that match nothing; with the estimate
        right, stray lines (outliers, another robot's edge) come now and then among views
        of nothing. Counted per localizer, so that a fast sensor's views of nothing do not
        outnumber a slow one's views of a kidnap.
    """

    since: float
    lines: int = 0
    views: int = 0
    quiet: int = 0

    @staticmethod
    def after(run: UnmatchedRun | None, t: float, rep: Report | None, span_s: float,
              min_lines: int) -> UnmatchedRun | None:
        """The localizer's run after a cycle at ``t`` without a position fix applied, its
        report ``rep``: None when it has no run and ``rep`` shows no structure matching
        nothing; a new run
        from ``rep`` when it matches nothing and there is no run, or more quiet views than
        views of such structure have come since the run began, or the run has lasted
        :data:`UNMATCHED_STALE` times ``span_s`` (``lost_unmatched_s``) with fewer than
        ``min_lines`` lines; else ``run`` with ``rep`` counted."""
        if matches_nothing(rep) and (
                run is None or run.quiet > run.views
                or (t - run.since > UNMATCHED_STALE * span_s and run.lines < min_lines)):
            run = UnmatchedRun(t)
        if run is None:
            return None
        ev = None if rep is None else rep.evidence
        if ev is None:
            return run
        if matches_nothing(rep):
            return UnmatchedRun(run.since, run.lines + ev.found, run.views + 1, run.quiet)
        if (ev.found == 0 and ev.points > 0) or ev.matched >= 1:
            return UnmatchedRun(run.since, run.lines, run.views, run.quiet + 1)
        return run

    def cause(self, name: str, t: float, span_s: float, min_lines: int) -> str:
        """Why the run at ``t`` makes the engine lost (``lost_unmatched_s`` ``span_s``,
        ``lost_unmatched_min`` ``min_lines``), for ``info.lost_cause``."""
        return (f"{name} found structure and matched none of it, with no position fix "
                f"applied: {self.lines} structures in {self.views} views over "
                f"{t - self.since:.2f} s, {self.quiet} views of nothing or of a match "
                f"(lost_unmatched_s {span_s:g}, lost_unmatched_min {min_lines})")
