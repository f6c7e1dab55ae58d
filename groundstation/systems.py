"""Discrete-time systems for the STL solvers: ``x_{k+1} = f(x_k, u_k)`` as a CasADi function.

A system also says which state components form each STL signal (``outputs``), and its
state and input bounds. Units are the caller's; the examples use metres and seconds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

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
        rollout = ca.Function("rollout", [x0, U], [ca.horzcat(x0, acc(x0, U))])
        try:
            return rollout.expand()  # an SX graph evaluates several times faster
        except RuntimeError:  # dynamics that cannot be expanded (e.g. external functions)
            return rollout

    def affine_form(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(A, B, c) with ``f(x, u) = A x + B u + c`` if the dynamics are affine, else None."""
        x, u = ca.SX.sym("x", self.nx), ca.SX.sym("u", self.nu)
        try:
            f = self.dynamics(x, u)
        except RuntimeError:
            return None
        A, B = ca.jacobian(f, x), ca.jacobian(f, u)
        if ca.depends_on(ca.vertcat(ca.vec(A), ca.vec(B)), ca.vertcat(x, u)):
            return None
        c = ca.substitute(f, ca.vertcat(x, u), ca.DM.zeros(self.nx + self.nu))
        to_np = lambda e: np.asarray(ca.Function("e", [], [e])()["o0"], dtype=float)  # noqa: E731
        return to_np(A), to_np(B), to_np(c).ravel()

    def batch_rollout(self, N: int) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        """A function (x0: (nx,), U: (M, N, nu)) -> X: (M, N+1, nx) rolling out M input sequences.

        Affine dynamics roll out in numpy; others through the dynamics mapped over the batch,
        one CasADi call per step.
        """
        affine = self.affine_form()
        if affine is not None:
            A, B, c = affine

            def rollout_affine(x0: np.ndarray, U: np.ndarray) -> np.ndarray:
                X = np.empty((U.shape[0], N + 1, self.nx))
                X[:, 0] = x0
                for k in range(N):
                    X[:, k + 1] = X[:, k] @ A.T + U[:, k] @ B.T + c
                return X

            return rollout_affine
        mapped: dict[int, ca.Function] = {}

        def rollout_mapped(x0: np.ndarray, U: np.ndarray) -> np.ndarray:
            M = U.shape[0]
            f = mapped.setdefault(M, self.dynamics.map(M))
            X = np.empty((M, N + 1, self.nx))
            X[:, 0] = x0
            for k in range(N):
                X[:, k + 1] = np.asarray(f(X[:, k].T, U[:, k].T)).T
            return X

        return rollout_mapped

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
