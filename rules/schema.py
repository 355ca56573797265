"""The names a rule file may read, with their types and defaults: the rule *schema*.

``rules`` may not import the localizers or the engine, so the engine tells the loader what
names exist. A :class:`Schema` maps every dotted name (``hough.valid``, ``estimate.lost``,
``task``...) to a :class:`NameInfo`: its type (``bool``, ``int``, ``float`` or ``str``), the
value it takes when the cycle's namespace has none (its *default*; ``None`` = the value is
*missing*), and a one-line description for ``docs/rules.md`` and error messages.

Three groups of names make up a schema:

* **localizer figures** ``<localizer>.<figure>``: each running localizer's declared quality
  figures (the backends' ``QUALITY`` class variable), plus ``<localizer>.valid`` for every
  localizer (bool, default ``false``: no report this cycle means not valid);
* **engine figures** (:data:`ENGINE_NAMES`): the estimate's own uncertainty, time, mode;
* **context values** (:data:`STANDARD_CONTEXT`): the log's ``context`` records; a rule file
  may declare more in its ``context:`` section.

:func:`default_schema` builds a schema from a ``{localizer: {figure: type}}`` mapping: the
backends' own declarations (``QUALITY``), which the layer above gathers
(:func:`fusion.policies.standard_figures` for the built-in backends,
:func:`fusion.policies.rules_schema` for a robot's); this package holds no copy of them.

:func:`namespace_from_reports` builds the per-cycle value mapping the interpreter expects
from the localizers' :class:`~fusion.types.Report` objects, the engine figures and the
context, so the engine does not have to know the naming scheme.
"""

from __future__ import annotations

import difflib
import keyword
import math
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from operator import ne
from typing import TypeAlias

from fusion.types import Report

__all__ = [
    "ENGINE_NAMES",
    "FUNCTIONS",
    "STANDARD_CONTEXT",
    "NameInfo",
    "Schema",
    "SchemaLike",
    "Value",
    "default_schema",
    "did_you_mean",
    "is_valid_name",
    "maybe_nan",
    "namespace_from_reports",
    "type_name",
]

Value: TypeAlias = bool | int | float | str | None
"""A namespace value; ``None`` means missing."""

_TYPES: tuple[type, ...] = (bool, int, float, str)

FUNCTIONS: tuple[str, ...] = (
    "abs", "min", "max", "missing", "present", "since", "held", "within", "latch",
)
"""The functions an expression may call (nothing else is callable)."""

_NAME_PART = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")


def is_valid_name(name: str) -> bool:
    """True when ``name`` is a dotted name an expression can spell (``a.b_c``, no ``_a``,
    no Python keyword, not ``true``/``false`` or a function name)."""
    parts = name.split(".")
    if not all(_NAME_PART.match(p) and not keyword.iskeyword(p) for p in parts):
        return False
    return not (len(parts) == 1 and name in {*FUNCTIONS, "true", "false", "True", "False"})


def type_name(kind: type) -> str:
    """``bool``, ``int``, ``float`` or ``str``."""
    return kind.__name__


@dataclass(frozen=True, slots=True)
class NameInfo:
    """What one name of the namespace is.

    Attributes
    ----------
    type : type
        ``bool``, ``int``, ``float`` or ``str``. ``int`` and ``float`` values compare and
        compute together (both are numbers).
    default : bool, int, float, str or None
        The value used when the cycle's namespace lacks the name (or holds ``None``, or a
        value of the wrong type). ``None``: the value is *missing* (see docs/rules.md).
    doc : str
        One line for the reference.
    group : {"localizer", "engine", "context"}
        Where the value comes from. A rule file's ``context:`` section may redeclare a
        ``context`` name (same type, new default) but no other.
    """

    type: type
    default: Value = None
    doc: str = ""
    group: str = "context"

    def __post_init__(self) -> None:
        if self.type not in _TYPES:
            raise ValueError(f"a rule name's type must be bool, int, float or str, "
                             f"got {self.type!r}")
        if self.group not in ("localizer", "engine", "context"):
            raise ValueError(f"unknown name group {self.group!r}")
        if self.default is not None and not _fits(self.default, self.type):
            raise ValueError(f"default {self.default!r} is not a {type_name(self.type)}")


def _fits(value: object, kind: type) -> bool:
    if kind is bool:
        return isinstance(value, bool)
    if kind in (int, float):
        return isinstance(value, int | float) and not isinstance(value, bool)
    return isinstance(value, str)


@dataclass(frozen=True)
class Schema:
    """Every name a rule file may read.

    Attributes
    ----------
    names : Mapping[str, NameInfo]
        Dotted name -> what it is.
    localizers : frozenset of str
        The localizer names (the prefixes of the localizer figures); ``use``, ``ignore``,
        ``merge`` and ``gates`` may name only these.
    """

    names: Mapping[str, NameInfo]
    localizers: frozenset[str] = field(default_factory=frozenset)

    def __contains__(self, name: object) -> bool:
        return name in self.names

    def __getitem__(self, name: str) -> NameInfo:
        return self.names[name]

    def with_names(self, extra: Mapping[str, NameInfo]) -> Schema:
        """A copy with ``extra`` added (replacing equal names)."""
        return Schema({**self.names, **extra}, self.localizers)

    @classmethod
    def from_types(cls, types: Mapping[str, type],
                   localizers: Iterable[str] | None = None) -> Schema:
        """A schema from a plain ``{dotted name: type}`` mapping, every default missing
        except ``<localizer>.valid`` (``false``).

        ``localizers`` defaults to the prefixes of the dotted names other than
        ``estimate``.
        """
        locs = (frozenset(localizers) if localizers is not None else
                frozenset(n.split(".")[0] for n in types if "." in n) - {"estimate"})
        names = {}
        for n, k in types.items():
            is_loc = n.split(".")[0] in locs and "." in n
            default: Value = False if (k is bool and is_loc and n.endswith(".valid")) else None
            group = ("localizer" if is_loc else "engine" if n in ENGINE_NAMES
                     else "context")
            names[n] = NameInfo(k, default, ENGINE_NAMES[n].doc if n in ENGINE_NAMES else "",
                                group)
        for loc in locs:
            for n, info in localizer_names(loc).items():
                names.setdefault(n, info)
        return cls(names, locs)


SchemaLike: TypeAlias = Schema | Mapping[str, type]
"""What the loader accepts as a schema: a :class:`Schema` or ``{name: type}``."""


_VALID_DOC = "the localizer reported a pose or a partial constraint this cycle"

_USUAL_DOC = ("the usual explained fraction of this localizer's points, learned by the "
              "engine on this log: a low percentile (EngineOptions.explained_percentile) "
              "of <localizer>.explained over the recent cycles in which its fix was applied "
              "while tracking; missing until enough were seen")


def localizer_names(loc: str) -> dict[str, NameInfo]:
    """The names the engine gives every localizer ``loc``, whatever its backend declares:
    ``<loc>.valid`` (bool, default false) and ``<loc>.explained_usual`` (float, missing
    until learned)."""
    return {f"{loc}.valid": NameInfo(bool, False, _VALID_DOC, "localizer"),
            f"{loc}.explained_usual": NameInfo(float, None, _USUAL_DOC, "localizer")}

def _engine(kind: type, default: Value, doc: str) -> NameInfo:
    return NameInfo(kind, default, doc, "engine")


ENGINE_NAMES: Mapping[str, NameInfo] = {
    "t": _engine(float, None, "time of the cycle, s"),
    "dt": _engine(float, None, "time since the previous cycle, s (0 on the first)"),
    "cycle": _engine(int, None, "0-based number of the cycle"),
    "mode": _engine(str, None, "strategy of the previous cycle: passive, active or hold"),
    "estimate.sigma_x_m": _engine(float, None, "standard deviation of x, m"),
    "estimate.sigma_y_m": _engine(float, None, "standard deviation of y, m"),
    "estimate.sigma_pos_m": _engine(
        float, None, "largest position standard deviation (square root of the largest "
        "eigenvalue of the x-y covariance), m"),
    "estimate.sigma_theta_deg": _engine(float, None, "standard deviation of the heading, "
                                        "degrees"),
    "estimate.lost": _engine(bool, False, "the engine considers the pose unknown"),
    "estimate.held_m": _engine(float, 0.0, "position part of the correction held back by a "
                               "hold (the estimate shown minus the engine's), m"),
    "estimate.held_deg": _engine(float, 0.0, "heading part of the correction held back by "
                                 "a hold, degrees"),
}
"""The engine's own figures, from the estimate before this cycle's corrections."""

STANDARD_CONTEXT: Mapping[str, NameInfo] = {
    "task": NameInfo(str, None, "what the robot is doing: e.g. kick_positioning, "
                     "penalty, attack, defend, idle"),
    "nearest_robot_m": NameInfo(float, None, "distance to the nearest other robot, m"),
    "nearest_robot_moving": NameInfo(bool, False, "the nearest other robot is moving"),
    "crash": NameInfo(bool, False, "the robot has collided with something"),
    "kick_restart": NameInfo(bool, False, "the game is restarting with a kick-off or "
                             "free kick: the robot may have been moved by hand"),
    "ball_distance_m": NameInfo(float, None, "distance to the ball, m"),
}
"""The documented context keys (from the log's ``context`` records), predeclared."""


def default_schema(
    localizers: Mapping[str, Mapping[str, type]] | None = None,
    context: Mapping[str, NameInfo] | None = None,
) -> Schema:
    """The schema of a running engine, built from its localizers' declared figures.

    Parameters
    ----------
    localizers : Mapping[str, Mapping[str, type]], optional
        ``{localizer name: {figure: type}}``, e.g. ``{"hough": {"lines": int, ...}}`` (the
        backends' ``QUALITY``). ``valid`` and ``explained_usual`` are added to each
        (:func:`localizer_names`). None: no localizer (the engine and context names only;
        :func:`fusion.policies.standard_figures` gives the built-in backends').
    context : Mapping[str, NameInfo], optional
        Context names; defaults to :data:`STANDARD_CONTEXT`.

    Returns
    -------
    Schema
        Localizer figures + :data:`ENGINE_NAMES` + context names.

    Raises
    ------
    ValueError
        When a name is not spellable in an expression, a type is not bool/int/float/str, or
        a localizer figure collides with an engine or context name.
    """
    names: dict[str, NameInfo] = {}
    locs = {loc: {fig: NameInfo(k) for fig, k in figs.items()}
            for loc, figs in (localizers or {}).items()}
    for loc, figs in locs.items():
        if "." in loc or not is_valid_name(loc) or loc == "estimate":
            raise ValueError(f"{loc!r} cannot be a localizer name in rules")
        names.update(localizer_names(loc))
        for fig, info in figs.items():
            full = f"{loc}.{fig}"
            if fig == "valid":
                if info.type is not bool:
                    raise ValueError(f"{full} must be bool")
                continue
            names[full] = NameInfo(info.type, info.default, info.doc, "localizer")
    for extra in (ENGINE_NAMES, STANDARD_CONTEXT if context is None else context):
        for n, info in extra.items():
            if n in names:
                raise ValueError(f"name {n!r} is defined twice")
            names[n] = info
    for n in names:
        if not is_valid_name(n):
            raise ValueError(f"{n!r} cannot be spelled in a rule expression")
    return Schema(names, frozenset(locs))


def did_you_mean(word: str, candidates: Iterable[str]) -> str:
    """`` (did you mean 'x'?)`` for the closest candidate, or an empty string."""
    best = difflib.get_close_matches(word, list(candidates), n=1, cutoff=0.6)
    return f" (did you mean '{best[0]}'?)" if best else ""


def namespace_from_reports(
    reports: Iterable[Report],
    engine: Mapping[str, Value],
    context: Mapping[str, Value],
) -> dict[str, Value]:
    """The per-cycle value mapping the interpreter reads, from the engine's data.

    Parameters
    ----------
    reports : iterable of Report
        This cycle's localizer reports. Each gives ``<source>.valid`` (``report.valid``) and
        ``<source>.<figure>`` for each item of ``report.quality``. A localizer without a
        report this cycle simply has no entries (its figures are missing, its ``valid`` is
        false by default).
    engine : Mapping
        The engine figures: ``t``, ``dt``, ``cycle``, ``mode``, ``estimate.*`` (see
        :data:`ENGINE_NAMES`); they win over context keys of the same name.
    context : Mapping
        The context values in force (each log ``context`` value holds until changed).

    Returns
    -------
    dict
        ``{dotted name: value}``; non-finite floats other than +-inf become ``None``.
    """
    out: dict[str, Value] = dict(context)
    for rep in reports:
        src = rep.source
        out[f"{src}.valid"] = rep.valid
        for k, v in rep.quality.items():
            out[f"{src}.{k}"] = v
        if rep.explained is not None:
            out[f"{src}.explained"] = rep.explained
    out.update(engine)
    if maybe_nan(list(out.values())):
        for k, v in out.items():
            if isinstance(v, float) and math.isnan(v):
                out[k] = None
    return out


def maybe_nan(values: list[Value]) -> bool:
    """False when no value is NaN, in one C loop (``v != v`` holds only for NaN among
    bool, int, float, str and None); True when one may be (the caller checks exactly)."""
    try:
        return any(map(ne, values, values))
    except (TypeError, ValueError):  # a value whose ``!=`` is not a bool (an array)
        return True
