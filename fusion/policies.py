"""Choosing a fusion policy by name or rule file: what ``--policy`` accepts.

Built-in names (the contract): ``odometry`` (dead reckoning), ``hough`` (every Hough
correction that passes its gate is applied), ``ekf`` (the EKF comparison path: every
localizer's report is an extended-Kalman update, no rules). Anything else is a path to a
rule file, interpreted by :mod:`rules` every cycle.

All but ``odometry`` run the :class:`~fusion.engine.Engine` with the robot
configuration's localizers; they differ only in who decides.
"""

from __future__ import annotations

import difflib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

from fusion.engine import Decider, Engine, EngineOptions, FixedDecider
from fusion.errors import UsageError
from fusion.replay import DeadReckoning, Policy
from fusion.robot import RobotConfig, build_localizers, default_robot_path, load_robot
from fusion.types import Cycle, FieldMap, ImageRecord, Record
from localizers.registry import BUILTIN, quality_figures
from rules.decision import Decision, MergeSpec
from rules.interpreter import Interpreter
from rules.schema import Schema, Value, default_schema

__all__ = [
    "BUILTIN_POLICIES",
    "ImageFrontend",
    "RulesDecider",
    "build_engine",
    "default_rules_path",
    "image_frontend",
    "make_policy",
    "policy_files",
    "rules_schema",
    "standard_figures",
    "standard_schema",
]

BUILTIN_POLICIES: tuple[str, ...] = ("odometry", "hough", "ekf")
"""The built-in policy names."""

_ROOT = Path(__file__).resolve().parent.parent


def default_rules_path() -> Path:
    """The rule file ``fusion run`` uses without ``--policy``: ``configs/rules/robocup.yaml``."""
    return _ROOT / "configs" / "rules" / "robocup.yaml"


@dataclass
class RulesDecider:
    """A rule file's interpreter as the engine's :class:`~fusion.engine.Decider`."""

    interpreter: Interpreter
    name: str

    def reset(self) -> None:
        """Forget the temporal predicates' state."""
        self.interpreter.reset()

    def decide(self, namespace: Mapping[str, Value], t: float) -> Decision:
        """Evaluate the rules for the cycle at ``t`` (seconds)."""
        return self.interpreter.evaluate(t, namespace)


def standard_figures() -> dict[str, Mapping[str, type]]:
    """The built-in backends' declared quality figures, by kind (each backend's
    ``QUALITY``, read from the backend itself): ``{kind: {figure: type}}``."""
    return {kind: dict(quality_figures(kind) or {}) for kind in BUILTIN}


def standard_schema() -> Schema:
    """The schema of a rule file for the built-in localizers under their kind names
    (``hough.lines``, ``compass.disturbed``, ...): what ``fusion check`` knows without a
    robot file that names others."""
    return default_schema(standard_figures())


def rules_schema(robot: RobotConfig) -> tuple[dict[str, Mapping[str, type]], list[str]]:
    """The localizer figures a rule file may name with this robot, and the localizer names.

    The standard localizers are always known (:func:`standard_figures`; their figures are
    then missing when the robot does not run them), so one rule file serves robots with
    different sensors.
    """
    figures = standard_figures()
    for spec in robot.localizers:
        declared = getattr(spec.backend, "QUALITY", None)
        if declared is not None:
            figures[spec.name] = declared
        else:
            figures.setdefault(spec.name, {})
    return figures, list(figures)


def _engine(field_map: FieldMap, robot: RobotConfig, decider: Decider,
            kinds: set[str] | None = None) -> Engine:
    locs = build_localizers(robot, field_map)
    if kinds is not None:
        keep = {s.name for s in robot.localizers if s.kind in kinds}
        locs = {n: loc for n, loc in locs.items() if n in keep}
    return Engine(field_map, locs, decider, EngineOptions(alpha=robot.motion_model(),
                                                          noise=robot.noise_params()))


def make_policy(spec: str | None, field_map: FieldMap,
                robot: RobotConfig | None = None) -> Policy:
    """Build the policy ``spec`` names, for ``field_map`` and ``robot``.

    Parameters
    ----------
    spec : str or None
        A built-in name (:data:`BUILTIN_POLICIES`), a rule file path, or None for the
        default rule file (:func:`default_rules_path`).
    field_map : FieldMap
        The reference map (``field`` frame).
    robot : RobotConfig, optional
        Which localizers run and the odometry error model; default the shipped robot
        (:func:`fusion.robot.default_robot_path`).

    Raises
    ------
    UsageError
        For an unknown name that is not a file (with a suggestion), or a built-in policy
        the robot cannot run (``hough`` without a Hough localizer).
    InputError
        For an invalid rule file or robot configuration (every problem, file:line:col).
    """
    if robot is None:
        robot = load_robot(default_robot_path())
    if spec is None:
        spec = str(default_rules_path())
    if spec == "odometry":
        return DeadReckoning(robot.motion_model())
    if spec == "hough":
        names = [s.name for s in robot.localizers if s.kind == "hough"]
        if not names:
            raise UsageError(f"policy 'hough' needs a localizer of kind hough; robot "
                             f"{robot.name!r} has {', '.join(robot.names()) or 'none'}")
        decider = FixedDecider("hough", names, MergeSpec("replace", "replace", "replace"))
        return _engine(field_map, robot, decider, {"hough", "odometry"})
    if spec == "ekf":
        absolute = [s.name for s in robot.localizers if s.kind != "odometry"]
        decider = FixedDecider("ekf", absolute, MergeSpec("ekf", "ekf", "ekf"))
        return _engine(field_map, robot, decider)
    path = Path(spec)
    if path.suffix in (".yaml", ".yml") or path.exists():
        figures, names = rules_schema(robot)
        interp = Interpreter.from_file(path, default_schema(figures), localizers=names)
        return _engine(field_map, robot, RulesDecider(interp, path.stem))
    close = difflib.get_close_matches(spec, BUILTIN_POLICIES, n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    known = ", ".join(BUILTIN_POLICIES)
    raise UsageError(f"unknown policy {spec!r} (built-in: {known}; or a rule file){hint}")



def build_engine(spec: str | None, field_map: FieldMap,
                 robot: RobotConfig | None = None) -> Engine:
    """The engine for a control loop: like :func:`make_policy`, but always an
    :class:`~fusion.engine.Engine` (so ``reset(initial_pose=...)`` and ``step`` are there).

    Raises
    ------
    UsageError
        For ``odometry`` (dead reckoning needs no engine) and as :func:`make_policy`.
    """
    policy = make_policy(spec, field_map, robot)
    if not isinstance(policy, Engine):
        raise UsageError(f"policy {spec!r} does not run the engine")
    return policy


@dataclass
class ImageFrontend:
    """The vision range sensor in front of the engine: each ``image`` record of a cycle
    becomes a ``range_points`` record (ground points on green-white boundaries, robot
    frame). An image that cannot be read is skipped and counted in :attr:`skipped`, with
    its message in :attr:`problems` (the replay goes on)."""

    camera_path: str
    skipped: int = 0
    problems: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        from fusion.vision.camera import load_camera  # cv2 only when images are used

        self._camera = load_camera(self.camera_path)

    def __call__(self, cycle: Cycle, log_dir: Path) -> Cycle:
        """``cycle`` with its ``image`` records replaced by ``range_points`` records."""
        if not any(isinstance(r, ImageRecord) for r in cycle.records):
            return cycle
        from fusion.vision.extract import image_record_points

        out: list[Record] = []
        for rec in cycle.records:
            if isinstance(rec, ImageRecord):
                try:
                    out.append(image_record_points(rec, log_dir, self._camera))
                except (OSError, ValueError) as exc:
                    self.skipped += 1
                    self.problems.append(f"line {rec.line}: {exc}")
            else:
                out.append(rec)
        return replace(cycle, records=tuple(out))


def image_frontend(robot: RobotConfig | None) -> ImageFrontend | None:
    """The robot's vision front end, or None when its configuration names no camera."""
    if robot is None or not robot.camera:
        return None
    return ImageFrontend(robot.camera)


def policy_files(spec: str | None, robot: str | Path | None) -> tuple[Path | None, Path]:
    """The rule file (None for a built-in policy) and the robot file that
    :func:`make_policy` reads for ``spec`` and ``--robot`` (for provenance)."""
    rules = None
    if spec is None:
        rules = default_rules_path()
    elif spec not in BUILTIN_POLICIES:
        rules = Path(spec)
    return rules, Path(robot) if robot is not None else default_robot_path()
