"""fusion.sim.scanned_walls: walls in short pieces, as a map built from scans has them."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from fusion.sim.scanned_walls import scanned_walls


def test_the_pieces_cover_each_wall_end_to_end() -> None:
    walls = [((0.0, 0.0), (10.0, 0.0)), ((2.0, 1.0), (2.0, 7.5))]
    segs = scanned_walls(walls, np.random.default_rng(1), missing=0.0)
    assert [s.id for s in segs] == [f"s{i}" for i in range(len(segs))]
    for (a, b), wall in zip(walls, ([s for s in segs if s.start[1] == 0.0 == s.end[1]],
                                    [s for s in segs if s.start[0] == 2.0 == s.end[0]]),
                            strict=True):
        assert wall[0].start == pytest.approx(a)
        assert wall[-1].end == pytest.approx(b)
        for p, q in itertools.pairwise(wall):
            assert q.start == pytest.approx(p.end)  # no gap, no overlap
        lengths = np.array([np.hypot(s.end[0] - s.start[0], s.end[1] - s.start[1])
                            for s in wall])
        assert np.all(lengths[:-1] >= 0.1 - 1e-12)
        assert np.all(lengths <= 0.4 + 1e-12)
        assert float(lengths.sum()) == pytest.approx(float(np.hypot(b[0] - a[0], b[1] - a[1])))


def test_missing_pieces_are_left_out_at_their_rate() -> None:
    wall = [((0.0, 0.0), (500.0, 0.0))]
    every = scanned_walls(wall, np.random.default_rng(2), missing=0.0)
    some = scanned_walls(wall, np.random.default_rng(2), missing=0.2)
    assert len(some) == pytest.approx(0.8 * len(every), rel=0.1)
    assert scanned_walls(wall, np.random.default_rng(2), missing=1.0) == ()
