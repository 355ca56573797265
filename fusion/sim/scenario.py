"""The scenario file of the simulator: a pydantic model read through :mod:`fusion.yamlio`.

A scenario names the map, the duration and cycle rate, the robot and its behaviour, the
other robots, the sensor models, the odometry error model, the context facts and the
scripted events. Every key is documented in docs/simulator.md. Angles in scenario files are
in **degrees** and every key holding one ends in ``_deg`` (``heading_deg``, ``fov_deg``...);
lengths are metres, times seconds, rates hertz. The log the simulator writes uses the
contract's units (metres, radians).

Errors (a bad key, a value out of range, an event after the end of the scenario, a map
file that cannot be found) are all reported at once, each as ``file:line:col: key: message``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    NonNegativeFloat,
    PositiveFloat,
    ValidationInfo,
    field_validator,
    model_validator,
)

from fusion.errors import InputError, Problem
from fusion.types import LandmarkKind
from fusion.yamlio import Located, load_yaml, validate

__all__ = [
    "CameraSpec",
    "CompassSpec",
    "ContextEvent",
    "ContextSpec",
    "CrashEvent",
    "Event",
    "InterferenceSpec",
    "KickRestartEvent",
    "KidnapEvent",
    "LandmarkSpec",
    "LaserSpec",
    "LoadedScenario",
    "OdometrySpec",
    "OtherRobotsSpec",
    "PoseSpec",
    "RandomPlayBehaviour",
    "RobotSpec",
    "Scenario",
    "SensorsSpec",
    "StartSpec",
    "TaskEvent",
    "WaypointSpec",
    "WaypointsBehaviour",
    "load_scenario",
    "resolve_map_path",
]

REPO_ROOT = Path(__file__).resolve().parents[2]

ContextScalar = bool | int | float | str | None
Fraction = Annotated[float, Field(ge=0.0, lt=1.0)]
FovDeg = Annotated[float, Field(gt=0.0, le=360.0)]
"""A field of view, degrees: a full turn at most."""


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


class PoseSpec(_Model):
    """A pose in the map frame: metres and degrees."""

    x: float
    y: float
    heading_deg: float = 0.0


class WaypointSpec(_Model):
    """A waypoint: position (m), optional heading to turn to on arrival (deg), pause (s)."""

    x: float
    y: float
    heading_deg: float | None = None
    pause_s: NonNegativeFloat = 0.0


class RobotSpec(_Model):
    """The simulated robot's size and motion limits."""

    radius_m: PositiveFloat = 0.25
    max_speed_mps: PositiveFloat = 0.8
    max_turn_dps: PositiveFloat = 120.0
    max_accel_mps2: PositiveFloat = 1.5
    max_turn_accel_dps2: PositiveFloat = 360.0


class WaypointsBehaviour(_Model):
    """Drive through a list of waypoints (and start again from the first when ``loop``)."""

    kind: Literal["waypoints"]
    waypoints: list[WaypointSpec] = Field(min_length=1)
    loop: bool = True
    speed_mps: PositiveFloat | None = None


class RandomPlayBehaviour(_Model):
    """Drive to random free targets on the field, pausing a random time at each."""

    kind: Literal["random_play"]
    margin_m: NonNegativeFloat = 0.4
    speed_mps: PositiveFloat | None = None
    pause_s: tuple[NonNegativeFloat, NonNegativeFloat] = (0.0, 0.0)

    @field_validator("pause_s")
    @classmethod
    def _pause_order(cls, v: tuple[float, float]) -> tuple[float, float]:
        if v[0] > v[1]:
            raise ValueError("must be [min, max] with min <= max")
        return v


Behaviour = Annotated[WaypointsBehaviour | RandomPlayBehaviour, Field(discriminator="kind")]


class StartSpec(_Model):
    """Where the robot starts and whether the log says so (an ``initial_pose`` record)."""

    pose: PoseSpec | None = None
    known: bool = True
    std: tuple[NonNegativeFloat, NonNegativeFloat, NonNegativeFloat] | None = None


class OtherRobotsSpec(_Model):
    """Other robots moving about: occluders, range points, compass disturbers."""

    count: Annotated[int, Field(ge=0, le=20)] = 0
    radius_m: PositiveFloat = 0.25
    speed_mps: NonNegativeFloat = 0.5
    margin_m: NonNegativeFloat = 0.3


class _RangeSensor(_Model):
    """A sensor that sees ``rate_hz`` times a second, within ``fov_deg`` and from
    ``min_range_m`` to ``max_range_m``: a camera's field of view and near limit unless the
    sensor says otherwise; each sensor has its own rate and reach."""

    rate_hz: PositiveFloat
    fov_deg: FovDeg = 90.0
    min_range_m: NonNegativeFloat = 0.3
    max_range_m: PositiveFloat

    @field_validator("max_range_m")
    @classmethod
    def _ranges(cls, v: float, info: ValidationInfo) -> float:
        lo = info.data.get("min_range_m")
        if lo is not None and v <= lo:
            raise ValueError(f"must be larger than min_range_m ({lo:g})")
        return v


class CameraSpec(_RangeSensor):
    """The camera-like range sensor: ground points of lines, wall bases and robots."""

    rate_hz: PositiveFloat = 30.0
    max_range_m: PositiveFloat = 4.0
    height_m: PositiveFloat = 0.6
    pitch_jitter_deg: NonNegativeFloat = 0.3
    pitch_bias_deg: float = 0.0
    pixel_sigma_deg: NonNegativeFloat = 0.05
    spacing_m: PositiveFloat = 0.05
    lines: bool = True
    walls: bool = True
    robots: bool = True
    dropout: Fraction = 0.0
    outlier_fraction: Fraction = 0.0



class LaserSpec(_RangeSensor):
    """A scanning laser: ray casting against walls and other robots."""

    rate_hz: PositiveFloat = 10.0
    beams: int = Field(360, ge=1, le=10000)
    fov_deg: FovDeg = 360.0
    min_range_m: NonNegativeFloat = 0.05
    max_range_m: PositiveFloat = 8.0
    range_sigma_m: NonNegativeFloat = 0.01
    see_robots: bool = True
    dropout: Fraction = 0.0



class InterferenceSpec(_Model):
    """Compass disturbance near other robots: a bias ramping up as they come closer."""

    radius_m: PositiveFloat = 1.2
    max_bias_deg: NonNegativeFloat = 40.0


class CompassSpec(_Model):
    """An electronic compass: absolute heading with noise and interference."""

    rate_hz: PositiveFloat = 10.0
    sigma_deg: NonNegativeFloat = 1.0
    bias_deg: float = 0.0
    interference: InterferenceSpec | None = None
    field_strength: bool = False


def _both_kinds() -> list[LandmarkKind]:
    return ["goal_post", "corner"]


class LandmarkSpec(_RangeSensor):
    """Landmark detection (goal posts, corners) by a camera."""

    rate_hz: PositiveFloat = 5.0
    max_range_m: PositiveFloat = 5.0
    bearing_sigma_deg: NonNegativeFloat = 1.0
    range: bool = True
    range_sigma_m: NonNegativeFloat = 0.02
    range_sigma_frac: NonNegativeFloat = 0.05
    detection_prob: Annotated[float, Field(ge=0.0, le=1.0)] = 0.95
    kinds: list[LandmarkKind] = Field(default_factory=_both_kinds, min_length=1)
    ids: bool = False
    colors: bool = True
    shapes: bool = False


class SensorsSpec(_Model):
    """The sensors of the robot; a sensor left out is not simulated."""

    camera: CameraSpec | None = None
    laser: LaserSpec | None = None
    compass: CompassSpec | None = None
    landmarks: LandmarkSpec | None = None

    @model_validator(mode="after")
    def _one_range_sensor(self) -> SensorsSpec:
        if self.camera is not None and self.laser is not None:
            raise ValueError(
                "camera and laser both write range_points records: give only one of them"
            )
        return self


class OdometrySpec(_Model):
    """Odometry error: systematic (scale, drift) and random (per square root of motion)."""

    scale_trans: Annotated[float, Field(gt=-0.5, lt=0.5)] = 0.0
    scale_rot: Annotated[float, Field(gt=-0.5, lt=0.5)] = 0.0
    drift_rad_per_m: float = 0.0
    trans_sigma: NonNegativeFloat = 0.005
    lateral_sigma: NonNegativeFloat = 0.002
    rot_sigma: NonNegativeFloat = 0.01
    rot_sigma_per_m: NonNegativeFloat = 0.002
    origin: PoseSpec = PoseSpec(x=0.0, y=0.0, heading_deg=0.0)


class ContextSpec(_Model):
    """Context facts: values written at the start, and ``nearest_robot_m``."""

    initial: dict[str, ContextScalar] = Field(default_factory=dict)
    nearest_robot: bool = True
    nearest_robot_rate_hz: PositiveFloat = 5.0
    nearest_robot_resolution_m: PositiveFloat = 0.05


class CrashEvent(_Model):
    """The robot is pushed: displaced and turned, unseen by odometry."""

    kind: Literal["crash"]
    t: NonNegativeFloat
    displacement_m: Annotated[float, Field(ge=0.0, le=3.0)] = 0.8
    rotation_deg: Annotated[float, Field(ge=-180.0, le=180.0)] = 30.0
    direction_deg: float | None = None
    duration_s: NonNegativeFloat = 0.0
    flagged: bool = True
    flag_duration_s: PositiveFloat = 0.2


class KidnapEvent(_Model):
    """The robot is silently carried to another pose (random free pose without ``to``)."""

    kind: Literal["kidnap"]
    t: NonNegativeFloat
    to: PoseSpec | None = None


class KickRestartEvent(_Model):
    """A kick restart: the robot is placed (optionally), waits, and the context says so."""

    kind: Literal["kick_restart"]
    t: NonNegativeFloat
    to: PoseSpec | None = None
    wait_s: NonNegativeFloat = 1.0


class TaskEvent(_Model):
    """The robot's task changes: a ``task`` context value."""

    kind: Literal["task"]
    t: NonNegativeFloat
    task: str = Field(min_length=1)


class ContextEvent(_Model):
    """Any context values, written at ``t``."""

    kind: Literal["context"]
    t: NonNegativeFloat
    values: dict[str, ContextScalar] = Field(min_length=1)


Event = Annotated[
    CrashEvent | KidnapEvent | KickRestartEvent | TaskEvent | ContextEvent,
    Field(discriminator="kind"),
]


class Scenario(_Model):
    """A whole scenario (see docs/simulator.md for every key)."""

    name: str = Field(min_length=1)
    description: str = ""
    map: str = Field(min_length=1)
    duration_s: Annotated[float, Field(gt=0.0, le=86400.0)]
    rate_hz: Annotated[float, Field(gt=0.0, le=1000.0)] = 30.0
    seed: Annotated[int, Field(ge=0)] = 0
    start: StartSpec = StartSpec()
    robot: RobotSpec = RobotSpec()
    behaviour: Behaviour
    other_robots: OtherRobotsSpec = OtherRobotsSpec()
    sensors: SensorsSpec = SensorsSpec()
    odometry: OdometrySpec = OdometrySpec()
    context: ContextSpec = ContextSpec()
    events: list[Event] = Field(default_factory=list)


@dataclass(frozen=True)
class LoadedScenario:
    """A validated scenario and where it came from.

    Attributes
    ----------
    scenario : Scenario
    path : Path or None
        The scenario file (None when built in code).
    map_path : Path or None
        The resolved map file, or None when the caller supplies the map itself.
    """

    scenario: Scenario
    path: Path | None
    map_path: Path | None


def resolve_map_path(name: str, scenario_dir: Path | None) -> Path | None:
    """Find the map file a scenario names.

    Parameters
    ----------
    name : str
        As written under ``map``: absolute, or relative to the scenario file's folder, to
        the repository root, or to the working directory (tried in this order).
    scenario_dir : Path or None
        The scenario file's folder.

    Returns
    -------
    Path or None
        The first existing candidate, or None.
    """
    p = Path(name)
    if p.is_absolute():
        return p if p.is_file() else None
    bases = [b for b in (scenario_dir, REPO_ROOT, Path.cwd()) if b is not None]
    for base in bases:
        cand = base / p
        if cand.is_file():
            return cand
    return None


def _semantic_problems(doc: Located, sc: Scenario, scenario_dir: Path | None) -> list[Problem]:
    problems: list[Problem] = []
    if resolve_map_path(sc.map, scenario_dir) is None:
        problems.append(
            doc.problem(
                ("map",),
                f"no such map file {sc.map!r} (looked beside the scenario, in the "
                "repository and in the working directory)",
            )
        )
    sensors = sc.sensors.model_dump(exclude_none=True)
    for name in sensors:
        rate = float(sensors[name]["rate_hz"])
        if rate > sc.rate_hz + 1e-9:
            problems.append(
                doc.problem(
                    ("sensors", name, "rate_hz"),
                    f"{rate:g} Hz is faster than the cycle rate (rate_hz: {sc.rate_hz:g})",
                )
            )
    for i, ev in enumerate(sc.events):
        if ev.t > sc.duration_s:
            problems.append(
                doc.problem(
                    ("events", i, "t"),
                    f"{ev.t:g} s is after the end of the scenario (duration_s: "
                    f"{sc.duration_s:g})",
                )
            )
    problems.sort(key=lambda p: (p.line, p.col))
    return problems


def load_scenario(path: str | Path) -> LoadedScenario:
    """Read and validate a scenario file.

    Parameters
    ----------
    path : str or Path
        The scenario YAML file.

    Returns
    -------
    LoadedScenario
        The scenario with its resolved map path.

    Raises
    ------
    InputError
        Every problem found (schema first; then a missing map file, a sensor faster than
        the cycle, an event after the end), each as ``file:line:col: key: message``.
    """
    doc = load_yaml(path)
    sc = validate(doc, Scenario)
    scenario_dir = Path(path).resolve().parent
    problems = _semantic_problems(doc, sc, scenario_dir)
    if problems:
        raise InputError(problems)
    return LoadedScenario(sc, Path(path), resolve_map_path(sc.map, scenario_dir))
