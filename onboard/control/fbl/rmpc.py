r"""The FBL-RMPC: a contract-choosing tube MPC on the feedback-linearised chain.

Every period h, from the estimate ẑ = T(x̂) of the contract in hand:

1. **Reach sets** (online reachability): the true z lies in R₀ = (ẑ ⊕ E_cur) ∩ Z; z over
   the next period lies in H_j, the chain's reachable hull from R_j with ż_n anywhere in its
   possible range (interval arithmetic, exact for the chain's polynomials); R_{j+1} = its
   end ∩ Z. Each R_j is also intersected with the previous period's R_{j+1} (both enclose the
   true state), so the sets only shrink as time passes (that keeps the input bounds nested,
   which recursive feasibility needs).
2. **Input bounds on v**, inner-approximated from the reach sets: v_j must keep
   u = (v − φ(ẑ))/γ(ẑ) in U for every estimate the inner loop can see in period j
   (ẑ ∈ H_j ⊕ E): v_j ∈ [sup (φ + γ u_lo), inf (φ + γ u_hi)] over that box (interval
   enclosures: sound, possibly conservative). Steps beyond the reach horizon use the
   global range, which the terminal set respects.
3. **Tightening** per contract c: the nominal z̄ (kept from period to period, z̄⁺ = A z̄ + B v̄)
   and the true state differ by d ∈ D_k, a sum of boxes through linear maps held as its
   supports along r Φ^j (``past[r, j]``, rows r = e_1..e_n, K; design.py). One period adds
   the contract in hand's box: past_{k+1}[r, j] = past_k[r, j+1] + |r Φ^j G_cur|·1, exact.
   The support of D_{k+j} under contract c is past_{k+1}[r, j−1] + Σ_{i<j−1} |r Φ^i G_c|·1.
   State rows: z̄_j ∈ Z ⊖ that; input rows (the applied v = v̄ + K (ẑ − z̄)):
   v̄_0 ∈ V₀ − K (ẑ − z̄) exactly, v̄_j ∈ V_j ⊖ (supp_K D_{k+j} + |K| E_c) for j ≥ 1;
   terminal z̄_N ∈ z* + Ω. Keeping c, the next period's tightening is this one shifted, exactly
   (recursive feasibility).
4. **Choice**: each contract's QP min Σ ‖z̄_j − z*‖²_Q + r v̄_j² + ‖z̄_N − z*‖²_P is solved; the
   contract with the least cost + α π_c is chosen, its first input applied, its knob used
   for the next estimate. If none is feasible (never expected: the previous choice's shifted
   plan stays feasible), the previous plan shifted is checked against this period's
   constraints and applied: a feasible decision if it meets them (the solver misjudged a
   borderline problem), otherwise an infeasible step, counted.

The linearising inner loop (u from v and the current estimate, every ``inner_period_s``)
is :meth:`FblRmpc.input_for`; the MPC decides v once per period.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import daqp
import numpy as np

from onboard.control.fbl.design import FblDesign
from onboard.control.fbl.interval import Interval, as_interval

DAQP_OPTIMAL = 1  # DAQP's exit flag for an optimal solution


@dataclass
class FblDecision:
    """One period's decision: v to hold, the contract chosen for the next estimate."""

    v: float
    contract: int
    feasible: bool
    costs: np.ndarray  # (S,) cost + α π per contract (inf where infeasible)
    decision_s: float
    shifted: bool = False  # the solver found nothing; the previous plan, shifted, was checked feasible


@dataclass
class FblMemory:
    """What the controller carries from period to period."""

    z_nominal: np.ndarray  # (n,) z̄_k
    past: np.ndarray  # (n+1, L) supports of the deviation set D_k along r Φ^j
    contract: int  # the contract whose estimate is in hand
    reach: np.ndarray | None = None  # (N+1, 2, n) last period's reach boxes R_0..R_N
    plan_v: np.ndarray | None = None  # previous plan's v̄ (N,)


class CondensedQP:
    """The MPC's QP in the inputs alone (z̄ = Λ z̄₀ + Γ v̄), solved by DAQP.

    Variables: v̄_0..v̄_{N−1}, in units of the global v range. Rows (the same for every
    contract, only their bounds differ): the states z̄_1..z̄_N (per component, in units of
    Z's half-widths), the inputs, the terminal rows V⁻¹ z̄_N; each row scaled to unit
    ∞-norm. Cost Σ_{j=1..N} ‖z̄_j − z*‖² (Q, the last P) + r ‖v̄‖². A dense dual active-set
    solver made for embedded MPC: the problems are small (N variables) and often have many
    active rows, where OSQP's ADMM needed thousands of iterations (p99 about 12 000 on the
    manipulator).
    """

    def __init__(self, d: FblDesign) -> None:
        n, N = d.n, d.cfg.horizon
        self.n, self.N = n, N
        powers = [np.linalg.matrix_power(d.A, j) for j in range(N + 1)]
        gamma = np.zeros((N * n, N))
        for j in range(N):
            for i in range(j + 1):
                gamma[j * n:(j + 1) * n, i] = powers[j - i] @ d.B
        self.free_map = np.vstack(powers[1:])  # (N n, n): Λ
        weights = np.kron(np.eye(N), np.diag(d.cfg.q))
        weights[-n:, -n:] = d.P_terminal
        self.weights, self.gamma = weights, gamma
        self.v_scale = max(-d.v_global.lo, d.v_global.hi)
        self.z_scale = np.tile(0.5 * (d.system.z_hi - d.system.z_lo), N)
        rows = np.vstack([gamma * self.v_scale / self.z_scale[:, None], np.eye(N), d.V_inv @ gamma[-n:] * self.v_scale])
        self.row_scale = 1.0 / np.abs(rows).max(axis=1)
        self.rows = np.ascontiguousarray(rows * self.row_scale[:, None])  # (m, N) acting on scaled inputs
        self.hessian = 2.0 * (gamma.T @ weights @ gamma + d.cfg.r * np.eye(N)) * self.v_scale ** 2
        self.V_inv, self.setpoint = d.V_inv, np.tile(d.setpoint, N)
        self.beta, self.star_modal = d.beta, d.V_inv @ d.setpoint

    def bounds(self, z0: np.ndarray, state_lo: np.ndarray, state_hi: np.ndarray, v_lo: np.ndarray,
               v_hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Row bounds (scaled) for the nominal start z0 (n,), state bounds (N, n) on z̄_1..z̄_N,
        input bounds (N,) on v̄."""
        free = self.free_map @ z0
        term = self.V_inv @ free[-self.n:]
        lo = np.concatenate([(state_lo.ravel() - free) / self.z_scale, v_lo / self.v_scale,
                             self.star_modal - self.beta - term])
        hi = np.concatenate([(state_hi.ravel() - free) / self.z_scale, v_hi / self.v_scale,
                             self.star_modal + self.beta - term])
        return lo * self.row_scale, hi * self.row_scale

    def solve(self, z0: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[bool, float, np.ndarray | None]:
        """(solved, cost Σ_{j ≥ 1} ‖z̄_j − z*‖² + r ‖v̄‖², v̄ (N,))."""
        if np.any(lo > hi):
            return False, np.inf, None
        offset = self.free_map @ z0 - self.setpoint
        g = 2.0 * self.gamma.T @ self.weights @ offset * self.v_scale
        x, cost, flag, _ = daqp.solve(self.hessian, g, self.rows, hi, lo)
        if flag != DAQP_OPTIMAL:
            return False, np.inf, None
        return True, float(cost) + float(offset @ self.weights @ offset), np.asarray(x) * self.v_scale

    def violation(self, v: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
        """The largest violation of the rows by the plan v (N,), in scaled row units (0: feasible)."""
        ax = self.rows @ (v / self.v_scale)
        return float(max(0.0, np.max(lo - ax), np.max(ax - hi)))


def unconstrained_cost(d: FblDesign) -> np.ndarray:
    """(n, n) M with (z̄_0 − z*)ᵀ M (z̄_0 − z*) the least cost without constraints (Riccati
    recursion over the horizon from the terminal weight; no stage-0 state term). The chain is
    the same about any setpoint (A z* = z*, v* = 0)."""
    Q, r, A, B = np.diag(d.cfg.q), d.cfg.r, d.A, d.B[:, None]
    P = d.P_terminal
    for _ in range(d.cfg.horizon):
        gain = np.linalg.solve(r + B.T @ P @ B, B.T @ P @ A)
        P = Q + A.T @ P @ A - A.T @ P @ B @ gain
    return P - Q


class FblRmpc:
    """The online controller of one design (shared by any number of runs: its state is
    the :class:`FblMemory` each call takes and returns)."""

    def __init__(self, d: FblDesign) -> None:
        self.d = d
        self.qp = CondensedQP(d)
        n = d.n
        self._z_lo, self._z_hi = d.system.z_lo, d.system.z_hi
        self._wide_lo = np.array([b.lo for b in d.z_wide], float)
        self._wide_hi = np.array([b.hi for b in d.z_wide], float)
        self._costs = np.array([c.cost for c in d.contracts], float)
        self._absK = np.abs(d.K)
        self._by_cost = [int(c) for c in np.argsort(self._costs, kind="stable")]
        self._unconstrained = unconstrained_cost(d)
        N = d.cfg.horizon
        self._future = np.concatenate([np.zeros((len(d.contracts), n + 1, 1)),
                                       np.cumsum(d.step_support[:, :, :N - 1], axis=2)], axis=2)  # (S, n+1, N)
        self._n = n
        # The chain over one period: z(h) = z + drift z + B ν, drift = A − I holding the Taylor
        # weights h^l/l! of z_{i+l}, B those of ż_n; all ≥ 0.
        self._drift = d.A - np.eye(n)

    def start(self, z_hat: np.ndarray, contract: int) -> FblMemory:
        """Memory at the first period: the nominal starts at the estimate."""
        z_hat = np.asarray(z_hat, float)
        return FblMemory(z_nominal=z_hat.copy(), past=self.d.start_support[contract].copy(), contract=contract)

    # Online reachability.

    def reach(self, z_hat: np.ndarray, error_now: np.ndarray, previous: np.ndarray | None
              ) -> tuple[np.ndarray, np.ndarray]:
        """(R, H): R (N+1, 2, n) the boxes (lo, hi) of z at steps 0..N, H (N, 2, n) their hulls
        over each period (see the module docstring). ``previous``: last period's R.

        The chain from a box with ż_n ∈ v_all: z_i(t) = Σ_l z_{i+l} t^l/l! + ν t^{n−i}/(n−i)!.
        At t = h each term l ≥ 1 ranges over [a T, b T] for its factor's interval [a, b] and
        T = h^l/l!; over t ∈ [0, h] over [min(0, a T), max(0, b T)] (t^l ≥ 0). A box that
        does not meet its bound (the state is already outside) is kept as it is."""
        N = self.d.cfg.horizon
        A, T, b_v = self.d.A, self._drift, self.d.B
        v_lo, v_hi = float(self.d.v_all.lo), float(self.d.v_all.hi)
        R = np.empty((N + 1, 2, self._n))
        H = np.empty((N, 2, self._n))

        def within(lo, hi, b_lo, b_hi):
            c_lo, c_hi = np.maximum(lo, b_lo), np.minimum(hi, b_hi)
            return (lo, hi) if (c_lo > c_hi).any() else (c_lo, c_hi)

        lo, hi = within(z_hat - error_now, z_hat + error_now, self._z_lo, self._z_hi)
        for j in range(N + 1):
            if previous is not None and j + 1 < len(previous):
                lo, hi = within(lo, hi, previous[j + 1, 0], previous[j + 1, 1])
            R[j, 0], R[j, 1] = lo, hi
            if j == N:
                break
            # All weights are ≥ 0, so each bound maps through them on its own.
            H[j, 0], H[j, 1] = within(lo + T @ np.minimum(lo, 0.0) + b_v * min(v_lo, 0.0),
                                      hi + T @ np.maximum(hi, 0.0) + b_v * max(v_hi, 0.0),
                                      self._wide_lo, self._wide_hi)
            lo, hi = within(A @ lo + b_v * v_lo, A @ hi + b_v * v_hi, self._z_lo, self._z_hi)
        return R, H

    def v_bounds(self, H: np.ndarray, error_first: np.ndarray, errors_later: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi), each (S, N): bounds on the applied v per contract (its estimates from
        step 1 on, ``errors_later`` (S, n)) and step (see the module docstring)."""
        sysm = self.d.system
        S, N, n = len(errors_later), len(H), self._n
        box_lo, box_hi = H[:, 0], H[:, 1]  # (N, n)
        err = np.broadcast_to(errors_later[:, None, :], (S, N, n)).copy()
        err[:, 0, :] = error_first
        z = [Interval(box_lo[None, :, i] - err[:, :, i], box_hi[None, :, i] + err[:, :, i]) for i in range(n)]
        lo = np.asarray(as_interval(sysm.v_range(z, sysm.u_lo)).hi, float)
        hi = np.asarray(as_interval(sysm.v_range(z, sysm.u_hi)).lo, float)
        lo = np.broadcast_to(lo, (S, N))
        hi = np.broadcast_to(hi, (S, N))
        return np.maximum(lo, self.d.v_global.lo), np.minimum(hi, self.d.v_global.hi)

    # The decision.

    def decide(self, z_hat: np.ndarray, mem: FblMemory, only: int | None = None) -> tuple[FblDecision, FblMemory]:
        """One period: the v to hold and the contract for the next estimate; the next memory.

        ``only``: consider that contract alone (the fixed-setting baseline)."""
        t0 = time.perf_counter()
        d, n = self.d, self._n
        z_hat = np.asarray(z_hat, float)
        if z_hat.shape != (n,) or not np.all(np.isfinite(z_hat)):
            raise ValueError(f"FBL-RMPC: the estimate ẑ must be {n} finite numbers, got {z_hat!r}")
        cur = mem.contract
        E_cur = d.error_z[cur]
        R, H = self.reach(z_hat, E_cur, mem.reach)
        feedback = float(d.K @ (z_hat - mem.z_nominal))
        past_next = np.concatenate([mem.past[:, 1:], np.zeros((n + 1, 1))], axis=1) + d.step_support[cur]
        # Cheapest contract first; a further one is solved only if it can still win: its cost is
        # at least the unconstrained optimum from z̄_k (the same for every contract).
        considered = self._by_cost if only is None else [only]
        offset = mem.z_nominal - d.setpoint
        floor = float(offset @ self._unconstrained @ offset)
        v_lo_all, v_hi_all = self.v_bounds(H, E_cur, d.error_z)
        costs = np.full(len(d.contracts), np.inf)
        plans: list[np.ndarray | None] = [None] * len(d.contracts)
        rows_cur = None
        for c in considered:
            if floor + d.cfg.alpha * self._costs[c] >= costs.min():
                continue
            lo, hi = self._rows_for(c, mem.z_nominal, past_next, v_lo_all[c], v_hi_all[c], feedback)
            if c == cur:
                rows_cur = (lo, hi)
            ok, cost, v = self.qp.solve(mem.z_nominal, lo, hi)
            if ok:
                costs[c] = cost + d.cfg.alpha * self._costs[c]
                plans[c] = v
        best = int(np.argmin(costs))
        feasible = bool(np.isfinite(costs[best]))
        shifted = False
        if feasible:
            plan = plans[best]
        else:
            # The solver found no contract feasible. The previous choice's plan, shifted, is
            # feasible in exact arithmetic; on a borderline problem a solver can misjudge that.
            # If the shifted plan meets this period's constraints (within 1e-6 of a row's
            # scale) it is applied as a feasible decision, otherwise the step is infeasible
            # and it is applied anyway.
            best = cur
            plan = self.shifted_plan(mem)
            if rows_cur is None and only in (None, cur):
                rows_cur = self._rows_for(cur, mem.z_nominal, past_next, v_lo_all[cur], v_hi_all[cur], feedback)
            if rows_cur is not None and mem.plan_v is not None:
                feasible = shifted = self.qp.violation(plan, *rows_cur) <= 1e-6
        v_bar = float(plan[0])
        nxt = FblMemory(z_nominal=d.A @ mem.z_nominal + d.B * v_bar, past=past_next, contract=best, reach=R,
                        plan_v=plan)
        dec = FblDecision(v=v_bar + feedback, contract=best, feasible=feasible, costs=costs, shifted=shifted,
                          decision_s=time.perf_counter() - t0)
        return dec, nxt

    def shifted_plan(self, mem: FblMemory) -> np.ndarray:
        """(N,) the previous plan's inputs from its second on, then the terminal law's input."""
        d, N = self.d, self.d.cfg.horizon
        if mem.plan_v is None:
            return np.zeros(N)
        plan = np.append(mem.plan_v[1:], 0.0)
        z = mem.z_nominal.copy()
        for j in range(N - 1):
            z = d.A @ z + d.B * plan[j]
        plan[-1] = float(d.K @ (z - d.setpoint))
        return plan

    def _rows_for(self, c: int, z_nominal: np.ndarray, past_next: np.ndarray, v_lo: np.ndarray,
                  v_hi: np.ndarray, feedback: float) -> tuple[np.ndarray, np.ndarray]:
        """The QP's row bounds for contract c (see the module docstring, step 3)."""
        d, N, n = self.d, self.d.cfg.horizon, self._n
        support = past_next[:, :N] + self._future[c] + d.tail[:, None]  # (n+1, N): D_{k+1..k+N}
        dev = support[:n].T  # (N, n)
        inp_tight = np.concatenate([[0.0], support[n, :N - 1] + self._absK @ d.error_z[c]])
        lo, hi = v_lo + inp_tight, v_hi - inp_tight
        lo[0], hi[0] = v_lo[0] - feedback, v_hi[0] - feedback
        return self.qp.bounds(z_nominal, self._z_lo + dev, self._z_hi - dev, lo, hi)

    def input_for(self, z_hat_now, v: float):
        """The linearising law u = (v − φ(ẑ))/γ(ẑ) at the latest estimate (inner loop)."""
        return self.d.system.linearising_input(z_hat_now, v)
