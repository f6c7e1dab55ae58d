r"""Contract-driven robust MPC: RAMPC (robust), SAMPC (chance constraints), fixed baseline.

Every control period k (a camera frame at t_k = k h, its estimate ready δ later):

1. the estimate x̂_k of the setting σ_k chosen last period arrives (or not: a deadline
   miss, then the nominal input alone is applied and the deviation grows open-loop);
   Where the actuation delay spans q whole periods (``actuation="at_tick"`` with a dead time
   of a period or more), x̂ is the estimate predicted q periods on with the inputs already
   sent, z the nominal of that state, and the plan is read q periods on (per axis);
2. it is checked against the deviation bound (x̂ − z must lie in D_k ⊕ E_σ); outside it,
   a disturbance beyond W or a bad estimate broke the assumptions: the nominal is reset to
   the estimate and the event reported;
3. a setting s is *admissible this period* when, over its horizon window, the deviation
   bound of all steps actually taken so far (carried by s from the next frame on), the
   new deviations under s, the terminal set and the model-consistent reference's offset fit
   inside the tube ahead, and the input tightening fits a_max (a setting not flown last
   period needs ``admit_margin_m`` of room, a hysteresis); the tightened QP
   (:mod:`onboard.control.qp`) of every admissible setting is solved from the nominal z_k;
4. the setting minimising  J*_s + N·tr(Q Σ_dev,s) + α π_s  is chosen for the next frame
   and u_k = v_0 + K_σ (x̂_k − z_k) is applied from t_k + δ_σ on (``actuation="after_estimate"``,
   the method's time-triggered loop) or at once (``"at_tick"``, the onboard service, whose
   estimate was carried to the tick), θ more for the autopilot;
5. if no setting is admissible or every QP is infeasible: the soft-constrained QP of the
   least-violating setting from the estimate, and if that fails too, braking (u = −g v̂);
   both reported, never raised.

The nominal tracks the plan's reference as the nominal model flies it under the terminal
law (:func:`onboard.control.ingredients.consistent_reference`), computed once per plan on
the tick grid; its terminal set is a small box around that reference. Recursive
feasibility holds while the chosen setting stays admissible; a setting that stops being
admissible as the tube narrows is dropped before its QP can fail, and the choice moves to
one that fits.

``ContractMPC(table, cfg)`` is RAMPC (``cfg.policy = "robust"``) or SAMPC (``"chance"``);
``ContractMPC(table, cfg, only="100")`` is the fixed-setting baseline. Units: metres,
seconds, m/s² in ENU. The robust guarantee (the true state stays in the tube) holds for
disturbances in W, estimation errors within ε, and frames on time; see
:mod:`onboard.control.ingredients` for the sets and their approximations.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from onboard.control.config import ControllerConfig
from onboard.control.deviation import DeviationBound
from onboard.control.ingredients import (AXES, SettingIngredients, build_ingredients, chance_quantile,
                                         consistent_reference)
from onboard.control.qp import QPResult, TubeQP
from onboard.reference import Reference
from wire.contracts import ContractTable

CONSISTENCY_TOL = 1e-6
CHANCE_CONSISTENCY_Z = 5.0  # SAMPC: an estimate this many σ off the bound breaks the model


@dataclass
class Decision:
    """What the controller decided for one period.

    Attributes:
        t_s: frame time, s since the plan's t0.
        u_mps2: (3,) acceleration setpoint (ENU).
        delay_s: the delay δ of the setting whose estimate was used (its contract's); the
            input acts ``cfg.actuation_delay_s(delay_s)`` + θ after t_s.
        setting: the setting chosen for the next frame.
        fallback: "" (tube MPC), "soft" (soft-constrained QP) or "brake".
        events: what happened ("deadline miss", "outside the deviation bound: nominal reset",
            "no setting admissible for the tube ahead (…)" with by how much the position and the
            input needs break their bounds, "admissible, not solved: …" with the QPs' statuses, ...).
        costs: per setting, the total cost (inf if infeasible or not admissible, NaN if
            pruned: its constant term alone exceeded the best total).
        tube_margin_m: at the next frame (per axis q periods later where the delay spans q
            whole periods), the smallest distance the true position is guaranteed to keep
            from the tube's edge (negative: not guaranteed).
        solve_s: wall time of the whole decision, s.
        nominal_p_m: (3,) the nominal position at this frame (q periods on, per axis).
        admissible: the settings admissible this period (their QPs were candidates).
    """

    t_s: float
    u_mps2: np.ndarray
    delay_s: float
    setting: str
    fallback: str
    events: list[str]
    costs: dict[str, float]
    tube_margin_m: float
    solve_s: float
    nominal_p_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    admissible: list[str] = field(default_factory=list)

    @property
    def failsafe(self) -> str:
        """What ``wire.Health.failsafe`` reports for this decision ("" when none)."""
        return f"mpc:{self.fallback}" if self.fallback else ""


class ContractMPC:
    """RAMPC / SAMPC / fixed-setting tube MPC over an estimator's contract table.

    Args:
        table: the estimator's contract table (settings cheapest first).
        cfg: controller configuration.
        only: restrict to this one setting (the fixed-setting baseline).
    """

    def __init__(self, table: ContractTable, cfg: ControllerConfig | None = None,
                 only: str | None = None) -> None:
        self.cfg = cfg or ControllerConfig()
        if abs(table.control_period_s - self.cfg.period_s) > 1e-12:
            table = table.model_copy(update={"control_period_s": self.cfg.period_s})
        dead = max(self.cfg.dead_time_s)
        # after the estimate, the settings' delays differ: the whole periods the prediction
        # covers must be the same for all (none); at the tick no setting's delay acts
        settings = [s for s in table.settings if s.admissible and (
            self.cfg.actuation == "at_tick" or s.delay_s + dead < self.cfg.period_s)]
        if only is not None:
            settings = [s for s in settings if s.setting == only]
            if not settings:
                names = [s.setting for s in table.admissible()]
                raise ValueError(f"setting {only!r} is not an admissible setting of the table ({names})")
        if not settings:
            raise ValueError(f"no setting of the {table.estimator} table has a delay (plus the model's "
                             f"{dead:g} s dead time) below the control period {self.cfg.period_s} s"
                             + (" (actuation after the estimate)" if self.cfg.actuation == "after_estimate" else ""))
        self.table = table
        self.name = ("sampc" if self.cfg.policy == "chance" else "rampc") if only is None else f"fixed:{only}"
        self.ings: list[SettingIngredients] = [build_ingredients(i, s, self.cfg) for i, s in enumerate(settings)]
        self.qps = [TubeQP(g, self.cfg) for g in self.ings]
        for qp in self.qps:  # the bounds that prune the settings' QPs (the step-0 setting is any of them)
            qp.condense_for(self.ings)
        self._soft_qps: dict[int, TubeQP] = {}
        accurate = min(range(len(self.ings)), key=lambda i: self.ings[i].contract.error_m)
        self.accurate = accurate
        self.m = self.ings[0].A_aug.shape[1]
        self.n = self.m - 1
        self.periods = self.ings[0].periods  # (3,) whole periods of delay: the state is predicted so far
        self._ahead = int(self.periods.max())
        z = chance_quantile(self.cfg.risk_zeta) if self.cfg.policy == "chance" else None
        self.dev = DeviationBound(self.m, self.cfg.history_blocks, self.ings[accurate].T, z)
        worst = max(self.dev.contraction(g.Phi) for g in self.ings)
        if worst >= 1.0:
            raise ValueError(f"the settings' ancillary loops do not contract in common coordinates "
                             f"({worst:.3f} ≥ 1): choose other gains")
        self._a_max = np.array(self.cfg.a_max_mps2)
        self._ws_lo = np.array(self.cfg.workspace_min_m)
        self._ws_hi = np.array(self.cfg.workspace_max_m)
        self._drag = np.array(self.cfg.drag_per_s)
        self._lag = np.array(self.cfg.lag_s)
        self.reference: Reference | None = None
        self.admissible = [True] * len(self.ings)  # this period's
        self.misses = 0
        self.fallbacks = 0

    def tube_needed_m(self) -> float:
        """The least tube half-width (m) in which some setting can fly on: the most accurate
        setting's stationary bound plus its terminal set, over the axes, with the solver's
        margin and the admission margin. What a planner must leave this controller."""
        return float(min((g.stationary_pos + g.omega_pos).max() for g in self.ings)
                     + self.cfg.solver_margin_m + self.cfg.admit_margin_m)

    def soft_qp(self, index: int) -> TubeQP:
        """The soft-constrained QP of setting ``index`` (built on first use)."""
        if index not in self._soft_qps:
            self._soft_qps[index] = TubeQP(self.ings[index], self.cfg, soft=True)
        return self._soft_qps[index]

    # ------------------------------------------------------------------ setup
    def start(self, reference: Reference, p_est_m: np.ndarray, v_est_mps: np.ndarray,
              a_est_mps2: np.ndarray | None = None, u_prev_mps2: np.ndarray | None = None,
              setting: str | None = None, phase_s: float = 0.0) -> list[str]:
        """Begin tracking ``reference`` from an estimate; returns notes on the settings.

        ``phase_s``: the ticks' offset within the period (frames at phase_s + k h). A note
        names every setting whose stationary deviation bound does not fit the plan's tube
        everywhere, and how much of the plan it cannot fly.
        """
        self.reference = reference
        self._grid(phase_s, reference.duration_s)
        notes = []
        for g in self.ings:
            need = float((g.stationary_pos + g.omega_pos).max() + self.cfg.solver_margin_m)
            narrow = float(np.mean(reference.tube_m < need))
            if narrow > 0:
                notes.append(f"setting {g.name}: needs a tube of {need:.3f} m; the plan's is narrower for "
                             f"{100 * narrow:.0f} % of its samples (narrowest {reference.tube_m.min():.3f} m)")
        self.sigma = self.accurate if setting is None else self._index(setting)
        u_prev = np.zeros(AXES) if u_prev_mps2 is None else np.asarray(u_prev_mps2, float)
        self.sent = np.tile(u_prev[:, None], (1, self._ahead + 2))  # (3, q + 2) inputs sent, oldest first
        self.a_model = u_prev.copy()  # the lag state as the model filters the applied inputs
        self._reset_nominal(self._estimated_state(p_est_m, v_est_mps, a_est_mps2))
        self.misses = 0
        self.fallbacks = 0
        return notes

    def retarget(self, reference: Reference) -> None:
        """Track ``reference`` from the next period on: a new version of the plan being flown
        (the same t0, continuous at the present). The nominal state, the deviation bound and
        the setting carry over; only the plan ahead changes."""
        if self.reference is None:
            raise RuntimeError("call start() with a reference first")
        self.reference = reference
        self._grid(self._phase, reference.duration_s)

    def _grid(self, phase_s: float, until_s: float) -> None:
        """Model-consistent references of every setting on the ticks phase_s + j h up to until_s + N h."""
        h = self.cfg.period_s
        self._phase = phase_s % h
        ahead = self.cfg.horizon + self._ahead + 3
        count = int(np.ceil((until_s - self._phase) / h)) + ahead
        self._ticks = self._phase + h * np.arange(max(count, ahead))
        self._xi_star, self._u_star = consistent_reference(self.ings, self.reference, self._ticks, self._drag,
                                                                 self._lag)
        p, _, _, tube = self.reference.at(self._ticks, beyond="coast")
        self._p_ticks, self._tube_ticks = p.T.copy(), tube  # (3, J), (J,): the plan at the ticks

    def _tick_index(self, t_s: float) -> int:
        """Index of t_s on the tick grid; the grid is rebuilt when t_s is off it or past it."""
        h = self.cfg.period_s
        j = int(round((t_s - self._phase) / h))
        if (abs(t_s - self._phase - j * h) > 1e-6 or j < 0
                or j + self.cfg.horizon + self._ahead + 1 >= len(self._ticks)):
            self._grid(t_s, max(self.reference.duration_s, t_s))
            j = int(round((t_s - self._phase) / h))
        return j

    def _index(self, name: str) -> int:
        for i, g in enumerate(self.ings):
            if g.name == name:
                return i
        raise ValueError(f"unknown setting {name!r}")

    @property
    def u_prev(self) -> np.ndarray:
        """(3,) the input sent last period."""
        return self.sent[:, -1]

    def _estimated_state(self, p, v, a) -> np.ndarray:
        """(3, n) the state the controller works on: the estimate (p, v[, a]), predicted over the
        delay's whole periods with the inputs already sent (:meth:`DelayedDiscreteModel.predict`)."""
        x = np.zeros((AXES, self.n))
        x[:, 0] = p
        x[:, 1] = v
        if self.n == 3:
            x[:, 2] = self.a_model if a is None else a
        if self._ahead == 0:
            return x
        models = self.ings[self.sigma].models
        return np.stack([models[axis].predict(x[axis], self.sent[axis]) for axis in range(AXES)])

    def _reset_nominal(self, x_hat: np.ndarray) -> None:
        """Nominal := estimate; the deviation is then the estimation error of σ."""
        g = self.ings[self.sigma]
        self.z = x_hat.copy()
        self.v_prev = self.u_prev.copy()
        self.dev.reset(g.e_half, g.e_sigma)
        for qp in self.qps + list(self._soft_qps.values()):
            qp._last_x = None

    def _apply(self, g: SettingIngredients, u: np.ndarray) -> None:
        """Book-keeping of an applied input: the inputs sent and the model's lag state (of the
        present, not the predicted, state: it takes u_{k−q−1} and u_{k−q})."""
        self.sent = np.concatenate([self.sent[:, 1:], np.asarray(u, float)[:, None]], axis=1)
        if self.n == 3:
            q = self.periods
            held, new = self.sent[np.arange(AXES), -q - 2], self.sent[np.arange(AXES), -q - 1]
            self.a_model = g.A[:, 2, 2] * self.a_model + g.B1[:, 2] * held + g.B2[:, 2] * new

    @staticmethod
    def _advance(g: SettingIngredients, x: np.ndarray, u_held: np.ndarray, u: np.ndarray) -> np.ndarray:
        """x (3, n) one period on with g's model: A x + B1 u_held + B2 u."""
        return np.einsum("aij,aj->ai", g.A, x) + g.B1 * u_held[:, None] + g.B2 * u[:, None]

    # ------------------------------------------------------------------ one period
    def step(self, t_s: float, p_est_m: np.ndarray | None, v_est_mps: np.ndarray | None = None,
             a_est_mps2: np.ndarray | None = None) -> Decision:
        """Decide for the frame at t_s (s since t0); ``p_est_m=None`` is a deadline miss."""
        if self.reference is None:
            raise RuntimeError("call start() with a reference first")
        started = time.perf_counter()
        events: list[str] = []
        g = self.ings[self.sigma]
        xi_nom = np.hstack([self.z, self.v_prev[:, None]])

        if p_est_m is None or v_est_mps is None or not (
                np.all(np.isfinite(p_est_m)) and np.all(np.isfinite(v_est_mps))):
            events.append("deadline miss" if p_est_m is None else "estimate not finite: ignored")
            self.misses += 1
            return self._open_loop_step(t_s, g, events, started)

        x_hat = self._estimated_state(p_est_m, v_est_mps, a_est_mps2)
        diff = np.hstack([x_hat - self.z, (self.u_prev - self.v_prev)[:, None]])
        if not self._consistent(diff, g):
            events.append("outside the deviation bound (disturbance beyond W or a bad estimate): nominal reset")
            self._reset_nominal(x_hat)
            xi_nom = np.hstack([self.z, self.v_prev[:, None]])
            diff = np.hstack([np.zeros_like(self.z), (self.u_prev - self.v_prev)[:, None]])
        u_fb = np.einsum("am,am->a", diff, g.K)

        # Deviation after this step (the same for every candidate).
        self.dev.propagate(g.Phi, g.G, g.G_cov)
        win = self._windows(t_s)
        rows = 2 * self.cfg.horizon
        sup = self.dev.support(np.concatenate([c.c_rows for c in self.ings], axis=1))
        tightening = {c.index: self._tightening(win, c, sup[:, i * rows:(i + 1) * rows])
                      for i, c in enumerate(self.ings)}
        room = [0.0 if c.index == self.sigma else -self.cfg.admit_margin_m for c in self.ings]
        self.admissible = [tightening[c.index]["pos_excess"] <= room[c.index] and tightening[c.index]["inp_excess"] <= 0
                           for c in self.ings]
        active = [c for c in self.ings if self.admissible[c.index]]
        results: dict[int, QPResult] = {}
        totals = {c.name: np.inf for c in self.ings}
        # Cheapest constant term first: J* is at least the unconstrained optimum (≥ 0), so a
        # setting whose bound plus its constant term is above the best total so far cannot
        # win (``prune``; the argmin is unchanged).
        extra = {c.index: (c.expected_cost if self.cfg.expected_error_cost else 0.0) + self.cfg.alpha * c.cost
                 for c in active}
        best_total = np.inf
        for cand in sorted(active, key=lambda c: extra[c.index]):
            if self.cfg.prune and np.isfinite(best_total) and (
                    extra[cand.index] >= best_total or extra[cand.index] + self._cost_bound(win, cand, g) >= best_total):
                totals[cand.name] = np.nan  # not solved: cannot be the argmin
                continue
            res = self._solve_candidate(win, cand, tightening[cand.index], g, u_fb)
            results[cand.index] = res
            if res.ok:
                totals[cand.name] = res.cost + extra[cand.index]
                best_total = min(best_total, totals[cand.name])
        if not active:
            pos_excess = min(t["pos_excess"] for t in tightening.values())
            inp_excess = min(t["inp_excess"] for t in tightening.values())
            events.append(f"no setting admissible for the tube ahead (position need over the tube by "
                          f"{pos_excess:+.3f} m, input need over its bound by {inp_excess:+.2f} m/s², the least of the settings)")
        unsolved = [f"{self.ings[i].name} ({r.status})" for i, r in results.items() if not r.ok]
        if unsolved:
            events.append("admissible, not solved: " + ", ".join(unsolved))

        best = min(results, key=lambda i: totals[self.ings[i].name], default=None)
        if best is not None and np.isfinite(totals[self.ings[best].name]):
            res = results[best]
            v0 = res.V[:, 0]
            u = v0 + u_fb
            z_next = res.X[:, 0, :]
            self._apply(g, u)
            self.v_prev, self.z = v0, z_next
            self.sigma = best
            t = tightening[best]
            margin = float(np.min(win["tube"][:, 0] - t["pos"][:, 0] + self.cfg.solver_margin_m
                                  - np.abs(z_next[:, 0] - win["p_ref"][:, 0])))
            return Decision(t_s, u, g.contract.delay_s, self.ings[best].name, "", events, totals, margin,
                            time.perf_counter() - started, nominal_p_m=xi_nom[:, 0].copy(),
                            admissible=[c.name for c in active])
        least = min(self.ings, key=lambda c: (tightening[c.index]["violation"], tightening[c.index]["pos_excess"]))
        return self._fallback(t_s, x_hat, g, least, events, totals, started, [c.name for c in active])

    def _consistent(self, diff: np.ndarray, g: SettingIngredients) -> bool:
        bound = self.dev.half_widths()
        if self.cfg.policy == "chance":
            bound = bound / max(self.dev.chance_z, 1e-9) * CHANCE_CONSISTENCY_Z
        return bool(np.all(np.abs(diff[:, :self.n]) <= bound[:, :self.n] + g.e_half[:, :self.n] + CONSISTENCY_TOL))

    def _windows(self, t_s: float) -> dict:
        """The plan at x_1..x_N (p_ref (3, N), tube (3, N)), and per setting its model-consistent
        reference for x_1..x_N, the terminal ξ*_N and u* for v_0..v_{N−1}; per axis q periods
        on where the delay spans q whole periods (x_j is the state at t_{j+q})."""
        N = self.cfg.horizon
        j = self._tick_index(t_s)
        ticks = j + self.periods[:, None] + np.arange(1, N + 1)[None, :]  # (3, N): x_1..x_N's ticks
        axis = np.arange(AXES)[:, None]
        xi = self._xi_star[:, ticks, axis]  # (S, 3, N, m)
        return {"p_ref": self._p_ticks[axis, ticks], "tube": self._tube_ticks[ticks],
                "x_ref": xi[..., :self.n],  # (S, 3, N, n)
                "xi_N": xi[:, :, -1],  # (S, 3, m)
                "u_ref": self._u_star[:, ticks - 1, axis]}  # (S, 3, N)

    def _tightening(self, win: dict, cand: SettingIngredients, sup: np.ndarray) -> dict:
        """Candidate's tightening over the window, and by how much it breaks the tube ahead.

        sup (3, 2N): the current deviation's support on the rows e_p Φ^j, K Φ^j. Returns
        pos (3, N) and inp (3, N) tightenings; ``pos_excess``, the largest excess (m) of the
        position need over the tube; ``inp_excess``, that of the input tightening plus the
        consistent reference's input over a_max (m/s²); both ≤ 0 is admissible.
        ``violation`` (m) ranks the settings when none is
        admissible: the positive parts of both, the input's scaled by h².

        At the window's last step the need is the setting's *stationary* bound (where its
        deviation goes if it flies on) plus Ω and the consistent reference's offset from
        the plan: a setting is taken only where it could go on flying at the end of its
        window, so that a cheap setting is left while the accurate ones can still shrink the
        deviation before the tube narrows, not once it is too late for any setting.
        """
        N = self.cfg.horizon
        pos = sup[:, :N] + cand.pos_future + self.cfg.solver_margin_m
        inp = np.zeros((AXES, N))
        inp[:, 1:] = sup[:, N:2 * N - 1] + cand.inp_future[:, 1:N]
        offset_N = np.abs(win["xi_N"][cand.index][:, 0] - win["p_ref"][:, -1])
        need = pos.copy()
        need[:, -1] = np.maximum(need[:, -1], cand.stationary_pos + self.cfg.solver_margin_m) + cand.omega_pos + offset_N
        pos_excess = float((need - win["tube"]).max())
        inp_excess = float((inp + np.abs(win["u_ref"][cand.index]) - self._a_max[:, None]).max())
        h = self.cfg.period_s
        return {"pos": pos, "inp": inp, "pos_excess": pos_excess, "inp_excess": inp_excess,
                "violation": max(pos_excess, 0.0) + max(inp_excess, 0.0) * h * h}

    def _cost_bound(self, win: dict, cand: SettingIngredients, now: SettingIngredients) -> float:
        """A lower bound of the candidate's J* this period: its unconstrained optimum."""
        i = cand.index
        return self.qps[i].unconstrained_cost(self.z, self.v_prev, now, win["x_ref"][i], win["u_ref"][i])

    def _solve_candidate(self, win: dict, cand: SettingIngredients, tight: dict, now: SettingIngredients,
                         u_fb: np.ndarray) -> QPResult:
        i = cand.index
        x_ref, p_ref, tube, u_ref = win["x_ref"][i], win["p_ref"], win["tube"], win["u_ref"][i]
        t_pos, t_inp = tight["pos"], tight["inp"]
        pos_lo = np.maximum(p_ref - tube + t_pos, self._ws_lo[:, None] + t_pos)
        pos_hi = np.minimum(p_ref + tube - t_pos, self._ws_hi[:, None] - t_pos)
        inp_hi = self._a_max[:, None] - t_inp
        inp_lo = -inp_hi
        inp_hi[:, 0] -= u_fb  # step 0: the feedback part is known exactly
        inp_lo[:, 0] -= u_fb
        return self.qps[i].solve(self.z, self.v_prev, now, x_ref, u_ref, pos_lo, pos_hi, inp_lo,
                                 inp_hi, win["xi_N"][i])

    def _open_loop_step(self, t_s: float, g: SettingIngredients, events: list[str], started: float) -> Decision:
        """No estimate: apply the nominal plan's next input; the deviation grows open-loop."""
        qp = self.qps[self.sigma]
        if qp._last_x is not None:
            nv = qp.nvar
            x = qp._last_x.reshape(AXES, nv)
            v0 = x[:, qp.nx + 1] if self.cfg.horizon > 1 else x[:, qp.nx]
        else:
            v0 = np.clip(-self.cfg.brake_gain_per_s * self.z[:, 1], -self._a_max, self._a_max)
        u = np.clip(v0, -self._a_max, self._a_max)
        z_next = self._advance(g, self.z, self.v_prev, u)
        self.dev.propagate(g.A_aug, g.W_gen, g.W_cov)
        self._apply(g, u)
        self.v_prev, self.z = u.copy(), z_next
        if qp._last_x is not None:
            qp._last_x = qp._shifted(qp._last_x)
        return Decision(t_s, u, g.contract.delay_s, g.name, "", events, {}, -np.inf,
                        time.perf_counter() - started, nominal_p_m=self.z[:, 0].copy())

    def _fallback(self, t_s, x_hat, g, least: SettingIngredients, events, totals, started,
                  admissible: list[str]) -> Decision:
        """No admissible setting solved: the soft QP of the least-violating setting from the estimate, then brake."""
        self.fallbacks += 1
        self.sigma = least.index
        self.z = x_hat.copy()
        self.v_prev = self.u_prev.copy()
        N = self.cfg.horizon
        win = self._windows(t_s)
        i = least.index
        x_ref, p_ref, tube, u_ref = win["x_ref"][i], win["p_ref"], win["tube"], win["u_ref"][i]
        pos_lo = np.maximum(p_ref - tube, self._ws_lo[:, None])
        pos_hi = np.minimum(p_ref + tube, self._ws_hi[:, None])
        inp_hi = np.tile(self._a_max[:, None], (1, N))
        res = self.soft_qp(i).solve(self.z, self.v_prev, g, x_ref, u_ref, pos_lo, pos_hi, -inp_hi, inp_hi, None)
        if res.ok:
            u, kind = res.V[:, 0], "soft"
            events.append(f"no admissible setting solved: soft-constrained QP of setting {least.name} "
                          f"(tube exceeded by up to {res.slack_max_m:.3f} m)")
        else:
            u = np.clip(-self.cfg.brake_gain_per_s * x_hat[:, 1], -self._a_max, self._a_max)
            kind = "brake"
            events.append(f"no admissible setting solved and the soft QP failed ({res.status}): braking")
        # The nominal restarts from the estimate at the next frame.
        z_next = self._advance(g, x_hat, self.u_prev, u)
        self._apply(g, u)
        self.v_prev, self.z = u.copy(), z_next
        # True state − z_next = −A_aug e_k + w_k: the current estimate's error carried one step.
        self.dev.reset(g.e_half, g.e_sigma)
        self.dev.propagate(g.A_aug, g.W_gen, g.W_cov)
        for qp in self.qps:
            qp._last_x = None
        return Decision(t_s, u, g.contract.delay_s, least.name, kind, events, totals, -np.inf,
                        time.perf_counter() - started, nominal_p_m=x_hat[:, 0].copy(), admissible=admissible)
