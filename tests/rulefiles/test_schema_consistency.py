"""The rules' schema takes each built-in backend's figures from the backend's own
declaration (``QUALITY``), and the reference in docs/rules.md lists every name."""

from __future__ import annotations

from pathlib import Path

import pytest
from paths import DOCS

from fusion.policies import rules_schema, standard_figures, standard_schema
from fusion.robot import load_robot
from localizers.registry import BUILTIN, get_backend

DOCS_RULES = DOCS / "rules.md"


@pytest.mark.parametrize("kind", sorted(BUILTIN))
def test_standard_figures_are_the_backends_declarations(kind: str) -> None:
    declared = dict(getattr(get_backend(kind), "QUALITY", {}))
    assert standard_figures()[kind] == declared
    schema = standard_schema()
    for figure, typ in declared.items():
        assert schema[f"{kind}.{figure}"].type is typ


def test_a_robots_own_names_come_from_its_backends(tmp_path: Path) -> None:
    path = tmp_path / "robot.yaml"
    path.write_text("name: r\nlocalizers:\n  laser: {kind: hough}\n")
    figures, names = rules_schema(load_robot(path))
    assert figures["laser"] == dict(getattr(get_backend("hough"), "QUALITY", {}))
    assert "laser" in names
    assert set(BUILTIN) <= set(names)  # the standard ones stay known


def test_every_name_of_the_standard_schema_is_in_the_reference() -> None:
    text = DOCS_RULES.read_text()
    missing = [n for n in standard_schema().names if f"| `{n}` |" not in text]
    assert missing == []
