"""Benchmark: the emulated vehicle against the real PX4 (SITL with SIH), flown the same way.

    python benchmarks/vehicle_fidelity.py [--autopilots emulator,emulator:sih,px4] [--repeat N] [--json PATH]
        [--keep DIR]

One vehicle per autopilot, through the onboard service's own link (MAVSDK,
:class:`onboard.vehicle.link.AutopilotLink`): arm, take off to 2 m, offboard, then the same
setpoint sequences on every ENU axis (x east, y north, z up), each from a hover:

* position step of 1 m (z: 0.5 m), 4 s: rise time (10–90 %), overshoot, settling time (within
  5 % of the step for good);
* velocity step of 0.5 m/s (z: 0.3), 2.5 s: rise time (10–90 %), overshoot;
* acceleration steps ±1 m/s² (z: ±0.5), twice: the response identified as the controller's
  model (dead time θ, lag τ, drag c, the one-step residual's 99.9 % quantile W;
  :func:`profiling.identify.fit_axis` with θ searched up to 150 ms);
* the built-in mission's first drone's planned trajectory (position, velocity and
  acceleration setpoints, shifted to start at the hover): tracking RMS of the true position.

``emulator:AIRFRAME`` flies the emulator with one of :data:`sitl.vehicle.dynamics.AIRFRAMES`
(``emulator`` is its default airframe; ``emulator:sih`` PX4 SIH's quadrotor and gains).
The true state is each autopilot's own: the emulator's rigid body, SIH's ground truth
(HIL_STATE_QUATERNION, :mod:`sitl.vehicle.px4_sitl`). Prints per axis and metric the value on
each autopilot and, for each emulator, emulator/PX4; targets: dead time, lag and tracking RMS
within [0.8, 1.25]. Two values both under a metric's resolution (:data:`RESOLUTION`: a dead
time under one 5 ms physics step) count as equal (ratio 1). JSON rows: {"autopilot", "axis",
"metric", "value", "unit"} (with "autopilot": "EMULATOR/px4" for the ratios). A flight takes
about 90 s per autopilot; ``--repeat N`` flies each N times and reports the medians (PX4's own
lag and tracking differ by up to a fifth, and its y tracking by half, from flight to flight).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]

import numpy as np  # noqa: E402

from profiling.identify import FlightLog, IdentifyError, fit_axis  # noqa: E402

AXES = ("x", "y", "z")
HOVER_M = 2.0
PERIOD_S = 0.05
POSITION_STEP_M = (1.0, 1.0, 0.5)
VELOCITY_STEP_MPS = (0.5, 0.5, 0.3)
ACCEL_STEP_MPS2 = (1.0, 1.0, 0.5)
ACCEL_PATTERN = [(1.0, 0.0), (0.6, 1.0), (1.2, -1.0), (0.6, 1.0), (0.6, -1.0), (1.2, 1.0), (0.6, -1.0), (0.5, 0.0)]
"""(duration s, sign) of the acceleration steps: a second of zero first (identification skips it), two
±-cycles that end at rest, half a second of zero."""
MAX_DEAD_TIME_S = 0.15
TARGET = (0.8, 1.25)
TARGETED = ("dead_time", "lag", "tracking_rms")
RESOLUTION = {"dead_time": 0.005}
"""Per metric: values below it are indistinguishable from zero (one physics step of the emulator)."""
UNITS = {"position_rise": "s", "position_overshoot": "%", "position_settling": "s", "velocity_rise": "s",
         "velocity_overshoot": "%", "dead_time": "s", "lag": "s", "drag": "1/s", "w": "m/s²",
         "tracking_rms": "m"}


@dataclass
class Phase:
    """One sequence: its kind, axis, step size and the setpoints sent (t UNIX s, ENU values)."""

    kind: str  # position | velocity | acceleration | trajectory
    axis: int
    size: float
    t: list[float] = field(default_factory=list)
    values: list[list[float]] = field(default_factory=list)  # what was commanded (the phase's quantity)
    reference: list[list[float]] = field(default_factory=list)  # trajectory: planned positions


def _trajectory() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t, p, v, a) of the built-in mission's first drone's plan, p relative to its start."""
    from groundstation.examples import MISSIONS_DIR
    from groundstation.mission import load_mission
    from sitl.harness import plan_flight

    plan = plan_flight(load_mission(MISSIONS_DIR / "reach-avoid-2.yaml"), estimator="autopilot")
    d = plan.drones[0]
    return d.t, d.p - d.p[0], d.v, d.a


async def _fly(url: str, sysid: int, home: np.ndarray, trajectory) -> list[Phase]:
    from onboard.vehicle.link import AutopilotLink, LinkConfig, SetpointENU

    phases: list[Phase] = []
    async with AutopilotLink(LinkConfig(url=url, sysid=sysid, home_enu_m=tuple(home), expected_params={},
                                        health_timeout_s=40.0)) as ap:
        await ap.arm()
        await ap.takeoff(HOVER_M)
        hover = home + np.array([0.0, 0.0, HOVER_M])
        await ap.start_offboard(SetpointENU(position_m=hover))

        async def send(duration_s: float, make, phase: Phase | None = None) -> None:
            loop = asyncio.get_running_loop()
            start = loop.time()
            k = 0
            while (now := loop.time()) < start + duration_s:
                sp, value = make(now - start)
                await ap.setpoint(sp)
                if phase is not None:
                    phase.t.append(time.time())
                    phase.values.append(list(value))
                k += 1
                await asyncio.sleep(max(0.0, start + k * PERIOD_S - loop.time()))

        def hold(_t):
            return SetpointENU(position_m=hover), hover

        await send(4.0, hold)
        for axis in range(3):
            e = np.eye(3)[axis]
            ph = Phase("position", axis, POSITION_STEP_M[axis])
            phases.append(ph)
            await send(4.0, lambda _t: (SetpointENU(position_m=hover + ph.size * e), hover + ph.size * e), ph)
            await send(3.0, hold)
            ph = Phase("velocity", axis, VELOCITY_STEP_MPS[axis])
            phases.append(ph)
            await send(2.5, lambda _t: (SetpointENU(velocity_mps=ph.size * e), ph.size * e), ph)
            await send(4.0, hold)
            ph = Phase("acceleration", axis, ACCEL_STEP_MPS2[axis])
            phases.append(ph)
            edges = np.cumsum([d for d, _ in ACCEL_PATTERN])

            def accel(t, e=e, ph=ph, edges=edges):
                sign = ACCEL_PATTERN[min(int(np.searchsorted(edges, t, side="right")), len(ACCEL_PATTERN) - 1)][1]
                return SetpointENU(acceleration_mps2=sign * ph.size * e), sign * ph.size * e

            await send(float(edges[-1]), accel, ph)
            await send(4.0, hold)
        t_ref, p_ref, v_ref, a_ref = trajectory
        ph = Phase("trajectory", -1, 0.0)
        phases.append(ph)
        start = hover
        await send(2.0, lambda _t: (SetpointENU(position_m=start + p_ref[0]), start + p_ref[0]))

        def follow(t):
            p = np.array([np.interp(t, t_ref, p_ref[:, k]) for k in range(3)]) + start
            v = np.array([np.interp(t, t_ref, v_ref[:, k]) for k in range(3)])
            a = np.array([np.interp(t, t_ref, a_ref[:, k]) for k in range(3)])
            ph.reference.append(list(p))
            return SetpointENU(position_m=p, velocity_mps=v, acceleration_mps2=a), p

        await send(float(t_ref[-1]), follow, ph)
        await send(2.0, lambda _t: (SetpointENU(position_m=start + p_ref[-1]), start + p_ref[-1]))
        await ap.stop_offboard()
        await ap.land()
    return phases


def fly(autopilot: str, workdir: Path, trajectory) -> tuple[list[Phase], np.ndarray]:
    """Fly the sequences on one vehicle of ``autopilot``; (phases, true state rows of the CSV)."""
    from sitl.vehicle.fleet import Fleet
    from sitl.vehicle.px4 import VehicleConfig

    from sitl.ports import free_port

    kind, _, airframe = autopilot.partition(":")
    log_dir = workdir / autopilot.replace(":", "-")
    template = VehicleConfig(airframe=airframe) if airframe else VehicleConfig()
    fleet = Fleet(1, base_port=free_port(), vehicle_port=free_port(), template=template, log_dir=str(log_dir),
                  autopilot=kind)
    cfg = fleet.configs[0]
    with fleet:
        phases = asyncio.run(_fly(f"udpin://127.0.0.1:{cfg.companion_port}", cfg.instance,
                                  np.array(fleet.homes_enu_m[0]), trajectory))
    state = np.loadtxt(log_dir / "vehicle1.csv", delimiter=",", skiprows=1, usecols=range(7))
    return phases, state


def _step_metrics(t: np.ndarray, y: np.ndarray, size: float, band: float) -> tuple[float, float, float]:
    """(rise 10–90 % s, overshoot %, settling s: last time outside ±band·size) of a step from 0."""
    def first(level):
        idx = np.nonzero(y >= level * size)[0]
        return float(t[idx[0]]) if len(idx) else float("nan")

    rise = first(0.9) - first(0.1)
    overshoot = 100.0 * max(0.0, float(y.max() / size - 1.0))
    outside = np.nonzero(np.abs(y - size) > band * size)[0]
    settling = float(t[outside[-1]]) if len(outside) else 0.0
    return rise, overshoot, settling


def analyse(phases: list[Phase], state: np.ndarray) -> list[tuple[str, str, float]]:
    """(axis, metric, value) rows of one autopilot's flight."""
    t_s, p, v = state[:, 0], state[:, 1:4], state[:, 4:7]
    rows = []
    for ph in phases:
        t = np.array(ph.t)
        if ph.kind in ("position", "velocity"):
            a = ph.axis
            grid = np.arange(t[0], t[-1], 0.01)
            signal = p[:, a] if ph.kind == "position" else v[:, a]
            y = np.interp(grid, t_s, signal) - (np.interp(t[0], t_s, signal) if ph.kind == "position" else 0.0)
            rise, overshoot, settling = _step_metrics(grid - t[0], y, ph.size, 0.05)
            rows += [(AXES[a], f"{ph.kind}_rise", rise), (AXES[a], f"{ph.kind}_overshoot", overshoot)]
            if ph.kind == "position":
                rows.append((AXES[a], "position_settling", settling))
        elif ph.kind == "acceleration":
            a = ph.axis
            inside = (t_s >= t[0] - 0.5) & (t_s <= t[-1] + 0.5)
            log = FlightLog(t, np.array(ph.values), t_s[inside], v[inside], f"acceleration steps {AXES[a]}")
            try:
                fit = fit_axis([log], a, PERIOD_S, 0.999, MAX_DEAD_TIME_S)
            except IdentifyError as exc:
                print(f"  {AXES[a]}: not identified ({exc})")
                continue
            rows += [(AXES[a], "dead_time", fit.dead_time_s), (AXES[a], "lag", fit.lag_s),
                     (AXES[a], "drag", fit.drag_per_s), (AXES[a], "w", fit.w_mps2)]
        elif ph.kind == "trajectory":
            ref = np.array(ph.reference)
            true = np.column_stack([np.interp(t, t_s, p[:, k]) for k in range(3)])
            for k in range(3):
                rows.append((AXES[k], "tracking_rms", float(np.sqrt(np.mean((true[:, k] - ref[:, k]) ** 2)))))
    return rows


def _ratio(metric: str, emulated: float, px4: float) -> float:
    """emulated / px4; 1 where both are under the metric's :data:`RESOLUTION` (or both zero)."""
    floor = RESOLUTION.get(metric, 0.0)
    if abs(emulated) <= floor and abs(px4) <= floor:
        return 1.0
    return emulated / px4 if px4 else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--autopilots", default="emulator,emulator:sih,px4", help="comma-separated: emulator, emulator:AIRFRAME, px4")
    ap.add_argument("--repeat", type=int, default=1, help="flights per autopilot; each value is their median")
    ap.add_argument("--json", type=Path, help="write the rows here")
    ap.add_argument("--keep", type=Path, help="keep the flights' true-state CSVs and PX4 logs here")
    args = ap.parse_args()
    autopilots = [a.strip() for a in args.autopilots.split(",") if a.strip()]
    trajectory = _trajectory()
    results: dict[str, dict[tuple[str, str], float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        workdir = args.keep or Path(tmp)
        for autopilot in autopilots:
            runs: dict[tuple[str, str], list[float]] = {}
            for k in range(args.repeat):
                print(f"flying the sequences on {autopilot} ({k + 1} of {args.repeat}) ...", flush=True)
                phases, state = fly(autopilot, workdir / str(k), trajectory)
                for axis, metric, value in analyse(phases, state):
                    runs.setdefault((axis, metric), []).append(value)
            # the median of the flights ('not met' where one of them never met it)
            results[autopilot] = {key: float(np.median(values)) for key, values in runs.items()}
    keys = sorted({k for r in results.values() for k in r}, key=lambda k: (list(UNITS).index(k[1]), k[0]))
    emulators = [a for a in autopilots if a.startswith("emulator")] if "px4" in results else []
    header = f"{'axis':4} {'metric':20} {'unit':5}" + "".join(f"{a:>13}" for a in autopilots)
    print(header + "".join(f"{a + '/px4':>17}  target" for a in emulators))
    out = []
    misses, unmet = dict.fromkeys(emulators, 0), 0
    for axis, metric in keys:
        line = f"{axis:4} {metric:20} {UNITS[metric]:5}"
        for a in autopilots:
            value = results[a].get((axis, metric), float("nan"))
            line += f"{value:13.3f}" if np.isfinite(value) else f"{'not met':>13}"
            unmet += not np.isfinite(value)
            out.append({"autopilot": a, "axis": axis, "metric": metric,
                        "value": value if np.isfinite(value) else None, "unit": UNITS[metric]})
        for a in emulators:
            ratio = _ratio(metric, results[a].get((axis, metric), np.nan), results["px4"].get((axis, metric), np.nan))
            verdict = "        "
            if metric in TARGETED:
                ok = TARGET[0] <= ratio <= TARGET[1]
                misses[a] += not ok
                verdict = "  ok    " if ok else "  MISSED"
            line += (f"{ratio:17.2f}" if np.isfinite(ratio) else f"{'-':>17}") + verdict
            out.append({"autopilot": f"{a}/px4", "axis": axis, "metric": metric,
                        "value": ratio if np.isfinite(ratio) else None, "unit": "1"})
        print(line)
    if unmet:
        print("not met: the response never reached the level the metric needs (e.g. 90 % of a step for the "
              "rise time) within its phase; JSON: null")
    for a in emulators:
        print(f"{a}: targeted ratios outside [{TARGET[0]}, {TARGET[1]}]: {misses[a]} of {3 * len(TARGETED)}")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
