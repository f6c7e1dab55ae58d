"""Benchmark: whole SITL flights of the map0 reach-avoid, 2 and 4 drones, seeded start sets.

    python benchmarks/sitl.py [--runs 20] [--drones 2,4] [--controllers rampc,fixed:SETTING]
                              [--autopilot emulator|px4] [--estimator vo|lidar|autopilot] [--json PATH]

Each run plans the mission (``groundstation.examples.reach_avoid_mission(M, seed)``) and
flies it with ``sitl.harness.fly_mission``: ground station, M emulated PX4 vehicles with
rendered cameras and the default disturbances, M onboard services (VO + the controller +
MAVSDK), all processes on this machine; every start set is flown once per controller in
the same run (default: RAMPC and the fixed-setting robust MPC at the most accurate setting of
the estimator's table, "400" for VO, "v0.3/p2/r20" for LiDAR; RAMPC alone on the autopilot's
position), so that their energies compare side by side.
Columns: share of runs whose flown trajectory satisfies the spec (exact robustness of the
true state > 0), median flown and planned ρ, controller fallback share (all periods),
the largest tube excess (max over runs and drones of |true − planned|∞ − tube at the 20 Hz
samples: ≤ 0 is inside) and the share of runs with none, the share of runs whose estimates
kept their contracts (each setting's flown ε within its table's worst profiled flight's,
``FlightReport.contracts_kept``), the median number of settings
flown per drone, the median estimator energy per drone (its CPU time × 2 W, from its start while
hovering) and over the plan alone ("plan J": from t0 to the plan's end, the part the controller's
choice decides; the start-up and hover before t0 are the same for every controller), control-period
jitter p99, deadline-miss rate (periods a late loop skipped or that started more than one
period late, ``sitl.harness.missed_periods``, over all periods of the flights), CPU load
(the machine's busy share while the drones fly, from /proc/stat, median over runs), wall
time per flight; then RAMPC's energy over the fixed setting's, whole and over the plan.
``--autopilot px4`` flies the real PX4 (SITL with SIH, motion capture; :mod:`sitl.vehicle.px4_sitl`);
``--estimator`` as ``logicflight sitl`` (default vo).
JSON rows: {"autopilot", "estimator", "drones", "controller", "runs", "satisfied_rate", "rho_flown_median",
"rho_planned_median", "fallback_share", "tube_excess_m_max", "tube_kept_rate",
"contracts_kept_rate", "settings_used_median", "estimator_energy_j_median", "estimator_energy_plan_j_median",
"jitter_ms_p99", "deadline_miss_rate",
"cpu_load_median", "wall_s_median"}.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]

import numpy as np  # noqa: E402
import yaml  # noqa: E402

from groundstation.examples import reach_avoid_mission  # noqa: E402
from onboard.log_rows import read_log  # noqa: E402
from sitl.harness import CORE_WATTS, LIDAR_CONTRACTS, VO_CONTRACTS, fly_mission  # noqa: E402
from wire.contracts import read_contracts  # noqa: E402


class CpuSampler:
    """The machine's busy and total jiffies every ``period_s`` (Linux /proc/stat), in a thread."""

    def __init__(self, period_s: float = 0.25) -> None:
        self.samples: list[tuple[float, int, int]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(period_s,), daemon=True)

    def __enter__(self) -> "CpuSampler":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()

    def _run(self, period_s: float) -> None:
        while not self._stop.is_set():
            fields = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
            idle = fields[3] + fields[4]  # idle + iowait
            self.samples.append((time.time(), sum(fields) - idle, sum(fields)))
            self._stop.wait(period_s)

    def load(self, t_from: float, t_to: float) -> float:
        """Busy share of all cores between two UNIX times (NaN if too few samples)."""
        inside = [s for s in self.samples if t_from <= s[0] <= t_to]
        if len(inside) < 2:
            return float("nan")
        (_, b0, n0), (_, b1, n1) = inside[0], inside[-1]
        return (b1 - b0) / max(n1 - n0, 1)


def plan_cpu_s(log: list[dict]) -> float:
    """The estimator's CPU time over the plan (s): ``est_cpu_s`` of an onboard log's last plan
    row less that of its first (NaN where the log has none: flights on the autopilot's position)."""
    cpu = [r["est_cpu_s"] for r in log if r.get("phase") == "plan" and r.get("est_cpu_s") is not None]
    return cpu[-1] - cpu[0] if len(cpu) >= 2 else float("nan")


def _nanmedian(values: list[float]) -> float:
    """The median of the finite values (NaN where there are none, without numpy's warning)."""
    finite = [v for v in values if np.isfinite(v)]
    return float(np.median(finite)) if finite else float("nan")


def default_controllers(estimator: str, contracts: str | None = None) -> list[str]:
    """RAMPC and the fixed-setting robust MPC at the most accurate setting of ``contracts`` (a
    table's path; default the SITL contract table of ``estimator``); RAMPC alone on the
    autopilot's position, which has no settings."""
    if estimator == "autopilot":
        return ["rampc"]
    table = read_contracts(contracts or (LIDAR_CONTRACTS if estimator == "lidar" else VO_CONTRACTS))
    return ["rampc", f"fixed:{table.admissible()[-1].setting}"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--drones", default="2,4")
    ap.add_argument("--controllers", default=None,
                    help="comma-separated (default: rampc and fixed: the most accurate setting of the estimator's "
                         "contract table; rampc alone with --estimator autopilot)")
    ap.add_argument("--start-in", type=float, default=None,
                    help="s from launch to t0 (default 30 + 6 per drone above 2: every process of a flight "
                         "starts at once, and on a busy 2-core machine a 4-drone flight's take 20 s and more)")
    ap.add_argument("--autopilot", default="emulator", choices=["emulator", "px4"])
    ap.add_argument("--estimator", default="vo", choices=["vo", "lidar", "autopilot"])
    ap.add_argument("--contracts", default=None,
                    help="the contract table the flights fly with (default: the estimator's SITL table)")
    ap.add_argument("--json")
    args = ap.parse_args()
    controllers = args.controllers.split(",") if args.controllers else default_controllers(args.estimator,
                                                                                           args.contracts)
    rows = []
    base = Path(tempfile.mkdtemp(prefix="lf-sitl-bench-"))
    for M in (int(x) for x in args.drones.split(",")):
        acc = {c: {"flown": [], "planned": [], "late": [], "fallbacks": [], "walls": [], "loads": [], "excess": [],
                   "settings": [], "energy": [], "plan_energy": [], "missed": [], "periods": [], "contracts": []} for c in controllers}
        for seed in range(args.runs):
            mission = base / f"m{M}-s{seed}.yaml"
            mission.write_text(yaml.safe_dump(reach_avoid_mission(M, seed=seed)))
            for c in controllers:
                a = acc[c]
                try:
                    with CpuSampler() as cpu:
                        out = base / f"m{M}-s{seed}-{c.replace(':', '').replace('/', '-')}"
                        r = fly_mission(mission, out, controller=c,
                                        start_in_s=args.start_in or 30.0 + 6.0 * (M - 2), autopilot=args.autopilot,
                                        estimator=args.estimator, contracts=args.contracts,
                                        progress=lambda *_: None)
                except RuntimeError as e:  # a plan that does not satisfy, or nothing flew
                    print(f"  M={M} seed={seed} {c}: {e}")
                    a["flown"].append(float("-inf"))
                    a["excess"].append(float("inf"))
                    a["contracts"].append(False)
                    continue
                a["flown"].append(r.rho_flown)
                a["planned"].append(r.rho_planned)
                a["walls"].append(r.wall_s)
                a["missed"].append(sum(r.deadline_misses.values()))
                a["periods"].append(sum(r.periods.values()))
                a["excess"].append(max(r.tube_excess_m.values()))
                a["contracts"].append(r.contracts_kept)
                ticks = []
                for d in r.drones:
                    log = read_log(r.out_dir / f"onboard_{d}.jsonl")
                    a["late"] += [x["late_s"] for x in log]
                    a["fallbacks"] += [bool(x["fallback"]) for x in log]
                    ticks += [x["t"] for x in log]
                    a["settings"].append(r.settings_used(d))
                    cpu_s = r.estimator_cpu_s.get(d)
                    a["energy"].append(CORE_WATTS * cpu_s if cpu_s is not None else float("nan"))
                    a["plan_energy"].append(CORE_WATTS * plan_cpu_s(log))
                if ticks:
                    a["loads"].append(cpu.load(min(ticks), max(ticks)))
                print(f"  M={M} seed={seed} {c:9s}: flown {r.rho_flown:+.4f} planned {r.rho_planned:+.4f} "
                      f"tube excess {a['excess'][-1]:+.3f} m, fallbacks {np.mean(a['fallbacks'][-len(ticks):]):.0%}, "
                      f"CPU {a['loads'][-1] if ticks else float('nan'):.0%} ({r.wall_s:.0f} s)")
        for c in controllers:
            a = acc[c]
            late_ms = np.array(a["late"]) * 1e3
            excess = np.array(a["excess"])
            rows.append({
                "autopilot": args.autopilot, "estimator": args.estimator, "contracts": args.contracts or "sitl",
                "drones": M, "controller": c, "runs": args.runs,
                "satisfied_rate": float(np.mean(np.array(a["flown"]) > 0)),
                "rho_flown_median": float(np.median(a["flown"])),
                "rho_planned_median": float(np.median(a["planned"])) if a["planned"] else float("nan"),
                "fallback_share": float(np.mean(a["fallbacks"])) if a["fallbacks"] else float("nan"),
                "tube_excess_m_max": float(excess.max()), "tube_kept_rate": float(np.mean(excess <= 0)),
                "contracts_kept_rate": float(np.mean(a["contracts"])),
                "settings_used_median": float(np.median(a["settings"])) if a["settings"] else float("nan"),
                "estimator_energy_j_median": _nanmedian(a["energy"]),
                "estimator_energy_plan_j_median": _nanmedian(a["plan_energy"]),
                "jitter_ms_p99": float(np.percentile(late_ms, 99)) if len(late_ms) else float("nan"),
                "deadline_miss_rate": sum(a["missed"]) / sum(a["periods"]) if sum(a["periods"]) else float("nan"),
                "cpu_load_median": float(np.nanmedian(a["loads"])) if a["loads"] else float("nan"),
                "wall_s_median": float(np.median(a["walls"])) if a["walls"] else float("nan")})
    print(f"\n{'drones':>6s} {'controller':>10s} {'runs':>4s} {'satisfied':>9s} {'ρ flown':>8s} {'ρ planned':>9s} "
          f"{'fallback':>8s} {'excess max':>10s} {'kept':>5s} {'contracts':>9s} {'settings':>8s} {'energy J':>8s} {'plan J':>6s} "
          f"{'jitter p99':>10s} {'misses':>7s} {'CPU':>5s} {'wall':>6s}")
    for r in rows:
        print(f"{r['drones']:6d} {r['controller']:>10s} {r['runs']:4d} {r['satisfied_rate']:9.0%} "
              f"{r['rho_flown_median']:+8.4f} {r['rho_planned_median']:+9.4f} {r['fallback_share']:8.1%} "
              f"{r['tube_excess_m_max']:+9.3f}m {r['tube_kept_rate']:5.0%} {r['contracts_kept_rate']:9.0%} "
              f"{r['settings_used_median']:8.1f} "
              f"{r['estimator_energy_j_median']:8.2f} {r['estimator_energy_plan_j_median']:6.2f} {r['jitter_ms_p99']:8.2f}ms {r['deadline_miss_rate']:7.2%} "
              f"{r['cpu_load_median']:5.0%} {r['wall_s_median']:5.0f}s")
    for M in sorted({r["drones"] for r in rows}):
        by = {r["controller"]: r for r in rows if r["drones"] == M}
        if "rampc" in by:
            for c, r in by.items():
                if c != "rampc":
                    print(f"{M} drones: RAMPC estimator energy / {c}'s = "
                          f"{by['rampc']['estimator_energy_j_median'] / r['estimator_energy_j_median']:.3f}, "
                          f"over the plan {by['rampc']['estimator_energy_plan_j_median'] / r['estimator_energy_plan_j_median']:.3f} "
                          f"(satisfied {by['rampc']['satisfied_rate']:.0%} vs {r['satisfied_rate']:.0%})")
    real_time = [r["drones"] for r in rows if r["deadline_miss_rate"] < 1e-3 and r["satisfied_rate"] >= 0.95]
    print(f"largest fleet flown in real time here (deadline misses < 0.1 %, ≥ 95 % satisfied): "
          f"{max(real_time) if real_time else 'none'} of {sorted({r['drones'] for r in rows})}")
    print(f"(flights under {base})")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
