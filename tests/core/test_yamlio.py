"""Located YAML: positions of keys, duplicate keys, syntax errors, pydantic errors at keys."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from pydantic import BaseModel, ConfigDict

from fusion.errors import InputError, Problem, format_key, problems_of
from fusion.yamlio import load_yaml, load_yaml_text, validate


class Point(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    x: float
    y: float


class Doc(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    name: str
    points: list[Point]


def messages(exc: pytest.ExceptionInfo[InputError]) -> list[str]:
    return [str(p) for p in exc.value.problems]


def test_format_key() -> None:
    assert format_key(("segments", 3, "start")) == "segments[3].start"
    assert format_key(()) == "(document)"
    assert format_key((0, "a")) == "[0].a"


def test_marks_of_nested_keys() -> None:
    doc = load_yaml_text("name: x\npoints:\n  - {x: 1, y: 2}\n  - x: 3\n    y: 4\n", "d.yaml")
    assert doc.where(("name",)) == (1, 1)
    assert doc.where(("points", 0)) == (3, 5)
    assert doc.where(("points", 1, "y")) == (5, 5)
    # an unknown deeper path falls back to its deepest known prefix
    assert doc.where(("points", 1, "z", 7)) == (4, 5)


def test_duplicate_key_names_both_lines() -> None:
    with pytest.raises(InputError) as exc:
        load_yaml_text("name: a\npoints: []\nname: b\n", "d.yaml")
    assert messages(exc) == ["d.yaml:3:1: name: duplicate key (first defined at line 1)"]


def test_nested_duplicate_key() -> None:
    with pytest.raises(InputError) as exc:
        load_yaml_text("points:\n  - {x: 1, x: 2}\n", "d.yaml")
    assert messages(exc) == ["d.yaml:2:12: points[0].x: duplicate key (first defined at line 2)"]


def test_tab_indentation() -> None:
    with pytest.raises(InputError) as exc:
        load_yaml_text("name: a\npoints:\n\t- {x: 1, y: 2}\n", "d.yaml")
    assert messages(exc) == [
        "d.yaml:3:1: (document): YAML syntax error: found character that cannot start any "
        "token (a tab: YAML is indented with spaces only)"
    ]


def test_unparsable() -> None:
    with pytest.raises(InputError) as exc:
        load_yaml_text("points: [1, 2\n", "d.yaml")
    assert messages(exc) == [
        "d.yaml:2:1: (document): YAML syntax error: did not find expected ',' or ']'"
    ]


def test_empty_and_comment_only() -> None:
    for text in ("", "# nothing here\n", "\n\n"):
        with pytest.raises(InputError) as exc:
            load_yaml_text(text, "d.yaml")
        assert messages(exc) == ["d.yaml:1:1: (document): the file is empty"]


def test_two_documents() -> None:
    with pytest.raises(InputError) as exc:
        load_yaml_text("name: a\n---\nname: b\n", "d.yaml")
    assert messages(exc) == [
        "d.yaml:2:1: (document): YAML syntax error: a file holds one YAML document, "
        "found a second one ('---')"
    ]


def test_python_tags_are_refused() -> None:
    with pytest.raises(InputError) as exc:
        load_yaml_text("name: !!python/object/apply:os.system ['true']\n", "d.yaml")
    assert messages(exc) == [
        "d.yaml:1:7: name: unsupported YAML tag 'tag:yaml.org,2002:python/object/apply:os.system'"
    ]
    with pytest.raises(InputError) as exc:
        load_yaml_text("name: !!python/name:os.system x\n", "d.yaml")
    assert messages(exc) == [
        "d.yaml:1:7: name: unsupported YAML tag 'tag:yaml.org,2002:python/name:os.system'"
    ]


def test_merge_keys_are_refused() -> None:
    with pytest.raises(InputError) as exc:
        load_yaml_text("base: &b {x: 1}\nother:\n  <<: *b\n  y: 2\n", "d.yaml")
    assert messages(exc) == ["d.yaml:3:3: other: YAML merge keys ('<<') are not supported"]


def test_missing_file_and_directory(tmp_path: Path) -> None:
    with pytest.raises(InputError) as exc:
        load_yaml(tmp_path / "nope.yaml")
    assert messages(exc) == [f"{tmp_path / 'nope.yaml'}:0:0: (file): no such file"]
    with pytest.raises(InputError) as exc:
        load_yaml(tmp_path)
    assert messages(exc) == [f"{tmp_path}:0:0: (file): is a directory, not a file"]


def test_not_utf8(tmp_path: Path) -> None:
    f = tmp_path / "bad.yaml"
    f.write_bytes(b"name: \xff\xfe\n")
    with pytest.raises(InputError) as exc:
        load_yaml(f)
    assert messages(exc) == [f"{f}:0:0: (file): not UTF-8 text (invalid start byte)"]


def test_validate_reports_all_errors_at_their_keys() -> None:
    text = "name: a\npoints:\n  - {x: 1, y: 2}\n  - {x: 1, yy: 2}\n  - {x: .nan, y: 0}\n"
    doc = load_yaml_text(text, "d.yaml")
    with pytest.raises(InputError) as exc:
        validate(doc, Doc)
    assert messages(exc) == [
        "d.yaml:4:5: points[1].y: missing key",
        "d.yaml:4:12: points[1].yy: unknown key",
        "d.yaml:5:6: points[2].x: Input should be a finite number",
    ]


def test_validate_missing_top_level_key() -> None:
    doc = load_yaml_text("points: []\n", "d.yaml")
    with pytest.raises(InputError) as exc:
        validate(doc, Doc)
    assert messages(exc) == ["d.yaml:1:1: name: missing key"]


def test_validate_ok() -> None:
    doc = load_yaml_text("name: a\npoints: [{x: 1, y: 2.5}]\n", "d.yaml")
    out = validate(doc, Doc)
    assert out.points[0].y == 2.5


def test_problem_str_and_input_error() -> None:
    p = Problem("f.yaml", 3, 4, "a.b", "bad")
    assert str(p) == "f.yaml:3:4: a.b: bad"
    err = InputError([p, Problem("f.yaml", 5, 1, "c", "worse")])
    assert str(err) == "f.yaml:3:4: a.b: bad\nf.yaml:5:1: c: worse"
    with pytest.raises(ValueError, match="at least one problem"):
        InputError([])


def test_reading_names_the_file_for_every_kind_of_failure(tmp_path: Path) -> None:
    from fusion.errors import InputError, reading

    bad = tmp_path / "latin1.txt"
    bad.write_bytes(b"caf\xe9")
    def denied() -> str:
        raise PermissionError(13, "Permission denied")

    cases: list[tuple[Callable[[], str], str, str]] = [
        (lambda: (tmp_path / "missing.yaml").read_text(), "missing.yaml", "no such file"),
        (lambda: tmp_path.read_text(), str(tmp_path), "is a directory, not a file"),
        (lambda: bad.read_text(encoding="utf-8"), "latin1.txt",
         "not UTF-8 text (unexpected end of data)"),
        (denied, "p.yaml", "cannot read: Permission denied"),
    ]
    for call, name, message in cases:
        with pytest.raises(InputError) as err, reading(name):
            call()
        assert str(err.value) == f"{name}:0:0: (file): {message}"


def test_problems_of_a_loader_are_its_errors_problems_in_order() -> None:
    two = [Problem("f.yaml", 3, 1, "a", "first"), Problem("f.yaml", 1, 2, "b", "second")]

    def bad(path: str) -> object:
        raise InputError(two)

    def other(path: str) -> object:
        raise ValueError(path)  # not an input error: a bug, not a problem of the file

    assert problems_of(bad, "f.yaml") == two
    assert problems_of(lambda path: None, "f.yaml") == []
    with pytest.raises(ValueError, match=r"^f\.yaml$"):
        problems_of(other, "f.yaml")
