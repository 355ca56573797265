"""What the landmarks seen tell the hypotheses of active localization: an anonymous
corner, a post's range (``fusion.engine.hypotheses.evidence``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import fusion.types as ft
from fusion.engine import EngineOptions
from fusion.engine.hypotheses import evidence

CORNERS = ft.FieldMap("corners", (ft.Segment("a", "wall", (-4.0, -2.0), (4.0, -2.0)),), (
    ft.Landmark("c0", "corner", (-4.0, -2.0)), ft.Landmark("c1", "corner", (4.0, -2.0)),
    ft.Landmark("p0", "goal_post", (4.0, 1.0), "blue")))


def _corner_seen(bearing: float, rng: float | None, color: str | None = None) -> ft.Cycle:
    ob = ft.LandmarkObservation("goal_post" if color else "corner", bearing, rng, color=color)
    return ft.Cycle(0.0, ft.OdometryRecord(0.0, ft.Pose(0.0, 0.0, 0.0)),
                   (ft.LandmarksRecord(0.0, (ob,)),), (), 0)


@pytest.mark.parametrize(("pose", "rng", "factor"), [
    ((-3.0, -1.0, math.radians(-135.0)), 1.41, 1.0),  # c0 straight ahead at 1.41 m
    ((-3.0, -1.0, math.radians(-135.0)), None, 1.0),  # no range: the bearing fits
    ((-3.0, -1.0, math.radians(-135.0)), 4.0, 0.2),  # c0 ahead, but not 4 m away
    ((1.0, -1.0, math.radians(-135.0)), 1.41, 0.2),  # 4 m along: no corner ahead
    ((5.0, -1.0, math.radians(-45.0)), 1.41, 0.2),  # no corner at -45 deg from there
])
def test_an_anonymous_corner_contradicts_a_pose_with_no_map_corner_where_it_is_seen(
        pose: tuple[float, float, float], rng: float | None, factor: float) -> None:
    """A corner seen without id or colour fits any map corner at its bearing (within 25
    degrees) and, when it has one, its range: a pose from which no corner of the map lies
    there is contradicted, as one turned from the compass is."""
    cycle = _corner_seen(0.0, rng)
    got = evidence(np.array(pose), [], None, cycle, CORNERS, EngineOptions())
    assert got == pytest.approx(factor)


@pytest.mark.parametrize(("rng", "factor"), [(2.0, 1.0), (None, 1.0), (4.0, 0.2)])
def test_a_coloured_post_at_its_bearing_but_not_its_range_contradicts_a_pose(
        rng: float | None, factor: float) -> None:
    cycle = _corner_seen(0.0, rng, color="blue")  # p0 straight ahead, 2 m away
    got = evidence(np.array([2.0, 1.0, 0.0]), [], None, cycle, CORNERS, EngineOptions())
    assert got == pytest.approx(factor)


@pytest.mark.parametrize(("shape", "factor"), [(None, 1.0), ("L", 1.0), ("T", 0.2)])
def test_a_corner_of_another_shape_does_not_fit(shape: str | None, factor: float) -> None:
    """A corner's shape, when seen and mapped, must agree (the landmarks' own test of what
    an observation may be): a T seen where the map has an L, its T elsewhere, does not
    fit."""
    shaped = ft.FieldMap("shaped", CORNERS.segments, (
        ft.Landmark("c0", "corner", (-4.0, -2.0), shape="L"),
        ft.Landmark("c1", "corner", (4.0, -2.0), shape="T")))
    ob = ft.LandmarkObservation("corner", 0.0, 1.41, shape=shape)
    cycle = ft.Cycle(0.0, ft.OdometryRecord(0.0, ft.Pose(0.0, 0.0, 0.0)),
                     (ft.LandmarksRecord(0.0, (ob,)),), (), 0)
    pose = np.array([-3.0, -1.0, math.radians(-135.0)])
    assert evidence(pose, [], None, cycle, shaped, EngineOptions()) == pytest.approx(factor)


def test_a_landmark_nothing_of_the_map_may_be_says_nothing() -> None:
    """A yellow post on a map whose only post is blue fits no map landmark from any pose:
    it is no evidence against the hypothesis (the detector, or the map, is wrong), while a
    blue one at the same bearing from the same pose contradicts it."""
    pose = np.array([0.0, 0.0, 0.0])  # the blue post is 45 deg to the left, 4.1 m away
    yellow = _corner_seen(-1.0, 2.0, color="yellow")
    blue = _corner_seen(-1.0, 2.0, color="blue")
    assert evidence(pose, [], None, yellow, CORNERS, EngineOptions()) == pytest.approx(1.0)
    assert evidence(pose, [], None, blue, CORNERS, EngineOptions()) == pytest.approx(0.2)
