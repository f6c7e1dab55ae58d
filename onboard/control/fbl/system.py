r"""A single-input control-affine system with a full-state linearising transform.

The system ẋ = f(x) + g(x) (u + w) (state x ∈ Rⁿ, input u ∈ [u_lo, u_hi], w a bounded
disturbance matched with the input) has relative degree n: the transform z = T(x) turns it
into a chain of integrators

    ż_i = z_{i+1}  (i < n),      ż_n = φ(z) + γ(z) (u + w),   γ(z) > 0 on the constraint box,

so the linearising law u = (v − φ(z)) / γ(z) makes ż_n = v: a linear system in z with the
new input v. The constraints are a box Z on z (a set T⁻¹(Z) in x), and the input box on u.

A concrete system implements the methods below with the functions of
:mod:`onboard.control.fbl.interval` (``sin``, ``cos``, ``asin``, ``sqrt``), so that each
formula evaluates on arrays (the simulation, the controller's law) and on intervals (the
controller's bounds). State arguments are component-first sequences: ``x[i]`` is the i-th
component (a float, an array over runs, or an ``Interval``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Sequence

import numpy as np

from onboard.control.fbl.interval import Interval


class FeedbackLinearizable(ABC):
    """The system's model; units are the system's own (stated by each subclass).

    Attributes:
        name: a short name for tables.
        n: state dimension (= relative degree).
        z_lo, z_hi: (n,) the constraint box Z on the linearised state z.
        u_lo, u_hi: the input bounds on u.
        state_names: (n,) names of x's components, for docs and errors.
    """

    name: str
    n: int
    z_lo: np.ndarray
    z_hi: np.ndarray
    u_lo: float
    u_hi: float
    state_names: tuple[str, ...]

    @abstractmethod
    def xdot(self, x: Sequence, u) -> list:
        """ẋ = f(x) + g(x) u (the disturbance is added to u by the caller)."""

    @abstractmethod
    def T(self, x: Sequence) -> list:
        """z = T(x)."""

    @abstractmethod
    def T_inv(self, z: Sequence) -> list:
        """x = T⁻¹(z)."""

    @abstractmethod
    def jac_T(self, x: Sequence) -> list[list]:
        """∂T_i/∂x_j as an n × n nested list."""

    @abstractmethod
    def phi(self, z: Sequence):
        """φ(z): the drift of ż_n."""

    @abstractmethod
    def gamma(self, z: Sequence):
        """γ(z) > 0: the input gain of ż_n."""

    @abstractmethod
    def grad_phi(self, z: Sequence) -> list:
        """∂φ/∂z_i, i = 0..n−1."""

    @abstractmethod
    def grad_gamma(self, z: Sequence) -> list:
        """∂γ/∂z_i, i = 0..n−1."""

    # Derived, not overridden.

    def z_box(self) -> list[Interval]:
        return [Interval(float(lo), float(hi)) for lo, hi in zip(self.z_lo, self.z_hi)]

    def linearising_input(self, z_hat: Sequence, v):
        """u = (v − φ(ẑ)) / γ(ẑ): the input that makes ż_n = v at ẑ."""
        return (v - self.phi(z_hat)) / self.gamma(z_hat)

    def v_range(self, z: Sequence[Interval], u: Interval) -> Interval:
        """An enclosure of φ(z) + γ(z) u over the boxes z and u (the rate of z_n)."""
        return self.phi(z) + self.gamma(z) * u

    def z_in_box(self, z: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        """(R,) whether each column of z (n, R) lies in Z (within tol)."""
        lo, hi = self.z_lo[:, None] - tol, self.z_hi[:, None] + tol
        return np.all((z >= lo) & (z <= hi), axis=0)
