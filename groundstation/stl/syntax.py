"""STL formulas: the abstract syntax, a Python builder API and the printer.

A formula is an immutable tree of the node classes below. Times in intervals are in
seconds; they become sample indices only when a :class:`~groundstation.stl.spec.Spec`
grounds the formula with a sample period.

Builder API (equivalent to the text syntax of :mod:`groundstation.stl.parser`)::

    from groundstation.stl.syntax import G, F, U, InSet, Compare, Distance, Forall
    phi = G(0, 6, ~InSet("x", "Unsafe")) & F(0, 6, InSet("x", "Goal"))

``str(phi)`` prints text that parses back to an equal formula.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Iterator, Mapping

Position = tuple[int, int] | None
"""(line, column) of a node in its source text, both 1-based; None when built in Python."""

COMPARISON_OPS = (">=", "<=", ">", "<")


class Formula:
    """Base class of every STL node. Supports ``&``, ``|``, ``~`` and ``>>`` (implies)."""

    def __and__(self, other: Formula) -> Formula:
        return And((self, other))

    def __or__(self, other: Formula) -> Formula:
        return Or((self, other))

    def __invert__(self) -> Formula:
        return Not(self)

    def __rshift__(self, other: Formula) -> Formula:
        return Implies(self, other)

    def children(self) -> tuple[Formula, ...]:
        return ()

    def walk(self) -> Iterator[Formula]:
        """Yield this node and all nodes below it, parents first."""
        yield self
        for child in self.children():
            yield from child.walk()

    def horizon(self) -> float:
        """Horizon in seconds: how far into the future the formula looks (dissertation §2.1)."""
        return 0.0

    def __str__(self) -> str:
        return to_text(self)


# --- constants and atoms ----------------------------------------------------------------


@dataclass(frozen=True, eq=True)
class Constant(Formula):
    """``true`` or ``false``; robustness +inf or -inf."""

    value: bool
    pos: Position = field(default=None, compare=False, repr=False)


TRUE = Constant(True)
FALSE = Constant(False)


@dataclass(frozen=True, eq=True)
class InSet(Formula):
    """``signal in SetName``: margin is the set's signed distance-like function (metres)."""

    signal: str
    set_name: str
    pos: Position = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, eq=True)
class Compare(Formula):
    """``signal.component OP value``, e.g. ``x.z >= 0.5``; margin ``x.z - 0.5`` (or reversed)."""

    signal: str
    component: str
    op: str
    value: float
    pos: Position = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        if self.op not in COMPARISON_OPS:
            raise ValueError(f"comparison operator must be one of {COMPARISON_OPS}, got {self.op!r}")


@dataclass(frozen=True, eq=True)
class Distance(Formula):
    """``dist(a, b) OP value``: Euclidean distance between two signals' positions (metres)."""

    a: str
    b: str
    op: str
    value: float
    pos: Position = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        if self.op not in COMPARISON_OPS:
            raise ValueError(f"comparison operator must be one of {COMPARISON_OPS}, got {self.op!r}")


# --- Boolean ----------------------------------------------------------------------------


@dataclass(frozen=True, eq=True)
class Not(Formula):
    arg: Formula
    pos: Position = field(default=None, compare=False, repr=False)

    def children(self) -> tuple[Formula, ...]:
        return (self.arg,)

    def horizon(self) -> float:
        return self.arg.horizon()


@dataclass(frozen=True, eq=True)
class And(Formula):
    """n-ary conjunction; ``And(())`` is true."""

    args: tuple[Formula, ...]
    pos: Position = field(default=None, compare=False, repr=False)

    def children(self) -> tuple[Formula, ...]:
        return self.args

    def horizon(self) -> float:
        return max((a.horizon() for a in self.args), default=0.0)


@dataclass(frozen=True, eq=True)
class Or(Formula):
    """n-ary disjunction; ``Or(())`` is false."""

    args: tuple[Formula, ...]
    pos: Position = field(default=None, compare=False, repr=False)

    def children(self) -> tuple[Formula, ...]:
        return self.args

    def horizon(self) -> float:
        return max((a.horizon() for a in self.args), default=0.0)


@dataclass(frozen=True, eq=True)
class Implies(Formula):
    """``left -> right``; robustness ``max(-left, right)``."""

    left: Formula
    right: Formula
    pos: Position = field(default=None, compare=False, repr=False)

    def children(self) -> tuple[Formula, ...]:
        return (self.left, self.right)

    def horizon(self) -> float:
        return max(self.left.horizon(), self.right.horizon())


# --- temporal ---------------------------------------------------------------------------


@dataclass(frozen=True, eq=True)
class _TimedUnary(Formula):
    """A unary temporal operator over the window [t+lo, t+hi] (seconds)."""

    lo: float
    hi: float
    arg: Formula
    pos: Position = field(default=None, compare=False, repr=False)

    def children(self) -> tuple[Formula, ...]:
        return (self.arg,)

    def horizon(self) -> float:
        return self.hi + self.arg.horizon()


@dataclass(frozen=True, eq=True)
class Always(_TimedUnary):
    """``G[lo,hi] arg``: arg holds at every time in [t+lo, t+hi] (seconds)."""


@dataclass(frozen=True, eq=True)
class Eventually(_TimedUnary):
    """``F[lo,hi] arg``: arg holds at some time in [t+lo, t+hi] (seconds)."""


@dataclass(frozen=True, eq=True)
class Until(Formula):
    """``left U[lo,hi] right``: right holds at some t' in t+[lo,hi], left on all of [t, t')."""

    lo: float
    hi: float
    left: Formula
    right: Formula
    pos: Position = field(default=None, compare=False, repr=False)

    def children(self) -> tuple[Formula, ...]:
        return (self.left, self.right)

    def horizon(self) -> float:
        return self.hi + max(self.left.horizon(), self.right.horizon())


# --- fleet quantifier -------------------------------------------------------------------


@dataclass(frozen=True, eq=True)
class Forall(Formula):
    """``forall d: body`` (every signal) or ``forall d, e: body`` (every unordered pair d != e)."""

    variables: tuple[str, ...]
    body: Formula
    pos: Position = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        if len(self.variables) not in (1, 2) or len(set(self.variables)) != len(self.variables):
            raise ValueError("forall takes one variable or two distinct variables")

    def children(self) -> tuple[Formula, ...]:
        return (self.body,)

    def horizon(self) -> float:
        return self.body.horizon()


# --- builder shorthands -----------------------------------------------------------------


def signals_of(f: Formula) -> set[str]:
    """Signal names that a formula mentions."""
    out: set[str] = set()
    for node in f.walk():
        if isinstance(node, (InSet, Compare)):
            out.add(node.signal)
        elif isinstance(node, Distance):
            out.update((node.a, node.b))
    return out


def sets_to_visit(f: Formula) -> list[str]:
    """Names of the sets that the formula asks its signals to be in (``x in S`` under an even
    number of negations, an implication's premise counting as one), in order of first mention."""
    return _sets_by_polarity(f)[0]


def sets_to_avoid(f: Formula) -> list[str]:
    """Names of the sets that the formula asks its signals to keep out of (``x in S`` under
    an odd number of negations), in order of first mention."""
    return _sets_by_polarity(f)[1]


def _sets_by_polarity(f: Formula) -> tuple[list[str], list[str]]:
    visit: list[str] = []
    avoid: list[str] = []

    def walk(node: Formula, positive: bool) -> None:
        if isinstance(node, InSet):
            names = visit if positive else avoid
            if node.set_name not in names:
                names.append(node.set_name)
        elif isinstance(node, Not):
            walk(node.arg, not positive)
        elif isinstance(node, Implies):
            walk(node.left, not positive)
            walk(node.right, positive)
        else:
            for child in node.children():
                walk(child, positive)

    walk(f, True)
    return visit, avoid


def top_conjuncts(f: Formula) -> list[Formula]:
    """The formula as a flat list of top-level conjuncts."""
    if isinstance(f, And):
        return [c for a in f.args for c in top_conjuncts(a)]
    return [f]


def rename_signals(f: Formula, mapping: Mapping[str, str]) -> Formula:
    """``f`` with every signal name s in ``mapping`` replaced by ``mapping[s]`` (a grounded
    formula: quantified variables are not told apart from signals)."""
    if isinstance(f, (InSet, Compare)):
        return replace(f, signal=mapping.get(f.signal, f.signal))
    if isinstance(f, Distance):
        return replace(f, a=mapping.get(f.a, f.a), b=mapping.get(f.b, f.b))
    changes = {}
    for fld in fields(f) if f.children() else ():
        value = getattr(f, fld.name)
        if isinstance(value, Formula):
            changes[fld.name] = rename_signals(value, mapping)
        elif isinstance(value, tuple) and value and isinstance(value[0], Formula):
            changes[fld.name] = tuple(rename_signals(a, mapping) for a in value)
    return replace(f, **changes) if changes else f


def signal_template(f: Formula) -> tuple[Formula, tuple[str, ...]]:
    """``f`` with its signals renamed ``#0``, ``#1``, ... in order of first appearance, and
    the names they stand for: two formulas alike but for their signals have one template."""
    names: list[str] = []
    for node in f.walk():
        for name in ((node.signal,) if isinstance(node, (InSet, Compare))
                     else (node.a, node.b) if isinstance(node, Distance) else ()):
            if name not in names:
                names.append(name)
    return rename_signals(f, {name: f"#{i}" for i, name in enumerate(names)}), tuple(names)


def is_temporal(f: Formula) -> bool:
    """Whether a temporal operator occurs in ``f``."""
    return any(isinstance(node, (_TimedUnary, Until)) for node in f.walk())


def G(lo: float, hi: float, arg: Formula) -> Always:
    return Always(float(lo), float(hi), arg)


def F(lo: float, hi: float, arg: Formula) -> Eventually:
    return Eventually(float(lo), float(hi), arg)


def U(lo: float, hi: float, left: Formula, right: Formula) -> Until:
    return Until(float(lo), float(hi), left, right)


# --- printer ----------------------------------------------------------------------------

# Binding strength, loosest first. The parser uses the same table.
PRECEDENCE = {"forall": 0, "->": 1, "|": 2, "&": 3, "U": 4, "unary": 5, "atom": 6}


def _num(x: float) -> str:
    return repr(float(x)) if x != int(x) else str(int(x))


def _level(f: Formula) -> int:
    if isinstance(f, Forall):
        return PRECEDENCE["forall"]
    if isinstance(f, Implies):
        return PRECEDENCE["->"]
    if isinstance(f, Or) and len(f.args) > 1:
        return PRECEDENCE["|"]
    if isinstance(f, And) and len(f.args) > 1:
        return PRECEDENCE["&"]
    if isinstance(f, Until):
        return PRECEDENCE["U"]
    if isinstance(f, (Not, Always, Eventually)):
        return PRECEDENCE["unary"]
    return PRECEDENCE["atom"]


def _wrap(f: Formula, min_level: int) -> str:
    text = to_text(f)
    # Atoms under a unary operator get parentheses too: "!(x in A)" reads better than "!x in A".
    atom_under_unary = min_level == PRECEDENCE["unary"] and isinstance(f, (InSet, Compare, Distance))
    return f"({text})" if _level(f) < min_level or atom_under_unary else text


def to_text(f: Formula) -> str:
    """Print ``f`` in the text syntax; ``parse(to_text(f)) == f``."""
    if isinstance(f, Constant):
        return "true" if f.value else "false"
    if isinstance(f, InSet):
        return f"{f.signal} in {f.set_name}"
    if isinstance(f, Compare):
        return f"{f.signal}.{f.component} {f.op} {_num(f.value)}"
    if isinstance(f, Distance):
        return f"dist({f.a}, {f.b}) {f.op} {_num(f.value)}"
    if isinstance(f, Not):
        return "!" + _wrap(f.arg, PRECEDENCE["unary"])
    if isinstance(f, (And, Or)):
        if not f.args:
            return "true" if isinstance(f, And) else "false"
        if len(f.args) == 1:
            return to_text(f.args[0])
        op, level = (" & ", PRECEDENCE["&"]) if isinstance(f, And) else (" | ", PRECEDENCE["|"])
        # Children of the same level are parenthesised so the n-ary structure survives parsing.
        return op.join(_wrap(a, level + 1) for a in f.args)
    if isinstance(f, Implies):
        return f"{_wrap(f.left, PRECEDENCE['->'] + 1)} -> {_wrap(f.right, PRECEDENCE['->'])}"
    if isinstance(f, Always):
        return f"G[{_num(f.lo)},{_num(f.hi)}] " + _wrap(f.arg, PRECEDENCE["unary"])
    if isinstance(f, Eventually):
        return f"F[{_num(f.lo)},{_num(f.hi)}] " + _wrap(f.arg, PRECEDENCE["unary"])
    if isinstance(f, Until):
        left = _wrap(f.left, PRECEDENCE["U"] + 1)
        right = _wrap(f.right, PRECEDENCE["U"] + 1)
        return f"{left} U[{_num(f.lo)},{_num(f.hi)}] {right}"
    if isinstance(f, Forall):
        return f"forall {', '.join(f.variables)}: {to_text(f.body)}"
    raise TypeError(f"not an STL formula node: {f!r}")
