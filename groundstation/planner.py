r"""Fly-by-Logic fleet planner: a mission's STL spec -> one trajectory per drone.

Decision variables per drone: waypoints p_1..p_K every T seconds (p_0 is the start) and,
for free-velocity trajectories, the waypoint velocities v_1..v_K. Between waypoints the
jerk-minimising segments of :mod:`groundstation.trajectory` make every sample at the
mission's sample rate a *linear* function of (p, v), so the STL signals are sparse linear
maps of the decision variables; speed and acceleration limits are linear constraints; the
workspace bounds the waypoints (and, for free velocity, every sample).

Two solvers start from the same per-drone initial guess (each drone's own conjuncts
scored with the exact robustness over a batch of steered candidate paths, chosen drone by
drone against the ones chosen before):

* ``slp`` (default): sequential linear programming on the *exact* robustness
  (:mod:`groundstation.sequential_lp`): every LP is a certified lower bound of it, so the
  robustness rises monotonically; pairs that cannot come close inside the trust region
  cost no rows. Two ways to run it: ``slp-joint``, one LP over the whole fleet per
  iteration, and ``slp-blocks``, block-coordinate ascent (:mod:`groundstation.block_ascent`):
  one drone at a time with the others fixed, then the bottleneck drone with the drones that
  decide its robustness, and per-drone restarts — LPs of one drone's size, so the cost
  grows with the fleet instead of its square. ``slp`` runs the joint LP up to
  JOINT_MAX_DRONES drones (its LPs are small there and it is the faster) and blocks above;
* ``ipopt``: the smooth robustness NLP of :mod:`groundstation.robust_nlp` (log-sum-exp,
  exact first and second derivatives through CasADi) — the Fly-by-Logic formulation; its
  build (the Hessian) grows with the number of atoms and is paid once per mission.

After the solve the plan is verified in continuous time: the trajectories are sampled 10×
denser and the exact robustness computed there; between dense samples a drone moves at
most v_max·h/20 per axis, and every atom is L-Lipschitz in that displacement (L = 1 for
boxes and components, √3 for balls and polytopes, 2√3 for distances between two drones),
so ``rho = ρ_dense − L·v_max·h/20`` is a lower bound of the continuous-time robustness
(the strictification of Fly-by-Logic §4). That ``rho`` is what counts.
"""

from __future__ import annotations

import math
import re
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import casadi as ca
import numpy as np
from scipy import sparse

from groundstation import block_ascent, sequential_lp
from groundstation.mission import POSITION, Mission
from groundstation.robust_nlp import RobustnessNLP, RobustnessProblem, SolverStats, bounded_score
from groundstation.robustness_bound import RobustnessBound, robustness_bound
from groundstation.stl import And, Distance, InSet, Spec
from groundstation.stl.exact import explain, robustness_at_start
from groundstation.stl.minorant import minorant
from groundstation.stl.sets import Ball, Box, Complement, Polytope
from groundstation.stl.syntax import Formula, sets_to_avoid, sets_to_visit, signals_of, top_conjuncts
from groundstation.tube_floor import floored_mission
from groundstation.trajectory import Trajectory, limit_constants, segment_basis

DENSE_FACTOR = 10  # continuous-time verification samples this many times the sample rate
TUBE_MAX_M = 1.0  # tube half-width where no atom of the spec constrains a drone
CANDIDATES = 256  # steered candidate paths per drone for the initial guess
OUTSIDE_SCORE = -1e9  # the score of a candidate that leaves the workspace, less its violation
OUTSIDE_REPAIRABLE_M = 0.5  # m: the sequential LP's first trust radius: a candidate this little outside is ranked as the others
SOLVERS = ("slp", "slp-joint", "slp-blocks", "ipopt")
JOINT_MAX_DRONES = 4  # solver "slp": one LP over the whole fleet up to this many drones, blocks above


# --- structure of the spec ---------------------------------------------------------------


def lipschitz(spec: Spec) -> float:
    """Largest change of any atom's margin per metre of per-axis (∞-norm) displacement."""
    L = 1.0
    for node in spec.formula.walk():
        if isinstance(node, Distance):
            L = max(L, 2 * math.sqrt(3))
        elif isinstance(node, InSet):
            s = spec.sets[node.set_name]
            inner = s.inner if isinstance(s, Complement) else s
            if isinstance(inner, (Ball, Polytope)):
                L = max(L, math.sqrt(inner.dim))
    return L


# --- the plan ----------------------------------------------------------------------------


@dataclass
class DronePlan:
    """One drone's planned trajectory.

    Attributes:
        id, sysid: drone id and MAVLink system id.
        trajectory: waypoints every T s and the segment variant (sample it at any time).
        t: reference sample times (S,), s since the plan's t0, at the mission sample rate.
        p, v, a: reference position/velocity/acceleration (S, 3), ENU metres, m/s, m/s².
        tube: robustness tube half-width per sample (S,), metres, ∞-norm, this drone's own:
            if every drone stays within its tube of its reference (the smaller of the two
            neighbouring samples' half-widths in between) and no faster than v_max per axis,
            the spec stays satisfied (see :meth:`FleetPlanner.tubes`); 0 if the plan does
            not satisfy.
        rho_own: exact (dense, strictified) robustness of this drone's own conjuncts.
        v_used, a_used: max |v| and |a| per axis over the trajectory (3,), dense sampling.
        min_separation: closest approach to any other drone (dense sampling), metres.
    """

    id: str
    sysid: int
    trajectory: Trajectory
    t: np.ndarray
    p: np.ndarray
    v: np.ndarray
    a: np.ndarray
    tube: np.ndarray
    rho_own: float
    v_used: np.ndarray
    a_used: np.ndarray
    min_separation: float


@dataclass
class FleetPlan(SolverStats):
    """A planned mission.

    Attributes:
        rho: continuous-time lower bound of the exact robustness (what counts).
        rho_sampled: exact robustness at the mission's sample rate.
        rho_dense: exact robustness at DENSE_FACTOR × the sample rate.
        rho_smooth, delta: the smooth objective's value and its Theorem 3.1 bound (NaN for
            the ``slp`` solver, which works on the exact robustness).
        decided_by: the chain (sub-formula, time s, robustness) that decides rho_dense.
        tube_floor_m: the least tube asked per drone ({} when none).
        rho_floor: with a floor, the continuous-time robustness of the floored spec
            (:mod:`groundstation.tube_floor`): > 0 when every tube is at least its floor.
        floor_decided_by: with a floor, the chain that decides rho_floor (where it binds).
        (and the solver facts of :class:`~groundstation.robust_nlp.SolverStats`)
    """

    mission: Mission
    drones: list[DronePlan]
    rho: float
    rho_sampled: float
    rho_dense: float
    rho_smooth: float
    delta: float
    decided_by: list[tuple[str, float, float]]
    z: np.ndarray = field(repr=False, default=None)
    w: np.ndarray = field(repr=False, default=None)
    tube_floor_m: dict[str, float] = field(default_factory=dict)
    rho_floor: float | None = None
    floor_decided_by: list[tuple[str, float, float]] = field(default_factory=list)

    @property
    def satisfied(self) -> bool:
        return bool(self.rho > 0)

    @property
    def floor_met(self) -> bool:
        """Every drone's tube at least its floor (true when no floor was asked)."""
        return self.rho_floor is None or bool(self.rho_floor > 0)

    @property
    def score(self) -> float:
        """What the planner maximises: the floored spec's robustness if a floor was asked."""
        return self.rho if self.rho_floor is None else min(self.rho, self.rho_floor)

    def floor_failure(self) -> str:
        """Where the floor binds: the drone, the time and the atom (for error messages)."""
        if self.floor_met:
            return ""
        chain = self.floor_decided_by
        least = min((v for _, _, v in chain), default=math.nan)
        binding = [step for step in chain if step[2] <= least + 1e-12]  # the chain down to its literal
        atom, t, value = binding[-1] if binding else ("?", math.nan, math.nan)
        atom = re.sub(r"@[+-]\d+\.\d+", "", atom)  # the floored copies of the sets, by their names
        drones = sorted(d for d in self.tube_floor_m if re.search(rf"\b{re.escape(d)}\b", atom))
        floors = ", ".join(f"{d} {self.tube_floor_m[d]:.3f} m" for d in drones) or "the asked floor"
        return (f"the tube floor ({floors}) cannot be met: at t = {t:.2f} s, {atom} binds, its margin "
                f"{value:+.3f} m beyond the room the floor needs (floored robustness {self.rho_floor:+.4f}, "
                f"> 0 needed)")


# --- the planner -------------------------------------------------------------------------


def resolved_solver(solver: str, n_drones: int) -> str:
    """The solver that runs: "slp" is "slp-joint" up to JOINT_MAX_DRONES drones, else "slp-blocks"."""
    if solver == "slp":
        return "slp-joint" if n_drones <= JOINT_MAX_DRONES else "slp-blocks"
    return solver


def _rows_times(A: sparse.csr_matrix, X: np.ndarray) -> np.ndarray:
    """A @ X for X (..., R, c) batched over its leading dimensions: (..., A.shape[0], c)."""
    X = np.asarray(X, dtype=float)
    if X.ndim == 2:
        return A @ X
    flat = np.moveaxis(X, -2, 0).reshape(X.shape[-2], -1)
    return np.moveaxis((A @ flat).reshape(A.shape[0], *X.shape[:-2], X.shape[-1]), 0, -2)


class FleetPlanner:
    """Build once per mission; :meth:`plan` solves, :meth:`replan` re-solves the rest.

    Args:
        mission: a validated mission.
        mode: "R" (maximise robustness) or "B" (stop at the first plan whose exact sampled
            robustness exceeds the strictification margin, so it satisfies in continuous time).
        solver: "slp" (sequential LP on the exact robustness: "slp-joint" up to
            JOINT_MAX_DRONES drones, else "slp-blocks"), "slp-joint", "slp-blocks", or
            "ipopt" (smooth NLP).
        k: log-sum-exp constant (ipopt).
        max_iter, tol: iteration limit and tolerance (IPOPT's, or the LP iterations and the
            least gain of robustness in metres).
        max_starts: initial guesses to try (the next per-drone candidates) while ρ <= 0
            (4: on 4-drone map0 start sets where the first two starts end in local optima,
            the third satisfied); with ``target_rho``, also while ρ < target_rho.
        target_rho: the least exact robustness (metres) worth stopping for: further starts
            are tried while the best plan's ρ is below it (0: stop at the first satisfying
            plan). A flight needs a margin at least as wide as its tracking error; the SITL
            harness asks for 0.1 m (map0 2-drone start sets where the first start ends at
            ρ = 0.0375 have plans of 0.13–0.23 at later ones). The best plan found is
            returned either way.
        time_limit_s: wall-clock limit of one start (None: no limit).
        time_budget_s: wall-clock budget of one :meth:`plan` or :meth:`replan` call over all
            its starts (None: none): each start gets what is left (and at most
            ``time_limit_s``), no start begins once it is spent, and the best plan found
            so far is returned (its ``status`` says "time budget spent" when that cut a
            start short or left starts untried). The sequential LPs check it between LPs and
            hand what is left to HiGHS; IPOPT stops at its first iterate past it.
        tube_floor_m: least tube half-width per drone id (metres), on top of the mission's
            ``tube: {min: ...}``: the planner then maximises the robustness of the floored
            spec (:mod:`groundstation.tube_floor`), so that every drone's tube is at least
            its floor where that can be had; the plan reports whether it was
            (``FleetPlan.floor_met``, ``floor_failure()``). Robustness and tubes are
            always those of the mission's own spec; per-drone ``rho_own`` and the own-task
            bounds are of the floored one.
        progress: optional ``progress(iteration, objective, best exact sampled ρ so far,
            start, starts)`` called every iteration (the smooth value for ipopt, the exact one
            for slp; ``start`` of ``starts`` = max_starts: the initial guess being solved).
    """

    def __init__(self, mission: Mission, *, mode: str = "R", solver: str = "slp", k: float = 50.0,
                 max_iter: int | None = None, tol: float = 1e-4, max_starts: int = 4,
                 target_rho: float = 0.0, time_limit_s: float | None = None,
                 time_budget_s: float | None = None, tube_floor_m: dict[str, float] | None = None,
                 progress: Callable[[int, float, float], None] | None = None):
        if mode not in ("R", "B"):
            raise ValueError(f"mode must be 'R' or 'B', got {mode!r}")
        if solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
        if not (math.isfinite(target_rho) and target_rho >= 0):
            raise ValueError(f"target_rho must be a finite robustness >= 0 m, got {target_rho!r}")
        for name, limit in (("time_limit_s", time_limit_s), ("time_budget_s", time_budget_s)):
            if limit is not None and not (math.isfinite(limit) and limit > 0):
                raise ValueError(f"{name} must be a finite number of seconds > 0, got {limit!r}")
        self.time_budget_s = time_budget_s
        self.verify_mission = mission
        v_step = max(d.v_max for d in mission.drones) * mission.sample_period / DENSE_FACTOR / 2
        self.tube_floor = {d.id: max(d.tube_min_m, (tube_floor_m or {}).get(d.id, 0.0)) for d in mission.drones}
        unknown = sorted(set(tube_floor_m or {}) - set(self.tube_floor))
        if unknown:
            raise ValueError(f"tube floor for unknown drones {unknown}")
        if not any(r > 0 for r in self.tube_floor.values()):
            self.tube_floor = {}
        else:
            mission = floored_mission(mission, self.tube_floor, v_step)
        self.mission, self.mode, self.k, self.max_starts = mission, mode, k, max_starts
        self.target_rho = float(target_rho)
        self.solver, self.tol, self.time_limit_s, self.progress = solver, tol, time_limit_s, progress
        self._start = 1  # the start being solved (progress)
        self.max_iter = max_iter or (400 if solver == "ipopt" else 60)
        m = mission
        self.K, self.n = m.n_waypoints, m.samples_per_segment
        self.S = self.K * self.n + 1
        self.free = m.trajectory == "free-velocity"
        self.h, self.T = m.sample_period, m.period
        self.v_max = np.array([d.v_max for d in m.drones])
        self.a_max = np.array([d.a_max for d in m.drones])
        self.L = lipschitz(m.spec)
        self.margin_sampled = self.L * float(self.v_max.max()) * self.h / 2
        v = self.verify_mission
        self.dense_spec = Spec.build(v.formula, signals={d.id: POSITION for d in v.drones},
                                     sets=v.sets, period=self.h / DENSE_FACTOR)
        self.floor_dense_spec = (Spec.build(m.formula, signals={d.id: POSITION for d in m.drones},
                                            sets=m.sets, period=self.h / DENSE_FACTOR)
                                 if self.tube_floor else None)
        self._sub_specs: dict[tuple[tuple[str, ...], float], Spec | None] = {}
        self._conjuncts: dict[frozenset[str], list[Formula]] = {}  # drones -> the conjuncts of exactly them
        for c in top_conjuncts(m.spec.formula):
            self._conjuncts.setdefault(frozenset(signals_of(c)), []).append(c)
        self.own_specs = {d.id: self.sub_spec((d.id,)) for d in m.drones}
        self.own_dense_specs = {d.id: self.sub_spec((d.id,), self.h / DENSE_FACTOR) for d in m.drones}
        self._A_p, self._A_v = self._sample_maps()
        self._D_p, self._D_v = self._sample_maps(self.n * DENSE_FACTOR)
        t_build = time.perf_counter()
        self._build(self.max_iter, tol, progress, time_limit_s)
        self.build_s = time.perf_counter() - t_build

    # --- structure ----------------------------------------------------------------------
    def sub_spec(self, drones: tuple[str, ...], period: float | None = None) -> Spec | None:
        """The spec of the top-level conjuncts that mention exactly these drones (None if
        there are none), at ``period`` (default: the sample period); built once."""
        key = (tuple(sorted(drones)), period or self.h)
        if key not in self._sub_specs:
            mine = self._conjuncts.get(frozenset(key[0]), [])
            self._sub_specs[key] = (
                Spec.build(And(tuple(mine)) if len(mine) > 1 else mine[0],
                           signals={name: POSITION for name in key[0]}, sets=self.mission.sets,
                           period=key[1])
                if mine else None)
        return self._sub_specs[key]

    def _sample_maps(self, per_segment: int | None = None) -> tuple[sparse.csr_matrix, sparse.csr_matrix]:
        """(A_p, A_v), each sparse (S, K+1): samples = A_p @ waypoints + A_v @ waypoint
        velocities, at ``per_segment`` samples per segment (default: the mission's sample
        rate). A sample depends on its segment's ends only, so both have 2 (1) entries a row."""
        n = per_segment or self.n
        S, shape = self.K * n + 1, (self.K * n + 1, self.K + 1)
        i = np.arange(S)
        k = np.minimum(i // n, self.K - 1)
        s = (i - k * n) / n
        b = segment_basis(self.mission.trajectory, s, self.T)
        A_p = sparse.csr_matrix((np.concatenate([b["p_p0"], b["p_p1"]]), (np.tile(i, 2), np.concatenate([k, k + 1]))),
                                shape=shape)
        A_v = sparse.csr_matrix((b["p_v0"], (i, k)), shape=shape)
        return A_p, A_v

    # --- model --------------------------------------------------------------------------
    def _build(self, max_iter: int, tol: float, progress, time_limit_s) -> None:
        m, K, T = self.mission, self.K, self.T
        K_v, K_a = limit_constants(m.trajectory)
        ws_lo, ws_hi = m.workspace.lo, m.workspace.hi
        # sparse, so that the symbolic samples grow linearly with the horizon
        A_p, A_v = ca.DM(self._A_p.tocsc()), ca.DM(self._A_v.tocsc())
        zs, z_lb, z_ub, ps, gs, g_lb, g_ub, signals = [], [], [], [], [], [], [], {}
        self._layout, self._g_rows = [], []
        offset = 0
        for d in m.drones:
            P = ca.SX.sym(f"P_{d.id}", K, 3)
            p0, v0 = ca.SX.sym(f"p0_{d.id}", 1, 3), ca.SX.sym(f"v0_{d.id}", 1, 3)
            P_full = ca.vertcat(p0, P)
            # The sampled positions are variables too, tied to the waypoints by linear
            # equalities: every STL atom then touches 3 (or 6) variables, not 9 (or 18),
            # which keeps the Hessian and the KKT system small for large fleets.
            Q = ca.SX.sym(f"Q_{d.id}", self.S, 3)
            zs.append(ca.vec(P))
            margin = self._workspace_margins(d)  # (S,), at the samples; waypoint k is sample k n
            z_lb.append((ws_lo[:, None] + margin[None, self.n :: self.n]).ravel())
            z_ub.append((ws_hi[:, None] - margin[None, self.n :: self.n]).ravel())
            ps += [p0.T, v0.T]
            if self.free:
                V = ca.SX.sym(f"V_{d.id}", K, 3)
                V_full = ca.vertcat(v0, V)
                zs.append(ca.vec(V))
                z_lb.append(np.full(3 * K, -d.v_max))
                z_ub.append(np.full(3 * K, d.v_max))
                delta = P_full[1:, :] - P_full[:-1, :] - V_full[:-1, :] * T
                gs.append(ca.vec(V_full[1:, :] - V_full[:-1, :] - K_v * delta / T))
                g_lb.append(np.zeros(3 * K))
                g_ub.append(np.zeros(3 * K))
                bound = d.a_max * T**2 / K_a
                samples = ca.mtimes(A_p, P_full) + ca.mtimes(A_v, V_full)
            else:
                delta = P_full[1:, :] - P_full[:-1, :]
                bound = min(d.v_max * T / K_v, d.a_max * T**2 / K_a)
                samples = ca.mtimes(A_p, P_full)
            gs.append(ca.vec(delta))
            g_lb.append(np.full(3 * K, -bound))
            g_ub.append(np.full(3 * K, bound))
            zs.append(ca.vec(Q))
            z_lb.append((ws_lo[:, None] + margin[None, :]).ravel())
            z_ub.append((ws_hi[:, None] - margin[None, :]).ravel())
            gs.append(ca.vec(Q - samples))
            g_lb.append(np.zeros(3 * self.S))
            g_ub.append(np.zeros(3 * self.S))
            signals[d.id] = Q
            n_pv = 3 * K * (2 if self.free else 1)
            self._layout.append((d.id, offset, n_pv, 3 * self.S))
            offset += n_pv + 3 * self.S
            # rows of g per drone: [recursion (free only), limits] × (3 axes × K segments), samples
            own_entries = 3 if self.free else 2
            self._g_rows.append((sum(x.shape[0] for x in gs[:-own_entries]), n_pv))
        problem = RobustnessProblem(
            spec=m.spec, z=ca.vertcat(*zs), z_lb=np.concatenate(z_lb), z_ub=np.concatenate(z_ub),
            p=ca.vertcat(*ps), signals=signals, g=ca.vertcat(*gs),
            g_lb=np.concatenate(g_lb), g_ub=np.concatenate(g_ub),
        )
        self._z_lb, self._z_ub = problem.z_lb.copy(), problem.z_ub.copy()
        self._g_lb, self._g_ub = problem.g_lb.copy(), problem.g_ub.copy()
        self._fixed_segments = 0  # replanning: segments before this one are history
        self._best_seen = -math.inf
        # g is linear: g(z, p) = J z + g(0, p)
        z_sym, p_sym = problem.z, problem.p
        J = ca.Function("J", [z_sym, p_sym], [ca.jacobian(problem.g, z_sym)])(0, 0)
        self._g_offset = ca.Function("g0", [p_sym], [ca.substitute(problem.g, z_sym, ca.DM.zeros(z_sym.shape))])
        samples, defining, trust = {}, [], np.ones(problem.z_lb.size)
        for d, (_, offset, n_pv, _), (row0, n_rows) in zip(m.drones, self._layout, self._g_rows):
            samples[d.id] = offset + n_pv + np.arange(3 * self.S).reshape(3, self.S).T  # (S, 3)
            defining.append(row0 + n_rows + np.arange(3 * self.S).reshape(3, self.S).T.ravel())
            if self.free:
                trust[offset + 3 * K : offset + 6 * K] = 1 / T  # velocities: per metre of radius
        self._linear = sequential_lp.LinearModel(
            m.spec, samples, sparse.csr_matrix(J.sparse()), np.concatenate(defining), trust,
            {d.id: (ws_lo, ws_hi) for d in m.drones})
        self._blocks = block_ascent.FleetBlocks(
            self._linear, [d.id for d in m.drones],
            [np.arange(offset, offset + n_pv + n_q) for _, offset, n_pv, n_q in self._layout],
            [np.arange(row0, row0 + n_rows + 3 * self.S) for row0, n_rows in self._g_rows],
            m.sets, self.h)
        self._nlp = None
        if self.solver == "ipopt":
            self._build_nlp(problem, max_iter, tol, progress, time_limit_s)

    def _build_nlp(self, problem: RobustnessProblem, max_iter: int, tol: float, progress,
                   time_limit_s) -> None:
        m = self.mission

        def on_iterate(it: int, z: np.ndarray, smooth: float) -> None:
            paths = self.unpack(z, self._nlp.current_parameters)
            if self._feasible(paths):
                rho = float(robustness_at_start(m.spec, self.sampled_signals(paths)))
                self._best_seen = max(self._best_seen, rho)
            progress(it, smooth, self._best_seen, self._start, self.max_starts)

        # The initial guess is already good: a small barrier parameter keeps IPOPT from
        # first pushing s far down towards the analytic centre of the many epigraph rows.
        # METIS ordering halves MUMPS's time on these KKT systems (one row per atom).
        self._nlp = RobustnessNLP(problem, k=self.k, mode=self.mode, max_iter=max_iter, tol=tol,
                                  stop_check=self._stop_check,
                                  on_iterate=on_iterate if progress is not None else None,
                                  name="fly_by_logic",
                                  ipopt_options={"ipopt.mu_init": 1e-4, "ipopt.mumps_pivot_order": 5,
                                                 **({"ipopt.max_wall_time": float(time_limit_s)}
                                                    if time_limit_s else {})})

    def _workspace_margins(self, d) -> np.ndarray:
        """Per sample (S,), how far inside the workspace drone d's sample must be (m) for
        its whole continuous trajectory to stay inside, from a start at rest.

        A coordinate's extremes between samples are where its velocity is 0, and there the
        nearest sample (at most h/2 away) is within a_max (h/2)²/2 of it: so a_max h²/8 (the
        acceleration is bounded and continuous: 0 at every waypoint). None where a segment
        moves monotonically between its waypoints, each axis between their coordinates:
        every stop-and-go segment, and the first free-velocity one (from rest:
        p0 + Δ (5/2 s³ - 15/8 s⁴ + 3/8 s⁵), increasing in s) — so a drone may start on the
        workspace's floor.
        """
        if not self.free:
            return np.zeros(self.S)
        margin = np.full(self.S, d.a_max * self.h**2 / 8)
        margin[: self.n] = 0.0
        return margin

    # --- decision vector <-> trajectories ------------------------------------------------
    def unpack(self, z: np.ndarray, params: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per drone (waypoints (K+1, 3), waypoint velocities (K+1, 3)) from z and params."""
        out, K = [], self.K
        for j, (_, offset, _, _) in enumerate(self._layout):
            p0, v0 = params[6 * j : 6 * j + 3], params[6 * j + 3 : 6 * j + 6]
            P = z[offset : offset + 3 * K].reshape(3, K).T
            V = z[offset + 3 * K : offset + 6 * K].reshape(3, K).T if self.free else np.zeros((K, 3))
            out.append((np.vstack([p0, P]), np.vstack([v0 if self.free else np.zeros(3), V])))
        return out

    def pack(self, paths: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
        """Inverse of :meth:`unpack` (without the fixed first waypoint), samples included."""
        return np.concatenate([self.pack_drone(P, V) for P, V in paths])

    def pack_drone(self, P: np.ndarray, V: np.ndarray) -> np.ndarray:
        """One drone's columns of z from its waypoints and velocities (..., K+1, 3): the
        waypoints after the first, the velocities (free velocity) and the samples, each
        axis by axis; (..., n_own), batched over any leading dimensions."""
        def axis_major(a: np.ndarray) -> np.ndarray:
            return np.swapaxes(a, -1, -2).reshape(*a.shape[:-2], -1)

        parts = [axis_major(P[..., 1:, :])] + ([axis_major(V[..., 1:, :])] if self.free else [])
        return np.concatenate(parts + [axis_major(self.samples_of(P, V))], axis=-1)

    def samples_of(self, P: np.ndarray, V: np.ndarray) -> np.ndarray:
        """Positions at the sample rate (..., S, 3) of waypoints and waypoint velocities
        (..., K+1, 3), batched over any leading dimensions."""
        return _rows_times(self._A_p, P) + _rows_times(self._A_v, V)

    def sampled_signals(self, paths) -> dict[str, np.ndarray]:
        """STL signals at the sample rate: drone id -> (S, 3)."""
        return {d.id: self.samples_of(P, V) for d, (P, V) in zip(self.mission.drones, paths)}

    def _stop_check(self, z: np.ndarray, params: np.ndarray) -> bool:
        """Mode B: stop once the iterate is feasible and verified in continuous time."""
        paths = self.unpack(z, params)
        if not self._feasible(paths):
            return False
        if robustness_at_start(self.mission.spec, self.sampled_signals(paths)) <= 0:
            return False  # cheap filter before the dense check
        rho_dense = float(robustness_at_start(self.floor_dense_spec or self.dense_spec, self._dense_signals(paths)))
        return rho_dense - self.L * self._v_step_dense > 0

    @property
    def _v_step_dense(self) -> float:
        """Largest per-axis move between dense samples, metres."""
        return float(self.v_max.max()) * self.h / DENSE_FACTOR / 2

    def _dense_signals(self, paths) -> dict[str, np.ndarray]:
        """Positions at DENSE_FACTOR × the sample rate: drone id -> (K n DENSE_FACTOR + 1, 3)."""
        return {d.id: _rows_times(self._D_p, P) + _rows_times(self._D_v, V) for d, (P, V) in zip(self.mission.drones, paths)}

    def _feasible(self, paths, tol: float = 1e-7) -> bool:
        """Do waypoints/velocities satisfy the limits and workspace (the IPOPT iterate may not)?"""
        K_v, K_a = limit_constants(self.mission.trajectory)
        past = self._fixed_segments
        for d, (P, V) in zip(self.mission.drones, paths):
            P, V = P[past:], V[past:]  # replanning: the elapsed segments are history
            if self.free:
                delta = P[1:] - P[:-1] - V[:-1] * self.T
                if np.abs(V[1:] - V[:-1] - K_v * delta / self.T).max() > tol:
                    return False
                if np.abs(delta).max() > d.a_max * self.T**2 / K_a + tol or np.abs(V).max() > d.v_max + tol:
                    return False
            elif np.abs(np.diff(P, axis=0)).max() > min(d.v_max * self.T / K_v,
                                                        d.a_max * self.T**2 / K_a) + tol:
                return False
        return True

    # --- initial guess -------------------------------------------------------------------
    def candidates(self, drone_index: int, p0: np.ndarray, v0: np.ndarray,
                   rng: np.random.Generator, count: int = CANDIDATES) -> tuple[np.ndarray, np.ndarray]:
        """Steered candidate paths for one drone: waypoints and velocities (count, K+1, 3).

        Each heads for a via point (a set's centre or a random workspace point) and, from a
        random waypoint on, for a set's centre, taking the largest step towards it that the
        speed and acceleration limits allow. Where the drone's own task asks it to visit two
        sets or more, a quarter of them tour instead: to and fro between two of those sets'
        centres, each leg about as many waypoints as the flight from one to the other takes
        (what a patrol, G F of each of two sets, needs). Where a box it must keep out of walls
        the workspace off, an eighth cruise instead: climb to the cruise altitude
        (:meth:`_cruise_altitude`), fly over to a set it must visit, descend into it, stay
        until a random waypoint, and go on the same way to another. Candidate 0 stays at p0.
        """
        m, K, T = self.mission, self.K, self.T
        d = m.drones[drone_index]
        K_v, K_a = limit_constants(m.trajectory)
        lo, hi = m.workspace.lo + self.margin_sampled, m.workspace.hi - self.margin_sampled
        own = self.own_specs.get(d.id)
        wanted = [m.sets[n] for n in (sets_to_visit(own.formula) if own is not None else []) if n in m.sets]
        centres = [np.clip(_centre(s), lo, hi) for s in m.sets.values() if _centre(s) is not None]
        centres = np.array(centres) if centres else rng.uniform(lo, hi, size=(1, 3))
        goals = [np.clip(_centre(s), lo, hi) for s in wanted if _centre(s) is not None]
        goals = np.array(goals) if goals else centres
        first = np.where(rng.random((count, 1)) < 0.5, centres[rng.integers(0, len(centres), count)],
                         rng.uniform(lo, hi, size=(count, 3)))
        second = centres[rng.integers(0, len(centres), count)]
        switch = rng.integers(0, K + 1, size=count)
        speed = rng.uniform(0.4, 1.0, size=(count, 1))  # slower candidates arrive later
        tour, period = np.zeros(count, dtype=bool), np.ones(count, dtype=int)
        if len(goals) > 1:  # (random draws only then: other missions keep their candidates)
            tour = rng.random(count) < 0.25
            first[tour] = goals[rng.integers(0, len(goals), int(tour.sum()))]
            second[tour] = goals[rng.integers(0, len(goals), int(tour.sum()))]
            leg_s = np.abs(first - second).max(axis=1) / d.v_max + d.v_max / d.a_max  # rest to rest, per axis
            period = np.maximum(1, np.rint(leg_s / T * rng.uniform(0.7, 1.3, count))).astype(int)
        cruise_z = self._cruise_altitude(own)
        cruise = np.zeros(count, dtype=bool)
        if cruise_z is not None:  # an eighth climb over the no-fly boxes and back down
            cruise = ~tour & (rng.random(count) < 1 / 8)
            first[cruise] = goals[rng.integers(0, len(goals), int(cruise.sum()))]
            second[cruise] = goals[rng.integers(0, len(goals), int(cruise.sum()))]
            def aloft(p: np.ndarray) -> np.ndarray:  # (count, 3): above p at the cruise altitude
                above = np.array(np.broadcast_to(p, (count, 3)))
                above[:, 2] = cruise_z
                return above

            # up, over, down into the first goal, up, over, down into the second: (count, 6, 3)
            legs = np.stack([aloft(p0), aloft(first), first, aloft(first), aloft(second), second], axis=1)
            leg = np.zeros(count, dtype=int)
            near = 0.5 * d.v_max * T  # m: a leg's target is reached within this, per axis
        P = np.empty((count, K + 1, 3))
        V = np.zeros((count, K + 1, 3))
        P[:, 0], V[:, 0] = p0, (v0 if self.free else 0.0)
        a_step = d.a_max * T**2 / K_a
        for k in range(1, K + 1):
            going = np.where(tour, (k // period) % 2 == 0, k <= switch)
            target = np.where(going[:, None], first, second)
            if cruise.any():
                target[cruise] = legs[cruise, leg[cruise]]
            if self.free:
                drift = P[:, k - 1] + V[:, k - 1] * T
                v_lim = speed * d.v_max
                lo_d = np.maximum(-a_step, (-v_lim - V[:, k - 1]) * T / K_v)
                hi_d = np.minimum(a_step, (v_lim - V[:, k - 1]) * T / K_v)
                delta = np.clip(target - drift, lo_d, hi_d)
                P[:, k] = drift + delta
                V[:, k] = V[:, k - 1] + K_v * delta / T
            else:
                step = speed * min(d.v_max * T / K_v, a_step)
                P[:, k] = P[:, k - 1] + np.clip(target - P[:, k - 1], -step, step)
            if cruise.any():  # on to the next leg once there (and at the first goal, from ``switch`` on)
                there = np.abs(P[:, k] - target).max(axis=1) <= near
                leg += cruise & there & (leg < 5) & ((leg != 2) | (k > switch))
        P[0], V[0] = p0, 0.0
        return P, V

    def _cruise_altitude(self, own: Spec | None) -> float | None:
        """Metres: 5 % of the workspace's height (at least twice the sampling margin) above
        the no-fly boxes of the drone's own task, if one of them walls the workspace off (spans
        its whole width in x or y, so no path goes round it) and there is room above them;
        else None."""
        if own is None:
            return None
        ws = self.mission.workspace
        boxes = [b for b in (self.mission.sets[n] for n in sets_to_avoid(own.formula) if n in self.mission.sets)
                 if isinstance(b, Box) and b.dim == 3]
        width = ws.hi[:2] - ws.lo[:2]
        walls = [b for b in boxes if np.any(np.minimum(b.hi[:2], ws.hi[:2]) - np.maximum(b.lo[:2], ws.lo[:2])
                                            >= width - 2 * self.margin_sampled)]
        if not walls:
            return None
        z = max(float(b.hi[2]) for b in boxes) + max(2 * self.margin_sampled, 0.05 * float(ws.hi[2] - ws.lo[2]))
        return z if z < float(ws.hi[2]) - self.margin_sampled else None

    def own_scores(self, drone_id: str, X: np.ndarray) -> np.ndarray:
        """Exact robustness of candidate sample paths X (C, S, 3) on the drone's own
        conjuncts, capped at minus its violation of the workspace (less a margin); a path
        more than OUTSIDE_REPAIRABLE_M outside scores OUTSIDE_SCORE less its violation, below
        every other: an initial guess far outside the workspace starts the sequential LP
        infeasible, and its first LP may find no way back (a few centimetres it repairs, and
        such a guess can be the better start: map0's goal corner)."""
        ws = self.mission.workspace
        spec = self.own_specs[drone_id]
        rho = robustness_at_start(spec, {drone_id: X}) if spec is not None else np.zeros(len(X))
        lo, hi = ws.lo + self.margin_sampled, ws.hi - self.margin_sampled
        violation = np.maximum(X - hi, lo - X).max(axis=(1, 2))
        return np.where(violation > OUTSIDE_REPAIRABLE_M, OUTSIDE_SCORE - violation, bounded_score(rho, X, lo, hi))

    def initial_paths(self, params: np.ndarray, rng: np.random.Generator,
                      rank: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
        """A path per drone, chosen drone by drone (prioritised planning).

        Each drone's candidates are scored by the exact robustness of its own conjuncts and
        of the conjuncts it shares with the drones chosen before it (separation, say), with
        their chosen paths fixed; ``rank`` picks the rank-th best (0 = best) for restarts.
        """
        m = self.mission
        chosen: dict[str, np.ndarray] = {}  # drone id -> sampled positions (S, 3)
        paths = []
        for j, d in enumerate(m.drones):
            p0, v0 = params[6 * j : 6 * j + 3], params[6 * j + 3 : 6 * j + 6]
            P, V = self.candidates(j, p0, v0, rng)
            X = self.samples_of(P, V)  # (C, S, 3)
            score = self.own_scores(d.id, X)
            for other, Xo in chosen.items():
                spec = self.sub_spec((d.id, other))
                if spec is not None:
                    shared = robustness_at_start(spec, {d.id: X, other: np.broadcast_to(Xo, X.shape)})
                    score = np.minimum(score, shared)
            best = np.argsort(-score, kind="stable")[min(rank, len(score) - 1)]
            chosen[d.id] = X[best]
            paths.append((P[best], V[best]))
        return paths

    # --- solving ------------------------------------------------------------------------
    def params(self, starts: np.ndarray | None = None, velocities: np.ndarray | None = None) -> np.ndarray:
        """Parameter vector: per drone start position and start velocity."""
        starts = np.array([d.start for d in self.mission.drones]) if starts is None else starts
        velocities = np.zeros_like(starts) if velocities is None else velocities
        return np.concatenate([np.concatenate([p, v]) for p, v in zip(starts, velocities)])

    def plan(self, *, seed: int = 0, initial: list[tuple[np.ndarray, np.ndarray]] | None = None,
             warm: FleetPlan | None = None) -> FleetPlan:
        """Plan the mission from the drones' start positions (at rest)."""
        return self._solve(self.params(), seed=seed, initial=initial, warm=warm,
                           z_lb=self._z_lb, z_ub=self._z_ub, g_lb=self._g_lb, g_ub=self._g_ub)

    def replan(self, previous: FleetPlan | Sequence[Trajectory], t_now: float, positions: np.ndarray,
               velocities: np.ndarray | None = None, *, seed: int = 0) -> FleetPlan:
        """Shrinking horizon: keep the elapsed waypoints, put the current waypoint at the
        measured state (positions/velocities (M, 3) at t_now, a waypoint time), re-solve the
        rest warm-started from ``previous`` (a plan, or its trajectories in drone order, as
        read back from a plan file). Elapsed samples are taken from ``previous``."""
        j = round(t_now / self.T)
        if abs(j * self.T - t_now) > 1e-9 or not 0 < j < self.K:
            raise ValueError(f"t_now = {t_now:g} s must be a waypoint time strictly inside the horizon")
        positions = np.asarray(positions, dtype=float)
        if positions.shape != (len(self.mission.drones), 3) or not np.all(np.isfinite(positions)):
            raise ValueError(f"positions must be finite, shape ({len(self.mission.drones)}, 3)")
        velocities = np.zeros_like(positions) if velocities is None else np.asarray(velocities, float)
        before = [dp.trajectory for dp in previous.drones] if isinstance(previous, FleetPlan) else list(previous)
        if len(before) != len(self.mission.drones) or any(
                tr.waypoints.shape != (self.K + 1, 3) for tr in before):
            raise ValueError(f"the previous plan must have {len(self.mission.drones)} trajectories "
                             f"of {self.K + 1} waypoints, like this mission")
        paths = [(tr.waypoints.copy(), tr.velocities.copy()) for tr in before]
        for i, (P, V) in enumerate(paths):
            P[j], V[j] = positions[i], (velocities[i] if self.free else 0.0)
        fixed = self.pack(paths)
        lb, ub = self._z_lb.copy(), self._z_ub.copy()
        K, n_fixed = self.K, j * self.n + 1  # samples up to and including waypoint j
        for _, offset, n_pv, _ in self._layout:
            for block in range(n_pv // K):  # each block is one axis of P or V, K entries
                idx = offset + block * K + np.arange(j)  # waypoints 1..j are fixed
                lb[idx] = ub[idx] = fixed[idx]
            for axis in range(3):  # and so are the samples before them
                idx = offset + n_pv + axis * self.S + np.arange(n_fixed)
                lb[idx] = ub[idx] = fixed[idx]
        if np.any(lb > ub + 1e-12):
            raise ValueError("the measured state violates the mission's workspace or speed limits")
        g_lb, g_ub = self._g_lb.copy(), self._g_ub.copy()
        for start, n_rows in self._g_rows:  # the elapsed segments are history: no limits
            for block in range(n_rows // K):
                idx = start + block * K + np.arange(j)
                g_lb[idx], g_ub[idx] = -np.inf, np.inf
            for axis in range(3):  # nor ties of the fixed samples to the fixed waypoints
                idx = start + n_rows + axis * self.S + np.arange(n_fixed)
                g_lb[idx], g_ub[idx] = -np.inf, np.inf
        self._fixed_segments = j
        try:
            return self._solve(self.params(), seed=seed, initial=paths, warm=None, z_lb=lb, z_ub=ub,
                               g_lb=g_lb, g_ub=g_ub)
        finally:
            self._fixed_segments = 0

    def _solve(self, params, *, seed, initial, warm, z_lb, z_ub, g_lb, g_ub) -> FleetPlan:
        t0 = time.perf_counter()
        deadline = math.inf if self.time_budget_s is None else t0 + self.time_budget_s
        self._best_seen = -math.inf
        rng = np.random.default_rng(seed)
        best, iterations, n, cut = None, 0, 0, False
        for n in range(1, self.max_starts + 1):
            if best is not None and time.perf_counter() >= deadline:
                n, cut = n - 1, True  # the budget is spent: no further start
                break
            self._start = n
            if warm is not None and n == 1:
                z0 = warm.z
            else:
                paths = initial if (initial is not None and n == 1) else self.initial_paths(params, rng, rank=n - 1)
                z0 = self.pack(paths)
            limit = min(self.time_limit_s or math.inf, deadline - time.perf_counter())  # the guess took time too
            if self.solver != "ipopt":
                plan, its = self._solve_slp(z0, params, z_lb, z_ub, g_lb, g_ub,
                                            None if math.isinf(limit) else max(limit, 0.0))
            else:
                plan, its = self._solve_ipopt(z0, warm.w if (warm is not None and n == 1) else None,
                                              params, z_lb, z_ub, g_lb, g_ub, deadline)
            iterations += its
            cut |= time.perf_counter() > deadline
            if best is None or plan.score > best.score:
                best = plan
            if best.score > 0 and best.rho >= self.target_rho:
                break
        if cut and not (best.score > 0 and best.rho >= self.target_rho):
            best.status += f"; time budget of {self.time_budget_s:g} s spent after {n} start(s)"
        best.iterations, best.starts = iterations, n
        best.solve_s = time.perf_counter() - t0
        return best

    def _solve_slp(self, z0, params, z_lb, z_ub, g_lb, g_ub, time_limit_s) -> tuple[FleetPlan, int]:
        offset = np.asarray(self._g_offset(params)).ravel()
        feasible0 = self._feasible(self.unpack(z0, params)) and bool(
            np.all(z0 >= z_lb - 1e-9) and np.all(z0 <= z_ub + 1e-9))

        def on_iterate(it: int, z: np.ndarray, rho: float) -> None:
            self._best_seen = max(self._best_seen, rho)
            self.progress(it, rho, self._best_seen, self._start, self.max_starts)

        accept = (lambda z: self._stop_check(z, params)) if self.mode == "B" else None
        if self.slp_variant == "blocks":
            result = block_ascent.ascend(
                self._blocks, z0, (z_lb, z_ub, g_lb - offset, g_ub - offset), tol=self.tol,
                max_iter=self.max_iter, time_limit_s=time_limit_s,
                margin=self.margin_sampled if self.mode == "B" else None, accept=accept,
                on_iterate=on_iterate if self.progress is not None else None, feasible0=feasible0,
                restarts=self._drone_restarts(params) if self._fixed_segments == 0 else None)
        else:
            result = sequential_lp.maximize(
                self._linear, z0, z_lb=z_lb, z_ub=z_ub, g_lo=g_lb - offset, g_hi=g_ub - offset,
                tol=self.tol, max_iter=self.max_iter, time_limit_s=time_limit_s, accept=accept,
                on_iterate=on_iterate if self.progress is not None else None, feasible0=feasible0)
        return (self._make_plan(result.z, None, params, math.nan, f"slp-{self.slp_variant}: {result.status}"),
                result.iterations)

    @property
    def slp_variant(self) -> str:
        """"joint" or "blocks": the sequential LP this planner runs (see ``solver``)."""
        return resolved_solver(self.solver, len(self.mission.drones)).removeprefix("slp-")

    def own_task_bound(self, drone_id: str, *, time_limit_s: float | None = None,
                       stop_at: float | None = None) -> RobustnessBound:
        """An upper bound on the continuous-time robustness of the drone's own task (the
        conjuncts that mention it alone) over *every* plan within its limits and the
        workspace, from its start at rest: no planner can do better, whatever the other drones
        do (the fleet's robustness is at most the least of these). By MILP
        (:mod:`groundstation.robustness_bound`); its samples are bounded by the workspace and
        by what v_max lets the drone reach from its start, |x(t) - p0| <= v_max t per axis.
        ``stop_at``: stop once a plan of at least this robustness is found (see
        :func:`~groundstation.robustness_bound.robustness_bound`)."""
        ids = [d.id for d in self.mission.drones]
        if drone_id not in ids:
            raise ValueError(f"no drone {drone_id!r} in this mission (drones: {', '.join(ids)})")
        j = ids.index(drone_id)
        spec = self.sub_spec((drone_id,))
        if spec is None:
            raise ValueError(f"drone {drone_id!r} has no task of its own in the spec")
        cols, rows = self._blocks.columns[j], self._blocks.rows[j]  # the drone's own
        g0 = np.asarray(self._g_offset(self.params())).ravel()[rows]
        samples = {drone_id: self._linear.samples[drone_id] - cols[0]}
        return robustness_bound(spec, samples, self._linear.J[rows][:, cols], self._g_lb[rows] - g0,
                                self._g_ub[rows] - g0, *self._reachable(j),
                                reach_slack=lipschitz(spec) * self.mission.drones[j].v_max * self.h / 2,
                                time_limit_s=time_limit_s, stop_at=stop_at)

    def _reachable(self, j: int) -> tuple[np.ndarray, np.ndarray]:
        """Bounds (lo, hi) on drone j's columns of z that every trajectory within its limits
        and the workspace keeps, from its start: waypoints and samples at time t within the
        workspace and within v_max t of the start per axis (|v| <= v_max all along a segment);
        velocities within ±v_max."""
        d, ws = self.mission.drones[j], self.mission.workspace
        n_pv = self._layout[j][2]
        cols = self._blocks.columns[j]
        lo, hi = self._z_lb[cols].copy(), self._z_ub[cols].copy()
        p0 = np.asarray(d.start, dtype=float)
        for first, times in ((0, self.T * np.arange(1, self.K + 1)), (n_pv, self.h * np.arange(self.S))):
            reach = d.v_max * times  # waypoints (P) and samples (Q), axis-major
            for axis in range(3):
                idx = first + axis * times.size + np.arange(times.size)
                lo[idx] = np.maximum(ws.lo[axis], p0[axis] - reach)
                hi[idx] = np.minimum(ws.hi[axis], p0[axis] + reach)
        return lo, hi

    def _drone_restarts(self, params: np.ndarray) -> Callable[[int, np.ndarray], np.ndarray]:
        """``restarts(j, z)`` for block ascent: drone j's candidate paths, packed as its
        columns of z (waypoints, velocities, samples), (CANDIDATES, n_own)."""
        rng = np.random.default_rng(len(self.mission.drones))

        def restarts(j: int, z: np.ndarray) -> np.ndarray:
            return self.pack_drone(*self.candidates(j, params[6 * j : 6 * j + 3],
                                                    params[6 * j + 3 : 6 * j + 6], rng))

        return restarts

    def _solve_ipopt(self, z0, w0, params, z_lb, z_ub, g_lb, g_ub, deadline: float) -> tuple[FleetPlan, int]:
        if w0 is None:
            w0 = self._nlp.start_point(np.clip(z0, z_lb, z_ub), params)
        sol = self._nlp.solve(w0, params, z_lb=z_lb, z_ub=z_ub, g_lb=g_lb, g_ub=g_ub,
                              deadline=None if math.isinf(deadline) else deadline)
        return self._make_plan(sol.z, sol.w, params, sol.smooth, sol.status), sol.iterations

    # --- verification -------------------------------------------------------------------
    def _make_plan(self, z, w, params, smooth, status) -> FleetPlan:
        m = self.verify_mission
        paths = self.unpack(z, params)
        rho_sampled = float(robustness_at_start(m.spec, self.sampled_signals(paths)))
        trajectories = [Trajectory(P, self.T, m.trajectory, given_velocities=V) for P, V in paths]
        t_ref = np.arange(self.S) * self.h
        dense = self._dense_signals(paths)
        rho_dense = float(robustness_at_start(self.dense_spec, dense))
        v_step = self._v_step_dense
        limits_ok = True
        rho = rho_dense - self.L * v_step
        decided = [(str(s.formula), s.time_s, s.value) for s in explain(self.dense_spec, dense)]
        tubes = self.tubes(dense) if rho > 0 else {d.id: np.zeros(self.S) for d in m.drones}
        drones = []
        for j, (d, tr) in enumerate(zip(m.drones, trajectories)):
            p, v, a = tr.sample(t_ref)
            v_used, a_used = tr.limits_used(t_from=self._fixed_segments * self.T)
            limits_ok &= bool(np.all(v_used <= d.v_max + 1e-6) and np.all(a_used <= d.a_max + 1e-6))
            others = [dense[e.id] for e in m.drones if e.id != d.id]
            min_sep = (float(min(np.linalg.norm(dense[d.id] - o, axis=1).min() for o in others))
                       if others else math.inf)
            own = self.own_dense_specs[d.id]
            own_rho = (float(robustness_at_start(own, {d.id: dense[d.id]})) - self.L * v_step
                       if own is not None else math.inf)
            drones.append(DronePlan(
                id=d.id, sysid=d.sysid, trajectory=tr, t=t_ref, p=p, v=v, a=a,
                tube=tubes[d.id], rho_own=own_rho,
                v_used=v_used, a_used=a_used, min_separation=min_sep,
            ))
        inside = all(m.workspace.margin(dense[d.id]).min() >= -1e-9 for d in m.drones)
        if not (limits_ok and inside):  # never report a plan that breaks limits as satisfying
            rho = min(rho, -1e-9)
            status = f"{status} (limits or workspace violated)"
        rho_floor, floor_chain = None, []
        if self.floor_dense_spec is not None:
            rho_floor = float(robustness_at_start(self.floor_dense_spec, dense)) - self.L * v_step
            if rho_floor <= 0:
                floor_chain = [(str(s.formula), s.time_s, s.value) for s in explain(self.floor_dense_spec, dense)]
        return FleetPlan(
            mission=m, drones=drones, rho=rho, rho_sampled=rho_sampled, rho_dense=rho_dense,
            rho_smooth=smooth, delta=self._nlp.delta if self._nlp is not None else math.nan,
            decided_by=decided, mode=self.mode,
            status=status, iterations=0, solve_s=0.0, build_s=self.build_s, starts=1, z=z, w=w,
            tube_floor_m=dict(self.tube_floor), rho_floor=rho_floor, floor_decided_by=floor_chain,
        )

    def tubes(self, dense: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Per drone, the tube half-width at each reference sample (S,), metres, ∞-norm.

        At the dense samples the exact robustness is at least the minimum over the atom
        instances that :func:`~groundstation.stl.minorant.minorant` selects (every argument of a
        minimum, the one that attains each maximum), for any trajectories. Each instance of
        margin v_r now changes by at most L_r,d per metre that drone d moves per axis
        (:meth:`~groundstation.stl.minorant.Rows.atom_lipschitz`: the row's coefficients for
        affine and convex atoms, √3 per drone for concave ones), so it stays positive while
        Σ_d L_r,d (τ_d + v_step) < v_r (v_step: the most a drone moves per axis between dense
        samples); each drone may take τ_d = v_r / L_r − v_step, L_r = Σ_d L_r,d, for each
        instance that sees it at that instant. The tube at
        a reference sample is the smallest over the dense samples of the segments on both
        sides (the onboard reference uses the smaller neighbour in between), capped at
        TUBE_MAX_M where no row sees the drone.
        """
        v_step = self._v_step_dense
        per_dense = {d.id: np.full(next(iter(dense.values())).shape[0], np.inf) for d in self.mission.drones}
        for rows in minorant(self.dense_spec, dense).rows:
            width = rows.value(dense) / rows.atom_lipschitz() - v_step
            for signal, t, _ in rows.terms:
                np.minimum.at(per_dense[signal], t, width)
        out = {}
        F = DENSE_FACTOR
        for name, tau in per_dense.items():
            tau = np.clip(np.minimum(tau, TUBE_MAX_M), 0.0, None)
            k = np.arange(self.S)
            out[name] = np.array([tau[max(0, (i - 1) * F): (i + 1) * F + 1].min() for i in k])
        return out


def _centre(s) -> np.ndarray | None:
    """A representative interior point of a set (None for complements): a box's or ball's
    centre, a polytope's Chebyshev centre (the centre of its largest inscribed ball)."""
    if isinstance(s, (Box, Ball)):
        return s.center
    if isinstance(s, Polytope):
        from scipy.optimize import linprog

        # max r  s.t.  a_i·x + r <= b_i  (rows of A have unit norm)
        n = s.dim
        res = linprog(c=np.r_[np.zeros(n), -1.0], A_ub=np.c_[s.A, np.ones(len(s.b))], b_ub=s.b,
                      bounds=[(None, None)] * n + [(0, None)], method="highs")
        return res.x[:n] if res.status == 0 else None
    return None


FALLBACK_SOLVER = {"slp-joint": "slp-blocks", "slp-blocks": "slp-joint", "ipopt": "slp"}


def plan_with_fallback(mission: Mission, *, solver: str = "slp", fallback: bool = True,
                       time_budget_s: float | None = None,
                       progress: Callable[[str, int, float, float], None] | None = None,
                       say: Callable[[str], None] | None = None,
                       **options) -> tuple[FleetPlanner, FleetPlan]:
    """Plan with ``solver``; when its plan does not satisfy, or leaves a drone less tube than
    its floor (``FleetPlan.score`` ≤ 0), plan again with the other one
    (:data:`FALLBACK_SOLVER`: the other sequential LP, or the SLP after IPOPT) and keep the
    plan with the better score (the exact robustness, floored if a floor was asked). Returns
    (the planner of that plan, the plan).

    ``time_budget_s`` covers both solves (the second gets what is left); ``progress(solver,
    iteration, objective, best, start, starts)`` as FleetPlanner's with the solver's name in front; ``say``
    hears the switch and its outcome in one line each; ``options`` go to both planners.
    """
    started = time.perf_counter()

    def planner_for(name: str, budget: float | None) -> FleetPlanner:
        shown = None if progress is None else (lambda *args: progress(name, *args))
        return FleetPlanner(mission, solver=name, time_budget_s=budget, progress=shown, **options)

    name = resolved_solver(solver, len(mission.drones))
    first = planner_for(name, time_budget_s)
    plan = first.plan()
    left = None if time_budget_s is None else time_budget_s - (time.perf_counter() - started)
    if plan.score > 0 or not fallback or (left is not None and left <= 0):
        return first, plan
    other = FALLBACK_SOLVER[name]
    if say is not None:
        say(f"{name} did not satisfy the spec (robustness {plan.rho:+.4f}): trying {other}" if not plan.satisfied
            else f"{name} did not meet the tube floor (floored robustness {plan.rho_floor:+.4f}): trying {other}")
    second = planner_for(resolved_solver(other, len(mission.drones)), left)
    plan2 = second.plan()
    keep = plan2.score > plan.score
    if say is not None:
        floor = "" if plan2.rho_floor is None else f", floored {plan2.rho_floor:+.4f}"
        say(f"{other}: robustness {plan2.rho:+.4f}{floor} ({'satisfied' if plan2.satisfied else 'NOT satisfied'}"
            f"{'' if plan2.floor_met else ', floor not met'}); keeping the plan of {other if keep else name}")
    return (second, plan2) if keep else (first, plan)
