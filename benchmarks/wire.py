"""Benchmark: the fleet link over Zenoh on loopback, drones in separate processes.

    python benchmarks/wire.py [--drones 16] [--seconds 30] [--quick] [--json PATH]

* plan distribution: the ground station (this process, a router session) publishes a signed
  60 s plan at 20 Hz to every drone, 20 rounds; latency = verified receipt in the drone's
  process − publication (same clock), p50/p99 over all receipts;
* state throughput: every drone publishes State at 50 Hz for --seconds; the ground station
  counts what arrives (lost = sent − received) and the end-to-end latency p99;
* per plan: encode + sign, and decode + verify (the drone's gate), in this process.

JSON rows: {"metric": str, "value": float, "unit": str}. --quick: 4 drones, 5 s.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import textwrap
import threading
import time

import numpy as np

# This script is named like the package it measures: keep its own folder off the path.
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]

from wire.links import GroundLink  # noqa: E402
from wire.messages import Plan, State, decode  # noqa: E402
from wire.session import SessionConfig, open_session  # noqa: E402
from wire.signing import Gate, generate_keys, load_private_key, load_public_key, sign  # noqa: E402

ROUNDS = 20

DRONE = textwrap.dedent("""
    import sys, time, numpy as np
    from wire.links import VehicleLink
    from wire.messages import State
    from wire.session import SessionConfig, open_session
    from wire.signing import Gate, load_public_key
    endpoint, vehicle, public, seconds, rounds = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4]), int(sys.argv[5])
    latencies = []
    def on_plan(plan):
        latencies.append(time.time() - float(plan.plan_id.split(":")[1]))
    s = open_session(SessionConfig(mode="client", connect=[endpoint]))
    link = VehicleLink(s, Gate("bench", vehicle, load_public_key(public)), on_plan=on_plan)
    print("ready", flush=True)
    end = time.monotonic() + 60
    while len(latencies) < rounds and time.monotonic() < end:
        time.sleep(0.01)
    sys.stdin.readline()  # the ground station says: start the state stream
    sent, period, t_next = 0, 0.02, time.monotonic()
    stop = t_next + seconds
    z = np.zeros(3)
    while t_next < stop:
        link.publish(State(fleet="bench", vehicle=vehicle, t=time.time(), p_est_m=z, v_est_mps=z, p_ap_m=z,
                           v_ap_mps=z, attitude_q=np.array([1.0, 0, 0, 0]), mode="OFFBOARD", armed=True,
                           plan_version=link.gate.plan_version))
        sent += 1
        t_next += period
        time.sleep(max(0.0, t_next - time.monotonic()))
    time.sleep(0.5)
    print("result", sent, " ".join(f"{x:.6f}" for x in latencies), flush=True)
    link.close()
    s.close()
""")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def bench_plan(S: int = 1201) -> Plan:
    t = np.arange(S) * 0.05
    return Plan(fleet="bench", vehicle="d1", plan_id="pub:0", version=1, t0=time.time(),
                sample_period_s=0.05, t_s=t, p_m=np.random.default_rng(0).normal(size=(S, 3)),
                v_mps=np.zeros((S, 3)), a_mps2=np.zeros((S, 3)), tube_m=np.full(S, 0.1),
                waypoints_t_s=np.arange(61.0), waypoints_p_m=np.zeros((61, 3)), rho=0.2,
                expires=time.time() + 3600)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--drones", type=int, default=16)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json")
    args = ap.parse_args()
    if args.quick:
        args.drones, args.seconds = 4, 5.0
    keydir = tempfile.mkdtemp(prefix="lf-wire-bench-")
    private, public = generate_keys(keydir)
    key, trusted = load_private_key(private), load_public_key(public)

    # per-plan costs, in this process
    plan = bench_plan()
    n = 50
    t0 = time.perf_counter()
    for _ in range(n):
        signed = sign(plan, key)
    sign_ms = (time.perf_counter() - t0) / n * 1e3
    t0 = time.perf_counter()
    for i in range(n):
        g = Gate("bench", "d1", trusted, clock=time.time)
        assert g.accept_plan(signed) is not None
    verify_ms = (time.perf_counter() - t0) / n * 1e3

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    session = open_session(SessionConfig(mode="router", listen=[endpoint]))
    ground = GroundLink(session, "bench", key)
    received: dict[str, int] = {}
    state_latency: list[float] = []
    lock = threading.Lock()

    def on_state(sample):
        message, _ = decode(sample.payload.to_bytes(), State)
        if message is not None:
            with lock:
                received[message.vehicle] = received.get(message.vehicle, 0) + 1
                state_latency.append(time.time() - message.t)

    sub = session.declare_subscriber("bench/v/*/state", on_state)
    procs = [subprocess.Popen([sys.executable, "-c", DRONE, endpoint, f"d{i}", str(public), str(args.seconds),
                               str(ROUNDS)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
             for i in range(1, args.drones + 1)]
    try:
        for p in procs:
            assert p.stdout.readline().strip() == "ready"
        deadline = time.monotonic() + 30
        while len(ground.alive) < args.drones and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.5)
        for r in range(ROUNDS):
            for i in range(1, args.drones + 1):
                plan.vehicle, plan.version, plan.plan_id = f"d{i}", r + 1, f"pub:{time.time():.6f}"
                ground.publish_plan(plan)
            time.sleep(0.05)
        for p in procs:
            p.stdin.write("\n")
            p.stdin.flush()
        results = [p.communicate(timeout=args.seconds + 60)[0] for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    sent, plan_latency = 0, []
    for out in results:
        line = [x for x in out.splitlines() if x.startswith("result")][0].split()
        sent += int(line[1])
        plan_latency += [float(x) for x in line[2:]]
    time.sleep(0.2)
    sub.undeclare()
    ground.close()
    session.close()
    with lock:
        got = sum(received.values())
        lat = np.array(state_latency) * 1e3
    plan_lat = np.array(plan_latency) * 1e3
    rows = [
        {"metric": "plan_latency_ms_p50", "value": float(np.percentile(plan_lat, 50)), "unit": "ms"},
        {"metric": "plan_latency_ms_p99", "value": float(np.percentile(plan_lat, 99)), "unit": "ms"},
        {"metric": "plans_received", "value": float(len(plan_lat)), "unit": f"of {ROUNDS * args.drones}"},
        {"metric": "state_sent", "value": float(sent), "unit": "messages"},
        {"metric": "state_lost", "value": float(sent - got), "unit": "messages"},
        {"metric": "state_latency_ms_p50", "value": float(np.percentile(lat, 50)), "unit": "ms"},
        {"metric": "state_latency_ms_p99", "value": float(np.percentile(lat, 99)), "unit": "ms"},
        {"metric": "plan_sign_ms", "value": sign_ms, "unit": "ms"},
        {"metric": "plan_verify_ms", "value": verify_ms, "unit": "ms"},
        {"metric": "plan_bytes", "value": float(len(signed)), "unit": "bytes"},
    ]
    print(f"Wire over Zenoh on loopback — {args.drones} drone processes, state at 50 Hz for "
          f"{args.seconds:g} s, plan of {plan.t_s.size} samples, {os.cpu_count()} CPUs")
    for r in rows:
        print(f"  {r['metric']:<24} {r['value']:>12.3f} {r['unit']}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    main()
