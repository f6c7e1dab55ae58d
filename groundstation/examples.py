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
from groundstation.trajectory import limit_constants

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


MAP0_RING_HALF_WIDTH = 1.35
"""m: the square ring (around the no-fly box [-1,1]², centred on it) that ring starts beyond
MAP0_STARTS lie on: 0.35 m outside the box's sides, 0.65 m inside the workspace's walls."""


def ring_starts(M: int, seed: int, spacing: float = 0.4, z_range: tuple[float, float] = (0.4, 1.6)) -> np.ndarray:
    """The map0 preset starts (MAP0_STARTS, in a seeded order) and, beyond 12, seeded starts
    on the square ring MAP0_RING_HALF_WIDTH around the no-fly box at heights in ``z_range``,
    outside the goal's keep-out and ≥ ``spacing`` from every other start: each start is 0.35 m
    from the no-fly box and the goal is within reach of every one, so a robustness of 0.1 m
    is possible for each drone alone by construction (M, 3), metres, ENU."""
    rng = np.random.default_rng(seed)
    starts = list(MAP0_STARTS[rng.permutation(len(MAP0_STARTS))[: min(M, len(MAP0_STARTS))]])
    w = MAP0_RING_HALF_WIDTH
    goal_lo, goal_hi = (np.array(c) for c in MAP0_KEEP_OUT[1])
    for _ in range(100000):
        if len(starts) == M:
            return np.array(starts)
        s = rng.uniform(0.0, 8.0 * w)  # arc length along the ring's four sides
        side, u = int(s // (2 * w)), s % (2 * w) - w
        x, y = ((u, -w), (w, u), (-u, w), (-w, -u))[side]
        p = np.array([x, y, rng.uniform(*z_range)])
        if np.all(p >= goal_lo) and np.all(p <= goal_hi):
            continue
        if all(np.linalg.norm(p - q) >= spacing for q in starts):
            starts.append(p)
    raise ValueError(f"could not place {M} starts {spacing} m apart on the map0 ring")


STOP_AND_GO_LIMITS = dict(zip(("v_max", "a_max"), limit_constants("stop-and-go")))
"""The dissertation's motion limit for stop-and-go, |Δp| <= 1 m per axis per 1 s segment, as
the per-axis v_max (15/8 = 1.875 m/s) and a_max (10/√3 ≈ 5.77 m/s²) at which the stop-and-go
polynomials reach exactly that (groundstation.trajectory.limit_constants)."""


def reach_avoid_mission(M: int, *, seed: int = 0, trajectory: str = "free-velocity",
                        scale: float = 1.0, starts: str = "free") -> dict:
    """Fly-by-Logic map0 reach-avoid for M drones, as a mission document.

    Workspace [-2,2]²×[0,2], unsafe [-1,1]²×[0,1.5], goal [1.5,2]²×[0.5,1], horizon 6 s
    (waypoints every 1 s, 20 Hz samples), separation 0.2 m (0.1 m stop-and-go). Limits per
    axis: free-velocity v_max 0.751 m/s and a_max 1 m/s² (map0's); stop-and-go
    STOP_AND_GO_LIMITS (1 m per segment: at map0's limits a stop-and-go drone moves 0.17 m
    per segment and cannot reach the goal). Starts: M of MAP0_STARTS in a seeded order for
    M <= 12; beyond, ``starts="free"``: seeded random free-space starts
    (:func:`free_space_starts`, some too close to the no-fly box for a robustness of 0.1),
    ``"ring"``: the 12 presets and seeded starts on a ring around the no-fly box
    (:func:`ring_starts`). ``scale`` > 1 is the larger map of the scaling benchmark: every
    length ×scale (so drones per m³ stay the same when M grows with scale³), speeds and
    accelerations ×scale, same 6 s.
    """
    if starts not in ("free", "ring"):
        raise ValueError(f"starts must be 'free' or 'ring', got {starts!r}")
    if starts == "ring":
        points = ring_starts(M, seed)
    elif M <= len(MAP0_STARTS):
        points = MAP0_STARTS[np.random.default_rng(seed).permutation(len(MAP0_STARTS))[:M]]
    else:
        points = free_space_starts(M, seed)
    c = float(scale)
    free = trajectory == "free-velocity"
    limits = {"v_max": 0.751, "a_max": 1.0} if free else STOP_AND_GO_LIMITS
    return {
        "name": f"reach-avoid-{M}", "frame": "enu", "period": 1.0, "sample_rate": 20,
        "horizon": 6.0,
        "workspace": {"min": [-2 * c, -2 * c, 0.0], "max": [2 * c, 2 * c, 2 * c]},
        "limits": {k: v * c for k, v in limits.items()},
        "separation": 0.2 if free else 0.1, "trajectory": trajectory,
        "sets": {"unsafe": {"box": {"min": [-1 * c, -1 * c, 0.0], "max": [1 * c, 1 * c, 1.5 * c]}},
                 "goal": {"box": {"min": [1.5 * c, 1.5 * c, 0.5 * c], "max": [2 * c, 2 * c, 1 * c]}}},
        "drones": [{"id": f"d{i + 1}", "start": (points[i] * [c, c, c]).tolist()} for i in range(M)],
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


# --- generated missions (the planner's robustness on missions nobody tuned for) ------------

def _box(lo, hi) -> dict:
    return {"box": {"min": [float(x) for x in lo], "max": [float(x) for x in hi]}}


def _overlaps(lo, hi, boxes, gap: float) -> bool:
    return any(np.all(lo < b_hi + gap) and np.all(hi > b_lo - gap) for b_lo, b_hi in boxes)


def varied_mission(seed: int) -> dict:
    """A seeded mission of the kinds the planner advertises, as a mission document: 2–8
    drones, a 20–120 s horizon (a multiple of 10 s), a 10–100 m workspace (height at most 30 m) with 0–3
    buildings (no-fly boxes on the ground) and a base box in a corner where the drones start,
    ≥ 3 separations apart. Each drone gets one task:

    * delivery: reach a drop box (on a building's roof or in the open) within the first
      half, holding there 0 or 3 s, and be back at base within the second half;
    * patrol: visit two boxes, each within every window w (``G[0,H-w] F[0,w]``), w long
      enough to fly from base to the first and on to the second, and from one to the other
      and back (at most half the horizon);
    * deadline: reach a box by a time drawn beyond what the flight there takes.

    Speeds scale with the workspace (v_max = max(1, L/20) m/s, a_max = max(1, v_max/2) m/s²),
    the separation is 3 % of L, samples at 5 Hz (10 Hz below 30 s). Each task's boxes are
    placed so that it is within reach at full speed ignoring the buildings and the other
    drones; the buildings and the separations may still make a mission unsatisfiable
    (the fleet benchmark checks each drone's own bound).
    """
    rng = np.random.default_rng(seed)
    L = float(rng.choice([10.0, 20.0, 50.0, 100.0]))
    Z = min(L, 30.0)
    H = float(10 * rng.integers(2, 13))  # 20-120 s
    M = int(rng.integers(2, 9))
    v_max, sep = max(1.0, L / 20), 0.03 * L
    a_max = max(1.0, v_max / 2)
    lo_ws, hi_ws = np.zeros(3), np.array([L, L, Z])
    size = 0.08 * L  # target boxes

    def transit(a, b) -> float:  # s, per axis at full speed from rest to rest
        return float(np.abs(np.asarray(b) - np.asarray(a)).max()) / v_max + v_max / a_max

    spacing = 3 * sep
    per_row = int(np.ceil(np.sqrt(M)))
    base_lo = np.array([0.04 * L, 0.04 * L, 0.0])
    base_hi = base_lo + [spacing * per_row + 0.04 * L, spacing * per_row + 0.04 * L, max(0.1 * Z, 1.0)]
    starts = [base_lo + [0.02 * L + spacing * (i % per_row), 0.02 * L + spacing * (i // per_row), 0.5 * base_hi[2]]
              for i in range(M)]
    sets: dict[str, dict] = {"base": _box(base_lo, base_hi)}
    taken = [(base_lo, base_hi)]
    buildings = []
    for _ in range(int(rng.integers(0, 4))):
        for _ in range(100):
            w = rng.uniform(0.1, 0.2, 2) * L
            c = rng.uniform(0.3 * L, 0.85 * L, 2)
            lo, hi = np.r_[c - w / 2, 0.0], np.r_[c + w / 2, rng.uniform(0.3, 0.7) * Z]
            if not _overlaps(lo, hi, taken, 2 * size):
                buildings.append((lo, hi))
                taken.append((lo, hi))
                sets[f"building_{len(buildings)}"] = _box(lo, hi)
                break

    def place(name: str, near, reach: float, roof: bool = False) -> np.ndarray:
        """A target box ``name`` whose centre is within ``reach`` seconds of ``near``: on a
        roof (just above a building) if asked and one is in reach, else in the free space
        clear of the buildings and the base (targets may overlap); returns its centre."""
        for attempt in range(2000):
            if roof and buildings and attempt < 200:
                b_lo, b_hi = buildings[rng.integers(len(buildings))]
                c = np.r_[rng.uniform(b_lo[:2] + size / 2, b_hi[:2] - size / 2), b_hi[2] + 0.6 * size]
            else:
                c = rng.uniform(lo_ws + size, hi_ws - size)
            lo, hi = c - size / 2, c + size / 2
            if hi[2] > Z or _overlaps(lo, hi, taken, 0.0 if roof and attempt < 200 else size):
                continue
            if transit(near, c) > reach:
                continue
            sets[name] = _box(lo, hi)
            return c
        raise ValueError(f"could not place {name} (seed {seed})")

    base_c = (base_lo + base_hi) / 2
    def task(kind: str, d: str) -> str:
        if kind == "delivery":
            hold = float(rng.choice([0.0, 3.0]))
            place(f"drop_{d}", base_c, H / 2 - hold - 1, roof=bool(rng.random() < 0.5))
            inner = f"G[0,{hold:g}] ({d} in drop_{d})" if hold else f"({d} in drop_{d})"
            return f"F[0,{H / 2 - hold:g}] {inner} & F[{H / 2:g},{H:g}] ({d} in base)"
        if kind == "patrol":
            a = place(f"patrol_a_{d}", base_c, H / 8)
            b = place(f"patrol_b_{d}", a, H / 8)
            w = float(np.ceil(max(transit(base_c, a) + transit(a, b), 2 * transit(a, b)) + 2))
            if w > H / 2:
                raise ValueError(f"a patrol window of {w:g} s is over half the {H:g} s horizon")
            return (f"G[0,{H - w:g}] F[0,{w:g}] ({d} in patrol_a_{d}) & "
                    f"G[0,{H - w:g}] F[0,{w:g}] ({d} in patrol_b_{d})")
        c = place(f"goal_{d}", base_c, H - 2)
        due = min(H, float(np.ceil(transit(base_c, c) * rng.uniform(1.3, 2.0) + 1)))
        return f"F[0,{due:g}] ({d} in goal_{d})"

    tasks = []
    for i in range(M):
        d, kind = f"d{i + 1}", str(rng.choice(["delivery", "patrol", "deadline"]))
        before = set(sets)
        try:
            tasks.append(task(kind, d))
        except ValueError:  # no room for its boxes within reach: a deadline instead
            for name in set(sets) - before:
                del sets[name]
            tasks.append(task("deadline", d))
    avoid = " & ".join(f"G[0,{H:g}] !(d in {name})" for name in sets if name.startswith("building_"))
    spec = " & ".join(([f"(forall d: {avoid})"] if avoid else []) + [f"({t})" for t in tasks])
    return {
        "name": f"varied-{seed}", "frame": "enu", "period": 1.0, "sample_rate": 10 if H < 30 else 5,
        "horizon": H, "workspace": {"min": lo_ws.tolist(), "max": hi_ws.tolist()},
        "limits": {"v_max": v_max, "a_max": a_max}, "separation": sep, "trajectory": "free-velocity",
        "sets": sets, "drones": [{"id": f"d{i + 1}", "start": [float(x) for x in starts[i]]} for i in range(M)],
        "spec": spec,
    }
