"""Plan files: a versioned JSON document per mission, and the dense reference as CSV.

Schema ``logicflight.plan`` version 1 (units in the key names; frame ENU, metres)::

    {"schema": "logicflight.plan", "version": 1,
     "mission": str, "frame": "enu", "origin": {"lat", "lon", "alt"} | null,
     "period_s": T, "sample_period_s": h, "horizon_s": H, "trajectory": "free-velocity" | "stop-and-go",
     "spec": str,                               # the grounded STL formula planned for
     "robustness": {"rho": float,               # continuous-time lower bound: what counts
                    "rho_sampled": float, "rho_dense": float,
                    "rho_smooth": float | null, "delta": float | null,   # null: solver slp
                    "satisfied": bool,
                    "decided_by": [{"formula": str, "t_s": float, "rho": float}, ...]},
     "solver": {"mode": "R" | "B", "status": str, "iterations": int, "solve_s": float,
                "build_s": float, "starts": int},
     "drones": [{"id": str, "sysid": int,
                 "waypoints": {"t_s": [K+1], "p_m": [[x,y,z]] * (K+1), "v_mps": [[...]] * (K+1)},
                 "reference": {"t_s": [S], "p_m": [[...]] * S, "v_mps": [...], "a_mps2": [...]},
                 "tube_m": [S],                  # ∞-norm half-width per reference sample
                 "rho_own": float, "v_used_mps": [3], "a_used_mps2": [3],
                 "min_separation_m": float | null}, ...]}

``read_plan`` validates a file against this (types, shapes, finite numbers) and returns the
document with numpy arrays; the trajectories are rebuilt with :func:`trajectories`.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from groundstation.planner import FleetPlan
from groundstation.stl.trace import write_csv
from groundstation.trajectory import VARIANTS, Trajectory

SCHEMA = "logicflight.plan"
VERSION = 1
CSV_COMPONENTS = ("x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az")


class PlanFileError(ValueError):
    """A plan file that does not match the schema; names the file and the key path."""


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def plan_to_dict(plan: FleetPlan) -> dict:
    m = plan.mission
    return {
        "schema": SCHEMA, "version": VERSION,
        "mission": m.name, "frame": "enu",
        "origin": m.origin.model_dump() if m.origin is not None else None,
        "period_s": m.period, "sample_period_s": m.sample_period, "horizon_s": m.horizon,
        "trajectory": m.trajectory, "spec": str(m.spec.formula),
        "robustness": {
            "rho": plan.rho, "rho_sampled": plan.rho_sampled, "rho_dense": plan.rho_dense,
            "rho_smooth": _finite(plan.rho_smooth), "delta": _finite(plan.delta), "satisfied": plan.satisfied,
            "decided_by": [{"formula": f, "t_s": t, "rho": r} for f, t, r in plan.decided_by],
        },
        "solver": {"mode": plan.mode, "status": plan.status, "iterations": plan.iterations,
                   "solve_s": plan.solve_s, "build_s": plan.build_s, "starts": plan.starts},
        "drones": [
            {
                "id": d.id, "sysid": d.sysid,
                "waypoints": {
                    "t_s": (np.arange(len(d.trajectory.waypoints)) * d.trajectory.T).tolist(),
                    "p_m": d.trajectory.waypoints.tolist(),
                    "v_mps": d.trajectory.velocities.tolist(),
                },
                "reference": {"t_s": d.t.tolist(), "p_m": d.p.tolist(), "v_mps": d.v.tolist(),
                              "a_mps2": d.a.tolist()},
                "tube_m": d.tube.tolist(),
                "rho_own": _finite(d.rho_own),
                "v_used_mps": d.v_used.tolist(), "a_used_mps2": d.a_used.tolist(),
                "min_separation_m": _finite(d.min_separation),
            }
            for d in plan.drones
        ],
    }


def write_plan(plan: FleetPlan, path: str | Path) -> None:
    """Write the plan as JSON (schema version 1)."""
    Path(path).write_text(json.dumps(plan_to_dict(plan), indent=1))


def write_reference_csv(plan: FleetPlan, path: str | Path) -> None:
    """Dense reference of every drone: ``t`` and ``<id>.x,...,<id>.az`` (the SITL layout)."""
    signals = {d.id: np.hstack([d.p, d.v, d.a]) for d in plan.drones}
    write_csv(path, plan.drones[0].t, signals, {d.id: CSV_COMPONENTS for d in plan.drones})


def _array(doc, path: str, shape_tail: tuple[int, ...], source: str) -> np.ndarray:
    try:
        a = np.asarray(doc, dtype=float)
    except (TypeError, ValueError):
        raise PlanFileError(f"{source}: {path}: expected numbers") from None
    if a.ndim != 1 + len(shape_tail) or a.shape[1:] != shape_tail:
        raise PlanFileError(f"{source}: {path}: expected shape (n, {', '.join(map(str, shape_tail))})"
                            if shape_tail else f"{source}: {path}: expected a list of numbers")
    if not np.all(np.isfinite(a)):
        raise PlanFileError(f"{source}: {path}: contains NaN or infinite values")
    return a


def validate_plan(doc: object, source: str = "<plan>") -> dict:
    """Check a parsed plan document; returns it with numpy arrays in place of lists."""
    if not isinstance(doc, dict):
        raise PlanFileError(f"{source}: expected a JSON object")
    if doc.get("schema") != SCHEMA:
        raise PlanFileError(f"{source}: schema: expected {SCHEMA!r}, got {doc.get('schema')!r}")
    if doc.get("version") != VERSION:
        raise PlanFileError(f"{source}: version: this reader knows version {VERSION}, got {doc.get('version')!r}")
    for key, kind in (("mission", str), ("period_s", (int, float)), ("sample_period_s", (int, float)),
                      ("horizon_s", (int, float)), ("trajectory", str), ("spec", str),
                      ("robustness", dict), ("solver", dict), ("drones", list)):
        if not isinstance(doc.get(key), kind):
            raise PlanFileError(f"{source}: {key}: missing or of the wrong type")
    if doc["trajectory"] not in VARIANTS:
        raise PlanFileError(f"{source}: trajectory: expected one of {VARIANTS}")
    if not isinstance(doc["robustness"].get("rho"), (int, float)):
        raise PlanFileError(f"{source}: robustness.rho: expected a number")
    if not doc["drones"]:
        raise PlanFileError(f"{source}: drones: empty")
    out = dict(doc)
    out["drones"] = []
    for i, d in enumerate(doc["drones"]):
        where = f"drones.{i}"
        if not isinstance(d, dict) or not isinstance(d.get("id"), str):
            raise PlanFileError(f"{source}: {where}.id: missing")
        try:
            wp, ref = d["waypoints"], d["reference"]
            drone = dict(d)
            drone["waypoints"] = {
                "t_s": _array(wp["t_s"], f"{where}.waypoints.t_s", (), source),
                "p_m": _array(wp["p_m"], f"{where}.waypoints.p_m", (3,), source),
                "v_mps": _array(wp["v_mps"], f"{where}.waypoints.v_mps", (3,), source),
            }
            drone["reference"] = {
                "t_s": _array(ref["t_s"], f"{where}.reference.t_s", (), source),
                "p_m": _array(ref["p_m"], f"{where}.reference.p_m", (3,), source),
                "v_mps": _array(ref["v_mps"], f"{where}.reference.v_mps", (3,), source),
                "a_mps2": _array(ref["a_mps2"], f"{where}.reference.a_mps2", (3,), source),
            }
            drone["tube_m"] = _array(d["tube_m"], f"{where}.tube_m", (), source)
        except KeyError as e:
            raise PlanFileError(f"{source}: {where}: missing key {e.args[0]!r}") from None
        n_ref = drone["reference"]["t_s"].size
        if any(drone["reference"][k].shape[0] != n_ref for k in ("p_m", "v_mps", "a_mps2")) \
                or drone["tube_m"].size != n_ref:
            raise PlanFileError(f"{source}: {where}: reference arrays and tube_m differ in length")
        if drone["waypoints"]["p_m"].shape[0] != drone["waypoints"]["t_s"].size:
            raise PlanFileError(f"{source}: {where}.waypoints: t_s and p_m differ in length")
        out["drones"].append(drone)
    return out


def read_plan(path: str | Path) -> dict:
    """Read and validate a plan file."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except OSError as e:
        raise PlanFileError(f"{path}: cannot read ({e.strerror})") from None
    except json.JSONDecodeError as e:
        raise PlanFileError(f"{path}: line {e.lineno}, column {e.colno}: not valid JSON ({e.msg})") from None
    return validate_plan(doc, str(path))


def trajectories(doc: dict) -> dict[str, Trajectory]:
    """Drone id -> Trajectory, rebuilt from a validated plan document."""
    out = {}
    for d in doc["drones"]:
        wp = d["waypoints"]
        out[d["id"]] = Trajectory(wp["p_m"], float(doc["period_s"]), doc["trajectory"],
                                  given_velocities=wp["v_mps"])
    return out
