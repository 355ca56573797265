"""The localizer registry: built-in backends by kind, third-party ones by entry point.

A *kind* is the name a robot configuration gives in ``kind:`` (``odometry``, ``compass``,
``landmarks``, ``hough``, or a third-party name; the vision range sensor is not a
localizer but a front end turning images into range points for ``hough``). Built-in
backends are listed in :data:`BUILTIN` as ``"module:Class"`` strings and imported only
when their kind is requested, so a backend whose module is missing (or fails to import)
only fails when it is asked for, with a message that says so. Third-party backends
register through the
entry point group ``fusion.localizers`` (see docs/localizers.md)::

    [project.entry-points."fusion.localizers"]
    sonar = "fusion_sonar.backend:SonarBackend"

Every backend is checked when it is loaded (:func:`check_backend`): it must have a
``kind`` equal to the name it was registered under, a ``Config`` that subclasses
:class:`~localizers.base.LocalizerConfig`, a callable ``create``, and, when it declares
one, a ``QUALITY`` mapping of figure names to Python types (``bool``, ``int``, ``float``
or ``str``). A built-in name cannot be taken over by an entry point: the built-in wins.
"""

from __future__ import annotations

import difflib
import importlib
import importlib.metadata
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any, cast

from localizers.base import LocalizerBackend, LocalizerConfig

__all__ = [
    "BUILTIN",
    "ENTRY_POINT_GROUP",
    "QUALITY_TYPES",
    "RegistryError",
    "UnknownKindError",
    "available_kinds",
    "check_backend",
    "get_backend",
    "quality_figures",
]

ENTRY_POINT_GROUP = "fusion.localizers"
"""The entry point group third-party backends register in."""

BUILTIN: Mapping[str, str] = MappingProxyType(
    {
        "odometry": "localizers.odometry:OdometryBackend",
        "compass": "localizers.compass:CompassBackend",
        "landmarks": "localizers.landmarks:LandmarksBackend",
        "hough": "localizers.hough:HoughBackend",
    }
)
"""Built-in kinds and where their backend class lives (``module:attribute``)."""

QUALITY_TYPES: tuple[type, ...] = (bool, int, float, str)
"""The types a quality figure may be declared with (a figure's value may also be None)."""


class RegistryError(Exception):
    """A backend cannot be found, imported, or does not pass its checks.

    ``str(err)`` is a one-line message that names the kind and where it came from.
    """


class UnknownKindError(RegistryError):
    """No backend is registered under the requested kind.

    Attributes
    ----------
    kind : str
        The kind asked for.
    suggestion : str or None
        The closest known kind (difflib), if any is close enough.
    """

    def __init__(self, kind: str, known: list[str]) -> None:
        self.kind = kind
        close = difflib.get_close_matches(kind, known, n=1, cutoff=0.6)
        self.suggestion: str | None = close[0] if close else None
        hint = f" (did you mean {self.suggestion!r}?)" if self.suggestion else ""
        super().__init__(
            f"unknown localizer kind {kind!r}{hint}; known kinds: {', '.join(known)}"
        )


def _entry_points() -> dict[str, importlib.metadata.EntryPoint]:
    """The group's entry points by name, the first distribution found winning a tie."""
    found: dict[str, importlib.metadata.EntryPoint] = {}
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        found.setdefault(ep.name, ep)
    return found


def available_kinds() -> list[str]:
    """Every kind that can be requested, built-in and third-party, sorted.

    A kind being listed does not mean its backend imports: a built-in whose module is
    not installed, or a broken plugin, is listed and fails in :func:`get_backend`.
    """
    return sorted(set(BUILTIN) | set(_entry_points()))


def _import(spec: str) -> Any:
    module_name, _, attr = spec.partition(":")
    obj: Any = importlib.import_module(module_name)
    for part in attr.split(".") if attr else ():
        obj = getattr(obj, part)
    return obj


def check_backend(obj: Any, kind: str, origin: str) -> type[LocalizerBackend]:
    """Check that ``obj`` is a usable backend registered as ``kind``.

    Parameters
    ----------
    obj : object
        What the registry loaded.
    kind : str
        The name it was registered under.
    origin : str
        Where it came from, for messages (``"module:Class"`` or ``"entry point ..."``).

    Returns
    -------
    type
        ``obj``, typed as a backend.

    Raises
    ------
    RegistryError
        Naming the first thing that is wrong.
    """
    where = f"localizer kind {kind!r} ({origin})"
    if not isinstance(obj, type):
        raise RegistryError(f"{where}: is not a class but {type(obj).__name__}")
    declared = getattr(obj, "kind", None)
    if not isinstance(declared, str):
        raise RegistryError(f"{where}: the backend has no 'kind' string attribute")
    if declared != kind:
        raise RegistryError(f"{where}: the backend declares kind {declared!r}")
    config = getattr(obj, "Config", None)
    if not (isinstance(config, type) and issubclass(config, LocalizerConfig)):
        raise RegistryError(
            f"{where}: 'Config' must be a subclass of localizers.base.LocalizerConfig"
        )
    if not callable(getattr(obj, "create", None)):
        raise RegistryError(f"{where}: the backend has no callable 'create'")
    quality = getattr(obj, "QUALITY", None)
    if quality is not None:
        if not isinstance(quality, Mapping):
            raise RegistryError(f"{where}: 'QUALITY' must map figure names to types")
        for name, typ in quality.items():
            if not isinstance(name, str) or typ not in QUALITY_TYPES:
                raise RegistryError(
                    f"{where}: QUALITY[{name!r}] must be one of bool, int, float, str,"
                    f" got {typ!r}"
                )
    return cast("type[LocalizerBackend]", obj)


def get_backend(kind: str) -> type[LocalizerBackend]:
    """The backend class registered as ``kind``, imported and checked.

    Parameters
    ----------
    kind : str
        A registry name, e.g. ``"compass"``.

    Raises
    ------
    UnknownKindError
        When no backend has that name (the message suggests the closest one).
    RegistryError
        When its module cannot be imported or the backend fails :func:`check_backend`.
    """
    if kind in BUILTIN:
        spec = BUILTIN[kind]
        origin = spec
    else:
        eps = _entry_points()
        if kind not in eps:
            raise UnknownKindError(kind, available_kinds())
        ep = eps[kind]
        spec = ep.value
        dist = ep.dist.name if ep.dist is not None else "?"
        origin = f"entry point {spec!r} of distribution {dist!r}"
    try:
        obj = _import(spec)
    except Exception as exc:  # an import error, an error raised by the module, ...
        raise RegistryError(
            f"localizer kind {kind!r} ({origin}) cannot be loaded:"
            f" {type(exc).__name__}: {exc}"
        ) from exc
    return check_backend(obj, kind, origin)


def quality_figures(kind: str) -> Mapping[str, type] | None:
    """The quality figures a kind's reports carry (name -> type), or None if undeclared.

    Raises the same errors as :func:`get_backend`.
    """
    quality = getattr(get_backend(kind), "QUALITY", None)
    return cast("Mapping[str, type] | None", quality)
