"""The one reader of the JSON-lines files the engine writes (``fusion.logio.read_json_lines``
and, for traces, ``read_json_objects``): values with their line numbers, every bad line a
``file:line:col`` error as the log reader words it."""

from __future__ import annotations

from pathlib import Path

import pytest

from fusion.errors import InputError
from fusion.logio import read_json_lines, read_json_objects


def test_objects_come_with_their_line_numbers_blank_lines_skipped(tmp_path: Path) -> None:
    p = tmp_path / "trace.jsonl"
    p.write_text('{"t": 0.0}\n\n   \n{"t": 0.5, "x": [1, 2]}\n', encoding="utf-8")
    assert list(read_json_objects(p)) == [(1, {"t": 0.0}), (4, {"t": 0.5, "x": [1, 2]})]


@pytest.mark.parametrize(("text", "message"), [
    ('{"t": 0.0}\n{"t": \n',
     "trace.jsonl:2:7: (line): invalid JSON at column 7: unexpected end of data"),
    ('{"t": 0.0}\n{"t": NaN}\n', "trace.jsonl:2:7: (line): non-finite number NaN at column 7"),
    ('{"t": 0.0}\n[1, 2]\n', "trace.jsonl:2:0: (line): expected an object"),
])
def test_a_bad_line_is_named_by_file_and_line(tmp_path: Path, text: str, message: str) -> None:
    p = tmp_path / "trace.jsonl"
    p.write_text(text, encoding="utf-8")
    rows = read_json_objects(p)
    assert next(rows) == (1, {"t": 0.0})  # the lines before it are read
    with pytest.raises(InputError) as err:
        next(rows)
    assert str(err.value).startswith(f"{tmp_path}/{message}")


def test_a_missing_file_is_an_input_error(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"missing\.jsonl:0:0: \(file\): no such file"):
        list(read_json_objects(tmp_path / "missing.jsonl"))


def test_a_gzip_file_reads_as_the_plain_one_and_any_value_is_a_line(tmp_path: Path) -> None:
    import gzip

    p = tmp_path / "est.jsonl.gz"
    with gzip.open(p, "wt", encoding="utf-8") as f:
        f.write('{"t": 1}\n[1, 2]\n')
    assert list(read_json_lines(p)) == [(1, {"t": 1}), (2, [1, 2])]
    (tmp_path / "broken.jsonl.gz").write_bytes(b"not gzip")
    with pytest.raises(InputError, match=r"broken\.jsonl\.gz:0:0: \(file\): not a gzip file"):
        list(read_json_lines(tmp_path / "broken.jsonl.gz"))
