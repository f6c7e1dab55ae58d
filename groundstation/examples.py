"""Built-in example problems from the dissertation, Ch. 3 (used by the CLI, tests, benchmarks).

Example 4: ``x_{k+1} = x_k + u_k`` in 2-D, X = [-2.5, 2.5]², U = [-0.5, 0.5]²,
φ = G[0,N] ¬(x ∈ Unsafe) ∧ F[0,N] (x ∈ Goal), Unsafe = [-1,1]², Goal = [2,2.5]²;
the optimum is ρ* = 0.25 (reach the goal's centre, stay ≥ 0.25 from Unsafe).

Example 5: the same spec, unicycle dynamics at 10 Hz, 20 steps, from (-2, -2, 0).
"""

from __future__ import annotations

import numpy as np

from groundstation.stl import Box, Spec
from groundstation.systems import DiscreteSystem, single_integrator, unicycle

REACH_AVOID_SETS = {"Unsafe": Box([-1, -1], [1, 1]), "Goal": Box([2, 2], [2.5, 2.5])}
REACH_AVOID_OPTIMUM = 0.25


def reach_avoid_spec(N: int, period: float = 1.0) -> Spec:
    """φ = G[0,N·h] !(x in Unsafe) & F[0,N·h] (x in Goal) over a 2-D signal ``x``."""
    end = N * period
    return Spec.build(
        f"G[0,{end:g}] !(x in Unsafe) & F[0,{end:g}] (x in Goal)",
        signals={"x": ("x", "y")}, sets=REACH_AVOID_SETS, period=period,
    )


def example4(N: int = 20) -> tuple[Spec, DiscreteSystem]:
    return reach_avoid_spec(N), single_integrator(dim=2, x_bound=2.5, u_bound=0.5)


def example4_initial_states(n: int, seed: int = 0) -> np.ndarray:
    """n initial states uniform in [-2.5,-1.5]×[-2.5,2.5] (outside Unsafe), shape (n, 2)."""
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-2.5, -1.5, n), rng.uniform(-2.5, 2.5, n)])


def example5(N: int = 20) -> tuple[Spec, DiscreteSystem, np.ndarray]:
    """Spec at 10 Hz, unicycle system (|v| <= 5 m/s, |ω| <= 3 rad/s), x0 = (-2, -2, 0)."""
    return (reach_avoid_spec(N, period=0.1), unicycle(dt=0.1, v_bound=5.0, omega_bound=3.0),
            np.array([-2.0, -2.0, 0.0]))
