r"""The Smooth Operator: maximise smooth STL robustness with CasADi + IPOPT (dissertation Ch. 3).

Problem P_ρ (3.1), with multiple shooting over states x_1..x_N and inputs u_0..u_{N-1}:

.. math::

    \max_{u, x, s}\; s - \gamma \sum_k l(x_{k+1}, u_k)
    \quad\text{s.t.}\quad x_{k+1} = f(x_k, u_k),\; x \in X,\; u \in U,\;
    s \le \tilde\rho_j(x) \;\forall j,\; [s \ge \rho_{\min}]

where :math:`\tilde\rho_j` are the top-level conjuncts of the smooth robustness (the
top-level minimum is kept exact through the epigraph variable s; every other min/max is a
log-sum-exp with constant k). IPOPT runs with exact first and second derivatives.

Modes:
  * ``"R"`` maximises to a local optimum.
  * ``"B"`` stops at the first IPOPT iterate whose rolled-out trajectory (the inputs
    applied to the true dynamics from x0) has exact robustness > ``b_margin``. The smooth
    certificate ``ρ̃ > hi`` (see :mod:`groundstation.stl.smooth_value`) implies that too.

Every result reports the **exact** robustness of the rolled-out trajectory: that is the
number that counts; a result with exact ρ <= 0 is never reported as satisfying.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import casadi as ca
import numpy as np

from groundstation.stl.exact import robustness_at_start
from groundstation.robust_nlp import MODES, RobustnessNLP, RobustnessProblem, SolverStats, bounded_score
from groundstation.stl.spec import Spec
from groundstation.systems import DiscreteSystem

ELITE = 16  # samples kept per cross-entropy round


@dataclass
class SolveResult(SolverStats):
    """What one solve produced.

    Attributes:
        x: states x_0..x_N, shape (N+1, nx) (the inputs rolled out through the dynamics).
        u: inputs u_0..u_{N-1}, shape (N, nu).
        rho: exact robustness of ``x`` at t = 0 (what counts).
        rho_smooth: value of the smooth objective at the solution (min of the smooth conjuncts).
        delta: Theorem 3.1 bound |ρ - ρ̃| <= delta for the smooth expression used.
        smooth_lo, smooth_hi: one-sided bounds, -lo <= ρ̃ - ρ <= hi.
        satisfied: rho > 0.
        (and the solver facts of :class:`~groundstation.robust_nlp.SolverStats`)
    """

    x: np.ndarray
    u: np.ndarray
    rho: float
    rho_smooth: float
    delta: float
    smooth_lo: float
    smooth_hi: float
    lam_g: np.ndarray = field(default=None, repr=False)
    lam_x: np.ndarray = field(default=None, repr=False)
    w: np.ndarray = field(default=None, repr=False)

    @property
    def satisfied(self) -> bool:
        return bool(self.rho > 0)

    def summary(self) -> str:
        verdict = "satisfied" if self.satisfied else "NOT satisfied"
        return (
            f"mode {self.mode}: exact robustness {self.rho:.4f} ({verdict}); smooth "
            f"{self.rho_smooth:.4f}, bound δ_φ {self.delta:.4f}; IPOPT {self.status} after "
            f"{self.iterations} iterations, {self.starts} start(s); solve {self.solve_s * 1e3:.1f} ms, "
            f"build {self.build_s * 1e3:.1f} ms"
        )


class SmoothOperator:
    """Build once, solve many times (different x0, warm starts).

    Args:
        spec: grounded STL spec whose signals are the system's outputs.
        system: the discrete-time dynamics and bounds.
        N: number of steps; the trajectory has N+1 samples (needs N >= spec horizon).
        mode: "R" (maximise) or "B" (stop at the first satisfying iterate).
        k: log-sum-exp constant (larger = tighter, stiffer).
        gamma, stage_cost: optional control cost gamma * Σ stage_cost(x_{k+1}, u_k), a
            CasADi-compatible callable.
        rho_min: optional constraint on the smooth robustness, s >= rho_min.
        b_margin: mode B stops once the exact robustness exceeds this (metres).
        max_iter, tol: IPOPT limits.
        samples: size of the batch of sampled input sequences the initial guess is picked
            from (0: start from zero inputs). Needs finite input bounds.
        max_starts: how many distinct sampled starts to try, in order, while the result
            does not satisfy the spec (exact ρ <= b_margin).
        refine_rounds: cross-entropy rounds that refine the sampled batch (see
            :meth:`diverse_samples`); default min(3, 60 // N) in mode B, 0 in mode R.
    """

    def __init__(
        self,
        spec: Spec,
        system: DiscreteSystem,
        N: int,
        *,
        mode: str = "R",
        k: float = 50.0,
        gamma: float = 0.0,
        stage_cost: Callable | None = None,
        rho_min: float | None = None,
        b_margin: float = 0.0,
        max_iter: int = 300,
        tol: float = 1e-4,
        samples: int = 256,
        max_starts: int = 4,
        refine_rounds: int | None = None,
    ):
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        if N < spec.horizon_steps:
            raise ValueError(f"N = {N} steps is shorter than the formula's horizon ({spec.horizon_steps})")
        missing = set(spec.signals) - set(system.outputs)
        if missing:
            raise ValueError(f"the system has no output for signal(s) {sorted(missing)}")
        for name, comps in spec.signals.items():
            if len(system.outputs[name]) != len(comps):
                raise ValueError(
                    f"signal {name!r} has {len(comps)} components, the system output {len(system.outputs[name])}"
                )
        self.spec, self.system, self.N, self.mode, self.k = spec, system, N, mode, k
        self.b_margin, self.max_starts = b_margin, max_starts
        if refine_rounds is None:  # rounds are cheap next to IPOPT only for short horizons
            refine_rounds = min(3, 60 // N) if mode == "B" else 0
        self.refine_rounds = refine_rounds
        self.samples = samples if np.all(np.isfinite(system.u_lb)) and np.all(np.isfinite(system.u_ub)) else 0
        t_build = time.perf_counter()
        self._build(gamma, stage_cost, rho_min, max_iter, tol)
        self.build_s = time.perf_counter() - t_build

    # --- model --------------------------------------------------------------------------
    def _build(self, gamma, stage_cost, rho_min, max_iter, tol) -> None:
        sysm, N = self.system, self.N
        nx, nu = sysm.nx, sysm.nu
        U = ca.SX.sym("U", nu, N)
        X = ca.SX.sym("X", nx, N)  # x_1..x_N
        x0 = ca.SX.sym("x0", nx)
        Xall = ca.horzcat(x0, X)
        cost = 0.0
        if gamma:
            if stage_cost is None:
                raise ValueError("gamma > 0 needs a stage_cost(x, u)")
            cost = gamma * sum(stage_cost(X[:, i], U[:, i]) for i in range(N))
        problem = RobustnessProblem(
            spec=self.spec,
            z=ca.vertcat(ca.reshape(U, nu * N, 1), ca.reshape(X, nx * N, 1)),
            z_lb=np.concatenate([np.tile(sysm.u_lb, N), np.tile(sysm.x_lb, N)]),
            z_ub=np.concatenate([np.tile(sysm.u_ub, N), np.tile(sysm.x_ub, N)]),
            p=x0,
            signals={name: Xall[list(idx), :].T for name, idx in sysm.outputs.items()},
            g=ca.reshape(sysm.dynamics.map(N)(Xall[:, :N], U) - X, nx * N, 1),
            g_lb=np.zeros(nx * N), g_ub=np.zeros(nx * N),
            cost=cost, rho_min=rho_min,
        )
        self._n_u = nu * N
        self._nlp = RobustnessNLP(problem, k=self.k, mode=self.mode, max_iter=max_iter, tol=tol,
                                  stop_check=self._iterate_satisfies, name="smooth_operator")
        self.smooth_lo, self.smooth_hi, self.delta = (self._nlp.smooth_lo, self._nlp.smooth_hi,
                                                      self._nlp.delta)
        self._rollout = sysm.rollout_function(N)
        self._rollout_batch = sysm.batch_rollout(N)

    # --- solving ------------------------------------------------------------------------
    def rollout(self, x0: np.ndarray, u: np.ndarray) -> np.ndarray:
        """States x_0..x_N (N+1, nx) from inputs u (N, nu) applied to the dynamics."""
        return np.asarray(self._rollout(x0, u.T)).T

    def exact_robustness(self, x: np.ndarray) -> float:
        """Exact robustness at t = 0 of states x (N+1, nx)."""
        return float(robustness_at_start(self.spec, self.system.signals(x)))

    def _split(self, w: np.ndarray) -> np.ndarray:
        return w[: self._n_u].reshape(self.N, self.system.nu)  # column-major reshape of nu×N

    def _iterate_satisfies(self, z: np.ndarray, x0: np.ndarray) -> bool:
        u = np.clip(self._split(z), self.system.u_lb, self.system.u_ub)
        x = self.rollout(x0, u)
        if np.any(x < self.system.x_lb - 1e-9) or np.any(x > self.system.x_ub + 1e-9):
            return False
        rho = self.exact_robustness(x)
        if rho > self.b_margin and rho > self._best_b[0]:
            self._best_b = (rho, z.copy())
        return rho > self.b_margin

    def sample_inputs(self, rng: np.random.Generator) -> np.ndarray:
        """A batch of piecewise-constant input sequences, shape (samples, N, nu).

        Each has 1-3 segments with random switch times; each segment's input is uniform in
        the input box, each component snapped to a bound with probability 1/2 (bang-bang
        moves reach far), then the whole sequence is shrunk towards the box's middle by a
        log-uniform factor in [min(0.3, 6/N), 1]. Sample 0 is all zeros.
        """
        M, N, lb, ub = self.samples, self.N, self.system.u_lb, self.system.u_ub
        values = rng.uniform(lb, ub, size=(M, 3, lb.size))
        snap = rng.random(values.shape) < 0.5
        values = np.where(snap, np.where(rng.random(values.shape) < 0.5, lb, ub), values)
        n_segments = rng.integers(1, 4, size=M)
        switches = np.sort(rng.integers(1, max(N, 2), size=(M, 2)), axis=1)
        switches[n_segments < 3, 1] = N
        switches[n_segments < 2, 0] = N
        k = np.arange(N)
        segment = (k[None, :] >= switches[:, :1]).astype(int) + (k[None, :] >= switches[:, 1:])
        u = np.take_along_axis(values, segment[:, :, None], axis=1)
        # Long horizons: full-range inputs for N steps leave any bounded state set, so each
        # sequence is scaled towards the middle of the input box by a log-uniform factor.
        mid = (lb + ub) / 2
        scale = np.exp(rng.uniform(np.log(min(0.3, 6.0 / N)), 0.0, size=(M, 1, 1)))
        u = mid + scale * (u - mid)
        u[0] = 0.0
        return u

    def score_rollouts(self, x0: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rollouts X (M, N+1, nx) of inputs u (M, N, nu) and their scores (M,).

        The score is the exact robustness; a rollout leaving the state bounds scores at most
        minus its violation.
        """
        X = self._rollout_batch(x0, u)
        rho = robustness_at_start(self.spec, self.system.signals(X))
        return X, bounded_score(rho, X, self.system.x_lb, self.system.x_ub)

    def diverse_samples(self, x0: np.ndarray, rng: np.random.Generator, count: int,
                        rounds: int = 0) -> list[tuple[np.ndarray, float]]:
        """Up to ``count`` sampled input sequences, best score first, with distinct rollouts.

        After the first batch (:meth:`sample_inputs`), each of ``rounds`` cross-entropy
        rounds draws a new batch around the 16 best so far (Gaussian, σ = 15 % of the input
        range, halved each round); rounds stop early once a sample satisfies in mode B.
        Each pick after the first is the best-scoring sample whose rollout differs from every
        earlier pick by at least a quarter of the batch's spread (∞-norm over time), so
        restarts explore other homotopy classes (the other side of an obstacle, say).
        """
        u = self.sample_inputs(rng)
        X, score = self.score_rollouts(x0, u)
        lb, ub = self.system.u_lb, self.system.u_ub
        for r in range(rounds):
            if self.mode == "B" and score.max() > self.b_margin:
                break
            elite = u[np.argsort(score)[-ELITE:]]
            sigma = 0.15 * (ub - lb) * 0.5**r
            new = elite[rng.integers(0, ELITE, self.samples)]
            new = np.clip(new + rng.normal(size=new.shape) * sigma, lb, ub)
            X_new, score_new = self.score_rollouts(x0, new)
            u, X, score = (np.concatenate([u, new]), np.concatenate([X, X_new]),
                           np.concatenate([score, score_new]))
        spread = 0.25 * float(np.max(X.max(axis=(0, 1)) - X.min(axis=(0, 1))))
        picks: list[int] = []
        alive = np.ones(score.size, dtype=bool)
        while len(picks) < count and alive.any():
            best = int(np.argmax(np.where(alive, score, -np.inf)))
            picks.append(best)
            alive &= np.abs(X - X[best]).max(axis=(1, 2)) >= spread
        return [(u[i], float(score[i])) for i in picks]

    def initial_guess(self, x0: np.ndarray, u: np.ndarray | None = None) -> np.ndarray:
        """Start vector of the NLP from inputs u (N, nu) (default zero) rolled out from x0."""
        u = np.zeros((self.N, self.system.nu)) if u is None else np.asarray(u, float)
        x = np.clip(self.rollout(x0, u), self.system.x_lb, self.system.x_ub)
        return self._nlp.start_point(np.concatenate([u.ravel(), x[1:].ravel()]), x0)

    def solve(
        self,
        x0: Sequence[float],
        *,
        starts: Sequence[np.ndarray] | None = None,
        n_random_starts: int = 0,
        seed: int = 0,
        warm: SolveResult | None = None,
    ) -> SolveResult:
        """Solve from initial state ``x0`` (nx,).

        Starting points: ``warm`` (a previous result, multipliers included), else the given
        ``starts`` (input sequences (N, nu)), else the best of a batch of sampled input
        sequences (``samples``; zero inputs if 0); plus ``n_random_starts`` uniform random
        input sequences. The start with the best exact robustness wins. In mode B the search
        ends at the first satisfying point, which may be the sampled guess itself
        (``iterations == 0``, status ``"initial_guess_satisfies"``).
        """
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (self.system.nx,) or not np.all(np.isfinite(x0)):
            raise ValueError(f"x0 must be {self.system.nx} finite numbers, got {x0!r}")
        t0 = time.perf_counter()
        rng = np.random.default_rng(seed)
        inputs: list[np.ndarray | None] = [] if starts is None else [np.asarray(u, float) for u in starts]
        if warm is None and starts is None:
            picks = (self.diverse_samples(x0, rng, self.max_starts, self.refine_rounds) if self.samples
                     else [(None, -np.inf)])
            if self.mode == "B" and picks[0][1] > self.b_margin:
                return self._result(x0, self.initial_guess(x0, picks[0][0]), "initial_guess_satisfies",
                                    0, time.perf_counter() - t0)
            inputs += [u for u, _ in picks]
        inputs += [rng.uniform(self.system.u_lb, self.system.u_ub, size=(self.N, self.system.nu))
                   for _ in range(n_random_starts)]

        def starting_points():  # made one at a time: later ones only when a start fails
            if warm is not None:
                yield warm.w, {"lam_g0": warm.lam_g, "lam_x0": warm.lam_x}
            for u in inputs:
                yield self.initial_guess(x0, u), {}

        best: SolveResult | None = None
        iterations = 0
        for n, (w0, extra) in enumerate(starting_points(), start=1):
            result = self._solve_one(x0, w0, extra)
            iterations += result.iterations
            if best is None or result.rho > best.rho:
                best = result
            if best.rho > self.b_margin:
                break  # satisfied: further starts only run when a start fails
        best.iterations, best.starts = iterations, n
        best.solve_s = time.perf_counter() - t0
        return best

    def _solve_one(self, x0: np.ndarray, w0: np.ndarray, extra: dict) -> SolveResult:
        self._best_b = (-np.inf, None)
        sol = self._nlp.solve(w0, x0, **extra)
        w = sol.w
        if self.mode == "B" and self._best_b[1] is not None:
            w = self._nlp.start_point(self._best_b[1], x0)
        result = self._result(x0, w, sol.status, sol.iterations, 0.0)
        result.lam_g, result.lam_x = sol.lam_g, sol.lam_x
        return result

    def _result(self, x0: np.ndarray, w: np.ndarray, status: str, iterations: int,
                solve_s: float) -> SolveResult:
        u = np.clip(self._split(w), self.system.u_lb, self.system.u_ub)
        x = self.rollout(x0, u)
        return SolveResult(
            x=x, u=u, rho=self.exact_robustness(x), rho_smooth=self._nlp.smooth_value(w, x0),
            delta=self.delta, smooth_lo=self.smooth_lo, smooth_hi=self.smooth_hi,
            mode=self.mode, status=status, iterations=iterations,
            solve_s=solve_s, build_s=self.build_s, starts=1, w=w,
        )
