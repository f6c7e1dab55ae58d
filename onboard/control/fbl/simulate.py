r"""Closed-loop runs of the FBL-RMPC on the true nonlinear system, many seeded runs at once.

Per run: the initial state is drawn with z uniform in ``start_fraction`` × Z, the same for
every controller compared (redrawn while the first decision of any of them is infeasible:
that start is outside a controller's feasible set, not a failure; redraws are counted).
Every period h the estimator of the contract in hand gives
x̂ = x + e, e drawn per component uniformly in [−ε, ε] or, with probability ``vertex_share``,
at ±ε (the worst case); e is held over the period, and the inner loop sees x(t) + e at its
rate. The input-matched disturbance w is drawn uniformly in [−w_max, w_max] per period. The
plant ẋ = f(x) + g(x)(u + w) is integrated with RK4 at the inner period, u held over it.

Counted: a constraint violation is a sample where the true z = T(x) leaves Z, or an inner
step whose u leaves U (beyond 1e-6 of the bound: OSQP's tolerance); an infeasible step is a
period where no contract's QP was feasible (in the first, the start's own test says it was:
the same decision). The estimator's energy is Σ π h of the settings whose estimates were used. J is the mean over runs of
Σ_k (‖z_k − z*‖²_Q + r v_k²) · h over the run (the MPC's stage cost on the true state).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from onboard.control.fbl.design import FblConfig
from onboard.control.fbl.rmpc import FblRmpc

U_TOL = 1e-6


@dataclass
class FblRunStats:
    """Totals over all runs (see the module docstring)."""

    runs: int
    periods: int
    constraint_violations: int
    state_violations: int
    input_violations: int
    infeasible_steps: int
    shifted_steps: int  # periods where the solver found nothing and the checked shifted plan was applied
    J: float
    J_runs: np.ndarray  # (R,) each run's J, in the order of the starts
    energy_j: float  # mean per run of Σ_k π(setting of the estimate in hand) · h, J
    decision_s: np.ndarray  # every decision's time
    contract_share: np.ndarray  # (S,) share of periods per contract chosen
    start_redraws: int
    max_input_use: float  # max |u| / bound seen (≤ 1: inside)
    max_state_use: float  # max over samples and components of z's distance from the box centre / half-width


def _rk4(system, x: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    def f(state):
        return np.array(system.xdot(state, u))
    k1 = f(x)
    k2 = f(x + 0.5 * dt * k1)
    k3 = f(x + 0.5 * dt * k2)
    k4 = f(x + dt * k3)
    return x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


@dataclass
class Starts:
    """Initial states and first estimate errors, common to the controllers compared.

    z0: (R, n) initial linearised states; unit_error: (R, n) the first estimate's error in
    units of the contract's bound (in [−1, 1]); redraws: candidates rejected."""

    z0: np.ndarray
    unit_error: np.ndarray
    redraws: int


def _unit_errors(rng: np.random.Generator, shape: tuple[int, ...], vertex_share: float) -> np.ndarray:
    """Errors in units of their bound: uniform in [−1, 1], a share of them at ±1."""
    e = rng.uniform(-1.0, 1.0, shape)
    return np.where(rng.random(shape) < vertex_share, np.sign(e), e)


def _first_contract(ctl: FblRmpc, fixed_contract: int | None) -> int:
    """The contract of the first estimate: the fixed one, or the last listed (the coarsest)."""
    return fixed_contract if fixed_contract is not None else len(ctl.d.contracts) - 1


def common_starts(controllers: list[tuple[FblRmpc, int | None]], runs: int, seed: int, *,
                  start_fraction: float = 0.7, vertex_share: float = 0.3) -> Starts:
    """``runs`` starts drawn with z uniform in ``start_fraction`` × Z, kept where the first
    decision of every (controller, fixed contract) given is feasible: outside a controller's
    feasible set a run says nothing about it."""
    sysm = controllers[0][0].d.system
    rng = np.random.default_rng(seed)
    z0, unit, redraws = [], [], 0
    while len(z0) < runs:
        z = rng.uniform(start_fraction * sysm.z_lo, start_fraction * sysm.z_hi)
        e = _unit_errors(rng, z.shape, vertex_share)
        x = np.array(sysm.T_inv(z), float)
        ok = True
        for ctl, fixed in controllers:
            first = _first_contract(ctl, fixed)
            z_hat = np.array(sysm.T(x + e * np.asarray(ctl.d.contracts[first].error)), float)
            if not _decide(ctl, z_hat, ctl.start(z_hat, first), fixed)[0].feasible:
                ok = False
                break
        if ok:
            z0.append(z)
            unit.append(e)
        else:
            redraws += 1
            if redraws > 100 * runs + 1000:
                raise RuntimeError(f"{sysm.name}: no feasible start found in {start_fraction} × Z")
    return Starts(z0=np.array(z0), unit_error=np.array(unit), redraws=redraws)


def run_closed_loop(ctl: FblRmpc, starts: Starts, duration_s: float, seed: int, *,
                    fixed_contract: int | None = None, vertex_share: float = 0.3,
                    truth: FblConfig | None = None, trace: list | None = None) -> FblRunStats:
    """One seeded closed-loop run per start (all contracts to choose from, or
    ``fixed_contract`` only).

    ``truth``: the errors and disturbance the estimator and plant really have (its contracts'
    errors, its ``disturbance_u``), where the controller was designed with others (the
    certainty-equivalent baseline); default: those the controller knows. ``trace``: a list
    that receives, per period, (k, true z (n, R), each run's reach boxes R_0..R_N after its
    decision) — for checking the reach sets against what happened."""
    d = ctl.d
    sysm, cfg = d.system, d.cfg
    truth = truth or cfg
    n, h, h_in = d.n, cfg.period_s, cfg.inner_period_s
    inner = int(round(h / h_in))
    if abs(inner * h_in - h) > 1e-9:
        raise ValueError(f"period {h} s is not a multiple of the inner period {h_in} s")
    periods = int(round(duration_s / h))
    runs = len(starts.z0)
    rng = np.random.default_rng(seed)
    errors_x = np.array([c.error for c in truth.contracts], float)
    S = len(d.contracts)
    first = _first_contract(ctl, fixed_contract)

    def draw_error(contract: np.ndarray) -> np.ndarray:
        return _unit_errors(rng, (n, len(contract)), vertex_share) * errors_x[contract].T  # (n, R)

    x = np.array(sysm.T_inv(starts.z0.T), float)  # (n, R)
    e_start = starts.unit_error.T * errors_x[first][:, None]
    mems, decisions0 = [], []
    for r in range(runs):
        z_hat = np.array(sysm.T(x[:, r] + e_start[:, r]), float)
        dec, mem = _decide(ctl, z_hat, ctl.start(z_hat, first), fixed_contract)
        mems.append(mem)
        decisions0.append(dec)
    redraws = starts.redraws

    contract = np.full(runs, first)
    state_viol = input_viol = infeasible = shifted = 0
    cost = np.zeros(runs)
    energy = np.zeros(runs)
    power = np.array([c.cost for c in d.contracts], float)
    times = []
    chosen = np.zeros(S)
    u_use = z_use = 0.0
    z_mid, z_half = 0.5 * (sysm.z_hi + sysm.z_lo), 0.5 * (sysm.z_hi - sysm.z_lo)
    q = np.asarray(cfg.q, float)
    u_half = max(abs(sysm.u_lo), abs(sysm.u_hi))
    for k in range(periods):
        e = e_start if k == 0 else draw_error(contract)
        energy += power[contract] * h
        z_hat = np.array(sysm.T(x + e), float)
        z_true = np.array(sysm.T(x), float)
        state_viol += int(np.sum(~sysm.z_in_box(z_true)))
        z_use = max(z_use, float(np.max(np.abs(z_true - z_mid[:, None]) / z_half[:, None])))
        v = np.empty(runs)
        for r in range(runs):
            if k == 0:  # the start's decision, made above
                dec = decisions0[r]
            else:
                dec, mems[r] = _decide(ctl, z_hat[:, r], mems[r], fixed_contract)
            v[r] = dec.v
            times.append(dec.decision_s)
            infeasible += int(not dec.feasible)
            shifted += int(dec.shifted)
            contract[r] = dec.contract
            chosen[dec.contract] += 1
        if trace is not None:
            trace.append((k, z_true, [m.reach for m in mems]))
        cost += (np.einsum("i,ir->r", q, (z_true - d.setpoint[:, None]) ** 2) + cfg.r * v ** 2) * h
        w = rng.uniform(-truth.disturbance_u, truth.disturbance_u, runs)
        for _ in range(inner):
            u = np.asarray(ctl.input_for(sysm.T(x + e), v), float)
            outside = (u < sysm.u_lo - U_TOL * abs(sysm.u_lo)) | (u > sysm.u_hi + U_TOL * abs(sysm.u_hi))
            input_viol += int(np.sum(outside))
            u_use = max(u_use, float(np.max(np.abs(u))) / u_half)
            x = _rk4(sysm, x, u + w, h_in)
    z_true = np.array(sysm.T(x), float)
    state_viol += int(np.sum(~sysm.z_in_box(z_true)))
    return FblRunStats(runs=runs, periods=periods, constraint_violations=state_viol + input_viol,
                       state_violations=state_viol, input_violations=input_viol, infeasible_steps=infeasible, shifted_steps=shifted,
                       J=float(cost.mean()), J_runs=cost, energy_j=float(energy.mean()), decision_s=np.array(times), contract_share=chosen / chosen.sum(),
                       start_redraws=redraws, max_input_use=u_use, max_state_use=z_use)


def _decide(ctl: FblRmpc, z_hat: np.ndarray, mem, fixed_contract: int | None):
    if fixed_contract is None:
        return ctl.decide(z_hat, mem)
    return ctl.decide(z_hat, mem, only=fixed_contract)


def merge_stats(parts: list[FblRunStats]) -> FblRunStats:
    """The totals of runs split over several calls (J weighted by runs)."""
    runs = sum(p.runs for p in parts)
    decisions = np.concatenate([p.decision_s for p in parts])
    share = sum(p.contract_share * p.runs for p in parts) / runs
    return FblRunStats(
        runs=runs, periods=parts[0].periods,
        constraint_violations=sum(p.constraint_violations for p in parts),
        state_violations=sum(p.state_violations for p in parts),
        input_violations=sum(p.input_violations for p in parts),
        infeasible_steps=sum(p.infeasible_steps for p in parts),
        shifted_steps=sum(p.shifted_steps for p in parts),
        J=float(sum(p.J * p.runs for p in parts) / runs), J_runs=np.concatenate([p.J_runs for p in parts]),
        energy_j=float(sum(p.energy_j * p.runs for p in parts) / runs), decision_s=decisions, contract_share=share,
        start_redraws=sum(p.start_redraws for p in parts), max_input_use=max(p.max_input_use for p in parts),
        max_state_use=max(p.max_state_use for p in parts))
