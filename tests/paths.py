"""The repository's folders and shipped files the tests read (one definition for all)."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs"
MAPS = CONFIGS / "maps"
RULES = CONFIGS / "rules"
ROBOTS = CONFIGS / "robots"
SCENARIOS = CONFIGS / "scenarios"
TESTS = ROOT / "tests"
TEST_DATA = TESTS / "data"
"""The few real lines and the small files kept with the tests (tests/data)."""
PLUGINS = TESTS / "plugins"
GOLDEN = TESTS / "golden"
DOCS = ROOT / "docs"
SHARED_DATA = ROOT.parent / "shared" / "data"
"""The real logs and images recorded by others (../shared/data), read in place."""

F2000_MAP = MAPS / "robocup-f2000-1999.yaml"
OFFICE_MAP = MAPS / "office.yaml"
SPL_MAP = MAPS / "spl-2020.yaml"
