"""Benchmark: the FBL-RMPC on its two example systems and on the quadrotor — constraints,
feasibility, cost, decision time.

    python benchmarks/fbl_rmpc.py [--quick] [--runs 1000] [--baseline-runs 200] [--duration 2]
                                  [--workers N] [--rigid-runs 200] [--quadrotor emulator,px4] [--flights 3]
                                  [--json PATH]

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

The quadrotor in process (``--rigid-runs`` seeded runs per controller, in the examples' pool):
the emulator's rigid body, rotors and PX4-like cascade at 200 Hz (:class:`sitl.closed_loop.RigidBodyPlant`,
the SITL default's steady 0.2 m/s wind and σ 0.1 m/s gusts) flying one lap of the hourglass
reference (14 s, tube 0.25 m narrowing to 0.075 m, just above the controllers' need), estimates
drawn within the contracts; ``fbl-rmpc`` through its law at 100 Hz with the model identified
through it (``sitl/models/emulator-fbl.json``), RAMPC with acceleration setpoints into the
cascade and its own (``emulator.json``); the same seeds for both. Violations count the runs that
left the tube at a frame, infeasible the fallback periods, J as below, decision time in this
process, unloaded.

The quadrotor in SITL (``--quadrotor``, after the examples; none with ``--quadrotor ""``): flights
of the built-in mission (``reach-avoid-2``, 2 drones, :func:`sitl.harness.fly_mission`, every
process on this machine) by ``fbl-rmpc`` (attitude and thrust setpoints through the
thrust-attitude law, :mod:`onboard.control.fbl.quadrotor`) and by the acceleration-level
RAMPC, on one plan per autopilot (planned once with the larger of the two controllers' tube
floors, so that both fly the same reference), ``--flights`` seeds each (the vehicles'
disturbances; the same seeds for both controllers). On the emulator the drones fly on their
VO; on PX4 SIH on the autopilot's position (a VO plan on PX4 cannot leave the tube either
controller needs, docs/sitl.md). Columns: runs = drone-flights, violations = drone-flights
whose true position left the plan's tube at some 20 Hz sample, infeasible = control periods
on the fallback (no admissible setting or no feasible QP), J = mean per drone-flight of
Σ ‖p − p_ref‖² Δt (m²·s, the true position at 20 Hz), decision p50/p99 (ms, the onboard
services' whole decision per period), the largest tube excess (m, ≤ 0 inside), the largest
tracking error, the share of satisfied flights and the periods whose law had to limit its
thrust or tilt.

JSON rows: {"system", "controller", "runs", "constraint_violations", "infeasible_steps",
"J", "decision_ms_p99"} (+ "J_all_runs", "energy_j", "decision_ms_p50", "shifted_steps", "state_violations",
"input_violations", "setting_share", "start_redraws", "max_input_use"; the quadrotor's
+ "decision_ms_p50", "tube_excess_m_max", "max_tracking_error_m", "satisfied_rate", "thrust_limited_periods",
"estimator", "flights").
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # small matrices: threads only spin
# benchmarks/wire.py is named like the package: keep this folder off the path.
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]

import numpy as np  # noqa: E402

from onboard.control.fbl import FblRmpc, design  # noqa: E402
from onboard.control.fbl.design import FblConfig, certainty_equivalent  # noqa: E402
from onboard.control.fbl.examples import EXAMPLES  # noqa: E402
from onboard.control.fbl.simulate import FblRunStats, common_starts, merge_stats, run_closed_loop  # noqa: E402

CHUNK_RUNS = 50
QUADROTOR_CONTROLLERS = ("fbl-rmpc", "rampc")
QUADROTOR_SYSTEMS = {"emulator": ("quadrotor (emulator)", "vo"), "px4": ("quadrotor (PX4 SIH)", "autopilot")}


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


RIGID_SYSTEM = "quadrotor (rigid body)"


def _rigid_chunk(controller: str, seeds: list[int]) -> list[dict]:
    """Runs of the in-process quadrotor (see the module docstring), one dict per seed."""
    from onboard.control.fbl.quadrotor import FblQuadrotorMPC
    from onboard.control.rampc import ContractMPC
    from sitl.closed_loop import RigidBodyPlant, simulate
    from sitl.harness import VO_CONTRACTS, flight_attitude, flight_contract_table, flight_controller_config
    from sitl.references import hourglass

    table, ref, out = flight_contract_table(str(VO_CONTRACTS)), hourglass(laps=1, waist_m=0.075), []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        plant = RigidBodyPlant(rng)
        cfg = flight_controller_config(controller=controller)
        if controller == "fbl-rmpc":
            ctl = plant.law = FblQuadrotorMPC(table, cfg, flight_attitude(), plant.hover_thrust)
        else:
            ctl = ContractMPC(table, cfg)
        r = simulate(ctl, ref, plant, rng)
        out.append({"violation_m": r.tube_violation_m, "fallbacks": r.fallbacks,
                    "J": r.tracking_cost_m2 * ref.duration_s, "decision_s": r.decision_s.tolist(),
                    "settings": dict(r.setting_share), "max_error_m": float(np.abs(r.p_true_m - r.p_ref_m).max())})
    return out


def _rigid_row(controller: str, runs: list[dict]) -> dict:
    ms = np.concatenate([r["decision_s"] for r in runs]) * 1e3
    share: dict[str, float] = {}
    for r in runs:
        for k, v in r["settings"].items():
            share[k] = share.get(k, 0.0) + v / len(runs)
    return {"system": RIGID_SYSTEM, "controller": controller, "runs": len(runs),
            "constraint_violations": int(sum(r["violation_m"] > 0 for r in runs)),
            "infeasible_steps": int(sum(r["fallbacks"] for r in runs)),
            "J": round(float(np.mean([r["J"] for r in runs])), 6),
            "decision_ms_p99": round(float(np.percentile(ms, 99)), 3),
            "decision_ms_p50": round(float(np.percentile(ms, 50)), 3),
            "tube_excess_m_max": round(float(max(r["violation_m"] for r in runs)), 4),
            "max_tracking_error_m": round(float(max(r["max_error_m"] for r in runs)), 4),
            "setting_share": {k: round(v, 4) for k, v in sorted(share.items())}}


def _tracking_cost(out: Path) -> dict[str, float]:
    """Per drone, Σ ‖p − p_ref‖² Δt (m²·s) of a flight's true positions (flight.csv, 20 Hz)."""
    from onboard.reference import Reference

    plan = json.loads((out / "plan.json").read_text())
    flown = np.genfromtxt(out / "flight.csv", delimiter=",", names=True)
    dt = float(np.diff(flown["t"]).mean())
    cost = {}
    for d in plan["drones"]:
        p_ref = Reference.from_plan_entry(d).at(flown["t"])[0]
        true = np.column_stack([flown[f"{d['id']}{axis}"] for axis in "xyz"])
        cost[d["id"]] = float(np.sum((true - p_ref) ** 2) * dt)
    return cost


def quadrotor_rows(autopilot: str, flights: int, work: Path) -> list[dict]:
    """fbl-rmpc and RAMPC on one plan of the built-in mission, ``flights`` seeds each (see the
    module docstring); a row per controller."""
    from groundstation.examples import MISSIONS_DIR
    from groundstation.mission import load_mission
    from groundstation.plan_file import write_plan
    from onboard.log_rows import read_log
    from sitl.harness import VO_CONTRACTS, fly_mission, flight_tube_floor_m, plan_flight

    system, estimator = QUADROTOR_SYSTEMS[autopilot]
    mission_path = MISSIONS_DIR / "reach-avoid-2.yaml"
    floor = max(flight_tube_floor_m(str(VO_CONTRACTS), estimator, autopilot, controller=c)
                for c in QUADROTOR_CONTROLLERS)
    plan_path = work / f"plan-{autopilot}.json"
    write_plan(plan_flight(load_mission(mission_path), estimator, tube_floor_m=floor, say=lambda _: None), plan_path)
    rows = []
    for controller in QUADROTOR_CONTROLLERS:
        J, excess, errors, decisions, fallbacks, limited, satisfied = [], [], [], [], 0, 0, 0
        for seed in range(flights):
            out = work / f"{autopilot}-{controller}-{seed}"
            r = fly_mission(mission_path, out, controller=controller, estimator=estimator, autopilot=autopilot,
                            plan_path=plan_path, seed=seed, progress=lambda _: None)
            cost = _tracking_cost(out)
            for d in r.drones:
                J.append(cost[d])
                excess.append(r.tube_excess_m[d])
                errors.append(r.max_tracking_error_m[d])
                fallbacks += r.fallbacks[d]
                plan_rows = read_log(out / f"onboard_{d}.jsonl")
                decisions += [row["solve_s"] for row in plan_rows]
                limited += sum(bool(row.get("thrust_limited")) for row in plan_rows)
            satisfied += r.satisfied
            print(f"  {system} {controller:9s} seed {seed}: tube excess {max(r.tube_excess_m.values()):+.3f} m, "
                  f"fallbacks {sum(r.fallbacks.values())}, J {np.mean([cost[d] for d in r.drones]):.5f} m²·s, "
                  f"flown ρ {r.rho_flown:+.4f} ({r.wall_s:.0f} s)", flush=True)
        ms = np.array(decisions) * 1e3
        rows.append({"system": system, "controller": controller, "runs": len(J),
                     "constraint_violations": int(np.sum(np.array(excess) > 0)), "infeasible_steps": fallbacks,
                     "J": round(float(np.mean(J)), 6), "decision_ms_p99": round(float(np.percentile(ms, 99)), 3),
                     "decision_ms_p50": round(float(np.percentile(ms, 50)), 3),
                     "tube_excess_m_max": round(float(np.max(excess)), 4),
                     "max_tracking_error_m": round(float(np.max(errors)), 4),
                     "satisfied_rate": satisfied / flights, "thrust_limited_periods": limited,
                     "estimator": estimator, "flights": flights})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="50 runs of fbl-rmpc, 20 of each baseline")
    ap.add_argument("--runs", type=int, default=1000, help="seeded runs of fbl-rmpc per system")
    ap.add_argument("--baseline-runs", type=int, default=200, help="seeded runs of each baseline")
    ap.add_argument("--duration", type=float, default=2.0, help="seconds per run")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--rigid-runs", type=int, default=200, help="seeded in-process quadrotor runs per controller")
    ap.add_argument("--quadrotor", default="emulator,px4",
                    help="autopilots whose quadrotor flights to add: emulator, px4 ('' none)")
    ap.add_argument("--flights", type=int, default=3, help="seeded SITL flights per controller and autopilot")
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
    rigid_runs = 10 if args.quick else args.rigid_runs
    rigid_jobs = [(c, list(range(2000 + start, 2000 + min(start + 10, rigid_runs))))
                  for c in QUADROTOR_CONTROLLERS for start in range(0, rigid_runs, 10)]
    t0 = time.time()
    with ProcessPoolExecutor(max_workers=max(1, args.workers)) as pool:
        futures = [pool.submit(_chunk, s, c, r, args.duration, seed) for s, c, r, seed in jobs]
        rigid_futures = [pool.submit(_rigid_chunk, c, seeds) for c, seeds in rigid_jobs]
        results = [f.result() for f in futures]
        rigid = [f.result() for f in rigid_futures]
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
    if rigid_runs:
        print(f"\n{RIGID_SYSTEM}: {rigid_runs} seeded runs per controller, one hourglass lap each (in process)")
        print(f"{'controller':10s} {'runs':>4s} {'viol':>5s} {'infeas':>6s} {'J m²s':>9s} {'p50 ms':>7s} {'p99 ms':>7s} "
              f"{'excess m':>8s} {'err m':>6s}  setting share")
        for controller in QUADROTOR_CONTROLLERS:
            row = _rigid_row(controller, [r for (c, _), part in zip(rigid_jobs, rigid) if c == controller for r in part])
            rows.append(row)
            share = " ".join(f"{n} {v:.2f}" for n, v in row["setting_share"].items())
            print(f"{controller:10s} {row['runs']:4d} {row['constraint_violations']:5d} {row['infeasible_steps']:6d} "
                  f"{row['J']:9.5f} {row['decision_ms_p50']:7.2f} {row['decision_ms_p99']:7.2f} "
                  f"{row['tube_excess_m_max']:+8.3f} {row['max_tracking_error_m']:6.3f}  {share}")
    autopilots = [a for a in args.quadrotor.split(",") if a]
    unknown = [a for a in autopilots if a not in QUADROTOR_SYSTEMS]
    if unknown:
        raise SystemExit(f"--quadrotor: unknown autopilot {', '.join(unknown)} (emulator, px4)")
    if autopilots:
        flights = 1 if args.quick else args.flights
        work = Path(tempfile.mkdtemp(prefix="lf-fbl-quadrotor-"))
        t0 = time.time()
        quad = [row for a in autopilots for row in quadrotor_rows(a, flights, work)]
        print(f"\nquadrotor: SITL flights of reach-avoid-2 (2 drones), {flights} seeds per controller, "
              f"{time.time() - t0:.0f} s (flights under {work})")
        print(f"{'system':22s} {'controller':10s} {'runs':>4s} {'viol':>5s} {'infeas':>6s} {'J m²s':>9s} "
              f"{'p50 ms':>7s} {'p99 ms':>7s} {'excess m':>8s} {'err m':>6s} {'sat':>4s} {'limited':>7s}")
        for row in quad:
            print(f"{row['system']:22s} {row['controller']:10s} {row['runs']:4d} {row['constraint_violations']:5d} "
                  f"{row['infeasible_steps']:6d} {row['J']:9.5f} {row['decision_ms_p50']:7.2f} "
                  f"{row['decision_ms_p99']:7.2f} {row['tube_excess_m_max']:+8.3f} {row['max_tracking_error_m']:6.3f} "
                  f"{row['satisfied_rate']:4.0%} {row['thrust_limited_periods']:7d}")
        rows += quad
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
