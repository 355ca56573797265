"""Map files: the format, every error message (pinned), saving, and the shipped maps."""

from __future__ import annotations

import math
import re
from collections import Counter
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from paths import DOCS, MAPS

from fusion.errors import InputError, Problem
from fusion.maps import (
    MIN_SEGMENT_LENGTH,
    check_map,
    load_map,
    map_from_located,
    map_to_dict,
    map_to_yaml,
    save_map,
)
from fusion.types import FieldMap, Landmark, LandmarkKind, Segment, SegmentKind
from fusion.yamlio import load_yaml_text

MAPS_DOC = DOCS / "maps.md"


GOOD = """\
name: test field
segments:
  - {id: a, kind: wall, start: [-4.5, -2.5], end: [4.5, -2.5]}
  - {id: c, kind: line, start: [0, -2.5], end: [0.0, 2.5]}
landmarks:
  - {id: goal_yellow_left, kind: goal_post, position: [4.5, 1.0], color: yellow}
  - {id: corner_ne, kind: corner, position: [4.5, 2.5], shape: L}
"""


def write(tmp_path: Path, text: str, name: str = "map.yaml") -> str:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return str(path)


def errors_of(path: str) -> list[str]:
    """The problems of a map file as the lines the user sees, via load_map."""
    with pytest.raises(InputError) as info:
        load_map(path)
    lines = [str(p) for p in info.value.problems]
    assert str(info.value) == "\n".join(lines)
    assert [str(p) for p in check_map(path)] == lines
    return lines


def one_segment_map(segment: str) -> str:
    return f"name: x\nsegments:\n  - {segment}\n"


# --------------------------------------------------------------------------- good files


def test_good_map_loads_with_every_key() -> None:
    doc = load_yaml_text(GOOD, "good.yaml")
    m = map_from_located(doc)
    assert m.name == "test field"
    assert m.segments == (
        Segment("a", "wall", (-4.5, -2.5), (4.5, -2.5)),
        Segment("c", "line", (0.0, -2.5), (0.0, 2.5)),
    )
    assert m.landmarks == (
        Landmark("goal_yellow_left", "goal_post", (4.5, 1.0), color="yellow"),
        Landmark("corner_ne", "corner", (4.5, 2.5), shape="L"),
    )
    assert all(isinstance(v, float) for s in m.segments for v in (*s.start, *s.end))
    assert m.seg_is_wall.tolist() == [True, False]
    assert m.bounds() == (-4.5, -2.5, 4.5, 2.5)


def test_landmarks_and_description_are_optional(tmp_path: Path) -> None:
    path = write(tmp_path, "name: x\ndescription: a test\nsegments:\n"
                           "  - {id: a, kind: line, start: [0, 0], end: [1, 0]}\n")
    m = load_map(path)
    assert m.landmarks == ()
    assert len(m.segments) == 1
    assert check_map(path) == []


# --------------------------------------------------------------------------- bad files


def test_typo_key(tmp_path: Path) -> None:
    path = write(tmp_path, one_segment_map("{id: a, kind: wall, strat: [0, 0], end: [1, 0]}"))
    assert errors_of(path) == [
        f"{path}:3:5: segments[0].start: missing key",
        f"{path}:3:25: segments[0].strat: unknown key",
    ]


def test_unknown_top_level_key(tmp_path: Path) -> None:
    path = write(tmp_path, GOOD + "scale: 2\n")
    assert errors_of(path) == [f"{path}:8:1: scale: unknown key"]


def test_missing_keys(tmp_path: Path) -> None:
    path = write(tmp_path, "segments:\n  - {id: a, start: [0, 0], end: [1, 0]}\n")
    assert errors_of(path) == [
        f"{path}:1:1: name: missing key",
        f"{path}:2:5: segments[0].kind: missing key",
    ]


def test_missing_segments(tmp_path: Path) -> None:
    path = write(tmp_path, "name: x\n")
    assert errors_of(path) == [f"{path}:1:1: segments: missing key"]


def test_duplicate_id_names_first_line(tmp_path: Path) -> None:
    path = write(tmp_path, GOOD + "  - {id: a, kind: corner, position: [0, 0]}\n"
                                  "  - {id: corner_ne, kind: corner, position: [1, 0]}\n")
    assert errors_of(path) == [
        f"{path}:8:6: landmarks[2].id: duplicate id 'a' (first defined at line 3)",
        f"{path}:9:6: landmarks[3].id: duplicate id 'corner_ne' (first defined at line 7)",
    ]


def test_duplicate_segment_id(tmp_path: Path) -> None:
    path = write(tmp_path, "name: x\nsegments:\n"
                           "  - {id: s, kind: line, start: [0, 0], end: [1, 0]}\n"
                           "  - id: s\n    kind: line\n    start: [0, 1]\n    end: [1, 1]\n")
    assert errors_of(path) == [
        f"{path}:4:5: segments[1].id: duplicate id 's' (first defined at line 3)"
    ]


def test_duplicate_yaml_key(tmp_path: Path) -> None:
    path = write(tmp_path, GOOD + "name: again\n")
    assert errors_of(path) == [f"{path}:8:1: name: duplicate key (first defined at line 1)"]


def test_duplicate_yaml_key_in_flow_mapping(tmp_path: Path) -> None:
    path = write(tmp_path, one_segment_map("{id: a, kind: wall, start: [0, 0], end: [1, 0], "
                                           "kind: line}"))
    assert errors_of(path) == [
        f"{path}:3:53: segments[0].kind: duplicate key (first defined at line 3)"
    ]


def test_zero_length_segment(tmp_path: Path) -> None:
    path = write(tmp_path, one_segment_map("{id: a, kind: wall, start: [1, 2], end: [1.0, 2]}"))
    assert errors_of(path) == [
        f"{path}:3:40: segments[0].end: zero-length segment: "
        "start and end are less than 1e-06 m apart"
    ]


def test_shortest_segment_allowed(tmp_path: Path) -> None:
    short = "{id: a, kind: wall, start: [0.0, 0.0], end: [1.0e-06, 0.0]}"
    assert load_map(write(tmp_path, one_segment_map(short))).segments[0].length > 0.0
    shorter = "{id: a, kind: wall, start: [0.0, 0.0], end: [9.0e-07, 0.0]}"
    assert len(errors_of(write(tmp_path, one_segment_map(shorter), "b.yaml"))) == 1


def test_tab_indented(tmp_path: Path) -> None:
    path = write(tmp_path, "name: x\nsegments:\n\t- {id: a, kind: wall, start: [0, 0], "
                           "end: [1, 0]}\n")
    assert errors_of(path) == [
        f"{path}:3:1: (document): YAML syntax error: found character that cannot start any "
        "token (a tab: YAML is indented with spaces only)"
    ]


def test_unparsable(tmp_path: Path) -> None:
    path = write(tmp_path, "name: x\nsegments: [{id: a, kind: wall, start: [0, 0], end: [1, 0]}\n")
    assert errors_of(path) == [
        f"{path}:3:1: (document): YAML syntax error: did not find expected ',' or ']'"
    ]


@pytest.mark.parametrize("text", ["", "\n\n", "# only a comment\n"])
def test_empty_file(tmp_path: Path, text: str) -> None:
    path = write(tmp_path, text)
    assert errors_of(path) == [f"{path}:1:1: (document): the file is empty"]


def test_missing_file(tmp_path: Path) -> None:
    path = str(tmp_path / "nowhere.yaml")
    assert errors_of(path) == [f"{path}:0:0: (file): no such file"]


def test_directory(tmp_path: Path) -> None:
    assert errors_of(str(tmp_path)) == [f"{tmp_path}:0:0: (file): is a directory, not a file"]


def test_not_a_mapping(tmp_path: Path) -> None:
    path = write(tmp_path, "- {id: a, kind: wall, start: [0, 0], end: [1, 0]}\n")
    assert errors_of(path) == [
        f"{path}:1:1: (document): a map file is a mapping with keys name, segments, "
        "landmarks; got a list of 1 item"
    ]


def test_non_finite_numbers(tmp_path: Path) -> None:
    path = write(tmp_path, "name: x\nsegments:\n"
                           "  - {id: a, kind: wall, start: [.nan, 0], end: [1, .inf]}\n"
                           "landmarks:\n  - {id: p, kind: corner, position: [-.inf, .NaN]}\n")
    assert errors_of(path) == [
        f"{path}:3:33: segments[0].start[0]: a coordinate must be a finite number, got .nan",
        f"{path}:3:52: segments[0].end[1]: a coordinate must be a finite number, got .inf",
        f"{path}:5:38: landmarks[0].position[0]: a coordinate must be a finite number, "
        "got -.inf",
        f"{path}:5:45: landmarks[0].position[1]: a coordinate must be a finite number, "
        "got .nan",
    ]


@pytest.mark.parametrize(
    ("point", "col", "got"),
    [
        ("[0, 0, 1]", 25, "a list of 3 items"),
        ("[0]", 25, "a list of 1 item"),
        ("[]", 25, "a list of 0 items"),
        ("5", 25, "a single number (5)"),
        ('"0, 0"', 25, "a string ('0, 0')"),
        ("{x: 0, y: 0}", 25, "a mapping"),
        ("null", 25, "nothing (null)"),
    ],
)
def test_wrong_point(tmp_path: Path, point: str, col: int, got: str) -> None:
    path = write(tmp_path, one_segment_map(f"{{id: a, kind: wall, start: {point}, end: [1, 0]}}"))
    assert errors_of(path) == [
        f"{path}:3:{col}: segments[0].start: a point is [x, y] (two numbers), got {got}"
    ]


def test_coordinates_must_be_numbers(tmp_path: Path) -> None:
    path = write(tmp_path, one_segment_map('{id: a, kind: wall, start: [true, "1"], end: [1, 0]}'))
    assert errors_of(path) == [
        f"{path}:3:33: segments[0].start[0]: a coordinate is a number, got a boolean (true)",
        f"{path}:3:39: segments[0].start[1]: a coordinate is a number, got a string ('1')",
    ]


def test_exponent_without_dot_is_explained(tmp_path: Path) -> None:
    path = write(tmp_path, one_segment_map("{id: a, kind: wall, start: [1e-3, 0], end: [2E+2, 0]}"))
    assert errors_of(path) == [
        f"{path}:3:33: segments[0].start[0]: a coordinate is a number, got a string ('1e-3'): "
        "YAML 1.1 reads a number with an exponent only with a dot and a sign, write 0.001",
        f"{path}:3:49: segments[0].end[0]: a coordinate is a number, got a string ('2E+2'): "
        "YAML 1.1 reads a number with an exponent only with a dot and a sign, write 200.0",
    ]


def test_unknown_kinds_list_the_allowed_ones(tmp_path: Path) -> None:
    path = write(tmp_path, "name: x\nsegments:\n"
                           "  - {id: a, kind: board, start: [0, 0], end: [1, 0]}\n"
                           "landmarks:\n"
                           "  - {id: p, kind: beacon, position: [0, 0]}\n"
                           "  - {id: q, kind: corner, position: [0, 0], shape: Y}\n")
    assert errors_of(path) == [
        f"{path}:3:13: segments[0].kind: Input should be 'wall' or 'line', got 'board'",
        f"{path}:5:13: landmarks[0].kind: Input should be 'goal_post' or 'corner', "
        "got 'beacon'",
        f"{path}:6:45: landmarks[1].shape: Input should be 'L', 'T' or 'X', got 'Y'",
    ]


def test_shape_only_on_corners(tmp_path: Path) -> None:
    path = write(tmp_path, GOOD + "  - {id: p, kind: goal_post, position: [0, 0], shape: T}\n")
    assert errors_of(path) == [
        f"{path}:8:48: landmarks[2].shape: a shape is only for kind 'corner', this is "
        "'goal_post'"
    ]


def test_see_through_walls(tmp_path: Path) -> None:
    path = write(tmp_path, one_segment_map(
        "{id: a, kind: wall, start: [0, 0], end: [1, 0], see_through: true}"))
    m = load_map(path)
    assert m.segments[0].see_through
    assert m.seg_is_wall.tolist() == [True]
    assert m.seg_blocks_sight.tolist() == [False]
    saved = tmp_path / "saved.yaml"
    save_map(m, saved)
    assert "see_through: true}" in saved.read_text(encoding="utf-8")
    assert load_map(saved).segments == m.segments
    # the key is written only where it is set
    plain = FieldMap("p", (Segment("a", "wall", (0.0, 0.0), (1.0, 0.0)),))
    assert "see_through" not in map_to_yaml(plain)
    assert plain.seg_blocks_sight.tolist() == [True]


def test_see_through_only_on_walls_and_a_boolean(tmp_path: Path) -> None:
    path = write(tmp_path, one_segment_map(
        "{id: a, kind: line, start: [0, 0], end: [1, 0], see_through: true}"))
    assert errors_of(path) == [
        f"{path}:3:53: segments[0].see_through: see_through is only for kind 'wall': a line "
        "blocks no sight"
    ]
    path = write(tmp_path, one_segment_map(
        "{id: a, kind: wall, start: [0, 0], end: [1, 0], see_through: 1}"))
    assert errors_of(path) == [
        f"{path}:3:53: segments[0].see_through: Input should be a valid boolean"
    ]


def test_strings(tmp_path: Path) -> None:
    path = write(tmp_path, "name: 1999\nsegments:\n"
                           "  - {id: 7, kind: wall, start: [0, 0], end: [1, 0]}\n"
                           "  - {id: '', kind: wall, start: [0, 1], end: [1, 1]}\n"
                           "landmarks:\n  - {id: p, kind: corner, position: [0, 0], color: ''}\n")
    assert errors_of(path) == [
        f"{path}:1:1: name: expected a string, got a single number (1999) (quote it)",
        f"{path}:3:6: segments[0].id: expected a string, got a single number (7) (quote it)",
        f"{path}:4:6: segments[1].id: must not be empty",
        f"{path}:6:45: landmarks[0].color: must not be empty",
    ]


def test_empty_and_null_lists(tmp_path: Path) -> None:
    path = write(tmp_path, "name: x\nsegments: []\n")
    assert errors_of(path) == [f"{path}:2:1: segments: a map needs at least one segment"]
    path = write(tmp_path, "name: x\nsegments:\nlandmarks:\n", "null.yaml")
    assert errors_of(path) == [
        f"{path}:2:1: segments: expected a list of segments, got nothing (null)",
        f"{path}:3:1: landmarks: expected a list of landmarks, got nothing (null) "
        "(leave the key out for none)",
    ]


def test_items_must_be_mappings(tmp_path: Path) -> None:
    path = write(tmp_path, "name: x\nsegments:\n  - [0, 0, 1, 0]\nlandmarks:\n  - corner\n")
    assert errors_of(path) == [
        f"{path}:3:5: segments[0]: a segment is a mapping {{id, kind, start, end}}, "
        "got a list of 4 items",
        f"{path}:5:5: landmarks[0]: a landmark is a mapping {{id, kind, position[, color]"
        "[, shape]}, got a string ('corner')",
    ]


def test_several_problems_reported_together_in_line_order(tmp_path: Path) -> None:
    text = """\
name: several
segments:
  - {id: a, kind: wall, start: [0, 0], end: [1, 0]}
  - {id: b, kind: board, start: [0, 0], end: [0, 0]}
  - {id: a, kind: line, strat: [0, 1], end: [1, .inf]}
landmarks:
  - {id: b, kind: corner, position: [1, 2, 3]}
"""
    path = write(tmp_path, text)
    with pytest.raises(InputError) as info:
        load_map(path)
    assert info.value.problems == (
        Problem(path, 4, 13, "segments[1].kind", "Input should be 'wall' or 'line', got 'board'"),
        Problem(path, 4, 41, "segments[1].end",
                "zero-length segment: start and end are less than 1e-06 m apart"),
        Problem(path, 5, 5, "segments[2].start", "missing key"),
        Problem(path, 5, 6, "segments[2].id", "duplicate id 'a' (first defined at line 3)"),
        Problem(path, 5, 25, "segments[2].strat", "unknown key"),
        Problem(path, 5, 49, "segments[2].end[1]",
                "a coordinate must be a finite number, got .inf"),
        Problem(path, 7, 6, "landmarks[0].id", "duplicate id 'b' (first defined at line 4)"),
        Problem(path, 7, 27, "landmarks[0].position",
                "a point is [x, y] (two numbers), got a list of 3 items"),
    )


# --------------------------------------------------------------------------- saving


def test_save_load_round_trip(tmp_path: Path) -> None:
    original = map_from_located(load_yaml_text(GOOD, "good.yaml"))
    path = tmp_path / "saved.yaml"
    save_map(original, path, header_comment="built from a test\nsecond line")
    text = path.read_text(encoding="utf-8")
    assert text.startswith("# built from a test\n# second line\nname: \"test field\"\n")
    assert "  - {id: a, kind: wall, start: [-4.5, -2.5], end: [4.5, -2.5]}\n" in text
    back = load_map(path)
    assert back.name == original.name
    assert back.segments == original.segments
    assert back.landmarks == original.landmarks
    assert map_to_dict(back) == map_to_dict(original)


def test_map_to_dict_is_the_file_format() -> None:
    m = FieldMap("m", (Segment("s", "line", (0.0, 0.0), (1.0, 0.5)),),
                 (Landmark("p", "goal_post", (1.0, 2.0), color="blue"),
                  Landmark("q", "corner", (3.0, 4.0), shape="X")))
    assert map_to_dict(m) == {
        "name": "m",
        "segments": [{"id": "s", "kind": "line", "start": [0.0, 0.0], "end": [1.0, 0.5]}],
        "landmarks": [
            {"id": "p", "kind": "goal_post", "position": [1.0, 2.0], "color": "blue"},
            {"id": "q", "kind": "corner", "position": [3.0, 4.0], "shape": "X"},
        ],
    }


def test_save_awkward_floats_and_strings(tmp_path: Path) -> None:
    xs = [1e-07, 1e16, 5e-324, -0.0, 0.1, -123456.789e200]
    segs = tuple(Segment(f"s{i}", "wall", (x, 0.0), (x, 1.0)) for i, x in enumerate(xs))
    names = ["yes", "null", "1", "with: colon", "quote \" and \\ back", "tab\tand\nnewline",
             "\x85\u2028\ufeff\x00", "ümlaut ✓ 🙂", "~", "-", "[x]", "#hash"]
    lms = tuple(Landmark(n, "corner", (0.0, float(i))) for i, n in enumerate(names))
    original = FieldMap("on", segs, lms)
    path = tmp_path / "awkward.yaml"
    save_map(original, path)
    back = load_map(path)
    assert back.name == "on"
    assert [lm.id for lm in back.landmarks] == names
    got = [s.start[0] for s in back.segments]
    assert [x.hex() for x in got] == [x.hex() for x in xs]
    assert math.copysign(1.0, got[3]) == -1.0


@pytest.mark.parametrize(
    ("field_map", "message"),
    [
        (FieldMap("m", (Segment("s", "line", (1.0, 1.0), (1.0, 1.0)),)),
         "<map being saved>:3:44: segments[0].end: zero-length segment: start and end are "
         "less than 1e-06 m apart"),
        (FieldMap("m", (Segment("s", "line", (0.0, 0.0), (1.0, 0.0)),),
                  (Landmark("s", "corner", (0.0, 0.0)),)),
         "<map being saved>:5:6: landmarks[0].id: duplicate id 's' (first defined at line 3)"),
        (FieldMap("m", (Segment("s", "board", (0.0, 0.0), (1.0, 0.0)),)),  # type: ignore[arg-type]
         "<map being saved>:3:13: segments[0].kind: Input should be 'wall' or 'line', "
         "got 'board'"),
        (FieldMap("m", ()),
         "<map being saved>:2:1: segments: a map needs at least one segment"),
    ],
)
def test_save_refuses_invalid_maps(tmp_path: Path, field_map: FieldMap, message: str) -> None:
    path = tmp_path / "bad.yaml"
    with pytest.raises(ValueError, match=r"^not a valid map, not written:\n") as info:
        save_map(field_map, path)
    assert str(info.value).splitlines()[1:] == [message]
    assert not path.exists()


def test_save_refuses_non_finite(tmp_path: Path) -> None:
    m = FieldMap("m", (Segment("s", "line", (0.0, math.nan), (1.0, 0.0)),))
    with pytest.raises(ValueError, match=r"^a map holds only finite numbers, got nan$"):
        save_map(m, tmp_path / "bad.yaml")
    with pytest.raises(ValueError, match=r"^header comment has a non-printable character"):
        map_to_yaml(load_map(MAPS / "spl-2020.yaml"), header_comment="bell \x07")


ids = st.text(min_size=1, max_size=8)
coord = st.floats(allow_nan=False, allow_infinity=False)
point = st.tuples(coord, coord)


@st.composite
def field_maps(draw: st.DrawFn) -> FieldMap:
    n_seg = draw(st.integers(1, 5))
    n_lm = draw(st.integers(0, 4))
    names = draw(st.lists(ids, min_size=n_seg + n_lm, max_size=n_seg + n_lm, unique=True))
    segment_kinds: tuple[SegmentKind, ...] = ("wall", "line")
    landmark_kinds: tuple[LandmarkKind, ...] = ("goal_post", "corner")
    segments = []
    for ident in names[:n_seg]:
        start = draw(point)

        def long_enough(p: tuple[float, float], s: tuple[float, float] = start) -> bool:
            return math.hypot(p[0] - s[0], p[1] - s[1]) >= MIN_SEGMENT_LENGTH

        end = draw(point.filter(long_enough))
        kind_s = draw(st.sampled_from(segment_kinds))
        seen = kind_s == "wall" and draw(st.booleans())
        segments.append(Segment(ident, kind_s, start, end, see_through=seen))
    landmarks = []
    for ident in names[n_seg:]:
        kind = draw(st.sampled_from(landmark_kinds))
        shape = draw(st.none() | st.sampled_from(["L", "T", "X"])) if kind == "corner" else None
        color = draw(st.none() | st.text(min_size=1, max_size=6))
        landmarks.append(Landmark(ident, kind, draw(point), color, shape))
    return FieldMap(draw(st.text(max_size=10)), tuple(segments), tuple(landmarks))


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(field_map=field_maps())
def test_random_maps_round_trip(tmp_path: Path, field_map: FieldMap) -> None:
    path = tmp_path / "random.yaml"
    save_map(field_map, path, header_comment="random")
    back = load_map(path)
    assert back.name == field_map.name
    assert back.segments == field_map.segments
    assert back.landmarks == field_map.landmarks
    bits = [v.hex() for s in back.segments for v in (*s.start, *s.end)]
    assert bits == [v.hex() for s in field_map.segments for v in (*s.start, *s.end)]


# --------------------------------------------------------------------------- shipped maps


def test_f2000_1999_map() -> None:
    m = load_map(MAPS / "robocup-f2000-1999.yaml")
    assert m.name == "robocup-f2000-1999"
    segs = {s.id: s for s in m.segments}
    assert sorted(segs) == list("abcdefg")
    assert {i for i, s in segs.items() if s.kind == "wall"} == set("aefg")
    assert {i for i, s in segs.items() if s.kind == "line"} == set("bcd")
    # the contract's example segments
    assert segs["a"] == Segment("a", "wall", (-4.5, -2.5), (4.5, -2.5))
    assert segs["c"] == Segment("c", "line", (0.0, -2.5), (0.0, 2.5))
    assert m.bounds() == (-4.5, -2.5, 4.5, 2.5)
    assert sum(s.length for s in m.segments if s.kind == "wall") == pytest.approx(28.0)
    posts = {lm.id: lm for lm in m.landmarks if lm.kind == "goal_post"}
    assert Counter(lm.color for lm in posts.values()) == {"blue": 2, "yellow": 2}
    assert posts["goal_yellow_left"].position == (4.5, 1.0)
    assert {lm.position for lm in posts.values() if lm.color == "blue"} == {
        (-4.5, 1.0), (-4.5, -1.0)}
    corners = [lm for lm in m.landmarks if lm.kind == "corner"]
    assert sorted(lm.position for lm in corners) == [
        (-4.5, -2.5), (-4.5, 2.5), (4.5, -2.5), (4.5, 2.5)]
    assert next(lm for lm in corners if lm.id == "corner_ne").position == (4.5, 2.5)


def test_spl_2020_map() -> None:
    m = load_map(MAPS / "spl-2020.yaml")
    assert m.name == "spl-2020"
    assert len(m.segments) == 33
    assert len(m.landmarks) == 28
    assert all(s.kind == "line" for s in m.segments)
    assert not m.seg_is_wall.any()
    segs = {s.id: s for s in m.segments}
    xmin, ymin, xmax, ymax = m.bounds()
    assert (xmin, ymin, xmax, ymax) == (-4.525, -3.0, 4.525, 3.0)  # posts stand behind
    assert segs["touchline_n"] == Segment("touchline_n", "line", (-4.5, 3.0), (4.5, 3.0))
    assert segs["goal_line_w"] == Segment("goal_line_w", "line", (-4.5, -3.0), (-4.5, 3.0))
    # penalty areas: 1.65 m deep, 4 m wide; goal areas 0.6 m deep, 2.2 m wide
    assert segs["penalty_area_e_front"].start == (2.85, -2.0)
    assert segs["penalty_area_e_front"].end == (2.85, 2.0)
    assert segs["penalty_area_w_n"].start == (-4.5, 2.0)
    assert segs["penalty_area_w_n"].length == pytest.approx(1.65)
    assert segs["goal_area_e_front"].length == pytest.approx(2.2)
    assert segs["goal_area_w_s"].length == pytest.approx(0.6)
    # centre circle: 16 chords, end to end, vertices on the 0.75 m circle, max deviation
    circle = [segs[f"centre_circle_{k:02d}"] for k in range(16)]
    for k, s in enumerate(circle):
        assert s.end == circle[(k + 1) % 16].start
        assert math.hypot(*s.start) == pytest.approx(0.75, abs=1e-4)
        mid = ((s.start[0] + s.end[0]) / 2, (s.start[1] + s.end[1]) / 2)
        assert 0.75 - math.hypot(*mid) == pytest.approx(0.75 * (1 - math.cos(math.pi / 16)),
                                                        abs=1e-4)
        assert 0.75 - math.hypot(*mid) < 0.025  # within half the 50 mm line width
    # goal posts: white, 1.5 m apart on the inside of 0.1 m posts
    posts = [lm for lm in m.landmarks if lm.kind == "goal_post"]
    assert len(posts) == 4
    assert all(lm.color is None for lm in posts)
    assert sorted(lm.position for lm in posts) == [
        (-4.525, -0.8), (-4.525, 0.8), (4.525, -0.8), (4.525, 0.8)]
    corners = [lm for lm in m.landmarks if lm.kind == "corner"]
    assert Counter(lm.shape for lm in corners) == {"L": 12, "T": 10, "X": 2}
    by_id = {lm.id: lm for lm in corners}
    assert by_id["centre_x_n"].position == (0.0, 0.75)
    assert by_id["penalty_l_wn"].position == (-2.85, 2.0)
    assert by_id["goal_area_t_es"].position == (4.5, -1.1)


def test_spl_2020_is_symmetric_and_intersections_lie_on_lines() -> None:
    m = load_map(MAPS / "spl-2020.yaml")

    def key(p: tuple[float, float]) -> tuple[float, float]:
        return (round(p[0], 6) + 0.0, round(p[1], 6) + 0.0)

    def mirror(p: tuple[float, float]) -> tuple[float, float]:
        return key((-p[0], -p[1]))

    segs = {frozenset({key(s.start), key(s.end)}) for s in m.segments}
    assert {frozenset({mirror(s.start), mirror(s.end)}) for s in m.segments} == segs
    lms = {(lm.kind, lm.shape, key(lm.position)) for lm in m.landmarks}
    assert {(lm.kind, lm.shape, mirror(lm.position)) for lm in m.landmarks} == lms

    def on_segment(p: tuple[float, float], s: Segment) -> bool:
        (ax, ay), (bx, by) = s.start, s.end
        cross = (bx - ax) * (p[1] - ay) - (by - ay) * (p[0] - ax)
        dot = (p[0] - ax) * (bx - ax) + (p[1] - ay) * (by - ay)
        return abs(cross) < 1e-9 and -1e-9 <= dot <= s.length**2 + 1e-9

    expected_lines = {"L": 2, "T": 2, "X": 2}
    for lm in m.landmarks:
        if lm.kind == "corner":
            assert lm.shape is not None
            touching = [s for s in m.segments if on_segment(lm.position, s)]
            # a crossing of the centre circle touches two chords and the centre line
            assert len(touching) >= expected_lines[lm.shape], lm.id


# --------------------------------------------------------------------------- docs/maps.md



def doc_blocks(language: str) -> list[str]:
    text = MAPS_DOC.read_text(encoding="utf-8")
    return re.findall(rf"^```{language}\n(.*?)^```$", text, flags=re.DOTALL | re.MULTILINE)


def test_docs_error_example_is_real(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    bad = next(b for b in doc_blocks("yaml") if b.startswith("name: my field"))
    (expected,) = doc_blocks("text")
    monkeypatch.chdir(tmp_path)
    Path("bad-map.yaml").write_text(bad, encoding="utf-8")
    assert [str(p) for p in check_map("bad-map.yaml")] == expected.splitlines()


def test_docs_format_example_is_valid(tmp_path: Path) -> None:
    example = doc_blocks("yaml")[0]
    m = load_map(write(tmp_path, example))
    assert [s.id for s in m.segments] == ["a", "c"]
    assert [lm.id for lm in m.landmarks] == ["goal_yellow_left", "corner_ne"]


def test_docs_python_example_runs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    (code,) = doc_blocks("python")
    monkeypatch.chdir(tmp_path)
    exec(compile(code, str(MAPS_DOC), "exec"), {})
    assert capsys.readouterr().out == "16 segments, bounds (-2.0, -1.5, 2.0, 1.5)\n"
    start = next(b for b in doc_blocks("yaml") if b.startswith("# My room"))
    assert Path("my-room.yaml").read_text(encoding="utf-8").startswith(start)
