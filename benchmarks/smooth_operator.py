"""Benchmark: the Smooth Operator on dissertation Example 4, beside the published Table 3.1.

For each horizon N and mode (R, B) the solver is built once (build time reported apart),
then solved from 20 seeded random initial states x0 in [-2.5,-1.5]×[-2.5,2.5]. Success
means exact robustness ρ > 0 of the trajectory the inputs produce (the optimum is 0.25).

    python benchmarks/smooth_operator.py [--quick] [--json PATH]

``--quick``: N = 20 and 200, 5 initial states. The JSON is a list of rows
``{"mode", "N", "solve_s_median", "solve_s_p90", "success_rate", "rho_median", ...}``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np

from groundstation.examples import REACH_AVOID_OPTIMUM, example4, example4_initial_states
from groundstation.smooth_operator import SmoothOperator

# Dissertation Table 3.1 (MATLAB fmincon, i5 3.2 GHz): mean solve seconds, 100 runs.
PUBLISHED = {
    "B": {20: 0.31, 30: 0.33, 40: 0.60, 50: 0.74, 100: 1.21, 200: 4.19},
    "R": {20: 3.30, 30: 5.85, 40: 12.36, 50: 30.05, 100: 69.70, 200: 126.11},
}
SEED = 2019


def run(horizons: list[int], n_x0: int) -> list[dict]:
    rows = []
    x0s = example4_initial_states(n_x0, seed=SEED)
    for N in horizons:
        for mode in ("R", "B"):
            spec, system = example4(N)
            solver = SmoothOperator(spec, system, N, mode=mode)
            results = [solver.solve(x0, seed=i) for i, x0 in enumerate(x0s)]
            solve = np.array([r.solve_s for r in results])
            rho = np.array([r.rho for r in results])
            rows.append({
                "mode": mode, "N": N, "runs": len(results),
                "solve_s_median": float(np.median(solve)),
                "solve_s_p90": float(np.percentile(solve, 90)),
                "build_s": solver.build_s,
                "success_rate": float(np.mean(rho > 0)),
                "rho_median": float(np.median(rho)),
                "rho_ge_0.24_rate": float(np.mean(rho >= 0.24)),
                "iterations_median": float(np.median([r.iterations for r in results])),
                "starts_mean": float(np.mean([r.starts for r in results])),
                "published_mean_s": PUBLISHED[mode].get(N),
            })
    return rows


def print_table(rows: list[dict]) -> None:
    head = (f"{'mode':>4} {'N':>4} {'solve med':>10} {'solve p90':>10} {'build':>8} {'success':>8} "
            f"{'ρ med':>7} {'ρ≥.24':>6} {'iters':>6} {'starts':>6} {'Table 3.1':>10}")
    print(head)
    print("-" * len(head))
    for r in rows:
        pub = f"{r['published_mean_s']:.2f} s" if r["published_mean_s"] is not None else "-"
        print(f"{r['mode']:>4} {r['N']:>4} {r['solve_s_median'] * 1e3:>8.1f}ms {r['solve_s_p90'] * 1e3:>8.1f}ms "
              f"{r['build_s']:>7.2f}s {r['success_rate']:>8.0%} {r['rho_median']:>7.3f} "
              f"{r['rho_ge_0.24_rate']:>6.0%} {r['iterations_median']:>6.0f} {r['starts_mean']:>6.2f} {pub:>10}")
    print(f"optimum ρ* = {REACH_AVOID_OPTIMUM}; Table 3.1 = dissertation, MATLAB fmincon, mean of 100 runs, "
          "another machine (reference, not a ratio)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="N = 20 and 200, 5 initial states")
    ap.add_argument("--json", help="write the rows as JSON here")
    args = ap.parse_args()
    horizons = [20, 200] if args.quick else [20, 30, 40, 50, 100, 200]
    n_x0 = 5 if args.quick else 20
    t0 = time.perf_counter()
    rows = run(horizons, n_x0)
    print(f"Smooth Operator, Example 4 — {n_x0} initial states (seed {SEED}), "
          f"{os.cpu_count()} CPUs, {platform.processor() or platform.machine()}")
    print_table(rows)
    print(f"total wall time {time.perf_counter() - t0:.1f} s")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
