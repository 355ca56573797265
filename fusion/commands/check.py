"""``fusion check FILE...``: validate map, rule and robot configuration files.

Every problem of every file is printed as ``file:line:col: key: message``; the exit code
is 0 when all files are valid and 2 otherwise. The kind of each file is told by its
top-level keys (``segments``: a map; ``rules``: a rule file; ``localizers``: a robot
configuration) unless ``--kind`` says it.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from fusion.errors import InputError, Problem
from fusion.maps import check_map
from fusion.robot import check_robot
from fusion.yamlio import load_yaml
from rules.loader import check_rules

__all__ = ["CHECKERS", "check_files", "detect_kind", "register", "run"]

Checker = Callable[[str], list[Problem]]

CHECKERS: dict[str, Checker] = {
    "map": lambda path: check_map(path),
    "rules": lambda path: check_rules(path),
    "robot": lambda path: check_robot(path),
}
"""File kind -> checker returning every problem of the file (empty when valid)."""

_SIGNATURE_KEYS: tuple[tuple[str, str], ...] = (
    ("segments", "map"),
    ("rules", "rules"),
    ("localizers", "robot"),
)


def detect_kind(path: str) -> str:
    """Tell a file's kind from its top-level keys.

    Raises
    ------
    InputError
        When the file cannot be read or parsed, or its keys match no known kind.
    """
    doc = load_yaml(path)
    if isinstance(doc.data, dict):
        for key, kind in _SIGNATURE_KEYS:
            if key in doc.data and kind in CHECKERS:
                return kind
    known = ", ".join(f"'{k}' ({kind})" for k, kind in _SIGNATURE_KEYS if kind in CHECKERS)
    raise InputError.single(
        path, 1, 1, "(document)", f"cannot tell what this file is: expected a top-level {known}"
    )


def check_files(paths: Sequence[str], kind: str | None = None) -> list[Problem]:
    """Every problem of every file, in file order then line order."""
    problems: list[Problem] = []
    for path in paths:
        try:
            k = kind or detect_kind(path)
            problems.extend(CHECKERS[k](path))
        except InputError as exc:
            problems.extend(exc.problems)
    return problems


def register(sub: Any) -> None:
    """Add the ``check`` parser to the ``fusion`` sub-parsers."""
    p = sub.add_parser(
        "check",
        help="validate map, rule and robot configuration files",
        description="Validate files and print every problem as file:line:col: key: message.",
    )
    p.add_argument("files", nargs="+", metavar="FILE")
    p.add_argument("--kind", choices=sorted(CHECKERS), help="the files' kind (default: detect)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Entry of ``fusion check``; 0 when every file is valid, 2 otherwise."""
    problems = check_files(args.files, args.kind)
    for p in problems:
        print(p, file=sys.stdout)
    if not problems:
        for f in args.files:
            print(f"{Path(f)}: ok")
        return 0
    return 2
