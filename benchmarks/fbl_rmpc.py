"""Benchmark: the FBL-RMPC on its two example systems — constraints, feasibility, cost, decision time.

    python benchmarks/fbl_rmpc.py [--quick] [--runs 1000] [--baseline-runs 200] [--duration 2]
                                  [--workers N] [--json PATH]

Systems (``onboard/control/fbl/examples.py``): the 2-state running example and the
single-link flexible-joint manipulator, each with three estimator settings, a bounded
input disturbance and the true nonlinear plant (RK4 at the 1 kHz inner period). Per system:

* ``fbl-rmpc``: the controller choosing its estimator setting every period (``--runs`` seeded
  runs, each ``--duration`` s from a start drawn in 0.7 × the constraint box, the same starts
  for every controller of the system: those where each of them can start, so that J compares);
* ``fbl-rmpc[<setting>]``: the same with one setting fixed (``--baseline-runs``);
* ``fbl-mpc[certainty-equivalent]``: the same MPC designed as if estimates were exact and there
  were no disturbance (no tubes, no error in the input bounds), flown with the real errors
  (``--baseline-runs``): what the robust margins buy.

Estimation errors are drawn per period uniformly within the setting's bound, 30 % of the
components at the bound itself; the disturbance uniformly within its bound. Columns:
constraint violations (samples with the true z outside Z, plus inner steps with u outside U),
infeasible steps (periods after the first with no feasible QP), shifted steps (the solver
found none but the previous plan shifted met the constraints: applied, not infeasible),
J (mean per run of Σ (‖z − z*‖²_Q + r v²) h, over the starts every controller flew: the
first ``--baseline-runs``; ``J_all_runs`` in the JSON over all), energy (mean per run of
Σ π h of the settings whose estimates were used, J), decision time per period (ms, p50 and p99, this
process's runs; the first period of each run is a cold start), the share of periods per
setting, starts redrawn (outside some controller's feasible set), the largest |u|/u_max and
the largest distance of z from the box's centre over its half-width (1: on the bound).

JSON rows: {"system", "controller", "runs", "constraint_violations", "infeasible_steps",
"J", "decision_ms_p99"} (+ "J_all_runs", "energy_j", "decision_ms_p50", "shifted_steps", "state_violations",
"input_violations", "setting_share", "start_redraws", "max_input_use").
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # small matrices: threads only spin
# benchmarks/wire.py is named like the package: keep this folder off the path.
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]

import numpy as np  # noqa: E402

from onboard.control.fbl import FblRmpc, design  # noqa: E402
from onboard.control.fbl.design import FblConfig, certainty_equivalent  # noqa: E402
from onboard.control.fbl.examples import EXAMPLES  # noqa: E402
from onboard.control.fbl.simulate import FblRunStats, common_starts, merge_stats, run_closed_loop  # noqa: E402

CHUNK_RUNS = 50


def controllers_of(system: str) -> dict[str, tuple[FblRmpc, int | None, FblConfig | None]]:
    """name → (controller, fixed contract, the true errors where the design was told others)."""
    plant, cfg = EXAMPLES[system]()
    robust = FblRmpc(design(plant, cfg))
    out = {"fbl-rmpc": (robust, None, None)}
    for i, c in enumerate(cfg.contracts):
        out[f"fbl-rmpc[{c.name}]"] = (robust, i, None)
    out["fbl-mpc[certainty-equivalent]"] = (FblRmpc(design(plant, certainty_equivalent(cfg))), None, cfg)
    return out


def _chunk(system: str, controller: str, runs: int, duration_s: float, seed: int) -> FblRunStats:
    table = controllers_of(system)
    starts = common_starts([(ctl, fixed) for ctl, fixed, _ in table.values()], runs, seed)
    ctl, fixed, truth = table[controller]
    return run_closed_loop(ctl, starts, duration_s, seed, fixed_contract=fixed, truth=truth)


def _row(system: str, controller: str, st: FblRunStats, names: list[str], common: int) -> dict:
    return {"system": system, "controller": controller, "runs": st.runs,
            "constraint_violations": st.constraint_violations, "infeasible_steps": st.infeasible_steps,
            "J": round(float(st.J_runs[:common].mean()), 6), "J_all_runs": round(st.J, 6),
            "energy_j": round(float(st.energy_j), 4), "decision_ms_p99": round(float(np.percentile(st.decision_s, 99)) * 1e3, 3),
            "decision_ms_p50": round(float(np.percentile(st.decision_s, 50)) * 1e3, 3),
            "shifted_steps": st.shifted_steps, "state_violations": st.state_violations,
            "input_violations": st.input_violations,
            "setting_share": {n: round(float(s), 4) for n, s in zip(names, st.contract_share)},
            "start_redraws": st.start_redraws, "max_input_use": round(st.max_input_use, 4),
            "max_state_use": round(st.max_state_use, 4)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="50 runs of fbl-rmpc, 20 of each baseline")
    ap.add_argument("--runs", type=int, default=1000, help="seeded runs of fbl-rmpc per system")
    ap.add_argument("--baseline-runs", type=int, default=200, help="seeded runs of each baseline")
    ap.add_argument("--duration", type=float, default=2.0, help="seconds per run")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--json", help="write the rows here")
    args = ap.parse_args()
    runs, baseline_runs = (50, 20) if args.quick else (args.runs, args.baseline_runs)

    jobs = []  # (system, controller, runs, seed)
    for system, setup in EXAMPLES.items():
        names = [c.name for c in setup()[1].contracts]
        controllers = [("fbl-rmpc", runs)] + [(f"fbl-rmpc[{n}]", baseline_runs) for n in names] \
            + [("fbl-mpc[certainty-equivalent]", baseline_runs)]
        for controller, total in controllers:
            for start in range(0, total, CHUNK_RUNS):
                jobs.append((system, controller, min(CHUNK_RUNS, total - start), 1000 + start))
    t0 = time.time()
    with ProcessPoolExecutor(max_workers=max(1, args.workers)) as pool:
        futures = [pool.submit(_chunk, s, c, r, args.duration, seed) for s, c, r, seed in jobs]
        results = [f.result() for f in futures]
    wall = time.time() - t0

    grouped: dict[tuple[str, str], list[FblRunStats]] = {}
    for (system, controller, _, _), st in zip(jobs, results):
        grouped.setdefault((system, controller), []).append(st)
    rows = []
    print(f"FBL-RMPC: {len(jobs)} chunks of ≤ {CHUNK_RUNS} runs, {args.duration:g} s each, "
          f"{args.workers} workers, {wall:.0f} s")
    print(f"{'system':16s} {'controller':30s} {'runs':>5s} {'viol':>5s} {'infeas':>6s} {'shifted':>7s} "
          f"{'J':>8s} {'energy':>6s} {'p50 ms':>7s} {'p99 ms':>7s} {'redraw':>6s} {'|u|max':>6s} {'|z|max':>6s}  setting share")
    for (system, controller), parts in grouped.items():
        st = merge_stats(parts)
        names = [c.name for c in EXAMPLES[system]()[1].contracts]
        row = _row(system, controller, st, names, min(runs, baseline_runs))
        rows.append(row)
        share = " ".join(f"{n} {s:.2f}" for n, s in row["setting_share"].items())
        print(f"{system:16s} {controller:30s} {row['runs']:5d} {row['constraint_violations']:5d} "
              f"{row['infeasible_steps']:6d} {row['shifted_steps']:7d} {row['J']:8.4f} {row['energy_j']:6.3f} "
              f"{row['decision_ms_p50']:7.2f} "
              f"{row['decision_ms_p99']:7.2f} {row['start_redraws']:6d} {row['max_input_use']:6.3f} "
              f"{row['max_state_use']:6.3f}  {share}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
