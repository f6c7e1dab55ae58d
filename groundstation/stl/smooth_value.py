"""Smooth min/max trees with their approximation error bounds (dissertation §3.2).

A :class:`SmoothValue` is a node of the smooth robustness before it is turned into one
CasADi expression: an exact atom (an affine margin, say), or a smooth min/max of terms.
Nested minima (and nested maxima) are flattened into one log-sum-exp, and repeated terms
(the same sub-formula at the same time) are kept once, which only tightens the bound.

Bounds, with ρ the exact and ρ̃ the smooth value (k the LSE constant)::

    -lo <= ρ̃ - ρ <= hi                  one-sided, tracked exactly per operator
    |ρ̃ - ρ| <= delta                     Theorem 3.1 (Lemma 1 for n-ary ∧/∨)

For ``max̃_k`` of n terms: ``0 <= max̃ - max <= ln(n)/k``, so ``hi`` grows by ``ln(n)/k``;
for ``miñ_k``: ``lo`` grows by ``ln(n)/k``; negation swaps ``lo`` and ``hi``. The smooth
value certifies ρ > 0 when ``ρ̃ > hi`` (mode B of the Smooth Operator).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Iterable, Sequence


@dataclass(frozen=True, eq=False)
class SmoothValue:
    """One node: ``kind`` is 'atom', 'min' or 'max'.

    ``expr`` is a CasADi scalar for atoms. ``terms`` are the children of min/max. ``key``
    identifies the value (sub-formula, time) so repeated terms are merged. ``lo``/``hi``
    are the one-sided error bounds of the atom itself (e.g. a smoothed norm); the node's
    bounds are computed by :meth:`bounds`. ``sharpness`` multiplies k for this node (set
    margins use a sharper min over their faces); only nodes of the same kind and sharpness
    are flattened together.
    """

    kind: str
    expr: object = None
    terms: tuple[SmoothValue, ...] = ()
    key: object = None
    atom_lo: float = 0.0
    atom_hi: float = 0.0
    sharpness: float = 1.0

    # constructors ----------------------------------------------------------------------
    @staticmethod
    def atom(expr, key: object, lo: float = 0.0, hi: float = 0.0) -> SmoothValue:
        return SmoothValue("atom", expr=expr, key=key, atom_lo=lo, atom_hi=hi)

    @staticmethod
    def minimum(values: Iterable[SmoothValue], key: object = None,
                sharpness: float = 1.0) -> SmoothValue:
        return SmoothValue._combine("min", values, key, sharpness)

    @staticmethod
    def maximum(values: Iterable[SmoothValue], key: object = None,
                sharpness: float = 1.0) -> SmoothValue:
        return SmoothValue._combine("max", values, key, sharpness)

    @staticmethod
    def _combine(kind: str, values: Iterable[SmoothValue], key: object,
                 sharpness: float) -> SmoothValue:
        flat: dict[object, SmoothValue] = {}
        for v in values:
            same = v.kind == kind and v.sharpness == sharpness
            for t in v.terms if same else (v,):
                flat.setdefault(t.key if t.key is not None else id(t), t)
        if not flat:
            raise ValueError(f"smooth {kind} of no terms")
        terms = tuple(flat.values())
        if len(terms) == 1:
            return terms[0]
        return SmoothValue(kind, terms=terms, key=key, sharpness=sharpness)

    def negate(self) -> SmoothValue:
        key = ("neg", self.key) if self.key is not None else None
        if self.kind == "atom":
            return SmoothValue("atom", -self.expr, key=key, atom_lo=self.atom_hi, atom_hi=self.atom_lo)
        kind = "max" if self.kind == "min" else "min"
        return SmoothValue(kind, terms=tuple(t.negate() for t in self.terms), key=key,
                           sharpness=self.sharpness)

    # evaluation ------------------------------------------------------------------------
    def bounds(self, k: float) -> tuple[float, float, float]:
        """(lo, hi, delta): ``-lo <= ρ̃ - ρ <= hi`` and ``|ρ̃ - ρ| <= delta``."""
        memo: dict[int, tuple[float, float, float]] = {}

        def rec(v: SmoothValue) -> tuple[float, float, float]:
            if id(v) in memo:
                return memo[id(v)]
            if v.kind == "atom":
                out = (v.atom_lo, v.atom_hi, max(v.atom_lo, v.atom_hi))
            else:
                parts = [rec(t) for t in v.terms]
                add = math.log(len(v.terms)) / (k * v.sharpness)
                lo = max(p[0] for p in parts) + (add if v.kind == "min" else 0.0)
                hi = max(p[1] for p in parts) + (add if v.kind == "max" else 0.0)
                out = (lo, hi, max(p[2] for p in parts) + add)
            memo[id(v)] = out
            return out

        return rec(self)

    def build(self, k: float, lift: Callable | None = None, group: int = 8, lift_above: int = 8):
        """The CasADi expression, log-sum-exp computed shifted by its max (never overflows).

        With ``lift``, a min/max of more than ``lift_above`` terms is split into groups of
        ``group`` terms whose
        log-sum-exp values become auxiliary variables: ``lift(expr)`` must return a new
        symbol y and add the equality ``y == expr``. Nested log-sum-exps of groups equal the
        flat one exactly, so the value is unchanged; the Hessian becomes block-sparse
        instead of dense over every term (what IPOPT's factorisation needs at large N).
        """
        import casadi as ca

        memo: dict[int, object] = {}

        def lse(kind: str, exprs: list, kk: float):
            if len(exprs) == 1:
                return exprs[0]
            if lift is not None and len(exprs) > max(group, lift_above):
                parts = [lift(lse(kind, exprs[i : i + group], kk)) for i in range(0, len(exprs), group)]
                return lse(kind, parts, kk)
            a = ca.vertcat(*exprs)
            return ca.logsumexp(kk * a) / kk if kind == "max" else -ca.logsumexp(-kk * a) / kk

        def rec(v: SmoothValue):
            if id(v) in memo:
                return memo[id(v)]
            if v.kind == "atom":
                out = v.expr
            else:
                out = lse(v.kind, [rec(t) for t in v.terms], k * v.sharpness)
            memo[id(v)] = out
            return out

        return rec(self)

    def top_conjuncts(self) -> Sequence[SmoothValue]:
        """The terms of a top-level minimum (the value itself if it is not a minimum)."""
        return self.terms if self.kind == "min" else (self,)
