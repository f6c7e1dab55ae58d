r"""The robustness-maximising NLP that every STL planner here hands to IPOPT.

A planner describes its problem (:class:`RobustnessProblem`): decision variables z with
bounds, parameters p, the STL signals as CasADi expressions of (z, p), extra constraints
(dynamics, speed limits) and an optional cost. :class:`RobustnessNLP` adds

.. math::

    \max_{z, s}\; s - \text{cost}(z, p) \quad \text{s.t.}\quad
    s \le \tilde\rho_j(z, p)\;\forall j,\quad g_{lb} \le g(z, p) \le g_{ub},
    \quad z_{lb} \le z \le z_{ub}\;[,\; s \ge \rho_{\min}]

where :math:`\tilde\rho_j` are the top-level conjuncts of the smooth robustness (the top
minimum stays exact through the epigraph variable s) and log-sum-exps of many terms are
lifted into auxiliary variables (:meth:`SmoothValue.build`), so the Hessian stays sparse.
IPOPT runs with exact first and second derivatives (CasADi SX graphs).

Mode B passes ``stop_check(z, p) -> bool``: IPOPT stops at the first iterate it accepts.
``on_iterate(iteration, z, s)`` (optional) sees every iterate, for progress displays.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import casadi as ca
import numpy as np

from groundstation.stl.smooth import smooth_robustness
from groundstation.stl.spec import Spec

MODES = ("R", "B")
LIFT_GROUP = 8  # log-sum-exps of more terms are split into groups of this many
IPOPT_DEFAULTS = {
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "print_time": False,
    "ipopt.acceptable_tol": 1e-4,
    "ipopt.acceptable_iter": 5,
    "ipopt.mu_strategy": "monotone",
    "ipopt.mu_init": 1e-2,  # planners with good initial guesses pass a smaller one
}


@dataclass
class RobustnessProblem:
    """A planner's description of its NLP (see the module docstring).

    Attributes:
        spec: grounded STL spec.
        z, z_lb, z_ub: decision variables (SX column) and their bounds.
        signals: signal name -> SX matrix (T, n components) in terms of z and p.
        p: parameters (SX column; empty if none).
        g, g_lb, g_ub: extra constraints (SX column) and bounds.
        cost: extra objective term to minimise (SX scalar).
        rho_min: optional lower bound on s (the smooth robustness).
    """

    spec: Spec
    z: ca.SX
    z_lb: np.ndarray
    z_ub: np.ndarray
    signals: dict
    p: ca.SX = field(default_factory=lambda: ca.SX(0, 1))
    g: ca.SX = field(default_factory=lambda: ca.SX(0, 1))
    g_lb: np.ndarray = field(default_factory=lambda: np.zeros(0))
    g_ub: np.ndarray = field(default_factory=lambda: np.zeros(0))
    cost: ca.SX | float = 0.0
    rho_min: float | None = None


def bounded_score(rho: np.ndarray, X: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Scores of candidate trajectories X (C, T, n) for picking initial guesses: their exact
    robustness rho (C,), capped at minus their worst violation of the bounds lo <= X <= hi."""
    violation = np.maximum(X - hi, lo - X).max(axis=(1, 2))
    return np.where(violation > 0, np.minimum(rho, -violation), rho)


@dataclass
class SolverStats:
    """What a planner reports about its solve (shared by every planner's result).

    Attributes:
        mode: "R" or "B". status: IPOPT's return status (or the planner's own word).
        iterations: IPOPT iterations over all starts. solve_s: wall time of the solve, all
        starts. build_s: the one-off model build, reported apart. starts: starts tried.
    """

    mode: str
    status: str
    iterations: int
    solve_s: float
    build_s: float
    starts: int


@dataclass
class NLPSolution:
    """One IPOPT run: the full primal vector w = [z, s, aux], z alone, multipliers, stats."""

    w: np.ndarray
    z: np.ndarray
    smooth: float
    status: str
    iterations: int
    lam_g: np.ndarray
    lam_x: np.ndarray


class _Stop(ca.Callback):
    """IPOPT iteration callback: returns 1 (stop) when ``check(w)`` says so."""

    def __init__(self, n_w: int, n_g: int, n_p: int, check: Callable[[np.ndarray], bool]):
        ca.Callback.__init__(self)
        self.sizes, self.check = (n_w, n_g, n_p), check
        self.construct("robustness_nlp_stop", {"enable_fd": False})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        n_w, n_g, n_p = self.sizes
        n = {"x": n_w, "f": 1, "g": n_g, "lam_x": n_w, "lam_g": n_g, "lam_p": n_p}[ca.nlpsol_out(i)]
        return ca.Sparsity.dense(n, 1)

    def eval(self, arg):
        return [1 if self.check(np.asarray(arg[0]).ravel()) else 0]


class RobustnessNLP:
    """Builds the NLP once; :meth:`solve` runs IPOPT from a start point.

    Attributes:
        smooth_lo, smooth_hi, delta: error bounds of the objective's smooth value
            (``-lo <= ρ̃ - ρ <= hi``, Theorem 3.1's δ_φ), see :mod:`groundstation.stl.smooth_value`.
    """

    def __init__(
        self,
        problem: RobustnessProblem,
        *,
        k: float = 50.0,
        mode: str = "R",
        max_iter: int = 300,
        tol: float = 1e-4,
        stop_check: Callable[[np.ndarray, np.ndarray], bool] | None = None,
        on_iterate: Callable[[int, np.ndarray, float], None] | None = None,
        name: str = "robustness_nlp",
        ipopt_options: dict | None = None,
    ):
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        if mode == "B" and stop_check is None:
            raise ValueError("mode B needs a stop_check(z, p)")
        self.problem, self.k, self.mode = problem, k, mode
        z, p = problem.z, problem.p
        self.n_z = z.shape[0]

        value = smooth_robustness(problem.spec, problem.signals)
        conjuncts = value.top_conjuncts()
        parts = [c.bounds(k) for c in conjuncts]
        self.smooth_lo = max(q[0] for q in parts)
        self.smooth_hi = max(q[1] for q in parts)
        self.delta = max(q[2] for q in parts)

        aux_syms, aux_exprs = [], []

        def lift(expr):
            aux_syms.append(ca.SX.sym(f"lse{len(aux_syms)}"))
            aux_exprs.append(expr)
            return aux_syms[-1]

        rho_terms = ca.vertcat(*[c.build(k, lift=lift, group=LIFT_GROUP) for c in conjuncts])
        n_aux, n_rho = len(aux_syms), rho_terms.shape[0]
        Y = ca.vertcat(*aux_syms) if aux_syms else ca.SX(0, 1)
        s = ca.SX.sym("s")

        g = [problem.g, s - rho_terms, Y - ca.vertcat(*aux_exprs) if n_aux else ca.SX(0, 1)]
        g_lb = [problem.g_lb, np.full(n_rho, -np.inf), np.zeros(n_aux)]
        g_ub = [problem.g_ub, np.zeros(n_rho), np.zeros(n_aux)]
        if problem.rho_min is not None:
            g.append(s)
            g_lb.append([problem.rho_min])
            g_ub.append([np.inf])
        self._lbg, self._ubg = np.concatenate(g_lb), np.concatenate(g_ub)

        w = ca.vertcat(z, s, Y)
        self._lbw = np.concatenate([problem.z_lb, [-np.inf], np.full(n_aux, -np.inf)])
        self._ubw = np.concatenate([problem.z_ub, [np.inf], np.full(n_aux, np.inf)])

        # Start values of s and the auxiliary variables from z: each auxiliary in terms of
        # the ones made before it.
        flat: list = []
        for expr in aux_exprs:
            flat.append(ca.substitute([expr], aux_syms[: len(flat)], flat)[0] if flat else expr)
        flat_terms = ca.substitute([rho_terms], aux_syms, flat)[0] if flat else rho_terms
        self._start = ca.Function(
            "start", [z, p], [ca.mmin(flat_terms), ca.vertcat(*flat) if flat else ca.SX(0, 1)]
        )
        self._smooth = ca.Function("smooth", [w, p], [ca.mmin(rho_terms)])

        opts = {**IPOPT_DEFAULTS, "ipopt.max_iter": max_iter, "ipopt.tol": tol, **(ipopt_options or {})}
        self._p_now = np.zeros(p.shape[0])
        self._iteration, self._deadline = 0, math.inf

        def hook(wk: np.ndarray) -> bool:
            self._iteration += 1
            if on_iterate is not None:
                on_iterate(self._iteration, wk[: self.n_z], float(wk[self.n_z]))
            if time.perf_counter() > self._deadline:
                return True
            return mode == "B" and stop_check(wk[: self.n_z], self._p_now)

        self._stop = _Stop(w.shape[0], self._lbg.size, p.shape[0], hook)
        opts["iteration_callback"] = self._stop
        opts["iteration_callback_ignore_errors"] = False
        nlp = {"x": w, "p": p, "f": -s + problem.cost, "g": ca.vertcat(*g)}
        self._solver = ca.nlpsol(name, "ipopt", nlp, opts)

    def start_point(self, z0: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The full start vector [z0, s0, aux0] with s0 the smooth value at z0."""
        s0, aux0 = self._start(z0, p)
        return np.concatenate([z0, [float(s0)], np.asarray(aux0).ravel()])

    @property
    def current_parameters(self) -> np.ndarray:
        """The parameters of the solve in progress (for iteration hooks)."""
        return self._p_now

    def smooth_value(self, w: np.ndarray, p: np.ndarray) -> float:
        return float(self._smooth(w, p))

    def solve(self, w0: np.ndarray, p: np.ndarray, *, lam_g0: np.ndarray | None = None,
              lam_x0: np.ndarray | None = None, z_lb: np.ndarray | None = None,
              z_ub: np.ndarray | None = None, g_lb: np.ndarray | None = None,
              g_ub: np.ndarray | None = None, deadline: float | None = None) -> NLPSolution:
        """Run IPOPT from w0 (see :meth:`start_point`) with parameters p. ``z_lb``/``z_ub``
        replace the bounds on z and ``g_lb``/``g_ub`` those of the problem's own constraints
        g for this run (to fix variables or drop constraints on the past, say). ``deadline``
        (``time.perf_counter()`` seconds): IPOPT stops at the first iterate after it."""
        self._p_now, self._iteration = np.asarray(p, dtype=float), 0
        self._deadline = math.inf if deadline is None else deadline
        extra = {}
        if lam_g0 is not None and lam_x0 is not None:
            extra = {"lam_g0": lam_g0, "lam_x0": lam_x0}
        lbw, ubw = self._lbw.copy(), self._ubw.copy()
        if z_lb is not None:
            lbw[: self.n_z] = z_lb
        if z_ub is not None:
            ubw[: self.n_z] = z_ub
        lbg, ubg = self._lbg.copy(), self._ubg.copy()
        n_g = self.problem.g.shape[0]
        if g_lb is not None:
            lbg[:n_g] = g_lb
        if g_ub is not None:
            ubg[:n_g] = g_ub
        sol = self._solver(x0=w0, p=p, lbx=lbw, ubx=ubw, lbg=lbg, ubg=ubg, **extra)
        stats = self._solver.stats()
        w = np.asarray(sol["x"]).ravel()
        return NLPSolution(
            w=w, z=w[: self.n_z], smooth=self.smooth_value(w, p), status=stats["return_status"],
            iterations=stats["iter_count"], lam_g=np.asarray(sol["lam_g"]).ravel(),
            lam_x=np.asarray(sol["lam_x"]).ravel(),
        )
