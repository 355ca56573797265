"""One-shot localization from a snapshot: the library function behind ``fusion locate``.

A snapshot is the records of a small log. Its ``range_points`` records are put together
as one scan in the robot frame (all taken as seen from the same pose: a snapshot is one
place) and matched with the map by the Hough localizer (:mod:`localizers.hough.localizer`):
around a guess when one is given (tracking), over the whole map otherwise (global).
``landmarks`` and ``compass`` records add to it (or replace it): landmark triangulation
(:func:`localizers.landmarks.locate_from_snapshot`, with the compass heading when there
is one) gives a pose of its own; the Hough candidates are re-ranked by their agreement
with it and with the compass (a heading more than 90 degrees off the compass's, or a pose
far from the landmark fix, counts against a candidate), and when the best Hough pose and
the landmark pose agree they are fused by their covariances.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from fusion.geometry import wrap_angle
from fusion.merge import constraint_of, merge
from fusion.types import (
    CompassRecord,
    Estimate,
    FieldMap,
    FloatArray,
    LandmarksRecord,
    Pose,
    RangePointsRecord,
    Record,
    Report,
    ReportStatus,
)
from localizers.hough import HoughConfig, HoughLocalizer
from localizers.landmarks import locate_from_snapshot

__all__ = ["GUESS_SIGMA_DEG", "GUESS_SIGMA_M", "LocateResult", "locate"]

GUESS_SIGMA_M = 0.3
"""Standard deviation of a guess's position, metres (the tracking gate's prior)."""
GUESS_SIGMA_DEG = 15.0
"""Standard deviation of a guess's heading, degrees."""


@dataclass(frozen=True, slots=True, eq=False)
class LocateResult:
    """The outcome of :func:`locate`.

    Attributes
    ----------
    pose : Pose or None
        The robot's pose in the ``field`` frame (metres, radians); None when none is found.
    cov : ndarray, shape (3, 3), or None
        Its covariance (m^2, rad^2).
    ambiguous : bool
        True when another distinct pose explains the snapshot about as well (a symmetric
        map), or when only parallel lines were seen (a partial fix).
    candidates : tuple of (Pose, float)
        Ranked poses (``field`` frame) with their scores (fraction of the points within
        6 cm of the map), best first; the first is ``pose``.
    reason : str
        Why there is no pose, or what is doubtful about it; empty otherwise.
    ignored : dict
        Records of the snapshot that were not used, by type.
    partial : bool
        True when only parallel lines were in view: ``pose`` is the guess corrected along
        their normal and in heading only.
    """

    pose: Pose | None
    cov: FloatArray | None
    ambiguous: bool
    candidates: tuple[tuple[Pose, float], ...]
    reason: str
    ignored: dict[str, int] = field(default_factory=dict)
    partial: bool = False

    def to_json(self) -> dict[str, object]:
        """The JSON object of ``fusion locate`` (pose and cov finite; call only with a pose)."""
        assert self.pose is not None
        assert self.cov is not None
        out: dict[str, object] = {
            "pose": self.pose.to_list(),
            "cov": [[float(v) for v in row] for row in self.cov],
            "ambiguous": self.ambiguous,
            "candidates": [{"pose": p.to_list(), "score": s} for p, s in self.candidates],
        }
        if self.partial:
            out["partial"] = True
        if self.reason:
            out["reason"] = self.reason
        return out


def locate(
    field_map: FieldMap,
    records: Iterable[Record],
    guess: Pose | None = None,
    top_k: int = 5,
    config: HoughConfig | None = None,
) -> LocateResult:
    """Localize from one snapshot.

    Parameters
    ----------
    field_map : FieldMap
    records : iterable of Record
        The snapshot's records; ``range_points`` are in the ``base`` frame.
    guess : Pose or None
        A rough pose in the ``field`` frame (metres, radians): tracking around it with a
        prior of :data:`GUESS_SIGMA_M` and :data:`GUESS_SIGMA_DEG`. None: global search.
    top_k : int
        Candidates to return (at least 1; more when more are ambiguous).
    config : HoughConfig, optional
        The localizer's parameters; the defaults otherwise.

    Returns
    -------
    LocateResult
        ``pose`` None (with ``reason``) when no pose can be found; never a NaN.
    """
    recs = list(records)
    parts: list[FloatArray] = []
    ignored: dict[str, int] = {}
    heading: float | None = None
    for rec in recs:
        if isinstance(rec, RangePointsRecord):
            parts.append(np.asarray(rec.points, dtype=np.float64).reshape(-1, 2))
        elif isinstance(rec, CompassRecord):
            heading = rec.heading if math.isfinite(rec.heading) else heading
        elif not isinstance(rec, LandmarksRecord):
            ignored[rec.type] = ignored.get(rec.type, 0) + 1
    if guess is not None and not guess.is_finite():
        return LocateResult(None, None, False, (), "the guess is not finite", ignored)
    cov0 = np.diag([GUESS_SIGMA_M**2, GUESS_SIGMA_M**2, math.radians(GUESS_SIGMA_DEG) ** 2])
    hough = _hough(field_map, parts, guess, cov0, top_k, config, ignored)
    prior = None if guess is None else Estimate(0.0, guess, cov0)
    lm_rep = locate_from_snapshot(field_map, recs, guess=prior)
    landmark = None
    if lm_rep.status is ReportStatus.POSE and lm_rep.pose is not None and lm_rep.cov is not None:
        landmark = lm_rep
    if hough.pose is None and landmark is None:
        has_landmarks = any(isinstance(r, LandmarksRecord) for r in recs)
        reason = lm_rep.reason if (has_landmarks and not parts) else hough.reason
        return LocateResult(None, None, False, (), reason, ignored)
    if hough.pose is None:
        if landmark is None or landmark.pose is None or landmark.cov is None:
            return LocateResult(None, None, False, (), "no pose found", ignored)
        cands = landmark.candidates or ((landmark.pose, 1.0),)
        amb = bool(landmark.quality.get("ambiguous", False))
        return LocateResult(landmark.pose, np.array(landmark.cov), amb, cands[: max(1, top_k)],
                            "from landmarks only", ignored)
    return _combine(hough, landmark, heading, top_k, ignored)


def _hough(field_map: FieldMap, parts: list[FloatArray], guess: Pose | None,
           cov0: FloatArray, top_k: int, config: HoughConfig | None,
           ignored: dict[str, int]) -> LocateResult:
    """Hough matching of the snapshot's range points (a result without pose if none)."""
    if not parts:
        return LocateResult(None, None, False, (), "no range points", ignored)
    pts = np.vstack(parts)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    loc = HoughLocalizer("hough", config or HoughConfig(), field_map)
    if guess is not None:
        rep = loc.track(pts, guess.to_array(), cov0, 0.0)
    else:
        rep = loc.search(pts, 0.0, top_k=max(1, int(top_k)))
    if rep.status is ReportStatus.NONE or rep.pose is None or rep.cov is None:
        return LocateResult(None, None, False, (), rep.reason or "no pose found", ignored)
    if not (rep.pose.is_finite() and np.all(np.isfinite(rep.cov))):
        return LocateResult(None, None, False, (), "the fit is degenerate", ignored)
    partial = rep.status is ReportStatus.PARTIAL
    cands = rep.candidates
    if not cands:
        share = rep.evidence.inlier_share if rep.evidence is not None else None
        score = share if share is not None else 0.0
        cands = ((rep.pose, score),)
    ambiguous = bool(rep.quality.get("ambiguous", False)) or partial
    return LocateResult(rep.pose, np.array(rep.cov), ambiguous, cands, rep.reason, ignored,
                        partial)


AGREE_M = 0.5
"""A Hough candidate within this of the landmark pose (and :data:`AGREE_DEG`) agrees."""
AGREE_DEG = 20.0
DISAGREE_FACTOR = 0.2
"""A candidate's score is multiplied by this for each contradicting sensor."""


def _combine(hough: LocateResult, landmark: Report | None, heading: float | None,
             top_k: int, ignored: dict[str, int]) -> LocateResult:
    """Re-rank the Hough candidates with the landmark fix and the compass; fuse if agreed."""
    scored: list[tuple[Pose, float]] = []
    for pose, score in hough.candidates:
        s = float(score)
        if heading is not None and abs(wrap_angle(pose.theta - heading)) > math.pi / 2:
            s *= DISAGREE_FACTOR
        if landmark is not None and landmark.pose is not None:
            lp = landmark.pose
            near = (math.hypot(pose.x - lp.x, pose.y - lp.y) <= AGREE_M
                    and abs(math.degrees(wrap_angle(pose.theta - lp.theta))) <= AGREE_DEG)
            s *= 1.0 if near else DISAGREE_FACTOR
        scored.append((pose, s))
    scored.sort(key=lambda c: -c[1])
    best_pose, best_score = scored[0]
    # still ambiguous unless the re-ranking separated the best from the runner-up
    separated = len(scored) > 1 and best_score > 1.5 * scored[1][1]
    ambiguous = hough.ambiguous and not separated
    # a re-ranked candidate is as well determined as the Hough fix (same lines, moved)
    cov = np.array(hough.cov) if hough.cov is not None else np.eye(3)
    pose_arr = best_pose.to_array()
    reason = hough.reason
    if (landmark is not None and landmark.pose is not None and landmark.cov is not None
            and not hough.partial):
        lp = landmark.pose
        if (math.hypot(best_pose.x - lp.x, best_pose.y - lp.y) <= AGREE_M
                and abs(math.degrees(wrap_angle(best_pose.theta - lp.theta))) <= AGREE_DEG):
            c = constraint_of(landmark)
            if c is not None:
                fused = merge(pose_arr, cov, c, "inverse_covariance")
                if fused.applied:
                    pose_arr, cov = fused.pose, fused.cov
                    reason = "Hough lines and landmarks fused"
    pose = Pose.from_array(pose_arr)
    cands = ((pose, best_score), *scored[1: max(1, top_k)])
    return LocateResult(pose, np.array(cov), bool(ambiguous), cands, reason, ignored,
                        hough.partial)
