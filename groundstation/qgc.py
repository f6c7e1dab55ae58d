"""QGroundControl ``.plan`` export: one file per drone, a waypoint approximation of its
planned trajectory plus its geofence (notes: QGC plan format, fileType "Plan" v1).

* mission (version 2, PX4 quadrotor): the planned home at the drone's start; a takeoff item
  there, then per planned waypoint a speed item (MAV_CMD_DO_CHANGE_SPEED, the segment's
  average ground speed, so that the legs keep the plan's timing) and a waypoint item
  (MAV_CMD_NAV_WAYPOINT; a waypoint the plan stays at holds for that time instead of a leg of
  zero length), frame GLOBAL_RELATIVE_ALT (altitude = the ENU z above the mission origin);
  last a land item (MAV_CMD_NAV_LAND) where the plan ends, as the onboard service lands.
* geofence (version 2): the workspace's footprint as an inclusion polygon; a box used only
  as a no-fly set (only ever negated in the spec) as an exclusion polygon of its footprint,
  a no-fly ball as an exclusion circle — but a 2-D fence stands for all heights, so a no-fly
  set whose footprint the drone's path (widened by its tube) passes over or under is left
  out, and :func:`fence_notes` says which. Polygons are wound clockwise.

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
from groundstation.set_roles import no_fly_sets
from groundstation.stl.sets import Ball, Box, Complement

MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LAND, MAV_CMD_NAV_TAKEOFF, MAV_CMD_DO_CHANGE_SPEED = 16, 21, 22, 178
MAV_FRAME_MISSION, MAV_FRAME_GLOBAL_RELATIVE_ALT = 2, 3
SPEED_TYPE_GROUND = 1
STAY_M = 0.01  # a waypoint this close to the next is a hold, not a leg
MAV_AUTOPILOT_PX4, MAV_TYPE_QUADROTOR = 12, 2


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


def _speed_item(seq: int, speed_mps: float) -> dict:
    return {"type": "SimpleItem", "autoContinue": True, "command": MAV_CMD_DO_CHANGE_SPEED, "doJumpId": seq,
            "frame": MAV_FRAME_MISSION, "params": [SPEED_TYPE_GROUND, speed_mps, -1, 0, 0, 0, 0],
            "Altitude": 0, "AltitudeMode": 1, "AMSLAltAboveTerrain": None}


def _passes_over(s, drone: DronePlan) -> bool:
    """Does the drone's path, widened by its tube, enter the set's xy footprint?"""
    xy, reach = drone.p[:, :2], drone.tube
    if isinstance(s, Box):
        gap = np.maximum(np.maximum(s.lo[:2] - xy, xy - s.hi[:2]), 0.0).max(axis=1)  # ∞-norm
        return bool(np.any(gap <= reach))
    return bool(np.any(np.linalg.norm(xy - s.center[:2], axis=1) <= s.radius + reach))  # Ball


def _fence(plan: FleetPlan, drone: DronePlan) -> tuple[list[dict], list[dict], list[str]]:
    """(polygons, circles, notes): the drone's geofence and what it leaves out."""
    m = plan.mission
    polygons = [{"polygon": _latlon(m, _footprint(m.workspace)), "inclusion": True, "version": 1}]
    circles, notes = [], []
    for name, s in no_fly_sets(m).items():
        if isinstance(s, Complement) or not isinstance(s, (Box, Ball)):
            continue  # "stay out of the complement" means stay inside: not a no-fly zone
        if _passes_over(s, drone):
            notes.append(f"{drone.id}: no-fly set {name!r} is not in the fence: the path passes over or under "
                         "it, and a QGC fence stands for every height")
        elif isinstance(s, Box):
            polygons.append({"polygon": _latlon(m, _footprint(s)), "inclusion": False, "version": 1})
        else:
            circles.append({"circle": {"center": _latlon(m, s.center[None, :2])[0], "radius": s.radius},
                            "inclusion": False, "version": 1})
    return polygons, circles, notes


def fence_notes(plan: FleetPlan) -> list[str]:
    """What the drones' QGC fences leave out of the mission's no-fly sets, one line each."""
    return [n for d in plan.drones for n in _fence(plan, d)[2]]


def qgc_plan(plan: FleetPlan, drone: DronePlan) -> dict:
    """The QGC .plan document for one drone."""
    m = plan.mission
    if m.origin is None:
        raise ValueError("QGC export needs the mission's geodetic 'origin' (lat, lon, alt)")
    o = m.origin
    W, T = drone.trajectory.waypoints, drone.trajectory.T
    lat, lon, _ = pymap3d.enu2geodetic(W[:, 0], W[:, 1], np.zeros(len(W)), o.lat, o.lon, o.alt)
    acceptance = float(max(drone.tube.min(), 0.1))  # m: waypoint acceptance radius
    items = [_item(1, MAV_CMD_NAV_TAKEOFF, float(lat[0]), float(lon[0]), float(W[0, 2]), [0, 0, 0, None])]
    for k in range(1, len(W)):
        leg = float(np.linalg.norm(W[k] - W[k - 1]))
        if leg < STAY_M:  # the plan stays: the last item holds T longer
            items[-1]["params"][0] = (items[-1]["params"][0] or 0) + T
            continue
        items.append(_speed_item(len(items) + 1, leg / T))
        items.append(_item(len(items) + 1, MAV_CMD_NAV_WAYPOINT, float(lat[k]), float(lon[k]), float(W[k, 2]),
                           [0, acceptance, 0, None]))
    items.append(_item(len(items) + 1, MAV_CMD_NAV_LAND, float(lat[-1]), float(lon[-1]), 0.0, [0, 0, 0, None]))
    polygons, circles, _ = _fence(plan, drone)
    v_cruise = float(max(drone.v_used.max(), 0.1))
    return {
        "fileType": "Plan", "version": 1, "groundStation": "logicflight",
        "mission": {"version": 2, "firmwareType": MAV_AUTOPILOT_PX4, "vehicleType": MAV_TYPE_QUADROTOR,
                    "cruiseSpeed": v_cruise, "hoverSpeed": v_cruise, "globalPlanAltitudeMode": 1,
                    "plannedHomePosition": [float(lat[0]), float(lon[0]), o.alt], "items": items},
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
