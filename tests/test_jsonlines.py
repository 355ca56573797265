"""The one reader of the JSON-lines files the engine writes: objects with their line
numbers, every bad line a ``file:line:col`` error."""

from __future__ import annotations

from pathlib import Path

import pytest

from fusion.errors import InputError
from fusion.jsonlines import json_objects


def test_objects_come_with_their_line_numbers_blank_lines_skipped(tmp_path: Path) -> None:
    p = tmp_path / "trace.jsonl"
    p.write_text('{"t": 0.0}\n\n   \n{"t": 0.5, "x": [1, 2]}\n', encoding="utf-8")
    assert list(json_objects(p)) == [(1, {"t": 0.0}), (4, {"t": 0.5, "x": [1, 2]})]


@pytest.mark.parametrize(("text", "message"), [
    ('{"t": 0.0}\n{"t": \n', "trace.jsonl:2:0: (line): not valid JSON: "),
    ('{"t": 0.0}\n[1, 2]\n', "trace.jsonl:2:0: (line): expected an object"),
])
def test_a_bad_line_is_named_by_file_and_line(tmp_path: Path, text: str, message: str) -> None:
    p = tmp_path / "trace.jsonl"
    p.write_text(text, encoding="utf-8")
    rows = json_objects(p)
    assert next(rows) == (1, {"t": 0.0})  # the lines before it are read
    with pytest.raises(InputError) as err:
        next(rows)
    assert str(err.value).startswith(f"{tmp_path}/{message}")


def test_a_missing_file_is_an_input_error(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"missing\.jsonl:0:0: \(file\): no such file"):
        list(json_objects(tmp_path / "missing.jsonl"))
