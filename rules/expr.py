"""The condition language: Python expression syntax, a whitelist, compiled into closures.

User text is parsed with :func:`ast.parse` in ``mode="eval"`` and never given to ``eval`` or
``compile``. :func:`compile_expression` walks the tree, accepts only the node types listed
below, type-checks every operation against the :class:`~rules.schema.Schema`, and builds a
tree of small Python closures ``fn(v) -> value`` that read the cycle's values from a list
``v`` by slot number. Anything else (attribute access outside dotted names, calls of other
names, subscripts, lambdas, comprehensions, f-strings, ``:=``, ``**``...) is rejected when
the rule file is loaded, with the position of the offending piece.

Accepted syntax
---------------
* literals: numbers (``|x| <= 1e15``), strings (<= 200 characters), ``true``/``false``
  (also ``True``/``False``); lists of literals only on the right of ``in`` / ``not in``
  (<= 64 items);
* names: the schema's dotted names (``hough.valid``, ``estimate.sigma_pos_m``, ``task``);
* ``and``, ``or``, ``not``; ``==``, ``!=``, ``<``, ``<=``, ``>``, ``>=`` (chains too),
  ``in``, ``not in``; ``+``, ``-``, ``*``, ``/`` and unary ``-``, ``+``;
* calls of :data:`~rules.schema.FUNCTIONS` only: ``abs(x)``, ``min(a, b, ...)``,
  ``max(a, b, ...)``, ``missing(x)``, ``present(x)``, ``since(c)``, ``held(c, s)``,
  ``within(c, s)``, ``latch(on, off)``.

Types: ``bool``, ``number`` (int and float together) and ``str``. ``and``/``or``/``not`` and
conditions need bools (no truthiness of numbers); ordering needs numbers; ``==``/``!=`` need
two operands of one type; arithmetic needs numbers.

Missing values (see docs/rules.md): a name whose value is missing reads as ``None``;
arithmetic and ``abs``/``min``/``max`` with a missing operand give missing; division by
zero gives missing; every comparison and membership test with a missing operand is
``false``; where a bool is needed (``and``, ``or``, ``not``, a condition, a temporal
predicate's argument) missing counts as ``false``.

Bounds: text <= 1000 characters, <= 300 syntax nodes, nesting <= 40 levels: an expression
is a fixed tree of closures with no loop over data, so its evaluation time and memory are
bounded by its size.
"""

from __future__ import annotations

import ast
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal, TypeAlias

from rules.schema import FUNCTIONS, Schema, Value, did_you_mean

__all__ = [
    "MAX_DEPTH",
    "MAX_LENGTH",
    "MAX_NODES",
    "Compiled",
    "ExprError",
    "Kind",
    "Slots",
    "Temporal",
    "TruthFn",
    "compile_expression",
]

MAX_LENGTH = 1000
MAX_NODES = 300
MAX_DEPTH = 40
MAX_NUMBER = 1e15
MAX_STRING = 200
MAX_LIST = 64
MAX_DURATION = 1e6

Kind: TypeAlias = Literal["bool", "number", "str"]
Fn: TypeAlias = Callable[[list[Value]], Value]
TruthFn: TypeAlias = Callable[[list[Value]], bool]


class ExprError(Exception):
    """A problem in an expression, at a 0-based character ``offset`` into its text."""

    def __init__(self, offset: int, message: str) -> None:
        super().__init__(message)
        self.offset = offset
        self.message = message


@dataclass(frozen=True, slots=True)
class Temporal:
    """One temporal predicate instance of a rule set.

    Attributes
    ----------
    kind : {"since", "held", "within", "latch"}
    slot : int
        Where its value of the cycle is written in the value list.
    cond : callable
        Its (first) condition, ``v -> bool`` (missing counts as false).
    reset_cond : callable or None
        ``latch``'s second condition (the reset); None otherwise.
    duration : float
        Seconds for ``held`` and ``within``; 0 otherwise.
    label : str
        Its source text, as shown in traces, e.g. ``within(crash, 2.0)``.
    """

    kind: Literal["since", "held", "within", "latch"]
    slot: int
    cond: TruthFn
    reset_cond: TruthFn | None
    duration: float
    label: str


@dataclass
class Slots:
    """Slot numbers shared by every expression of one rule set.

    Names get a slot the first time they are read; each temporal predicate instance gets
    its own slot, allocated after those of the predicates nested inside it, so
    :attr:`temporals` is in the order they must be updated.
    """

    names: dict[str, int] = field(default_factory=dict)
    temporals: list[Temporal] = field(default_factory=list)
    size: int = 0

    def name(self, name: str) -> int:
        if name not in self.names:
            self.names[name] = self.size
            self.size += 1
        return self.names[name]

    def new(self) -> int:
        self.size += 1
        return self.size - 1


@dataclass(frozen=True, slots=True)
class Compiled:
    """A compiled expression.

    Attributes
    ----------
    text : str
        The source.
    kind : {"bool", "number", "str"}
    value : callable
        ``v -> value`` (``None`` = missing).
    truth : callable
        ``v -> bool``; for ``bool`` expressions, missing is false. Same as ``value`` for
        other kinds is meaningless: only use it when ``kind == "bool"``.
    reads : tuple of (str, int)
        ``(label, slot)`` of every name and temporal predicate read, in source order,
        without repeats: what a trace shows.
    constant : bool, float, str or None
        The value when the expression is a literal (``true``, ``3``); else None.
    """

    text: str
    kind: Kind
    value: Fn
    truth: TruthFn
    reads: tuple[tuple[str, int], ...]
    constant: Value = None


_OP_TEXT: dict[type, str] = {
    ast.Pow: "**", ast.Mod: "%", ast.FloorDiv: "//", ast.MatMult: "@",
    ast.LShift: "<<", ast.RShift: ">>", ast.BitOr: "|", ast.BitXor: "^", ast.BitAnd: "&",
    ast.Invert: "~",
}

_FORBIDDEN: dict[type, str] = {
    ast.Lambda: "lambda is not allowed",
    ast.ListComp: "comprehensions are not allowed",
    ast.SetComp: "comprehensions are not allowed",
    ast.DictComp: "comprehensions are not allowed",
    ast.GeneratorExp: "comprehensions are not allowed",
    ast.JoinedStr: "f-strings are not allowed",
    ast.FormattedValue: "f-strings are not allowed",
    ast.NamedExpr: "':=' is not allowed",
    ast.Starred: "'*' unpacking is not allowed",
    ast.Subscript: "subscripts ('x[...]') are not allowed",
    ast.Slice: "subscripts ('x[...]') are not allowed",
    ast.IfExp: "'a if c else b' is not allowed: write two rules",
    ast.Dict: "dictionaries are not allowed",
    ast.Set: "a set is allowed only on the right of 'in'",
    ast.List: "a list is allowed only on the right of 'in'",
    ast.Tuple: "a tuple is allowed only on the right of 'in'",
    ast.Await: "'await' is not allowed",
    ast.Yield: "'yield' is not allowed",
    ast.YieldFrom: "'yield' is not allowed",
}

_CMP: dict[type, tuple[str, Callable[[object, object], bool]]] = {
    ast.Eq: ("==", lambda a, b: a == b),
    ast.NotEq: ("!=", lambda a, b: a != b),
    ast.Lt: ("<", lambda a, b: a < b),  # type: ignore[operator]
    ast.LtE: ("<=", lambda a, b: a <= b),  # type: ignore[operator]
    ast.Gt: (">", lambda a, b: a > b),  # type: ignore[operator]
    ast.GtE: (">=", lambda a, b: a >= b),  # type: ignore[operator]
}


def _kind_text(kind: Kind) -> str:
    return {"bool": "a bool", "number": "a number", "str": "a string"}[kind]


def _const_kind(value: object) -> Kind | None:
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int | float):
        return "number"
    if isinstance(value, str):
        return "str"
    return None


def _depth(tree: ast.AST) -> int:
    """Nesting depth of ``tree``, without recursion."""
    deepest = 0
    stack: list[tuple[ast.AST, int]] = [(tree, 1)]
    while stack:
        node, d = stack.pop()
        deepest = max(deepest, d)
        stack.extend((child, d + 1) for child in ast.iter_child_nodes(node))
    return deepest


class _Compiler:
    def __init__(self, text: str, schema: Schema, slots: Slots) -> None:
        self.text = text
        self.schema = schema
        self.slots = slots
        self.reads: dict[str, int] = {}
        self.slot_of: dict[Fn, int] = {}  # closures that only read a slot
        self._line_starts = [0]
        for i, ch in enumerate(text):
            if ch == "\n":
                self._line_starts.append(i + 1)
        self._bytes_lines = [ln.encode("utf-8") for ln in text.split("\n")]

    # -- positions -------------------------------------------------------------------
    def offset(self, node: ast.AST) -> int:
        line = getattr(node, "lineno", 1) - 1
        col_b = getattr(node, "col_offset", 0)
        raw = self._bytes_lines[line][:col_b] if line < len(self._bytes_lines) else b""
        return self._line_starts[min(line, len(self._line_starts) - 1)] + len(
            raw.decode("utf-8", errors="ignore"))

    def error(self, node: ast.AST, message: str) -> ExprError:
        return ExprError(self.offset(node), message)

    def source(self, node: ast.AST) -> str:
        seg = ast.get_source_segment(self.text, node) or ast.unparse(node)
        return " ".join(seg.split())

    # -- entry -----------------------------------------------------------------------
    def compile(self, node: ast.AST) -> tuple[Kind, Fn, Value, bool]:
        """``(kind, value fn, constant, is_constant)`` of ``node``."""
        handlers: dict[type, Callable[[Any], tuple[Kind, Fn, Value, bool]]] = {
            ast.Constant: self._constant, ast.Name: self._name,
            ast.Attribute: self._attribute, ast.BoolOp: self._boolop,
            ast.UnaryOp: self._unaryop, ast.BinOp: self._binop,
            ast.Compare: self._compare, ast.Call: self._call,
        }
        method = handlers.get(type(node))
        if method is None:
            msg = _FORBIDDEN.get(type(node))
            if msg is None:
                msg = f"{type(node).__name__} is not allowed in a rule expression"
            raise self.error(node, msg)
        result: tuple[Kind, Fn, Value, bool] = method(node)
        return result

    def truth(self, node: ast.AST, what: str) -> TruthFn:
        """Compile ``node`` as a condition: it must be a bool; missing counts as false."""
        kind, fn, const, is_const = self.compile(node)
        if kind != "bool":
            raise self.error(node, f"{what} needs true/false, got {_kind_text(kind)}")
        return _as_truth(node, fn, const, is_const, self.slot_of.get(fn))

    def number(self, node: ast.AST, what: str) -> Fn:
        kind, fn, _, _ = self.compile(node)
        if kind != "number":
            raise self.error(node, f"{what} needs a number, got {_kind_text(kind)}")
        return fn

    # -- leaves ----------------------------------------------------------------------
    def _constant(self, node: ast.Constant) -> tuple[Kind, Fn, Value, bool]:
        value = node.value
        kind = _const_kind(value)
        if kind is None:
            raise self.error(node, f"the literal {self.source(node)} is not allowed "
                             "(only numbers, strings, true and false)")
        if kind == "number":
            assert isinstance(value, int | float)
            if not math.isfinite(value) or abs(value) > MAX_NUMBER:
                raise self.error(node, f"number too large (at most {MAX_NUMBER:g})")
        if kind == "str":
            assert isinstance(value, str)
            if len(value) > MAX_STRING:
                raise self.error(node, f"string too long ({len(value)} characters; at "
                                 f"most {MAX_STRING})")
        v: Value = value  # type: ignore[assignment]
        return kind, (lambda _v: v), v, True

    def _name(self, node: ast.Name) -> tuple[Kind, Fn, Value, bool]:
        name = node.id
        if name in ("true", "True"):
            return "bool", (lambda _v: True), True, True
        if name in ("false", "False"):
            return "bool", (lambda _v: False), False, True
        return self._read(node, name)

    def _attribute(self, node: ast.Attribute) -> tuple[Kind, Fn, Value, bool]:
        parts: list[str] = []
        cur: ast.expr = node
        while isinstance(cur, ast.Attribute):
            parts.append(cur.attr)
            cur = cur.value
        if not isinstance(cur, ast.Name):
            raise self.error(node, "attribute access is allowed only in dotted names "
                             "such as hough.valid")
        parts.append(cur.id)
        return self._read(node, ".".join(reversed(parts)))

    def _read(self, node: ast.AST, name: str) -> tuple[Kind, Fn, Value, bool]:
        if any(p.startswith("_") for p in name.split(".")):
            raise self.error(node, f"names starting with '_' are not allowed: '{name}'")
        if name in FUNCTIONS:
            raise self.error(node, f"'{name}' is a function: call it, e.g. {name}(...)")
        info = self.schema.names.get(name)
        if info is None:
            hint = did_you_mean(name, self.schema.names)
            raise self.error(node, f"unknown name '{name}'{hint}")
        slot = self.slots.name(name)
        self.reads.setdefault(name, slot)
        kind: Kind = ("bool" if info.type is bool else "str" if info.type is str
                      else "number")
        i = slot

        def read(v: list[Value]) -> Value:
            return v[i]
        self.slot_of[read] = i
        return kind, read, None, False

    # -- operators -------------------------------------------------------------------
    def _boolop(self, node: ast.BoolOp) -> tuple[Kind, Fn, Value, bool]:
        word = "and" if isinstance(node.op, ast.And) else "or"
        fns = [self.truth(n, f"'{word}'") for n in node.values]
        pair = _both if word == "and" else _either
        f = fns[-1]
        for g in reversed(fns[:-1]):  # a and (b and c): the same short circuit as Python's
            f = pair(g, f)
        return "bool", f, None, False

    def _unaryop(self, node: ast.UnaryOp) -> tuple[Kind, Fn, Value, bool]:
        if isinstance(node.op, ast.Not):
            f = self.truth(node.operand, "'not'")
            return "bool", (lambda v: not f(v)), None, False
        if isinstance(node.op, ast.USub | ast.UAdd):
            sign = "-" if isinstance(node.op, ast.USub) else "+"
            kind, g, const, is_const = self.compile(node.operand)
            if kind != "number":
                raise self.error(node, f"unary '{sign}' needs a number, got "
                                 f"{_kind_text(kind)}")
            if is_const:
                assert isinstance(const, int | float)
                c: Value = -const if sign == "-" else const
                return "number", (lambda _v: c), c, True
            if sign == "+":
                return "number", g, None, False

            def neg(v: list[Value]) -> Value:
                x = g(v)
                return None if x is None else -x  # type: ignore[operator]
            return "number", neg, None, False
        raise self.error(node, f"operator '{_OP_TEXT.get(type(node.op), '?')}' is not "
                         "allowed")

    def _binop(self, node: ast.BinOp) -> tuple[Kind, Fn, Value, bool]:
        op = type(node.op)
        if op is ast.Pow:
            raise self.error(node, "'**' is not allowed: write the product out "
                             "(x * x)")
        symbols = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/"}
        if op not in symbols:
            raise self.error(node, f"operator '{_OP_TEXT.get(op, '?')}' is not allowed")
        sym = symbols[op]
        ka, a, _, _ = self.compile(node.left)
        kb, b, _, _ = self.compile(node.right)
        for k, n in ((ka, node.left), (kb, node.right)):
            if k != "number":
                raise self.error(n, f"'{sym}' needs numbers, got {_kind_text(k)}")

        if op is ast.Add:
            def fn(v: list[Value]) -> Value:
                x = a(v)
                y = b(v)
                return None if x is None or y is None else x + y  # type: ignore[operator]
        elif op is ast.Sub:
            def fn(v: list[Value]) -> Value:
                x = a(v)
                y = b(v)
                return None if x is None or y is None else x - y  # type: ignore[operator]
        elif op is ast.Mult:
            def fn(v: list[Value]) -> Value:
                x = a(v)
                y = b(v)
                return None if x is None or y is None else x * y  # type: ignore[operator]
        else:
            def fn(v: list[Value]) -> Value:
                x = a(v)
                y = b(v)
                if x is None or y is None or y == 0:
                    return None
                return x / y  # type: ignore[operator]
        return "number", fn, None, False

    def _compare(self, node: ast.Compare) -> tuple[Kind, Fn, Value, bool]:
        lk, lf, _, _ = self.compile(node.left)
        tests: list[TruthFn] = []
        if len(node.ops) > 1 and any(isinstance(o, ast.In | ast.NotIn) for o in node.ops):
            raise self.error(node, "'in' cannot be chained with other comparisons: "
                             "join them with 'and'")
        # Python semantics: a < b < c is (a < b) and (b < c), b evaluated once; here
        # operands are side-effect free, so evaluating b twice is equivalent.
        for op, right_node in zip(node.ops, node.comparators, strict=True):
            if isinstance(op, ast.In | ast.NotIn):
                tests.append(self._membership(op, lk, lf, right_node))
                continue
            if isinstance(op, ast.Is | ast.IsNot):
                raise self.error(node, "'is' is not allowed: use == or != (and "
                                 "missing(x) for a missing value)")
            sym, fn = _CMP[type(op)]
            rk, rf, rconst, ris_const = self.compile(right_node)
            if lk != rk:
                raise self.error(node, f"cannot compare {_kind_text(lk)} with "
                                 f"{_kind_text(rk)} using '{sym}'")
            if lk != "number" and sym not in ("==", "!="):
                raise self.error(node, f"'{sym}' needs numbers, got {_kind_text(lk)}")
            tests.append(_comparison(sym, fn, lf, rf, rconst, ris_const,
                                     self.slot_of.get(lf)))
            lk, lf = rk, rf
        if len(tests) == 1:
            return "bool", tests[0], None, False
        all_tests = tuple(tests)

        def chain(v: list[Value]) -> Value:
            return all(t(v) for t in all_tests)
        return "bool", chain, None, False

    def _membership(self, op: ast.cmpop, lk: Kind, lf: Fn, right: ast.AST) -> TruthFn:
        word = "in" if isinstance(op, ast.In) else "not in"
        if not isinstance(right, ast.List | ast.Tuple | ast.Set):
            raise self.error(right, f"'{word}' needs a list literal on its right, e.g. "
                             "task in ['kick_positioning', 'penalty']")
        if len(right.elts) > MAX_LIST:
            raise self.error(right, f"list too long ({len(right.elts)} items; at most "
                             f"{MAX_LIST})")
        items: list[Value] = []
        for elt in right.elts:
            if isinstance(elt, ast.UnaryOp) and isinstance(elt.op, ast.USub):
                ek, _, const, is_const = self._unaryop(elt)
            elif isinstance(elt, ast.Constant):
                ek, _, const, is_const = self._constant(elt)
            else:
                raise self.error(elt, f"the list of '{word}' may hold only literals")
            if not is_const:  # pragma: no cover - unary minus of a name is not a literal
                raise self.error(elt, f"the list of '{word}' may hold only literals")
            if ek != lk:
                raise self.error(elt, f"'{word}' compares {_kind_text(lk)} with "
                                 f"{_kind_text(ek)}")
            items.append(const)
        members = frozenset(items)
        slot = self.slot_of.get(lf)
        if slot is not None:
            i = slot
            if word == "in":
                return lambda v: (x := v[i]) is not None and x in members
            return lambda v: (x := v[i]) is not None and x not in members
        if word == "in":
            return lambda v: (x := lf(v)) is not None and x in members
        return lambda v: (x := lf(v)) is not None and x not in members

    # -- calls -----------------------------------------------------------------------
    def _call(self, node: ast.Call) -> tuple[Kind, Fn, Value, bool]:
        func = node.func
        if not isinstance(func, ast.Name):
            if isinstance(func, ast.Attribute):
                raise self.error(node, "only abs, min, max, missing, present, since, "
                                 "held, within and latch can be called")
            raise self.error(node, "only abs, min, max, missing, present, since, held, "
                             "within and latch can be called")
        name = func.id
        if name not in FUNCTIONS:
            if name.startswith("_"):
                raise self.error(func, f"names starting with '_' are not allowed: "
                                 f"'{name}'")
            hint = did_you_mean(name, FUNCTIONS)
            raise self.error(func, f"'{name}' is not a function{hint}; the functions are "
                             + ", ".join(FUNCTIONS))
        if node.keywords:
            raise self.error(node, f"{name}() takes no keyword arguments")
        for a in node.args:
            if isinstance(a, ast.Starred):
                raise self.error(a, "'*' unpacking is not allowed")
        args = node.args
        arity = {"abs": (1, 1), "min": (2, 8), "max": (2, 8), "missing": (1, 1),
                 "present": (1, 1), "since": (1, 1), "held": (2, 2), "within": (2, 2),
                 "latch": (2, 2)}[name]
        if not arity[0] <= len(args) <= arity[1]:
            want = (f"{arity[0]}" if arity[0] == arity[1] else
                    f"{arity[0]} to {arity[1]}")
            plural = "" if want == "1" else "s"
            raise self.error(node, f"{name}() takes {want} argument{plural}, got "
                             f"{len(args)}")
        if name == "abs":
            g = self.number(args[0], "abs()")

            def f_abs(v: list[Value]) -> Value:
                x = g(v)
                return None if x is None else abs(x)  # type: ignore[arg-type]
            return "number", f_abs, None, False
        if name in ("min", "max"):
            fns = tuple(self.number(a, f"{name}()") for a in args)
            pick = min if name == "min" else max

            def f_minmax(v: list[Value]) -> Value:
                xs = [f(v) for f in fns]
                if None in xs:
                    return None
                return pick(xs)  # type: ignore[type-var]
            return "number", f_minmax, None, False
        if name in ("missing", "present"):
            _, g, _, _ = self.compile(args[0])
            if name == "missing":
                return "bool", (lambda v: g(v) is None), None, False
            return "bool", (lambda v: g(v) is not None), None, False
        return self._temporal(node, name, args)

    def _temporal(self, node: ast.Call, name: str,
                  args: list[ast.expr]) -> tuple[Kind, Fn, Value, bool]:
        cond = self.truth(args[0], f"{name}()")
        reset: TruthFn | None = None
        duration = 0.0
        if name == "latch":
            reset = self.truth(args[1], "latch()")
        elif name in ("held", "within"):
            d = args[1]
            kind, _, const, is_const = self.compile(d)
            if not is_const or kind != "number":
                raise self.error(d, f"{name}()'s duration must be a number of seconds "
                                 "written out, e.g. 2.0")
            assert isinstance(const, int | float)
            if not 0 <= const <= MAX_DURATION:
                raise self.error(d, f"{name}()'s duration must be between 0 and "
                                 f"{MAX_DURATION:g} s")
            duration = float(const)
        slot = self.slots.new()
        label = self.source(node)
        self.slots.temporals.append(
            Temporal(name, slot, cond, reset, duration, label))  # type: ignore[arg-type]
        self.reads.setdefault(label, slot)
        kind_out: Kind = "number" if name == "since" else "bool"

        def read(v: list[Value]) -> Value:
            return v[slot]
        self.slot_of[read] = slot
        return kind_out, read, None, False


def _both(a: TruthFn, b: TruthFn) -> TruthFn:
    """``a and b`` (``b`` is not evaluated when ``a`` is false)."""
    return lambda v: a(v) and b(v)


def _either(a: TruthFn, b: TruthFn) -> TruthFn:
    """``a or b`` (``b`` is not evaluated when ``a`` is true)."""
    return lambda v: a(v) or b(v)


def _as_truth(node: ast.AST, fn: Fn, const: Value, is_const: bool,
              slot: int | None = None) -> TruthFn:
    """A condition from a bool expression: ``True`` only when the value is ``True``."""
    if is_const:
        c = bool(const)
        return lambda _v: c
    if slot is not None:
        i = slot
        return lambda v: v[i] is True
    if isinstance(node, ast.Compare | ast.BoolOp) or (
            isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Not)):
        return fn  # type: ignore[return-value]  # already returns a bool
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in (
            "missing", "present", "held", "within", "latch"):
        return fn  # type: ignore[return-value]
    return lambda v: fn(v) is True


def _comparison(sym: str, op: Callable[[object, object], bool], lf: Fn, rf: Fn,
                rconst: Value, ris_const: bool, lslot: int | None) -> TruthFn:
    """``left sym right`` with missing = false, specialized for a literal on the right
    (and a name on the left: ``lslot``)."""
    if ris_const and lslot is not None:
        c = rconst
        i = lslot
        if sym == "<":
            return lambda v: (x := v[i]) is not None and x < c  # type: ignore[operator]
        if sym == "<=":
            return lambda v: (x := v[i]) is not None and x <= c  # type: ignore[operator]
        if sym == ">":
            return lambda v: (x := v[i]) is not None and x > c  # type: ignore[operator]
        if sym == ">=":
            return lambda v: (x := v[i]) is not None and x >= c  # type: ignore[operator]
        if sym == "==":
            return lambda v: (x := v[i]) is not None and x == c
        return lambda v: (x := v[i]) is not None and x != c
    if ris_const:
        c = rconst
        if sym == "<":
            return lambda v: (x := lf(v)) is not None and x < c  # type: ignore[operator]
        if sym == "<=":
            return lambda v: (x := lf(v)) is not None and x <= c  # type: ignore[operator]
        if sym == ">":
            return lambda v: (x := lf(v)) is not None and x > c  # type: ignore[operator]
        if sym == ">=":
            return lambda v: (x := lf(v)) is not None and x >= c  # type: ignore[operator]
        if sym == "==":
            return lambda v: (x := lf(v)) is not None and x == c
        return lambda v: (x := lf(v)) is not None and x != c

    def cmp(v: list[Value]) -> bool:
        x = lf(v)
        if x is None:
            return False
        y = rf(v)
        return y is not None and op(x, y)
    return cmp


def compile_expression(text: str, schema: Schema, slots: Slots) -> Compiled:
    """Parse, check and compile one expression.

    Parameters
    ----------
    text : str
        The expression (newlines count as spaces).
    schema : Schema
        The names it may read.
    slots : Slots
        The rule set's slot table; updated with the names and temporal predicates read.

    Returns
    -------
    Compiled

    Raises
    ------
    ExprError
        With the 0-based character offset of the problem in ``text`` and a message.
    """
    if len(text) > MAX_LENGTH:
        raise ExprError(0, f"expression too long ({len(text)} characters; at most "
                        f"{MAX_LENGTH})")
    if not text.strip():
        raise ExprError(0, "empty expression")
    flat = text.replace("\r", " ").replace("\n", " ").replace("\t", " ")
    lead = len(flat) - len(flat.lstrip())
    body = flat[lead:].rstrip()
    try:
        tree = ast.parse(body, mode="eval")
    except SyntaxError as exc:
        msg = exc.msg
        if msg.startswith("invalid syntax. "):
            msg = msg[len("invalid syntax. "):]
        if not exc.offset:  # the parser ran out of input
            off = len(body)
            if msg == "invalid syntax":
                msg = "the expression ends too early"
        else:
            off = min(exc.offset - 1, len(body))
        raise ExprError(lead + off, f"syntax error: {msg}") from None
    except (RecursionError, MemoryError, ValueError):
        raise ExprError(0, "expression too complex") from None
    nodes = sum(1 for _ in ast.walk(tree))
    if nodes > MAX_NODES:
        raise ExprError(0, f"expression too complex ({nodes} syntax nodes; at most "
                        f"{MAX_NODES})")
    if _depth(tree) > MAX_DEPTH:
        raise ExprError(0, f"expression nested too deeply (more than {MAX_DEPTH} levels)")
    comp = _Compiler(body, schema, slots)
    try:
        kind, fn, const, is_const = comp.compile(tree.body)
        truth = (_as_truth(tree.body, fn, const, is_const, comp.slot_of.get(fn))
                 if kind == "bool"
                 else (lambda _v: False))
    except ExprError as exc:
        exc.offset += lead
        raise
    return Compiled(text, kind, fn, truth, tuple(comp.reads.items()),
                    const if is_const else None)
