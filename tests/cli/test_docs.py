"""The examples in the user docs run and print what the docs say they print."""

from __future__ import annotations

import contextlib
import doctest
import io
import os
import re
from pathlib import Path

import pytest
from paths import ROOT

DOCS = ROOT / "docs"
PAIR = re.compile(r"```python\n(.*?)```\s*\n+prints\s*\n+```\n(.*?)```", re.S)


@pytest.mark.parametrize("name", ["api.md"])
def test_python_examples_print_what_the_docs_say(name: str, tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(DOCS.parent)
    text = (DOCS / name).read_text()
    pairs = PAIR.findall(text)
    assert pairs, f"{name} has no example with its output"
    namespace: dict[str, object] = {}
    for code, expected in pairs:
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            exec(compile(code.replace("/tmp/", f"{tmp_path}{os.sep}"), name, "exec"), namespace)
        assert out.getvalue() == expected


def test_conventions_doctest(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(DOCS.parent)
    result = doctest.testfile(str(DOCS / "conventions.md"), module_relative=False)
    assert result.attempted > 0
    assert result.failed == 0
