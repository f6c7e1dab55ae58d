"""Discrete-time systems for the STL solvers: ``x_{k+1} = f(x_k, u_k)`` as a CasADi function.

A system also says which state components form each STL signal (``outputs``), and its
state and input bounds. Units are the caller's; the examples use metres and seconds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import casadi as ca
import numpy as np


@dataclass(frozen=True)
class DiscreteSystem:
    """``x_{k+1} = dynamics(x_k, u_k)``.

    Attributes:
        dynamics: CasADi Function (x: nx, u: nu) -> x_next: nx; linear or nonlinear.
        x_lb, x_ub: state bounds, shape (nx,); ±inf where unbounded.
        u_lb, u_ub: input bounds, shape (nu,).
        outputs: STL signal name -> indices of the state components that make it up.
        name: for messages and reports.
    """

    dynamics: ca.Function
    x_lb: np.ndarray
    x_ub: np.ndarray
    u_lb: np.ndarray
    u_ub: np.ndarray
    outputs: Mapping[str, Sequence[int]]
    name: str = "system"

    def __post_init__(self) -> None:
        if self.dynamics.n_in() != 2 or self.dynamics.n_out() != 1:
            raise ValueError("dynamics must be a CasADi Function (x, u) -> x_next")
        nx, nu = self.nx, self.nu
        if self.dynamics.size1_out(0) != nx:
            raise ValueError(f"dynamics maps a {nx}-state to a {self.dynamics.size1_out(0)}-state")
        for name, bound, n in (("x_lb", self.x_lb, nx), ("x_ub", self.x_ub, nx),
                               ("u_lb", self.u_lb, nu), ("u_ub", self.u_ub, nu)):
            if np.shape(bound) != (n,):
                raise ValueError(f"{name} must have shape ({n},), got {np.shape(bound)}")
        for signal, idx in self.outputs.items():
            if not all(0 <= i < nx for i in idx):
                raise ValueError(f"output {signal!r} uses state indices {list(idx)} outside 0..{nx - 1}")

    @property
    def nx(self) -> int:
        return self.dynamics.size1_in(0)

    @property
    def nu(self) -> int:
        return self.dynamics.size1_in(1)

    def rollout_function(self, N: int) -> ca.Function:
        """CasADi Function (x0: nx, U: nu×N) -> X: nx×(N+1), the states x_0..x_N."""
        acc = self.dynamics.mapaccum("rollout", N)
        x0, U = ca.MX.sym("x0", self.nx), ca.MX.sym("U", self.nu, N)
        return ca.Function("rollout", [x0, U], [ca.horzcat(x0, acc(x0, U))])

    def signals(self, X: np.ndarray) -> dict[str, np.ndarray]:
        """STL signals from states X of shape (..., T, nx): name -> (..., T, len(indices))."""
        return {name: X[..., list(idx)] for name, idx in self.outputs.items()}


def single_integrator(dim: int = 2, x_bound: float = 2.5, u_bound: float = 0.5) -> DiscreteSystem:
    """``x_{k+1} = x_k + u_k`` in ``dim`` dimensions (dissertation Example 4)."""
    x, u = ca.SX.sym("x", dim), ca.SX.sym("u", dim)
    return DiscreteSystem(
        ca.Function("integrator", [x, u], [x + u]),
        x_lb=np.full(dim, -x_bound), x_ub=np.full(dim, x_bound),
        u_lb=np.full(dim, -u_bound), u_ub=np.full(dim, u_bound),
        outputs={"x": list(range(dim))}, name=f"single integrator ({dim}-D)",
    )


def unicycle(dt: float = 0.1, v_bound: float = 1.0, omega_bound: float = 2.0,
             xy_bound: float = 2.5) -> DiscreteSystem:
    """Unicycle (px, py, θ) with inputs (v m/s, ω rad/s), forward Euler at ``dt`` s (Example 5)."""
    s, u = ca.SX.sym("s", 3), ca.SX.sym("u", 2)
    nxt = s + dt * ca.vertcat(u[0] * ca.cos(s[2]), u[0] * ca.sin(s[2]), u[1])
    return DiscreteSystem(
        ca.Function("unicycle", [s, u], [nxt]),
        x_lb=np.array([-xy_bound, -xy_bound, -np.inf]), x_ub=np.array([xy_bound, xy_bound, np.inf]),
        u_lb=np.array([-v_bound, -omega_bound]), u_ub=np.array([v_bound, omega_bound]),
        outputs={"x": [0, 1]}, name=f"unicycle at {1 / dt:g} Hz",
    )
