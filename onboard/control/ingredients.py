r"""Offline ingredients of the tube MPC, one set per estimator setting.

Per axis the controller works on the augmented state ξ = (x, u_{k−1}) (m = n + 1 entries)
of :meth:`DelayedDiscreteModel.augmented` with the setting's delay δ (actuation δ into
the period). The applied input is ``u = v + K (x̂ − z)``: the nominal input v of the MPC
plus the ancillary feedback K on the difference between the estimate x̂ and the nominal
state z. The true deviation d = ξ − ζ then evolves as::

    d⁺ = Φ d + B K e + w,     Φ = A_aug + B_aug K,   e ∈ E_s,  w ∈ W,

with E_s the estimation-error box of the setting (ε on position, the configured velocity
(and acceleration) error, nothing on the held input) and W the disturbance box. Where the
delay spans q whole periods (:mod:`onboard.control.model`), the controller works on the
state predicted q periods ahead and E_s is the box of that prediction's error: the estimate's
error carried q periods, A^q E, plus the disturbances of those periods, A^{q−1} W ⊕ … ⊕ W
(outer boxes of sums of boxes through linear maps). That is
the *disturbance tube*: constraints on the nominal are tightened by the support of the
set d can reach (robust policy), or by a Gaussian quantile of its covariance (chance
policy, SAMPC). What is exact and what is approximated:

* supports of boxes through linear maps are exact (``|c Φ^j G| · 1``);
* the online deviation bound keeps the last ``history_blocks`` steps exactly and boxes
  older ones (interval hull, an outer approximation, so sound);
* the nominal's reference is *model-consistent*: the plan's reference flown by the nominal
  model under the terminal law u = u_ref + K (ξ − ξ_ref) (:func:`consistent_reference`),
  so it satisfies the model exactly and its known offset from the plan is part of the
  constraints, not a bound on the mismatch;
* the terminal set Ω = {|T (ξ − ξ*)| ≤ β} is a box in the real modal coordinates T of Φ
  (complex poles as 2×2 rotation blocks) around that reference, invariant under the terminal
  law because Φ contracts the box (row sums of |T Φ T⁻¹| < 1, checked); its size is free and
  set so that its position extent is ``terminal_pos_m``;
* the stationary (infinite-sum) bound is truncated where Φ^j < 1e-9; ``minimal_rpi_pos`` is
  the position extent of the minimal robust positively invariant set (the same sum, exact for
  boxes through linear maps: an ε-outer approximation in the sense of Raković et al. 2005
  with ε → 1e-9); the per-period tightening is the reachable set of the current deviation
  bound, at most that plus the box-hull slack of the deviation's old part.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.linalg import cdf2rdf, solve_discrete_are, solve_discrete_lyapunov
from scipy.signal import place_poles
from scipy.stats import norm

from onboard.control.config import ControllerConfig
from onboard.control.model import DelayedDiscreteModel
from wire.contracts import SettingContract

AXES = 3


@dataclass
class SettingIngredients:
    """Everything precomputed for one setting; per-axis arrays have a leading axis of 3.

    Attributes:
        contract: the setting's contract.
        models: the x, y, z axis models discretised with the setting's delay.
        A, B1, B2: (3, n, n), (3, n), (3, n) their matrices, stacked.
        A_aug, B_aug: (3, m, m), (3, m) augmented dynamics.
        K: (3, m) ancillary gain; Phi: (3, m, m) closed-loop matrix.
        e_half: (3, m) estimation-error box half-widths per axis (of the predicted state
            where the delay spans whole periods).
        e_sigma: (3, m) standard deviations of that error (chance policy).
        periods: (3,) whole periods q of the delay per axis (the prediction's length).
        G: (3, m, 2m) generators of one step's new deviation B K E ⊕ W.
        G_cov: (3, m, m) covariance of one step's new deviation (chance policy).
        W_gen, W_cov: (3, m, m) the disturbance's part alone (a step without feedback).
        pos_future, inp_future: (3, N) tightening from the new deviations of steps
            1..j−1 under this setting, for position rows and input rows (metres, m/s²).
        c_pos, c_inp: (3, N, m) rows e_p Φ^j and K Φ^j, j = 0..N−1.
        T: (3, m, m) real modal coordinates; beta: (3, m) terminal box in them.
        omega_pos, omega_inp: (3,) extent of Ω on position and on K ẽ.
        stationary_pos, stationary_inp: (3,) stationary deviation bound.
        minimal_rpi_pos: (3,) position extent of the minimal RPI set of d⁺ = Φ d + B K e + w.
        expected_cost: N · Σ_axes tr(Q Σ_dev), the expected cost of the estimation noise.
        cost: the setting's π, W (its power, or its CPU share times ``core_power_w``).
    """

    index: int
    contract: SettingContract
    models: list[DelayedDiscreteModel]
    A_aug: np.ndarray
    B_aug: np.ndarray
    K: np.ndarray
    Phi: np.ndarray
    e_half: np.ndarray
    e_sigma: np.ndarray
    periods: np.ndarray
    G: np.ndarray
    G_cov: np.ndarray
    W_gen: np.ndarray
    W_cov: np.ndarray
    pos_future: np.ndarray
    inp_future: np.ndarray
    c_pos: np.ndarray
    c_inp: np.ndarray
    T: np.ndarray
    beta: np.ndarray
    omega_pos: np.ndarray
    omega_inp: np.ndarray
    stationary_pos: np.ndarray
    stationary_inp: np.ndarray
    minimal_rpi_pos: np.ndarray
    expected_cost: float
    cost: float

    @property
    def c_rows(self) -> np.ndarray:
        """(3, 2N, m): c_pos then c_inp, for one support evaluation."""
        if getattr(self, "_c_rows", None) is None:
            self._c_rows = np.concatenate([self.c_pos, self.c_inp], axis=1)
        return self._c_rows

    @cached_property
    def A(self) -> np.ndarray:
        return np.stack([md.A for md in self.models])

    @cached_property
    def B1(self) -> np.ndarray:
        return np.stack([md.B1 for md in self.models])

    @cached_property
    def B2(self) -> np.ndarray:
        return np.stack([md.B2 for md in self.models])

    @cached_property
    def delay_s(self) -> np.ndarray:
        """(3,) actuation delay per axis, s: the contract's δ plus the axis's dead time."""
        return np.array([md.delay_s for md in self.models])

    @property
    def name(self) -> str:
        return self.contract.setting


def chance_quantile(zeta: float) -> float:
    """z such that each side of an interval row is violated with probability ≤ ζ/2."""
    return float(norm.ppf(1.0 - zeta / 2.0))


def ancillary_gain(A_aug: np.ndarray, B_aug: np.ndarray, cfg: ControllerConfig) -> np.ndarray:
    """K (m,) of one axis: discrete LQR (``gain = "lqr"``), or real poles at e^{−p h}.

    LQR weights the deviations of p, v (and a) by ``lqr_q`` and the feedback input by
    ``lqr_r``; the held input is not weighted. Poles: ``poles_rad_s`` (plus
    ``lag_pole_rad_s`` for the lag state) and ``delay_state_pole`` for the held input.
    """
    m = A_aug.shape[0]
    if cfg.gain == "lqr":
        Q = np.diag(list(cfg.lqr_q[:m - 1]) + [0.0])
        R = np.array([[cfg.lqr_r]])
        B = B_aug[:, None]
        P = solve_discrete_are(A_aug, B, Q, R)
        return -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A_aug)[0]
    h = cfg.period_s
    rates = list(cfg.poles_rad_s) + ([cfg.lag_pole_rad_s] if m == 4 else [])
    poles = [float(np.exp(-r * h)) for r in rates] + [cfg.delay_state_pole]
    result = place_poles(A_aug, B_aug[:, None], poles)
    return -result.gain_matrix[0]


def modal_coordinates(Phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T, V) with T Φ V block diagonal (real poles, and 2×2 blocks [[a, b], [−b, a]] for
    complex pairs); T = V⁻¹."""
    w, V = np.linalg.eig(Phi)
    if np.abs(w.imag).max() > 1e-12:
        w, V = cdf2rdf(w, V)
    V = np.real(V)
    return np.linalg.inv(V), V


def _error_half_widths(contract: SettingContract, cfg: ControllerConfig, n: int) -> np.ndarray:
    row = [contract.error_m, cfg.velocity_error_mps] + ([cfg.accel_error_mps2] if n == 3 else [])
    return np.tile(np.array(row + [0.0]), (AXES, 1))


def _error_sigmas(contract: SettingContract, cfg: ControllerConfig, n: int) -> np.ndarray:
    out = np.zeros((AXES, n + 1))
    out[:, 0] = contract.sigma_m
    out[:, 1] = cfg.velocity_error_mps / 1.645
    if n == 3:
        out[:, 2] = cfg.accel_error_mps2 / 1.645
    return out


def predicted_error(models: list[DelayedDiscreteModel], e_half: np.ndarray, sigma: np.ndarray,
                    w_half: np.ndarray, w_var: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(half-widths, σ) (3, m) of the error of the state predicted ``periods`` ahead per axis.

    The estimate's error e (box ``e_half``, σ ``sigma``) carried q periods, A^q e, plus
    Σ_{i<q} A^i w_i (box ``w_half``, variances ``w_var``): the box is the sum of the outer
    boxes |A^q| e_half + Σ |A^i| w_half (sound); σ the square root of the covariance's
    diagonal (its cross terms dropped, as for the estimate's own error). The held input is
    known exactly. q = 0: the estimate's own error.
    """
    half, sig = e_half.copy(), sigma.copy()
    for a, md in enumerate(models):
        n = md.A.shape[0]
        power = np.linalg.matrix_power(md.A, md.periods)
        box = np.abs(power) @ e_half[a, :n]
        cov = power @ np.diag(sigma[a, :n] ** 2) @ power.T
        power = np.eye(n)
        for _ in range(md.periods):
            box += np.abs(power) @ w_half[a, :n]
            cov += power @ np.diag(w_var[a, :n]) @ power.T
            power = md.A @ power
        half[a, :n], sig[a, :n] = box, np.sqrt(np.diag(cov))
    return half, sig


def disturbance_half_widths(n: int, cfg: ControllerConfig) -> np.ndarray:
    """(3, m): the box W of one period's effect of a constant unmodelled acceleration.

    Per m/s² held over h: at most h²/2 in position and h in velocity (drag only shrinks
    the effect); nothing on the lag and held-input states.
    """
    h = cfg.period_s
    per_unit = np.zeros(n + 1)
    per_unit[0], per_unit[1] = 0.5 * h * h, h
    return np.array([per_unit * w for w in cfg.disturbance_accel_mps2])


def matrix_powers(Phi: np.ndarray, at_least: int, name: str) -> np.ndarray:
    """(L, m, m) Φ^0..Φ^{L−1}, until they vanish (< 1e-9) and at least ``at_least`` of them."""
    powers = [np.eye(Phi.shape[0])]
    while len(powers) < at_least or np.abs(powers[-1]).max() > 1e-9:
        powers.append(Phi @ powers[-1])
        if len(powers) > 20000:
            raise ValueError(f"setting {name}: the ancillary loop does not converge")
    return np.stack(powers)


def build_ingredients(index: int, contract: SettingContract, cfg: ControllerConfig) -> SettingIngredients:
    """All offline quantities of one setting (see the module docstring)."""
    axes = cfg.axis_models()
    models = [axis.discretize(cfg.period_s, cfg.actuation_delay_s(contract.delay_s)) for axis in axes]
    n = axes[0].n
    m = n + 1
    N = cfg.horizon
    A_aug, B_aug = (np.stack(a) for a in zip(*(md.augmented() for md in models)))
    K = np.stack([ancillary_gain(A_aug[a], B_aug[a], cfg) for a in range(AXES)])
    BK = np.einsum("ai,aj->aij", B_aug, K)
    Phi = A_aug + BK

    w_half = disturbance_half_widths(n, cfg)
    w_var = w_half ** 2 / 3.0  # uniform in the box
    e_half, sig = predicted_error(models, _error_half_widths(contract, cfg, n), _error_sigmas(contract, cfg, n),
                                  w_half, w_var)
    G = np.stack([np.hstack([BK[a] * e_half[a], np.diag(w_half[a])]) for a in range(AXES)])
    W_gen = np.stack([np.diag(w_half[a]) for a in range(AXES)])
    W_cov = np.stack([np.diag(w_var[a]) for a in range(AXES)])
    G_cov = np.stack([BK[a] @ np.diag(sig[a] ** 2) @ BK[a].T for a in range(AXES)]) + W_cov

    per_axis = [matrix_powers(Phi[a], N, contract.setting) for a in range(AXES)]
    L = max(len(p) for p in per_axis)
    P = np.zeros((AXES, L, m, m))  # powers beyond an axis's own are below 1e-9: zero
    for a, p in enumerate(per_axis):
        P[a, :len(p)] = p
    c_pos_all = P[:, :, 0, :]  # (3, L, m): e_p Φ^j
    c_inp_all = np.einsum("ai,alij->alj", K, P)
    robust_pos = np.abs(np.einsum("alj,ajg->alg", c_pos_all, G)).sum(axis=2)  # (3, L)
    if cfg.policy == "robust":
        per_pos = robust_pos
        per_inp = np.abs(np.einsum("alj,ajg->alg", c_inp_all, G)).sum(axis=2)
        combine = np.cumsum
        inp_now = np.abs(K * e_half).sum(axis=1)  # |K e|: the estimate error in u itself
    else:
        z = chance_quantile(cfg.risk_zeta)
        per_pos = np.einsum("alj,ajk,alk->al", c_pos_all, G_cov, c_pos_all)
        per_inp = np.einsum("alj,ajk,alk->al", c_inp_all, G_cov, c_inp_all)
        combine = lambda v, axis: z * np.sqrt(np.cumsum(v, axis=axis))  # noqa: E731
        inp_now = z * np.sqrt(np.einsum("aj,ajk,ak->a", K, np.stack([np.diag(s ** 2) for s in sig]), K))
    cum_pos = np.concatenate([np.zeros((AXES, 1)), combine(per_pos, axis=1)], axis=1)
    cum_inp = np.concatenate([np.zeros((AXES, 1)), combine(per_inp, axis=1)], axis=1)
    pos_future = cum_pos[:, :N]
    inp_future = cum_inp[:, :N] + inp_now[:, None]

    # Terminal set: a box in the modal coordinates of Φ around the consistent reference.
    T = np.zeros((AXES, m, m))
    beta = np.zeros((AXES, m))
    omega_inp = np.zeros(AXES)
    for a in range(AXES):
        T[a], V = modal_coordinates(Phi[a])
        growth = np.abs(T[a] @ Phi[a] @ V).sum(axis=1).max()
        if growth >= 1.0:
            raise ValueError(f"setting {contract.setting}: the ancillary loop does not contract a box in its "
                             f"modal coordinates (row sum {growth:.3f} ≥ 1); choose other gains")
        beta[a] = cfg.terminal_pos_m / np.abs(V[0]).sum()
        omega_inp[a] = np.abs(K[a] @ V) @ beta[a]
    omega_pos = np.full(AXES, cfg.terminal_pos_m)

    Q = np.zeros(m)
    Q[0], Q[1] = cfg.q_position, cfg.q_velocity
    expected = 0.0
    for a in range(AXES):
        S = solve_discrete_lyapunov(Phi[a], G_cov[a])
        expected += float(np.sum(Q * np.diag(S)))
    return SettingIngredients(
        index=index, contract=contract, models=models, A_aug=A_aug, B_aug=B_aug, K=K, Phi=Phi,
        e_half=e_half, e_sigma=sig, periods=np.array([md.periods for md in models]), G=G, G_cov=G_cov,
        W_gen=W_gen, W_cov=W_cov, pos_future=pos_future,
        inp_future=inp_future, c_pos=c_pos_all[:, :N], c_inp=c_inp_all[:, :N], T=T, beta=beta,
        omega_pos=omega_pos, omega_inp=omega_inp, stationary_pos=cum_pos[:, -1],
        stationary_inp=cum_inp[:, -1] + inp_now, minimal_rpi_pos=robust_pos.sum(axis=1),
        expected_cost=N * expected, cost=contract.cost(cfg.period_s, cfg.core_power_w))


def consistent_reference(ings: list[SettingIngredients], reference, t_s: np.ndarray,
                         drag_per_s: np.ndarray, lag_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The plan's reference as the nominal model flies it, per setting, on the tick grid t_s.

    For setting s: ξ*_{j+1} = A_aug ξ*_j + B_aug u*_j with u*_j = u_ref_j + K (ξ*_j − ξref_j),
    from ξ*_0 = ξref_0, where ξref = (p, v[, a + c v], u_ref_{j−1}) samples the plan and
    u_ref_j is the model's inverse at the middle of input j's actuation interval
    (t_j + δ_s + h/2): the acceleration it needs, a + c v, plus τ times its rate, j + c a
    (the lag's lead; j the reference's jerk). ξ* satisfies the model exactly (zero mismatch),
    so the terminal box around it is invariant under the terminal law for any size, and it
    stays within millimetres of the plan where the plan is smooth. Past the plan's end the
    reference coasts at its last velocity (``Reference.at(beyond="coast")``).

    Args:
        ings: the settings' ingredients. reference: an ``onboard.reference.Reference``.
        t_s: (J,) tick times, s since t0, uniformly h apart. drag_per_s, lag_s: (3,) c and τ
            per axis.

    Returns (xi (S, J, 3, m), u (S, J, 3)): ξ*_j and u*_j per setting.
    """
    h = ings[0].models[0].period_s
    m = ings[0].A_aug.shape[1]
    n = m - 1
    J = len(t_s)
    p, v, a, _ = reference.at(t_s, beyond="coast")
    c = np.asarray(drag_per_s, float)
    tau = np.asarray(lag_s, float)
    S = len(ings)
    xi_ref = np.zeros((S, J, AXES, m))
    u_ref = np.zeros((S, J, AXES))
    eps = 1e-3
    for i, g in enumerate(ings):
        for ax, delay in enumerate(g.delay_s):
            t_mid = t_s + delay + h / 2
            _, vm, am, _ = reference.at(t_mid, beyond="coast")
            jerk = (reference.at(t_mid + eps, beyond="coast")[2] - reference.at(t_mid - eps, beyond="coast")[2]) / (2 * eps)
            u_ref[i, :, ax] = am[:, ax] + c[ax] * vm[:, ax] + tau[ax] * (jerk[:, ax] + c[ax] * am[:, ax])
        xi_ref[i, :, :, 0] = p
        xi_ref[i, :, :, 1] = v
        if n == 3:
            xi_ref[i, :, :, 2] = a + c * v
        xi_ref[i, 1:, :, n] = u_ref[i, :-1]
        xi_ref[i, 0, :, n] = u_ref[i, 0]
    A_aug = np.stack([g.A_aug for g in ings])  # (S, 3, m, m)
    B_aug = np.stack([g.B_aug for g in ings])
    K = np.stack([g.K for g in ings])
    xi = np.zeros((S, J, AXES, m))
    u = np.zeros((S, J, AXES))
    xi[:, 0] = xi_ref[:, 0]
    for j in range(J):
        u[:, j] = u_ref[:, j] + np.einsum("sam,sam->sa", K, xi[:, j] - xi_ref[:, j])
        if j + 1 < J:
            xi[:, j + 1] = np.einsum("saij,saj->sai", A_aug, xi[:, j]) + B_aug * u[:, j][..., None]
    return xi, u
