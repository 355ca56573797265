"""One-shot localization from a snapshot: the library function behind ``fusion locate``.

A snapshot is the records of a small log. Its ``range_points`` records are put together
as one scan in the robot frame (all taken as seen from the same pose: a snapshot is one
place) and matched with the map by the Hough localizer (:mod:`localizers.hough_localizer`):
around a guess when one is given (tracking), over the whole map otherwise (global).
``landmarks`` and ``compass`` records are not used yet (they are counted in
``LocateResult.ignored``): no localizer for them is wired in here.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from fusion.types import FieldMap, FloatArray, Pose, RangePointsRecord, Record, ReportStatus
from localizers.hough_localizer import HoughConfig, HoughLocalizer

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
    parts: list[FloatArray] = []
    ignored: dict[str, int] = {}
    for rec in records:
        if isinstance(rec, RangePointsRecord):
            parts.append(np.asarray(rec.points, dtype=np.float64).reshape(-1, 2))
        else:
            ignored[rec.type] = ignored.get(rec.type, 0) + 1
    pts = np.vstack(parts) if parts else np.zeros((0, 2))
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    loc = HoughLocalizer("hough", config or HoughConfig(), field_map)
    if guess is not None:
        if not guess.is_finite():
            return LocateResult(None, None, False, (), "the guess is not finite", ignored)
        cov0 = np.diag([GUESS_SIGMA_M**2, GUESS_SIGMA_M**2, math.radians(GUESS_SIGMA_DEG) ** 2])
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
        score = 1.0 - float(rep.quality.get("points", 0) == 0)
        inl = rep.quality.get("inliers", 0)
        npts = rep.quality.get("points", 0)
        if isinstance(inl, int) and isinstance(npts, int) and npts > 0:
            score = inl / npts
        cands = ((rep.pose, score),)
    ambiguous = bool(rep.quality.get("ambiguous", False)) or partial
    return LocateResult(rep.pose, np.array(rep.cov), ambiguous, cands, rep.reason, ignored, partial)
