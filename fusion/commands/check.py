"""``fusion check FILE...``: validate map, rule, robot, scenario and camera files.

Every problem of every file is printed as ``file:line:col: key: message``; the exit code
is 0 when all files are valid and 2 otherwise. The kind of each file is told by its
top-level keys (``segments``: a map; ``rules``: a rule file; ``localizers``: a robot
configuration; ``duration_s``: a scenario; ``focal_length_mm``: a camera) unless
``--kind`` says it. A rule file is checked against the localizers of a robot (its
localizers' names and figures, as ``fusion run --robot`` runs it): ``--robot ROBOT``, or
the one robot file among FILE..., or else the shipped default robot.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import yaml

from fusion.commands.common import add_command
from fusion.errors import InputError, Problem, problems_of
from fusion.maps import check_map
from fusion.outputs import quiet_broken_pipe
from fusion.robot import RobotConfig, check_robot, default_robot_path, load_robot
from fusion.yamlio import MAP_LIMITS, load_yaml, read_text
from rules.loader import check_rules
from rules.schema import default_schema

__all__ = ["CHECKERS", "check_files", "detect_kind", "register", "run"]

Checker = Callable[[str, RobotConfig | None], list[Problem]]


def _problems_of(load: Callable[[str], object]) -> Checker:
    """A checker from a loader that raises :class:`InputError` with every problem."""
    def check(path: str, robot: RobotConfig | None) -> list[Problem]:
        return problems_of(load, path)
    return check


def _load_scenario(path: str) -> object:
    from fusion.sim.scenario import load_scenario  # the simulator only when asked for

    return load_scenario(path)


def _load_camera(path: str) -> object:
    from fusion.vision.camera import load_camera  # the vision code only when asked for

    return load_camera(path)


def _check_rules(path: str, robot: RobotConfig | None) -> list[Problem]:
    from fusion.policies import rules_schema  # the engine's modules only for rule files

    if robot is None:
        robot = load_robot(default_robot_path())
    figures, names = rules_schema(robot)
    return check_rules(path, default_schema(figures), localizers=names)


CHECKERS: dict[str, Checker] = {
    "map": lambda path, _robot: check_map(path),
    "rules": _check_rules,
    "robot": lambda path, _robot: check_robot(path),
    "scenario": _problems_of(_load_scenario),
    "camera": _problems_of(_load_camera),
}
"""File kind -> checker returning every problem of the file (empty when valid)."""

_SIGNATURE_KEYS: tuple[tuple[str, str], ...] = (
    ("segments", "map"),
    ("rules", "rules"),
    ("localizers", "robot"),
    ("duration_s", "scenario"),
    ("focal_length_mm", "camera"),
)


def _kind_from_keys(text: str) -> str | None:
    """The kind the first signature key among the top-level keys names, read from the
    parser's events up to that key only (a large map is not parsed twice); None when
    there is none or the text is not valid YAML (the full parse then says why)."""
    kinds = dict(_SIGNATURE_KEYS)
    depth = 0
    expect_key = False
    try:
        for ev in yaml.parse(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader)):
            if isinstance(ev, yaml.MappingStartEvent | yaml.SequenceStartEvent):
                if depth == 0 and not isinstance(ev, yaml.MappingStartEvent):
                    return None  # not a mapping: no keys
                if depth == 1:
                    expect_key = True  # this collection is a top-level value
                depth += 1
                if depth == 1:
                    expect_key = True
            elif isinstance(ev, yaml.MappingEndEvent | yaml.SequenceEndEvent):
                depth -= 1
            elif isinstance(ev, yaml.ScalarEvent | yaml.AliasEvent) and depth == 1:
                if expect_key and isinstance(ev, yaml.ScalarEvent) and ev.value in kinds:
                    return kinds[ev.value]
                expect_key = not expect_key
    except yaml.YAMLError:
        return None
    return None


def detect_kind(path: str) -> str:
    """Tell a file's kind from its top-level keys.

    Raises
    ------
    InputError
        When the file cannot be read or parsed, or its keys match no known kind.
    """
    kind = _kind_from_keys(read_text(path, MAP_LIMITS.max_bytes))
    if kind is not None:
        return kind
    load_yaml(path, limits=MAP_LIMITS)  # raises for a file that is not valid YAML
    known = ", ".join(f"'{k}' ({kind})" for k, kind in _SIGNATURE_KEYS)
    raise InputError.single(
        path, 1, 1, "(document)", f"cannot tell what this file is: expected a top-level {known}"
    )


def check_files(paths: Sequence[str], kind: str | None = None,
                robot: str | None = None) -> list[Problem]:
    """Every problem of every file, in file order then line order.

    ``robot``: the robot configuration rule files are checked against; by default the
    one robot file among ``paths`` (when there is exactly one and it is valid), else the
    shipped default robot.
    """
    problems: list[Problem] = []
    kinds: dict[str, str] = {}
    for path in paths:
        try:
            kinds[path] = kind or detect_kind(path)
        except InputError as exc:
            problems.extend(exc.problems)
    config: RobotConfig | None = None
    robots = [p for p, k in kinds.items() if k == "robot"]
    try:
        if robot is not None:
            config = load_robot(robot)
        elif len(robots) == 1 and "rules" in kinds.values():
            config = load_robot(robots[0])
    except InputError as exc:
        if robot is not None:  # the robot asked for: its problems come first
            problems.extend(exc.problems)
    for path in paths:
        if path in kinds:
            problems.extend(CHECKERS[kinds[path]](path, config))
    return problems


def register(sub: Any) -> None:
    """Add the ``check`` parser to the ``fusion`` sub-parsers."""
    p = add_command(sub, "check", run, "validate map, rule, robot, scenario and camera files")
    p.add_argument("files", nargs="+", metavar="FILE")
    p.add_argument("--kind", choices=sorted(CHECKERS), help="the files' kind (default: detect)")
    p.add_argument("--robot", metavar="ROBOT", default=None,
                   help="robot configuration whose localizers rule files are checked "
                   "against (default: the robot file among FILE..., else the shipped one)")


def run(args: argparse.Namespace) -> int:
    """Validate files and print every problem as file:line:col: key: message.

    Exit code 0 when every file is valid, 2 otherwise.
    """
    problems = check_files(args.files, args.kind, args.robot)
    status = 2 if problems else 0
    with quiet_broken_pipe():  # `fusion check ... | head` stops quietly, status kept
        for p in problems:
            print(p, file=sys.stdout)
        if not problems:
            for f in args.files:
                print(f"{Path(f)}: ok")
    return status
