"""The environment ``make install`` builds holds exactly the locked versions.

``make test-latest`` runs the suite against the newest releases instead and sets
``FUSION_UNLOCKED=1``, which skips this module there.
"""

from __future__ import annotations

import os
import re
from importlib import metadata

import pytest
from paths import ROOT

LOCK = ROOT / "requirements.lock"
PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;]+)")

pytestmark = pytest.mark.skipif(
    os.environ.get("FUSION_UNLOCKED") == "1", reason="make test-latest: not the locked set"
)


def canonical(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def locked() -> dict[str, str]:
    pins = {}
    for line in LOCK.read_text().splitlines():
        m = PIN.match(line)
        if m:
            pins[canonical(m.group(1))] = m.group(2)
    return pins


def test_the_lock_pins_every_requirement() -> None:
    pins = locked()
    for req in metadata.requires("hough-fusion") or []:
        name = canonical(re.split(r"[\s\[<>=!~;(]", req, maxsplit=1)[0])
        assert name in pins, f"{req!r} is not pinned in requirements.lock"


def test_installed_versions_are_the_locked_ones() -> None:
    installed = {canonical(d.metadata["Name"]): d.version for d in metadata.distributions()}
    wrong = {name: (version, installed.get(name)) for name, version in locked().items()
             if installed.get(name) != version}
    assert not wrong, f"locked != installed: {wrong}"
    extra = sorted(set(installed) - set(locked()) - {"hough-fusion"})
    assert not extra, f"installed but not locked: {extra}"
