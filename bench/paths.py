"""The repository's folders and the shipped files the benchmarks read."""

from __future__ import annotations

from pathlib import Path

__all__ = [
    "DATA", "F2000", "GOLDEN", "MAPS", "ROBOTS", "ROOT", "RULES", "SCENARIOS", "TEST_DATA",
]

ROOT = Path(__file__).resolve().parent.parent
"""The repository's root (the benchmarks run from a checkout)."""
MAPS = ROOT / "configs" / "maps"
SCENARIOS = ROOT / "configs" / "scenarios"
ROBOTS = ROOT / "configs" / "robots"
RULES = ROOT / "configs" / "rules"
GOLDEN = ROOT / "tests" / "golden"
TEST_DATA = ROOT / "tests" / "data"
"""The small files kept with the tests that a benchmark runs too."""
F2000 = MAPS / "robocup-f2000-1999.yaml"
"""The RoboCup F-2000 1999 field, the map of most simulated benchmarks."""
DATA = ROOT.parent / "shared" / "data"
"""The real data beside the checkout (read-only; a benchmark skips what is absent)."""
