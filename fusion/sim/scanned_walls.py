"""Walls as a map built from real scans has them: in short pieces, a few missing.

``fusion map build`` turns a building's scans into hundreds or thousands of short segments
(curved or rough walls, gaps where nothing was seen). Global matching on such maps takes a
path of its own (``localizers.hough.scoring``, on maps of many segments), and its tests
and benchmark need maps of that kind with known walls.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from fusion.types import Segment

__all__ = ["scanned_walls"]

Point = tuple[float, float]


def scanned_walls(walls: Iterable[tuple[Point, Point]], rng: np.random.Generator,
                  piece_m: tuple[float, float] = (0.1, 0.4), missing: float = 0.03
                  ) -> tuple[Segment, ...]:
    """Each wall ``(a, b)`` (metres) cut into consecutive pieces of uniformly random
    lengths in ``piece_m`` (the last one shorter), each piece left out with probability
    ``missing``; the segments are ids ``s0``, ``s1``, ... of kind ``wall``, in order."""
    segs: list[Segment] = []
    for a, b in walls:
        pa, pb = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
        length = float(np.hypot(*(pb - pa)))
        t = 0.0
        while t < length - 1e-9:
            dt = min(length - t, float(rng.uniform(*piece_m)))
            p, q = pa + (pb - pa) * t / length, pa + (pb - pa) * (t + dt) / length
            if rng.random() > missing:
                segs.append(Segment(f"s{len(segs)}", "wall", (float(p[0]), float(p[1])),
                                    (float(q[0]), float(q[1]))))
            t += dt
    return tuple(segs)
