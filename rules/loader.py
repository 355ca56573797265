"""Load and check rule files: YAML -> checked, compiled :class:`RuleSet`.

:func:`load_rules` reads a rule file through :mod:`fusion.yamlio`, validates its structure
(:mod:`rules.model`), then checks its meaning against a :class:`~rules.schema.Schema`:
every name an expression reads exists (with a did-you-mean suggestion), every operation
type-checks, ``use``/``ignore``/``merge``/``gates`` name known localizers, rule names are
unique, and no rule follows a rule that stops unconditionally. Every problem of the file is
reported at once, in line order, at ``file:line:col: key: message``; a problem inside an
expression points at its column inside the string where the YAML allows it.

:func:`check_rules` returns the problems instead of raising (for ``fusion check``).
The compiled :class:`RuleSet` is immutable; :class:`rules.interpreter.Interpreter` runs it.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ValidationError

from fusion.errors import InputError, Problem, format_key
from fusion.types import Mode
from fusion.yamlio import Located, load_yaml_text, read_text, validate
from rules.decision import DEFAULT_RELEASE, HoldRelease, MergeMethod
from rules.expr import Compiled, ExprError, Slots, compile_expression
from rules.model import (
    ContextModel,
    DefaultsModel,
    GateModel,
    MergeModel,
    RuleFileModel,
    RuleModel,
)
from rules.schema import (
    NameInfo,
    Schema,
    SchemaLike,
    default_schema,
    did_you_mean,
    is_valid_name,
    localizer_names,
)

__all__ = [
    "GateLayer",
    "MergeLayer",
    "Rule",
    "RuleSet",
    "check_rules",
    "check_rules_text",
    "load_rules",
    "load_rules_text",
]

KeyPath = tuple[str | int, ...]
_TYPES: dict[str, type] = {"bool": bool, "int": int, "float": float, "str": str}


@dataclass(frozen=True, slots=True)
class MergeLayer:
    """Merge settings of one source (the defaults or one rule), for one key.

    ``key`` is a localizer name or None (the source's ``default`` entry); ``methods`` the
    components it sets; ``factor`` the blend factor it sets, if any.
    """

    key: str | None
    methods: Mapping[str, MergeMethod]
    factor: float | None


@dataclass(frozen=True, slots=True)
class GateLayer:
    """Gate settings of one source (the defaults or one rule), for one key.

    ``key`` is a localizer name or None (``default``). A field left None is not set by
    this layer. ``max_correction_m``/``_deg`` are a number or a compiled number
    expression; ``min_quality`` a compiled condition.
    """

    key: str | None
    max_correction_m: float | Compiled | None = None
    max_correction_deg: float | Compiled | None = None
    min_quality: Compiled | None = None
    confirmations: int | None = None


@dataclass(frozen=True, slots=True)
class Rule:
    """One compiled rule.

    Attributes
    ----------
    name, description : str
    line : int
        1-based line of the rule in its file.
    when : Compiled
        The condition (kind ``bool``).
    strategy : Mode or None
        The strategy it asks for, if any.
    use, ignore : frozenset of str
        Localizers it adds to the usable set, and removes from it.
    merge : tuple of MergeLayer
        Its ``default`` entry first, then its per-localizer entries.
    gates : tuple of GateLayer
        Same order.
    stop : bool
        ``stop: true``: no later rule is evaluated when this one fires.
    displaced : tuple of float, or None
        ``(sigma_m, sigma_deg)``: how far the robot may have been moved when this rule
        puts the engine in active (``displaced:``), None when the rule does not say.
    """

    name: str
    description: str
    line: int
    when: Compiled
    strategy: Mode | None
    use: frozenset[str]
    ignore: frozenset[str]
    merge: tuple[MergeLayer, ...]
    gates: tuple[GateLayer, ...]
    stop: bool
    displaced: tuple[float, float] | None = None


@dataclass(frozen=True)
class RuleSet:
    """A checked, compiled rule file. Immutable: several interpreters may share it.

    Attributes
    ----------
    file, name, description : str
    schema : Schema
        The schema it was checked against, with the file's ``context:`` declarations.
    localizers : tuple of str
        Every localizer name (sorted); decisions carry a merge and a gate for each.
    strategy : Mode
        The default strategy (when no firing rule sets one).
    use, ignore : frozenset of str
        The default usable set (``all`` expanded) and the default ignored set.
    merge, gates : tuple
        The defaults' layers.
    rules : tuple of Rule
        In file order.
    slots : Slots
        Slot numbers of every name and temporal predicate the expressions read.
    hold : HoldRelease
        How the correction held back during a hold is applied once it ends (``hold:``).
    """

    file: str
    name: str
    description: str
    schema: Schema
    localizers: tuple[str, ...]
    strategy: Mode
    use: frozenset[str]
    ignore: frozenset[str]
    merge: tuple[MergeLayer, ...]
    gates: tuple[GateLayer, ...]
    rules: tuple[Rule, ...]
    slots: Slots = field(repr=False)
    hold: HoldRelease = DEFAULT_RELEASE

    @property
    def rule_names(self) -> tuple[str, ...]:
        """Names of the rules, in file order."""
        return tuple(r.name for r in self.rules)


# --------------------------------------------------------------------------- positions


@dataclass(frozen=True, slots=True)
class _ScalarMark:
    line: int  # 1-based line of the scalar's first character (quote or indicator)
    col: int
    style: str | None
    end_line: int
    indent: int  # block scalars: column (0-based) of the content


def _scalar_marks(doc: Located, text: str) -> dict[KeyPath, _ScalarMark]:
    """Where each scalar value starts, by key path (as :class:`Located` keys them), from
    the marks the loader recorded (the file is parsed once)."""
    lines: list[str] | None = None
    out: dict[KeyPath, _ScalarMark] = {}
    for path, m in doc.scalars.items():
        indent = 0
        if m.style in ("|", ">"):
            if lines is None:
                lines = text.splitlines()
            for ln in lines[m.line:]:
                if ln.strip():
                    indent = len(ln) - len(ln.lstrip(" "))
                    break
        out[path] = _ScalarMark(m.line, m.col, m.style, m.end_line, indent)
    return out


class _Checker:
    """Collects the problems of one file."""

    def __init__(self, doc: Located, text: str) -> None:
        self.doc = doc
        self.problems: list[Problem] = []
        self.scalars = _scalar_marks(doc, text)

    def add(self, path: KeyPath, message: str) -> None:
        self.problems.append(self.doc.problem(path, message))

    def add_expr(self, path: KeyPath, text: str, err: ExprError) -> None:
        line, col = self.doc.where(path)
        mark = self.scalars.get(path)
        if mark is not None:
            line, col = mark.line, mark.col
            if mark.style in (None, "'", '"') and mark.line == mark.end_line:
                col = mark.col + err.offset + (0 if mark.style is None else 1)
            elif mark.style == "|":
                before = text[:err.offset]
                line = mark.line + 1 + before.count("\n")
                col = mark.indent + 1 + len(before) - (before.rfind("\n") + 1)
        self.problems.append(Problem(self.doc.file, line, col, format_key(path),
                                     err.message))


def _try(model: type[BaseModel], data: Any) -> Any:
    """``model`` of ``data``, or None when invalid (the whole-file pass reports why)."""
    try:
        return model.model_validate(data)
    except ValidationError:
        return None


# --------------------------------------------------------------------------- loading


def _as_schema(schema: SchemaLike | None, localizers: Collection[str] | None) -> Schema:
    if schema is None:
        base = default_schema()
    elif isinstance(schema, Schema):
        base = schema
    else:
        base = Schema.from_types(schema, localizers)
    if localizers is None:
        return base
    extra = {n: info for loc in localizers for n, info in localizer_names(loc).items()
             if n not in base.names}
    return Schema({**base.names, **extra}, frozenset(localizers))


def _compile(chk: _Checker, path: KeyPath, text: str, schema: Schema, slots: Slots,
             want: Literal["bool", "number"]) -> Compiled | None:
    try:
        c = compile_expression(text, schema, slots)
    except ExprError as exc:
        chk.add_expr(path, text, exc)
        return None
    if c.kind != want:
        what = "a condition (true/false)" if want == "bool" else "a number"
        got = {"bool": "a bool", "number": "a number", "str": "a string"}[c.kind]
        chk.add_expr(path, text, ExprError(0, f"must be {what}, got {got}"))
        return None
    return c


def _check_localizer(chk: _Checker, path: KeyPath, name: str, locs: frozenset[str],
                     allow_default: bool) -> bool:
    if name in locs or (allow_default and name == "default"):
        return True
    choices = sorted(locs) + (["default"] if allow_default else [])
    hint = did_you_mean(name, choices)
    chk.add(path, f"unknown localizer '{name}'{hint}; known: {', '.join(choices)}")
    return False


def _known(chk: _Checker, path: KeyPath, names: Sequence[str],
           locs: frozenset[str]) -> frozenset[str]:
    """The localizers of a ``use`` or ``ignore`` list at ``path``; an unknown one is a
    problem, and left out."""
    return frozenset(u for j, u in enumerate(names)
                     if _check_localizer(chk, (*path, j), u, locs, False))


def _merge_layers(chk: _Checker, path: KeyPath, merge: Mapping[str, MergeModel],
                  locs: frozenset[str]) -> tuple[MergeLayer, ...]:
    layers: list[MergeLayer] = []
    for key in sorted(merge, key=lambda k: k != "default"):
        if _check_localizer(chk, (*path, key), key, locs, allow_default=True):
            m = merge[key]
            layers.append(MergeLayer(None if key == "default" else key,
                                     m.components(), m.factor))
    return tuple(layers)


def _gate_layers(chk: _Checker, path: KeyPath, gates: Mapping[str, GateModel],
                 locs: frozenset[str], schema: Schema, slots: Slots) -> tuple[GateLayer, ...]:
    layers: list[GateLayer] = []
    for key in sorted(gates, key=lambda k: k != "default"):
        gpath = (*path, key)
        if not _check_localizer(chk, gpath, key, locs, allow_default=True):
            continue
        g = gates[key]
        maxes: list[float | Compiled | None] = []
        for fname in ("max_correction_m", "max_correction_deg"):
            val = getattr(g, fname)
            if isinstance(val, str):
                maxes.append(_compile(chk, (*gpath, fname), val, schema, slots, "number"))
            else:
                maxes.append(None if val is None else float(val))
        quality: Compiled | None = None
        if isinstance(g.min_quality, str):
            quality = _compile(chk, (*gpath, "min_quality"), g.min_quality, schema, slots,
                               "bool")
        elif isinstance(g.min_quality, dict):
            quality = _thresholds(chk, (*gpath, "min_quality"), g.min_quality, schema,
                                  slots)
        layers.append(GateLayer(None if key == "default" else key, maxes[0], maxes[1],
                                quality, g.confirmations))
    return tuple(layers)


def _thresholds(chk: _Checker, path: KeyPath, items: Mapping[str, float], schema: Schema,
                slots: Slots) -> Compiled | None:
    """``{name: minimum}`` -> the condition ``name >= minimum and ...``."""
    parts = []
    ok = True
    for name, minimum in items.items():
        c = _compile(chk, (*path, name), name, schema, slots, "number")
        if c is None:
            ok = False
        parts.append(f"{name} >= {minimum!r}")
    if not ok or not parts:
        if not parts:
            chk.add(path, "give at least one threshold")
        return None
    return compile_expression(" and ".join(parts), schema, slots)


def _context(chk: _Checker, data: Any, schema: Schema) -> Schema:
    if not isinstance(data, dict):
        return schema
    extra: dict[str, NameInfo] = {}
    for name, raw in data.items():
        path: KeyPath = ("context", str(name))
        decl = _try(ContextModel, raw)
        if decl is None:
            continue
        name = str(name)
        kind = _TYPES[decl.type]
        if not is_valid_name(name):
            chk.add(path, "not a name an expression can spell (letters, digits, '_', "
                    "dots between parts; no leading '_', no Python keyword)")
            continue
        old = schema.names.get(name)
        if old is not None and old.group != "context":
            chk.add(path, f"'{name}' is already an {old.group} name; choose another name")
            continue
        if old is not None and old.type is not kind and {old.type, kind} != {int, float}:
            chk.add(path, f"'{name}' is a standard context value of type "
                    f"{old.type.__name__}; cannot redeclare it as {decl.type}")
            continue
        default = float(decl.default) if (decl.type == "float"
                                          and decl.default is not None) else decl.default
        extra[name] = NameInfo(kind, default, decl.description or (old.doc if old else ""))
    return schema.with_names(extra)


def _rule(chk: _Checker, i: int, r: RuleModel, schema: Schema, slots: Slots,
          locs: frozenset[str]) -> Rule | None:
    path: KeyPath = ("rules", i)
    when = _compile(chk, (*path, "when"), r.when, schema, slots, "bool")
    then = r.then
    tp: KeyPath = (*path, "then")
    use = _known(chk, (*tp, "use"), then.use, locs)
    ignore = _known(chk, (*tp, "ignore"), then.ignore, locs)
    merge = _merge_layers(chk, (*tp, "merge"), then.merge, locs)
    gates = _gate_layers(chk, (*tp, "gates"), then.gates, locs, schema, slots)
    if when is None:
        return None
    displaced = (None if then.displaced is None
                 else (then.displaced.sigma_m, then.displaced.sigma_deg))
    return Rule(r.name, r.description, chk.doc.where(path)[0], when,
                None if then.strategy is None else Mode(then.strategy), use, ignore, merge,
                gates, then.stop, displaced)


def _build(doc: Located, text: str, schema: Schema) -> tuple[RuleSet | None, list[Problem]]:
    chk = _Checker(doc, text)
    whole: RuleFileModel | None = None
    try:
        whole = validate(doc, RuleFileModel)
    except InputError as exc:
        chk.problems.extend(exc.problems)
    data = doc.data
    if not isinstance(data, dict):
        return None, chk.problems
    locs = schema.localizers
    schema = _context(chk, data.get("context"), schema)
    slots = Slots()

    defaults = _try(DefaultsModel, data.get("defaults", {}))
    d_merge: tuple[MergeLayer, ...] = ()
    d_gates: tuple[GateLayer, ...] = ()
    d_use: frozenset[str] = locs
    d_ignore: frozenset[str] = frozenset()
    if defaults is not None:
        dp: KeyPath = ("defaults",)
        if defaults.use != "all":
            d_use = _known(chk, (*dp, "use"), defaults.use, locs)
        d_ignore = _known(chk, (*dp, "ignore"), defaults.ignore, locs)
        d_merge = _merge_layers(chk, (*dp, "merge"), defaults.merge, locs)
        d_gates = _gate_layers(chk, (*dp, "gates"), defaults.gates, locs, schema, slots)

    rules: list[Rule] = []
    raw_rules = data.get("rules")
    seen: dict[str, int] = {}
    stopper: tuple[str, int] | None = None
    if isinstance(raw_rules, list):
        for i, raw in enumerate(raw_rules):
            line = doc.where(("rules", i))[0]
            name = raw.get("name") if isinstance(raw, dict) else None
            if isinstance(name, str):
                if name in seen:
                    chk.add(("rules", i, "name"),
                            f"duplicate rule name '{name}' (first at line {seen[name]})")
                else:
                    seen[name] = line
                if stopper is not None:
                    chk.add(("rules", i, "name"),
                            f"rule '{name}' can never fire: rule '{stopper[0]}' (line "
                            f"{stopper[1]}) always fires and stops the evaluation")
            r = _try(RuleModel, raw)
            if r is None:
                continue
            compiled = _rule(chk, i, r, schema, slots, locs)
            if compiled is None:
                continue
            rules.append(compiled)
            if compiled.stop and compiled.when.constant is True and stopper is None:
                stopper = (r.name, line)

    problems = sorted(dict.fromkeys(chk.problems), key=lambda p: (p.line, p.col))
    if problems or whole is None or defaults is None:
        return None, problems
    rs = RuleSet(doc.file, whole.name, whole.description, schema, tuple(sorted(locs)),
                 Mode(defaults.strategy), d_use, d_ignore, d_merge, d_gates, tuple(rules),
                 slots, HoldRelease(whole.hold.release, whole.hold.rate_mps,
                                    whole.hold.rate_dps))
    return rs, []


def _read(path: str | Path) -> tuple[str, str]:
    return read_text(path), str(path)


def check_rules_text(text: str, file: str = "<rules>", schema: SchemaLike | None = None,
                     localizers: Collection[str] | None = None) -> list[Problem]:
    """Every problem of the rule file ``text`` (named ``file``), in line order.

    See :func:`load_rules_text` for the parameters. An empty list: the file is valid.
    """
    try:
        doc = load_yaml_text(text, file, scalar_marks=True)
    except InputError as exc:
        return list(exc.problems)
    _, problems = _build(doc, text, _as_schema(schema, localizers))
    return problems


def check_rules(path: str | Path, schema: SchemaLike | None = None,
                localizers: Collection[str] | None = None) -> list[Problem]:
    """Every problem of the rule file at ``path``, in line order (``fusion check RULES``).

    Parameters
    ----------
    path : str or Path
    schema : Schema or Mapping[str, type], optional
        The names rules may read; when None, :func:`rules.schema.default_schema`: the
        engine's and the context's names, no localizer
        (:func:`fusion.policies.standard_schema` has the built-in localizers').
    localizers : collection of str, optional
        The localizer names ``use``/``ignore``/``merge``/``gates`` may name; the schema's
        localizers when None.

    Returns
    -------
    list of Problem
        Empty when the file is valid. A missing or unreadable file is one problem.
    """
    try:
        text, name = _read(path)
    except InputError as exc:
        return list(exc.problems)
    return check_rules_text(text, name, schema, localizers)


def load_rules_text(text: str, file: str = "<rules>", schema: SchemaLike | None = None,
                    localizers: Collection[str] | None = None) -> RuleSet:
    """Check and compile the rule file ``text``, named ``file`` in messages.

    Parameters
    ----------
    text : str
        YAML text of a rule file (docs/rules.md).
    file : str
        Name for messages.
    schema : Schema or Mapping[str, type], optional
        The names the expressions may read; when None, :func:`rules.schema.default_schema`
        (the engine's and the context's names, no localizer). A plain ``{name: type}``
        mapping is turned into a :class:`Schema` by :meth:`Schema.from_types`.
    localizers : collection of str, optional
        The running localizers' names (the schema's when None). Each gets
        ``<name>.valid`` and ``<name>.explained_usual`` if the schema lacks them.

    Returns
    -------
    RuleSet

    Raises
    ------
    InputError
        With every problem of the file, in line order.
    """
    doc = load_yaml_text(text, file, scalar_marks=True)
    rs, problems = _build(doc, text, _as_schema(schema, localizers))
    if rs is None:
        raise InputError(problems or [Problem(file, 1, 1, "(document)", "invalid rule file")])
    return rs


def load_rules(path: str | Path, schema: SchemaLike | None = None,
               localizers: Collection[str] | None = None) -> RuleSet:
    """Check and compile the rule file at ``path``; see :func:`load_rules_text`.

    Raises
    ------
    InputError
        With every problem of the file (or: no such file, not UTF-8...).
    """
    text, name = _read(path)
    return load_rules_text(text, name, schema, localizers)
