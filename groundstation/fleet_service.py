"""The ground-station service: publish a plan to the fleet and watch it fly.

``plans_to_wire`` turns a plan document (groundstation.plan_file) into one signed-to-be
``wire.Plan`` per drone with a common t0; ``fleet_table`` renders what the ground station
knows of every drone: link (liveliness), mode, position error against the plan, margin
left in the tube, contract, deadline misses, failsafe, and whether it confirmed the plan
version it was sent.
"""

from __future__ import annotations

import time

import numpy as np
from rich.table import Table

from wire.links import GroundLink
from wire.messages import Plan


def plans_to_wire(doc: dict, fleet: str, t0: float, version: int, expiry_margin_s: float = 60.0,
                  not_before: float | None = None) -> list[Plan]:
    """One wire Plan per drone of a validated plan document, all starting at UNIX time t0,
    valid from ``not_before`` (default: now) until the plan's end and ``expiry_margin_s``."""
    not_before = time.time() if not_before is None else not_before
    out = []
    for d in doc["drones"]:
        ref, wp = d["reference"], d["waypoints"]
        out.append(Plan(
            fleet=fleet, vehicle=d["id"], plan_id=f"{doc['mission']}@{int(t0)}", version=version, t0=t0,
            sample_period_s=float(doc["sample_period_s"]), t_s=ref["t_s"], p_m=ref["p_m"],
            v_mps=ref["v_mps"], a_mps2=ref["a_mps2"], tube_m=d["tube_m"], waypoints_t_s=wp["t_s"],
            waypoints_p_m=wp["p_m"], rho=float(doc["robustness"]["rho"]),
            expires=t0 + float(doc["horizon_s"]) + expiry_margin_s, not_before=not_before,
        ))
    return out


def _reference_at(plan: Plan, t: float) -> np.ndarray:
    """Planned position at UNIX time t (held at the ends)."""
    s = np.clip(t - plan.t0, plan.t_s[0], plan.t_s[-1])
    return np.array([np.interp(s, plan.t_s, plan.p_m[:, i]) for i in range(3)])


def fleet_table(link: GroundLink, plans: dict[str, Plan], now: float | None = None) -> Table:
    """A table of every drone the ground station planned for or hears from."""
    now = time.time() if now is None else now
    table = Table(title=f"fleet {link.fleet} — {time.strftime('%H:%M:%S', time.localtime(now))}")
    for col in ("drone", "link", "mode", "error m", "tube left m", "contract", "misses", "failsafe", "plan"):
        table.add_column(col, justify="right")
    vehicles = sorted(set(plans) | {v for v, _ in link.latest} | link.alive)
    if link.unknown_drones:
        table.caption = f"{link.unknown_drones} unknown drone(s) ignored (no key for them)"
    for v in vehicles:
        state, health = link.latest.get((v, "state")), link.latest.get((v, "health"))
        contract = link.latest.get((v, "contract"))
        error = tube_left = "-"
        if state is not None and v in plans:
            e = np.abs(state.p_est_m - _reference_at(plans[v], state.t)).max()
            idx = int(np.clip(np.searchsorted(plans[v].t_s, state.t - plans[v].t0), 0, plans[v].t_s.size - 1))
            error, tube_left = f"{e:.3f}", f"{plans[v].tube_m[idx] - e:+.3f}"
        sent = plans[v].version if v in plans else 0
        confirmed = link.confirmed_version(v)
        plan_col = "-" if not sent else ("ok" if confirmed >= sent else "NOT CONFIRMED")
        table.add_row(
            v, "up" if v in link.alive else "DOWN", state.mode if state else "-", error, tube_left,
            f"{contract.setting} {contract.delay_s * 1e3:.0f} ms" if contract else "-",
            str(health.deadline_misses) if health else "-", health.failsafe if health else "-", plan_col,
        )
    return table


def replan_from_states(planner, current, link: GroundLink, plans: dict[str, Plan], now: float,
                       lead_s: float = 1.0):
    """Shrinking-horizon replan from what the drones report.

    The next waypoint at least ``lead_s`` ahead is pinned to where each drone will be if it
    keeps its present deviation from the plan (its State's estimated position minus the
    planned position now, added to the planned waypoint); drones without a State keep the
    plan. Returns the new FleetPlan (``current``: the FleetPlan or its trajectories being
    flown, in the mission's drone order) or raises ValueError when it is too late.
    """
    m = planner.mission
    t0 = next(iter(plans.values())).t0
    j = int(np.ceil((now - t0 + lead_s) / m.period - 1e-9))
    if j < 1 or j >= m.n_waypoints:
        raise ValueError(f"no waypoint left to replan from (t = {now - t0:.1f} s of {m.horizon:g} s)")
    trajectories = ([d.trajectory for d in current.drones] if hasattr(current, "drones") else list(current))
    positions, velocities = [], []
    for d, tr in zip(m.drones, trajectories):
        p_j, v_j = tr.waypoints[j].copy(), tr.velocities[j].copy()
        state = link.latest.get((d.id, "state"))
        if state is not None and d.id in plans:
            p_j += state.p_est_m - _reference_at(plans[d.id], state.t)
        positions.append(p_j)
        velocities.append(v_j)
    return planner.replan(current, j * m.period, np.array(positions), np.array(velocities))
