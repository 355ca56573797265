"""Active localization's steps that read the cycle's reports: a proposal's weight, the
heading prior kept from the compass, tracking around the best hypotheses, and the
challenger that global matching puts up beside a track whose scans are explained less
than usual.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from fusion.engine.hypotheses import Hypothesis, close, hypothesis_cov
from fusion.engine.options import EngineOptions
from fusion.geometry import relative, transform_points
from fusion.merge import constraint_of, merge
from fusion.types import (
    Constraint,
    Cycle,
    Estimate,
    FloatArray,
    Mode,
    Pose,
    RangePointsRecord,
    Record,
    Report,
    ReportStatus,
    finite_array,
)
from localizers.base import Localizer, LocalizerInput
from rules.decision import Decision

__all__ = ["Challenger", "challenge", "support_gain", "take_heading", "track_hypotheses",
           "window_cycle"]


def support_gain(score: float, opts: EngineOptions) -> float:
    """A proposal's gain in a hypothesis' log support, ``log(score / score_ref)`` (the
    score floored at 1e-3)."""
    return math.log(max(float(score), 1e-3) / opts.score_ref)


def take_heading(fix: tuple[float, float, float] | None, decision: Decision,
                 headings: Sequence[tuple[str, Report, Constraint]], t: float,
                 opts: EngineOptions) -> tuple[float, float, float] | None:
    """While active: the heading prior of global matching (``heading_prior``) after this
    cycle, from the kept one ``fix`` (heading rad, its standard deviation rad, time s):
    the cycle's trusted heading-only report replaces it; a disturbed, ignored or invalid
    one drops it.

    ``headings`` are the cycle's heading-only reports, as
    :func:`fusion.engine.hypotheses.heading_reports` finds them (name, report, its
    constraint), in the reports' order."""
    if not opts.heading_prior:
        return fix
    for name, rep, c in headings:
        ignored = not decision.considers(name)
        if rep.quality.get("disturbed") is True or ignored or not rep.valid:
            fix = None
            continue
        sigma = max(math.sqrt(max(float(c.R[0, 0]), 0.0)),
                    math.radians(opts.heading_prior_min_sigma_deg))
        heading = float(c.z[0])
        if math.isfinite(heading) and math.isfinite(sigma):
            fix = (heading, sigma, t)
    return fix


def track_hypotheses(hyps: list[Hypothesis], trackers: Mapping[str, Localizer],
                     proposed: set[int], cycle: Cycle,
                     motion_to_cycle: Callable[[float], FloatArray], t: float,
                     opts: EngineOptions) -> set[int]:
    """Track around the best few hypotheses, and take the results as evidence.

    Each of the ``track_hypotheses`` best hypotheses (by support) is given, as a
    prior, to each localizer of
    ``hypothesis_trackers`` (in ``track`` mode, the cycle's own data, a prior of
    ``track_sigma_m`` / ``track_sigma_deg``): global matching needs two crossing
    lines, tracking makes do with one line or parallel ones; a localizer tracks only
    in a cycle in which its global matching proposed nothing. A fix (full or partial)
    within the match distance refines the hypothesis' pose (a partial one across its
    lines only), counts as a proposal (a hit, ``log(score / score_ref)`` with the
    fraction of the points its lines explain as the score) and is added to
    ``proposed``; a tracker that found lines of which none matches the map there
    puts the hypothesis in the returned set (a miss).

    Parameters
    ----------
    hyps : list of Hypothesis
        The hypotheses; the tracked ones are refined in place.
    trackers : Mapping[str, Localizer]
        The localizers that track (``hypothesis_trackers`` that the decision
        considers and that proposed no candidates this cycle: their global matching
        already weighed every hypothesis), by name.
    proposed : set of int
        Indices into ``hyps`` proposed this cycle; updated in place.
    cycle : Cycle
        The cycle's records.
    motion_to_cycle : callable
        ``base(t)_T_base(now)`` for a record's time (the localizers' input).
    t : float
        The cycle's time, seconds.
    opts : EngineOptions

    Returns
    -------
    set of int
        Indices of the hypotheses a tracker found no match for.
    """
    missed: set[int] = set()
    if not trackers or opts.track_hypotheses <= 0 or not hyps:
        return missed
    order = sorted(range(len(hyps)), key=lambda i: -hyps[i].log_support)[
        : opts.track_hypotheses]
    prior_cov = np.diag([opts.track_sigma_m**2, opts.track_sigma_m**2,
                         math.radians(opts.track_sigma_deg) ** 2])
    for i in order:
        h = hyps[i]
        for loc in trackers.values():
            prior = Estimate(t, Pose.from_array(h.pose), prior_cov, Mode.ACTIVE)
            inp = LocalizerInput(cycle, prior, "track", motion_to_cycle)
            rep = loc.update(inp)
            if not rep.valid or rep.pose is None:
                ev = rep.evidence
                if ev is not None and ev.found >= 1 and ev.matched == 0:
                    missed.add(i)
                continue
            if not close(h.pose, rep.pose.to_array(), opts.hypothesis_match_m,
                          opts.hypothesis_match_deg):
                continue
            if rep.status is ReportStatus.POSE:
                h.pose, h.cov = rep.pose.to_array(), hypothesis_cov(rep.cov, opts)
            else:
                c = constraint_of(rep)
                if c is None:
                    continue
                m = merge(h.pose, h.cov, c, "inverse_covariance")
                if not m.applied:
                    continue
                h.pose, h.cov = m.pose, m.cov
            share = rep.evidence.inlier_share if rep.evidence is not None else None
            score = share if share is not None else opts.score_ref
            h.log_support += support_gain(score, opts)
            h.hits += 1
            proposed.add(i)
            missed.discard(i)
    return missed


def window_cycle(cycle: Cycle, scans: Iterable[tuple[float, FloatArray, FloatArray]],
                 odom_now: FloatArray, max_points: int) -> Cycle:
    """The cycle with its range scans replaced by every scan of the active window, all
    brought to the robot frame now with odometry (more data for global matching).

    Parameters
    ----------
    cycle : Cycle
    scans : iterable of (float, ndarray (3,), ndarray (N, 2))
        The window's scans: time, the odometry pose then, the points (robot frame then).
    odom_now : ndarray, shape (3,)
        The odometry pose at the cycle's time.
    max_points : int
        The merged points are thinned evenly to at most this many.
    """
    parts = [transform_points(relative(odom_now, odom_then), pts)
             for (_, odom_then, pts) in scans]
    merged = np.vstack(parts)
    if not finite_array(merged):  # moved by odometry of huge values: those are lost
        merged = merged[np.isfinite(merged).all(axis=1)]
    if len(merged) > max_points:  # evenly thinned, deterministic
        step = math.ceil(len(merged) / max_points)
        merged = np.ascontiguousarray(merged[::step])
    merged.flags.writeable = False
    others: list[Record] = [r for r in cycle.records if not isinstance(r, RangePointsRecord)]
    others.append(RangePointsRecord(cycle.t, merged))
    return Cycle(cycle.t, cycle.odometry, tuple(others), cycle.late, cycle.index)


@dataclass(frozen=True)
class Challenger:
    """A pose that global matching found to explain a scan clearly better than the track
    does (``field`` frame, moved with odometry between scans).

    Attributes
    ----------
    pose : ndarray, shape (3,)
    cov : ndarray, shape (3, 3)
        The covariance a hypothesis proposed with the report's covariance gets
        (:func:`~fusion.engine.hypotheses.hypothesis_cov`).
    wins : int
        Scans in a row on which it (within the hypothesis match distance) explained
        clearly more than the track.
    explained : float
        The fraction of the last such scan's points it explains (its global score).
    track_explained : float
        The fraction the track explained on that scan.
    """

    pose: FloatArray
    cov: FloatArray
    wins: int
    explained: float
    track_explained: float


def challenge(prev: Challenger | None, track_explained: float, usual: float, glob: Report,
              mean: FloatArray, opts: EngineOptions) -> Challenger | None:
    """The challenger after a scan that the track explains less than usual
    (``track_explained`` under ``challenge_below`` times ``usual``), from the global
    matching of the same scan ``glob``.

    A candidate of ``glob`` (ranked poses with the fraction of the scan's points each
    explains) qualifies when it is not the track itself (farther than the hypothesis
    match distance from the estimate ``mean``) and explains at least ``challenge_margin``
    more of the scan than the track and at least ``challenge_below`` times ``usual`` (it
    looks like a tracked scan of this log). The qualifying candidate within the match
    distance of ``prev`` continues it (one more win); else the best qualifying one starts
    a new challenger (one win); with none, there is no challenger.

    Parameters
    ----------
    prev : Challenger, optional
        The challenger of the previous scans, moved with odometry to this cycle.
    track_explained : float
        The fraction of this scan's points the track explains (``Report.explained``).
    usual : float
        The usual fraction on this log (``<localizer>.explained_usual``).
    glob : Report
        The localizer's global matching of this scan.
    mean : ndarray, shape (3,)
        The estimate.
    opts : EngineOptions

    Returns
    -------
    Challenger or None
    """
    cands = list(glob.candidates) if glob.valid else []
    if not cands and glob.valid and glob.status is ReportStatus.POSE and glob.pose is not None:
        score = glob.quality.get("score")
        if isinstance(score, float):
            cands = [(glob.pose, score)]
    need = max(track_explained + opts.challenge_margin, opts.challenge_below * usual)
    match_m, match_deg = opts.hypothesis_match_m, opts.hypothesis_match_deg
    first: Challenger | None = None
    for pose, score in cands:
        p = pose.to_array()
        if float(score) < need or not finite_array(p) or close(mean, p, match_m, match_deg):
            continue
        cov = hypothesis_cov(glob.cov, opts)
        if prev is not None and close(prev.pose, p, match_m, match_deg):
            return Challenger(p, cov, prev.wins + 1, float(score), track_explained)
        if first is None:
            first = Challenger(p, cov, 1, float(score), track_explained)
    return first
