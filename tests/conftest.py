"""Fixtures shared by the test files: the shipped maps, loaded once per session.

A :class:`~fusion.types.FieldMap` is frozen (its arrays read-only), so one instance
serves every test. Paths are constants in ``tests/paths.py``.
"""

from __future__ import annotations

import pytest
from paths import F2000_MAP, OFFICE_MAP, SPL_MAP

from fusion.maps import load_map
from fusion.types import FieldMap


@pytest.fixture(scope="session")
def f2000_map() -> FieldMap:
    """The RoboCup F-2000 1999 field of the paper."""
    return load_map(F2000_MAP)


@pytest.fixture(scope="session")
def office_map() -> FieldMap:
    """The office of the 360-degree laser scenario."""
    return load_map(OFFICE_MAP)


@pytest.fixture(scope="session")
def spl_map() -> FieldMap:
    """The RoboCup SPL 2020 field (symmetric)."""
    return load_map(SPL_MAP)
