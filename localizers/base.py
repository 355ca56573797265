"""The one Protocol every localizer implements, and what the engine hands it each cycle.

A *backend* is a class registered under a name (built in, or third-party through the
entry point group ``fusion.localizers``): it has a pydantic ``Config`` model and builds
a *localizer* for a given map. The engine calls the localizer once per control cycle
with a :class:`LocalizerInput` and gets a :class:`~fusion.types.Report` back. A
localizer never raises on bad or missing data: it returns a report with status
``NONE`` and a ``reason``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import ClassVar, Literal, Protocol, TypeVar, cast, runtime_checkable

from pydantic import BaseModel, ConfigDict

from fusion.types import Cycle, Estimate, FieldMap, FloatArray, Report
from localizers.motion import OdometryIncrement
from localizers.odometry_calib import CalibrationState, PoseUpdate

__all__ = [
    "UNOBSERVED_VAR",
    "BackendEntry",
    "Displaceable",
    "HeadingReferenced",
    "Localizer",
    "LocalizerBackend",
    "LocalizerConfig",
    "LocalizerInput",
    "MatchMode",
    "PoseCorrelated",
    "PoseReferenced",
    "backend_entry",
    "expect_config",
    "require_ordered",
]

MatchMode = Literal["track", "global"]
"""``track``: small-error matching around the prior. ``global``: find the pose anew."""

UNOBSERVED_VAR = 1e6
"""Variance a partial report gives the directions it does not observe (m^2 or rad^2):
large enough that a merge takes nothing from them."""


class LocalizerConfig(BaseModel):
    """Base of every backend's configuration: unknown keys and NaN/inf are errors."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


@dataclass(frozen=True, slots=True)
class LocalizerInput:
    """What the engine gives a localizer for one cycle.

    Attributes
    ----------
    cycle : Cycle
        The cycle's records (the localizer picks the record types it uses).
    prior : Estimate
        The estimate predicted to ``cycle.t`` with odometry, ``field`` frame. In global
        mode it is only a hint and may be ignored.
    mode : {"track", "global"}
        Small-error matching around ``prior``, or a search over the whole map.
    motion_to_cycle : callable
        ``motion_to_cycle(t)`` returns the robot's motion from time ``t`` (at or before
        ``cycle.t``) to ``cycle.t`` as a pose ``base(t)_T_base(cycle.t)``, shape (3,),
        metres and radians, from odometry. A record stamped ``t`` is brought to the
        cycle's time by expressing its data in the robot frame at ``cycle.t``.
    heading_prior : (float, float) or None
        Global mode only: the robot's heading, ``field`` frame, radians, and its standard
        deviation, radians, from another sensor (the engine gives the last trusted
        compass heading while it localizes actively). A localizer may use it to look for
        poses at that heading besides its own best ones; None (the default): no prior.
    """

    cycle: Cycle
    prior: Estimate
    mode: MatchMode
    motion_to_cycle: Callable[[float], FloatArray]
    heading_prior: tuple[float, float] | None = None


@runtime_checkable
class Localizer(Protocol):
    """A localizer built for one map; keeps whatever state it needs between cycles."""

    name: str
    """The name it runs under in the robot configuration (its report's ``source``)."""

    def reset(self) -> None:
        """Forget all state (a new log, a relocalization)."""

    def update(self, inp: LocalizerInput) -> Report:
        """Process one cycle's records and return a report (status ``NONE`` if no result)."""


@runtime_checkable
class Displaceable(Protocol):
    """A localizer whose state compares its data with odometry's (optional).

    The engine calls :meth:`displaced` when the robot may have been moved without
    odometry seeing it (a flagged crash, a kick restart, the estimate found lost): a
    comparison with odometry across that moment would hold the displacement itself
    against the sensor (the compass's turn test)."""

    def displaced(self) -> None:
        """Forget the references that compare this sensor's data with odometry's."""


@runtime_checkable
class PoseCorrelated(Protocol):
    """A motion source that keeps something correlated with the engine's pose (optional;
    the odometry's calibration, :mod:`localizers.odometry_calib`).

    The engine calls :meth:`decorrelate` when it sets the pose by other means than a
    prediction or a merge it reports with :meth:`MotionSource.fix_accepted` (the estimate
    found lost, an active refinement, a prediction it refuses)."""

    def decorrelate(self) -> None:
        """Whatever is kept correlated with the pose starts again, uncorrelated."""


@runtime_checkable
class HeadingReferenced(Protocol):
    """A localizer that learns its own heading error from other localizers' fixes
    (optional: the compass's offset and noise).

    After the passive merges of a tracking cycle without contradictions in which another
    localizer's fix that measures the heading was applied (a full fix, or a partial one
    along parallel lines), the engine calls :meth:`heading_reference` with that heading
    (the one of smallest variance; the fixes of localizers that learn so are not
    references) on each such localizer the rules did not ignore in the cycle: a heading
    this localizer's own data took no part in, unlike the estimate's (a compass that
    learnt from the estimate it corrects would learn any offset it drifts to)."""

    def heading_reference(self, t: float, heading: float, var: float) -> None:
        """``heading`` (``field`` frame, radians) and its variance (rad^2), at the
        cycle's time ``t`` (seconds)."""


@runtime_checkable
class PoseReferenced(Protocol):
    """A localizer that learns its own noise from other localizers' full fixes (optional:
    the landmark observations' noise).

    Under the conditions of :class:`HeadingReferenced`, the engine calls
    :meth:`pose_reference` with the cycle's applied full pose fix of another localizer
    (the one of smallest position variance; never a learner's own)."""

    def pose_reference(self, t: float, pose: FloatArray, cov: FloatArray) -> None:
        """``pose`` (3,) ``field_T_base`` at the cycle's time ``t`` (metres, radians) and
        its covariance (3, 3)."""


@runtime_checkable
class MotionSource(Localizer, Protocol):
    """A localizer that measures the robot's motion (odometry), not its pose.

    The engine runs it first in every cycle, before the prediction, and integrates its
    :meth:`increment`; it is told of every absolute fix the engine applies, from which it
    may learn its own systematic error. At most one runs in an engine.
    """

    def increment(self) -> OdometryIncrement | None:
        """The motion of the last :meth:`update`, or None before there is one."""

    def calibration(self) -> CalibrationState:
        """The current estimate of the odometry's systematic error."""

    def fix_accepted(self, t: float, update: PoseUpdate | None = None) -> None:
        """An absolute fix was applied at ``t``; ``update`` is what the cycle's merges did
        to the predicted pose and its covariance (None: no measurement of the
        prediction, e.g. the initial pose)."""


class LocalizerBackend(Protocol):
    """A registered kind of localizer: a name, a config model and a factory."""

    kind: ClassVar[str]
    """The registry name (``hough``, ``compass``, ...)."""
    Config: ClassVar[type[LocalizerConfig]]
    """The pydantic model of its configuration."""

    @classmethod
    def create(cls, name: str, config: LocalizerConfig, field_map: FieldMap) -> Localizer:
        """Build a localizer named ``name`` with a validated ``config`` for ``field_map``."""
        ...


class BackendEntry(LocalizerBackend, Protocol):
    """A backend that declares its reports' figures (every built-in one does)."""

    QUALITY: ClassVar[Mapping[str, type]]
    """The quality figures its reports carry, name -> type (the rules' schema)."""


C = TypeVar("C", bound=LocalizerConfig)


def expect_config(kind: str, config: LocalizerConfig, model: type[C]) -> C:
    """``config`` as the backend's own config ``model`` (what the registry validated for
    ``kind``), or a TypeError naming both: a backend's ``create`` given another kind's
    config is a programming error, not bad input."""
    if not isinstance(config, model):
        raise TypeError(f"{kind} needs a {model.__name__}, got {type(config).__name__}")
    return config


def backend_entry(kind: str, config: type[C], quality: Mapping[str, type],
                  build: Callable[[str, C, FieldMap], Localizer],
                  doc: str) -> type[BackendEntry]:
    """The registry entry of a backend: a class (what the registry loads) with ``kind``,
    ``Config = config``, ``QUALITY = quality`` and a ``create`` that checks the config
    with :func:`expect_config` and calls ``build(name, config, field_map)``.

    The class is named ``KindBackend`` (``kind`` capitalized) and belongs to the module
    that defines ``build``: assigned to that name there, it is found (and pickled) as
    ``module:KindBackend``. ``doc`` is its docstring.
    """

    def create(cls: type, name: str, conf: LocalizerConfig, field_map: FieldMap) -> Localizer:
        return build(name, expect_config(kind, conf, config), field_map)

    create.__doc__ = f"Build a ``{kind}`` localizer named ``name`` for ``field_map``."
    entry = type(f"{kind.capitalize()}Backend", (), {
        "__doc__": doc, "__module__": build.__module__, "kind": kind, "Config": config,
        "QUALITY": quality, "create": classmethod(create),
    })
    return cast("type[BackendEntry]", entry)


def require_ordered(config: BaseModel, *pairs: tuple[str, str]) -> None:
    """Raise ``ValueError("<low> must not exceed <high>")`` for the first pair of
    ``config``'s field names whose first value is above its second (a band's bounds, a
    count and the memory that holds it): for a pydantic ``model_validator``."""
    for low, high in pairs:
        if getattr(config, low) > getattr(config, high):
            raise ValueError(f"{low} must not exceed {high}")
