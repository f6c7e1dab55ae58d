r"""The translational dynamics the autopilot leaves to the controller, per axis.

With PX4 in offboard *acceleration* mode, each ENU axis behaves as a double integrator
whose input is the acceleration setpoint u (m/s²), optionally behind a first-order lag
τ (s) that stands for the attitude (or thrust) loop, with linear drag c (1/s)::

    ṗ = v,  v̇ = u − c v                     (lag_s = 0;  state x = (p, v))
    ṗ = v,  v̇ = a − c v,  ȧ = (u − a) / τ   (lag_s = τ;  state x = (p, v, a))

and a dead time θ by which every setpoint acts later (link and autopilot loop). The
parameters come from ``logicflight identify`` (:mod:`profiling.identify`), per axis.

Time-triggered sensing and actuation (method.md §4): a frame is taken at k h, its estimate
is ready δ later, and the new input u_k acts from k h + δ + θ on; until then u_{k−1} acts.
Below, δ stands for δ + θ. A delay of q whole periods and a rest r (δ = q h + r, 0 ≤ r < h)
acts on the state q periods ahead, x̃_k = x_{k+q}, as the rest r alone acts on x
(x_{k+q+1} = A x_{k+q} + B1(r) u_{k−1} + B2(r) u_k): the controller predicts x̃ from its
estimate and the q inputs already sent (:meth:`DelayedDiscreteModel.predict`).
The exact discretisation over one period h is::

    x_{k+1} = A x_k + B1(δ) u_{k−1} + B2(δ) u_k + w_k,
    A = e^{A_c h},  B1(δ) = ∫_0^δ e^{A_c (h−t)} B_c dt,  B2(δ) = ∫_δ^h e^{A_c (h−t)} B_c dt,

computed through one augmented matrix exponential (Van Loan): expm([[A_c, B_c], [0, 0]] s)
holds Γ(s) = ∫_0^s e^{A_c r} B_c dr in its corner, B2 = Γ(h − δ), B1 = Γ(h) − Γ(h − δ).
Units: metres, seconds. Frames: any (the axes are independent); the controller uses ENU.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm


@dataclass(frozen=True)
class DelayedDiscreteModel:
    """x_{k+q+1} = A x_{k+q} + B1 u_{k−1} + B2 u_k for one axis; A (n, n), B1 and B2 (n,).

    ``delay_s`` is the rest r of the delay within the period, ``periods`` its whole periods q
    (0: the usual x_{k+1} = A x_k + B1 u_{k−1} + B2 u_k).
    """

    A: np.ndarray
    B1: np.ndarray
    B2: np.ndarray
    period_s: float
    delay_s: float
    periods: int = 0

    def predict(self, x: np.ndarray, sent: np.ndarray) -> np.ndarray:
        """x_{k+q} (n,) from x_k (n,) and the inputs already sent, ``sent`` (≥ q + 1,) oldest
        first and ending with u_{k−1}: each step takes x_{i+1} = A x_i + B1 u_{i−q−1} + B2 u_{i−q}."""
        q = self.periods
        if q == 0:
            return np.asarray(x, float).copy()
        if len(sent) < q + 1:
            raise ValueError(f"predicting {q} periods ahead needs the last {q + 1} inputs, got {len(sent)}")
        u = np.asarray(sent, float)[-(q + 1):]  # u_{k−q−1} .. u_{k−1}
        out = np.asarray(x, float).copy()
        for i in range(q):
            out = self.A @ out + self.B1 * u[i] + self.B2 * u[i + 1]
        return out

    def augmented(self) -> tuple[np.ndarray, np.ndarray]:
        """(A_aug (n+1, n+1), B_aug (n+1,)) for ξ = (x, u_{k−1}): ξ_{k+1} = A_aug ξ_k + B_aug u_k."""
        n = self.A.shape[0]
        A_aug = np.zeros((n + 1, n + 1))
        A_aug[:n, :n] = self.A
        A_aug[:n, n] = self.B1
        B_aug = np.append(self.B2, 1.0)
        return A_aug, B_aug


@dataclass(frozen=True)
class AxisModel:
    """One translational axis under an acceleration setpoint (see the module docstring).

    Attributes:
        lag_s: first-order lag τ of the attitude (or thrust) loop, s (0: no lag state).
        drag_per_s: linear drag c, 1/s: v̇ = a − c v (0: none).
        dead_time_s: θ, s: the setpoint acts θ later than the controller's actuation delay
            (link, autopilot loop); the discretisation's delay is δ + θ (whole periods of it
            are left to a prediction, see the module docstring).
    """

    lag_s: float = 0.0
    drag_per_s: float = 0.0
    dead_time_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("lag_s", "drag_per_s", "dead_time_s"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value}")

    @property
    def n(self) -> int:
        """State dimension: 2 (p, v) or 3 (p, v, a)."""
        return 2 if self.lag_s == 0 else 3

    def continuous(self) -> tuple[np.ndarray, np.ndarray]:
        """(A_c (n, n), B_c (n,))."""
        c = self.drag_per_s
        if self.lag_s == 0:
            return np.array([[0.0, 1.0], [0.0, -c]]), np.array([0.0, 1.0])
        tau = self.lag_s
        return (np.array([[0.0, 1.0, 0.0], [0.0, -c, 1.0], [0.0, 0.0, -1.0 / tau]]),
                np.array([0.0, 0.0, 1.0 / tau]))

    def _gamma(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        """(e^{A_c s}, Γ(s) = ∫_0^s e^{A_c r} B_c dr)."""
        Ac, Bc = self.continuous()
        n = self.n
        M = np.zeros((n + 1, n + 1))
        M[:n, :n] = Ac
        M[:n, n] = Bc
        E = expm(M * s)
        return E[:n, :n], E[:n, n]

    def discretize(self, period_s: float, delay_s: float = 0.0) -> DelayedDiscreteModel:
        """Exact discretisation at period h with the input applied δ + θ after the frame: its
        whole periods q and the rest r within the period (see the module docstring)."""
        if not period_s > 0:
            raise ValueError(f"period_s must be positive, got {period_s}")
        if not (np.isfinite(delay_s) and delay_s >= 0):
            raise ValueError(f"delay_s must be a finite number >= 0, got {delay_s}")
        total = delay_s + self.dead_time_s
        periods = int(np.floor(total / period_s + 1e-9))
        rest = max(total - periods * period_s, 0.0)
        A, gamma_h = self._gamma(period_s)
        _, gamma_rest = self._gamma(period_s - rest)
        return DelayedDiscreteModel(A=A, B1=gamma_h - gamma_rest, B2=gamma_rest,
                                    period_s=period_s, delay_s=rest, periods=periods)
