"""Benchmark: the Fly-by-Logic fleet planner (reach-avoid, multi-mission, scaling).

    python benchmarks/fleet.py [--quick] [--json PATH] [--time-limit S] [--max-drones M]
                               [--sets N] [--solvers slp-joint,slp-blocks,ipopt]
                               [--ipopt-max-drones M]
                               [--benches reach-avoid,multi-mission,scaling,long]

* reach-avoid (map0, method.md §3) for M = 1, 2, 4, 8, 16, both trajectory variants, modes R
  and B, 10 seeded start sets where M >= 2 (groundstation.examples.reach_avoid_mission:
  the fixed MAP0_STARTS for M <= 12, seeded random free-space starts above);
* multi-mission for M = 2, 4, 8 (modes R and B, free velocity);
* scaling: M = 32 and 64 in map0 scaled by c = (M/16)^(1/3) in every length (and in v_max,
  a_max, so the 6 s horizon stays as hard): 16 drones per map0 volume, same set proportions;
* long missions (groundstation.examples.long_mission: 100 m scale, pickup then dropoff):
  2 and 4 drones over 120 s (120 waypoints each), 2 drones over 240 s.

The solvers of groundstation.planner run side by side on the same start sets: ``slp-joint``
(sequential LP on the exact robustness, one LP over the fleet), ``slp-blocks`` (the same
LPs a few drones at a time: groundstation.block_ascent; the planner's default ``slp``
runs slp-joint up to 4 drones and slp-blocks above) and ``ipopt`` (the smooth NLP; only up
to --ipopt-max-drones, default 4, and not on the long missions, because its build grows
with the number of atoms).
Success = the continuous-time lower bound of the exact robustness is > 0 (see
groundstation.planner). Each start is capped at --time-limit seconds (default 60); a
capped run counts as it ended. --sets N: start sets per case (default 10). --quick:
reach-avoid M = 1, 2, 4 with 2 start sets (under 90 s on 2 cores).
JSON rows: {"bench", "variant", "mode", "M", "solver", "solve_s_median", "success_rate",
"rho_median", "rho_at_least_0.1_rate", ...}.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from groundstation.examples import long_mission, multi_mission, reach_avoid_mission
from groundstation.mission import mission_from_dict
from groundstation.planner import FleetPlanner


def run_case(bench: str, variant: str, mode: str, M: int, docs: list[dict], time_limit: float,
             solver: str) -> dict:
    solve, build, rho, sep = [], [], [], []
    for doc in docs:
        mission = mission_from_dict(doc)
        planner = FleetPlanner(mission, mode=mode, solver=solver, time_limit_s=time_limit)
        plan = planner.plan()
        build.append(planner.build_s)
        solve.append(plan.solve_s)
        rho.append(plan.rho)
        sep.append(min(d.min_separation for d in plan.drones))
    return {
        "bench": bench, "variant": variant, "mode": mode, "M": M, "solver": solver, "runs": len(docs),
        "solve_s_median": float(np.median(solve)), "solve_s_p90": float(np.percentile(solve, 90)),
        "build_s_median": float(np.median(build)), "success_rate": float(np.mean(np.array(rho) > 0)),
        "rho_median": float(np.median(rho)), "min_separation_m": float(np.min(sep)),
        "rho_at_least_0.1_rate": float(np.mean(np.array(rho) >= 0.1)),  # the 16-drone R target's measure
    }


def cases(quick: bool, max_drones: int, n_sets: int):
    if quick:
        sizes, n_sets, multi, scaling = [1, 2, 4], 2, [], []
    else:
        sizes, multi, scaling = [1, 2, 4, 8, 16], [2, 4, 8], [32, 64]
    for M in (m for m in sizes if m <= max_drones):
        for variant in ("free-velocity", "stop-and-go"):
            docs = [reach_avoid_mission(M, seed=s, trajectory=variant) for s in range(1 if M == 1 else n_sets)]
            for mode in ("R", "B"):
                yield "reach-avoid", variant, mode, M, docs
    for M in (m for m in multi if m <= max_drones):
        for mode in ("R", "B"):
            yield "multi-mission", "free-velocity", mode, M, [multi_mission(M)]
    for M in (m for m in scaling if m <= max_drones):
        doc = reach_avoid_mission(M, seed=0, scale=(M / 16) ** (1 / 3))
        yield "scaling", "free-velocity", "B", M, [doc]
    for M, horizon in ([] if quick else [(2, 120.0), (4, 120.0), (2, 240.0)]):
        if M <= max_drones:
            for mode in ("R", "B"):
                yield f"long {horizon:g}s", "free-velocity", mode, M, [long_mission(M, horizon)]


def print_row(r: dict) -> None:
    print(f"{r['bench']:>13} {r['variant']:>13} {r['mode']:>4} {r['M']:>3} {r['solver']:>10} {r['runs']:>4} "
          f"{r['solve_s_median']:>9.2f}s {r['solve_s_p90']:>9.2f}s {r['build_s_median']:>8.2f}s "
          f"{r['success_rate']:>7.0%} {r['rho_median']:>+8.3f} {r['min_separation_m']:>8.3f}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", help="write the rows as JSON here")
    ap.add_argument("--time-limit", type=float, default=60.0, help="seconds per start of a solver")
    ap.add_argument("--max-drones", type=int, default=64, help="skip cases with more drones")
    ap.add_argument("--sets", type=int, default=10, help="start sets per case with M >= 2")
    ap.add_argument("--solvers", default="slp-joint,slp-blocks,ipopt",
                    help="comma-separated: slp-joint, slp-blocks, ipopt (slp: whichever the planner picks)")
    ap.add_argument("--ipopt-max-drones", type=int, default=4, help="run ipopt only up to this fleet size")
    ap.add_argument("--benches", default="reach-avoid,multi-mission,scaling,long",
                    help="comma-separated: which benchmarks to run")
    args = ap.parse_args()
    solvers = [x.strip() for x in args.solvers.split(",") if x.strip()]
    print(f"Fleet planner — {os.cpu_count()} CPUs, each start capped at {args.time_limit:g} s")
    print(f"{'bench':>13} {'variant':>13} {'mode':>4} {'M':>3} {'solver':>10} {'runs':>4} {'solve med':>10} "
          f"{'solve p90':>10} {'build':>9} {'success':>7} {'ρ med':>8} {'min sep':>8}")
    t0, rows = time.perf_counter(), []
    benches = {x.strip() for x in args.benches.split(",")}
    for bench, variant, mode, M, docs in cases(args.quick, args.max_drones, args.sets):
        if bench.split()[0] not in benches:
            continue
        for solver in solvers:
            if solver == "ipopt" and (M > args.ipopt_max_drones or bench.startswith("long")):
                continue
            rows.append(run_case(bench, variant, mode, M, docs, args.time_limit, solver))
            print_row(rows[-1])
    print(f"total wall time {time.perf_counter() - t0:.1f} s")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
