"""What a fresh interpreter imports: for the tests of which modules a use loads."""

from __future__ import annotations

import json
import subprocess
import sys

from paths import ROOT

_MARK = "modules loaded: "


def modules_after(code: str) -> set[str]:
    """The names in ``sys.modules`` after running ``code`` in a fresh interpreter, from the
    repository's root (what it prints itself is passed over)."""
    probe = f"{code}\nimport json, sys\nprint({_MARK!r} + json.dumps(sorted(sys.modules)))\n"
    done = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True,
                          text=True, check=True)
    last = done.stdout.splitlines()[-1]
    assert last.startswith(_MARK), done.stdout
    return set(json.loads(last[len(_MARK):]))
