"""Landmark triangulation on goal posts and field corners.

- :mod:`~localizers.landmarks.config`: the configuration and the report's figures;
- :mod:`~localizers.landmarks.association`: observations matched to map landmarks (by
  id, by attributes, by the prior's prediction; every consistent assignment);
- :mod:`~localizers.landmarks.triangulation`: the pose by Gauss-Newton least squares,
  its covariance, and degenerate geometry named;
- :mod:`~localizers.landmarks.global_search`: every assignment solved at once, the
  distinct poses ranked;
- :mod:`~localizers.landmarks.localizer`: the localizer, its registry entry and
  ``fusion locate``'s entry point.
"""

from localizers.landmarks.association import Association, associate, compatible
from localizers.landmarks.config import GDOP_SINGULAR, QUALITY, LandmarksConfig
from localizers.landmarks.localizer import (
    LandmarksBackend,
    LandmarksLocalizer,
    locate_from_snapshot,
)
from localizers.landmarks.triangulation import Fix, solve, triangulate

__all__ = [
    "GDOP_SINGULAR",
    "QUALITY",
    "Association",
    "Fix",
    "LandmarksBackend",
    "LandmarksConfig",
    "LandmarksLocalizer",
    "associate",
    "compatible",
    "locate_from_snapshot",
    "solve",
    "triangulate",
]
