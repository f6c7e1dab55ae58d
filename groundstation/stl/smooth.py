"""Smooth robustness as a CasADi expression (dissertation Ch. 3, Smooth Operator).

``smooth_robustness(spec, signals)`` returns a :class:`SmoothValue` for the robustness at
one time: min and max become log-sum-exp ``miñ_k``/``max̃_k`` (computed shifted by the
maximum, so it never overflows). Only the (sub-formula, time) pairs that the result
depends on are built, and each once. ``.build(k)`` gives the CasADi scalar, ``.bounds(k)``
the error bounds (one-sided and Theorem 3.1's δ_φ).

Signals are CasADi matrices (SX or MX) of shape (T, n), one row per sample.
"""

from __future__ import annotations

from typing import Mapping

from groundstation.stl.exact import _position_dim
from groundstation.stl.sets import NORM_EPS_M
from groundstation.stl.smooth_value import SmoothValue
from groundstation.stl.spec import Spec, steps
from groundstation.stl.syntax import (
    Always,
    And,
    Compare,
    Constant,
    Distance,
    Eventually,
    Formula,
    Implies,
    InSet,
    Not,
    Or,
    Until,
)


def smooth_robustness(spec: Spec, signals: Mapping[str, object], t: int = 0) -> SmoothValue:
    """Smooth robustness of ``spec`` at sample ``t`` over symbolic signals (T, n) each."""
    for name, comps in spec.signals.items():
        if name not in signals:
            raise ValueError(f"no symbolic signal for {name!r}")
        shape = signals[name].shape
        if shape[1] != len(comps) or shape[0] < t + spec.horizon_steps + 1:
            raise ValueError(
                f"signal {name!r} must be ({t + spec.horizon_steps + 1}+, {len(comps)}), got {shape}"
            )
    if isinstance(spec.formula, Constant):
        raise ValueError(f"the formula is constantly {spec.formula}: there is nothing to optimise")
    return _Builder(spec, signals).value(spec.formula, t)


class _Builder:
    def __init__(self, spec: Spec, signals: Mapping[str, object]):
        self.spec, self.signals = spec, signals
        self.memo: dict[tuple[int, int], SmoothValue] = {}

    def steps(self, seconds: float, node: Formula) -> int:
        return steps(seconds, self.spec.period, node)

    def value(self, f: Formula, t: int) -> SmoothValue:
        key = (id(f), t)
        if key not in self.memo:
            self.memo[key] = self._value(f, t, key)
        return self.memo[key]

    def _value(self, f: Formula, t: int, key) -> SmoothValue:
        v = self.value
        if isinstance(f, InSet):
            s = self.spec.sets[f.set_name]
            return s.smooth_margin(self.signals[f.signal][t, : s.dim].T, key)
        if isinstance(f, Compare):
            x = self.signals[f.signal][t, self.spec.signals[f.signal].index(f.component)]
            return SmoothValue.atom(x - f.value if f.op in (">=", ">") else f.value - x, key)
        if isinstance(f, Distance):
            import casadi as ca

            dim = _position_dim(self.spec, f.a, f.b)
            d = self.signals[f.a][t, :dim] - self.signals[f.b][t, :dim]
            norm = ca.sqrt(ca.sumsqr(d) + NORM_EPS_M**2)  # >= |d|, by at most eps
            if f.op in (">=", ">"):
                return SmoothValue.atom(norm - f.value, key, hi=NORM_EPS_M)
            return SmoothValue.atom(f.value - norm, key, lo=NORM_EPS_M)
        if isinstance(f, Not):
            return v(f.arg, t).negate()
        if isinstance(f, And):
            return SmoothValue.minimum([v(a, t) for a in f.args], key)
        if isinstance(f, Or):
            return SmoothValue.maximum([v(a, t) for a in f.args], key)
        if isinstance(f, Implies):
            return SmoothValue.maximum([v(f.left, t).negate(), v(f.right, t)], key)
        if isinstance(f, (Always, Eventually)):
            a, b = self.steps(f.lo, f), self.steps(f.hi, f)
            terms = [v(f.arg, t + j) for j in range(a, b + 1)]
            combine = SmoothValue.minimum if isinstance(f, Always) else SmoothValue.maximum
            return combine(terms, key)
        if isinstance(f, Until):
            a, b = self.steps(f.lo, f), self.steps(f.hi, f)
            options = []
            for j in range(a, b + 1):
                inner = [v(f.right, t + j)] + [v(f.left, t + i) for i in range(j)]
                options.append(SmoothValue.minimum(inner, (key, j)))
            return SmoothValue.maximum(options, key)
        if isinstance(f, Constant):
            raise ValueError(f"constant '{f}' inside a formula has no smooth robustness")
        raise TypeError(f"cannot build smooth robustness of {f!r}")
