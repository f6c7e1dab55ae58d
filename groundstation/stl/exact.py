"""Exact (non-smooth) robustness, dissertation Def. 2.2, vectorised with numpy.

Every sub-formula is evaluated as a robustness *signal* over all sample times at once and
over any leading batch dimensions. A temporal operator whose window ends ``b`` samples
ahead shortens its signal by ``b``: the value at t is only defined when the whole window
t + [a, b] lies inside the trace, so the result has ``T - horizon`` samples.

Until uses the strict-past inner minimum of Def. 2.2 (the same as rtamt)::

    ρ_{φ U[a,b] ψ}(t) = max_{j=a..b} min(ρ_ψ(t+j), min_{i=0..j-1} ρ_φ(t+i))
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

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
    top_conjuncts,
)


def check_trace(spec: Spec, trace: Mapping[str, np.ndarray]) -> tuple[dict[str, np.ndarray], int]:
    """Validate a trace against the spec; returns float arrays and the number of samples T."""
    arrays, lengths, batch = {}, set(), set()
    for name, comps in spec.signals.items():
        if name not in trace:
            raise ValueError(f"trace has no signal {name!r} (it has {', '.join(sorted(trace))})")
        a = np.asarray(trace[name], dtype=float)
        if a.ndim < 2 or a.shape[-1] != len(comps):
            raise ValueError(
                f"signal {name!r} must have shape (..., T, {len(comps)}), got {a.shape}"
            )
        if not np.all(np.isfinite(a)):
            raise ValueError(f"signal {name!r} contains NaN or infinite values")
        arrays[name] = a
        lengths.add(a.shape[-2])
        batch.add(a.shape[:-2])
    if len(lengths) > 1:
        raise ValueError(f"signals have different numbers of samples: {sorted(lengths)}")
    if len(batch) > 1:
        raise ValueError(f"signals have different batch shapes: {sorted(batch)}")
    (T,) = lengths or {0}
    need = spec.horizon_steps + 1
    if T < need:
        raise ValueError(
            f"trace has {T} samples but the formula's horizon needs {need} "
            f"({spec.horizon_steps} steps of {spec.period:g} s after t = 0)"
        )
    return arrays, T


def robustness_signal(spec: Spec, trace: Mapping[str, np.ndarray]) -> np.ndarray:
    """Exact robustness at t = 0 .. T-1-horizon; shape (..., T - horizon)."""
    arrays, T = check_trace(spec, trace)
    batch = next(iter(arrays.values())).shape[:-2] if arrays else ()
    return _Evaluator(spec, arrays, T, batch).signal(spec.formula)



def conjunct_robustness_over_time(spec: Spec, trace: Mapping[str, np.ndarray]) -> list[tuple[Formula, np.ndarray]]:
    """Each top-level conjunct of the (grounded) spec with the exact robustness of its argument
    at every sample: φ of ``G[a,b] φ`` or ``F[a,b] φ`` (what the conjunct takes the min or max
    of over its window), other conjuncts as they are. Shape of each signal: (T − horizon of
    the argument,), metres; sample k is t = k · spec.period."""
    out = []
    for c in top_conjuncts(spec.formula):
        inner = c.arg if isinstance(c, (Always, Eventually)) else c
        part = Spec.build(inner, signals=spec.signals, sets=spec.sets, period=spec.period)
        out.append((c, robustness_signal(part, trace)))
    return out

def robustness_at_start(spec: Spec, trace: Mapping[str, np.ndarray]) -> np.ndarray:
    """Exact robustness at t = 0, shape (...) (batched like the signals): the same as
    ``robustness_signal(spec, trace)[..., 0]``, evaluated on only the horizon's samples."""
    arrays, _ = check_trace(spec, trace)
    need = spec.horizon_steps + 1
    arrays = {name: a[..., :need, :] for name, a in arrays.items()}
    batch = next(iter(arrays.values())).shape[:-2] if arrays else ()
    return _Evaluator(spec, arrays, need, batch).signal(spec.formula)[..., 0]


class _Evaluator:
    def __init__(self, spec: Spec, arrays: dict[str, np.ndarray], T: int, batch: tuple):
        self.spec, self.arrays, self.T, self.batch = spec, arrays, T, batch
        self.memo: dict[int, np.ndarray] = {}

    def steps(self, seconds: float, node: Formula) -> int:
        return steps(seconds, self.spec.period, node)

    def signal(self, f: Formula) -> np.ndarray:
        key = id(f)
        if key not in self.memo:
            self.memo[key] = self._signal(f)
        return self.memo[key]

    def _signal(self, f: Formula) -> np.ndarray:
        if isinstance(f, Constant):
            return np.full(self.batch + (self.T,), np.inf if f.value else -np.inf)
        if isinstance(f, (InSet, Compare, Distance)):
            return predicate_margin(self.spec, f, self.arrays)
        if isinstance(f, Not):
            return -self.signal(f.arg)
        if isinstance(f, (And, Or)):
            parts = _truncate([self.signal(a) for a in f.args])
            reduce = np.minimum.reduce if isinstance(f, And) else np.maximum.reduce
            return reduce(parts)
        if isinstance(f, Implies):
            left, right = _truncate([self.signal(f.left), self.signal(f.right)])
            return np.maximum(-left, right)
        if isinstance(f, (Always, Eventually)):
            a, b = self.steps(f.lo, f), self.steps(f.hi, f)
            child = self.signal(f.arg)
            n_out = child.shape[-1] - b
            windows = sliding_window_view(child, b - a + 1, axis=-1)[..., a : a + n_out, :]
            return windows.min(axis=-1) if isinstance(f, Always) else windows.max(axis=-1)
        if isinstance(f, Until):
            a, b = self.steps(f.lo, f), self.steps(f.hi, f)
            left, right = _truncate([self.signal(f.left), self.signal(f.right)])
            n_out = left.shape[-1] - b
            prefix_min = np.full(self.batch + (n_out,), np.inf)  # min_{i<j} ρ_left(t+i)
            out = np.full(self.batch + (n_out,), -np.inf)
            for j in range(b + 1):
                if j >= a:
                    out = np.maximum(out, np.minimum(right[..., j : j + n_out], prefix_min))
                prefix_min = np.minimum(prefix_min, left[..., j : j + n_out])
            return out
        raise TypeError(f"cannot evaluate {f!r}: ground it with Spec.build first")


def predicate_margin(spec: Spec, f: InSet | Compare | Distance, arrays) -> np.ndarray:
    """Margin of an atom at every sample, metres; shape (..., T)."""
    if isinstance(f, InSet):
        s = spec.sets[f.set_name]
        return s.margin(arrays[f.signal][..., : s.dim])
    if isinstance(f, Compare):
        value = arrays[f.signal][..., spec.signals[f.signal].index(f.component)]
        return value - f.value if f.op in (">=", ">") else f.value - value
    dim = _position_dim(spec, f.a, f.b)
    d = np.linalg.norm(arrays[f.a][..., :dim] - arrays[f.b][..., :dim], axis=-1)
    return d - f.value if f.op in (">=", ">") else f.value - d


def _position_dim(spec: Spec, a: str, b: str) -> int:
    """Number of position components two signals share (their leading x/y/z components)."""
    ca, cb = spec.signals[a], spec.signals[b]
    n = 0
    while n < min(len(ca), len(cb), 3) and ca[n] == cb[n] and ca[n] in ("x", "y", "z"):
        n += 1
    if n == 0:
        raise ValueError(f"dist({a}, {b}): the signals share no x/y/z position components")
    return n


def _truncate(parts: list[np.ndarray]) -> list[np.ndarray]:
    n = min(p.shape[-1] for p in parts)
    return [p[..., :n] for p in parts]


@dataclass(frozen=True)
class Decision:
    """One step of the explanation: ``formula`` evaluated at ``time_s`` has robustness ``value``."""

    formula: Formula
    time_s: float
    value: float


def explain(spec: Spec, trace: Mapping[str, np.ndarray]) -> list[Decision]:
    """The chain of sub-formulas that decides the robustness at t = 0 (one unbatched trace).

    From the root down, each step follows the child that attains the min/max (for G, F and
    U at the time that attains it), ending at an atom: e.g. ``G[0,20] !(x in Unsafe)`` at 0 s,
    then ``!(x in Unsafe)`` at 7 s, ``x in Unsafe`` at 7 s.
    """
    arrays, T = check_trace(spec, trace)
    if next(iter(arrays.values())).ndim != 2:
        raise ValueError("explain takes one trace, not a batch")
    ev = _Evaluator(spec, arrays, T, ())
    ev.signal(spec.formula)
    h = spec.period
    chain, f, t = [], spec.formula, 0
    while True:
        value = float(ev.signal(f)[t])
        chain.append(Decision(f, t * h, value))
        if isinstance(f, Not):
            f = f.arg
        elif isinstance(f, (And, Or)):
            values = [ev.signal(a)[t] for a in f.args]
            f = f.args[int(np.argmin(values) if isinstance(f, And) else np.argmax(values))]
        elif isinstance(f, Implies):
            f = f.left if -ev.signal(f.left)[t] >= ev.signal(f.right)[t] else f.right
        elif isinstance(f, (Always, Eventually)):
            a, b = ev.steps(f.lo, f), ev.steps(f.hi, f)
            window = ev.signal(f.arg)[t + a : t + b + 1]
            t = t + a + int(np.argmin(window) if isinstance(f, Always) else np.argmax(window))
            f = f.arg
        elif isinstance(f, Until):
            a, b = ev.steps(f.lo, f), ev.steps(f.hi, f)
            left, right = ev.signal(f.left), ev.signal(f.right)
            options = [min(right[t + j], left[t : t + j].min(initial=np.inf)) for j in range(a, b + 1)]
            j = a + int(np.argmax(options))
            if j == 0 or right[t + j] <= left[t : t + j].min():
                f, t = f.right, t + j
            else:
                f, t = f.left, t + int(np.argmin(left[t : t + j]))
        else:
            return chain
