"""The examples in the user docs run and print what the docs say they print."""

from __future__ import annotations

import contextlib
import doctest
import io
import os
import re
from pathlib import Path

import pytest
from paths import DOCS, ROOT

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


def _doc_imports() -> list[tuple[str, str]]:
    """Every ``from fusion|localizers|rules... import ...`` line of the docs' Python
    blocks (one line each), with the page it is on."""
    found: list[tuple[str, str]] = []
    for page in sorted([*DOCS.glob("*.md"), ROOT / "README.md"]):
        for block in re.findall(r"```python\n(.*?)```", page.read_text(), re.S):
            for line in block.splitlines():
                if re.match(r"^from (fusion|localizers|rules)[\w.]* import [^#(]+$", line):
                    found.append((page.name, line.strip()))
    return found


@pytest.mark.parametrize(("page", "line"), _doc_imports())
def test_every_import_the_docs_show_works(page: str, line: str) -> None:
    """A module moved or a name renamed breaks the examples users copy first."""
    exec(compile(line, page, "exec"), {})  # the docs' own import line
