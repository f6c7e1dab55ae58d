"""A SITL flight as one MCAP file (JSON messages with JSON schemas; Foxglove opens it).

Topics, per drone ``<id>``, all positions ENU metres in the mission frame, log times in
UNIX nanoseconds:

* ``/<id>/plan`` — once, at the plan's t0: reference samples ``t_s``, ``p_m``, ``v_mps``,
  ``a_mps2`` and the tube ``tube_m`` (as in the plan file);
* ``/<id>/state/true`` — the emulated vehicle's true position, every row of its log;
* ``/<id>/state/estimated`` — the onboard estimate the controller used, every control
  period (``p_m`` null when the estimate was missing or rejected, ``missing`` then says why:
  no estimate yet, invalid, stale, rejected by the gate), with the autopilot's
  own position ``p_autopilot_m``;
* ``/<id>/contract`` — every control period: the estimator setting chosen, the controller's
  fallback ("" robust MPC, "soft", "brake"), its solve time, how late the period was, the
  acceleration setpoint and the estimator's CPU time so far;
* ``/<id>/events`` — the controller's and service's events (failsafes, resets).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType, Writer

_NUM = {"type": "number"}
_VEC = {"type": "array", "items": _NUM, "minItems": 3, "maxItems": 3}
SCHEMAS = {
    "logicflight.Plan": {"type": "object", "properties": {
        "t_s": {"type": "array", "items": _NUM}, "p_m": {"type": "array", "items": _VEC},
        "v_mps": {"type": "array", "items": _VEC}, "a_mps2": {"type": "array", "items": _VEC},
        "tube_m": {"type": "array", "items": _NUM}}},
    "logicflight.TrueState": {"type": "object", "properties": {"p_m": _VEC}},
    "logicflight.EstimatedState": {"type": "object", "properties": {
        "p_m": {"oneOf": [_VEC, {"type": "null"}]}, "p_autopilot_m": _VEC, "missing": {"type": "string"}}},
    "logicflight.Contract": {"type": "object", "properties": {
        "setting": {"type": "string"}, "fallback": {"type": "string"}, "solve_s": _NUM, "late_s": _NUM,
        "u_mps2": _VEC, "estimator_cpu_s": {"oneOf": [_NUM, {"type": "null"}]}}},
    "logicflight.Events": {"type": "object", "properties": {"events": {"type": "array", "items": {"type": "string"}}}},
}


def _ns(t_s: float) -> int:
    return int(round(t_s * 1e9))


def write_flight_mcap(path: str | Path, plan_doc: dict, t0_unix_s: float,
                      true_states: dict[str, np.ndarray], onboard: dict[str, list[dict]]) -> int:
    """Write the flight to ``path``; returns the number of messages.

    Args:
        plan_doc: the plan file's document (``groundstation.plan_file.plan_to_dict``).
        t0_unix_s: the plan's t0, UNIX seconds.
        true_states: drone id -> rows (n, 4) of UNIX time (s) and ENU position (m).
        onboard: drone id -> the onboard service's per-period log rows (JSON lines).
    """
    count = 0
    with open(path, "wb") as stream:
        writer = Writer(stream, compression=CompressionType.ZSTD)
        writer.start(profile="", library="logicflight")
        schema_ids = {name: writer.register_schema(name=name, encoding="jsonschema",
                                                   data=json.dumps(schema).encode())
                      for name, schema in SCHEMAS.items()}
        channels: dict[str, int] = {}

        def put(topic: str, schema: str, t_s: float, message: dict) -> None:
            nonlocal count
            if topic not in channels:
                channels[topic] = writer.register_channel(topic=topic, message_encoding="json",
                                                          schema_id=schema_ids[schema])
            writer.add_message(channel_id=channels[topic], log_time=_ns(t_s), publish_time=_ns(t_s),
                               data=json.dumps(message).encode())
            count += 1

        for d in plan_doc["drones"]:
            ref = d["reference"]
            put(f"/{d['id']}/plan", "logicflight.Plan", t0_unix_s,
                {"t_s": ref["t_s"], "p_m": ref["p_m"], "v_mps": ref["v_mps"], "a_mps2": ref["a_mps2"],
                 "tube_m": d["tube_m"]})
        for vid, rows in true_states.items():
            for t, x, y, z in np.asarray(rows, dtype=float)[:, :4]:
                put(f"/{vid}/state/true", "logicflight.TrueState", t, {"p_m": [x, y, z]})
        for vid, rows in onboard.items():
            for r in rows:
                put(f"/{vid}/state/estimated", "logicflight.EstimatedState", r["t"],
                    {"p_m": r["p_est"], "p_autopilot_m": r["p_ap"], "missing": r.get("missing", "")})
                put(f"/{vid}/contract", "logicflight.Contract", r["t"],
                    {"setting": r["setting"], "fallback": r["fallback"] or "", "solve_s": r["solve_s"],
                     "late_s": r["late_s"], "u_mps2": r["u"], "estimator_cpu_s": r.get("est_cpu_s")})
                if r.get("events"):
                    put(f"/{vid}/events", "logicflight.Events", r["t"], {"events": list(r["events"])})
        writer.finish()
    return count
