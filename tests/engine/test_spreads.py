"""The estimate's figures of spread, from its covariance (the rules' estimate.sigma_*)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from fusion.engine.info import spreads


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), scale=st.floats(1e-8, 1e2))
def test_the_worst_direction_is_the_largest_eigenvalue(seed: int, scale: float) -> None:
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(3, 3))
    cov = a @ a.T * scale
    sx, sy, pos, theta_deg = spreads(cov)
    assert sx == math.sqrt(cov[0, 0])
    assert sy == math.sqrt(cov[1, 1])
    assert math.isclose(pos, float(np.sqrt(np.linalg.eigvalsh(cov[:2, :2])[-1])),
                        rel_tol=1e-9)
    assert pos >= max(sx, sy) * (1 - 1e-12)
    assert math.isclose(theta_deg, math.degrees(math.sqrt(cov[2, 2])), rel_tol=1e-12)


def test_rounding_below_zero_is_no_spread() -> None:
    cov = np.diag([-1e-20, 4e-4, -1e-22])
    assert spreads(cov) == (0.0, 0.02, 0.02, 0.0)
