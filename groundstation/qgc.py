"""QGroundControl ``.plan`` export: one file per drone, a waypoint approximation of its
planned trajectory plus the fleet geofence (notes: QGC plan format, fileType "Plan" v1).

* mission (version 2, PX4 quadrotor): a takeoff item at the start, then one waypoint item
  (MAV_CMD_NAV_WAYPOINT) per planned waypoint, frame GLOBAL_RELATIVE_ALT (altitude = the
  ENU z above the mission origin); the planned home is the origin.
* geofence (version 2): the workspace's footprint as an inclusion polygon, and the footprint
  of every box used only as a no-fly set (only ever negated in the spec) as an exclusion
  polygon; no-fly balls become exclusion circles. Polygons are wound clockwise.

The dense trajectory, the tubes and the robustness stay in the plan JSON: QGC plans carry
waypoints only. ENU -> geodetic by pymap3d (WGS84); the mission's ENU axes are taken as
east/north/up at the origin.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pymap3d

from groundstation.mission import Mission
from groundstation.planner import DronePlan, FleetPlan
from groundstation.stl.sets import Ball, Box, Complement
from groundstation.stl.syntax import Formula, Implies, InSet, Not

MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_TAKEOFF = 16, 22
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_AUTOPILOT_PX4, MAV_TYPE_QUADROTOR = 12, 2


def set_polarities(f: Formula, negated: bool = False, out: dict | None = None) -> dict[str, set[bool]]:
    """Set name -> the polarities (True = under an odd number of negations) it appears with."""
    out = {} if out is None else out
    if isinstance(f, InSet):
        out.setdefault(f.set_name, set()).add(negated)
    elif isinstance(f, Not):
        set_polarities(f.arg, not negated, out)
    elif isinstance(f, Implies):
        set_polarities(f.left, not negated, out)
        set_polarities(f.right, negated, out)
    else:
        for c in f.children():
            set_polarities(c, negated, out)
    return out


def no_fly_sets(mission: Mission) -> dict:
    """Sets that the spec only ever asks drones to stay out of."""
    pol = set_polarities(mission.spec.formula)
    return {name: mission.sets[name] for name, p in pol.items() if p == {True}}


def _latlon(mission: Mission, xy: np.ndarray) -> list[list[float]]:
    o = mission.origin
    lat, lon, _ = pymap3d.enu2geodetic(xy[:, 0], xy[:, 1], np.zeros(len(xy)), o.lat, o.lon, o.alt)
    return [[float(a), float(b)] for a, b in zip(np.atleast_1d(lat), np.atleast_1d(lon))]


def _footprint(box: Box) -> np.ndarray:
    """Corners of a box's xy footprint, clockwise seen from above (ENU)."""
    (x0, y0), (x1, y1) = box.lo[:2], box.hi[:2]
    return np.array([[x0, y0], [x0, y1], [x1, y1], [x1, y0]])


def _item(seq: int, command: int, lat: float, lon: float, alt: float, p: list) -> dict:
    return {"type": "SimpleItem", "autoContinue": True, "command": command, "doJumpId": seq,
            "frame": MAV_FRAME_GLOBAL_RELATIVE_ALT, "params": p + [lat, lon, alt],
            "Altitude": alt, "AltitudeMode": 1, "AMSLAltAboveTerrain": None}


def qgc_plan(plan: FleetPlan, drone: DronePlan) -> dict:
    """The QGC .plan document for one drone."""
    m = plan.mission
    if m.origin is None:
        raise ValueError("QGC export needs the mission's geodetic 'origin' (lat, lon, alt)")
    o = m.origin
    W = drone.trajectory.waypoints
    lat, lon, _ = pymap3d.enu2geodetic(W[:, 0], W[:, 1], np.zeros(len(W)), o.lat, o.lon, o.alt)
    items = [_item(1, MAV_CMD_NAV_TAKEOFF, float(lat[0]), float(lon[0]), float(W[0, 2]), [0, 0, 0, None])]
    acceptance = float(max(drone.tube.min(), 0.1))  # m: waypoint acceptance radius
    for k in range(1, len(W)):
        items.append(_item(k + 1, MAV_CMD_NAV_WAYPOINT, float(lat[k]), float(lon[k]), float(W[k, 2]),
                           [0, acceptance, 0, None]))
    polygons = [{"polygon": _latlon(m, _footprint(m.workspace)), "inclusion": True, "version": 1}]
    circles = []
    for s in no_fly_sets(m).values():
        inner = s.inner if isinstance(s, Complement) else s
        if isinstance(s, Complement):
            continue  # "stay out of the complement" means stay inside: not a no-fly zone
        if isinstance(inner, Box):
            polygons.append({"polygon": _latlon(m, _footprint(inner)), "inclusion": False, "version": 1})
        elif isinstance(inner, Ball):
            centre = _latlon(m, inner.center[None, :2])[0]
            circles.append({"circle": {"center": centre, "radius": inner.radius},
                            "inclusion": False, "version": 1})
    v_cruise = float(max(drone.v_used.max(), 0.1))
    return {
        "fileType": "Plan", "version": 1, "groundStation": "logicflight",
        "mission": {"version": 2, "firmwareType": MAV_AUTOPILOT_PX4, "vehicleType": MAV_TYPE_QUADROTOR,
                    "cruiseSpeed": v_cruise, "hoverSpeed": v_cruise, "globalPlanAltitudeMode": 1,
                    "plannedHomePosition": [o.lat, o.lon, o.alt], "items": items},
        "geoFence": {"version": 2, "polygons": polygons, "circles": circles},
        "rallyPoints": {"version": 2, "points": []},
    }


def write_qgc_plans(plan: FleetPlan, folder: str | Path) -> list[Path]:
    """Write ``<folder>/<drone id>.plan`` for every drone; returns the paths."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for d in plan.drones:
        path = folder / f"{d.id}.plan"
        path.write_text(json.dumps(qgc_plan(plan, d), indent=1))
        paths.append(path)
    return paths
