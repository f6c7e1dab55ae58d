r"""Offline ingredients of the tube MPC, one set per estimator setting.

Per axis the controller works on the augmented state ξ = (x, u_{k−1}) (m = n + 1 entries)
of :meth:`DelayedDiscreteModel.augmented` with the setting's delay δ (actuation δ into
the period). The applied input is ``u = v + K (x̂ − z)``: the nominal input v of the MPC
plus the ancillary feedback K on the difference between the estimate x̂ and the nominal
state z. The true deviation d = ξ − ζ then evolves as::

    d⁺ = Φ d + B K e + w,     Φ = A_aug + B_aug K,   e ∈ E_s,  w ∈ W,

with E_s the estimation-error box of the setting (ε on position, the configured velocity
(and acceleration) error, nothing on the held input) and W the disturbance box. That is
the *disturbance tube*: constraints on the nominal are tightened by the support of the
set d can reach (robust policy), or by a Gaussian quantile of its covariance (chance
policy, SAMPC). What is exact and what is approximated:

* supports of boxes through linear maps are exact (``|c Φ^j G| · 1``);
* the online deviation bound keeps the last ``history_blocks`` steps exactly and boxes
  older ones (interval hull, an outer approximation, so sound);
* the terminal set Ω = {|T ẽ| ≤ β} is a box in the eigen-coordinates T of Φ (real distinct
  poles by construction), positively invariant for ẽ⁺ = Φ ẽ + m with |m| bounded by the
  reference's mismatch to the discrete model for jerk and snap bounds;
* admissibility uses the stationary (infinite-sum) bound, truncated where Φ^j < 1e-9.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_discrete_lyapunov
from scipy.signal import place_poles
from scipy.stats import norm

from onboard.control.config import ControllerConfig
from onboard.control.model import AxisModel, DelayedDiscreteModel
from wire.contracts import SettingContract

AXES = 3


@dataclass
class SettingIngredients:
    """Everything precomputed for one setting (per-axis arrays have a leading axis of 3).

    Attributes:
        contract: the setting's contract.
        model: the axis model discretised with the setting's delay.
        A_aug, B_aug: (m, m), (m,) augmented dynamics.
        K: (m,) ancillary gain; Phi: (m, m) closed-loop matrix.
        e_half: (3, m) estimation-error box half-widths per axis.
        G: (3, m, 2m) generators of one step's new deviation B K E ⊕ W.
        G_cov: (3, m, m) covariance of one step's new deviation (chance policy).
        W_gen, W_cov: (3, m, m) the disturbance's part alone (a step without feedback).
        pos_future, inp_future: (3, N) tightening from the new deviations of steps
            1..j−1 under this setting, for position rows and input rows (metres, m/s²).
        c_pos, c_inp: (N, m) rows e_p Φ^j and K Φ^j, j = 0..N−1.
        T: (m, m) eigen-coordinates; beta: (3, m) terminal box in them.
        omega_pos, omega_inp: (3,) extent of Ω on position and on K ẽ.
        stationary_pos, stationary_inp: (3,) stationary deviation bound (admissibility).
        expected_cost: N · Σ_axes tr(Q Σ_dev), the expected cost of the estimation noise.
        cost: the setting's π (W or CPU share).
    """

    index: int
    contract: SettingContract
    model: DelayedDiscreteModel
    A_aug: np.ndarray
    B_aug: np.ndarray
    K: np.ndarray
    Phi: np.ndarray
    e_half: np.ndarray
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
    expected_cost: float
    cost: float

    @property
    def c_rows(self) -> np.ndarray:
        """(2N, m): c_pos then c_inp, for one support evaluation."""
        if getattr(self, "_c_rows", None) is None:
            self._c_rows = np.vstack([self.c_pos, self.c_inp])
        return self._c_rows

    @property
    def name(self) -> str:
        return self.contract.setting


def chance_quantile(zeta: float) -> float:
    """z such that each side of an interval row is violated with probability ≤ ζ/2."""
    return float(norm.ppf(1.0 - zeta / 2.0))


def ancillary_gain(A_aug: np.ndarray, B_aug: np.ndarray, cfg: ControllerConfig) -> np.ndarray:
    """K (m,) placing the closed-loop poles at e^{−p h} (real, distinct) and the held-input pole."""
    h = cfg.period_s
    rates = list(cfg.poles_rad_s) + ([cfg.lag_pole_rad_s] if A_aug.shape[0] == 4 else [])
    poles = [float(np.exp(-r * h)) for r in rates] + [cfg.delay_state_pole]
    result = place_poles(A_aug, B_aug[:, None], poles)
    return -result.gain_matrix[0]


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


def disturbance_half_widths(model: DelayedDiscreteModel, cfg: ControllerConfig) -> np.ndarray:
    """(3, m): the box W of one period's effect of a constant unmodelled acceleration."""
    h = cfg.period_s
    n = model.A.shape[0]
    per_unit = np.zeros(n + 1)
    per_unit[0], per_unit[1] = 0.5 * h * h, h  # p, v after h under 1 m/s²
    return np.array([per_unit * w for w in cfg.disturbance_accel_mps2])


def _reference_mismatch(model: DelayedDiscreteModel, cfg: ControllerConfig) -> np.ndarray:
    """(m,) bound of |ξref_{j+1} − A_aug ξref_j − B_aug u_ref_j| for a smooth reference.

    The reference input is the reference acceleration at the middle of its actuation
    interval, u_ref_j = a_ref(t_j + δ + h/2). Then the model is exact in velocity for a
    linearly varying acceleration and misses position by at most J h³/12 (J: jerk bound);
    the curvature of the acceleration (snap S) adds at most S h³/6 in velocity and
    S h⁴/24 in position (Taylor remainders, generous).
    """
    h, J, S = cfg.period_s, cfg.jerk_bound_mps3, cfg.snap_bound_mps4
    n = model.A.shape[0]
    m = np.zeros(n + 1)
    m[0] = J * h ** 3 / 12 + S * h ** 4 / 24
    m[1] = S * h ** 3 / 6
    if n == 3:
        m[2] = J * h
    return m


def build_ingredients(index: int, contract: SettingContract, cfg: ControllerConfig) -> SettingIngredients:
    """All offline quantities of one setting (see the module docstring)."""
    axis = AxisModel(lag_s=cfg.lag_s)
    model = axis.discretize(cfg.period_s, contract.delay_s)
    A_aug, B_aug = model.augmented()
    m = A_aug.shape[0]
    N = cfg.horizon
    K = ancillary_gain(A_aug, B_aug, cfg)
    Phi = A_aug + np.outer(B_aug, K)
    BK = np.outer(B_aug, K)

    e_half = _error_half_widths(contract, cfg, axis.n)
    w_half = disturbance_half_widths(model, cfg)
    G = np.stack([np.hstack([BK * e_half[a], np.diag(w_half[a])]) for a in range(AXES)])
    sig = _error_sigmas(contract, cfg, axis.n)
    W_gen = np.stack([np.diag(w_half[a]) for a in range(AXES)])
    W_cov = np.stack([np.diag(w_half[a] ** 2 / 3.0) for a in range(AXES)])  # uniform in the box
    G_cov = np.stack([BK @ np.diag(sig[a] ** 2) @ BK.T for a in range(AXES)]) + W_cov

    # Powers Φ^j until they vanish (for the stationary sums), N of them at least.
    powers = [np.eye(m)]
    while len(powers) < N or np.abs(powers[-1]).max() > 1e-9:
        powers.append(Phi @ powers[-1])
        if len(powers) > 20000:
            raise ValueError(f"setting {contract.setting}: the ancillary loop does not converge")
    P = np.stack(powers)  # (L, m, m)
    e_p = np.zeros(m)
    e_p[0] = 1.0
    c_pos_all = np.einsum("i,lij->lj", e_p, P)  # (L, m)
    c_inp_all = np.einsum("i,lij->lj", K, P)
    if cfg.policy == "robust":
        per_pos = np.abs(np.einsum("lj,ajg->alg", c_pos_all, G)).sum(axis=2)  # (3, L)
        per_inp = np.abs(np.einsum("lj,ajg->alg", c_inp_all, G)).sum(axis=2)
        combine = np.cumsum
        inp_now = np.abs(K * e_half).sum(axis=1)  # |K e|: the estimate error in u itself
    else:
        z = chance_quantile(cfg.risk_zeta)
        per_pos = np.einsum("lj,ajk,lk->al", c_pos_all, G_cov, c_pos_all)
        per_inp = np.einsum("lj,ajk,lk->al", c_inp_all, G_cov, c_inp_all)
        combine = lambda v, axis: z * np.sqrt(np.cumsum(v, axis=axis))  # noqa: E731
        inp_now = z * np.sqrt(np.einsum("j,ajk,k->a", K, np.stack([np.diag(s ** 2) for s in sig]), K))
    cum_pos = np.concatenate([np.zeros((AXES, 1)), combine(per_pos, axis=1)], axis=1)
    cum_inp = np.concatenate([np.zeros((AXES, 1)), combine(per_inp, axis=1)], axis=1)
    pos_future = cum_pos[:, :N]
    inp_future = cum_inp[:, :N] + inp_now[:, None]

    # Terminal set: a box in the eigen-coordinates of Φ.
    eigvals, V = np.linalg.eig(Phi)
    if np.abs(eigvals.imag).max() > 1e-9:
        raise ValueError("the ancillary poles must be real (they are placed real by design)")
    V = V.real
    T = np.linalg.inv(V)
    lam = np.abs(eigvals.real)
    mismatch = _reference_mismatch(model, cfg)
    beta = np.tile((np.abs(T) @ mismatch) / (1.0 - lam), (AXES, 1))
    omega_pos = np.abs(V[0]) @ beta.T  # max |e_p ẽ| over Ω, per axis
    omega_inp = np.abs(K @ V) @ beta.T

    stationary_pos = cum_pos[:, -1]
    stationary_inp = cum_inp[:, -1] + inp_now

    Q = np.zeros(m)
    Q[0], Q[1] = cfg.q_position, cfg.q_velocity
    expected = 0.0
    for a in range(AXES):
        S = solve_discrete_lyapunov(Phi, G_cov[a])
        expected += float(np.sum(Q * np.diag(S)))
    return SettingIngredients(
        index=index, contract=contract, model=model, A_aug=A_aug, B_aug=B_aug, K=K, Phi=Phi,
        e_half=e_half, G=G, G_cov=G_cov, W_gen=W_gen, W_cov=W_cov, pos_future=pos_future, inp_future=inp_future,
        c_pos=c_pos_all[:N], c_inp=c_inp_all[:N], T=T, beta=beta, omega_pos=omega_pos,
        omega_inp=omega_inp, stationary_pos=stationary_pos, stationary_inp=stationary_inp,
        expected_cost=N * expected, cost=contract.cost(cfg.period_s))
