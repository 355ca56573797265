"""The robust figures and the ring of samples shared by the learners of noise."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from localizers.robust import MAD_TO_SIGMA, Ring, clean_spread


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 12), st.lists(st.integers(1, 9), min_size=1, max_size=12))
def test_a_ring_keeps_the_last_samples_in_time_order(memory: int, batches: list[int]) -> None:
    ring, every = Ring(memory), list[float]()
    for i, n in enumerate(batches):
        values = np.arange(len(every), len(every) + n, dtype=np.float64)
        every += values.tolist()
        if i % 2:
            ring.add(values)
        else:
            for v in values.tolist():
                ring.add_one(v)
    assert ring.count == len(every)
    assert ring.kept()[ring.oldest_first()].tolist() == every[-memory:]
    ring.clear()
    assert len(ring.kept()) == 0


def test_the_clean_spread_leaves_the_episodes_out() -> None:
    rng = np.random.default_rng(3)
    noise = rng.normal(0.2, 0.01, 400)
    values = np.concatenate([noise, np.full(40, 3.0)])  # an episode far from the noise
    clean = clean_spread(values)
    assert len(clean.members) == pytest.approx(400, abs=3)
    assert np.all(clean.members < 400)
    assert clean.center == pytest.approx(0.2, abs=0.002)
    assert clean.spread == pytest.approx(0.01, rel=0.15)
    assert MAD_TO_SIGMA == pytest.approx(1 / 0.6744898, rel=1e-4)
