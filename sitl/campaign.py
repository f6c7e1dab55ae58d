"""Validation campaigns: many seeded SITL flights of one mission, and their statistical verdict.

A campaign flies one plan (planned once, or per run with ``replan_each``) N times, each run a
``logicflight sitl`` flight of its own (its own ports, folder ``OUT/runs/NNNN`` and processes)
whose disturbances are drawn from the campaign's ranges by :func:`draw_runs`: a steady
horizontal wind of a speed in ``wind_mps`` from a uniform direction, the vehicles' seed
(gusts and telemetry noise, :class:`sitl.vehicle.px4.VehicleConfig`), a start error of up to
``start_error_m`` per vehicle and, where ``faults`` lists alternatives, one of them in turn.
Every run's command line is in its verdict row, so that any run can be flown again exactly.

The runs are executed on Dask distributed: locally (a thread per concurrent flight in this
process; each flight is a process tree of its own) or on a cluster (``cluster``: a scheduler's
address; its workers need logicflight installed and the campaign's folder on a file system
they share). Each run's verdict row is appended to ``OUT/runs.jsonl`` as the run ends, so an
interrupted campaign, started again with the same settings, flies only the runs it lacks (a
campaign stopped by Ctrl-C or SIGTERM first kills the flights it started). A run still going
at its deadline is killed (its whole process group) and counted as an error,
as is a run that ends without a report; errors are neither satisfied nor violated flights.

:func:`write_verdict` writes ``campaign.md`` and ``campaign.png``: the satisfaction rate with
its 95 % Wilson interval, the flown robustness's quantiles and histogram, the worst runs (seed,
deciding atom, fault), outcomes per fault, deadline misses and fallbacks.
"""

from __future__ import annotations

import json
import math
import os
import shlex
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

RUNS_FILE = "runs.jsonl"
CONFIG_FILE = "campaign.json"

_FLYING: set[subprocess.Popen] = set()  # this process's runs in flight (killed if the campaign is stopped)
_FLYING_LOCK = threading.Lock()


class CampaignError(ValueError):
    """A campaign that cannot be run as asked; the message says what is wrong."""


class CampaignConfig(BaseModel):
    """What a campaign flies. Units: m/s, m, s."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    mission: Path  # the mission YAML
    plan: Path | None = None  # fly this plan (the mission's) in every run; None: plan once (or each run)
    runs: int = Field(ge=1)
    seed: int = 0
    wind_mps: tuple[float, float] = (0.0, 0.4)  # steady wind speed range, m/s (direction uniform)
    start_error_m: float = Field(0.0, ge=0.0)
    faults: tuple[str | None, ...] = (None,)  # alternatives, run i flies faults[i % len]
    replan_each: bool = False
    drones: int | None = Field(None, ge=1)
    controller: str = "rampc"
    airframe: str = "default"  # the emulator's (sitl.vehicle.dynamics.AIRFRAMES)
    start_in_s: float = Field(30.0, gt=0)
    flight_timeout_s: float = Field(150.0, gt=0)  # the flight's own stop (logicflight sitl --timeout)
    run_deadline_s: float = Field(240.0, gt=0)  # a run still going then is killed and counted as an error

    @field_validator("wind_mps")
    @classmethod
    def _wind_range(cls, v: tuple[float, float]) -> tuple[float, float]:
        if not (0.0 <= v[0] <= v[1] and np.isfinite(v[1])):
            raise ValueError(f"wind range {v[0]:g}..{v[1]:g}: expected 0 ≤ LO ≤ HI m/s")
        return v

    @field_validator("airframe")
    @classmethod
    def _known_airframe(cls, v: str) -> str:
        from sitl.vehicle.dynamics import AIRFRAMES

        if v not in AIRFRAMES:
            raise ValueError(f"airframe must be one of {', '.join(AIRFRAMES)}, got {v!r}")
        return v

    @model_validator(mode="after")
    def _plan_or_replan(self) -> "CampaignConfig":
        if self.plan is not None and self.replan_each:
            raise ValueError("a plan file and replan_each exclude each other: the plan is flown as it is")
        return self


class RunSpec(BaseModel):
    """One run's draw: its index, the vehicles' seed, the wind (ENU m/s) and the faults."""

    model_config = ConfigDict(frozen=True)

    run: int
    seed: int
    wind_mps: tuple[float, float, float]
    faults: str | None


def draw_runs(cfg: CampaignConfig) -> list[RunSpec]:
    """Every run's disturbances, drawn from ``cfg.seed`` (run i from its own stream, so that a
    campaign of more runs draws the same first ones)."""
    out = []
    for i in range(cfg.runs):
        rng = np.random.default_rng([cfg.seed, i])
        speed, heading = rng.uniform(*cfg.wind_mps), rng.uniform(0.0, 2 * np.pi)
        out.append(RunSpec(run=i, seed=int(rng.integers(2 ** 31)),
                           wind_mps=(round(speed * np.cos(heading), 4), round(speed * np.sin(heading), 4), 0.0),
                           faults=cfg.faults[i % len(cfg.faults)]))
    return out


def run_command(cfg: CampaignConfig, spec: RunSpec, plan: Path | None, run_dir: Path) -> list[str]:
    """The ``logicflight sitl`` command line of one run (``plan``: the plan every run flies)."""
    cmd = ["logicflight", "sitl", str(cfg.mission), "--out", str(run_dir),
           "--seed", str(spec.seed), "--wind=" + ",".join(f"{x:g}" for x in spec.wind_mps),  # "=": it may start with -
           "--start-error", f"{cfg.start_error_m:g}", "--controller", cfg.controller,
           "--start-in", f"{cfg.start_in_s:g}", "--timeout", f"{cfg.flight_timeout_s:g}"]
    if plan is not None:
        cmd += ["--plan", str(plan)]
    if cfg.drones is not None:
        cmd += ["--drones", str(cfg.drones)]
    if spec.faults:
        cmd += ["--faults", spec.faults]
    if cfg.airframe != "default":
        cmd += ["--airframe", cfg.airframe]
    return cmd


def fly_run(cmd: list[str], run_dir: str, deadline_s: float, spec: dict) -> dict:
    """Fly one run (``cmd``: a ``logicflight …`` command line, run by this Python; writing
    into ``run_dir``) and return its verdict row; a run still going after ``deadline_s`` is
    killed with its whole process group (an error). Runs on a Dask worker: plain arguments,
    nothing of the campaign process's state."""
    out = Path(run_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "report.json").unlink(missing_ok=True)  # an interrupted earlier try's
    started = time.monotonic()
    with open(out / "sitl.log", "w") as log:
        argv = [sys.executable, "-m", *cmd] if cmd[0] == "logicflight" else cmd
        proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                start_new_session=True, env=dict(os.environ, PYTHONUNBUFFERED="1"))
        with _FLYING_LOCK:
            _FLYING.add(proc)
        try:
            code = proc.wait(deadline_s)
            hung = False
        except subprocess.TimeoutExpired:
            hung = True
            _kill_group(proc)
            code = proc.returncode
        finally:
            with _FLYING_LOCK:
                _FLYING.discard(proc)
    row = {**spec, "command": shlex.join(cmd), "out": str(out), "wall_s": round(time.monotonic() - started, 1),
           "exit_code": code}
    report = out / "report.json"
    if hung:
        return {**row, "status": "error", "reason": f"still running at the {deadline_s:g} s deadline: killed"}
    if not report.exists():
        tail = (out / "sitl.log").read_text(errors="replace").strip().splitlines()[-1:] or ["no output"]
        return {**row, "status": "error", "reason": f"no report (exit code {code}): {tail[0][:200]}"}
    r = json.loads(report.read_text())
    return {**row, "status": "satisfied" if r["satisfied"] else "violated", "rho_flown": r["rho_flown"],
            "rho_planned": r["rho_planned"], "reason": r["decided_by"], "tube_kept": r["tube_kept"],
            "tube_excess_m": r["tube_excess_m"], "fallbacks": sum(r["fallbacks"].values()),
            "periods": sum(r["periods"].values()), "deadline_misses": sum(r["deadline_misses"].values())}


def _kill_group(proc: subprocess.Popen) -> None:
    """SIGTERM to a run's whole process group (the flight's own stop), then after up to 10 s
    SIGKILL to whatever of the group is left."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return  # nothing of the group left
        try:
            proc.wait(10.0)
        except subprocess.TimeoutExpired:
            pass


def read_rows(out: Path) -> list[dict]:
    """The verdict rows written so far (``OUT/runs.jsonl``), one per finished run."""
    path = Path(out) / RUNS_FILE
    if not path.exists():
        return []
    rows, lines = [], path.read_text().splitlines()
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            if n < len(lines):  # only the last line can be cut short (by a kill while it was written)
                raise CampaignError(f"{path}: line {n} is not a verdict row") from None
    return rows


def _check_resume(cfg: CampaignConfig, out: Path) -> None:
    """Write the campaign's settings, or check them against those of the campaign in ``out``."""
    path = out / CONFIG_FILE
    mine = json.loads(cfg.model_dump_json())
    if path.exists():
        theirs = json.loads(path.read_text())
        differ = sorted(k for k in set(mine) | set(theirs) if k != "runs" and mine.get(k) != theirs.get(k))
        if differ:
            raise CampaignError(f"{out} holds a campaign with other settings ({', '.join(differ)}): "
                                "resume it with the same ones, or use another --out")
    path.write_text(json.dumps(mine, indent=1))


def default_workers(drones: int, cores: int | None = None) -> int:
    """How many flights of ``drones`` drones this machine flies at a time in real time: a core
    per two drones (measured: two 2-drone flights at a time on 2 cores miss no control period,
    ``benchmarks/campaign.py``; one 4-drone flight alone overloads them, docs/benchmarks.md)."""
    return max(1, (cores or os.cpu_count() or 1) // math.ceil(drones / 2))


def run_campaign(cfg: CampaignConfig, out: str | Path, *, workers: int | None = None, cluster: str | None = None,
                 say: Callable[[str], None] = print) -> list[dict]:
    """Fly the campaign's runs that ``out`` lacks, ``workers`` at a time on this machine (default:
    :func:`default_workers`) or on the Dask cluster at ``cluster``; returns every run's row, in
    run order."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    _check_resume(cfg, out)
    rows = read_rows(out)
    (out / RUNS_FILE).write_text("".join(json.dumps(r) + "\n" for r in rows))  # without a line cut short
    done = {r["run"] for r in rows}
    todo = [s for s in draw_runs(cfg) if s.run not in done]
    if done:
        say(f"resuming: {len(done)} runs done, {len(todo)} to fly")
    plan = cfg.plan
    if todo and plan is None and not cfg.replan_each:
        plan = plan_once(cfg, out, say)
    if todo and workers is None and cluster is None:
        from groundstation.mission import load_mission

        workers = default_workers(len(load_mission(cfg.mission, cfg.drones).drones))
        say(f"flying {workers} run{'s' if workers > 1 else ''} at a time (a core per two drones)")
    tasks = [(run_command(cfg, s, plan, out / "runs" / f"{s.run:04d}"), str(out / "runs" / f"{s.run:04d}"),
              cfg.run_deadline_s, json.loads(s.model_dump_json())) for s in todo]
    with open(out / RUNS_FILE, "a") as sink:
        for row in execute(tasks, workers=workers, cluster=cluster):
            sink.write(json.dumps(row) + "\n")
            sink.flush()
            say(f"run {row['run']}: {row['status']}"
                + (f", flown ρ {row['rho_flown']:+.4f}" if "rho_flown" in row else "") + f" — {row['reason']}")
    return sorted(read_rows(out), key=lambda r: r["run"])


def plan_once(cfg: CampaignConfig, out: Path, say: Callable[[str], None]) -> Path:
    """The plan every run flies: planned as a flight plans it, into ``out/plan.json`` (kept for
    a resumed campaign)."""
    from groundstation.mission import load_mission
    from groundstation.plan_file import write_plan
    from sitl.harness import VO_CONTRACTS, flight_tube_floor_m, plan_flight

    path = out / "plan.json"
    if not path.exists():
        mission = load_mission(cfg.mission, cfg.drones)
        floor = flight_tube_floor_m(str(VO_CONTRACTS), "vo", "emulator", cfg.airframe, cfg.controller)
        result = plan_flight(mission, "vo", tube_floor_m=floor, say=say)
        write_plan(result, path)
        say(f"planned {mission.name}: robustness {result.rho:+.4f}; every run flies {path}")
    return path


def execute(tasks: Iterable[tuple], *, workers: int | None = 1, cluster: str | None = None) -> Iterator[dict]:
    """:func:`fly_run` of every task on Dask, yielding the rows as the runs end. Locally: a
    cluster in this process with ``workers`` threads (each run is a process tree of its own)."""
    from dask.distributed import Client, LocalCluster, as_completed

    tasks = list(tasks)
    if not tasks:
        return
    local = None
    if cluster is None:
        local = LocalCluster(n_workers=1, threads_per_worker=workers or 1, processes=False,  # in-process: no ports
                             dashboard_address=None)
    try:
        with Client(local if cluster is None else cluster, timeout=30) as client:
            futures = [client.submit(fly_run, *t, key=f"logicflight-run-{t[3]['run']}-{time.time_ns()}", pure=False)
                       for t in tasks]
            for future in as_completed(futures):
                yield future.result()
    except BaseException:  # stopped (Ctrl-C, SIGTERM): no flight of this machine outlives the campaign
        with _FLYING_LOCK:
            flying = list(_FLYING)
        for proc in flying:
            _kill_group(proc)
        raise
    finally:
        if local is not None:
            local.close()


def wilson_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """The Wilson score interval of a rate k/n (scipy's binomtest); (0, 1) when n is 0."""
    from scipy.stats import binomtest

    if n == 0:
        return 0.0, 1.0
    ci = binomtest(k, n).proportion_ci(confidence_level=confidence, method="wilson")
    return float(ci.low), float(ci.high)


def summarise(rows: list[dict]) -> dict:
    """The campaign's numbers: flights, satisfied, errors, rate and its 95 % interval, flown ρ
    quantiles, deadline misses and fallbacks (shares of all control periods)."""
    flown = [r for r in rows if r["status"] != "error"]
    k = sum(r["status"] == "satisfied" for r in flown)
    rho = np.array([r["rho_flown"] for r in flown])
    periods = sum(r["periods"] for r in flown)
    low, high = wilson_interval(k, len(flown))
    return {"runs": len(rows), "flown": len(flown), "satisfied": k, "errors": len(rows) - len(flown),
            "tube_kept": sum(bool(r.get("tube_kept")) for r in flown),
            "satisfied_rate": k / len(flown) if flown else float("nan"), "ci_low": low, "ci_high": high,
            "rho_quantiles": {f"p{q}": float(np.percentile(rho, q)) for q in (0, 5, 25, 50, 75, 95, 100)} if flown else {},
            "deadline_miss_share": sum(r["deadline_misses"] for r in flown) / periods if periods else float("nan"),
            "fallback_share": sum(r["fallbacks"] for r in flown) / periods if periods else float("nan")}


def write_verdict(cfg: CampaignConfig, rows: list[dict], out: str | Path, worst: int = 5) -> dict:
    """``campaign.md`` and ``campaign.png`` in ``out``; returns :func:`summarise`'s numbers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    s = summarise(rows)
    flown = [r for r in rows if r["status"] != "error"]
    lines = [f"# Campaign: {cfg.mission.name}, {s['runs']} runs", "",
             f"- wind {cfg.wind_mps[0]:g}–{cfg.wind_mps[1]:g} m/s from any direction, start error up to "
             f"{cfg.start_error_m:g} m, seed {cfg.seed}, faults: "
             + ", ".join(f or "none" for f in cfg.faults) + ("; re-planned each run" if cfg.replan_each else ""),
             f"- **satisfied {s['satisfied']} of {s['flown']} flights** ({s['satisfied_rate']:.1%}; 95 % Wilson "
             f"interval {s['ci_low']:.1%}–{s['ci_high']:.1%}); {s['errors']} errors (not counted as flights)",
             f"- every drone inside its plan's tube in {s['tube_kept']} of {s['flown']} flights; deadline misses "
             f"{s['deadline_miss_share']:.3%} of the control periods, fallbacks {s['fallback_share']:.2%}"]
    if flown:
        lines += ["", "| flown ρ | " + " | ".join(s["rho_quantiles"]) + " |",
                  "|---|" + "---|" * len(s["rho_quantiles"]),
                  "| m | " + " | ".join(f"{v:+.4f}" for v in s["rho_quantiles"].values()) + " |"]
    lines += ["", "## Worst runs", "", "| run | seed | status | flown ρ | tube | faults | decided by / reason |",
              "|---|---|---|---|---|---|---|"]
    ranked = sorted(rows, key=lambda r: (r["status"] != "error", r.get("rho_flown", -np.inf)))[:worst]
    for r in ranked:
        rho = f"{r['rho_flown']:+.4f}" if "rho_flown" in r else "-"
        tube = "-" if "tube_kept" not in r else "kept" if r["tube_kept"] else "LEFT by " + ", ".join(
            f"{k} {v:+.3f} m" for k, v in r["tube_excess_m"].items() if v > 0)
        lines.append(f"| {r['run']} | {r['seed']} | {r['status']} | {rho} | {tube} | {r['faults'] or 'none'} "
                     f"| {r['reason']} |")
    lines += ["", "## Per fault", "", "| faults | flights | satisfied | errors | median flown ρ |", "|---|---|---|---|---|"]
    for f in dict.fromkeys(r["faults"] for r in rows):
        these = [r for r in rows if r["faults"] == f]
        ok = [r for r in these if r["status"] != "error"]
        med = f"{np.median([r['rho_flown'] for r in ok]):+.4f}" if ok else "-"
        lines.append(f"| {f or 'none'} | {len(ok)} | {sum(r['status'] == 'satisfied' for r in ok)} | "
                     f"{len(these) - len(ok)} | {med} |")
    if ranked:
        lines += ["", f"Fly run {ranked[0]['run']} again: `{ranked[0]['command']}` (every run's command is in "
                  f"{RUNS_FILE})."]
    (out / "campaign.md").write_text("\n".join(lines) + "\n")
    fig, ax = plt.subplots(figsize=(7, 4))
    if flown:
        ax.hist([r["rho_flown"] for r in flown], bins=max(5, min(30, len(flown) // 2)), color="tab:blue")
    ax.axvline(0.0, color="tab:red", lw=1)
    ax.set_xlabel("flown robustness ρ (exact, true state), m")
    ax.set_ylabel("runs")
    ax.set_title(f"{cfg.mission.name}: {s['satisfied']}/{s['flown']} satisfied")
    fig.tight_layout()
    fig.savefig(out / "campaign.png", dpi=100)
    plt.close(fig)
    return s
