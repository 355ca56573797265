"""The configuration of landmark triangulation and the figures of its reports."""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

from pydantic import Field

from localizers.base import LocalizerConfig
from localizers.landmarks.noise_learn import LandmarksLearnConfig

__all__ = ["GDOP_SINGULAR", "QUALITY", "LandmarksConfig"]

GDOP_SINGULAR = 1e6
"""The ``gdop`` figure reported when the geometry is singular (no finite dilution)."""

QUALITY: Mapping[str, type] = MappingProxyType(
    {
        "count": int,
        "used": int,
        "ranged": int,
        "unmatched": int,
        "gdop": float,
        "residual": float,
        "ambiguous": bool,
        "hypotheses": int,
        "candidates": int,
        "degenerate": str,
        "correction_m": float,
        "correction_deg": float,
        "bearing_sigma_deg": float,
        "range_sigma_rel": float,
    }
)
"""Quality figures of a landmarks report (documented in docs/localizers.md)."""


class LandmarksConfig(LocalizerConfig):
    """Configuration of landmark triangulation.

    Attributes
    ----------
    bearing_sigma_deg : float
        Standard deviation of a bearing, degrees.
    range_sigma_rel, range_sigma_min_m : float
        Standard deviation of a range: ``max(range_sigma_min_m, range_sigma_rel * range)``.
    use_ranges : bool
        False: ignore measured ranges (bearing-only triangulation).
    gate_sigma : float
        Association gate in track mode (per observation, in sigmas).
    max_residual : float
        A solution whose normalized residual ``sqrt(chi2 / dof)`` is larger is rejected.
    max_gdop : float
        A solution whose geometric dilution is larger is unobservable.
    max_hypotheses : int
        Global mode: at most this many assignments are solved.
    max_candidates : int
        Global mode: at most this many distinct candidates are reported.
    gate_probability : float
        Global mode, with more than one assignment: an assignment whose ``chi2`` exceeds
        the ``gate_probability`` quantile of the chi-square distribution with the fit's
        degrees of freedom is inconsistent (dropped).
    ambiguity_ratio : float or None
        Global mode: ambiguous when a second candidate scores at least this fraction of
        the best; None: ``exp(-q / 2)`` with ``q`` the ``gate_probability`` quantile of
        the chi-square distribution with one degree of freedom (0.0045 at 0.999: the
        best must be that much more probable than the runner-up to be a fix).
    same_pose_m, same_pose_deg : float
        Candidates closer than both are one candidate.
    field_margin_m : float
        Global mode: a candidate farther than this outside the map's bounds is dropped;
        a nearer one is weighed by the probability that the robot is inside the bounds.
    min_separation_m : float
        Landmarks closer together than this count as one place.
    max_iterations : int
        Gauss-Newton iterations.
    learn : LandmarksLearnConfig
        How the bearing and relative range noise are learnt from the observations'
        residuals at other localizers' fixes (:mod:`localizers.landmarks.noise_learn`;
        the two figures above are where it starts).
    """

    bearing_sigma_deg: float = Field(default=1.5, gt=0.0)
    range_sigma_rel: float = Field(default=0.08, ge=0.0)
    range_sigma_min_m: float = Field(default=0.05, gt=0.0)
    use_ranges: bool = True
    gate_sigma: float = Field(default=3.0, gt=0.0)
    max_residual: float = Field(default=3.0, gt=0.0)
    max_gdop: float = Field(default=20.0, gt=0.0)
    max_hypotheses: int = Field(default=4096, ge=1)
    max_candidates: int = Field(default=10, ge=1)
    gate_probability: float = Field(default=0.999, gt=0.0, lt=1.0)
    ambiguity_ratio: float | None = Field(default=None, gt=0.0, le=1.0)
    same_pose_m: float = Field(default=0.25, gt=0.0)
    same_pose_deg: float = Field(default=10.0, gt=0.0)
    field_margin_m: float = Field(default=1.0, ge=0.0)
    min_separation_m: float = Field(default=0.05, gt=0.0)
    max_iterations: int = Field(default=10, ge=1, le=100)
    learn: LandmarksLearnConfig = LandmarksLearnConfig()
