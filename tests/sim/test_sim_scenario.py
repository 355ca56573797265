"""Scenario files: the shipped ones load, and every error message is pinned."""

from __future__ import annotations

from pathlib import Path

import pytest
from paths import F2000_MAP, SCENARIOS

from fusion.errors import InputError
from fusion.sim.scenario import load_scenario

SHIPPED = sorted(SCENARIOS.glob("*.yaml"))

MAP_TEXT = """name: box
segments:
  - {id: s, kind: wall, start: [-2.0, -2.0], end: [2.0, -2.0]}
  - {id: e, kind: wall, start: [2.0, -2.0], end: [2.0, 2.0]}
  - {id: n, kind: wall, start: [2.0, 2.0], end: [-2.0, 2.0]}
  - {id: w, kind: wall, start: [-2.0, 2.0], end: [-2.0, -2.0]}
  - {id: c, kind: line, start: [0.0, -2.0], end: [0.0, 2.0]}
"""


def errors(tmp_path: Path, text: str) -> list[str]:
    (tmp_path / "box.yaml").write_text(MAP_TEXT)
    path = tmp_path / "s.yaml"
    path.write_text(text)
    with pytest.raises(InputError) as exc:
        load_scenario(path)
    prefix = f"{path}:"
    return [str(p).removeprefix(prefix) for p in exc.value.problems]


def test_shipped_scenarios_exist() -> None:
    names = {p.stem for p in SHIPPED}
    assert {
        "robocup-nominal", "robocup-crowded", "robocup-compass-interference",
        "robocup-crashes", "robocup-unknown-start", "office-laser",
    } <= names


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_scenario_is_valid(path: Path) -> None:
    loaded = load_scenario(path)
    assert loaded.scenario.name == path.stem
    assert loaded.map_path is not None
    assert loaded.map_path.is_file()


def test_crowded_and_laser_scenarios_match_their_description() -> None:
    crowded = load_scenario(SCENARIOS / "robocup-crowded.yaml").scenario
    assert crowded.other_robots.count == 6
    assert crowded.sensors.camera is not None
    assert crowded.sensors.camera.outlier_fraction == 0.25
    assert crowded.sensors.camera.fov_deg == 90.0
    assert crowded.sensors.camera.max_range_m == 4.0
    assert crowded.sensors.camera.pitch_jitter_deg == 0.3
    text = (SCENARIOS / "office-laser.yaml").read_text()
    assert "map: configs/maps/office.yaml" in text
    assert "range_sigma_m: 0.01" in text
    assert "fov_deg: 360.0" in text


def test_minimal_scenario_and_defaults(tmp_path: Path) -> None:
    (tmp_path / "box.yaml").write_text(MAP_TEXT)
    p = tmp_path / "s.yaml"
    p.write_text("name: s\nmap: box.yaml\nduration_s: 5\nbehaviour: {kind: random_play}\n")
    loaded = load_scenario(p)
    sc = loaded.scenario
    assert loaded.map_path == tmp_path / "box.yaml"
    assert sc.rate_hz == 30.0
    assert sc.seed == 0
    assert sc.start.known
    assert sc.sensors.camera is None
    assert sc.events == []


def test_schema_errors_all_at_once(tmp_path: Path) -> None:
    text = """name: bad
map: box.yaml
duration_s: 10
colour: red
behaviour:
  kind: dance
sensors:
  camera: {min_range_m: 5.0, max_range_m: 4.0}
events:
  - {kind: crash, t: 20}
  - {kind: explode, t: 1}
"""
    assert errors(tmp_path, text) == [
        "4:1: colour: unknown key",
        "5:1: behaviour: Input tag 'dance' found using 'kind' does not match any of the "
        "expected tags: 'waypoints', 'random_play'",
        "8:30: sensors.camera.max_range_m: must be larger than min_range_m (5)",
        "11:5: events[1]: Input tag 'explode' found using 'kind' does not match any of the "
        "expected tags: 'crash', 'kidnap', 'kick_restart', 'task', 'context'",
    ]


def test_missing_keys_and_ranges(tmp_path: Path) -> None:
    text = """name: bad
map: box.yaml
duration_s: -1
behaviour: {kind: waypoints}
sensors:
  laser: {beams: 0, min_range_m: 2, max_range_m: 1}
  landmarks: {kinds: [tree], min_range_m: 3, max_range_m: 3}
odometry: {scale_trans: 0.7}
events:
  - {kind: kidnap, t: 2, to: {x: 1}}
  - {kind: crash, t: 1, displacement_m: 5}
"""
    assert errors(tmp_path, text) == [
        "3:1: duration_s: Input should be greater than 0",
        "4:1: behaviour.waypoints: missing key",
        "6:11: sensors.laser.beams: Input should be greater than or equal to 1",
        "6:37: sensors.laser.max_range_m: must be larger than min_range_m (2)",
        "7:23: sensors.landmarks.kinds[0]: Input should be 'goal_post' or 'corner', got 'tree'",
        "7:46: sensors.landmarks.max_range_m: must be larger than min_range_m (3)",
        "8:12: odometry.scale_trans: Input should be less than 0.5",
        "10:26: events[0].to.y: missing key",
        "11:25: events[1].displacement_m: Input should be less than or equal to 3",
    ]


def test_two_range_sensors_and_pause_order(tmp_path: Path) -> None:
    text = """name: bad
map: box.yaml
duration_s: 10
behaviour: {kind: random_play, pause_s: [2, 1]}
sensors:
  camera: {}
  laser: {}
"""
    assert errors(tmp_path, text) == [
        "4:32: behaviour.pause_s: must be [min, max] with min <= max",
        "5:1: sensors: camera and laser both write range_points records: give only one of them",
    ]


def test_semantic_errors_all_at_once(tmp_path: Path) -> None:
    text = """name: bad
map: nowhere.yaml
duration_s: 10
behaviour: {kind: random_play}
sensors:
  compass: {rate_hz: 60}
events:
  - {kind: task, t: 2, task: play}
  - {kind: crash, t: 20}
"""
    assert errors(tmp_path, text) == [
        "2:1: map: no such map file 'nowhere.yaml' (looked beside the scenario, in the "
        "repository and in the working directory)",
        "6:13: sensors.compass.rate_hz: 60 Hz is faster than the cycle rate (rate_hz: 30)",
        "9:19: events[1].t: 20 s is after the end of the scenario (duration_s: 10)",
    ]


def test_yaml_problems_are_reported(tmp_path: Path) -> None:
    assert errors(tmp_path, "name: a\nname: b\n") == [
        "2:1: name: duplicate key (first defined at line 1)"
    ]
    with pytest.raises(InputError) as exc:
        load_scenario(tmp_path / "missing.yaml")
    assert str(exc.value) == f"{tmp_path / 'missing.yaml'}:0:0: (file): no such file"


def test_map_is_found_in_the_repository(tmp_path: Path) -> None:
    p = tmp_path / "s.yaml"
    p.write_text(
        "name: s\nmap: configs/maps/robocup-f2000-1999.yaml\nduration_s: 1\n"
        "behaviour: {kind: random_play}\n"
    )
    assert load_scenario(p).map_path == F2000_MAP
