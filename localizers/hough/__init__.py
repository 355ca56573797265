"""The Hough map matcher (Iocchi & Nardi): the ``hough`` localizer and what its users need.

The modules, bottom to top: :mod:`.transform` (voting, peaks, line refinement),
:mod:`.refmap` (the map in the Hough domain), :mod:`.tracking` (line matching and the
displacement), :mod:`.scoring` and :mod:`.global_search` (global matching),
:mod:`.refine` (point refinement), :mod:`.noise` (the learned range noise),
:mod:`.config` and :mod:`.localizer`. The compiled kernels (:mod:`._kernels`,
:mod:`._track_kernels`, :mod:`._point_kernels`; their arguments in one form each,
:mod:`._kernel_args`) are the implementation and the only numba importers.
"""

from localizers.hough.config import HoughConfig
from localizers.hough.localizer import HoughBackend, HoughLocalizer
from localizers.hough.refine import SegmentField, refine_pose, segment_field
from localizers.hough.refmap import ReferenceMap, build_reference, predict_lines, visible_segments
from localizers.hough.reports import QUALITY
from localizers.hough.transform import HoughTransform, LineParams, Lines, detect_lines, find_lines

__all__ = [
    "QUALITY",
    "HoughBackend",
    "HoughConfig",
    "HoughLocalizer",
    "HoughTransform",
    "LineParams",
    "Lines",
    "ReferenceMap",
    "SegmentField",
    "build_reference",
    "detect_lines",
    "find_lines",
    "predict_lines",
    "refine_pose",
    "segment_field",
    "visible_segments",
]
