"""The live status of a SITL flight while it flies: one line for the whole fleet.

Before t0 each drone's last event (connected, autopilot ready, plan accepted, …); from t0 on
the plan's time and, per drone, the estimator setting it flies, its fallback if any ("soft",
"brake") and the tube margin at its last control period (tube − |autopilot position −
reference|∞, metres: the autopilot's position stands in for the true one while flying).
Read from the files the processes write (the onboard services' logs and per-period jsonl),
so it costs the flight nothing. The command line shows it with
:func:`logicflight.status_line.status_writer` (in place on a terminal, a plain line every 5 s
elsewhere).
"""

from __future__ import annotations

import json
from pathlib import Path


def _last_line(path: Path, prefix: str = "") -> str:
    """The last complete line of a growing text file that starts with ``prefix`` ("" if none)."""
    try:
        with open(path, "rb") as f:
            f.seek(0, 2)
            f.seek(max(0, f.tell() - 8192))
            lines = f.read().decode(errors="replace").split("\n")[:-1]  # the last may be half written
    except OSError:
        return ""
    return next((ln for ln in reversed(lines) if ln.startswith(prefix)), "")


def fleet_status(out: Path, ids: list[str], t0_unix_s: float, duration_s: float, now_unix_s: float) -> str:
    """The fleet's status line (see the module)."""
    if now_unix_s < t0_unix_s:
        events = []
        for vid in ids:
            event = _last_line(out / f"onboard_{vid}.log", f"[{vid}] ")[len(vid) + 3:]
            events.append(f"{vid} {event[:40] or 'starting'}")
        return f"t0 in {t0_unix_s - now_unix_s:4.0f} s | " + " | ".join(events)
    parts = []
    for vid in ids:
        text = _last_line(out / f"onboard_{vid}.jsonl", "{")
        try:
            row = json.loads(text)
        except ValueError:
            parts.append(f"{vid} -")
            continue
        if row.get("phase", "plan") != "plan":  # takeoff, hover, landing
            parts.append(f"{vid} {row['phase']}")
            continue
        error = max(abs(a - r) for a, r in zip(row["p_ap"], row["p_ref"]))
        fallback = f" {row['fallback']}" if row.get("fallback") else ""
        parts.append(f"{vid} {row['setting']}{fallback} {row['tube_m'] - error:+.3f} m")
    t = min(now_unix_s - t0_unix_s, duration_s)
    return f"t = {t:4.1f} of {duration_s:.1f} s (setting, tube margin) | " + " | ".join(parts)
