"""A SITL flight as a rerun recording (``flight.rrd``, ``logicflight sitl --rerun``; open it with
``rerun flight.rrd``). Optional: needs ``rerun-sdk`` (in the test lock; ``pip install
rerun-sdk`` elsewhere).

Entities (ENU metres in the mission frame; timeline ``time``, UNIX time):

* ``world/sets/<name>`` — static: the mission's boxes and 3-D balls, coloured by role
  (:mod:`groundstation.set_roles`), labelled; ``world/workspace`` its bounds;
* ``world/<id>/plan`` — static: the planned path;
* ``world/<id>/body`` — the vehicle's true pose (Transform3D), every row of its log, from
  takeoff to landing, with a point at its origin;
* ``world/<id>/estimate`` — the onboard estimate, every control period that had one;
* ``world/<id>/tube`` — the tube's box |p − reference|∞ ≤ tube around the present reference, at
  the plan's samples;
* ``plots/<id>/margin_m``, ``plots/<id>/error_m`` — the tube margin and the true tracking error
  at the scoring samples (scalars).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from groundstation.mission import Mission
from groundstation.set_roles import ROLE_RGB, set_roles
from groundstation.stl.sets import Ball, Box
from sitl.flight_log import DRONE_RGB

INSTALL_HINT = "the rerun recording needs rerun-sdk: .venv/bin/pip install rerun-sdk"


def check_rerun() -> None:
    """RuntimeError with how to install it when rerun-sdk is missing (before a flight)."""
    try:
        import rerun  # noqa: F401
    except ImportError:
        raise RuntimeError(INSTALL_HINT) from None


def _rgb(colour: tuple[float, float, float], alpha: float = 1.0) -> list[int]:
    return [int(round(255 * c)) for c in colour] + [int(round(255 * alpha))]


def write_rerun_recording(path: str | Path, mission: Mission, plan_doc: dict, t0_unix_s: float,
                          true_states: dict[str, np.ndarray], onboard: dict[str, list[dict]],
                          t_s: np.ndarray, tracking: dict[str, tuple[np.ndarray, np.ndarray]]) -> Path:
    """Write the recording (see the module) to ``path``; returns it. Arguments as
    :func:`sitl.flight_log.write_flight_mcap`'s. RuntimeError with how to install rerun-sdk
    when it is missing."""
    check_rerun()
    import rerun as rr

    path = Path(path)
    rec = rr.RecordingStream("logicflight", recording_id=f"{mission.name}-{t0_unix_s:.0f}")
    rec.save(path)
    roles = set_roles(mission)
    ws = mission.workspace
    rec.log("world/workspace", rr.Boxes3D(mins=[ws.lo], sizes=[ws.hi - ws.lo], colors=[_rgb((0.6, 0.6, 0.6))],
                                          fill_mode=rr.components.FillMode.MajorWireframe), static=True)
    for name, s in mission.sets.items():
        colour = [_rgb(ROLE_RGB[roles[name]], 0.35)]
        label = [f"{name} ({roles[name]})"]
        if isinstance(s, Box) and s.dim == 3:
            rec.log(f"world/sets/{name}", rr.Boxes3D(mins=[s.lo], sizes=[s.hi - s.lo], colors=colour, labels=label,
                                                     fill_mode=rr.components.FillMode.Solid), static=True)
        elif isinstance(s, Ball) and s.dim == 3:
            rec.log(f"world/sets/{name}", rr.Ellipsoids3D(centers=[s.center], half_sizes=[[s.radius] * 3],
                                                          colors=colour, labels=label, fill_mode=rr.components.FillMode.Solid), static=True)
    for k, d in enumerate(plan_doc["drones"]):
        vid, colour = d["id"], _rgb(DRONE_RGB[k % len(DRONE_RGB)])
        ref = d["reference"]
        t_ref, p_ref, tube = np.asarray(ref["t_s"]), np.asarray(ref["p_m"]), np.asarray(d["tube_m"])
        rec.log(f"world/{vid}/plan", rr.LineStrips3D([p_ref], colors=[colour], labels=[f"{vid} plan"]), static=True)
        for t, p, r in zip(t_ref, p_ref, tube):
            rec.set_time("time", timestamp=t0_unix_s + float(t))
            rec.log(f"world/{vid}/tube", rr.Boxes3D(centers=[p], half_sizes=[[r, r, r]],
                                                    colors=[colour[:3] + [60]], fill_mode=rr.components.FillMode.MajorWireframe))
        rows = np.asarray(true_states[vid], dtype=float)
        for t, x, y, z, _, _, _, qw, qx, qy, qz in rows[:, :11]:
            rec.set_time("time", timestamp=float(t))
            rec.log(f"world/{vid}/body", rr.Transform3D(translation=[x, y, z], quaternion=[qx, qy, qz, qw]))
        rec.log(f"world/{vid}/body/origin", rr.Points3D([[0.0, 0.0, 0.0]], colors=[colour], radii=[0.03]),
                static=True)
        for r in onboard.get(vid, []):
            if r.get("p_est") is not None:
                rec.set_time("time", timestamp=float(r["t"]))
                rec.log(f"world/{vid}/estimate", rr.Points3D([r["p_est"]], colors=[colour[:3] + [160]], radii=[0.02]))
        error, tube_t = tracking[vid]
        for t, e, r in zip(t_s, error, tube_t):
            rec.set_time("time", timestamp=t0_unix_s + float(t))
            rec.log(f"plots/{vid}/error_m", rr.Scalars(float(e)))
            rec.log(f"plots/{vid}/margin_m", rr.Scalars(float(r - e)))
    rec.flush()
    rec.disconnect()  # the file complete, with its footer
    return path
