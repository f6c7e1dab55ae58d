"""Random STL formulas and traces for property tests, plus a translator to rtamt's syntax.

The formulas are over one signal ``s`` with components ``a`` and ``b``, period 1 s, and use
every operator (Until and nested temporal operators included).
"""

from __future__ import annotations

import numpy as np

from groundstation.stl import (
    Always, And, Box, Compare, Eventually, Formula, Implies, InSet, Not, Or, Spec, Until,
)

SETS = {"B1": Box([-0.5, -0.5], [0.5, 0.5]), "B2": Box([0.0, -1.0], [1.0, 0.2])}
SIGNALS = {"s": ("a", "b")}


def random_formula(rng: np.random.Generator, depth: int = 3) -> Formula:
    if depth == 0 or rng.random() < 0.2:
        r = rng.random()
        if r < 0.4:
            comp = str(rng.choice(["a", "b"]))
            op = str(rng.choice([">=", "<=", ">", "<"]))
            return Compare("s", comp, op, round(float(rng.uniform(-1, 1)), 3))
        return InSet("s", str(rng.choice(list(SETS))))
    kind = rng.integers(0, 8)
    sub = lambda: random_formula(rng, depth - 1)  # noqa: E731
    lo = int(rng.integers(0, 3))
    hi = lo + int(rng.integers(0, 4))
    if kind == 0:
        return Not(sub())
    if kind == 1:
        return And(tuple(sub() for _ in range(int(rng.integers(2, 4)))))
    if kind == 2:
        return Or(tuple(sub() for _ in range(int(rng.integers(2, 4)))))
    if kind == 3:
        return Implies(sub(), sub())
    if kind == 4:
        return Always(float(lo), float(hi), sub())
    if kind == 5:
        return Eventually(float(lo), float(hi), sub())
    return Until(float(lo), float(hi), sub(), sub())


def random_trace(rng: np.random.Generator, T: int) -> np.ndarray:
    """A (T, 2) random walk in roughly [-1.5, 1.5]²."""
    return np.clip(np.cumsum(rng.normal(0, 0.4, size=(T, 2)), axis=0), -1.5, 1.5)


def spec_of(f: Formula) -> Spec:
    return Spec.build(f, signals=SIGNALS, sets=SETS, period=1.0)


def to_rtamt(f: Formula) -> str:
    """The same formula in rtamt's discrete-time STL syntax (signals ``a``, ``b``)."""
    if isinstance(f, Compare):
        return f"({f.component} {f.op} {f.value!r})"
    if isinstance(f, InSet):
        box = SETS[f.set_name]
        lo, hi = box.lo.tolist(), box.hi.tolist()
        parts = [f"(a >= {lo[0]!r})", f"(a <= {hi[0]!r})",
                 f"(b >= {lo[1]!r})", f"(b <= {hi[1]!r})"]
        return "(" + " and ".join(parts) + ")"
    if isinstance(f, Not):
        return f"(not {to_rtamt(f.arg)})"
    if isinstance(f, And):
        return "(" + " and ".join(to_rtamt(a) for a in f.args) + ")"
    if isinstance(f, Or):
        return "(" + " or ".join(to_rtamt(a) for a in f.args) + ")"
    if isinstance(f, Implies):
        return f"({to_rtamt(f.left)} implies {to_rtamt(f.right)})"
    if isinstance(f, Always):
        return f"(always[{int(f.lo)}:{int(f.hi)}] {to_rtamt(f.arg)})"
    if isinstance(f, Eventually):
        return f"(eventually[{int(f.lo)}:{int(f.hi)}] {to_rtamt(f.arg)})"
    if isinstance(f, Until):
        return f"({to_rtamt(f.left)} until[{int(f.lo)}:{int(f.hi)}] {to_rtamt(f.right)})"
    raise TypeError(f)
