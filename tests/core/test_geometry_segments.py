"""fusion.geometry.point_segment_distance: the one point-to-segment distance (the Hough
scoring and the simulator's free space use it)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from fusion.geometry import point_segment_distance

coord = st.floats(-10.0, 10.0, allow_nan=False)
point = st.tuples(coord, coord)


@settings(max_examples=200, deadline=None)
@given(p=st.lists(point, min_size=1, max_size=5), a=st.lists(point, min_size=1, max_size=4),
       b=st.lists(point, min_size=4, max_size=4))
def test_the_distance_is_the_nearest_point_of_each_segment(
    p: list[tuple[float, float]], a: list[tuple[float, float]], b: list[tuple[float, float]]
) -> None:
    pa, sa, sb = np.array(p), np.array(a), np.array(b)[: len(a)]
    d = point_segment_distance(pa, sa, sb)
    assert d.shape == (len(pa), len(sa))
    # the segment sampled densely: the distance is the samples' minimum, to the spacing
    t = np.linspace(0.0, 1.0, 2001)
    for w in range(len(sa)):
        samples = sa[w] + t[:, None] * (sb[w] - sa[w])
        brute = np.hypot(*(pa[:, None, :] - samples[None, :, :]).transpose(2, 0, 1)).min(axis=1)
        spacing = float(np.hypot(*(sb[w] - sa[w]))) / 2000
        assert np.all(d[:, w] <= brute + 1e-9)
        assert np.all(d[:, w] >= brute - spacing - 1e-9)


def test_points_on_a_segment_and_a_segment_of_zero_length() -> None:
    a, b = np.array([[0.0, 0.0], [2.0, 2.0]]), np.array([[4.0, 0.0], [2.0, 2.0]])
    p = np.array([[1.0, 0.0], [5.0, 0.0], [2.0, 3.0]])
    d = point_segment_distance(p, a, b)
    np.testing.assert_allclose(d[:, 0], [0.0, 1.0, 3.0], atol=1e-12)  # past the end: to it
    np.testing.assert_allclose(d[:, 1], [np.hypot(1.0, 2.0), np.hypot(3.0, 2.0), 1.0])
