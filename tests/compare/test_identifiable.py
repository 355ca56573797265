"""Could the data tell: the true pose is singled out by views that fix it, and not by views
that leave a direction open (fusion.compare.identifiable)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scenes import corridor, room

from fusion.compare.identifiable import IdentifyParams, View, identifiability, window_views
from fusion.geometry import compose, inverse, relative, transform_points
from fusion.types import (
    FieldMap,
    FloatArray,
    GroundTruthRecord,
    Landmark,
    LandmarkObservation,
    OdometryRecord,
    Pose,
    RangePointsRecord,
    Record,
)


def seen(field_map: FieldMap, pose: FloatArray, reach: float = 4.0,
         spacing: float = 0.05) -> FloatArray:
    """Points every ``spacing`` on the map's segments within ``reach`` of the robot at
    ``pose``, in its frame (no occlusion: the score does not model it)."""
    parts = []
    for a, b in zip(field_map.seg_start, field_map.seg_end, strict=True):
        n = max(2, int(np.hypot(*(b - a)) / spacing))
        parts.append(a + np.linspace(0.0, 1.0, n)[:, None] * (b - a))
    world = np.vstack(parts)
    world = world[np.hypot(*(world - pose[:2]).T) <= reach]
    return transform_points(inverse(pose), world)


def frames(field_map: FieldMap, end: FloatArray, n: int = 4) -> list[View]:
    """``n`` frames of a robot driving 0.1 m a frame to ``end``, with their true motion."""
    out = []
    for k in range(n):
        back = np.array([-0.1 * (n - 1 - k), 0.0, 0.0])
        at = compose(end, back)
        out.append(View(relative(end, at), seen(field_map, at)))
    return out


@settings(max_examples=5, deadline=None)
@given(x=st.floats(2.0, 6.0), y=st.floats(1.5, 3.5), th=st.floats(-math.pi, math.pi),
       dx=st.floats(-0.8, 0.8), dth=st.floats(-0.6, 0.6))
def test_views_of_an_asymmetric_room_single_out_the_true_pose(x: float, y: float, th: float,
                                                              dx: float, dth: float) -> None:
    truth = np.array([x, y, th])
    centre = truth + np.array([dx, -dx, dth])
    r = identifiability(room(), frames(room(), truth), truth, centre, IdentifyParams())
    assert r.identified
    assert r.margin > 1.0
    assert r.frames == 4


def test_a_corridor_leaves_the_position_along_it_open() -> None:
    truth = np.array([0.3, 0.2, 0.1])
    r = identifiability(corridor(), frames(corridor(), truth), truth, truth, IdentifyParams())
    assert not r.identified
    # the rival is the same heading, along the walls
    assert r.rival_m >= 2.0 * IdentifyParams().near_m - 1e-6
    assert abs(r.rival_deg) <= 2.0


def test_in_a_corridor_the_search_prior_picks_the_place_along_it() -> None:
    """Views that fit every place along the walls leave the prior to choose: its centre
    1 m along them is where the best pose is, and the truth loses by its log density."""
    truth = np.array([0.3, 0.2, 0.1])
    centre = compose(truth, np.array([1.0, 0.0, 0.0]))
    r = identifiability(corridor(), frames(corridor(), truth), truth, centre, IdentifyParams())
    assert not r.identified
    assert r.margin < -0.3
    assert abs(r.rival_m - 1.0) <= 0.15


def test_a_landmark_seen_in_the_corridor_fixes_the_position_along_it() -> None:
    walls = corridor()
    post = Landmark("p", "goal_post", (1.5, 1.0))
    field_map = FieldMap("corridor+post", walls.segments, (post,))
    truth = np.array([0.3, 0.2, 0.1])
    rel = transform_points(inverse(truth), np.array([post.position]))[0]
    obs = LandmarkObservation("goal_post", math.atan2(rel[1], rel[0]), float(np.hypot(*rel)))
    views = [*frames(field_map, truth), View(np.zeros(3), np.zeros((0, 2)), (obs,))]
    r = identifiability(field_map, views, truth, truth, IdentifyParams())
    assert r.identified
    assert r.observations == 1


def test_window_views_take_the_window_with_the_true_motion() -> None:
    poses = [np.array([1.0 + 0.1 * k, 2.0, 0.05 * k]) for k in range(6)]
    odom = [np.array([0.1 * k, 0.0, 0.05 * k]) for k in range(6)]
    recs: list[Record] = []
    for k, (p, o) in enumerate(zip(poses, odom, strict=True)):
        t = 0.1 * k
        recs.append(GroundTruthRecord(t, Pose.from_array(p)))
        recs.append(OdometryRecord(t, Pose.from_array(o)))
        recs.append(RangePointsRecord(t, np.array([[1.0 + k, 0.0]])))
    views, end, centre = window_views(recs, 0.15, 0.45)
    assert [float(v.points[0, 0]) for v in views] == [3.0, 4.0, 5.0]
    assert end is not None
    assert np.allclose(end, poses[4])
    # the first view's motion brings its frame to the end's
    assert np.allclose(views[0].motion, relative(poses[4], poses[2]))
    # the prior's centre: the true pose before the window moved with odometry
    assert centre is not None
    assert np.allclose(centre, poses[4], atol=1e-9)


def test_a_window_without_data_has_no_pose() -> None:
    recs = [GroundTruthRecord(0.0, Pose(0.0, 0.0, 0.0))]
    views, end, centre = window_views(recs, 0.0, 1.0)
    assert views == []
    assert end is None
    assert centre is None
