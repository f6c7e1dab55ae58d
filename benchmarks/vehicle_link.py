"""Benchmark: the vehicle link through MAVSDK to the emulated PX4, and the fleet in real time.

    python benchmarks/vehicle_link.py [--quick] [--seconds 10] [--max-vehicles 16] [--json PATH]

* setpoint-to-vehicle latency: the link sends offboard position setpoints at 50 Hz for
  ``--seconds`` (each with a unique north value); latency = the vehicle's receiver-thread
  timestamp of the first SET_POSITION_TARGET_LOCAL_NED carrying it − the time just before
  ``AutopilotLink.setpoint`` (one clock, one machine). p50/p99, and the sustained rate of
  distinct setpoints arriving; then the same at 200 Hz to show the headroom;
* vehicles in real time: N emulated vehicles (one process each, 200 Hz physics, full
  telemetry) with one MAVSDK instance holding all N connections, for N = 1, 2, 4, 8, …;
  a vehicle keeps real time when its control ticks (5 ms) are late by less than one tick
  at p99; the largest N where all do;
* camera render time per 640×480 frame.

JSON rows: {"metric": str, "value": float, "unit": str}.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]

import numpy as np  # noqa: E402

from onboard.vehicle.link import LinkConfig, SetpointENU, AutopilotLink  # noqa: E402
from sitl.ports import free_port
from sitl.vehicle.px4 import EmulatedPX4, VehicleConfig  # noqa: E402


async def _latency(seconds: float, rate_hz: float) -> dict:
    companion = free_port()
    v = EmulatedPX4(VehicleConfig(companion_port=companion, port=free_port())).start()
    try:
        async with AutopilotLink(LinkConfig(url=f"udpin://127.0.0.1:{companion}", period_s=1.0 / rate_hz,
                                          deadline_s=max(0.1, 4.0 / rate_hz))) as link:
            await link.arm()
            await link.takeoff(1.5)
            base = link.latest.position_m.copy()
            await link.start_offboard(SetpointENU(position_m=base))
            sent: dict[float, float] = {}
            period = 1.0 / rate_hz
            start = next_t = time.monotonic()
            k = 0
            while time.monotonic() - start < seconds:
                k += 1
                north = round(base[1] + k * 1e-5, 6)
                sp = SetpointENU(position_m=np.array([base[0], north, base[2]]))
                sent[round(north - base[1], 6)] = time.monotonic()
                await link.setpoint(sp)
                next_t += period
                await asyncio.sleep(max(0.0, next_t - time.monotonic()))
            await asyncio.sleep(0.2)
            await link.stop_offboard()
    finally:
        v.stop()
    home_n = 0.0
    first: dict[float, float] = {}
    for stamp, x_ned, _, _ in v.setpoint_receipts:  # x (NED) is north relative to home
        key = round(x_ned - home_n - base[1], 6)
        if key in sent and key not in first:
            first[key] = stamp
    lat = np.array([first[k] - sent[k] for k in first]) * 1e3
    span = max(first.values()) - min(first.values()) if len(first) > 1 else float("nan")
    return {"p50": float(np.median(lat)), "p99": float(np.percentile(lat, 99)), "received": len(first),
            "sent": len(sent), "rate": (len(first) - 1) / span}


async def _consume(ports: list[int], seconds: float) -> int:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

    async with Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)) as m:
        for port in ports:
            await m.add_any_connection(f"udpin://127.0.0.1:{port}")
        await asyncio.sleep(seconds)
        return await m.system_count()


def _fleet_realtime(n: int, seconds: float) -> tuple[bool, float, int]:
    """(every vehicle on time, worst p99 tick lateness ms, systems MAVSDK saw)."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    ports = [free_port() for _ in range(n)]
    out = Path(tempfile.mkdtemp(prefix="lf-rt-"))
    procs = [ctx.Process(target=_timed_vehicle, args=(i + 1, ports[i], seconds, str(out / f"v{i}.json")))
             for i in range(n)]
    for p in procs:
        p.start()
    seen = asyncio.run(_consume(ports, seconds))
    for p in procs:
        p.join(seconds + 10)
    worst = max(json.loads((out / f"v{i}.json").read_text())["late_ms_p99"] for i in range(n))
    return worst < 5.0, worst, seen


def _timed_vehicle(instance: int, port: int, seconds: float, path: str) -> None:
    v = EmulatedPX4(VehicleConfig(instance=instance, companion_port=port, port=free_port())).start()
    time.sleep(seconds)
    v.stop()
    late = np.array(v.tick_lateness_s)[200:] * 1e3  # after the first second
    Path(path).write_text(json.dumps({"late_ms_p99": float(np.percentile(late, 99)) if len(late) else 0.0}))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="3 s of setpoints, fleets up to 4")
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--max-vehicles", type=int, default=16)
    ap.add_argument("--json")
    args = ap.parse_args()
    seconds = 3.0 if args.quick else args.seconds
    rows = []
    for rate in (50.0, 200.0):
        r = asyncio.run(_latency(seconds, rate))
        tag = f"{rate:g}hz"
        rows += [{"metric": f"setpoint_latency_ms_p50_{tag}", "value": r["p50"], "unit": "ms"},
                 {"metric": f"setpoint_latency_ms_p99_{tag}", "value": r["p99"], "unit": "ms"},
                 {"metric": f"setpoint_rate_sustained_{tag}", "value": r["rate"], "unit": "Hz"},
                 {"metric": f"setpoints_received_{tag}", "value": float(r["received"]), "unit": f"of {r['sent']}"}]
    best = 0
    n = 1
    limit = 4 if args.quick else args.max_vehicles
    while n <= limit:
        ok, worst, seen = _fleet_realtime(n, 4.0 if args.quick else 8.0)
        rows.append({"metric": f"fleet_{n}_tick_late_ms_p99", "value": worst, "unit": f"ms (MAVSDK saw {seen})"})
        if not ok:
            break
        best = n
        n *= 2
    rows.append({"metric": "vehicles_in_real_time", "value": float(best), "unit": f"vehicles (tested up to {n if n <= limit else limit})"})
    from sitl.sensors.camera import DownwardCamera, attitude_from_acceleration, camera_pose

    cam = DownwardCamera()
    rng = np.random.default_rng(0)
    times = []
    for i in range(100):
        T = camera_pose(np.array([0.01 * i, 0.0, 1.5]), attitude_from_acceleration(np.array([0.3, 0.1, 0.0]), 0.1 * i))
        t = time.perf_counter()
        cam.render(T, rng)
        times.append(time.perf_counter() - t)
    rows.append({"metric": "camera_render_ms_p50", "value": float(np.median(times) * 1e3), "unit": "ms (640x480)"})
    rows.append({"metric": "camera_render_ms_p99", "value": float(np.percentile(times, 99) * 1e3), "unit": "ms"})
    for r in rows:
        print(f"  {r['metric']:34s} {r['value']:10.3f} {r['unit']}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
