"""A SITL flight as one MCAP file that Foxglove opens with its own panels (written with foxglove-sdk).

Frames: ``enu`` (the mission frame: east, north, up, metres) and, per drone ``<id>``, its body
frame ``<id>`` (forward, left, up). Log times are UNIX nanoseconds. Topics:

Foxglove's well-known schemas (protobuf; the 3-D, Image and Plot panels know them):

* ``/<id>/pose`` — ``foxglove.PoseInFrame``: the vehicle's true position and attitude, every
  row of its log, from takeoff to landing;
* ``/tf`` — ``foxglove.FrameTransform`` ``enu`` → ``<id>``: the same, as frames (the 3-D panel
  can follow a drone);
* ``/<id>/estimate`` — ``foxglove.Point3InFrame``: the onboard estimate, every control period
  that had one, from takeoff to landing;
* ``/scene`` — ``foxglove.SceneUpdate``, once at t0: the workspace, the mission's sets coloured
  by role (:mod:`groundstation.set_roles`; boxes, balls, polytopes), each drone's planned path
  and its tube (the cubes |p − reference|∞ ≤ tube every :data:`TUBE_STEP_S`);
* ``/<id>/tube`` — ``foxglove.SceneUpdate`` at :data:`TUBE_NOW_HZ` over the plan: the tube's
  cube around the present reference (is the drone inside it?);
* ``/<id>/camera`` — ``foxglove.CompressedImage`` (PNG) at :data:`CAMERA_HZ`, when the flight
  recorded its camera (``--record-camera``).

logicflight's own messages (JSON with JSON schemas; every number plots in the Plot panel):

* ``/<id>/plan`` — once, at t0: reference samples ``t_s``, ``p_m``, ``v_mps``, ``a_mps2`` and
  the tube ``tube_m`` (as in the plan file);
* ``/<id>/state/estimated`` — every control period from takeoff to landing (``phase``:
  :mod:`onboard.log_rows`): the estimate (``p_m`` null when missing or rejected, ``missing``
  says why), the autopilot's own position ``p_autopilot_m``;
* ``/<id>/contract`` — every control period: the estimator setting chosen (and ``setting_index``,
  its rank from the cheapest), the controller's fallback ("" robust MPC, "soft", "brake"), its
  solve time, how late the period was, the acceleration setpoint, the estimator's CPU time;
* ``/<id>/margin`` — at the scoring samples: the tube ``tube_m``, the true tracking error
  ``error_m`` (|true − planned|∞) and ``margin_m`` = tube − error (≥ 0: inside);
* ``/robustness`` — at the scoring samples: the flown (true) trajectory's exact robustness of
  each top-level conjunct's argument over time, by the conjunct's text;
* ``/<id>/events`` — the controller's and service's events (failsafes, resets).
"""

from __future__ import annotations

import json
from pathlib import Path

import foxglove
import numpy as np
from foxglove import messages as fm
from foxglove.channels import (
    CompressedImageChannel, FrameTransformChannel, Point3InFrameChannel, PoseInFrameChannel, SceneUpdateChannel,
)
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection

from groundstation.mission import Mission
from groundstation.set_roles import ROLE_RGB, set_roles
from groundstation.stl import Spec
from groundstation.stl.exact import conjunct_robustness_over_time
from groundstation.stl.sets import Ball, Box, Polytope
from onboard.log_rows import PLAN

WORLD = "enu"
TUBE_STEP_S = 0.25  # the planned tube's cubes in /scene, one per this many seconds of plan
TUBE_NOW_HZ = 10.0
CAMERA_HZ = 2.0
DRONE_RGB = [(0.122, 0.467, 0.706), (1.0, 0.498, 0.055), (0.173, 0.627, 0.173), (0.839, 0.153, 0.157),
             (0.580, 0.404, 0.741), (0.549, 0.337, 0.294), (0.890, 0.467, 0.761), (0.498, 0.498, 0.498),
             (0.737, 0.741, 0.133), (0.090, 0.745, 0.812)]  # matplotlib's tab10, as in flight.png

_NUM = {"type": "number"}
_VEC = {"type": "array", "items": _NUM, "minItems": 3, "maxItems": 3}
SCHEMAS = {
    "logicflight.Plan": {"type": "object", "properties": {
        "t_s": {"type": "array", "items": _NUM}, "p_m": {"type": "array", "items": _VEC},
        "v_mps": {"type": "array", "items": _VEC}, "a_mps2": {"type": "array", "items": _VEC},
        "tube_m": {"type": "array", "items": _NUM}}},
    "logicflight.EstimatedState": {"type": "object", "properties": {
        "phase": {"type": "string"}, "p_m": {"oneOf": [_VEC, {"type": "null"}]},
        "p_autopilot_m": {"oneOf": [_VEC, {"type": "null"}]}, "missing": {"type": "string"}}},
    "logicflight.Contract": {"type": "object", "properties": {
        "setting": {"type": "string"}, "setting_index": {"type": "integer"}, "fallback": {"type": "string"},
        "solve_s": _NUM, "late_s": _NUM, "u_mps2": _VEC, "estimator_cpu_s": {"oneOf": [_NUM, {"type": "null"}]}}},
    "logicflight.Margin": {"type": "object", "properties": {"tube_m": _NUM, "error_m": _NUM, "margin_m": _NUM}},
    "logicflight.Robustness": {"type": "object", "properties": {"conjuncts": {
        "type": "object", "additionalProperties": _NUM}}},
    "logicflight.Events": {"type": "object", "properties": {"events": {"type": "array", "items": {"type": "string"}}}},
}


def _ns(t_s: float) -> int:
    return int(round(t_s * 1e9))


def _stamp(t_s: float) -> fm.Timestamp:
    return fm.Timestamp.from_epoch_secs(float(t_s))


def _colour(rgb: tuple[float, float, float], alpha: float) -> fm.Color:
    return fm.Color(r=rgb[0], g=rgb[1], b=rgb[2], a=alpha)


def _at(p) -> fm.Pose:
    return fm.Pose(position=fm.Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])), orientation=fm.Quaternion(w=1.0))


def _points(ps) -> list[fm.Point3]:
    return [fm.Point3(x=float(x), y=float(y), z=float(z)) for x, y, z in ps]


def _polytope_triangles(poly: Polytope) -> np.ndarray:
    """(3k, 3) vertices of the triangles of a bounded 3-D polytope's surface (empty if unbounded
    or empty): its vertices by halfspace intersection around the Chebyshev centre, then their hull."""
    A, b = poly.halfspaces()
    norms = np.linalg.norm(A, axis=1)
    lp = linprog(np.r_[np.zeros(3), -1.0], A_ub=np.column_stack([A, norms]), b_ub=b,
                 bounds=[(None, None)] * 3 + [(0, None)])
    if lp.status != 0 or lp.x[3] <= 1e-9:
        return np.zeros((0, 3))
    vertices = HalfspaceIntersection(np.column_stack([A, -b]), lp.x[:3]).intersections
    hull = ConvexHull(vertices)
    return vertices[hull.simplices].reshape(-1, 3)


def scene_entities(mission: Mission, plan_doc: dict, t0_unix_s: float) -> list[fm.SceneEntity]:
    """The workspace, the sets by role and each drone's plan and tube, as scene entities."""
    stamp = _stamp(t0_unix_s)
    roles = set_roles(mission)
    ws = mission.workspace
    lo, hi = ws.lo, ws.hi
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    edges = [(i, j) for i in range(8) for j in range(i + 1, 8) if bin(i ^ j).count("1") == 1]
    entities = [fm.SceneEntity(timestamp=stamp, frame_id=WORLD, id="workspace", lines=[fm.LinePrimitive(
        type=fm.LinePrimitiveLineType.LineList, pose=_at((0, 0, 0)), thickness=2.0, scale_invariant=True,
        points=_points(corners[[k for e in edges for k in e]]), color=_colour((0.6, 0.6, 0.6), 1.0))])]
    for name, s in mission.sets.items():
        colour = _colour(ROLE_RGB[roles[name]], 0.3)
        shape: dict = {}
        if isinstance(s, Box) and s.dim == 3:
            shape["cubes"] = [fm.CubePrimitive(pose=_at(s.center), size=fm.Vector3(
                x=float(s.hi[0] - s.lo[0]), y=float(s.hi[1] - s.lo[1]), z=float(s.hi[2] - s.lo[2])), color=colour)]
            centre = s.center
        elif isinstance(s, Ball) and s.dim == 3:
            d = 2 * float(s.radius)
            shape["spheres"] = [fm.SpherePrimitive(pose=_at(s.center), size=fm.Vector3(x=d, y=d, z=d), color=colour)]
            centre = s.center
        elif isinstance(s, Polytope) and s.dim == 3 and len(tri := _polytope_triangles(s)):
            shape["triangles"] = [fm.TriangleListPrimitive(pose=_at((0, 0, 0)), points=_points(tri), color=colour)]
            centre = tri.mean(axis=0)
        else:  # a complement, or not a 3-D set: named, not drawn
            continue
        label = fm.TextPrimitive(pose=_at(centre), billboard=True, font_size=14.0, scale_invariant=True,
                                 color=_colour(ROLE_RGB[roles[name]], 1.0), text=f"{name} ({roles[name]})")
        entities.append(fm.SceneEntity(timestamp=stamp, frame_id=WORLD, id=f"set/{name}", texts=[label],
                                       metadata=[fm.KeyValuePair(key="role", value=roles[name])], **shape))
    for k, d in enumerate(plan_doc["drones"]):
        rgb = DRONE_RGB[k % len(DRONE_RGB)]
        ref = d["reference"]
        t_ref, p_ref, tube = np.asarray(ref["t_s"]), np.asarray(ref["p_m"]), np.asarray(d["tube_m"])
        every = max(1, int(round(TUBE_STEP_S / max(float(np.median(np.diff(t_ref))), 1e-9)))) if len(t_ref) > 1 else 1
        cubes = [fm.CubePrimitive(pose=_at(p), size=fm.Vector3(x=2 * r, y=2 * r, z=2 * r), color=_colour(rgb, 0.08))
                 for p, r in zip(p_ref[::every], tube[::every].astype(float))]
        path = fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineStrip, pose=_at((0, 0, 0)), thickness=3.0,
                                scale_invariant=True, points=_points(p_ref), color=_colour(rgb, 1.0))
        entities.append(fm.SceneEntity(timestamp=stamp, frame_id=WORLD, id=f"plan/{d['id']}", lines=[path],
                                       cubes=cubes))
    return entities


def write_flight_mcap(path: str | Path, plan_doc: dict, t0_unix_s: float,
                      true_states: dict[str, np.ndarray], onboard: dict[str, list[dict]],
                      mission: Mission, signals: dict[str, np.ndarray] | None = None,
                      t_s: np.ndarray | None = None,
                      tracking: dict[str, tuple[np.ndarray, np.ndarray]] | None = None,
                      camera_dir: str | Path | None = None) -> int:
    """Write the flight to ``path`` (replacing it); returns the number of messages.

    Args:
        plan_doc: the plan file's document (``groundstation.plan_file.plan_to_dict``).
        t0_unix_s: the plan's t0, UNIX seconds.
        true_states: drone id -> the vehicle log's rows (n, 11): UNIX time (s), ENU position
            (m), ENU velocity (m/s), attitude quaternion w, x, y, z (body FLU → ENU).
        onboard: drone id -> the onboard service's log rows, every phase (:mod:`onboard.log_rows`).
        mission: the flown mission (its sets and spec for the scene and the robustness).
        signals, t_s: the true positions (len(t_s), 3) per drone at the scoring samples
            ``t_s`` (s since t0): the robustness topic (left out when None).
        tracking: drone id -> (|true − planned|∞, tube) at those samples, m (the scoring's):
            the margin topics (left out when None).
        camera_dir: the flight's ``camera/`` recording (``<id>/mav0/cam0``), if any.
    """
    count = 0
    context = foxglove.Context()
    json_channels: dict[str, foxglove.Channel] = {}
    typed: dict[tuple[type, str], object] = {}

    def put(topic: str, schema: str, t: float, message: dict) -> None:
        nonlocal count
        if topic not in json_channels:
            json_channels[topic] = foxglove.Channel(topic, schema=foxglove.Schema(
                name=schema, encoding="jsonschema", data=json.dumps(SCHEMAS[schema]).encode()),
                message_encoding="json", context=context)
        json_channels[topic].log(message, log_time=_ns(t))
        count += 1

    def log(kind: type, topic: str, t: float, message) -> None:
        nonlocal count
        if (kind, topic) not in typed:
            typed[kind, topic] = kind(topic, context=context)
        typed[kind, topic].log(message, log_time=_ns(t))
        count += 1

    settings = sorted({r["setting"] for rows in onboard.values() for r in rows if r.get("phase", PLAN) == PLAN},
                      key=lambda k: (len(k), k))
    with foxglove.open_mcap(path, allow_overwrite=True, context=context):
        log(SceneUpdateChannel, "/scene", t0_unix_s, fm.SceneUpdate(entities=scene_entities(mission, plan_doc,
                                                                                               t0_unix_s)))
        for k, d in enumerate(plan_doc["drones"]):
            ref = d["reference"]
            put(f"/{d['id']}/plan", "logicflight.Plan", t0_unix_s,
                {"t_s": ref["t_s"], "p_m": ref["p_m"], "v_mps": ref["v_mps"], "a_mps2": ref["a_mps2"],
                 "tube_m": d["tube_m"]})
            t_ref, p_ref, tube = np.asarray(ref["t_s"]), np.asarray(ref["p_m"]), np.asarray(d["tube_m"])
            rgb = DRONE_RGB[k % len(DRONE_RGB)]
            for t in np.arange(0.0, float(t_ref[-1]) + 1e-9, 1.0 / TUBE_NOW_HZ):
                p = [np.interp(t, t_ref, p_ref[:, i]) for i in range(3)]
                r = float(np.interp(t, t_ref, tube))
                log(SceneUpdateChannel, f"/{d['id']}/tube", t0_unix_s + t, fm.SceneUpdate(entities=[fm.SceneEntity(
                    timestamp=_stamp(t0_unix_s + t), frame_id=WORLD, id=f"tube/{d['id']}",
                    cubes=[fm.CubePrimitive(pose=_at(p), size=fm.Vector3(x=2 * r, y=2 * r, z=2 * r),
                                            color=_colour(rgb, 0.25))])]))
        for vid, rows in true_states.items():
            for t, x, y, z, _, _, _, qw, qx, qy, qz in np.asarray(rows, dtype=float)[:, :11]:
                position, rotation = fm.Vector3(x=x, y=y, z=z), fm.Quaternion(x=qx, y=qy, z=qz, w=qw)
                log(PoseInFrameChannel, f"/{vid}/pose", t, fm.PoseInFrame(
                    timestamp=_stamp(t), frame_id=WORLD, pose=fm.Pose(position=position, orientation=rotation)))
                log(FrameTransformChannel, "/tf", t, fm.FrameTransform(
                    timestamp=_stamp(t), parent_frame_id=WORLD, child_frame_id=vid, translation=position,
                    rotation=rotation))
        for vid, rows in onboard.items():
            for r in rows:
                phase = r.get("phase", PLAN)
                put(f"/{vid}/state/estimated", "logicflight.EstimatedState", r["t"],
                    {"phase": phase, "p_m": r.get("p_est"), "p_autopilot_m": r.get("p_ap"),
                     "missing": r.get("missing", "")})
                if r.get("p_est") is not None:
                    x, y, z = r["p_est"]
                    log(Point3InFrameChannel, f"/{vid}/estimate", r["t"], fm.Point3InFrame(
                        timestamp=_stamp(r["t"]), frame_id=WORLD, point=fm.Point3(x=x, y=y, z=z)))
                if phase != PLAN:
                    continue
                put(f"/{vid}/contract", "logicflight.Contract", r["t"],
                    {"setting": r["setting"], "setting_index": settings.index(r["setting"]),
                     "fallback": r["fallback"] or "", "solve_s": r["solve_s"], "late_s": r["late_s"],
                     "u_mps2": r["u"], "estimator_cpu_s": r.get("est_cpu_s")})
                if r.get("events"):
                    put(f"/{vid}/events", "logicflight.Events", r["t"], {"events": list(r["events"])})
        for vid, (error, tube) in (tracking or {}).items():
            for t, e, r in zip(t_s, error, tube):
                put(f"/{vid}/margin", "logicflight.Margin", t0_unix_s + t,
                    {"tube_m": float(r), "error_m": float(e), "margin_m": float(r - e)})
        if signals is not None and t_s is not None:
            spec = Spec.build(mission.spec.formula, signals={vid: ("x", "y", "z") for vid in signals},
                              sets=mission.sets, period=float(t_s[1] - t_s[0]))
            parts = [(str(c), rho) for c, rho in conjunct_robustness_over_time(spec, signals)]
            for k, t in enumerate(t_s):
                put("/robustness", "logicflight.Robustness", t0_unix_s + t,
                    {"conjuncts": {name: float(rho[k]) for name, rho in parts if k < rho.size}})
        for vid in onboard:
            images = Path(camera_dir) / vid / "mav0" / "cam0" if camera_dir is not None else None
            if images is None or not (images / "data.csv").exists():
                continue
            last = -np.inf
            for line in (images / "data.csv").read_text().splitlines()[1:]:
                stamp_ns, name = line.split(",")[:2]
                t = int(stamp_ns) * 1e-9
                if t - last < 1.0 / CAMERA_HZ - 1e-6:
                    continue
                last = t
                log(CompressedImageChannel, f"/{vid}/camera", t, fm.CompressedImage(
                    timestamp=_stamp(t), frame_id=vid, data=(images / "data" / name.strip()).read_bytes(),
                    format="png"))
    return count
