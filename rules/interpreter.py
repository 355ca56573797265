"""Run a :class:`~rules.loader.RuleSet` cycle by cycle: values in, :class:`Decision` out.

Usage (the engine)::

    from rules.interpreter import Interpreter
    from rules.schema import default_schema, namespace_from_reports

    schema = default_schema({name: backend.QUALITY for name, backend in running.items()})
    rules = Interpreter.from_file("configs/rules/robocup.yaml", schema, running.keys())
    for cycle in cycles:
        values = namespace_from_reports(reports, engine_figures, context)
        decision = rules.evaluate(cycle.t, values)
        ...
    rules.reset()          # before replaying another log

Each cycle, :meth:`Interpreter.evaluate`:

1. reads the value of every name the rule set uses from ``values`` (a flat
   ``{dotted name: value}`` mapping); a name absent, ``None``, NaN or of the wrong type
   takes its schema default (usually *missing*); wrong types are listed in
   :attr:`Decision.invalid`;
2. updates **every** temporal predicate of the file (``since``, ``held``, ``within``,
   ``latch``), innermost first, whether or not its rule is reached this cycle (so a rule
   after a ``stop`` or behind a false ``and`` still sees the right history);
3. evaluates the rules in file order; a rule fires when its ``when`` is true; a firing
   rule with ``stop: true`` ends the evaluation;
4. combines the consequents of the firing rules (docs/rules.md, "Conflict resolution"):
   strategy by precedence ``active`` > ``hold`` > ``passive`` (the defaults' strategy when
   no firing rule sets one); ``use`` and ``ignore`` accumulate, ``ignore`` wins; merge and
   gate settings cascade, later rules overriding earlier ones component by component;
5. returns a frozen :class:`~rules.decision.Decision` with the trace of the fired rules.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

import numpy as np

from fusion.types import Mode
from rules.decision import Decision, FiredRule, Gate, MergeSpec
from rules.expr import Compiled, Temporal, TruthFn
from rules.loader import GateLayer, MergeLayer, Rule, RuleSet, load_rules
from rules.schema import SchemaLike, Value

__all__ = ["PRECEDENCE", "Interpreter"]

PRECEDENCE: Mapping[Mode, int] = MappingProxyType(
    {Mode.PASSIVE: 0, Mode.HOLD: 1, Mode.ACTIVE: 2})
"""Strategy precedence among firing rules: the highest wins."""

_NUM, _BOOL, _STR = 0, 1, 2
_CACHE_MAX = 4096


@dataclass(frozen=True, slots=True)
class _GatePlan:
    max_m: float | Compiled | None
    max_deg: float | Compiled | None
    quality: Compiled | None
    confirmations: int


@dataclass(frozen=True, slots=True)
class _Layers:
    """Merge and gates: they depend only on which rules with merge/gates fired."""

    merge: Mapping[str, MergeSpec]
    gate_plans: tuple[tuple[str, _GatePlan], ...]
    gates: Mapping[str, Gate] | None  # when no gate field is an expression
    # when only ``min_quality`` fields are expressions: their conditions, and the gates
    # already built, by the conditions' values (a few bools: a small, bounded key space)
    qualities: tuple[TruthFn, ...] | None
    by_quality: dict[tuple[bool, ...], Mapping[str, Gate]]


def _cascade_merge(loc: str, layers: list[MergeLayer]) -> MergeSpec:
    m: dict[str, object] = {"x": "inverse_covariance", "y": "inverse_covariance",
                            "theta": "inverse_covariance", "factor": 0.5}
    for layer in layers:
        if layer.key is None or layer.key == loc:
            m.update(layer.methods)
            if layer.factor is not None:
                m["factor"] = layer.factor
    return MergeSpec(**m)  # type: ignore[arg-type]


def _cascade_gate(loc: str, layers: list[GateLayer]) -> _GatePlan:
    max_m: float | Compiled | None = None
    max_deg: float | Compiled | None = None
    quality: Compiled | None = None
    conf = 0
    for g in layers:
        if g.key is None or g.key == loc:
            max_m = g.max_correction_m if g.max_correction_m is not None else max_m
            max_deg = g.max_correction_deg if g.max_correction_deg is not None else max_deg
            quality = g.min_quality if g.min_quality is not None else quality
            conf = g.confirmations if g.confirmations is not None else conf
    return _GatePlan(max_m, max_deg, quality, conf)


def _updater(tp: Temporal, k: int, last: list[float | None], start: list[float | None],
             latched: list[bool]) -> Callable[[float, list[Value]], None]:
    """The per-cycle update of temporal predicate ``tp`` (state index ``k``)."""
    cond, slot, duration = tp.cond, tp.slot, tp.duration
    if tp.kind == "since":
        def since(t: float, v: list[Value]) -> None:
            if cond(v):
                last[k] = t
                v[slot] = 0.0
            else:
                lt = last[k]
                v[slot] = math.inf if lt is None else t - lt
        return since
    if tp.kind == "within":
        window = duration + 1e-9

        def within(t: float, v: list[Value]) -> None:
            if cond(v):
                last[k] = t
                v[slot] = True
            else:
                lt = last[k]
                v[slot] = lt is not None and t - lt <= window
        return within
    if tp.kind == "held":
        need = duration - 1e-9

        def held(t: float, v: list[Value]) -> None:
            if cond(v):
                st = start[k]
                if st is None:
                    start[k] = st = t
                v[slot] = t - st >= need
            else:
                start[k] = None
                v[slot] = False
        return held
    reset = tp.reset_cond
    assert reset is not None

    def latch(t: float, v: list[Value]) -> None:  # set wins over reset
        if cond(v):
            latched[k] = True
        elif reset(v):
            latched[k] = False
        v[slot] = latched[k]
    return latch


def _limit(x: float | Compiled | None, v: list[Value]) -> float | None:
    if x is None or isinstance(x, float):
        return x
    val = x.value(v)
    if val is None:
        return 0.0  # a limit that cannot be computed lets no correction through
    return max(float(val), 0.0)


def _gates(layers: _Layers, v: list[Value]) -> Mapping[str, Gate]:
    """Every localizer's gate this cycle, from ``layers``' plans and the values ``v``."""
    return MappingProxyType({
        loc: Gate(_limit(p.max_m, v), _limit(p.max_deg, v), p.confirmations,
                  True if p.quality is None else p.quality.truth(v))
        for loc, p in layers.gate_plans})


class Interpreter:
    """The stateful evaluator of one :class:`RuleSet`.

    Parameters
    ----------
    rules : RuleSet
        From :func:`rules.loader.load_rules`.

    Notes
    -----
    State (temporal predicates, the previous cycle's time and strategy, the cycle count) is
    kept here, per interpreter; :meth:`reset` clears it. The rule set itself is immutable.
    """

    def __init__(self, rules: RuleSet) -> None:
        self.rules = rules
        slots = rules.slots
        self._size = slots.size
        schema = rules.schema
        self._inputs: list[tuple[int, str, int, Value]] = []
        self._special: dict[str, int] = {}
        for name, slot in slots.names.items():
            info = schema.names[name]
            if name in ("t", "dt", "cycle", "mode"):
                self._special[name] = slot
            kind = _BOOL if info.type is bool else _STR if info.type is str else _NUM
            self._inputs.append((slot, name, kind, info.default))
        self._temporals = tuple(slots.temporals)
        self._table = tuple(
            (i, r.when.truth, r, bool(r.use or r.ignore), bool(r.merge or r.gates),
             -1 if r.strategy is None else PRECEDENCE[r.strategy])
            for i, r in enumerate(rules.rules))
        self._sets_cache: dict[tuple[int, ...], tuple[tuple[str, ...], tuple[str, ...]]] = {}
        self._layers_cache: dict[tuple[int, ...], _Layers] = {}
        self.reset()

    @classmethod
    def from_file(cls, path: str | Path, schema: SchemaLike | None = None,
                  localizers: Collection[str] | None = None) -> Interpreter:
        """Load, check and compile the rule file at ``path`` (see
        :func:`rules.loader.load_rules`) and make an interpreter for it.

        Raises
        ------
        InputError
            With every problem of the file.
        """
        return cls(load_rules(path, schema, localizers))

    def reset(self) -> None:
        """Forget all history: temporal predicates, previous time, mode and cycle count."""
        n = len(self._temporals)
        self._last_true: list[float | None] = [None] * n   # since / within
        self._run_start: list[float | None] = [None] * n   # held
        self._latched: list[bool] = [False] * n            # latch
        self._prev_t: float | None = None
        self._prev_mode: Mode = self.rules.strategy
        self._count = 0
        self._update = self._updaters()

    # ------------------------------------------------------------------ per cycle

    def _read(self, t: float, values: Mapping[str, Value]) -> tuple[list[Value], list[str]]:
        """The value list of the cycle (before the temporal predicates' update) and the
        names whose value was invalid (wrong type or NaN)."""
        v: list[Value] = [None] * self._size
        invalid: list[str] = []
        get = values.get
        for slot, name, kind, default in self._inputs:
            x = get(name)
            if x is None:
                v[slot] = default
                continue
            tx = type(x)
            if kind == _NUM:
                if tx is float:
                    if x != x:
                        invalid.append(name)
                        x = default
                elif tx is not int:
                    x = self._slow_number(x)
                    if x is None:
                        invalid.append(name)
                        x = default
            elif kind == _BOOL:
                if tx is not bool:
                    if isinstance(x, np.bool_):
                        x = bool(x)
                    else:
                        invalid.append(name)
                        x = default
            elif tx is not str:
                invalid.append(name)
                x = default
            v[slot] = x
        special = self._special
        if special:
            if "t" in special:
                v[special["t"]] = t
            if "dt" in special and get("dt") is None:
                v[special["dt"]] = 0.0 if self._prev_t is None else t - self._prev_t
            if "cycle" in special and get("cycle") is None:
                v[special["cycle"]] = self._count
            if "mode" in special and get("mode") is None:
                v[special["mode"]] = self._prev_mode.value
        return v, invalid

    @staticmethod
    def _slow_number(x: object) -> Value:
        if isinstance(x, bool | np.bool_) or not isinstance(x, numbers.Real):
            return None
        f = float(x)
        if f != f:
            return None
        return int(x) if isinstance(x, numbers.Integral) else f

    def _updaters(self) -> tuple[Callable[[float, list[Value]], None], ...]:
        """One closure per temporal predicate, in update order, bound to this
        interpreter's state lists (rebuilt by :meth:`reset`)."""
        out: list[Callable[[float, list[Value]], None]] = []
        last, start, latched = self._last_true, self._run_start, self._latched
        for k, tp in enumerate(self._temporals):
            out.append(_updater(tp, k, last, start, latched))
        return tuple(out)

    def _sets(self, key: tuple[int, ...]) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """``(use, ignore)`` when the rules ``key`` (indices) with use/ignore fired."""
        rs = self.rules
        use = set(rs.use)
        ignore = set(rs.ignore)
        for i in key:
            use |= rs.rules[i].use
            ignore |= rs.rules[i].ignore
        out = (tuple(sorted(use - ignore)), tuple(sorted(ignore)))
        if len(self._sets_cache) >= _CACHE_MAX:
            self._sets_cache.clear()
        self._sets_cache[key] = out
        return out

    def _layers(self, key: tuple[int, ...]) -> _Layers:
        """Merge and gate plans when the rules ``key`` (indices) with merge/gates fired."""
        rs = self.rules
        merge_layers = list(rs.merge)
        gate_layers = list(rs.gates)
        for i in key:
            merge_layers.extend(rs.rules[i].merge)
            gate_layers.extend(rs.rules[i].gates)
        merge = MappingProxyType({loc: _cascade_merge(loc, merge_layers)
                                  for loc in rs.localizers})
        plans = tuple((loc, _cascade_gate(loc, gate_layers)) for loc in rs.localizers)
        static: Mapping[str, Gate] | None = None
        qualities: tuple[TruthFn, ...] | None = None
        if all(isinstance(p.max_m, float | None) and isinstance(p.max_deg, float | None)
               for _, p in plans):
            qualities = tuple(p.quality.truth for _, p in plans if p.quality is not None)
            if not qualities:
                static = MappingProxyType({
                    loc: Gate(p.max_m, p.max_deg, p.confirmations, True)  # type: ignore[arg-type]
                    for loc, p in plans})
        out = _Layers(merge, plans, static, qualities, {})
        if len(self._layers_cache) >= _CACHE_MAX:
            self._layers_cache.clear()
        self._layers_cache[key] = out
        return out

    def evaluate(self, t: float, values: Mapping[str, Value]) -> Decision:
        """Decide for the cycle at time ``t``.

        Parameters
        ----------
        t : float
            The cycle's time, seconds; finite, never smaller than the previous call's.
            It is also the value of the name ``t``.
        values : Mapping[str, value]
            The cycle's namespace, flat: ``{"hough.valid": True, "hough.lines": 4,
            "estimate.sigma_pos_m": 0.12, "task": "attack", ...}`` (see
            :func:`rules.schema.namespace_from_reports`). Absent names and ``None`` are
            missing. ``dt``, ``cycle`` and ``mode`` are filled in when absent (time since
            the previous call, number of calls since :meth:`reset`, this interpreter's
            previous strategy).

        Returns
        -------
        Decision

        Raises
        ------
        ValueError
            When ``t`` is not finite or goes back in time.
        """
        if not math.isfinite(t):
            raise ValueError(f"cycle time must be finite, got {t!r}")
        if self._prev_t is not None and t < self._prev_t:
            raise ValueError(f"cycle time went back from {self._prev_t!r} to {t!r}")
        v, invalid = self._read(t, values)
        for update in self._update:
            update(t, v)
        fired: list[Rule] = []
        sets_key: list[int] = []
        layers_key: list[int] = []
        stopped_by: str | None = None
        prec = -1
        strategy = self.rules.strategy
        displaced: tuple[float, float] | None = None
        for i, truth, rule, has_sets, has_layers, p in self._table:
            if truth(v):
                fired.append(rule)
                if rule.displaced is not None:
                    displaced = rule.displaced if displaced is None else (
                        max(displaced[0], rule.displaced[0]),
                        max(displaced[1], rule.displaced[1]))
                if has_sets:
                    sets_key.append(i)
                if has_layers:
                    layers_key.append(i)
                if p > prec:
                    prec = p
                    strategy = rule.strategy  # type: ignore[assignment]
                if rule.stop:
                    stopped_by = rule.name
                    break
        ks = tuple(sets_key)
        sets = self._sets_cache.get(ks)
        if sets is None:
            sets = self._sets(ks)
        kl = tuple(layers_key)
        layers = self._layers_cache.get(kl)
        if layers is None:
            layers = self._layers(kl)
        gates = layers.gates
        if gates is None:
            qualities = layers.qualities
            if qualities is None:  # a limit is an expression
                gates = _gates(layers, v)
            else:
                ok = tuple([q(v) for q in qualities])
                gates = layers.by_quality.get(ok)
                if gates is None:
                    gates = _gates(layers, v)
                    if len(layers.by_quality) >= _CACHE_MAX:
                        layers.by_quality.clear()
                    layers.by_quality[ok] = gates
        names: tuple[str, ...] = ()
        trace: tuple[FiredRule, ...] = ()
        if fired:
            names = tuple([r.name for r in fired])
            trace = tuple([FiredRule(r.name, {label: v[slot] for label, slot in r.when.reads})
                           for r in fired])
        self._prev_t = t
        self._prev_mode = strategy
        self._count += 1
        return Decision(t, strategy, sets[0], sets[1], layers.merge, gates, names,
                        stopped_by, trace, tuple(sorted(invalid)) if invalid else (),
                        displaced, self.rules.hold)
