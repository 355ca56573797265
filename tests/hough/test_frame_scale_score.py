"""The frame's range scale as a nuisance parameter of global matching's scores."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fusion.geometry import inverse, transform_points
from fusion.types import FieldMap, FloatArray, Segment
from localizers.hough import HoughConfig, HoughLocalizer
from localizers.hough.refmap import build_reference
from localizers.hough.scoring import frame_scales, score_poses, score_poses_scaled

TRUE = np.array([2.2, 1.6, 0.4])
TOL = 0.06


def room() -> FieldMap:
    """A 6 x 4 m room of four walls."""
    c = [(0.0, 0.0), (6.0, 0.0), (6.0, 4.0), (0.0, 4.0)]
    return FieldMap("room", tuple(
        Segment(f"w{i}", "wall", c[i], c[(i + 1) % 4]) for i in range(4)))


def wall_scan(scale: float, rng: np.random.Generator) -> FloatArray:
    """Points on the four walls seen from ``TRUE`` (``base`` frame, 1 cm noise), every
    range times ``scale``: a camera frame whose pitch is off."""
    t = np.linspace(0.02, 0.98, 60)
    walls = [((0.0, 0.0), (6.0, 0.0)), ((6.0, 0.0), (6.0, 4.0)),
             ((6.0, 4.0), (0.0, 4.0)), ((0.0, 4.0), (0.0, 0.0))]
    pf = np.vstack([np.outer(1 - t, a) + np.outer(t, b) for a, b in walls])
    pts = transform_points(inverse(TRUE), pf) * scale
    return np.asarray(pts + rng.normal(0.0, 0.01, pts.shape))


def test_a_frame_of_scaled_ranges_scores_at_its_scale() -> None:
    ref = build_reference(room())
    pts = wall_scan(1.04, np.random.default_rng(0))
    plain = float(score_poses(ref, pts, TRUE, TOL)[0])
    scales = frame_scales(0.03, pts, TOL)
    scaled = float(score_poses_scaled(ref, pts, TRUE, TOL, scales)[0])
    # 4 % longer ranges put the far points 10-20 cm beyond the walls, seen through them
    assert plain < 0.3
    assert scaled > 0.9
    # a frame without a scale error scores the same either way
    exact = wall_scan(1.0, np.random.default_rng(1))
    assert float(score_poses_scaled(ref, exact, TRUE, TOL, scales)[0]) > 0.95


def test_frame_scales_step_by_the_tolerance_at_the_far_ranges() -> None:
    pts = wall_scan(1.0, np.random.default_rng(2))
    r_far = float(np.percentile(np.hypot(pts[:, 0], pts[:, 1]), 90.0))
    scales = frame_scales(0.03, pts, TOL)
    assert scales[0] == 0.0
    pos = sorted(s for s in scales if s > 0)
    neg = sorted(-s for s in scales if s < 0)
    assert pos == neg
    assert len(pos) == min(4, math.floor(3 * 0.03 * r_far / TOL))
    assert np.allclose(np.diff([0.0, *pos]), TOL / r_far)
    assert max(pos) <= 3 * 0.03 + 1e-12
    # a sensor without a scale error (a laser): the ranges as they are
    assert frame_scales(0.0, pts, TOL) == (0.0,)
    assert frame_scales(0.001, pts, TOL) == (0.0,)
    assert len(frame_scales(0.5, pts, TOL)) == 9


@settings(max_examples=25, deadline=None)
@given(x=st.floats(0.3, 5.7), y=st.floats(0.3, 3.7), th=st.floats(-math.pi, math.pi),
       scale=st.floats(0.9, 1.1))
def test_the_scaled_score_is_never_below_the_plain_one(
        x: float, y: float, th: float, scale: float) -> None:
    ref = build_reference(room())
    pts = wall_scan(scale, np.random.default_rng(3))
    poses = np.array([[x, y, th], TRUE])
    scales = frame_scales(0.05, pts, TOL)
    plain = score_poses(ref, pts, poses, TOL)
    scaled = score_poses_scaled(ref, pts, poses, TOL, scales)
    assert np.all(scaled >= plain)
    assert np.all(scaled <= 1.0)


def test_global_matching_takes_the_frame_scale_out() -> None:
    """The localizer's spread of the frame scale (here the robot file's, not learned)
    sets the scales: a frame of 4 % longer ranges fits the map nowhere unscaled, and
    near its true pose with them (the room's mirror image fits as well)."""
    pts = wall_scan(1.04, np.random.default_rng(4))

    def search(rel: float) -> list[tuple[float, float]]:
        loc = HoughLocalizer("hough", HoughConfig(range_sigma_rel=rel, range_noise="fixed"),
                             room())
        rep = loc.search(pts, 0.0, top_k=3)
        return [(math.hypot(p.x - TRUE[0], p.y - TRUE[1]), s) for p, s in rep.candidates]

    assert search(0.0) == []
    found = search(0.03)
    near = [s for d, s in found if d < 0.15]
    assert near
    assert max(near) >= HoughConfig().min_score
    assert max(near) >= max(s for _, s in found) - 1e-9


@settings(max_examples=25, deadline=None)
@given(x=st.floats(0.3, 5.7), y=st.floats(0.3, 3.7), th=st.floats(-math.pi, math.pi),
       scale=st.floats(0.9, 1.1))
def test_all_scales_at_once_score_as_each_scaled_frame(
        x: float, y: float, th: float, scale: float) -> None:
    ref = build_reference(room())
    pts = wall_scan(scale, np.random.default_rng(5))
    poses = np.array([[x, y, th], TRUE, [x, y, th + 1.0]])
    scales = frame_scales(0.05, pts, TOL)
    each = np.max([score_poses(ref, pts * (1.0 + s), poses, TOL) for s in scales], axis=0)
    # the same tests; a point at the tolerance may count otherwise after rounding
    assert score_poses_scaled(ref, pts, poses, TOL, scales) == pytest.approx(
        each, abs=1.5 / len(pts))
