"""The onboard service's flight log (``OnboardConfig.log_path``, JSON lines) and how to read it.

One row per control period from the plan's acceptance to landing, each with ``t`` (UNIX s),
``phase`` and ``t_plan`` (s since the plan's t0; negative before it). Phases:

* ``takeoff`` — arming and climbing to the plan's start; ``hover`` — holding the start in
  offboard until t0; ``landing`` — after the plan (or a failsafe) until disarmed. These rows
  carry the autopilot's position and velocity (``p_ap``, ``v_ap``, ENU m and m/s), its flight
  mode, armed and landed state, and the estimator's latest position (``p_est``, or null).
* ``plan`` — a control period of the plan: the reference and tube (``p_ref``, ``tube_m``), the
  estimate used (``p_est``, null with ``missing`` saying why; an estimate the gate or the
  contract check refused is ``p_refused``, carried to the tick as ``p_est`` is; the setting it
  was computed at, ``est_setting``, the one chosen a period or more before), ``p_ap`` and
  how old it is at the tick (``ap_age_s``, s since the autopilot measured it), the acceleration
  setpoint ``u`` (ENU m/s²), the setting chosen, the admissible ones, the fallback, the solve
  time, how late the period started (``late_s``), the estimator's CPU time, the events.

Rows written before phases existed are plan rows.
"""

from __future__ import annotations

import json
from pathlib import Path

PLAN = "plan"
PHASES = ("takeoff", "hover", PLAN, "landing")


def read_log(path: str | Path, phases: tuple[str, ...] = (PLAN,)) -> list[dict]:
    """The rows of an onboard log of these ``phases`` (default: the plan's control periods),
    in order; a half-written last line (a log still being written) is left out, any other line
    that is not JSON is a ValueError naming it."""
    lines = Path(path).read_text().splitlines()
    rows = []
    for number, line in enumerate(lines, 1):
        try:
            row = json.loads(line)
        except ValueError:
            if number == len(lines):
                break
            raise ValueError(f"{path}, line {number}: not a JSON row") from None
        if row.get("phase", PLAN) in phases:
            rows.append(row)
    return rows
