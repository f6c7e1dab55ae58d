r"""One setting's tube-MPC quadratic program, built once and updated in place (OSQP).

Per axis the variables are the nominal states x_1..x_N (n each) and inputs v_0..v_{N−1};
the three axes are independent blocks of one problem. Rows per axis:

* dynamics: x_1 − B2⁰ v_0 = A z_0 + B1⁰ v_{−1};  x_{j+1} − A x_j − B1 v_{j−1} − B2 v_j = 0
  (step 0 with the delay of the setting whose estimate is in hand, B2⁰ updated in place
  when it changes; later steps with this setting's delay);
* position: lo_j ≤ p_j ≤ hi_j, the tube and the workspace, tightened (j = 1..N);
* input: lo_j ≤ v_j ≤ hi_j (step 0 exact, later steps tightened);
* terminal: T (x_N, v_{N−1}) within ±β of T ξref_N (hard problem only);
* soft problem: slacks s_j ≥ 0 on the position rows (p_j − s_j ≤ hi_j, p_j + s_j ≥ lo_j)
  with cost ``slack_weight`` per metre, and no terminal set.

Cost: Σ_j ‖x_j − xref_j‖²_Q (Q_N = q_terminal_factor·Q at j = N) + Σ_j r (v_j − uref_j)².
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from onboard.control.config import ControllerConfig
from onboard.control.ingredients import AXES, SettingIngredients

INF = 1e30
_SOLVED = (osqp.SolverStatus.OSQP_SOLVED,)
# The soft problem is always feasible (slacks): an unconverged iterate is still a usable control.
_SOFT_USABLE = (osqp.SolverStatus.OSQP_SOLVED_INACCURATE, osqp.SolverStatus.OSQP_MAX_ITER_REACHED,
                osqp.SolverStatus.OSQP_TIME_LIMIT_REACHED)


@dataclass
class QPResult:
    """One solve: ``ok`` (a solution within tolerance), the cost including its constant."""

    ok: bool
    status: str
    cost: float
    X: np.ndarray | None  # (3, N, n) nominal states x_1..x_N
    V: np.ndarray | None  # (3, N) nominal inputs v_0..v_{N−1}
    slack_max_m: float
    iterations: int
    solve_s: float


class TubeQP:
    """The QP of one setting; ``soft`` adds slacks on the tube and drops the terminal set."""

    def __init__(self, ing: SettingIngredients, cfg: ControllerConfig, soft: bool = False) -> None:
        self.ing, self.cfg, self.soft = ing, cfg, soft
        N, n = cfg.horizon, ing.A_aug.shape[1] - 1
        m = n + 1
        self.N, self.n, self.m = N, n, m
        self.nx = N * n
        self.nvar = N * n + N + (N if soft else 0)  # per axis
        blocks = [self._axis_rows(ing.A[a], ing.B1[a], ing.B2[a], ing.T[a]) for a in range(AXES)]
        self.rows_axis = blocks[0].shape[0]
        full = sp.block_diag([sp.csc_matrix(b) for b in blocks], format="csc")
        self._A = full
        self._b2_idx = np.array([self._csc_index(full, a * self.rows_axis + i, a * self.nvar + self.nx)
                                 for a in range(AXES) for i in range(n)])
        self._A.data[self._b2_idx] = -ing.B2.ravel()
        self._b2_current = ing.B2.copy()

        w = np.zeros(self.nvar)
        q_state = np.zeros(n)
        q_state[0], q_state[1] = cfg.q_position, cfg.q_velocity
        for j in range(N):
            w[j * n:(j + 1) * n] = q_state * (cfg.q_terminal_factor if j == N - 1 else 1.0)
        w[self.nx:self.nx + N] = cfg.r_input
        if soft:
            w[self.nx + N:] = 1e-3  # a little curvature on the slacks
        self.weights = np.tile(w, AXES)
        P = sp.diags(2.0 * self.weights, format="csc")
        self._q_slack = np.zeros(self.nvar)
        if soft:
            self._q_slack[self.nx + N:] = cfg.slack_weight
        self.prob = osqp.OSQP()
        # The soft problem is the fallback: millimetres are precise enough, and it must answer
        # well within the period (it holds the interpreter while it solves).
        limits = {"time_limit": 0.3 * cfg.period_s} if soft else {}
        eps = max(cfg.osqp_eps, 1e-3) if soft else cfg.osqp_eps
        self.prob.setup(P, np.zeros(AXES * self.nvar), self._A, -np.ones(AXES * self.rows_axis),
                        np.ones(AXES * self.rows_axis), warm_starting=True, polishing=False,
                        eps_abs=eps, eps_rel=eps,
                        max_iter=cfg.osqp_max_iter * (10 if soft else 1), **limits,
                        check_termination=10, adaptive_rho_interval=25, verbose=False)
        self._last_x: np.ndarray | None = None

    def _axis_rows(self, A: np.ndarray, B1: np.ndarray, B2: np.ndarray, T: np.ndarray) -> np.ndarray:
        """One axis's constraint rows (dynamics, position, input, terminal or slacks)."""
        N, n, m = self.N, self.n, self.m
        rows = []
        dyn = np.zeros((N * n, self.nvar))
        for j in range(N):
            r = slice(j * n, (j + 1) * n)
            dyn[r, j * n:(j + 1) * n] = np.eye(n)
            if j > 0:
                dyn[r, (j - 1) * n:j * n] = -A
                dyn[r, self.nx + j - 1] = -B1
            dyn[r, self.nx + j] = -B2  # step 0: replaced by the current step's B2
        rows.append(dyn)
        pos = np.zeros((N, self.nvar))
        for j in range(N):
            pos[j, j * n] = 1.0
        inp = np.zeros((N, self.nvar))
        inp[:, self.nx:self.nx + N] = np.eye(N)
        if self.soft:
            s0 = self.nx + N
            upper, lower = pos.copy(), pos.copy()
            upper[:, s0:s0 + N] = -np.eye(N)
            lower[:, s0:s0 + N] = np.eye(N)
            slack = np.zeros((N, self.nvar))
            slack[:, s0:s0 + N] = np.eye(N)
            rows += [upper, lower, inp, slack]
        else:
            term = np.zeros((m, self.nvar))
            term[:, (N - 1) * n:N * n] = T[:, :n]
            term[:, self.nx + N - 1] = T[:, n]
            rows += [pos, inp, term]
        out = np.vstack(rows)
        out[:n, self.nx] = np.where(B2 == 0, 1.0, -B2)  # keep the step-0 B2 entries structurally
        return out

    @staticmethod
    def _csc_index(A: sp.csc_matrix, row: int, col: int) -> int:
        start, end = A.indptr[col], A.indptr[col + 1]
        hit = np.nonzero(A.indices[start:end] == row)[0]
        if len(hit) != 1:
            raise RuntimeError(f"entry ({row}, {col}) is not in the sparsity pattern")
        return int(start + hit[0])

    def set_step0(self, step0: SettingIngredients) -> None:
        """Use the current step's delay for the first transition (B2⁰); refactors if it changed."""
        if not np.array_equal(step0.B2, self._b2_current):
            self._b2_current = step0.B2.copy()
            self.prob.update(Ax=-step0.B2.ravel(), Ax_idx=self._b2_idx)

    def solve(self, z0: np.ndarray, v_prev: np.ndarray, step0: SettingIngredients,
              x_ref: np.ndarray, u_ref: np.ndarray, pos_lo: np.ndarray, pos_hi: np.ndarray,
              inp_lo: np.ndarray, inp_hi: np.ndarray, xi_ref_N: np.ndarray | None) -> QPResult:
        """Solve from nominal z0 (3, n) with held nominal input v_prev (3,); the first
        transition with the model of ``step0`` (the setting whose estimate is in hand).

        x_ref (3, N, n) and u_ref (3, N) are the references of x_1..x_N and v_0..v_{N−1};
        pos_lo/hi (3, N) bound p_1..p_N; inp_lo/hi (3, N) bound v_0..v_{N−1};
        xi_ref_N (3, m) the terminal reference (x_N, u_{N−1}) (hard problem).
        """
        N, n = self.N, self.n
        if np.any(pos_lo > pos_hi) or np.any(inp_lo > inp_hi):
            return QPResult(False, "tightened constraints empty", np.inf, None, None, np.inf, 0, 0.0)
        self.set_step0(step0)
        dyn = np.zeros((AXES, N * n))
        dyn[:, :n] = np.einsum("aij,aj->ai", step0.A, z0) + v_prev[:, None] * step0.B1
        parts = [x_ref.reshape(AXES, -1), u_ref] + ([np.zeros((AXES, N))] if self.soft else [])
        ref = np.concatenate(parts, axis=1)
        w = self.weights.reshape(AXES, self.nvar)
        q = -2.0 * w * ref + self._q_slack
        const = float(np.sum(w * ref * ref))
        if self.soft:
            inf = np.full((AXES, N), INF)
            lo = np.concatenate([dyn, -inf, pos_lo, inp_lo, np.zeros((AXES, N))], axis=1)
            hi = np.concatenate([dyn, pos_hi, inf, inp_hi, inf], axis=1)
        else:
            center = np.einsum("aij,aj->ai", self.ing.T, xi_ref_N)
            lo = np.concatenate([dyn, pos_lo, inp_lo, center - self.ing.beta], axis=1)
            hi = np.concatenate([dyn, pos_hi, inp_hi, center + self.ing.beta], axis=1)
        # The extension object directly: OSQP.update/solve add ~40 µs of Python per call
        # (bounds clipping, a derivative cache, a result namespace), a tenth of a decision.
        solver = self.prob._solver
        solver.update_data_vec(q=q.ravel(), l=np.maximum(lo.ravel(), -INF), u=np.minimum(hi.ravel(), INF))
        if self._last_x is not None:
            solver.warm_start(self._shifted(self._last_x), None)
        start = time.perf_counter()
        solver.solve()
        elapsed = time.perf_counter() - start
        info = solver.info
        usable = info.status_val in _SOLVED or (
            self.soft and info.status_val in _SOFT_USABLE and np.all(np.isfinite(solver.solution.x)))
        if not usable:
            self._last_x = None
            return QPResult(False, info.status, np.inf, None, None, np.inf, info.iter, elapsed)
        self._last_x = np.array(solver.solution.x)
        x = self._last_x.reshape(AXES, self.nvar)
        X = x[:, :self.nx].reshape(AXES, N, n)
        V = x[:, self.nx:self.nx + N]
        slack = float(x[:, self.nx + N:].max()) if self.soft else 0.0
        return QPResult(True, info.status, float(info.obj_val) + const, X, V, slack, info.iter, elapsed)

    def _condensed(self, step0: SettingIngredients) -> tuple[np.ndarray, ...]:
        """The dynamics condensed with ``step0``'s first transition, per axis (leading axis 3):
        X = F z0 + f v_prev + M V (X the stacked x_1..x_N, V = v_0..v_{N−1}), the state and input
        weights, and the inverse of the unconstrained Hessian H = Mᵀ W_x M + W_u. Cached per
        step-0 setting (:meth:`condense_for` builds them ahead)."""
        cache = self.__dict__.setdefault("_condensed_cache", {})
        if step0.index not in cache:
            N, n, g = self.N, self.n, self.ing
            F, f, M = np.zeros((AXES, N * n, n)), np.zeros((AXES, N * n)), np.zeros((AXES, N * n, N))
            F[:, :n], f[:, :n], M[:, :n, 0] = step0.A, step0.B1, step0.B2
            for j in range(1, N):
                r, q = slice(j * n, (j + 1) * n), slice((j - 1) * n, j * n)
                F[:, r] = np.einsum("aij,ajk->aik", g.A, F[:, q])
                f[:, r] = np.einsum("aij,aj->ai", g.A, f[:, q])
                M[:, r] = np.einsum("aij,ajk->aik", g.A, M[:, q])
                M[:, r, j - 1] += g.B1
                M[:, r, j] += g.B2
            w = self.weights.reshape(AXES, self.nvar)
            wx, wu = w[:, :self.nx], w[:, self.nx:self.nx + N]
            H = np.einsum("axi,ax,axj->aij", M, wx, M) + np.stack([np.diag(u) for u in wu])
            cache[step0.index] = (F, f, M, wx, wu, np.linalg.inv(H))
        return cache[step0.index]

    def condense_for(self, settings: list[SettingIngredients]) -> None:
        """Build the condensed dynamics for each of ``settings`` as the step-0 setting now,
        so that no decision pays for it."""
        for g in settings:
            self._condensed(g)

    def unconstrained_cost(self, z0: np.ndarray, v_prev: np.ndarray, step0: SettingIngredients,
                           x_ref: np.ndarray, u_ref: np.ndarray) -> float:
        """The least cost of this problem without its inequality rows (the dynamics alone,
        arguments as :meth:`solve`): a lower bound of the constrained optimum, so a setting
        whose bound plus its constant term cannot beat the best total found need not be solved."""
        F, f, M, wx, wu, H_inv = self._condensed(step0)
        d = np.einsum("axi,ai->ax", F, z0) + f * v_prev[:, None] - x_ref.reshape(AXES, -1)
        g = np.einsum("axj,ax->aj", M, wx * d) - wu * u_ref
        return float(np.sum(wx * d * d) + np.sum(wu * u_ref * u_ref) - np.einsum("ai,aij,aj->", g, H_inv, g))

    def _shifted(self, x: np.ndarray) -> np.ndarray:
        """The previous solution moved one step ahead (last step repeated): a warm start."""
        N, n = self.N, self.n
        out = x.reshape(AXES, self.nvar).copy()
        X = out[:, :self.nx].reshape(AXES, N, n)
        X[:, :-1] = X[:, 1:].copy()
        V = out[:, self.nx:self.nx + N]
        V[:, :-1] = V[:, 1:].copy()
        out[:, :self.nx] = X.reshape(AXES, -1)
        return out.ravel()
