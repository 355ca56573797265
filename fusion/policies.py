"""Choosing a fusion policy by name or rule file: what ``--policy`` accepts.

Built-in names (the contract): ``odometry`` (dead reckoning), ``hough`` (every Hough
correction that passes its gate), ``ekf`` (the EKF comparison path). Anything else is a
path to a rule file.
"""

from __future__ import annotations

import difflib
from pathlib import Path

from fusion.errors import InputError, UsageError
from fusion.replay import DeadReckoning, Policy
from fusion.types import FieldMap

__all__ = ["BUILTIN_POLICIES", "make_policy"]

BUILTIN_POLICIES: tuple[str, ...] = ("odometry",)
"""The built-in policy names available in this version."""


def make_policy(spec: str, field_map: FieldMap) -> Policy:
    """Build the policy ``spec`` names, for ``field_map``.

    Parameters
    ----------
    spec : str
        A built-in name (:data:`BUILTIN_POLICIES`) or a rule file path.
    field_map : FieldMap
        The reference map (``field`` frame).

    Raises
    ------
    UsageError
        For an unknown name that is not a file (with a suggestion).
    InputError
        For an invalid rule file.
    """
    if spec == "odometry":
        return DeadReckoning()
    looks_like_file = spec.endswith((".yaml", ".yml")) or "/" in spec
    if looks_like_file and Path(spec).exists():
        raise InputError.single(spec, 0, 0, "(file)",
                                "rule files need the rule engine, which this version lacks")
    close = difflib.get_close_matches(spec, BUILTIN_POLICIES, n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    known = ", ".join(BUILTIN_POLICIES)
    raise UsageError(f"unknown policy {spec!r} (built-in: {known}; or a rule file){hint}")
