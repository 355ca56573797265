"""Robot configuration files: validation at file:line:col, building the localizers."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest
from paths import PLUGINS, ROBOTS

from fusion.errors import InputError
from fusion.robot import build_localizers, check_robot, default_robot_path, load_robot
from fusion.types import FieldMap, Landmark
from localizers.compass import CompassConfig, CompassLocalizer
from localizers.landmarks import LandmarksLocalizer
from localizers.odometry import OdometryConfig, OdometryLocalizer

FIELD = FieldMap("f", (), (Landmark("p", "goal_post", (4.5, 1.0), "yellow"),))


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "robot.yaml"
    p.write_text(text)
    return p


def messages(path: Path) -> list[str]:
    return [str(p) for p in check_robot(path)]


GOOD = """\
name: test-bot
odometry: {a1: 0.02, max_linear_speed_mps: 1.0}
localizers:
  odometry:
    kind: odometry
    a2: 0.003
  compass:
    kind: compass
    offset_deg: 12.5
  landmarks:
    kind: landmarks
"""


def test_good_file_loads_and_builds(tmp_path: Path) -> None:
    robot = load_robot(write(tmp_path, GOOD))
    assert robot.name == "test-bot"
    assert robot.names() == ["odometry", "compass", "landmarks"]
    assert [s.line for s in robot.localizers] == [4, 7, 10]
    assert robot.motion_model().a1 == 0.02
    odo = robot.localizers[0].config
    assert isinstance(odo, OdometryConfig)
    # the odometry localizer inherits the robot's model and overrides a2
    assert (odo.a1, odo.a2, odo.max_linear_speed_mps) == (0.02, 0.003, 1.0)
    comp = robot.localizers[1].config
    assert isinstance(comp, CompassConfig)
    assert comp.offset_deg == 12.5
    locs = build_localizers(robot, FIELD)
    assert list(locs) == ["odometry", "compass", "landmarks"]
    assert isinstance(locs["odometry"], OdometryLocalizer)
    assert isinstance(locs["compass"], CompassLocalizer)
    assert isinstance(locs["landmarks"], LandmarksLocalizer)
    assert all(loc.name == name for name, loc in locs.items())
    assert check_robot(write(tmp_path, GOOD)) == []


def test_unknown_kind_with_suggestion_at_its_line(tmp_path: Path) -> None:
    p = write(tmp_path, "name: x\nlocalizers:\n  c:\n    kind: compas\n")
    assert messages(p) == [
        f"{p}:4:5: localizers.c.kind: unknown localizer kind 'compas' (did you mean"
        " 'compass'?); known kinds: compass, hough, landmarks, odometry"
    ]


def test_backend_config_errors_at_their_keys(tmp_path: Path) -> None:
    p = write(tmp_path, """\
name: x
odometry: {a1: -1}
localizers:
  c2:
    kind: compass
    sigma_deg: -3
    bogus: 1
  l:
    kind: landmarks
    max_hypotheses: 0
  band:
    kind: compass
    field_strength_range: [5, 1]
""")
    assert messages(p) == [
        f"{p}:2:12: odometry.a1: Input should be greater than or equal to 0",
        f"{p}:6:5: localizers.c2.sigma_deg: Input should be greater than 0",
        f"{p}:7:5: localizers.c2.bogus: unknown key",
        f"{p}:10:5: localizers.l.max_hypotheses: Input should be greater than or equal to 1",
        f"{p}:11:3: localizers.band: field_strength_range must be [low, high] with low < high",
    ]


def test_missing_and_bad_keys(tmp_path: Path) -> None:
    p = write(tmp_path, """\
colour: red
localizers:
  nokind: {sigma_deg: 1}
  "9bad": {kind: compass}
  numkind: {kind: 3}
""")
    assert messages(p) == [
        f"{p}:1:1: colour: unknown key",
        f"{p}:1:1: name: missing key",
        f"{p}:3:3: localizers.nokind.kind: missing key",
        f"{p}:4:3: localizers.9bad: a localizer name is a letter followed by letters,"
        " digits, '_' or '-'",
        f"{p}:5:13: localizers.numkind.kind: kind must be a string",
    ]


def test_localizers_must_be_a_mapping(tmp_path: Path) -> None:
    p = write(tmp_path, "name: x\nlocalizers: [compass]\n")
    assert messages(p) == [f"{p}:2:1: localizers: Input should be a valid dictionary"]


def test_yaml_errors_pass_through(tmp_path: Path) -> None:
    p = write(tmp_path, "name: x\nname: y\nlocalizers: {}\n")
    assert messages(p) == [f"{p}:2:1: name: duplicate key (first defined at line 1)"]
    with pytest.raises(InputError, match="no such file"):
        load_robot(tmp_path / "absent.yaml")


def test_backend_that_cannot_load_is_an_error_at_its_kind(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import localizers.registry as registry

    table = {**registry.BUILTIN, "sonar": "localizers.sonar_localizer:SonarBackend"}
    monkeypatch.setattr(registry, "BUILTIN", table)
    p = write(tmp_path, "name: x\nlocalizers:\n  v:\n    kind: sonar\n")
    assert messages(p) == [
        f"{p}:4:5: localizers.v.kind: localizer kind 'sonar'"
        " (localizers.sonar_localizer:SonarBackend) cannot be loaded: ModuleNotFoundError:"
        " No module named 'localizers.sonar_localizer'"
    ]


def test_plugin_kind_in_a_robot_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    site = tmp_path / "site"
    (site / "fusion_echo").mkdir(parents=True)
    shutil.copy(PLUGINS / "fusion_echo.py",
                site / "fusion_echo" / "__init__.py")
    info = site / "fusion_echo-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: fusion-echo\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[fusion.localizers]\necho = fusion_echo:EchoBackend\n")
    monkeypatch.syspath_prepend(str(site))
    monkeypatch.delitem(sys.modules, "fusion_echo", raising=False)
    p = write(tmp_path, "name: x\nlocalizers:\n  mirror:\n    kind: echo\n    scale: 0\n")
    assert messages(p) == [f"{p}:5:5: localizers.mirror.scale: Input should be greater than 0"]
    p = write(tmp_path, "name: x\nlocalizers:\n  mirror:\n    kind: echo\n    scale: 2\n")
    locs = build_localizers(load_robot(p), FIELD)
    assert type(locs["mirror"]).__name__ == "EchoLocalizer"


def test_default_is_the_paper_robot() -> None:
    assert default_robot_path() == ROBOTS / "paper-f2000.yaml"
    assert default_robot_path().is_file()


@pytest.mark.parametrize("name", ["paper-f2000.yaml", "laser-office.yaml", "carmen-laser.yaml"])
def test_shipped_robot_files_are_valid(name: str) -> None:
    assert check_robot(ROBOTS / name) == []


def test_paper_robot() -> None:
    robot = load_robot(ROBOTS / "paper-f2000.yaml")
    assert robot.names() == ["odometry", "hough", "landmarks", "compass"]
    locs = build_localizers(robot, FIELD)
    assert set(locs) == {"odometry", "hough", "landmarks", "compass"}


def test_laser_office_robot_has_no_compass() -> None:
    robot = load_robot(ROBOTS / "laser-office.yaml")
    assert robot.names() == ["odometry", "hough"]
    assert [s.kind for s in robot.localizers] == ["odometry", "hough"]
