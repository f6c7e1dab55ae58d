"""How robust could any plan of a fleet mission be? The least of its drones' own-task bounds.

A fleet's robustness is the least of its conjuncts', so no plan beats the lowest upper bound
of any drone's own task (:meth:`FleetPlanner.own_task_bound`, a MILP of seconds to minutes).
Only the lowest one matters, so each drone is first planned alone (the planner's sequential
LPs, a fraction of a second): the sampled robustness its solo plan reaches is a lower bound
on its own bound (the plan is a point of the MILP, whose value there is at least that). The
MILPs then run lowest first; a drone whose solo plan already reaches the lowest bound so far
needs none, and the others stop as soon as they find a point that reaches it. Any drone's
own bound is an upper bound of the fleet's robustness, so skipping drones can only loosen
the result: with ``rel_tol`` a drone whose solo plan comes within that fraction of the
lowest bound so far is skipped too, and the least own-task bound is then at least
(1 - rel_tol) times the result (small fleets whose drones all reach about the same value
would otherwise need a MILP each).
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from groundstation.mission import mission_from_dict
from groundstation.planner import FleetPlanner


@dataclass
class FleetBound:
    """Result of :func:`fleet_bound` (metres).

    Attributes:
        bound: no plan of the mission has a continuous-time robustness above this.
        drone: the drone whose own task gives it.
        solved: every MILP that decided it ended optimal or at its target (else a time
            limit cut one short: ``bound`` is still an upper bound, from its dual bound).
        milps: MILPs run.
        solo_rho: per drone id, the sampled robustness of its own task that its solo plan
            reaches (a lower bound on its own bound).
        seconds: wall time.
        rel_tol: the least own-task bound is at least (1 - rel_tol) × ``bound``.
    """

    bound: float
    drone: str
    solved: bool
    milps: int
    solo_rho: dict[str, float] = field(default_factory=dict)
    seconds: float = 0.0
    rel_tol: float = 0.0


def solo_planners(doc: dict) -> dict[str, FleetPlanner]:
    """Per drone id, a planner (mode R) of the mission with that drone alone and its own task
    (the conjuncts of the spec that mention it alone) as the spec. Raises ValueError naming
    a drone without a task of its own."""
    fleet = FleetPlanner(mission_from_dict(doc), mode="R", solver="slp-blocks")
    planners = {}
    for d in doc["drones"]:
        own = fleet.own_specs[d["id"]]
        if own is None:
            raise ValueError(f"drone {d['id']!r} has no task of its own in the spec: no own-task bound")
        solo = dict(doc, drones=[d], spec=str(own.formula), name=f"{doc.get('name', 'mission')}-{d['id']}")
        planners[d["id"]] = FleetPlanner(mission_from_dict(solo), mode="R",
                                         target_rho=1e3)  # out of reach: every start is tried
    return planners


def fleet_bound(doc: dict, *, time_limit_s: float = 120.0, rel_tol: float = 0.1) -> FleetBound:
    """An upper bound on the robustness of any plan of the mission document ``doc``: the
    least own-task bound of its drones, or a bound that it is at least (1 - ``rel_tol``)
    times (see the module docstring); each MILP is capped at ``time_limit_s``."""
    t0 = time.perf_counter()
    planners = solo_planners(doc)
    solo = {name: float(p.plan().rho_sampled) for name, p in planners.items()}
    lowest, drone, solved, milps = math.inf, "", True, 0
    for name in sorted(solo, key=solo.get):
        if solo[name] >= (1 - rel_tol) * lowest:
            break  # this drone and the rest reach (about) the lowest bound alone
        b = planners[name].own_task_bound(name, time_limit_s=time_limit_s,
                                          stop_at=None if math.isinf(lowest) else lowest)
        milps += 1
        if b.status not in ("Optimal", "Target for objective reached"):
            solved = False
        if b.bound < lowest:
            lowest, drone = b.bound, name
    return FleetBound(bound=lowest, drone=drone, solved=solved, milps=milps, solo_rho=solo,
                      seconds=time.perf_counter() - t0, rel_tol=rel_tol)


def mission_key(doc: dict) -> str:
    """A key of the mission document's content (sha256 of its canonical JSON, 16 hex digits)."""
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:16]


def cached_fleet_bound(doc: dict, cache: str | Path, *, time_limit_s: float = 120.0,
                       rel_tol: float = 0.1) -> tuple[FleetBound, bool]:
    """:func:`fleet_bound` of ``doc``, read from the JSON file ``cache`` (keyed by
    :func:`mission_key`) when it holds it, else computed and added there. Returns the bound
    and whether it came from the cache. Only bounds whose MILPs all ended are kept."""
    path = Path(cache)
    table = json.loads(path.read_text()) if path.exists() else {}
    key = mission_key(doc)
    if key in table:
        row = table[key]
        return FleetBound(bound=row["bound"], drone=row["drone"], solved=row["solved"], milps=row["milps"],
                          solo_rho=row["solo_rho"], seconds=row["seconds"], rel_tol=row.get("rel_tol", 0.0)), True
    result = fleet_bound(doc, time_limit_s=time_limit_s, rel_tol=rel_tol)
    if result.solved:
        table[key] = {"mission": doc.get("name", ""), **asdict(result)}
        path.write_text(json.dumps(table, indent=1, sort_keys=True) + "\n")
    return result, False
