"""What a Hough report holds: its quality figures, its typed evidence, the reports of a
scan that gave no fix, and the figures of a fix (its correction, the points on its lines).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from types import MappingProxyType
from typing import NamedTuple

import numpy as np

from fusion.geometry import wrap_angle
from fusion.types import MatchEvidence, Pose, QualityValue, Report, ReportStatus
from localizers.hough.tracking import Match
from localizers.hough.transform import Lines

__all__ = [
    "QUALITY",
    "UNRANKED",
    "Ranked",
    "correction",
    "count_of",
    "evidence_of",
    "few_points_report",
    "no_lines_report",
    "none_report",
    "points_on",
    "unmatched_report",
]

QUALITY: Mapping[str, type] = MappingProxyType(
    {
        "points": int,
        "lines": int,
        "matched": int,
        "inliers": int,
        "residual_m": float,
        "correction_m": float,
        "correction_deg": float,
        "ambiguous": bool,
        "observable": str,
        "normal_x": float,
        "normal_y": float,
        "range_scale": float,
        "range_scale_sd": float,
        "candidates": int,
        "score": float,
        "refined": bool,
        "refine_inliers": int,
        "weak": bool,
        "time_ms": float,
        "explained": float,  # the typed Report.explained, not a quality key
    }
)
"""Every quality figure a Hough report may carry (each only when it applies; see the
module docstring). ``time_ms`` is the wall time taken and must not drive decisions."""


def count_of(quality: Mapping[str, QualityValue], key: str) -> int:
    """The count ``quality[key]`` (0 where it is missing or not an ``int``)."""
    v = quality.get(key, 0)
    return v if isinstance(v, int) and not isinstance(v, bool) else 0


def evidence_of(quality: Mapping[str, QualityValue]) -> MatchEvidence:
    """The typed counts of a report's ``quality`` figures (``points``, ``lines``,
    ``matched``, ``inliers``; 0 where a step was not reached)."""
    return MatchEvidence(count_of(quality, "points"), count_of(quality, "lines"),
                         count_of(quality, "matched"), count_of(quality, "inliers"))


def none_report(name: str, t: float, reason: str, quality: dict[str, QualityValue],
                evidence: MatchEvidence | None = None) -> Report:
    """A report without a result; its evidence ``evidence_of(quality)`` unless given."""
    return Report(name, t, ReportStatus.NONE, quality=quality, reason=reason,
                  evidence=evidence_of(quality) if evidence is None else evidence)


def few_points_report(name: str, t: float, t0: float, quality: dict[str, QualityValue]) -> Report:
    """The report of fewer than two usable points (``quality["points"]``), timed from
    ``t0``."""
    quality["time_ms"] = 1e3 * (time.perf_counter() - t0)
    reason = "no range points" if quality["points"] == 0 else "only one range point"
    return none_report(name, t, reason, quality)


def no_lines_report(name: str, t: float, t0: float, quality: dict[str, QualityValue]) -> Report:
    """The report of points without a line (``quality["points"]``), timed from ``t0``."""
    quality["time_ms"] = 1e3 * (time.perf_counter() - t0)
    return none_report(name, t, f"no line found in {quality['points']} points", quality)


def unmatched_report(name: str, t: float, t0: float, quality: dict[str, QualityValue]) -> Report:
    """The report of lines (``quality["lines"]``) none of which matches, timed from ``t0``.
    Weak lines (``quality["weak"]``, see ``HoughConfig.min_votes_weak``) are no evidence
    against the estimate: the report's :class:`~fusion.types.MatchEvidence` then counts
    no structure found, as for a scan without a line."""
    quality["matched"] = 0
    quality["time_ms"] = 1e3 * (time.perf_counter() - t0)
    if quality.get("weak") is True:
        return none_report(name, t,
                           f"none of the {quality['lines']} weak lines found matches the map",
                           quality, MatchEvidence(count_of(quality, "points")))
    return none_report(name, t, f"none of the {quality['lines']} lines found matches the map",
                       quality)


def correction(pose_xyt: Sequence[float], prior_xyt: Sequence[float]) -> dict[str, float]:
    """``correction_m`` and ``correction_deg``: how far a pose (``field`` frame, x, y,
    theta in metres and radians) is from the prior."""
    px, py, pth = pose_xyt
    qx, qy, qth = prior_xyt
    return {
        "correction_m": math.hypot(px - qx, py - qy),
        "correction_deg": math.degrees(abs(wrap_angle(pth - qth))),
    }


class Ranked(NamedTuple):
    """A global match's report extras: the ranked candidates, whether the best is
    ambiguous, and why."""

    candidates: tuple[tuple[Pose, float], ...] = ()
    ambiguous: bool = False
    reason: str = ""


UNRANKED = Ranked()
"""A tracking report's extras: none."""


def points_on(lines: Lines, match: Match) -> int:
    """The number of points on the matched lines (inliers of any of them)."""
    return int(np.count_nonzero(lines.inliers[match.obs].any(axis=0)))
