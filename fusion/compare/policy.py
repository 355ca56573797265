"""Building the policies of a comparison: the one call into :mod:`fusion.policies`.

Every place of :mod:`fusion.compare` that needs a policy goes through
:func:`build_policy`, so a change of :func:`fusion.policies.make_policy`'s signature is a
change of one line here.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from fusion.maps import load_map
from fusion.policies import make_policy
from fusion.replay import Policy
from fusion.robot import RobotConfig, load_robot
from fusion.types import FieldMap

__all__ = ["build_policy", "cached_map", "cached_robot", "policy_label", "resolve_spec"]


def build_policy(spec: str, field_map: FieldMap, robot: RobotConfig | None) -> Policy:
    """The policy ``spec`` (a built-in name or a rule file) for ``field_map`` and ``robot``.

    ``robot`` is None for the shipped default robot configuration.

    Raises
    ------
    UsageError
        For an unknown policy name.
    InputError
        For an invalid rule file.
    """
    return make_policy(spec, field_map, robot)


def resolve_spec(spec: str) -> str:
    """An existing file becomes its absolute path (workers may run elsewhere); a built-in
    name stays as it is."""
    p = Path(spec)
    return str(p.resolve()) if p.is_file() else spec


def policy_label(spec: str) -> str:
    """The name a policy has in tables and file names: a rule file's stem, or the name."""
    p = Path(spec)
    if p.suffix in (".yaml", ".yml") or p.is_file():
        return p.stem
    return spec


@lru_cache(maxsize=16)
def cached_map(path: str) -> FieldMap:
    """:func:`fusion.maps.load_map`, once per worker process and map file."""
    return load_map(path)


@lru_cache(maxsize=16)
def cached_robot(path: str) -> RobotConfig:
    """:func:`fusion.robot.load_robot`, once per worker process and robot file."""
    return load_robot(path)
