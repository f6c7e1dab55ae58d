r"""Contract-driven robust MPC: RAMPC (robust), SAMPC (chance constraints), fixed baseline.

Every control period k (a camera frame at t_k = k h, its estimate ready δ later):

1. the estimate x̂_k of the setting σ_k chosen last period arrives (or not: a deadline
   miss, then the nominal input alone is applied and the deviation grows open-loop);
2. it is checked against the deviation bound (x̂ − z must lie in D_k ⊕ E_σ); outside it,
   a disturbance beyond W or a bad estimate broke the assumptions: the nominal is reset to
   the estimate and the event reported;
3. for every candidate setting s the tightened QP (:mod:`onboard.control.qp`) is solved
   from the nominal state z_k, with the deviation bound of all steps actually taken so far
   and setting s assumed from the next frame on;
4. the setting minimising  J*_s + N·tr(Q Σ_dev,s) + α π_s  is chosen for the next frame
   and u_k = v_0 + K_σ (x̂_k − z_k) is applied from t_k + δ_σ on;
5. if every QP is infeasible: the soft-constrained QP of the most accurate setting from
   the estimate, and if that fails too, braking (u = −g v̂); both reported, never raised.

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
from onboard.control.ingredients import AXES, SettingIngredients, build_ingredients, chance_quantile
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
        u_mps2: (3,) acceleration setpoint (ENU), applied from t_s + delay_s.
        delay_s: actuation delay of this period (the setting whose estimate was used).
        setting: the setting chosen for the next frame.
        fallback: "" (tube MPC), "soft" (soft-constrained QP) or "brake".
        events: what happened ("deadline miss", "outside the deviation bound: nominal reset",
            "no admissible setting", ...).
        costs: per setting, the total cost (inf if infeasible or not admissible, NaN if
            pruned: its constant term alone exceeded the best total).
        tube_margin_m: at the next frame, the smallest distance the true position is
            guaranteed to keep from the tube's edge (negative: not guaranteed).
        solve_s: wall time of the whole decision, s.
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
        settings = [s for s in table.settings if s.admissible and s.delay_s < self.cfg.period_s]
        if only is not None:
            settings = [s for s in settings if s.setting == only]
            if not settings:
                names = [s.setting for s in table.admissible()]
                raise ValueError(f"setting {only!r} is not an admissible setting of the table ({names})")
        if not settings:
            raise ValueError(f"no setting of the {table.estimator} table has a delay below the "
                             f"control period {self.cfg.period_s} s")
        self.table = table
        self.name = ("sampc" if self.cfg.policy == "chance" else "rampc") if only is None else f"fixed:{only}"
        self.ings: list[SettingIngredients] = [build_ingredients(i, s, self.cfg) for i, s in enumerate(settings)]
        self.qps = [TubeQP(g, self.cfg) for g in self.ings]
        accurate = min(range(len(self.ings)), key=lambda i: self.ings[i].contract.error_m)
        self.accurate = accurate
        self.soft_qp = TubeQP(self.ings[accurate], self.cfg, soft=True)
        self.n = self.ings[0].model.A.shape[0]
        self.m = self.n + 1
        z = chance_quantile(self.cfg.risk_zeta) if self.cfg.policy == "chance" else None
        self.dev = DeviationBound(self.m, self.cfg.history_blocks, self.ings[accurate].T, z)
        worst = max(self.dev.contraction(g.Phi) for g in self.ings)
        if worst >= 1.0:
            raise ValueError(f"the settings' ancillary loops do not contract in common coordinates "
                             f"({worst:.3f} ≥ 1): choose poles_rad_s further apart")
        self._a_max = np.array(self.cfg.a_max_mps2)
        self._ws_lo = np.array(self.cfg.workspace_min_m)
        self._ws_hi = np.array(self.cfg.workspace_max_m)
        self.reference: Reference | None = None
        self.admissible = [True] * len(self.ings)
        self.misses = 0
        self.fallbacks = 0

    # ------------------------------------------------------------------ setup
    def start(self, reference: Reference, p_est_m: np.ndarray, v_est_mps: np.ndarray,
              a_est_mps2: np.ndarray | None = None, u_prev_mps2: np.ndarray | None = None,
              setting: str | None = None) -> list[str]:
        """Begin tracking ``reference`` from an estimate; returns the settings' admissibility notes.

        A setting is admissible for this reference when its stationary deviation bound plus
        its terminal set fit inside the narrowest tube, and its input bound plus the
        reference's largest acceleration fit the acceleration limit.
        """
        self.reference = reference
        w_min = float(reference.tube_m.min())
        a_ref = np.abs(reference.a_mps2).max(axis=0)
        notes = []
        for i, g in enumerate(self.ings):
            pos_need = g.stationary_pos + g.omega_pos + self.cfg.solver_margin_m
            inp_need = g.stationary_inp + g.omega_inp + a_ref
            ok = bool(np.all(pos_need < w_min) and np.all(inp_need < self._a_max))
            self.admissible[i] = ok
            if not ok:
                notes.append(f"setting {g.name}: not admissible for this plan (needs a tube of "
                             f"{pos_need.max():.3f} m, narrowest is {w_min:.3f} m; needs "
                             f"{inp_need.max():.2f} m/s² of {self._a_max.min():.2f})")
        self.sigma = self.accurate if setting is None else self._index(setting)
        self.u_prev = np.zeros(AXES) if u_prev_mps2 is None else np.asarray(u_prev_mps2, float).copy()
        self._reset_nominal(self._state(p_est_m, v_est_mps, a_est_mps2))
        self.misses = 0
        self.fallbacks = 0
        return notes

    def _index(self, name: str) -> int:
        for i, g in enumerate(self.ings):
            if g.name == name:
                return i
        raise ValueError(f"unknown setting {name!r}")

    def _state(self, p, v, a) -> np.ndarray:
        x = np.zeros((AXES, self.n))
        x[:, 0] = p
        x[:, 1] = v
        if self.n == 3:
            x[:, 2] = self.u_prev if a is None else a
        return x

    def _reset_nominal(self, x_hat: np.ndarray) -> None:
        """Nominal := estimate; the deviation is then the estimation error of σ."""
        g = self.ings[self.sigma]
        self.z = x_hat.copy()
        self.v_prev = self.u_prev.copy()
        self.dev.reset(g.e_half, self._sigmas(g))
        for qp in self.qps + [self.soft_qp]:
            qp._last_x = None

    def _sigmas(self, g: SettingIngredients) -> np.ndarray:
        """(3, m) standard deviations of the estimation error of setting g."""
        sig = np.zeros((AXES, self.m))
        sig[:, 0] = g.contract.sigma_m
        sig[:, 1:self.n] = g.e_half[:, 1:self.n] / 1.645
        return sig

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

        x_hat = self._state(p_est_m, v_est_mps, a_est_mps2)
        diff = np.hstack([x_hat - self.z, (self.u_prev - self.v_prev)[:, None]])
        if not self._consistent(diff, g):
            events.append("outside the deviation bound (disturbance beyond W or a bad estimate): nominal reset")
            self._reset_nominal(x_hat)
            xi_nom = np.hstack([self.z, self.v_prev[:, None]])
            diff = np.hstack([np.zeros_like(self.z), (self.u_prev - self.v_prev)[:, None]])
        u_fb = diff @ g.K  # (3,)

        # Deviation after this step (the same for every candidate).
        self.dev.propagate(g.Phi, g.G, g.G_cov)
        active = [c for i, c in enumerate(self.ings) if self.admissible[i]]
        win = self._windows(t_s, g, active)
        if active:  # the deviation's supports for every candidate's rows at once
            sup = self.dev.support(np.vstack([c.c_rows for c in active]))
            rows = 2 * self.cfg.horizon
            win["support"] = {c.index: sup[:, i * rows:(i + 1) * rows] for i, c in enumerate(active)}
        results: dict[int, QPResult] = {}
        totals = {c.name: np.inf for c in self.ings}
        margins: dict[str, float] = {}
        # Cheapest constant term first: J* ≥ 0, so a setting whose constant term alone is
        # above the best total so far cannot win (``prune``; the argmin is unchanged).
        extra = {c.index: (c.expected_cost if self.cfg.expected_error_cost else 0.0) + self.cfg.alpha * c.cost
                 for c in active}
        best_total = np.inf
        for cand in sorted(active, key=lambda c: extra[c.index]):
            if self.cfg.prune and extra[cand.index] >= best_total:
                totals[cand.name] = np.nan  # not solved: cannot be the argmin
                continue
            res, margin = self._solve_candidate(win, cand, self.qps[cand.index], g, u_fb)
            results[cand.index] = res
            margins[cand.name] = margin
            if res.ok:
                totals[cand.name] = res.cost + extra[cand.index]
                best_total = min(best_total, totals[cand.name])
        if not any(self.admissible):
            events.append("no admissible setting for this plan")

        best = min(results, key=lambda i: totals[self.ings[i].name], default=None)
        if best is not None and np.isfinite(totals[self.ings[best].name]):
            res = results[best]
            v0 = res.V[:, 0]
            u = v0 + u_fb
            z_next = res.X[:, 0, :]
            self.u_prev, self.v_prev, self.z = u, v0, z_next
            self.sigma = best
            return Decision(t_s, u, g.contract.delay_s, self.ings[best].name, "", events, totals,
                            margins[self.ings[best].name](), time.perf_counter() - started,
                            nominal_p_m=xi_nom[:, 0].copy())
        return self._fallback(t_s, x_hat, g, events, totals, started)

    def _consistent(self, diff: np.ndarray, g: SettingIngredients) -> bool:
        bound = self.dev.half_widths()
        if self.cfg.policy == "chance":
            bound = bound / max(self.dev.chance_z, 1e-9) * CHANCE_CONSISTENCY_Z
        return bool(np.all(np.abs(diff[:, :self.n]) <= bound[:, :self.n] + g.e_half[:, :self.n] + CONSISTENCY_TOL))

    def _windows(self, t_s: float, now: SettingIngredients, cands: list[SettingIngredients]) -> dict:
        """References for x_1..x_N, tube at 1..N, and per candidate u_ref for v_0..v_{N−1}.

        u_ref_j is the reference acceleration at the middle of input j's actuation interval
        (step 0 with the current delay, later steps with the candidate's), interpolated
        linearly between samples: exact for the linearly varying acceleration that the
        terminal set's mismatch bound assumes (:func:`ingredients._reference_mismatch`).
        """
        h, N = self.cfg.period_s, self.cfg.horizon
        p, v, a, tube = self.reference.at(t_s + h * np.arange(N + 1))
        x_ref = np.zeros((AXES, N, self.n))
        x_ref[:, :, 0] = p[1:].T
        x_ref[:, :, 1] = v[1:].T
        if self.n == 3:
            x_ref[:, :, 2] = a[1:].T
        a0, da = a[:-1].T, np.diff(a, axis=0).T  # (3, N): a(t_j) and a(t_{j+1}) − a(t_j)
        u_refs = {}
        for c in cands:
            frac = np.full(N, (c.contract.delay_s + h / 2) / h)
            frac[0] = (now.contract.delay_s + h / 2) / h
            u_refs[c.index] = a0 + frac * da
        return {"x_ref": x_ref, "p_ref": p[1:].T, "tube": tube[1:], "u_ref": u_refs}

    def _solve_candidate(self, win: dict, cand: SettingIngredients, qp: TubeQP, now: SettingIngredients,
                         u_fb: np.ndarray) -> tuple[QPResult, float]:
        N = self.cfg.horizon
        x_ref, p_ref, tube, u_ref = win["x_ref"], win["p_ref"], win["tube"], win["u_ref"][cand.index]
        # Position: deviation after this step carried by Φ_s^{j−1}, plus future steps under s.
        sup = win["support"][cand.index]  # (3, 2N): rows e_p Φ^j then K Φ^j
        t_pos = sup[:, :N] + cand.pos_future + self.cfg.solver_margin_m  # (3, N)
        pos_lo = np.maximum(p_ref - tube + t_pos, self._ws_lo[:, None] + t_pos)
        pos_hi = np.minimum(p_ref + tube - t_pos, self._ws_hi[:, None] - t_pos)
        t_inp = np.zeros((AXES, N))
        t_inp[:, 1:] = sup[:, N:2 * N - 1] + cand.inp_future[:, 1:N]
        inp_hi = self._a_max[:, None] - t_inp
        inp_lo = -inp_hi
        inp_hi[:, 0] -= u_fb  # step 0: the feedback part is known exactly
        inp_lo[:, 0] -= u_fb
        xi_ref_N = np.hstack([x_ref[:, -1, :], u_ref[:, -1:]])
        res = qp.solve(self.z, self.v_prev, now.model, x_ref, u_ref, pos_lo, pos_hi, inp_lo,
                       inp_hi, xi_ref_N)
        # the margin, computed only for the setting that is chosen: (tube − tightening − |p1 − r1|)
        margin = (lambda: float(np.min(tube[0] - t_pos[:, 0] + self.cfg.solver_margin_m
                                       - np.abs(res.X[:, 0, 0] - p_ref[:, 0])))) if res.ok else (lambda: -np.inf)
        return res, margin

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
        model = g.model
        z_next = model.A @ self.z.T + np.outer(model.B1, self.v_prev) + np.outer(model.B2, u)
        self.dev.propagate(g.A_aug, g.W_gen, g.W_cov)
        self.u_prev, self.v_prev, self.z = u, u.copy(), z_next.T
        if qp._last_x is not None:
            qp._last_x = qp._shifted(qp._last_x)
        return Decision(t_s, u, g.contract.delay_s, g.name, "", events, {}, -np.inf,
                        time.perf_counter() - started, nominal_p_m=self.z[:, 0].copy())

    def _fallback(self, t_s, x_hat, g, events, totals, started) -> Decision:
        """Every QP infeasible: the soft QP of the most accurate setting from the estimate, then brake."""
        self.fallbacks += 1
        self.sigma = self.accurate
        acc = self.ings[self.accurate]
        self.z = x_hat.copy()
        self.v_prev = self.u_prev.copy()
        N = self.cfg.horizon
        win = self._windows(t_s, g, [acc])
        x_ref, p_ref, tube, u_ref = win["x_ref"], win["p_ref"], win["tube"], win["u_ref"][acc.index]
        pos_lo = np.maximum(p_ref - tube, self._ws_lo[:, None])
        pos_hi = np.minimum(p_ref + tube, self._ws_hi[:, None])
        inp_hi = np.tile(self._a_max[:, None], (1, N))
        res = self.soft_qp.solve(self.z, self.v_prev, g.model, x_ref, u_ref, pos_lo, pos_hi,
                                 -inp_hi, inp_hi, None)
        if res.ok:
            u, kind = res.V[:, 0], "soft"
            events.append(f"every setting infeasible: soft-constrained QP (tube exceeded by up to {res.slack_max_m:.3f} m)")
        else:
            u = np.clip(-self.cfg.brake_gain_per_s * x_hat[:, 1], -self._a_max, self._a_max)
            kind = "brake"
            events.append(f"every setting infeasible and the soft QP failed ({res.status}): braking")
        # The nominal restarts from the estimate at the next frame.
        z_next = g.model.A @ x_hat.T + np.outer(g.model.B1, self.u_prev) + np.outer(g.model.B2, u)
        self.u_prev, self.v_prev, self.z = u, u.copy(), z_next.T
        # True state − z_next = −A_aug e_k + w_k: the current estimate's error carried one step.
        self.dev.reset(g.e_half, self._sigmas(g))
        self.dev.propagate(g.A_aug, g.W_gen, g.W_cov)
        for qp in self.qps:
            qp._last_x = None
        return Decision(t_s, u, g.contract.delay_s, acc.name, kind, events, totals, -np.inf,
                        time.perf_counter() - started, nominal_p_m=x_hat[:, 0].copy())
