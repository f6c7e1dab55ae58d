"""Built-in example problems from the dissertation, Ch. 3 (used by the CLI, tests, benchmarks).

Example 4: ``x_{k+1} = x_k + u_k`` in 2-D, X = [-2.5, 2.5]², U = [-0.5, 0.5]²,
φ = G[0,N] ¬(x ∈ Unsafe) ∧ F[0,N] (x ∈ Goal), Unsafe = [-1,1]², Goal = [2,2.5]²;
the optimum is ρ* = 0.25 (reach the goal's centre, stay ≥ 0.25 from Unsafe).

Example 5: the same spec, unicycle dynamics at 10 Hz, 20 steps, from (-2, -2, 0).
"""

from __future__ import annotations

from pathlib import Path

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


# --- fleet missions (Fly-by-Logic benchmarks, method.md §3) ---------------------------------

MAP0_STARTS = np.array([
    [-1.6, -1.6, 1.75], [-1.6, -0.4, 1.75], [-1.6, 0.8, 1.75], [-1.6, 1.6, 1.75],
    [-0.4, -1.6, 1.75], [0.8, -1.6, 1.75], [1.6, -1.6, 1.75], [-0.4, 1.6, 1.75],
    [1.6, -0.4, 1.75], [-1.6, -1.0, 0.5], [-1.0, -1.6, 0.5], [-1.6, 0.2, 0.5],
])
"""The fixed start set of the map0 reach-avoid benchmark (M <= 12): on the rim of the
workspace [-2,2]²×[0,2], away from the goal corner, pairwise ≥ 0.6 m apart."""


MAP0_KEEP_OUT = (((-1.1, -1.1, 0.0), (1.1, 1.1, 1.6)), ((1.4, 1.4, 0.4), (2.0, 2.0, 1.1)))
"""Boxes (min, max) no random map0 start may be in: the no-fly box and the goal, each grown by 0.1 m."""


def free_space_starts(M: int, seed: int, workspace=((-2, -2, 0), (2, 2, 2)),
                      keep_out=MAP0_KEEP_OUT, spacing: float = 0.4, margin: float = 0.1) -> np.ndarray:
    """M seeded random starts in the workspace, outside the keep-out boxes, ≥ spacing apart."""
    rng = np.random.default_rng(seed)
    lo, hi = np.array(workspace[0]) + margin, np.array(workspace[1]) - margin
    starts: list[np.ndarray] = []
    for _ in range(100000):
        p = rng.uniform(lo, hi)
        if any(np.all(p >= np.array(a)) and np.all(p <= np.array(b)) for a, b in keep_out):
            continue
        if all(np.linalg.norm(p - q) >= spacing for q in starts):
            starts.append(p)
            if len(starts) == M:
                return np.array(starts)
    raise ValueError(f"could not place {M} starts {spacing} m apart in the free space")


def reach_avoid_mission(M: int, *, seed: int = 0, trajectory: str = "free-velocity",
                        scale: float = 1.0) -> dict:
    """Fly-by-Logic map0 reach-avoid for M drones, as a mission document.

    Workspace [-2,2]²×[0,2], unsafe [-1,1]²×[0,1.5], goal [1.5,2]²×[0.5,1], horizon 6 s
    (waypoints every 1 s, 20 Hz samples), separation 0.2 m (0.1 m stop-and-go),
    v_max 0.751 m/s and a_max 1 m/s² per axis. Starts: M of MAP0_STARTS in a seeded order
    for M <= 12, else seeded random free-space starts. ``scale`` > 1 is the larger map of
    the scaling benchmark: every length ×scale (so drones per m³ stay the same when
    M grows with scale³), speeds and accelerations ×scale, same 6 s.
    """
    rng = np.random.default_rng(seed)
    if M <= len(MAP0_STARTS):
        starts = MAP0_STARTS[rng.permutation(len(MAP0_STARTS))[:M]]
    else:
        starts = free_space_starts(M, seed)
    c = float(scale)
    sep = 0.2 if trajectory == "free-velocity" else 0.1
    return {
        "name": f"reach-avoid-{M}", "frame": "enu", "period": 1.0, "sample_rate": 20,
        "horizon": 6.0,
        "workspace": {"min": [-2 * c, -2 * c, 0.0], "max": [2 * c, 2 * c, 2 * c]},
        "limits": {"v_max": 0.751 * c, "a_max": 1.0 * c},
        "separation": sep, "trajectory": trajectory,
        "sets": {"unsafe": {"box": {"min": [-1 * c, -1 * c, 0.0], "max": [1 * c, 1 * c, 1.5 * c]}},
                 "goal": {"box": {"min": [1.5 * c, 1.5 * c, 0.5 * c], "max": [2 * c, 2 * c, 1 * c]}}},
        "drones": [{"id": f"d{i + 1}", "start": (starts[i] * [c, c, c]).tolist()} for i in range(M)],
        "spec": "forall d: G[0,6] !(d in unsafe) & F[0,6] (d in goal)",
    }


def multi_mission(M: int, *, trajectory: str = "free-velocity") -> dict:
    """The multi-mission benchmark (method.md §3): workspace [-5,5]²×[0,5], two no-fly boxes,
    20 s; odd drones deliver (box (4,4,2)±0.5 within [0,10] s, then base (-4,4,1)±0.5 within
    [10,20] s); even drones patrol (0,0,4)±0.5 and (4,-4,2)±0.5 alternately, one visit in
    each 5 s slot (A in [0,5], B in [5,10], A, B); v_max 1 m/s, a_max 2 m/s²; separation
    0.2 m. (Visiting *both* in every 5 s window is impossible: the boxes are 3 m apart
    per axis at 1 m/s per axis, so A → B → A takes over 6 s.)"""
    def box(c, r=0.5):
        return {"box": {"min": [x - r for x in c], "max": [x + r for x in c]}}

    starts = [[-4.0 + 1.0 * (i % 4), -4.0 + 1.0 * (i // 4), 1.0] for i in range(M)]
    delivery = [f"F[0,10] (d{i} in delivery) & F[10,20] (d{i} in base)" for i in range(1, M + 1, 2)]
    patrol = [f"F[0,5] (d{i} in patrol_a) & F[5,10] (d{i} in patrol_b) & "
              f"F[10,15] (d{i} in patrol_a) & F[15,20] (d{i} in patrol_b)" for i in range(2, M + 1, 2)]
    return {
        "name": f"multi-mission-{M}", "frame": "enu", "period": 1.0, "sample_rate": 20,
        "horizon": 20.0, "workspace": {"min": [-5, -5, 0], "max": [5, 5, 5]},
        "limits": {"v_max": 1.0, "a_max": 2.0}, "separation": 0.2, "trajectory": trajectory,
        "sets": {"nofly_1": {"box": {"min": [-1.5, -1.5, 0], "max": [1.5, 1.5, 3]}},
                 "nofly_2": {"box": {"min": [1.5, 1.5, 0], "max": [2.5, 2.5, 4.5]}},
                 "delivery": box([4, 4, 2]), "base": box([-4, 4, 1]),
                 "patrol_a": box([0, 0, 4]), "patrol_b": box([4, -4, 2])},
        "drones": [{"id": f"d{i + 1}", "start": starts[i]} for i in range(M)],
        "spec": " & ".join(["(forall d: G[0,20] !(d in nofly_1) & G[0,20] !(d in nofly_2))"]
                           + delivery + patrol),
    }


def long_mission(M: int, horizon_s: float = 120.0, *, trajectory: str = "free-velocity") -> dict:
    """A 100 m-scale pickup-and-delivery over minutes (the long-mission benchmark).

    Workspace 100×100×30 m, two no-fly boxes (16×30×20 m around (35, 30), 20×24×24 m around
    (65, 70)), pickup (80, 20, 5)±(3, 3, 2) within the first half, dropoff (20, 85, 5)±(3, 3, 2)
    within the second; drones start 3 m apart at (5 + 3i, 5, 2); v_max 2 m/s, a_max 1 m/s²,
    separation 2 m; waypoints every 1 s (``horizon_s`` of them), samples at 20 Hz."""
    def box(c, r):
        return {"box": {"min": [x - y for x, y in zip(c, r)], "max": [x + y for x, y in zip(c, r)]}}

    H, half = f"{horizon_s:g}", f"{horizon_s / 2:g}"
    return {
        "name": f"long-{M}-{H}s", "frame": "enu", "period": 1.0, "sample_rate": 20, "horizon": horizon_s,
        "workspace": {"min": [0, 0, 0], "max": [100, 100, 30]}, "limits": {"v_max": 2.0, "a_max": 1.0},
        "separation": 2.0, "trajectory": trajectory,
        "sets": {"nofly_a": box([35, 30, 10], [8, 15, 10]), "nofly_b": box([65, 70, 12], [10, 12, 12]),
                 "pickup": box([80, 20, 5], [3, 3, 2]), "dropoff": box([20, 85, 5], [3, 3, 2])},
        "drones": [{"id": f"d{i + 1}", "start": [5.0 + 3 * i, 5.0, 2.0]} for i in range(M)],
        "spec": f"forall d: G[0,{H}] !(d in nofly_a) & G[0,{H}] !(d in nofly_b) & "
                f"F[0,{half}] (d in pickup) & F[{half},{H}] (d in dropoff)",
    }


MISSIONS_DIR = Path(__file__).parent / "missions"


def builtin_mission(name: str):
    """A mission shipped with the package (``groundstation/missions/<name>.yaml``)."""
    from groundstation.mission import load_mission

    path = MISSIONS_DIR / f"{name}.yaml"
    if not path.is_file():
        known = ", ".join(sorted(p.stem for p in MISSIONS_DIR.glob("*.yaml")))
        raise ValueError(f"no built-in mission {name!r} (built-in: {known})")
    return load_mission(path)
