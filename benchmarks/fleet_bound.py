"""How robust could any plan be? Upper bounds for the fleet benchmark's start sets.

    python benchmarks/fleet_bound.py [--drones 16] [--sets 10] [--target 0.1]
                                     [--time-limit 120] [--all] [--json PATH]

For each seeded start set of the reach-avoid benchmark (benchmarks/fleet.py: map0,
groundstation.examples.reach_avoid_mission) and each drone, the MILP upper bound on the
continuous-time robustness of the drone's own task G[0,6] !(d in unsafe) & F[0,6] (d in goal)
over every trajectory of the planner's class within its limits and the workspace
(FleetPlanner.own_task_bound, groundstation.robustness_bound). The fleet's robustness is the
least of its conjuncts', so no plan of a start set can beat its lowest drone bound, whatever
the solver and whatever the other drones do.

The drones are bounded worst first (by their best initial-guess candidate); unless --all, a
set stops at the first drone whose bound is below --target (the set is then decided: no plan
reaches the target). Printed: per set, the drones bounded, the lowest bound and its drone,
and whether the target is within reach; JSON rows: {"bench", "M", "set", "drone", "bound",
"best", "status", "solve_s", "binaries"}.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from groundstation.examples import reach_avoid_mission
from groundstation.mission import mission_from_dict
from groundstation.planner import FleetPlanner


def worst_first(planner: FleetPlanner, seed: int) -> list[str]:
    """Drone ids ordered by the exact robustness of their best initial-guess candidate on
    their own task, lowest first (the likely tightest bounds)."""
    rng = np.random.default_rng(seed)
    params, scores = planner.params(), {}
    for j, d in enumerate(planner.mission.drones):
        P, V = planner.candidates(j, params[6 * j : 6 * j + 3], params[6 * j + 3 : 6 * j + 6], rng)
        scores[d.id] = float(planner.own_scores(d.id, planner.samples_of(P, V)).max())
    return sorted(scores, key=scores.get)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--drones", type=int, default=16)
    ap.add_argument("--sets", type=int, default=10)
    ap.add_argument("--target", type=float, default=0.1, help="robustness asked for, m (default 0.1)")
    ap.add_argument("--time-limit", type=float, default=120.0, help="per MILP, s (default 120)")
    ap.add_argument("--all", action="store_true", help="bound every drone, not only until one is below target")
    ap.add_argument("--json", help="write the rows here")
    args = ap.parse_args()

    rows, reachable = [], 0
    t_start = time.perf_counter()
    print(f"Upper bounds on each drone's own-task robustness (MILP), reach-avoid, {args.drones} drones")
    print(f"{'set':>4} {'bounded':>8} {'lowest':>8} {'drone':>6} {'solved':>7} {'MILP s':>7}  ρ >= {args.target:g} possible")
    for seed in range(args.sets):
        planner = FleetPlanner(mission_from_dict(reach_avoid_mission(args.drones, seed=seed)), mode="R",
                               solver="slp-blocks")
        lowest, lowest_id, solved, seconds, n = np.inf, "", True, 0.0, 0
        for drone in worst_first(planner, seed):
            b = planner.own_task_bound(drone, time_limit_s=args.time_limit)
            rows.append({"bench": "reach-avoid", "M": args.drones, "set": seed, "drone": drone, "bound": b.bound,
                         "best": b.best, "status": b.status, "solve_s": b.solve_s, "binaries": b.binaries})
            n, seconds, solved = n + 1, seconds + b.solve_s, solved and b.solved
            if b.bound < lowest:
                lowest, lowest_id = b.bound, drone
            if lowest < args.target and not args.all:
                break
        possible = lowest >= args.target
        reachable += possible
        print(f"{seed:>4} {n:>8} {lowest:>+8.4f} {lowest_id:>6} {'yes' if solved else 'no':>7} {seconds:>7.1f}  "
              f"{'not excluded' if possible else 'no'}", flush=True)
    print(f"start sets where ρ >= {args.target:g} is not excluded: {reachable} of {args.sets} "
          f"({time.perf_counter() - t_start:.0f} s)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
