r"""A global upper bound on the robustness a plan can reach, by mixed-integer LP (HiGHS).

The planners climb to local optima; this answers "how robust could *any* plan be?" for a
formula over signals whose samples are linear in the decision variables (a drone's own task:
its samples are linear in its waypoints and velocities, :class:`~groundstation.planner.FleetPlanner`).
The exact robustness (Def. 2.2) of a formula in negation normal form is a tree of minima
and maxima over affine atoms (box and polytope faces, comparisons); with a variable r per
node and sample time,

* a minimum (And, Always, inside a box or polytope) gets ``r <= child`` for every child;
* a maximum (Or, Eventually, outside a box or polytope) gets ``r <= child_i + M_i (1 - b_i)``
  with binaries ``Σ b_i >= 1``,

so r is at most the robustness everywhere and equal to it at the best choice of the
binaries: maximising r at the root is the global maximum of the sampled robustness
(Karaman et al. 2008, Raman et al. 2014, with big-Ms from interval bounds here).

**Continuous time.** A plan is judged in continuous time. Every node's robustness is
Lipschitz in time, with constant L v (L: the atoms' per-axis Lipschitz constant, v: the
largest per-axis speed), so an Eventually can gain at most ``reach_slack`` = L v h / 2
between samples h apart, and an Always can only lose. With ``reach_slack`` added to the
children of every Eventually (``r <= child_i + reach_slack + ...``), the bound holds for the
continuous-time robustness of every trajectory whose samples satisfy the constraints.

Supported: And, Or, Not (pushed to the atoms), Implies, Always, Eventually, box and polytope
sets (and their complements), comparisons. Balls, distances, Until and constants are refused
with an error that names them. The encoding is ours rather than stlpy's (whose systems are
discrete LTI and whose MILP back ends are Gurobi and Drake), on the HiGHS that the LPs use.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Mapping

import highspy
import numpy as np
from scipy import sparse

from groundstation.sequential_lp import load_model
from groundstation.stl import Spec
from groundstation.stl.sets import Box, Complement, Polytope
from groundstation.stl.spec import steps
from groundstation.stl.syntax import Always, And, Compare, Eventually, Formula, Implies, InSet, Not, Or


@dataclass
class RobustnessBound:
    """Result of :func:`robustness_bound` (metres).

    Attributes:
        bound: no point within the constraints has robustness above this (proved by the
            MILP's dual bound; with ``reach_slack``, in continuous time).
        best: the encoded robustness of the best point found (≤ bound; equal when solved).
        status: HiGHS's model status ("Optimal", "Time limit reached", ...).
        solve_s: wall time of the MILP.
        binaries: number of binary variables.
        point: the best point found, x (n_cols,), or None if none was.
        reach_slack: what each Eventually was allowed to gain (m).
    """

    bound: float
    best: float
    status: str
    solve_s: float
    binaries: int
    point: np.ndarray | None = None
    reach_slack: float = 0.0

    @property
    def solved(self) -> bool:
        return self.status == "Optimal"


class _Expr:
    """An affine expression ``const + Σ coef · x[cols]`` with interval bounds [lo, hi]."""

    __slots__ = ("cols", "coef", "const", "lo", "hi")

    def __init__(self, cols, coef, const, lo, hi):
        self.cols, self.coef, self.const = np.asarray(cols, dtype=int), np.asarray(coef, dtype=float), float(const)
        self.lo, self.hi = float(lo), float(hi)


class _Encoder:
    def __init__(self, spec: Spec, samples: Mapping[str, np.ndarray], n_cols: int, col_lo, col_hi,
                 reach_slack: float):
        self.spec, self.samples, self.slack = spec, samples, reach_slack
        self.col_lo, self.col_hi = list(col_lo), list(col_hi)
        self.n = n_cols
        self.binaries: list[int] = []
        self.rows: list[tuple[np.ndarray, np.ndarray, float]] = []  # Σ coef x <= rhs
        self.memo: dict[tuple[int, int, int], _Expr] = {}

    # --- variables and rows ---------------------------------------------------------------
    def new_var(self, lo: float, hi: float, binary: bool = False) -> int:
        self.col_lo.append(lo)
        self.col_hi.append(hi)
        if binary:
            self.binaries.append(self.n)
        self.n += 1
        return self.n - 1

    def affine(self, cols, coef, const) -> _Expr:
        cols, coef = np.asarray(cols, dtype=int), np.asarray(coef, dtype=float)
        lo_c, hi_c = np.asarray(self.col_lo)[cols], np.asarray(self.col_hi)[cols]
        lo = const + np.sum(np.where(coef > 0, coef * lo_c, coef * hi_c))
        hi = const + np.sum(np.where(coef > 0, coef * hi_c, coef * lo_c))
        return _Expr(cols, coef, const, lo, hi)

    def at_most(self, r: int, child: _Expr, plus: float = 0.0, binary: int | None = None, big_m: float = 0.0):
        """Row r <= child + plus (+ big_m (1 - binary))."""
        cols = np.r_[r, child.cols]
        coef = np.r_[1.0, -child.coef]
        rhs = child.const + plus
        if binary is not None:
            cols, coef, rhs = np.r_[cols, binary], np.r_[coef, big_m], rhs + big_m
        self.rows.append((cols, coef, rhs))

    def minimum(self, children: list[_Expr]) -> _Expr:
        if len(children) == 1:
            return children[0]
        lo, hi = min(c.lo for c in children), min(c.hi for c in children)
        r = self.new_var(lo, hi)
        for c in children:
            self.at_most(r, c)
        return _Expr([r], [1.0], 0.0, lo, hi)

    def maximum(self, children: list[_Expr], plus: float = 0.0) -> _Expr:
        if len(children) == 1 and plus == 0.0:
            return children[0]
        lo, hi = max(c.lo for c in children) + plus, max(c.hi for c in children) + plus
        r = self.new_var(lo, hi)
        bs = [self.new_var(0.0, 1.0, binary=True) for _ in children]
        for c, b in zip(children, bs):
            self.at_most(r, c, plus, b, big_m=max(hi - (c.lo + plus), 0.0))
        self.rows.append((np.array(bs), -np.ones(len(bs)), -1.0))  # Σ b >= 1
        return _Expr([r], [1.0], 0.0, lo, hi)

    # --- the formula ---------------------------------------------------------------------
    def encode(self, f: Formula, t: int, sign: int) -> _Expr:
        """Node f at sample t, negated if sign < 0 (negation normal form on the fly)."""
        key = (id(f), t, sign)
        if key not in self.memo:
            self.memo[key] = self._encode(f, t, sign)
        return self.memo[key]

    def _encode(self, f: Formula, t: int, sign: int) -> _Expr:
        if isinstance(f, Not):
            return self.encode(f.arg, t, -sign)
        if isinstance(f, Implies):
            return self._encode(Or((Not(f.left), f.right)), t, sign)
        if isinstance(f, (And, Or)):
            parts = [self.encode(a, t, sign) for a in f.args]
            return self.minimum(parts) if isinstance(f, And) == (sign > 0) else self.maximum(parts)
        if isinstance(f, (Always, Eventually)):
            a, b = steps(f.lo, self.spec.period, f), steps(f.hi, self.spec.period, f)
            parts = [self.encode(f.arg, t + k, sign) for k in range(a, b + 1)]
            if isinstance(f, Always) == (sign > 0):
                return self.minimum(parts)
            return self.maximum(parts, plus=self.slack)
        if isinstance(f, Compare):
            c = self.spec.signals[f.signal].index(f.component)
            s = sign * (1 if f.op in (">=", ">") else -1)  # margin = s (x_c - value)
            return self.affine([self.sample(f.signal, t, c)], [s], -s * f.value)
        if isinstance(f, InSet):
            return self.in_set(f.signal, self.spec.sets[f.set_name], t, sign, f)
        raise ValueError(f"the MILP bound takes boxes, polytopes and comparisons, not '{f}'")

    def in_set(self, signal: str, s, t: int, sign: int, f: Formula) -> _Expr:
        if isinstance(s, Complement):
            return self.in_set(signal, s.inner, t, -sign, f)
        if not isinstance(s, (Box, Polytope)):
            raise ValueError(f"the MILP bound takes boxes and polytopes, not {type(s).__name__} in '{f}'")
        A, b = s.halfspaces()
        cols = [self.sample(signal, t, c) for c in range(s.dim)]
        faces = [self.affine(cols, -sign * A[i], sign * b[i]) for i in range(len(b))]
        return self.minimum(faces) if sign > 0 else self.maximum(faces)

    def sample(self, signal: str, t: int, component: int) -> int:
        idx = self.samples[signal]
        if t >= idx.shape[0]:
            raise ValueError(f"the formula looks past the last sample of {signal!r} ({idx.shape[0]} samples)")
        return int(idx[t, component])


def robustness_bound(spec: Spec, samples: Mapping[str, np.ndarray], A: sparse.spmatrix, row_lo: np.ndarray,
                     row_hi: np.ndarray, col_lo: np.ndarray, col_hi: np.ndarray, *, reach_slack: float = 0.0,
                     time_limit_s: float | None = None, stop_at: float | None = None) -> RobustnessBound:
    """The largest robustness of ``spec`` at t = 0 over x with row_lo <= A x <= row_hi and
    col_lo <= x <= col_hi, where ``samples[name]`` (T, k) are the columns of x that hold the
    signal's samples (as :class:`~groundstation.sequential_lp.LinearModel` has them).

    Every column a sample uses must have finite bounds (they make the big-Ms). See the
    module docstring for ``reach_slack`` (metres; 0: the sampled robustness). ``stop_at``
    (metres): stop as soon as a point of at least this robustness is found (status
    "Objective target reached"; ``bound`` is then the dual bound so far, ``best`` >= stop_at):
    enough to know that the robustness can reach it, far cheaper than proving the optimum.
    """
    col_lo, col_hi = np.asarray(col_lo, dtype=float), np.asarray(col_hi, dtype=float)
    used = np.concatenate([np.asarray(v).ravel() for v in samples.values()])
    if not (np.all(np.isfinite(col_lo[used])) and np.all(np.isfinite(col_hi[used]))):
        raise ValueError("every sample needs finite bounds (a workspace) for the MILP bound")
    enc = _Encoder(spec, samples, A.shape[1], col_lo, col_hi, reach_slack)
    root = enc.encode(spec.formula, 0, +1)
    rho = enc.new_var(-math.inf, math.inf)
    enc.at_most(rho, root)
    n = enc.n
    rows_A = sparse.csr_matrix((np.concatenate([c for _, c, _ in enc.rows]),
                                (np.repeat(np.arange(len(enc.rows)), [len(c) for c, _, _ in enc.rows]),
                                 np.concatenate([c for c, _, _ in enc.rows]))), shape=(len(enc.rows), n))
    full = sparse.vstack([sparse.hstack([sparse.csr_matrix(A), sparse.csr_matrix((A.shape[0], n - A.shape[1]))]),
                          rows_A], format="csr")
    lo = np.concatenate([row_lo, np.full(len(enc.rows), -math.inf)])
    hi = np.concatenate([row_hi, [r for _, _, r in enc.rows]])
    cost = np.zeros(n)
    cost[rho] = -1.0  # HiGHS minimises
    integrality = np.full(n, highspy.HighsVarType.kContinuous)
    integrality[enc.binaries] = highspy.HighsVarType.kInteger
    h = load_model(cost, np.array(enc.col_lo), np.array(enc.col_hi), full, lo, hi, time_limit=time_limit_s,
                   integrality=integrality)
    h.setOptionValue("presolve", "on")
    h.setOptionValue("solver", "choose")
    if stop_at is not None:
        h.setOptionValue("objective_target", -float(stop_at))  # HiGHS minimises -ρ
    t0 = time.perf_counter()
    h.run()
    solve_s = time.perf_counter() - t0
    status = h.modelStatusToString(h.getModelStatus())
    info = h.getInfo()
    found = info.primal_solution_status == 2  # feasible
    best = -info.objective_function_value if found else -math.inf
    if enc.binaries:
        bound = -info.mip_dual_bound if math.isfinite(info.mip_dual_bound) else math.inf
    else:  # an LP: its optimum is the bound
        bound = best if status == "Optimal" else math.inf
    if status == "Infeasible":
        best = bound = -math.inf
    point = np.array(h.getSolution().col_value[: A.shape[1]]) if found else None
    return RobustnessBound(bound=bound, best=best, status=status, solve_s=solve_s, binaries=len(enc.binaries),
                           point=point, reach_slack=reach_slack)
