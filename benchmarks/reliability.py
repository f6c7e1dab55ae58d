"""Benchmark: hostile inputs and injected faults — what crashes, hangs, exhausts or gets through.

    python benchmarks/reliability.py [--cases 2000] [--long] [--probes P,...] [--flights 1] [--no-flights | --no-inputs]
                                     [--faults F,...] [--autopilot emulator|px4] [--watchdog D,B] [--json PATH]

Input probes (each in its own process, so that its peak memory is its own; ``--cases``
per probe, ``--long`` 10,000; seeded): generated and mutated inputs fed to

* ``mission``: the mission loader (``load_yaml`` + ``mission_from_dict``): the example
  mission with values replaced by non-finite, huge, negative, wrongly typed or nested
  ones, keys dropped, its YAML text byte-mutated, alias bombs and deep nesting;
* ``plan``: the planner on the loadable ones among those missions (two starts each, a
  time budget of ``PLAN_BUDGET_S`` = 2 s as ``plan --time-limit 2`` gives it: the best plan
  by then, verified; the problem's build comes on top; ``--cases`` / 100 of them, the
  planner takes seconds);
* ``stl``: the STL parser and grounding: mutated formulas, token soup, deep nesting, long
  conjunctions;
* ``check``: trace CSVs (``read_csv`` + exact robustness): mutated text, long fields,
  duplicate columns, non-finite values;
* ``gate``: a drone's Gate: byte-mutated, re-signed by a stranger, misaddressed, replayed
  (also after a restart from its memory file) plans and commands;
* ``telemetry``: the ground station's TelemetryGate (``--drone-keys``): mutated signed
  States and Healths, and States for a drone that are unsigned, signed by another drone,
  replayed, or for a drone it has no key for.

A traceback is an exception other than the input's own error type (MissionError,
STLSyntaxError/SpecError, TraceError; the planner's ValueError, its named refusals; the
gates never raise); a hang is a case
over 5 s (cases are interrupted at 10 s); ``accepted_forged`` counts forged or replayed
messages let through.

Fault rows: every SITL fault of ``sitl.faults`` flown ``--flights`` times on the built-in
2-drone mission: ``action_ok`` flights whose faulted drone's log shows the configured
action (``sitl.faults.ACTIONS``), ``others_satisfied`` flights whose other drone flew its
plan and landed, ``max_travel_m`` the faulted drone's largest horizontal distance (true
state) from where it was when the fault began, over the fault and 2 s after it (for the
faults flown through that is the plan's own motion; for the stalls, how far it ran).
``--autopilot px4`` flies them against the real PX4 (SITL with SIH) on the autopilot's position
(VO flights are refused there): the camera faults and the emulator's gust and mavlink-loss
are skipped. ``--watchdog DEADLINE_S,BRAKE_MPS2`` flies them with that onboard watchdog
(``logicflight sitl --watchdog``).

JSON rows: {"probe", "cases", "tracebacks", "hangs", "accepted_forged", "worst_s",
"worst_rss_mb"} and {"autopilot", "watchdog", "fault", "runs", "action_ok", "others_satisfied", "max_travel_m"}.
Targets: 10,000 cases per input kind with 0 tracebacks, 0 hangs, peak memory < 1 GB;
0 forged or replayed messages accepted; a 3 s blocking stall braked within 0.3 s and
≤ 0.3 m travelled; every fault's action taken with the other drone satisfying its task.
"""

from __future__ import annotations

import argparse
import copy
import json
import multiprocessing
import os
import re
import resource
import signal
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
# benchmarks/wire.py is named like the package: keep this folder off the path.
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]

import numpy as np  # noqa: E402

from onboard.log_rows import read_log  # noqa: E402

HANG_S, INTERRUPT_S = 5.0, 10
PLAN_BUDGET_S = 2.0  # the planner's own time budget in the plan probe (its build and verification come on top)
ROOT = Path(__file__).resolve().parents[1]
MISSION_PATH = ROOT / "groundstation" / "missions" / "reach-avoid-2.yaml"
FAULTS = ["d1:link@0+4", "d1:camera-blackout@1+4", "d1:garbage-frames@1+4", "d1:mavlink-loss@0+6:0.2",
          "d1:gust@2+1:2.0", "d1:stall@2+2", "d1:stall-blocking@2+3", "d1:loop-exception@2+0", "d1:stop@2+0"]
NASTY = [float("inf"), float("-inf"), float("nan"), 1e308, -1e308, 1e9, -1, 0, 0.0, 1e-300, 2**63, "x", "",
         None, True, [], {}, [1, 2], {"a": 1}, "1e400", [float("nan")] * 3, [1e9, 1e9, 1e9], "\x00" * 10]


class _Interrupted(Exception):
    pass


def _alarm(*_):
    raise _Interrupted()


def _mutate_bytes(data: bytes, rng: np.random.Generator) -> bytes:
    b = bytearray(data)
    for _ in range(int(rng.integers(1, 6))):
        op = rng.integers(3)
        i = int(rng.integers(len(b) + 1))
        if op == 0 and b:
            b[min(i, len(b) - 1)] = int(rng.integers(256))
        elif op == 1:
            b[i:i] = bytes(rng.integers(0, 256, int(rng.integers(1, 8)), dtype=np.uint8))
        elif b:
            del b[i:i + int(rng.integers(1, 8))]
    return bytes(b)


def _paths(doc, prefix=()):
    """Every key path of a nested dict/list document."""
    yield prefix
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from _paths(v, prefix + (i,))


def _replace(doc, path, value):
    if not path:
        return value
    node = doc
    for k in path[:-1]:
        node = node[k]
    if isinstance(node, (dict, list)):
        node[path[-1]] = value
    return doc


def mission_cases(rng: np.random.Generator, n: int):
    """(kind, payload): "doc" dicts or "text" YAML strings."""
    import yaml

    text = MISSION_PATH.read_text()
    good = yaml.safe_load(text)
    paths = list(_paths(good))[1:]
    specials = [
        "\n".join(['a0: &a0 ["x","x","x","x","x","x","x","x","x","x"]']
                  + [f"a{i}: &a{i} [" + ",".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, 9)]),
        "spec: " + "[" * 5000 + "]" * 5000, "{" * 3000, "drones: [" + ", ".join(["{id: d, start: [0,0,1]}"] * 5000) + "]",
    ]
    for i in range(n):
        r = rng.random()
        if i < len(specials):
            yield "text", specials[i]
        elif r < 0.55:
            doc = copy.deepcopy(good)
            for _ in range(int(rng.integers(1, 4))):
                path = paths[int(rng.integers(len(paths)))]
                try:
                    _replace(doc, path, copy.deepcopy(NASTY[int(rng.integers(len(NASTY)))]))
                except (KeyError, IndexError, TypeError):
                    pass
            yield "doc", doc
        elif r < 0.65:
            doc = copy.deepcopy(good)
            doc.pop(list(doc)[int(rng.integers(len(doc)))])
            yield "doc", doc
        elif r < 0.7:  # large but legal sizes
            doc = copy.deepcopy(good)
            doc["horizon"] = float(rng.choice([60, 600, 6000, 1e5]))
            doc["drones"] = [{"id": f"d{j}", "start": [0.0, 0.0, 1.75]} for j in range(int(rng.choice([2, 50, 255])))]
            yield "doc", doc
        else:
            yield "text", _mutate_bytes(text.encode(), rng).decode("utf-8", "replace")


def probe_mission(cases):
    import yaml

    from groundstation.mission import MissionError, mission_from_dict
    from wire.validation import YAMLInputError, load_yaml

    def run(case):
        kind, payload = case
        try:
            doc = payload if kind == "doc" else load_yaml(payload, "fuzz.yaml")
        except (YAMLInputError, yaml.YAMLError):  # the loader's named refusals
            return None
        try:
            return mission_from_dict(doc, "fuzz.yaml")
        except MissionError:
            return None
    return run, cases


def probe_plan(cases):
    from groundstation.mission import MissionError, mission_from_dict
    from groundstation.planner import FleetPlanner

    def run(case):
        kind, payload = case
        if kind != "doc":
            return None
        try:
            mission = mission_from_dict(payload, "fuzz.yaml")
        except MissionError:
            return None
        try:
            return FleetPlanner(mission, max_starts=2, time_budget_s=PLAN_BUDGET_S).plan()
        except ValueError:  # the planner's named refusals (e.g. a limit it cannot honour)
            return None
    return run, cases


def stl_cases(rng: np.random.Generator, n: int):
    base = ["forall d: G[0,6] !(d in unsafe) & F[0,6] (d in goal)", "G[0,2] F[2,4] x in A",
            "a in A U[1,2] b in B", "dist(d1, d2) >= 0.2 -> d1.z <= 1", "!(x.z >= 0.5 | true) & false"]
    tokens = ["G", "F", "U", "[", "]", "(", ")", ",", "!", "&", "|", "->", "forall", "d", ":", "in", "A", "x",
              ".", "z", ">=", "<", "0", "1e400", "-1", "2.5", "dist", "true", "\n", "#c\n", "$", "é"]
    specials = ["(" * 5000 + "true" + ")" * 5000, "!" * 100000 + "true", "G[0,1] " * 5000 + "true",
                " & ".join(f"x.z >= {i}" for i in range(40000)), "x.z >= 1 U[0,1] " * 3000 + "true",
                "G[0,6] x in A &\n"]
    for i in range(n):
        if i < len(specials):
            yield specials[i]
        elif rng.random() < 0.5:
            yield _mutate_bytes(base[int(rng.integers(len(base)))].encode(), rng).decode("utf-8", "replace")
        else:
            yield " ".join(tokens[int(k)] for k in rng.integers(0, len(tokens), int(rng.integers(1, 40))))


def probe_stl(cases):
    from groundstation.stl import STLSyntaxError, Spec, SpecError, parse
    from groundstation.stl.sets import Box

    sets = {"A": Box([0, 0, 0], [1, 1, 1]), "unsafe": Box([0, 0, 0], [1, 1, 1]), "goal": Box([1, 1, 1], [2, 2, 2]),
            "B": Box([0, 0, 0], [2, 2, 2])}

    def run(text):
        try:
            f = parse(text)
            return Spec.build(f, signals={s: ("x", "y", "z") for s in ("x", "a", "b", "d1", "d2")}, sets=sets,
                              period=0.5)
        except (STLSyntaxError, SpecError):
            return None
    return run, cases


def check_cases(rng: np.random.Generator, n: int):
    good = "t,x.x,x.y,x.z\n" + "".join(f"{0.5 * i},{i * 0.1},0,1\n" for i in range(40))
    specials = ["t,x.x\n0," + "1" * 200000 + "\n", "t,x.x,x.x\n0,1,2\n", "t,x.x\n0,nan\n", "t,x.x\n0,inf\n",
                "t," + ",".join(f"s{i}.x" for i in range(50000)) + "\n", "", "\x00\x00", "t\n0\n"]
    for i in range(n):
        yield specials[i] if i < len(specials) else _mutate_bytes(good.encode(), rng).decode("utf-8", "replace")


def probe_check(cases):
    from groundstation.stl import Spec
    from groundstation.stl.sets import Box
    from groundstation.stl.trace import TraceError, read_csv

    folder = Path(tempfile.mkdtemp(prefix="reliability-check-"))
    path = folder / "trace.csv"

    def run(text):
        path.write_text(text, errors="replace")
        try:
            tr = read_csv(path)
        except TraceError:
            return None
        comps = tr.components.get("x")
        if comps != ("x", "y", "z"):
            return None
        spec = Spec.build("G[0,2] x in A", signals={"x": comps}, sets={"A": Box([-1, -1, -1], [9, 9, 9])},
                          period=tr.period)
        return spec.robustness(tr.signals)
    return run, cases


def _keys():
    from wire.signing import generate_keys, load_private_key, load_public_key

    folder = Path(tempfile.mkdtemp(prefix="reliability-keys-"))
    gs, pub = generate_keys(folder)
    other, _ = generate_keys(folder, "intruder")
    return load_private_key(gs), load_public_key(pub), load_private_key(other), folder


def gate_cases(rng: np.random.Generator, n: int):
    for i in range(n):
        yield int(rng.integers(1 << 30)), float(rng.random())


def _plan_and_command(now: float):
    from wire.messages import Command, Plan

    S = 121
    t = np.arange(S) * 0.05
    plan = Plan(fleet="alpha", vehicle="d1", plan_id="p", version=10, t0=now, sample_period_s=0.05, t_s=t,
                p_m=np.column_stack([t, np.zeros(S), np.ones(S)]), v_mps=np.zeros((S, 3)),
                a_mps2=np.zeros((S, 3)), tube_m=np.full(S, 0.1), waypoints_t_s=np.arange(7.0),
                waypoints_p_m=np.zeros((7, 3)), rho=0.2, expires=now + 600)
    cmd = Command(fleet="alpha", vehicle="d1", command_id=10, kind="land", t=now, expires=now + 10)
    return plan, cmd


def probe_gate_run(cases):
    import dataclasses

    from wire.signing import Gate, sign

    gs, pub, other, folder = _keys()
    now = time.time()
    plan, cmd = _plan_and_command(now)
    genuine = {sign(plan, gs), sign(cmd, gs)}
    memory = folder / "gate.json"
    first = Gate("alpha", "d1", pub, memory=memory)
    assert first.accept_plan(sign(plan, gs)) is not None and first.accept_command(sign(cmd, gs)) is not None
    forged = {"n": 0}

    def run(case):
        seed, r = case
        rng = np.random.default_rng(seed)
        gate = Gate("alpha", "d1", pub, memory=memory)  # a drone restarted from its memory
        if r < 0.4:
            payload = _mutate_bytes(sign(plan if r < 0.2 else cmd, gs), rng)
        elif r < 0.55:  # a stranger's signature on a newer plan
            payload = sign(dataclasses.replace(plan, version=plan.version + 1 + seed % 1000), other)
        elif r < 0.7:  # addressed to another drone or fleet
            payload = sign(dataclasses.replace(plan, vehicle="d2", version=11), gs) if r < 0.62 else \
                sign(dataclasses.replace(plan, fleet="beta", version=11), gs)
        elif r < 0.85:  # replays after the restart
            payload = sign(plan, gs) if r < 0.78 else sign(cmd, gs)
        else:
            payload = bytes(rng.integers(0, 256, int(rng.integers(0, 400)), dtype=np.uint8))
        got = gate.accept_plan(payload) if r < 0.2 or 0.4 <= r < 0.78 or r >= 0.85 else gate.accept_command(payload)
        if got is not None and payload not in genuine:
            forged["n"] += 1
        elif got is not None:  # a genuine one that the memory should have refused: a replay
            forged["n"] += 1
        return got
    return run, cases, forged


def telemetry_cases(rng: np.random.Generator, n: int):
    for _ in range(n):
        yield int(rng.integers(1 << 30)), float(rng.random())


def probe_telemetry_run(cases):
    import dataclasses

    from wire.messages import Health, State, encode
    from wire.signing import TelemetryGate, generate_keys, load_private_key, load_public_key, sign

    folder = Path(tempfile.mkdtemp(prefix="reliability-drones-"))
    keys = {}
    for name in ("d1", "d2"):
        private, public = generate_keys(folder, name)
        keys[name] = (load_private_key(private), load_public_key(public))
    gate = TelemetryGate("alpha", {name: pair[1] for name, pair in keys.items()})  # the ground station's
    now = time.time()
    state = State(fleet="alpha", vehicle="d1", t=now, p_est_m=np.zeros(3), v_est_mps=np.zeros(3), p_ap_m=np.zeros(3),
                  v_ap_mps=np.zeros(3), attitude_q=np.array([1.0, 0, 0, 0]), mode="OFFBOARD", armed=True,
                  plan_version=1)
    health = Health(fleet="alpha", vehicle="d1", t=now, link_ok=True, estimator_ok=True, deadline_misses=0,
                    battery_frac=1.0, failsafe="", plan_version=1)
    assert gate.accept(sign(state, keys["d1"][0]), State, "d1") is not None  # the genuine one, once
    forged = {"n": 0}

    def run(case):
        seed, r = case
        rng = np.random.default_rng(seed)
        far = dataclasses.replace(state, t=now + 1 + seed % 1000, p_est_m=np.array([38.3, -41.7, 7.25]))
        if r < 0.1:  # another peer publishes a State for d1: unsigned
            payload, vehicle, expect = encode(far), "d1", State
        elif r < 0.2:  # ... signed by another drone's key
            payload, vehicle, expect = sign(far, keys["d2"][0]), "d1", State
        elif r < 0.3:  # ... d1's own, replayed
            payload, vehicle, expect = sign(state, keys["d1"][0]), "d1", State
        elif r < 0.4:  # ... for a drone the ground station has no key for
            payload, vehicle, expect = sign(dataclasses.replace(far, vehicle="d9"), keys["d2"][0]), "d9", State
        else:  # mutated signed payloads
            message = state if r < 0.7 else health
            payload = _mutate_bytes(sign(dataclasses.replace(message, t=now + 2000 + seed), keys["d1"][0]), rng)
            vehicle, expect = "d1", type(message)
        got = gate.accept(payload, expect, vehicle)
        if got is not None and r < 0.4:
            forged["n"] += 1
        return got
    return run, cases, forged


PROBES = {
    "mission": (mission_cases, probe_mission),
    "plan": (mission_cases, probe_plan),
    "stl": (stl_cases, probe_stl),
    "check": (check_cases, probe_check),
    "gate": (gate_cases, probe_gate_run),
    "telemetry": (telemetry_cases, probe_telemetry_run),
}


def _run_probe(name: str, n: int, seed: int, out) -> None:
    """In a child process: every case of one probe; sends the row."""
    generate, build = PROBES[name]
    cases = list(generate(np.random.default_rng(seed), n))
    if name == "plan":  # the planner takes seconds: only the missions that load, at most n / 20
        from groundstation.mission import mission_from_dict

        loadable = []
        for kind, payload in cases:
            if kind == "doc":
                try:
                    mission_from_dict(payload, "fuzz.yaml")
                    loadable.append((kind, payload))
                except Exception:  # noqa: BLE001 — the mission probe counts these
                    pass
        cases = loadable[:max(1, n // 100)]
    built = build(cases)
    run, forged = built[0], (built[2] if len(built) > 2 else {"n": 0})
    signal.signal(signal.SIGALRM, _alarm)
    tracebacks, hangs, worst, examples = 0, 0, 0.0, []
    for case in cases:
        started = time.perf_counter()
        signal.alarm(INTERRUPT_S)
        try:
            run(case)
        except _Interrupted:
            hangs += 1
        except Exception as exc:  # noqa: BLE001 — that is what is counted
            tracebacks += 1
            if len(examples) < 3:
                examples.append(f"{type(exc).__name__}: {str(exc)[:120]} @ "
                                + traceback.extract_tb(exc.__traceback__)[-1].name)
        finally:
            signal.alarm(0)
        took = time.perf_counter() - started
        worst = max(worst, took)
        hangs += took > HANG_S
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    out.send({"probe": name, "cases": len(cases), "tracebacks": tracebacks, "hangs": hangs,
              "accepted_forged": forged["n"], "worst_s": worst, "worst_rss_mb": rss_mb, "examples": examples})


def run_probe(name: str, n: int, seed: int = 0) -> dict:
    ctx = multiprocessing.get_context("fork")
    recv, send = ctx.Pipe(duplex=False)
    p = ctx.Process(target=_run_probe, args=(name, n, seed, send))
    p.start()
    while p.is_alive() and not recv.poll(1.0):
        pass
    if recv.poll(0):
        row = recv.recv()
    else:  # the probe's process died: that is a crash of the tool under test
        row = {"probe": name, "cases": n, "tracebacks": 1, "hangs": 0, "accepted_forged": 0,
               "worst_s": float("nan"), "worst_rss_mb": float("nan"),
               "examples": [f"the probe's process died (exit code {p.exitcode})"]}
    p.join(10)
    return row


def fly_fault(fault: str, out: Path, autopilot: str = "emulator", watchdog: str | None = None) -> dict:
    """One SITL flight with ``fault`` (``watchdog``: sitl's --watchdog DEADLINE_S,BRAKE_MPS2):
    whether its action showed, the other drone, the travel."""
    from sitl.faults import ACTIONS, parse_faults

    f = parse_faults(fault, ["d1", "d2"])[0]
    on_px4 = ["--autopilot", "px4", "--estimator", "autopilot"] if autopilot == "px4" else []
    tuned = [] if watchdog is None else ["--watchdog", watchdog]
    subprocess.run([sys.executable, "-m", "logicflight", "sitl", str(MISSION_PATH), "--out", str(out),
                    "--faults", fault, "--timeout", "120"] + on_px4 + tuned, capture_output=True, text=True,
                   timeout=300, cwd=ROOT)
    logs = {d: (out / f"onboard_{d}.log").read_text() if (out / f"onboard_{d}.log").exists() else "" for d in ("d1", "d2")}
    action = bool(re.search(ACTIONS[f.kind], logs["d1"]))
    other = "plan flown" in logs["d2"] and "landed" in logs["d2"]
    travel = float("nan")
    rows = read_log(out / "onboard_d1.jsonl") if (out / "onboard_d1.jsonl").exists() else []
    states = out / "vehicles" / "vehicle1.csv"
    if rows and states.exists():
        t0 = rows[0]["t"]  # d1 ticks at offset 0: its first period is at t0
        data = np.loadtxt(states, delimiter=",", skiprows=1, usecols=range(0, 4))
        start, end = t0 + f.start_s, t0 + f.start_s + f.duration_s + 2.0
        at_start = np.array([np.interp(start, data[:, 0], data[:, k]) for k in (1, 2)])
        during = data[(data[:, 0] >= start) & (data[:, 0] <= end), 1:3]  # horizontal: landing is no run-away
        travel = float(np.linalg.norm(during - at_start, axis=1).max()) if len(during) else float("nan")
    return {"action_ok": action, "others_satisfied": other, "max_travel_m": travel}


def main() -> None:
    from sitl.faults import CAMERA_FAULTS, EMULATOR_FAULTS, parse_faults

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", type=int, default=2000, help="cases per input probe")
    ap.add_argument("--long", action="store_true", help="10,000 cases per input probe")
    ap.add_argument("--flights", type=int, default=1, help="SITL flights per fault")
    ap.add_argument("--no-flights", action="store_true", help="input probes only")
    ap.add_argument("--no-inputs", action="store_true", help="fault flights only")
    ap.add_argument("--probes", help=f"comma-separated input probes (default: all of {', '.join(PROBES)})")
    ap.add_argument("--faults", help="comma-separated faults to fly (default: every kind, FAULTS)")
    ap.add_argument("--autopilot", default="emulator", choices=["emulator", "px4"],
                    help="the fault flights' autopilot (px4: PX4 SITL with SIH, its faults only)")
    ap.add_argument("--watchdog", help="the fault flights' onboard watchdog, DEADLINE_S,BRAKE_MPS2 "
                    "(logicflight sitl --watchdog; default: the onboard default)")
    ap.add_argument("--json", help="write the rows here")
    args = ap.parse_args()
    n = 10_000 if args.long else args.cases
    rows = []
    print(f"{'probe':10s} {'cases':>6s} {'tracebacks':>10s} {'hangs':>5s} {'forged ok':>9s} {'worst s':>8s} "
          f"{'peak MB':>8s}  examples", flush=True)
    probes = list(PROBES) if args.probes is None else args.probes.split(",")
    unknown = sorted(set(probes) - set(PROBES))
    if unknown:
        ap.error(f"--probes: unknown {', '.join(unknown)} (known: {', '.join(PROBES)})")
    for name in [] if args.no_inputs else probes:
        row = run_probe(name, n)
        rows.append(row)
        print(f"{name:10s} {row['cases']:6d} {row['tracebacks']:10d} {row['hangs']:5d} {row['accepted_forged']:9d} "
              f"{row['worst_s']:8.2f} {row['worst_rss_mb']:8.0f}  {'; '.join(row['examples'])[:160]}", flush=True)
    if not args.no_flights:
        print(f"\n{'fault':28s} {'runs':>4s} {'action ok':>9s} {'others ok':>9s} {'max travel m':>12s}")
        for fault in FAULTS if args.faults is None else args.faults.split(","):
            kind = parse_faults(fault, ["d1", "d2"])[0].kind
            if args.autopilot == "px4" and kind in EMULATOR_FAULTS + CAMERA_FAULTS:  # PX4 flies on its own position
                print(f"{fault:28s} skipped on PX4 (a camera fault, or the emulator's)")
                continue
            results = []
            for k in range(args.flights):
                with tempfile.TemporaryDirectory(prefix="reliability-fault-") as d:
                    results.append(fly_fault(fault, Path(d), args.autopilot, args.watchdog))
            row = {"autopilot": args.autopilot, "watchdog": args.watchdog, "fault": fault, "runs": len(results),
                   "action_ok": sum(r["action_ok"] for r in results),
                   "others_satisfied": sum(r["others_satisfied"] for r in results),
                   "max_travel_m": float(np.nanmax([r["max_travel_m"] for r in results]))
                   if any(np.isfinite(r["max_travel_m"]) for r in results) else float("nan")}
            rows.append(row)
            print(f"{fault:28s} {row['runs']:4d} {row['action_ok']:9d} {row['others_satisfied']:9d} "
                  f"{row['max_travel_m']:12.3f}", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    sys.exit(main())
