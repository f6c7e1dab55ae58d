"""How robust could any plan be? Upper bounds for the fleet benchmark's start sets.

    python benchmarks/fleet_bound.py [--drones 16] [--sets 10] [--starts free|ring]
                                     [--trajectory free-velocity|stop-and-go]
                                     [--target 0.1] [--time-limit 120] [--rel-tol 0.2]
                                     [--json PATH]

For each seeded start set of the reach-avoid benchmark (benchmarks/fleet.py: map0,
groundstation.examples.reach_avoid_mission), the least MILP upper bound of any drone's own
task G[0,6] !(d in unsafe) & F[0,6] (d in goal) over every trajectory of the planner's class
within its limits and the workspace, in continuous time (groundstation.fleet_bound: the
drones are first planned alone; MILPs run only for those whose solo plan does not already
reach 1 - rel_tol of the lowest bound so far, so the set's least own-task bound is at
least 1 - rel_tol times the one printed). The fleet's robustness is the least of its
conjuncts', so no plan of a start set can beat it, whatever the solver and whatever the
other drones do. The bounds are read from and added to benchmarks/fleet_bounds.json (the
cache the fleet benchmark reads).

Printed: per set, the bound, its drone, the MILPs run, whether each ended, the seconds, and
whether ρ >= --target is possible; JSON rows: {"bench", "M", "starts", "trajectory", "set",
"bound", "drone", "solved", "milps", "seconds", "cached"}.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

# benchmarks/wire.py is named like the package: keep this folder off the path.
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]

from groundstation.examples import reach_avoid_mission  # noqa: E402
from groundstation.fleet_bound import cached_fleet_bound  # noqa: E402

BOUNDS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "fleet_bounds.json")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--drones", type=int, default=16)
    ap.add_argument("--sets", type=int, default=10)
    ap.add_argument("--starts", choices=("free", "ring"), default="free")
    ap.add_argument("--trajectory", choices=("free-velocity", "stop-and-go"), default="free-velocity")
    ap.add_argument("--target", type=float, default=0.1, help="robustness asked for, m (default 0.1)")
    ap.add_argument("--time-limit", type=float, default=120.0, help="per MILP, s (default 120)")
    ap.add_argument("--rel-tol", type=float, default=0.2,
                    help="skip the MILP of a drone whose solo plan reaches 1 - this of the lowest bound (default 0.2)")
    ap.add_argument("--json", help="write the rows here")
    args = ap.parse_args()

    rows, reachable = [], 0
    t_start = time.perf_counter()
    print(f"Least own-task robustness bound (MILP) per start set: reach-avoid, {args.drones} drones, "
          f"{args.starts} starts, {args.trajectory}")
    print(f"{'set':>4} {'bound':>8} {'drone':>6} {'MILPs':>6} {'ended':>6} {'s':>7}  ρ >= {args.target:g} possible")
    for seed in range(args.sets):
        doc = reach_avoid_mission(args.drones, seed=seed, starts=args.starts, trajectory=args.trajectory)
        b, cached = cached_fleet_bound(doc, BOUNDS, time_limit_s=args.time_limit, rel_tol=args.rel_tol)
        rows.append({"bench": "reach-avoid", "M": args.drones, "starts": args.starts, "trajectory": args.trajectory,
                     "set": seed, "bound": b.bound, "drone": b.drone, "solved": b.solved, "milps": b.milps,
                     "seconds": b.seconds, "cached": cached})
        possible = b.bound >= args.target
        reachable += possible
        print(f"{seed:>4} {b.bound:>+8.4f} {b.drone:>6} {b.milps:>6} {'yes' if b.solved else 'no':>6} "
              f"{b.seconds:>7.1f}  {'not excluded' if possible else 'no'}{' (cached)' if cached else ''}", flush=True)
    print(f"start sets where ρ >= {args.target:g} is not excluded: {reachable} of {args.sets} "
          f"({time.perf_counter() - t_start:.0f} s)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
