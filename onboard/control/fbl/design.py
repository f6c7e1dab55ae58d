r"""Offline design of the FBL-RMPC: the linear model, the bounds, the gain, the terminal set.

The controller (:mod:`onboard.control.fbl.rmpc`) runs a tube MPC on the chain of integrators
z_{k+1} = A z_k + B v_k (zero-order hold on v over the period h) that the linearising law
makes of the system (:mod:`onboard.control.fbl.system`). What it needs, all computed here
and every approximation stated:

* **The region the state can be in between samples.** Constraints hold at the samples; in
  between, z drifts by at most h · sup |ż|. ``z_wide`` = Z ⊕ M with M a fixed point of
  M ≥ h · sup_{Z ⊕ M} |ż| (checked, with ż_n ∈ φ + γ (U ⊕ W_u)); every bound below is taken
  over it, so it holds at every instant, not only at the samples.
* **Estimation error in z** (per contract): an estimate x̂ with |x̂ − x| ≤ ε (per component)
  maps to ẑ = T(x̂) with |ẑ − z|_i ≤ Σ_j sup |∂T_i/∂x_j| ε_j (mean value theorem; the
  Jacobian enclosed by interval arithmetic over T⁻¹(z_wide) ⊕ ε, sound and not tight).
* **Linearisation error** (per contract): the inner loop applies u = (v − φ(ẑ))/γ(ẑ) at
  the inner rate h_in from an estimate, so ż_n = v + δ with
  δ = [φ(z) + γ(z) u] − [φ(ẑ) + γ(ẑ) u] + γ(z) w and |δ| ≤ Σ_i (sup|∂φ/∂z_i| +
  |u|_max sup|∂γ/∂z_i|) ρ_i + sup γ · w_max, where ρ = E_z + h_in · sup |ż| (the estimate's
  error and the drift within one inner step). Over one period that adds
  w ∈ W = δ_max · [h^n/n!, …, h²/2, h] to z (exact for the chain).
* **The ancillary gain** K (real poles e^{−p_i h}), Φ = A + B K. The deviation d = z − z̄ of
  the true state from the nominal obeys d⁺ = Φ d + B K ẽ + w, with ẽ and w in the boxes of
  the contract in hand. Its bound is kept exactly as supports of boxes through linear maps:
  ``step_support[c, r, j]`` = |r Φ^j G_c| · 1 for the rows r = e_1..e_n (state) and K (input),
  G_c the generators of one period's new deviation under contract c, j < L where
  |Φ^L| < 1e-9 (the rest is bounded by ``tail`` and added: sound).
* **The terminal set** z* + Ω, Ω = {|V⁻¹ z| ≤ β} around the setpoint z*, V the eigenvectors of Φ (real, distinct poles):
  invariant under the nominal terminal law (Φ contracts it), inside Z shrunk by the largest
  deviation any contract sequence can reach (``deviation_sup``), and with K Ω inside the
  input range the linearising law can give everywhere in z_wide.
* **Global input range** of v: [sup (φ + γ u_lo), inf (φ + γ u_hi)] over z_wide ⊕ E (the
  v that keep u in U wherever the estimate is); the controller uses a tighter, online one.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.linalg import expm, solve_discrete_lyapunov
from scipy.signal import place_poles

from onboard.control.fbl.interval import Interval, as_interval
from onboard.control.ingredients import matrix_powers, modal_coordinates
from onboard.control.fbl.system import FeedbackLinearizable


@dataclass(frozen=True)
class FblContract:
    """One estimator setting: its error bound ε (n,) on x (the system's units) and its cost π (W)."""

    name: str
    error: tuple[float, ...]
    cost: float = 0.0


@dataclass
class FblConfig:
    """Tuning of the FBL-RMPC.

    Attributes:
        period_s: MPC period h, s.  inner_period_s: period of the linearising loop h_in, s.
        horizon: N steps.  poles_rad_s: (n,) continuous-time rates of the ancillary loop,
            distinct, > 0 (poles e^{−p h}).
        q: (n,) state weights on z; r: weight on v; alpha: weight of the contract cost π.
        disturbance_u: bound on the input-matched disturbance w (units of u).
        contracts: the estimator settings to choose from.
        setpoint_z1: the equilibrium to regulate to, z* = (setpoint_z1, 0, …, 0) (any z₁ with
            the chain at rest is one; v* = 0).
    """

    period_s: float
    inner_period_s: float
    horizon: int
    poles_rad_s: tuple[float, ...]
    q: tuple[float, ...]
    r: float
    contracts: list[FblContract]
    alpha: float = 0.0
    disturbance_u: float = 0.0
    setpoint_z1: float = 0.0

    def __post_init__(self) -> None:
        if not self.contracts:
            raise ValueError("FblConfig: at least one contract is needed")
        if not 0 < self.inner_period_s <= self.period_s:
            raise ValueError(f"FblConfig: inner_period_s {self.inner_period_s} must be in (0, period_s]")
        if len(set(self.poles_rad_s)) != len(self.poles_rad_s) or min(self.poles_rad_s) <= 0:
            raise ValueError(f"FblConfig: poles_rad_s {self.poles_rad_s} must be distinct and > 0")


def certainty_equivalent(cfg: FblConfig) -> FblConfig:
    """The same tuning told of no estimation error and no disturbance: the FBL-MPC without
    robustness margins (a baseline; its guarantees do not hold for the real errors)."""
    contracts = [replace(c, error=tuple(0.0 for _ in c.error)) for c in cfg.contracts]
    return replace(cfg, contracts=contracts, disturbance_u=0.0)


@dataclass
class FblDesign:
    """Everything the online controller needs (see the module docstring). Shapes: n states,
    S contracts; boxes are (n,) half-widths unless said otherwise."""

    system: FeedbackLinearizable
    cfg: FblConfig
    A: np.ndarray  # (n, n)
    B: np.ndarray  # (n,) [h^n/n!, …, h]: also z's response to a unit ż_n over one period
    z_wide: list[Interval]
    zdot_max: np.ndarray  # (n,) sup |ż| over z_wide
    v_all: Interval  # range of ż_n over z_wide (for reach sets)
    v_global: Interval  # v that keep u ∈ U anywhere in z_wide ⊕ E_max
    error_z: np.ndarray  # (S, n) estimation error in z per contract
    delta_max: np.ndarray  # (S,) linearisation error bound on ż_n per contract
    K: np.ndarray  # (n,)
    Phi: np.ndarray  # (n, n)
    V: np.ndarray  # (n, n) eigenvectors of Φ; V_inv = V⁻¹
    V_inv: np.ndarray
    step_support: np.ndarray  # (S, n+1, L): |r Φ^j G_c| · 1
    start_support: np.ndarray  # (S, n+1, L): |r Φ^j| E_c, the deviation at the start (d_0 = −ẽ_0)
    tail: np.ndarray  # (n+1,) bound on every support beyond L
    deviation_sup: np.ndarray  # (n+1,) largest support of any reachable deviation
    beta: np.ndarray  # (n,) terminal box in modal coordinates
    P_terminal: np.ndarray  # (n, n)
    setpoint: np.ndarray  # (n,) z*

    @property
    def n(self) -> int:
        return self.system.n

    @property
    def contracts(self) -> list[FblContract]:
        return self.cfg.contracts


def chain_model(n: int, h: float) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the n-chain ż_i = z_{i+1}, ż_n = v, with v held over h (Van Loan); A's entries
    are the Taylor weights h^l/l!, B = [h^n/n!, …, h²/2, h], all ≥ 0."""
    Ac = np.eye(n, k=1)
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[n - 1, n] = Ac, 1.0
    E = expm(M * h)
    return E[:n, :n], E[:n, n]


def _mag(value) -> np.ndarray:
    return np.asarray(as_interval(value).mag, float)


def _widen(box: list[Interval], half: np.ndarray) -> list[Interval]:
    return [Interval(b.lo - r, b.hi + r) for b, r in zip(box, half)]


def _zdot_mag(system: FeedbackLinearizable, box: list[Interval], u: Interval) -> np.ndarray:
    n = system.n
    return np.array([_mag(box[i + 1]) for i in range(n - 1)] + [_mag(system.v_range(box, u))])


def wide_region(system: FeedbackLinearizable, h: float, u_range: Interval) -> tuple[list[Interval], np.ndarray]:
    """(z_wide, sup |ż| over it): Z ⊕ M with h · sup_{Z⊕M} |ż| ≤ M (see module docstring)."""
    Z = system.z_box()
    margin = h * _zdot_mag(system, Z, u_range)
    for _ in range(30):
        grown = 1.5 * margin + 1e-12
        try:
            rate = _zdot_mag(system, _widen(Z, grown), u_range)
        except (ValueError, ZeroDivisionError) as exc:
            raise ValueError(f"{system.name}: between samples the state can leave the region where the "
                             f"linearising transform is valid ({exc}); shorten the period or shrink Z") from None
        if np.all(h * rate <= grown):
            return _widen(Z, grown), rate
        margin = h * rate
    raise ValueError(f"{system.name}: no inter-sample margin found (the drift over one period of "
                     f"{h} s grows without bound); shorten the period")


def error_in_z(system: FeedbackLinearizable, z_wide: list[Interval], error_x: np.ndarray) -> np.ndarray:
    """(n,) sup |T(x̂) − T(x)| per component for |x̂ − x| ≤ error_x, x ∈ T⁻¹(z_wide)."""
    x_box = _widen([as_interval(c) for c in system.T_inv(z_wide)], error_x)
    J = system.jac_T(x_box)
    return np.array([sum(_mag(J[i][j]) * error_x[j] for j in range(system.n)) for i in range(system.n)])


def linearisation_error(system: FeedbackLinearizable, z_wide: list[Interval], rho: np.ndarray,
                        u_max: float, w_max: float) -> float:
    """sup |δ| on ż_n for |ẑ − z| ≤ rho (see module docstring)."""
    box = _widen(z_wide, rho)
    gp, gg = system.grad_phi(box), system.grad_gamma(box)
    slope = sum((_mag(gp[i]) + u_max * _mag(gg[i])) * rho[i] for i in range(system.n))
    return float(slope + _mag(system.gamma(z_wide)) * w_max)


def design(system: FeedbackLinearizable, cfg: FblConfig) -> FblDesign:
    """All offline quantities; raises ValueError naming what does not fit."""
    n, h = system.n, cfg.period_s
    if len(cfg.poles_rad_s) != n or len(cfg.q) != n:
        raise ValueError(f"FblConfig: poles_rad_s and q need {n} entries for {system.name}")
    for c in cfg.contracts:
        if len(c.error) != n or min(c.error) < 0:
            raise ValueError(f"contract {c.name}: error needs {n} non-negative entries "
                             f"({', '.join(system.state_names)}), got {c.error}")
    A, B = chain_model(n, h)
    u_range = Interval(system.u_lo - cfg.disturbance_u, system.u_hi + cfg.disturbance_u)
    z_wide, zdot_max = wide_region(system, h, u_range)
    v_all = as_interval(system.v_range(z_wide, u_range))
    u_max = max(abs(system.u_lo), abs(system.u_hi))

    errors = np.array([c.error for c in cfg.contracts], float)
    error_z = np.stack([error_in_z(system, z_wide, e) for e in errors])
    rho = error_z + cfg.inner_period_s * zdot_max
    delta_max = np.array([linearisation_error(system, z_wide, r, u_max, cfg.disturbance_u) for r in rho])

    everywhere = _widen(z_wide, error_z.max(axis=0))
    v_global = Interval(float(as_interval(system.v_range(everywhere, system.u_lo)).hi),
                        float(as_interval(system.v_range(everywhere, system.u_hi)).lo))
    if v_global.lo >= v_global.hi:
        raise ValueError(f"{system.name}: no v keeps u in [{system.u_lo}, {system.u_hi}] everywhere in the "
                         f"constraint box ({v_global.lo:.3g} ≥ {v_global.hi:.3g}); widen U or shrink Z")

    poles = [float(np.exp(-p * h)) for p in cfg.poles_rad_s]
    K = -place_poles(A, B[:, None], poles).gain_matrix[0]
    Phi = A + np.outer(B, K)
    V_inv, V = modal_coordinates(Phi)  # real distinct poles: Λ = V⁻¹ Φ V diagonal

    rows = np.vstack([np.eye(n), K])
    powers = matrix_powers(Phi, cfg.horizon + 1, "FBL-RMPC")
    row_powers = np.einsum("ri,lij->rlj", rows, powers)  # (n+1, L, n): r Φ^j
    W = delta_max[:, None] * B[None, :]  # (S, n) one period's linearisation error in z
    BK = np.outer(B, K)
    step_support = np.einsum("rlk,sk->srl", np.abs(np.einsum("rlj,jk->rlk", row_powers, BK)), error_z) \
        + np.einsum("rlk,sk->srl", np.abs(row_powers), W)  # (S, n+1, L)
    start_support = np.einsum("rlk,sk->srl", np.abs(row_powers), error_z)
    z_extent = np.array([b.mag for b in z_wide], float)
    tail = np.abs(row_powers[:, -1, :]) @ (2.0 * z_extent)
    deviation_sup = start_support.max(axis=(0, 2)) + step_support.max(axis=0).sum(axis=1) + tail

    # Terminal box β = s |V⁻¹| z_half: the largest s with z* + Ω ⊆ Z ⊖ deviation_sup and
    # K Ω ⊕ deviation_sup(K) ⊕ |K| E_max ⊆ v_global.
    setpoint = np.zeros(n)
    setpoint[0] = cfg.setpoint_z1
    z_half = 0.5 * (system.z_hi - system.z_lo)
    if np.any(system.z_lo >= setpoint) or np.any(system.z_hi <= setpoint):
        raise ValueError(f"{system.name}: the setpoint {setpoint} must lie inside the constraint box "
                         f"[{system.z_lo}, {system.z_hi}]")
    direction = np.abs(V_inv) @ z_half
    room_z = np.minimum(setpoint - system.z_lo, system.z_hi - setpoint) - deviation_sup[:n]
    room_v = min(-v_global.lo, v_global.hi) - deviation_sup[n] - np.abs(K) @ error_z.max(axis=0)
    if np.any(room_z <= 0) or room_v <= 0:
        raise ValueError(f"{system.name}: the deviation tube ({deviation_sup[:n]} in z, {deviation_sup[n]:.3g} "
                         f"in v) leaves no room for a terminal set (state room {room_z}, input room {room_v:.3g}); "
                         f"use finer contracts, a shorter inner period or other poles")
    scale = min(float(np.min(room_z / (np.abs(V) @ direction))), float(room_v / (np.abs(K @ V) @ direction)))
    beta = scale * direction

    Q = np.diag(cfg.q)
    P_terminal = solve_discrete_lyapunov(Phi.T, Q + cfg.r * np.outer(K, K))
    return FblDesign(system=system, cfg=cfg, A=A, B=B, z_wide=z_wide, zdot_max=zdot_max,
                     v_all=v_all, v_global=v_global, error_z=error_z, delta_max=delta_max, K=K, Phi=Phi, V=V,
                     V_inv=V_inv, step_support=step_support, start_support=start_support, tail=tail,
                     deviation_sup=deviation_sup, beta=beta, P_terminal=P_terminal, setpoint=setpoint)
