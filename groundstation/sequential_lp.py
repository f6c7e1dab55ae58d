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
import os
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

import highspy
import numpy as np
from scipy import sparse

from groundstation.stl.exact import robustness_at_start
from groundstation.stl.minorant import Minorant, conjunction, minorant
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
class Stacked:
    """Conjuncts of one shape ``G[a,b] ψ`` (ψ without temporal operators) over different
    signals, strung together in time as one conjunct ``G[0, nL h - h] ψ`` (n members, L =
    b - a + 1 samples each): its robustness is exactly the least of the members', and its
    bound the union of theirs, at the cost of one formula instead of n.

    Attributes:
        spec: the strung formula over placeholder signals.
        views: placeholder -> z indices (n L, k) of the members' samples a..b, member after
            member; an index may occur in several views (a drone in several members).
        domain: optional placeholder -> (lo, hi), as :attr:`LinearModel.domain`.
    """

    spec: Spec
    views: dict[str, np.ndarray]
    domain: dict[str, tuple[np.ndarray, np.ndarray]] | None = None


@dataclass
class LinearModel:
    """Signals and constraints linear in z.

    Attributes:
        spec: the grounded spec at the sample period (None if ``stacked`` holds all of it).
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
        stacked: more conjuncts of the spec, each strung over views of the samples; the
            robustness is the least of ``spec``'s and theirs.
    """

    spec: Spec | None
    samples: dict[str, np.ndarray]
    J: sparse.csr_matrix
    defining_rows: np.ndarray
    trust: np.ndarray
    domain: dict[str, tuple[np.ndarray, np.ndarray]] | None = None
    stacked: tuple[Stacked, ...] = ()

    def __post_init__(self) -> None:
        self.parts = ([(self.spec, self.domain)] if self.spec is not None else []) + [
            (part.spec, part.domain) for part in self.stacked]
        if not self.parts:
            raise ValueError("a linear model needs a spec or stacked conjuncts")
        self.views = dict(self.samples)  # every signal the parts read -> its z indices
        for part in self.stacked:
            if set(part.views) & set(self.views):
                raise ValueError(f"stacked signal names {sorted(set(part.views) & set(self.views))} are taken")
            self.views.update(part.views)

    def signals(self, z: np.ndarray) -> dict[str, np.ndarray]:
        """The spec's signals at z (n_z,) or a batch (..., n_z): name -> (..., T, 3)."""
        return {name: z[..., idx] for name, idx in self.samples.items()}

    def trace(self, z: np.ndarray) -> dict[str, np.ndarray]:
        """Every signal the parts read (``signals`` and the stacked views) at z."""
        return {name: z[..., idx] for name, idx in self.views.items()}

    def robustness(self, z: np.ndarray) -> float | np.ndarray:
        """Exact sampled robustness at z (n_z,), or per point of a batch (..., n_z)."""
        trace = self.trace(z)
        rho = np.minimum.reduce([robustness_at_start(spec, trace) for spec, _ in self.parts])
        return float(rho) if np.ndim(rho) == 0 else rho

    def minorant(self, trace: dict[str, np.ndarray], step: float, soft: float = 0.0) -> Minorant:
        """The linear lower bound of the robustness near ``trace`` (see
        :func:`~groundstation.stl.minorant.minorant`), over all parts."""
        bounds = [minorant(spec, trace, step, domain, soft=soft) for spec, domain in self.parts]
        return bounds[0] if len(bounds) == 1 else conjunction(bounds)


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
        if any(np.any(self.q_pos[idx] < 0) for idx in model.views.values()):
            raise ValueError("a stacked view reads a column of z that is not a sample")
        self.n_z = n_z
        self._splits: dict[int, sparse.csr_matrix] = {}

    def split(self, extra: int) -> sparse.csr_matrix:
        """P with [y, w] P = [y, -y, w] for ``extra`` columns w: the LP's step columns
        [up, down] (y_new = y + up - down) from a row over [y, w]."""
        if extra not in self._splits:
            eye = sparse.identity(self.Y.size, format="csr")
            self._splits[extra] = sparse.block_diag(
                [sparse.hstack([eye, -eye]), sparse.identity(extra)], format="csr")
        return self._splits[extra]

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
             feasible0: bool = True, escapes: bool = True, escape_solver: str = "ipm") -> SLPResult:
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
        escape_solver: HiGHS's solver for the soft escape LPs: "ipm" (with crossover: a vertex
            away from the current point, which explores; the whole fleet's LPs) or "simplex"
            (faster on small LPs: a few drones').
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
        trace = model.trace(z)
        bound = model.minorant(trace, step * float(red.kappa.max()), soft=tau)
        remaining = None if math.isinf(t_end) else max(t_end - time.perf_counter(), 0.05)
        solver = escape_solver if bound.n_aux else "simplex"
        y_new, rows_used, message = _solve_lp(red, model, bound, trace, z, y, step, remaining, proximal, solver)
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
              proximal: float = 0.0, solver: str = "simplex"):
    """One LP (HiGHS): (y or None, rows, message).

    The LP's columns are [up, down, s, auxiliaries] with y_new = y + up - down, up, down
    >= 0 within the trust region, and a tiny cost on up + down: among the steps that reach
    the same s it takes the shortest, so drones that do not bind stay where they are.

    Rows of s and the samples' bounds are generated lazily: the LP first sees those with
    less than ``WORKING_MARGIN`` of slack now, then every row its solution breaks (and those
    it nearly breaks), until it breaks none: the solution is then the LP's optimum over all
    rows."""
    n_y = red.Y.size
    extra = 1 + bound.n_aux  # s, auxiliaries
    A_rows, b_rows, now = _bound_rows(red, model, bound, trace, step * red.kappa, n_y + extra)
    # the sample bounds that the trust region lets the samples reach
    x = z[red.Q]
    reach = step * red.kappa
    hi = np.flatnonzero(red.x_ub - x < reach + 1e-9)
    lo = np.flatnonzero(x - red.x_lb < reach + 1e-9)
    b_x = np.concatenate([red.x_ub[hi] - red.q0[hi], red.q0[lo] - red.x_lb[lo]])
    # every row over [y, s, auxiliaries], then split y into [up, down] by one product
    n_fixed, n_eq = red.A_ub.shape[0], red.A_eq.shape[0]
    A_y = sparse.vstack([red.A_ub, red.A_eq, red.S[hi], -red.S[lo]], format="csr")
    A = sparse.vstack([sparse.hstack([A_y, sparse.csr_matrix((A_y.shape[0], extra))]), A_rows], format="csr")
    A = (A @ red.split(extra)).tocsr()
    b = np.concatenate([red.b_ub, red.b_eq, b_x, b_rows]) - A[:, :n_y] @ y  # the step's right-hand sides
    n_always = n_fixed + n_eq  # the limits and equalities: few, always in
    A_lazy, b_lazy = A[n_always:], b[n_always:]
    c = np.concatenate([proximal / np.tile(red.trust, 2), np.zeros(extra)])
    c[2 * n_y] = -1.0
    up = np.clip(np.minimum(red.y_ub - y, step * red.trust), 0, None)
    down = np.clip(np.minimum(y - red.y_lb, step * red.trust), 0, None)
    col_lo = np.concatenate([np.zeros(2 * n_y), np.full(extra, -np.inf)])
    col_hi = np.concatenate([up, down, np.full(extra, np.inf)])
    # slack of each row at the current point (up = down = 0, s = the lowest row now)
    s_now = float(now[np.isfinite(now)].min()) if np.isfinite(now).any() else 0.0
    slack = np.concatenate([b_lazy[: b_x.size], now - s_now])
    working = slack < WORKING_MARGIN  # rows of auxiliaries (slack -inf): always
    row_lo = np.concatenate([np.full(n_fixed, -np.inf), b[n_fixed:n_always], np.full(int(working.sum()), -np.inf)])
    row_hi = np.concatenate([b[:n_always], b_lazy[working]])
    lp = _LP(c, col_lo, col_hi, sparse.vstack([A[:n_always], A_lazy[working]], format="csr"), row_lo, row_hi,
             solver=solver, time_limit=time_limit)
    for _ in range(LAZY_ROUNDS):
        x_lp, message = lp.solve()
        if x_lp is None:
            return None, int(working.sum()), message
        excess = A_lazy @ x_lp - b_lazy
        if not np.any(~working & (excess > 1e-9)):
            break
        new = ~working & (excess > -WORKING_MARGIN / 4)  # the broken rows and those about to break
        lp.add_rows(A_lazy[new], b_lazy[new])
        working |= new
    else:
        return None, int(working.sum()), f"rows still broken after {LAZY_ROUNDS} rounds"
    return y + x_lp[:n_y] - x_lp[n_y : 2 * n_y], int(working.sum()), message


class _LP:
    """min c·x s.t. row_lo <= A x <= row_hi, col_lo <= x <= col_hi with HiGHS (highspy),
    ``solver`` "simplex" (presolve off: on these LPs it costs more than it saves) or "ipm"
    (presolve and crossover on: the vertex it ends at is what the escape steps explore
    with); ``add_rows`` then ``solve`` goes on from the last basis (simplex)."""

    def __init__(self, c, col_lo, col_hi, A: sparse.csr_matrix, row_lo, row_hi, *, solver: str = "simplex",
                 time_limit: float | None = None):
        if solver not in ("simplex", "ipm"):
            raise ValueError(f"LP solver must be 'simplex' or 'ipm', got {solver!r}")
        self.h = load_model(c, col_lo, col_hi, A, row_lo, row_hi, time_limit=time_limit)
        self.h.setOptionValue("solver", solver)
        self.h.setOptionValue("presolve", "on" if solver == "ipm" else "off")

    def add_rows(self, A: sparse.csr_matrix, row_hi: np.ndarray) -> None:
        """Rows A x <= row_hi."""
        self.h.addRows(A.shape[0], np.full(A.shape[0], -highspy.kHighsInf), row_hi, A.nnz,
                       A.indptr[:-1].astype(np.int32), A.indices.astype(np.int32), A.data)

    def solve(self) -> tuple[np.ndarray | None, str]:
        """(x, message) at the optimum, (None, why not) otherwise."""
        self.h.run()
        status = self.h.getModelStatus()
        message = self.h.modelStatusToString(status)
        if status != highspy.HighsModelStatus.kOptimal:
            return None, message
        return np.array(self.h.getSolution().col_value), message


def load_model(c, col_lo, col_hi, A: sparse.csr_matrix, row_lo, row_hi, *, time_limit: float | None = None,
               integrality=None) -> highspy.Highs:
    """This thread's quiet HiGHS instance holding min c·x s.t. row_lo <= A x <= row_hi,
    col_lo <= x <= col_hi (±inf for none), a MIP if ``integrality`` (n,) of
    ``highspy.HighsVarType`` is given; ``time_limit`` seconds from now (None: none); its
    options HiGHS's defaults but for these (callers set their own after)."""
    h = quiet_highs()
    h.clearModel()
    # every model from HiGHS's defaults: a MILP leaves options behind (its objective target,
    # presolve, and a primal feasibility tolerance of 1e-6 instead of 1e-7) that change later LPs
    h.resetOptions()
    h.setOptionValue("output_flag", False)
    # HiGHS checks time_limit against the instance's run time summed over all its runs
    h.setOptionValue("time_limit", h.getRunTime() + time_limit if time_limit else highspy.kHighsInf)
    lp = highspy.HighsLp()
    lp.num_col_, lp.num_row_ = A.shape[1], A.shape[0]
    lp.col_cost_, lp.col_lower_, lp.col_upper_ = c, col_lo, col_hi
    lp.row_lower_, lp.row_upper_ = row_lo, row_hi
    lp.a_matrix_.format_ = highspy.MatrixFormat.kRowwise
    lp.a_matrix_.num_col_, lp.a_matrix_.num_row_ = A.shape[1], A.shape[0]
    lp.a_matrix_.start_, lp.a_matrix_.index_, lp.a_matrix_.value_ = A.indptr, A.indices, A.data
    if integrality is not None:
        lp.integrality_ = list(integrality)
    h.passModel(lp)
    return h


_THREAD = threading.local()


def quiet_highs() -> highspy.Highs:
    """This thread's HiGHS instance, quiet: created once (it writes a banner to stdout then)."""
    if not hasattr(_THREAD, "highs"):
        if sys.stdout is not None:
            sys.stdout.flush()
        try:
            saved = os.dup(1)
        except OSError:  # no stdout to keep clean (a daemon's closed fd 1)
            h = highspy.Highs()
        else:
            try:
                with open(os.devnull, "w") as null:
                    os.dup2(null.fileno(), 1)
                    h = highspy.Highs()
            finally:
                os.dup2(saved, 1)
                os.close(saved)
        h.setOptionValue("output_flag", False)
        _THREAD.highs = h
    return _THREAD.highs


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
            cols = red.q_pos[model.views[signal][t[keep], : coef.shape[1]]]  # (r, k) sample positions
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
