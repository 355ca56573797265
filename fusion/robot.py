"""Robot configuration files: which localizers run, their parameters and sensor noise.

A robot file (YAML, read through :mod:`fusion.yamlio` like the map files) looks like::

    name: paper-f2000
    odometry: {a1: 0.01, a2: 0.0005, a3: 0.01, a4: 0.0001,
               max_linear_speed_mps: 1.5, max_angular_speed_dps: 300}
    localizers:
      compass:                 # the localizer's name (its reports' source)
        kind: compass          # the registry kind (localizers.registry)
        sigma_deg: 3.0         # the rest is the backend's own Config
      landmarks:
        kind: landmarks

``odometry`` is the engine's odometry error model (:class:`localizers.odometry.
OdometryConfig`); it is also the configuration of a ``kind: odometry`` localizer, whose
own keys override it. Every other localizer's keys are validated by its backend's
``Config`` model, and every error names the file, the line, the column and the key (an
unknown kind gets a did-you-mean suggestion).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

from pydantic import BaseModel, ConfigDict, Field, create_model

from fusion.errors import InputError, Problem, problems_of
from fusion.types import FieldMap
from fusion.yamlio import Located, load_yaml, validate
from localizers.base import Localizer, LocalizerBackend, LocalizerConfig
from localizers.motion import FourAlpha
from localizers.odometry import OdometryConfig
from localizers.registry import RegistryError, UnknownKindError, get_backend

__all__ = [
    "LocalizerSpec",
    "RobotConfig",
    "build_localizers",
    "check_robot",
    "default_robot_path",
    "load_robot",
]

_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_-]*$")


class _Head(BaseModel):
    """The part of a robot file validated before the backends are known."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    name: str = Field(min_length=1)
    description: str = ""
    camera: str | None = Field(default=None, min_length=1)
    odometry: OdometryConfig = OdometryConfig()
    localizers: dict[str, dict[str, Any]]


@dataclass(frozen=True, slots=True)
class LocalizerSpec:
    """One localizer of a robot: its name, kind, validated config and backend.

    ``line`` is the 1-based line of its entry in the robot file (0 when built in code).
    """

    name: str
    kind: str
    config: LocalizerConfig
    backend: type[LocalizerBackend]
    line: int = 0


@dataclass(frozen=True, slots=True)
class RobotConfig:
    """A validated robot configuration.

    Attributes
    ----------
    name, description : str
    file : str
        The file it was read from ("" when built in code).
    odometry : OdometryConfig
        The odometry error model and speed limits (see :meth:`motion_model`).
    localizers : tuple of LocalizerSpec
        In file order.
    camera : str
        The camera file of the vision range sensor (resolved against the robot file's
        folder), or "" when the robot has none. With a camera, ``image`` log records are
        turned into range points (:func:`fusion.policies.image_frontend`).
    """

    name: str
    odometry: OdometryConfig
    localizers: tuple[LocalizerSpec, ...]
    description: str = ""
    file: str = ""
    camera: str = ""

    def motion_model(self) -> FourAlpha:
        """The four-alpha model the engine predicts with."""
        return self.odometry.motion_model()

    def names(self) -> list[str]:
        """The localizer names, in file order."""
        return [spec.name for spec in self.localizers]


def default_robot_path() -> Path:
    """The robot file used when ``--robot`` is omitted: ``configs/robots/paper-f2000.yaml``.

    It runs odometry, compass, landmarks and Hough matching of range points; with a log
    that lacks compass, landmark or range-point records (or has a 360-degree laser's
    range points instead of the camera's), the localizers without data report ``NONE``.
    """
    return Path(__file__).resolve().parent.parent / "configs" / "robots" / "paper-f2000.yaml"


def _validate_at(doc: Located, path: tuple[str, ...], data: Any, model: type[BaseModel]
                 ) -> BaseModel:
    """Validate ``data`` (found at key ``path`` of ``doc``) with ``model``.

    Errors are reported by :func:`fusion.yamlio.validate` at their full key path in the
    file, by wrapping ``data`` and ``model`` in one mapping level per key. Valid data (the
    usual case) is validated by ``model`` alone first, which gives the same object
    without building the wrapping models (0.5 ms each, two a localizer); only invalid
    data goes through them, for its messages.
    """
    try:
        return validate(Located(doc.file, data, doc.marks), model)
    except InputError:
        pass
    wrapped_data: Any = data
    wrapped_model: type[BaseModel] = model
    for depth, key in enumerate(reversed(path)):
        wrapped_data = {key: wrapped_data}
        wrapped_model = create_model(
            f"_At{depth}",
            __config__=ConfigDict(extra="forbid"),
            value=(wrapped_model, Field(alias=key)),
        )
    result: Any = validate(Located(doc.file, wrapped_data, doc.marks), wrapped_model)
    for _ in path:
        result = result.value
    return cast(BaseModel, result)


def _read(doc: Located) -> RobotConfig:
    problems: list[Problem] = []
    head: _Head | None = None
    try:
        head = validate(doc, _Head)
        entries = head.localizers
    except InputError as exc:  # go on with the localizers, to report everything at once
        problems.extend(exc.problems)
        raw = doc.data.get("localizers") if isinstance(doc.data, dict) else None
        entries = {k: v for k, v in raw.items() if isinstance(k, str) and isinstance(v, dict)
                   } if isinstance(raw, dict) else {}
    specs: list[LocalizerSpec] = []
    for name, entry in entries.items():
        base = ("localizers", name)
        if not _NAME.match(name):
            problems.append(doc.problem(
                base, "a localizer name is a letter followed by letters, digits, '_' or '-'"))
            continue
        kind = entry.get("kind")
        if kind is None:
            problems.append(doc.problem((*base, "kind"), "missing key"))
            continue
        if not isinstance(kind, str):
            problems.append(doc.problem((*base, "kind"), "kind must be a string"))
            continue
        try:
            backend = get_backend(kind)
        except UnknownKindError as exc:
            problems.append(doc.problem((*base, "kind"), str(exc)))
            continue
        except RegistryError as exc:
            problems.append(doc.problem((*base, "kind"), str(exc)))
            continue
        body = {k: v for k, v in entry.items() if k != "kind"}
        try:
            config = cast(LocalizerConfig, _validate_at(doc, base, body, backend.Config))
        except InputError as exc:
            problems.extend(exc.problems)
            continue
        if isinstance(config, OdometryConfig) and head is not None:
            overrides = {k: getattr(config, k) for k in config.model_fields_set}
            config = head.odometry.model_copy(update=overrides)
        specs.append(LocalizerSpec(name, kind, config, backend, doc.where(base)[0]))
    if problems or head is None:
        problems = sorted(set(problems), key=lambda p: (p.line, p.col, p.key, p.message))
        raise InputError(problems)
    camera = ""
    if head.camera is not None:
        cam = Path(head.camera)
        camera = str(cam if cam.is_absolute() or not doc.file else Path(doc.file).parent / cam)
    return RobotConfig(head.name, head.odometry, tuple(specs), head.description, doc.file,
                       camera)


def load_robot(path: str | Path) -> RobotConfig:
    """Read and validate a robot configuration file.

    Parameters
    ----------
    path : str or Path
        The YAML file.

    Returns
    -------
    RobotConfig

    Raises
    ------
    InputError
        Every problem found, each as ``file:line:col: key: message``: YAML errors,
        unknown or missing keys, bad values, an unknown localizer kind (with a
        suggestion), a backend that cannot be loaded, bad backend parameters.
    """
    return _read(load_yaml(path))


def check_robot(path: str | Path) -> list[Problem]:
    """The problems of a robot file, empty when it is valid (for ``fusion check``)."""
    return problems_of(load_robot, path)


def build_localizers(robot: RobotConfig, field_map: FieldMap) -> dict[str, Localizer]:
    """Build every localizer of ``robot`` for ``field_map``.

    Returns
    -------
    dict
        ``name -> Localizer``, in file order. Each localizer's ``name`` is its key.

    Raises
    ------
    RegistryError
        When a backend's ``create`` returns something that is not a localizer named as
        asked (a bug in that backend).
    """
    out: dict[str, Localizer] = {}
    for spec in robot.localizers:
        loc = spec.backend.create(spec.name, spec.config, field_map)
        if not isinstance(loc, Localizer) or getattr(loc, "name", None) != spec.name:
            raise RegistryError(
                f"localizer kind {spec.kind!r}: create() must return a Localizer named"
                f" {spec.name!r}, got {type(loc).__name__}"
            )
        out[spec.name] = loc
    return out


def quality_schema(robot: RobotConfig) -> Mapping[str, Mapping[str, type] | None]:
    """``localizer name -> declared quality figures`` (None when a backend declares none).

    For the rule language, to check the figures a rule file names at load time.
    """
    return {spec.name: getattr(spec.backend, "QUALITY", None) for spec in robot.localizers}


__all__ += ["quality_schema"]
