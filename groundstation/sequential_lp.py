r"""Maximise the exact robustness of linear trajectories by sequential linear programming.

The planner's signals are *linear* in its decision vector z (waypoints, waypoint
velocities, samples), and so are its constraints (speed and acceleration limits, the
segment recursion). The robustness is not: it is a min/max tree of atoms. Each iteration
here replaces it by the linear lower bound of :mod:`groundstation.stl.minorant` around the
current iterate and solves

.. math::  \max_{z, s}\; s \quad\text{s.t.}\quad s \le c_r + a_r\cdot X(z)\;\forall r,
           \quad g_{lo} \le J z \le g_{hi},\quad z_{lb} \le z \le z_{ub},
           \quad |X(z) - X(z_k)|_\infty \le \Delta

with HiGHS. The bound is tight at z_k, so z_k is feasible with s = ρ(z_k): the exact
robustness never decreases, and every LP optimum s is a certified lower bound of the
exact robustness of its solution. Rows that cannot bind inside the trust region
(``c_r + a_r·X(z_k) − L_r Δ`` above the smallest ``c_r + a_r·X(z_k) + L_r Δ``) are left
out, which keeps the LP small when most drone pairs are far apart.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy import sparse
from scipy.optimize import linprog

from groundstation.stl.exact import robustness_signal
from groundstation.stl.minorant import Minorant, minorant
from groundstation.stl.spec import Spec


@dataclass
class SLPResult:
    """The best iterate: z, its exact sampled robustness, iterations, status, ρ per iteration
    (-inf, and ``feasible`` False, if z0 was infeasible and no LP solution was taken)."""

    z: np.ndarray
    rho: float
    iterations: int
    status: str
    history: list[float] = field(default_factory=list)
    rows: int = 0  # robustness rows of the last LP
    feasible: bool = True  # False: started infeasible and no LP solution was taken


@dataclass
class LinearModel:
    """Signals and constraints linear in z.

    Attributes:
        spec: the grounded spec at the sample period.
        samples: signal name -> z indices of its samples, (T, 3): X[name] = z[samples[name]].
        J: constraint matrix (m, n_z), sparse; the constraints are g_lo <= J z <= g_hi.
        defining_rows: per sample (in the order of ``samples``, flattened), the row of J
            that defines it (coefficient 1 on the sample, none on other samples): the LP
            eliminates the samples through these equalities and works on the other
            variables (waypoints, velocities). A row whose bounds are not an equality
            (replanning drops them) leaves its sample fixed at its bound.
        trust: (n_z,) the trust region of each variable per metre of radius (1 for
            positions, 1/T for velocities); samples ignored.
        domain: optional signal -> (lo, hi), the box the samples are bounded to (see
            :func:`~groundstation.stl.minorant.minorant`).
    """

    spec: Spec
    samples: dict[str, np.ndarray]
    J: sparse.csr_matrix
    defining_rows: np.ndarray
    trust: np.ndarray
    domain: dict[str, tuple[np.ndarray, np.ndarray]] | None = None

    def signals(self, z: np.ndarray) -> dict[str, np.ndarray]:
        return {name: z[idx] for name, idx in self.samples.items()}

    def robustness(self, z: np.ndarray) -> float:
        return float(robustness_signal(self.spec, self.signals(z))[0])


ESCAPE_STEP = 0.5  # m: the least trust radius of the soft (escape) steps
PROXIMAL_COST = 1e-6  # per metre of step: breaks ties in favour of short steps
WORKING_MARGIN = 0.3  # m: the rows the LP sees first have less slack than this now
LAZY_ROUNDS = 20  # rounds of adding broken rows before giving up


class _Reduced:
    """The model in the free variables y (z without the samples): X = S y + q0."""

    def __init__(self, model: LinearModel, z_lb, z_ub, g_lo, g_hi):
        n_z = model.J.shape[1]
        self.Q = np.concatenate([idx.ravel() for idx in model.samples.values()])
        self.Y = np.setdiff1d(np.arange(n_z), self.Q)
        J = model.J.tocsc()
        J_def = J[model.defining_rows]
        if (J_def[:, self.Q] - sparse.identity(self.Q.size)).count_nonzero():
            raise ValueError("defining_rows must have coefficient 1 on their own sample only")
        active = g_lo[model.defining_rows] == g_hi[model.defining_rows]
        if np.any(~active & (z_lb[self.Q] != z_ub[self.Q])):
            raise ValueError("a sample without its defining equality must be fixed by its bounds")
        keep = sparse.diags(active.astype(float))
        self.S = (-(keep @ J_def[:, self.Y])).tocsr()  # (n_q, n_y)
        self.q0 = np.where(active, g_lo[model.defining_rows], z_lb[self.Q])
        others = np.setdiff1d(np.arange(J.shape[0]), model.defining_rows)
        J_o = J[others]
        A = (J_o[:, self.Y] + J_o[:, self.Q] @ self.S).tocsr()
        shift = J_o[:, self.Q] @ self.q0
        lo, hi = g_lo[others] - shift, g_hi[others] - shift
        eq = lo == hi
        up, down = ~eq & np.isfinite(hi), ~eq & np.isfinite(lo)
        self.A_eq, self.b_eq = A[eq], lo[eq]
        self.A_ub = sparse.vstack([A[up], -A[down]]).tocsr()
        self.b_ub = np.concatenate([hi[up], -lo[down]])
        self.y_lb, self.y_ub = z_lb[self.Y], z_ub[self.Y]
        self.x_lb, self.x_ub = z_lb[self.Q], z_ub[self.Q]  # sample bounds (workspace)
        self.trust = model.trust[self.Y]
        self.kappa = abs(self.S) @ self.trust  # per sample: metres moved per metre of radius
        self.q_pos = np.full(n_z, -1)
        self.q_pos[self.Q] = np.arange(self.Q.size)
        self.n_z = n_z

    def expand(self, y: np.ndarray) -> np.ndarray:
        z = np.empty(self.n_z)
        z[self.Y] = y
        z[self.Q] = self.S @ y + self.q0
        return z


def maximize(model: LinearModel, z0: np.ndarray, *, z_lb: np.ndarray, z_ub: np.ndarray,
             g_lo: np.ndarray, g_hi: np.ndarray, step: float = 0.5, min_step: float = 0.01,
             max_step: float = 2.0, soft: float = 0.05, min_soft: float = 0.01, tol: float = 1e-4,
             max_iter: int = 60, time_limit_s: float | None = None,
             accept: Callable[[np.ndarray], bool] | None = None,
             on_iterate: Callable[[int, np.ndarray, float], None] | None = None,
             feasible0: bool = True, escapes: bool = True) -> SLPResult:
    """Sequential LP from z0 (see ``feasible0``).

    Each iteration solves the LP of the exact (hard) bound, preferring short steps; when
    that gains nothing, the iterate is a local optimum for the arguments that attain the
    maxima now, and escape LPs look for better ones: the soft bound (``minorant(...,
    soft=τ)``), τ halving from ``soft`` to ``min_soft``, then the exact bound over a
    ``max_step`` trust region; these take whichever optimal vertex HiGHS finds (no
    preference for short steps: moving the drones that do not bind explores). After one
    gains, the hard iterations go on; when none does, it has converged.

    Args:
        step, min_step, max_step: trust-region radius r in metres (variables move at most
            r × ``model.trust``): the initial one; after a gaining step, doubled (up to
            max_step) if the region held it back, else twice the step taken (at least
            ESCAPE_STEP / 4); at least ESCAPE_STEP for the escapes; halved when the bound
            was loose (concave atoms) and gained nothing; below min_step it stops.
        soft, min_soft: the temperatures (m) of the escape steps.
        tol: least gain of exact robustness (m) that counts as progress.
        accept: optional ``accept(z) -> bool``: stop at the first iterate it accepts (mode B).
        on_iterate: optional ``on_iterate(iteration, z, rho)`` after every iteration.
        feasible0: False if z0 breaks the constraints (then the first LP's solution is taken
            whatever its robustness).
        escapes: False to stop at the first local optimum of the exact bound (no escape LPs).
    """
    t_end = math.inf if time_limit_s is None else time.perf_counter() + time_limit_s
    red = _Reduced(model, z_lb, z_ub, g_lo, g_hi)
    y = np.clip(np.asarray(z0, dtype=float)[red.Y], red.y_lb, red.y_ub)
    z = red.expand(y)
    rho = model.robustness(z)
    history, status, rows_used = [rho], "step below the minimum", 0
    if not feasible0:
        rho = -math.inf  # any feasible LP solution is better
    escape_steps = [(tau, 0.0, None) for tau in _halvings(soft, min_soft)] + [(0.0, 0.0, max_step)]
    it, escape = 0, None  # None: the exact bound; k: the k-th escape step
    if feasible0 and accept is not None and accept(z):
        return SLPResult(z, rho, 0, "accepted", history)
    while step >= min_step:
        if it >= max_iter:
            status = "iteration limit"
            break
        if time.perf_counter() > t_end:
            status = "time limit"
            break
        it += 1
        tau, proximal, radius = escape_steps[escape] if escape is not None else (0.0, PROXIMAL_COST, None)
        step = radius or step
        trace = model.signals(z)
        bound = minorant(model.spec, trace, step * float(red.kappa.max()), model.domain, soft=tau)
        remaining = None if math.isinf(t_end) else max(t_end - time.perf_counter(), 0.05)
        y_new, rows_used, message = _solve_lp(red, model, bound, trace, z, y, step, remaining, proximal)
        if y_new is None:
            status = f"LP failed: {message}"
            break
        y_new = np.clip(y_new, red.y_lb, red.y_ub)
        z_new = red.expand(y_new)
        rho_new = model.robustness(z_new)
        gain = rho_new - rho
        moved = float((np.abs(y_new - y) / red.trust).max())  # in metres of radius
        held = moved >= step * (1 - 1e-6)
        exact = escape is None and not bound.concave  # the bound does not loosen with the step
        if gain > 0:
            y, z, rho = y_new, z_new, rho_new
        history.append(rho)
        if on_iterate is not None:
            on_iterate(it, z, rho)
        if accept is not None and gain > 0 and accept(z):
            status = "accepted"
            break
        if gain >= tol:
            escape = None
            # grow while the trust region holds the step back, else follow the steps taken
            # (a small region keeps the LP small: fewer rows can bind in it)
            step = min(step * 2, max_step) if held else max(2 * moved, ESCAPE_STEP / 4)
        elif exact and not escapes:
            status = "converged"
            break
        elif exact:
            escape = 0  # a local optimum of the exact bound: look for better arguments
            step = max(step, ESCAPE_STEP)
        elif escape is not None:
            escape += 1
            if escape == len(escape_steps):
                status = "converged"
                break
        else:  # concave atoms: their bound loosens with the step
            step /= 2
    return SLPResult(z, rho, it, status, history, rows_used, feasible=math.isfinite(rho))


def _halvings(start: float, stop: float) -> list[float]:
    """start, start/2, ... down to the last one >= stop."""
    out = []
    while start >= stop:
        out.append(start)
        start /= 2
    return out


def _solve_lp(red: _Reduced, model: LinearModel, bound: Minorant, trace, z, y, step, time_limit,
              proximal: float = 0.0):
    """One LP (HiGHS through scipy): (y or None, rows, message).

    The LP's columns are [up, down, s, auxiliaries] with y_new = y + up - down, up, down
    >= 0 within the trust region, and a tiny cost on up + down: among the steps that reach
    the same s it takes the shortest, so drones that do not bind stay where they are.

    Rows of s and the samples' bounds are generated lazily: the LP first sees those with
    less than ``WORKING_MARGIN`` of slack now, then every row its solution breaks (and those
    it nearly breaks), until it breaks none: the solution is then the LP's optimum over all
    rows."""
    n_y = red.Y.size
    n_var = n_y + 1 + bound.n_aux
    A_rows, b_rows, now = _bound_rows(red, model, bound, trace, step * red.kappa, n_var)
    # the sample bounds that the trust region lets the samples reach
    x = z[red.Q]
    reach = step * red.kappa
    hi = np.flatnonzero(red.x_ub - x < reach + 1e-9)
    lo = np.flatnonzero(x - red.x_lb < reach + 1e-9)
    A_x = sparse.vstack([red.S[hi], -red.S[lo]])
    b_x = np.concatenate([red.x_ub[hi] - red.q0[hi], red.q0[lo] - red.x_lb[lo]])
    extra = n_var - n_y
    split = lambda A: sparse.hstack([A[:, :n_y], -A[:, :n_y], A[:, n_y:]]).tocsr()  # noqa: E731
    widen = lambda A: sparse.hstack([A, sparse.csr_matrix((A.shape[0], extra))]).tocsr()  # noqa: E731
    A_fixed = split(widen(red.A_ub))  # the limits: few, always in
    b_fixed = red.b_ub - red.A_ub @ y
    A_lazy = split(sparse.vstack([widen(A_x), A_rows]))
    b_lazy = np.concatenate([b_x - A_x @ y, b_rows - A_rows[:, :n_y] @ y])
    A_eq = split(widen(red.A_eq))
    b_eq = red.b_eq - red.A_eq @ y
    c = np.concatenate([proximal / np.tile(red.trust, 2), np.zeros(extra)])
    c[2 * n_y] = -1.0
    up = np.clip(np.minimum(red.y_ub - y, step * red.trust), 0, None)
    down = np.clip(np.minimum(y - red.y_lb, step * red.trust), 0, None)
    free = np.full((extra, 2), np.inf)
    free[:, 0] = -np.inf
    bounds = np.vstack([np.column_stack([np.zeros(n_y), up]), np.column_stack([np.zeros(n_y), down]), free])
    # slack of each row at the current point (up = down = 0, s = the lowest row now)
    s_now = float(now[np.isfinite(now)].min()) if np.isfinite(now).any() else 0.0
    slack = np.concatenate([b_x - A_x @ y, now - s_now])
    working = slack < WORKING_MARGIN  # rows of auxiliaries (slack -inf): always
    for _ in range(LAZY_ROUNDS):
        res = linprog(c, A_ub=sparse.vstack([A_fixed, A_lazy[working]]).tocsc(),
                      b_ub=np.concatenate([b_fixed, b_lazy[working]]), A_eq=A_eq.tocsc(), b_eq=b_eq,
                      bounds=bounds, method="highs-ipm" if bound.n_aux else "highs",
                      options={"presolve": True, **({"time_limit": time_limit} if time_limit else {})})
        if res.x is None:
            return None, int(working.sum()), res.message
        excess = A_lazy @ res.x - b_lazy
        if not np.any(~working & (excess > 1e-9)):
            break
        working |= excess > -WORKING_MARGIN / 4  # the broken rows and those about to break
    else:
        return None, int(working.sum()), f"rows still broken after {LAZY_ROUNDS} rounds"
    return y + res.x[:n_y] - res.x[n_y : 2 * n_y], int(working.sum()), res.message


def _bound_rows(red: _Reduced, model: LinearModel, bound: Minorant, trace, reach: np.ndarray,
                n_var: int) -> tuple[sparse.csr_matrix, np.ndarray, np.ndarray]:
    """LP rows ``y_target - a_r · X(y) <= c_r`` of the bound's rows that may bind, and its
    mixes ``y_target - Σ w y_source <= 0`` (y_-1 = s, the LP column after y); and each row's
    value at the current trace (-inf for the rows of auxiliaries and the mixes).

    ``reach``: per sample (in the order of ``red.Q``), how far it can move in the trust region."""
    n_y = n_var - 1 - bound.n_aux
    col = lambda target: np.where(target < 0, n_y, n_y + 1 + target)  # noqa: E731
    step = float(reach.max())
    values = [g.value(trace) for g in bound.rows]
    lips = [g.lipschitz() for g in bound.rows]
    top = [(v + L * step)[g.target < 0] for g, v, L in zip(bound.rows, values, lips)]
    ceiling = min((float(x.min()) for x in top if x.size), default=math.inf)
    data, row_idx, sample_idx, consts, own, now = [], [], [], [], [], []
    r0 = 0
    for g, v, L in zip(bound.rows, values, lips):
        # a row of s that cannot come down to the ceiling inside the trust region never binds
        keep = np.flatnonzero((g.target >= 0) | (v - L * step < ceiling))
        if keep.size == 0:
            continue
        rows = r0 + np.arange(keep.size)
        for signal, t, coef in g.terms:
            cols = red.q_pos[model.samples[signal][t[keep], : coef.shape[1]]]  # (r, k) sample positions
            data.append(-coef[keep].ravel())
            row_idx.append(np.repeat(rows, coef.shape[1]))
            sample_idx.append(cols.ravel())
        consts.append(g.const[keep])
        own.append(col(g.target[keep]))
        now.append(np.where(g.target[keep] < 0, v[keep], -np.inf))  # rows of auxiliaries: always
        r0 += keep.size
    C = sparse.csr_matrix((np.concatenate(data), (np.concatenate(row_idx), np.concatenate(sample_idx))),
                          shape=(r0, red.Q.size))
    const = np.concatenate(consts) - C @ red.q0  # s + C (S y + q0) <= const, C = -a
    own = np.concatenate(own)
    A = sparse.hstack([C @ red.S, sparse.csr_matrix((r0, n_var - n_y))]).tocsr()
    A = A + sparse.csr_matrix((np.ones(r0), (np.arange(r0), own)), shape=(r0, n_var))
    target, sources, weights = bound.mixes
    if target.size:
        used = weights > 0
        rows = np.arange(target.size)
        M = sparse.csr_matrix((np.r_[np.ones(target.size), -weights[used]],
                               (np.r_[rows, np.broadcast_to(rows[:, None], weights.shape)[used]],
                                np.r_[col(target), col(sources[used])])), shape=(target.size, n_var))
        A = sparse.vstack([A, M]).tocsr()
        const = np.concatenate([const, np.zeros(target.size)])
        now.append(np.full(target.size, -np.inf))
    return A, const, np.concatenate(now)
