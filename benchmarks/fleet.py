"""Benchmark: the Fly-by-Logic fleet planner (reach-avoid, multi-mission, scaling).

    python benchmarks/fleet.py [--quick] [--json PATH] [--time-limit S] [--max-drones M]
                               [--sets N] [--solvers slp-joint,slp-blocks,ipopt]
                               [--ipopt-max-drones M] [--bound-drones M] [--no-bounds]
                               [--varied N] [--varied-budget S]
                               [--benches reach-avoid,multi-mission,scaling,long,varied]

* reach-avoid (map0, method.md §3) for M = 1, 2, 4, 8, 16, both trajectory variants
  (free-velocity at map0's limits, stop-and-go at the dissertation's 1 m per segment:
  groundstation.examples.STOP_AND_GO_LIMITS), modes R and B, 10 seeded start sets where
  M >= 2 (groundstation.examples.reach_avoid_mission). Starts: for M <= 12 the map0 presets
  in a seeded order (labelled "ring": the ring generator's first twelve); for M = 16 two
  rows, "free" (seeded random free-space starts, some of which rule out ρ >= 0.1) and
  "ring" (the presets and seeded starts on a ring around the no-fly box: ρ >= 0.1 possible
  for every drone alone);
* multi-mission for M = 2, 4, 8 (modes R and B, free velocity);
* scaling: M = 32 and 64 in map0 scaled by c = (M/16)^(1/3) in every length (and in v_max,
  a_max, so the 6 s horizon stays as hard): 16 drones per map0 volume, same set proportions;
* long missions (groundstation.examples.long_mission: 100 m scale, pickup then dropoff):
  2 and 4 drones over 120 s (120 waypoints each), 2 drones over 240 s;
* varied: --varied N (default 40) generated missions (groundstation.examples.varied_mission:
  deliveries with holds and returns, patrols, deadlines, buildings; 2-8 drones, 20-120 s,
  10-100 m), each planned as ``logicflight plan`` does (solver "slp" and its fallback),
  in mode B, within --varied-budget seconds (default 30); success = satisfied within it, also
  reported over the missions whose fleet bound does not rule them out (computed only for
  those it fails).

The solvers of groundstation.planner run side by side on the same start sets: ``slp-joint``
(sequential LP on the exact robustness, one LP over the fleet), ``slp-blocks`` (the same
LPs a few drones at a time: groundstation.block_ascent; the planner's default ``slp``
runs slp-joint up to 4 drones and slp-blocks above) and ``ipopt`` (the smooth NLP; only up
to --ipopt-max-drones, default 4, and not on the long missions, because its build grows
with the number of atoms).
Success = the continuous-time lower bound of the exact robustness is > 0 (see
groundstation.planner). Each start is capped at --time-limit seconds (default 60); a
capped run counts as it ended. --sets N: start sets per case (default 10).

Reach-avoid rows with M >= --bound-drones (default 16) also give each plan's ρ over its
start set's bound: the least MILP upper bound of any drone's own task (groundstation.fleet_bound:
no plan of the set can do better), read from benchmarks/fleet_bounds.json, keyed by the
mission's content, or computed once (tens of seconds per set) and added there (--no-bounds:
skip; delete the file after changing the planner's constraints). A new bound skips the
MILPs of drones whose solo plan reaches 80 % of the lowest bound so far (rel_tol 0.2: the
true least bound is at least 0.8 × the one used, so the ratio errs low, never high).
--quick: reach-avoid M = 2 and 4 (2 start sets) and one 16-drone row of each mode (3
free-start sets, slp-blocks), free velocity, under 3 minutes on 2 cores with the bounds cached.
JSON rows: {"bench", "variant", "mode", "M", "starts", "solver", "workers", "runs",
"solve_s_median", "solve_s_p90", "success_rate", "rho_median", "rho_over_bound_median",
"rho_at_least_0.1_rate", "build_s_median", "min_separation_m"}; rho_over_bound_median is
null where there is no bound; the varied row has M null, "drones" (the range), "allowed" and
"success_rate_allowed".
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

# benchmarks/wire.py is named like the package: keep this folder off the path.
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]

import numpy as np  # noqa: E402

from groundstation.examples import long_mission, multi_mission, reach_avoid_mission, varied_mission  # noqa: E402
from groundstation.fleet_bound import cached_fleet_bound  # noqa: E402
from groundstation.mission import mission_from_dict  # noqa: E402
from groundstation.planner import FleetPlanner, plan_with_fallback  # noqa: E402

BOUNDS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "fleet_bounds.json")
BOUND_REL_TOL = 0.2  # a drone whose solo plan reaches 80 % of the lowest bound needs no MILP


def run_case(case: dict, time_limit: float, solver: str, bound_drones: float) -> dict:
    solve, build, rho, sep, over = [], [], [], [], []
    for doc in case["docs"]:
        planner = FleetPlanner(mission_from_dict(doc), mode=case["mode"], solver=solver, time_limit_s=time_limit)
        plan = planner.plan()
        build.append(planner.build_s)
        solve.append(plan.solve_s)
        rho.append(plan.rho)
        sep.append(min(d.min_separation for d in plan.drones))
        if case["bench"] == "reach-avoid" and case["M"] >= bound_drones:
            over.append(plan.rho / cached_fleet_bound(doc, BOUNDS, rel_tol=BOUND_REL_TOL)[0].bound)
    return {
        "bench": case["bench"], "variant": case["variant"], "mode": case["mode"], "M": case["M"],
        "starts": case["starts"], "solver": solver, "workers": 1, "runs": len(case["docs"]),
        "solve_s_median": float(np.median(solve)), "solve_s_p90": float(np.percentile(solve, 90)),
        "build_s_median": float(np.median(build)), "success_rate": float(np.mean(np.array(rho) > 0)),
        "rho_median": float(np.median(rho)), "min_separation_m": float(np.min(sep)),
        "rho_over_bound_median": float(np.median(over)) if over else None,
        "rho_over_bound_at_least_0.8_rate": float(np.mean(np.array(over) >= 0.8)) if over else None,
        "rho_at_least_0.1_rate": float(np.mean(np.array(rho) >= 0.1)),
    }


def cases(quick: bool, max_drones: int, n_sets: int):
    """The benchmark's cases: dicts of bench, variant, mode, M, starts, docs (mission documents)
    and solvers (None: every solver asked for)."""
    def case(bench, variant, mode, M, starts, docs, solvers=None):
        return {"bench": bench, "variant": variant, "mode": mode, "M": M, "starts": starts, "docs": docs,
                "solvers": solvers}

    if quick:
        for M in (2, 4):
            docs = [reach_avoid_mission(M, seed=s) for s in range(2)]
            for mode in ("R", "B"):
                yield case("reach-avoid", "free-velocity", mode, M, "ring", docs)
        if max_drones >= 16:
            docs = [reach_avoid_mission(16, seed=s) for s in range(3)]
            for mode in ("R", "B"):
                yield case("reach-avoid", "free-velocity", mode, 16, "free", docs, ["slp-blocks"])
        return
    for M in (m for m in (1, 2, 4, 8, 16) if m <= max_drones):
        for variant in ("free-velocity", "stop-and-go"):
            for starts in (("free", "ring") if M > 12 else ("ring",)):
                docs = [reach_avoid_mission(M, seed=s, trajectory=variant, starts=starts)
                        for s in range(1 if M == 1 else n_sets)]
                for mode in ("R", "B"):
                    yield case("reach-avoid", variant, mode, M, starts, docs)
    for M in (m for m in (2, 4, 8) if m <= max_drones):
        for mode in ("R", "B"):
            yield case("multi-mission", "free-velocity", mode, M, "fixed", [multi_mission(M)])
    for M in (m for m in (32, 64) if m <= max_drones):
        doc = reach_avoid_mission(M, seed=0, scale=(M / 16) ** (1 / 3))
        yield case("scaling", "free-velocity", "B", M, "free", [doc])
    for M, horizon in ((2, 120.0), (4, 120.0), (2, 240.0)):
        if M <= max_drones:
            for mode in ("R", "B"):
                yield case(f"long {horizon:g}s", "free-velocity", mode, M, "fixed", [long_mission(M, horizon)])


def run_varied(n_missions: int, time_budget: float) -> dict:
    """The generated missions (groundstation.examples.varied_mission, seeds 0..n-1), each
    planned as ``logicflight plan`` does (solver "slp" with the fallback to the other
    sequential LP), in mode B (stop at the first verified plan) within ``time_budget`` seconds; a mission it fails counts
    against it unless its fleet bound (the least own-task MILP bound) is <= 0."""
    solve, rho, allowed, fleet = [], [], [], []
    for seed in range(n_missions):
        doc = varied_mission(seed)
        t0 = time.perf_counter()
        _, plan = plan_with_fallback(mission_from_dict(doc), mode="B", time_budget_s=time_budget)
        solve.append(time.perf_counter() - t0)
        rho.append(plan.rho)
        fleet.append(len(doc["drones"]))
        allowed.append(plan.rho > 0 or cached_fleet_bound(doc, BOUNDS, rel_tol=BOUND_REL_TOL)[0].bound > 0)
        if plan.rho <= 0:
            print(f"    varied-{seed}: not satisfied (ρ {plan.rho:+.3f}, {solve[-1]:.1f} s; "
                  f"{'its bound allows it' if allowed[-1] else 'its bound rules it out'})", flush=True)
    ok = (np.array(rho) > 0) & (np.array(solve) <= time_budget)
    allowed = np.array(allowed)
    return {
        "bench": "varied", "variant": "free-velocity", "mode": "B", "M": None,
        "drones": f"{min(fleet)}-{max(fleet)}", "starts": "base", "solver": "slp+fallback", "workers": 1,
        "runs": n_missions, "solve_s_median": float(np.median(solve)), "solve_s_p90": float(np.percentile(solve, 90)),
        "build_s_median": float("nan"), "success_rate": float(np.mean(ok)),
        "success_rate_allowed": float(ok[allowed].mean()) if allowed.any() else None,
        "allowed": int(allowed.sum()), "rho_median": float(np.median(rho)), "min_separation_m": float("nan"),
        "rho_over_bound_median": None, "rho_over_bound_at_least_0.8_rate": None,
        "rho_at_least_0.1_rate": float(np.mean(np.array(rho) >= 0.1)),
    }


HEADER = (f"{'bench':>13} {'variant':>13} {'mode':>4} {'M':>3} {'starts':>6} {'solver':>10} {'runs':>4} "
          f"{'solve med':>10} {'solve p90':>10} {'build':>9} {'success':>7} {'ρ med':>8} {'ρ/bound':>7} "
          f"{'≥0.8 bd':>7} {'ρ≥0.1':>6} {'min sep':>8}")


def print_row(r: dict) -> None:
    def share(x):
        return "—" if x is None else f"{x:.0%}"

    over = "—" if r["rho_over_bound_median"] is None else f"{r['rho_over_bound_median']:.2f}"
    M = r["M"] if r["M"] is not None else r["drones"]
    print(f"{r['bench']:>13} {r['variant']:>13} {r['mode']:>4} {M:>3} {r['starts']:>6} {r['solver']:>10} "
          f"{r['runs']:>4} {r['solve_s_median']:>9.2f}s {r['solve_s_p90']:>9.2f}s {r['build_s_median']:>8.2f}s "
          f"{r['success_rate']:>7.0%} {r['rho_median']:>+8.3f} {over:>7} "
          f"{share(r['rho_over_bound_at_least_0.8_rate']):>7} {r['rho_at_least_0.1_rate']:>6.0%} "
          f"{r['min_separation_m']:>8.3f}", flush=True)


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
    ap.add_argument("--varied", type=int, default=40, help="generated missions in the varied bench")
    ap.add_argument("--varied-budget", type=float, default=30.0, help="seconds per generated mission")
    ap.add_argument("--benches", default="reach-avoid,multi-mission,scaling,long,varied",
                    help="comma-separated: which benchmarks to run")
    ap.add_argument("--bound-drones", type=int, default=16,
                    help="ρ over the start set's MILP bound for reach-avoid fleets of at least this many drones")
    ap.add_argument("--no-bounds", action="store_true", help="no ρ over the start set's MILP bound")
    args = ap.parse_args()
    solvers = [x.strip() for x in args.solvers.split(",") if x.strip()]
    print(f"Fleet planner — {os.cpu_count()} CPUs, each start capped at {args.time_limit:g} s")
    print(HEADER)
    t0, rows = time.perf_counter(), []
    benches = {x.strip() for x in args.benches.split(",")}
    for case in cases(args.quick, args.max_drones, args.sets):
        if case["bench"].split()[0] not in benches:
            continue
        for solver in case["solvers"] or solvers:
            if solver == "ipopt" and (case["M"] > args.ipopt_max_drones or case["bench"].startswith("long")):
                continue
            rows.append(run_case(case, args.time_limit, solver, math.inf if args.no_bounds else args.bound_drones))
            print_row(rows[-1])
    if "varied" in benches and not args.quick:
        rows.append(run_varied(args.varied, args.varied_budget))
        print_row(rows[-1])
        allowed_rate = rows[-1]["success_rate_allowed"]
        print(f"varied missions: {rows[-1]['success_rate']:.0%} satisfied within {args.varied_budget:g} s; "
              f"{'—' if allowed_rate is None else f'{allowed_rate:.0%}'} of the {rows[-1]['allowed']} "
              "whose bounds allow it")
    print(f"total wall time {time.perf_counter() - t0:.1f} s")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
