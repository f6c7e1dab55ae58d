"""A grounded STL specification: formula + named sets + named signals + sample period.

Grounding expands fleet quantifiers over the signal names, checks every set, signal and
component name, checks every interval is a whole number of sample periods, and folds
constants. A :class:`Spec` is what robustness (exact and smooth) and the solvers use.

Signals are arrays of shape ``(..., T, n)``: T samples every ``period`` seconds, n named
components (positions first: a set of dimension m applies to the first m components).
"""

from __future__ import annotations

import difflib
import itertools
import math
from dataclasses import dataclass, field, replace
from typing import Mapping

import numpy as np

from groundstation.stl.parser import parse
from groundstation.stl.sets import Set
from groundstation.stl.syntax import (
    FALSE,
    TRUE,
    Always,
    And,
    Compare,
    Constant,
    Distance,
    Eventually,
    Forall,
    Formula,
    Implies,
    InSet,
    Not,
    Or,
    Until,
)

DEFAULT_COMPONENTS = ("x", "y", "z")


def did_you_mean(name: str, known) -> str:
    """", did you mean 'x'?" for the known name closest to a misspelt one, else ""."""
    close = difflib.get_close_matches(name, list(known), n=1, cutoff=0.7)
    return f", did you mean {close[0]!r}?" if close else ""


class SpecError(ValueError):
    """A formula that parses but cannot be grounded (unknown name, bad interval, ...)."""

    def __init__(self, message: str, node: Formula | None = None):
        pos = getattr(node, "pos", None)
        where = f"line {pos[0]}, column {pos[1]}: " if pos else ""
        super().__init__(f"{where}{message}" + (f" (in '{node}')" if node is not None else ""))


def steps(seconds: float, period: float, node: Formula | None = None) -> int:
    """Seconds -> whole number of samples; a SpecError if not a multiple of ``period``."""
    n = round(seconds / period)
    if abs(n * period - seconds) > 1e-9 * max(1.0, abs(seconds)):
        raise SpecError(
            f"interval bound {seconds:g} s is not a multiple of the sample period {period:g} s", node
        )
    return int(n)


@dataclass(frozen=True)
class Spec:
    """A formula ready to evaluate: quantifier-free, names resolved, constants folded.

    Attributes:
        formula: the grounded formula (intervals still in seconds).
        sets: set name -> :class:`~groundstation.stl.sets.Set`.
        signals: signal name -> component names, e.g. ``{"d1": ("x", "y", "z")}``.
        period: sample period h in seconds.
        source: the formula as given (before grounding).
    """

    formula: Formula
    sets: Mapping[str, Set]
    signals: Mapping[str, tuple[str, ...]]
    period: float
    source: Formula = field(compare=False, default=None)

    @staticmethod
    def build(
        formula: Formula | str,
        *,
        signals: Mapping[str, tuple[str, ...]] | list[str],
        sets: Mapping[str, Set] | None = None,
        period: float = 1.0,
    ) -> Spec:
        """Parse (if text) and ground ``formula``; raises STLSyntaxError or SpecError."""
        if not (isinstance(period, (int, float)) and math.isfinite(period) and period > 0):
            raise SpecError(f"sample period must be a positive number of seconds, got {period!r}")
        if not isinstance(signals, Mapping):
            signals = {name: DEFAULT_COMPONENTS for name in signals}
        signals = {name: tuple(comps) for name, comps in signals.items()}
        sets = dict(sets or {})
        source = parse(formula) if isinstance(formula, str) else formula
        grounded = _Grounder(signals, sets, float(period)).ground(source, {})
        return Spec(grounded, sets, signals, float(period), source)

    # ------------------------------------------------------------------------------------
    @property
    def horizon_steps(self) -> int:
        """Samples after t that the robustness at t depends on."""
        return horizon_steps(self.formula, self.period)

    def robustness(self, trace: Mapping[str, np.ndarray]) -> np.ndarray | float:
        """Exact robustness at t = 0; batch over leading dimensions of the signals."""
        from groundstation.stl.exact import robustness_signal

        r = robustness_signal(self, trace)[..., 0]
        return float(r) if np.ndim(r) == 0 else r

    def robustness_signal(self, trace: Mapping[str, np.ndarray]) -> np.ndarray:
        """Exact robustness at every t = 0 .. T-1-horizon, shape (..., T - horizon)."""
        from groundstation.stl.exact import robustness_signal

        return robustness_signal(self, trace)


def horizon_steps(f: Formula, period: float) -> int:
    if isinstance(f, (Always, Eventually)):
        return steps(f.hi, period, f) + horizon_steps(f.arg, period)
    if isinstance(f, Until):
        return steps(f.hi, period, f) + max(
            horizon_steps(f.left, period), horizon_steps(f.right, period)
        )
    return max((horizon_steps(c, period) for c in f.children()), default=0)


class _Grounder:
    def __init__(self, signals: Mapping[str, tuple[str, ...]], sets: Mapping[str, Set], period: float):
        self.signals, self.sets, self.period = signals, sets, period

    def signal(self, name: str, env: Mapping[str, str], node: Formula) -> str:
        name = env.get(name, name)
        if name not in self.signals:
            known = ", ".join(sorted(self.signals)) or "none"
            raise SpecError(f"unknown signal {name!r}{did_you_mean(name, self.signals)} (known signals: {known})",
                            node)
        return name

    def ground(self, f: Formula, env: Mapping[str, str]) -> Formula:
        g = self.ground
        if isinstance(f, Constant):
            return TRUE if f.value else FALSE
        if isinstance(f, InSet):
            signal = self.signal(f.signal, env, f)
            if f.set_name not in self.sets:
                known = ", ".join(sorted(self.sets)) or "none"
                raise SpecError(f"unknown set {f.set_name!r}{did_you_mean(f.set_name, self.sets)} "
                                f"(known sets: {known})", f)
            dim = self.sets[f.set_name].dim
            if dim > len(self.signals[signal]):
                raise SpecError(
                    f"set {f.set_name!r} is {dim}-D but signal {signal!r} has only "
                    f"{len(self.signals[signal])} components",
                    f,
                )
            return replace(f, signal=signal)
        if isinstance(f, Compare):
            signal = self.signal(f.signal, env, f)
            if f.component not in self.signals[signal]:
                raise SpecError(
                    f"signal {signal!r} has no component {f.component!r} "
                    f"(it has {', '.join(self.signals[signal])})",
                    f,
                )
            return replace(f, signal=signal)
        if isinstance(f, Distance):
            a, b = self.signal(f.a, env, f), self.signal(f.b, env, f)
            if a == b:
                raise SpecError(f"dist() of signal {a!r} with itself", f)
            return replace(f, a=a, b=b)
        if isinstance(f, Not):
            arg = g(f.arg, env)
            return Constant(not arg.value) if isinstance(arg, Constant) else replace(f, arg=arg)
        if isinstance(f, (And, Or)):
            return self._junction(f, [g(a, env) for a in f.args])
        if isinstance(f, Implies):
            left, right = g(f.left, env), g(f.right, env)
            if isinstance(left, Constant):
                return right if left.value else TRUE
            if isinstance(right, Constant):
                return TRUE if right.value else g(Not(f.left, pos=f.pos), env)
            return replace(f, left=left, right=right)
        if isinstance(f, (Always, Eventually)):
            self._interval(f)
            arg = g(f.arg, env)
            return arg if isinstance(arg, Constant) else replace(f, arg=arg)
        if isinstance(f, Until):
            self._interval(f)
            left, right = g(f.left, env), g(f.right, env)
            # ρ(t) = max_{j in [a,b]} min(ρ_right(t+j), min_{i<j} ρ_left(t+i)), an empty min = +inf.
            if right == FALSE:
                return FALSE
            if right == TRUE and f.lo == 0:
                return TRUE
            if left == TRUE:
                return replace(Eventually(f.lo, f.hi, right), pos=f.pos)
            if left == FALSE:
                return right if f.lo == 0 else FALSE
            if isinstance(right, Constant):  # true right, a > 0: left must hold on [t, t+a)
                if f.lo == self.period:
                    return left
                return replace(Always(0.0, f.lo - self.period, left), pos=f.pos)
            return replace(f, left=left, right=right)
        if isinstance(f, Forall):
            return self._forall(f, env)
        raise SpecError(f"not an STL formula node: {f!r}")

    def _interval(self, f: Always | Eventually | Until) -> None:
        if f.lo < 0 or f.hi < f.lo or not math.isfinite(f.hi):
            raise SpecError(f"interval [{f.lo:g},{f.hi:g}] must satisfy 0 <= a <= b < inf", f)
        steps(f.lo, self.period, f)
        steps(f.hi, self.period, f)

    def _junction(self, f: And | Or, args: list[Formula]) -> Formula:
        absorbing = FALSE if isinstance(f, And) else TRUE
        if absorbing in args:
            return absorbing
        kept = [a for a in args if not isinstance(a, Constant)]
        if not kept:
            return TRUE if isinstance(f, And) else FALSE
        return kept[0] if len(kept) == 1 else replace(f, args=tuple(kept))

    def _forall(self, f: Forall, env: Mapping[str, str]) -> Formula:
        for v in f.variables:
            if v in self.signals:
                raise SpecError(f"forall variable {v!r} shadows the signal of the same name", f)
        names = sorted(self.signals)
        if len(f.variables) == 1:
            bindings = [{f.variables[0]: n} for n in names]
        else:
            bindings = [dict(zip(f.variables, pair)) for pair in itertools.combinations(names, 2)]
        body = [self.ground(f.body, {**env, **b}) for b in bindings]
        return self._junction(And((), pos=f.pos), body)
