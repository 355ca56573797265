"""The rule language's built-in description of the standard localizers is a copy (rules
may not import localizers): these tests keep it equal to what the backends declare, and
the reference in docs/rules.md complete."""

from __future__ import annotations

from pathlib import Path

import pytest

from localizers.registry import get_backend
from rules.schema import STANDARD_LOCALIZERS, default_schema

DOCS = Path(__file__).resolve().parent.parent / "docs" / "rules.md"


@pytest.mark.parametrize("kind", sorted(STANDARD_LOCALIZERS))
def test_standard_figures_equal_the_backends_quality(kind: str) -> None:
    declared = dict(getattr(get_backend(kind), "QUALITY", {}))  # optional for plugins
    copied = {name: t for name, (t, _doc) in STANDARD_LOCALIZERS[kind].items()}
    assert copied == declared


def test_every_name_of_the_default_schema_is_in_the_reference() -> None:
    text = DOCS.read_text()
    missing = [n for n in default_schema().names if f"| `{n}` |" not in text]
    assert missing == []
