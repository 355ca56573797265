"""Small maps the tests build scans in, and points on lines for the Hough tests (one
definition each)."""

from __future__ import annotations

import math

import numpy as np

from fusion.types import FieldMap, FloatArray, Segment
from localizers.hough import HoughConfig

D_THETA = math.radians(HoughConfig().d_theta_deg)
"""The Hough grid's theta step of a robot file that does not set it, radians."""
D_RHO = HoughConfig().d_rho_m
"""The Hough grid's rho step of a robot file that does not set it, metres."""


ONE_WALL = FieldMap("test", (Segment("a", "wall", (-4.5, -2.5), (4.5, -2.5)),))
"""One wall along y = -2.5 m: the map of the engine tests, whose localizers are scripted."""


def line_points(theta: float, rho: float, n: int, half: float, rng: np.random.Generator,
                sigma: float = 0.0, centre: float = 0.0) -> FloatArray:
    """``n`` points on the line ``(theta, rho)`` (Hough convention), at along-line positions
    drawn uniformly in ``centre +- half``, with Gaussian noise ``sigma`` on each coordinate."""
    u = centre + rng.uniform(-half, half, n)
    nrm = np.array([math.cos(theta), math.sin(theta)])
    tan = np.array([-math.sin(theta), math.cos(theta)])
    pts = rho * nrm + u[:, None] * tan
    return np.asarray(pts + rng.normal(0.0, sigma, pts.shape) if sigma else pts)


def room(cupboard: bool = True) -> FieldMap:
    """An 8 m x 5 m room with a pillar (and, with ``cupboard``, a slanted cupboard): no
    symmetry, so one pose explains a scan."""
    s = [
        Segment("s", "wall", (0.0, 0.0), (8.0, 0.0)),
        Segment("e", "wall", (8.0, 0.0), (8.0, 5.0)),
        Segment("n", "wall", (8.0, 5.0), (0.0, 5.0)),
        Segment("w", "wall", (0.0, 5.0), (0.0, 0.0)),
        Segment("p1", "wall", (5.0, 2.0), (5.6, 2.0)),
        Segment("p2", "wall", (5.6, 2.0), (5.6, 2.5)),
    ]
    if cupboard:
        s.append(Segment("c", "wall", (1.0, 4.2), (2.5, 4.6)))
    return FieldMap("room", tuple(s))


def corridor() -> FieldMap:
    """Two parallel walls 40 m long and 2 m apart (``y = +-1``) only: the heading and the
    position across them are seen, the position along them is not (a partial fix)."""
    s = [
        Segment("l", "wall", (-20.0, 1.0), (20.0, 1.0)),
        Segment("r", "wall", (-20.0, -1.0), (20.0, -1.0)),
    ]
    return FieldMap("corridor", tuple(s))
