"""The ``logicflight`` command line: one subcommand per job.

Exit codes: 0 success (for ``check``: the trace satisfies the spec), 1 a computed "no"
(the trace violates the spec, the plan does not satisfy), 2 bad input (the message says
which file, line or field and what was expected).
"""

from __future__ import annotations

import math
import signal
import sys
import time
from pathlib import Path
from typing import Literal, Optional

import numpy as np
import typer

app = typer.Typer(
    name="logicflight",
    help="STL mission planning and contract-driven flight for MAVLink fleets.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _print_version(value: bool) -> None:
    if value:
        from importlib.metadata import version

        typer.echo(f"logicflight {version('logicflight')}")
        raise typer.Exit(0)


@app.callback()
def _main(_version: bool = typer.Option(False, "--version", "-V", callback=_print_version, is_eager=True,
                                        help="Print the version and exit.")) -> None:
    """STL mission planning and contract-driven flight for MAVLink fleets."""


def _fail(message: str, code: int = 2) -> None:
    """Print ``error: message`` on stderr and exit (2: bad input; 3: an internal error)."""
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


def _load_spec_text(spec: str, sets_file: Optional[Path]):
    """SPEC is formula text, a text file holding a formula, a mission file (its full
    formula, separation shorthand included), or a YAML file with spec/sets.
    Returns (formula text or formula, sets)."""
    from groundstation.stl import set_from_dict

    sets: dict = {}
    text = spec
    path = Path(spec)
    if len(spec) < 4096 and path.is_file():
        if path.suffix in (".yaml", ".yml"):
            doc = _read_yaml(path)
            if "drones" in doc:  # a mission: the same formula the planner plans for
                from groundstation.mission import MissionError, mission_from_dict

                try:
                    mission = mission_from_dict(doc, str(path))
                except MissionError as e:
                    _fail(str(e))
                text, sets = mission.formula, dict(mission.sets)
            elif "spec" not in doc:
                _fail(f"{path}: no 'spec' key (the STL formula)")
            else:
                text = str(doc["spec"])
                sets.update(_sets_from(doc.get("sets", {}), path, set_from_dict))
        else:
            text = path.read_text()
    if sets_file is not None:
        sets.update(_sets_from(_read_yaml(sets_file).get("sets", {}), sets_file, set_from_dict))
    return text, sets


def _read_yaml(path: Path) -> dict:
    import yaml

    from wire.validation import YAMLInputError, load_yaml_file

    try:
        doc = load_yaml_file(path)
    except OSError as e:
        _fail(f"{path}: cannot read ({e.strerror})")
    except YAMLInputError as e:
        _fail(str(e))
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        _fail(f"{path}:{where}: not valid YAML ({getattr(e, 'problem', e)})")
    if not isinstance(doc, dict):
        _fail(f"{path}: expected a mapping at the top level")
    return doc


def _sets_from(raw, path: Path, set_from_dict) -> dict:
    if not isinstance(raw, dict):
        _fail(f"{path}: 'sets' must map set names to set definitions")
    out = {}
    for name, body in raw.items():
        try:
            out[str(name)] = set_from_dict(body)
        except ValueError as e:
            _fail(f"{path}: sets.{name}: {e}")
    return out


Solver = Literal["slp", "slp-joint", "slp-blocks", "ipopt"]
SOLVER_HELP = ("slp: sequential LP on the exact robustness (slp-joint up to 4 drones, else slp-blocks: a few "
               "drones at a time); ipopt: the smooth NLP. A plan that does not satisfy is tried with the other.")
AUTOPILOT_HELP = ("emulator (the project's emulated PX4, fast) or px4 (the real PX4 SITL with its SIH simulator: "
                  "$PX4_SITL_DIR, else the bundled build in ../shared/px4-sitl).")
POSITION_SOURCE_HELP = ("With --autopilot px4: what EKF2 flies on, mocap (a motion-capture system: SIH's ground truth "
                        "with 2 mm noise as ODOMETRY) or gps (SIH's simulated GPS: decimetres).")


@app.command()
def check(
    spec: str = typer.Argument(..., help="STL formula, or a file: formula text, or YAML with 'spec' and 'sets'."),
    trace: Path = typer.Argument(..., help="CSV with a 't' column (s) and <signal>.<component> columns."),
    sets: Optional[Path] = typer.Option(None, "--sets", help="YAML file with a 'sets' mapping."),
) -> None:
    """Print the exact robustness of a logged trace and the sub-formula that decides it.

    Example: logicflight check "G[0,6] dist(d1, d2) >= 0.2" flight.csv
    """
    from groundstation.stl import Spec, STLSyntaxError, SpecError
    from groundstation.stl.exact import explain
    from groundstation.stl.trace import TraceError, read_csv

    try:
        text, set_map = _load_spec_text(spec, sets)
        tr = read_csv(trace)
        compiled = Spec.build(text, signals=tr.components, sets=set_map, period=tr.period)
        rho = compiled.robustness(tr.signals)
        chain = explain(compiled, tr.signals)
    except (STLSyntaxError, SpecError) as e:
        _fail(f"spec: {e}")
    except (TraceError, ValueError) as e:
        _fail(str(e))
    verdict = "satisfied" if rho > 0 else "VIOLATED"
    typer.echo(f"robustness: {rho:.6g}  ({verdict})")
    typer.echo(f"trace: {tr.signals[next(iter(tr.signals))].shape[0]} samples every {tr.period:g} s")
    typer.echo("decided by:")
    for step in chain:
        typer.echo(f"  t = {tr.t0 + step.time_s:8.3f} s  ρ = {step.value:+.6g}  {step.formula}")
    raise typer.Exit(0 if rho > 0 else 1)


def _plan_and_report(mission, *, mode: str, out: Optional[Path], csv: Optional[Path],
                     allow_violating: bool, live: bool = True, qgc: Optional[Path] = None,
                     plot: Optional[Path] = None, replan: tuple | None = None,
                     solver: str = "slp", bounds: bool = False, tube_floor_m: float = 0.0,
                     time_budget_s: float | None = None) -> bool:
    """Plan a mission, print progress and the per-drone table, write the requested files;
    with ``bounds``, each drone's best possible own-task robustness too (MILP); with
    ``tube_floor_m``, every drone's tube at least that wide (or say where it cannot be)."""
    from rich.console import Console
    from rich.table import Table

    from groundstation.plan_file import write_plan, write_reference_csv
    from groundstation.planner import FleetPlanner, plan_with_fallback
    from logicflight.status_line import status_writer

    show = status_writer(sys.stderr) if live else None
    started = time.perf_counter()
    if show is not None:
        show(f"planning {mission.name}: building the {solver} problem")

    def progress(name: str, it: int, objective: float, best: float, start: int, starts: int) -> None:
        what = "smooth robustness" if name == "ipopt" else "exact robustness (sampled)"
        step = {"ipopt": "IPOPT iteration", "slp-blocks": "block solve"}.get(name, "LP")
        show(f"planning: {time.perf_counter() - started:.1f} s, {name} start {start}/{starts}, {step} {it}: "
             f"{what} {objective:+.4f}, best exact (sampled) {best:+.4f}")

    def say(line: str) -> None:
        if show is not None:
            show("")  # end the status line first
        typer.echo(line)

    try:
        floors = {d.id: tube_floor_m for d in mission.drones} if tube_floor_m > 0 else None
        if replan is None:
            planner, plan = plan_with_fallback(mission, mode=mode, solver=solver, time_budget_s=time_budget_s,
                                               progress=progress if live else None, say=say, tube_floor_m=floors)
        else:
            planner = FleetPlanner(mission, mode=mode, solver=solver, tube_floor_m=floors, time_budget_s=time_budget_s,
                                   progress=None if not live else (lambda *a: progress(solver, *a)))
            plan = planner.replan(*replan)
    except ValueError as e:  # replanning inputs that do not fit the mission
        if show is not None:
            show("")
        _fail(str(e))
    finally:
        if show is not None:
            show("")
    best_possible = _own_task_bounds(planner) if bounds else {}
    table = Table(title=f"{mission.name}: {len(mission.drones)} drone(s), {mission.trajectory}, mode {mode}")
    for col in ("drone", "sysid", "ρ own") + (("ρ own ≤",) if bounds else ()) + (
            "max |v| m/s", "max |a| m/s²", "min separation m"):
        table.add_column(col, justify="right")
    for d in plan.drones:
        sep = "-" if not np.isfinite(d.min_separation) else f"{d.min_separation:.3f}"
        own = "-" if not np.isfinite(d.rho_own) else f"{d.rho_own:+.4f}"
        bound = () if not bounds else (
            (f"{best_possible[d.id]:+.4f}",) if isinstance(best_possible[d.id], float) else ("-",))
        table.add_row(d.id, str(d.sysid), own, *bound, f"{d.v_used.max():.3f}", f"{d.a_used.max():.3f}", sep)
    Console().print(table)
    for drone, b in best_possible.items():
        if isinstance(b, str):
            typer.echo(f"  {drone}: no bound: {b}")
        elif b <= 0:
            typer.echo(f"infeasible: no plan can satisfy {drone}'s own task: its robustness is at most {b:+.4f} m "
                       "(MILP over every trajectory within its limits)")
    verdict = "satisfied" if plan.satisfied else "NOT satisfied"
    typer.echo(f"robustness (continuous-time lower bound): {plan.rho:+.4f}  ({verdict})")
    smooth = (f", smooth {plan.rho_smooth:+.4f}, δ_φ {plan.delta:.4f}" if np.isfinite(plan.rho_smooth) else "")
    typer.echo(f"  sampled at {1 / mission.sample_period:g} Hz {plan.rho_sampled:+.4f}, "
               f"dense ×10 {plan.rho_dense:+.4f}{smooth}")
    formula, t_s, value = plan.decided_by[-1]
    typer.echo(f"  decided by {plan.decided_by[1][0] if len(plan.decided_by) > 1 else formula}")
    typer.echo(f"    at t = {t_s:.3f} s: {formula}  (ρ = {value:+.4f})")
    typer.echo(f"  {plan.status if planner.solver != 'ipopt' else 'IPOPT ' + plan.status}, {plan.iterations} iterations, "
               f"{plan.starts} start(s); "
               f"solve {plan.solve_s:.2f} s, build {plan.build_s:.2f} s")
    if plan.tube_floor_m:
        typer.echo(f"  tubes ≥ their floor ({', '.join(f'{k} {v:.3f} m' for k, v in plan.tube_floor_m.items())}): "
                   + ("yes" if plan.floor_met else f"NO: {plan.floor_failure()}"))
    if not plan.satisfied and not allow_violating:
        typer.echo("the plan does not satisfy the spec: no files written (--allow-violating writes them)",
                   err=True)
        return False
    if not plan.floor_met and not allow_violating:
        typer.echo("the plan leaves a drone less tube than its floor: no files written (--allow-violating "
                   "writes them)", err=True)
        return False
    if out is not None:
        write_plan(plan, out)
        typer.echo(f"plan written to {out}")
    if csv is not None:
        write_reference_csv(plan, csv)
        typer.echo(f"reference written to {csv}")
    if plot is not None:
        from groundstation.plot import plot_plan

        plot_plan(plan, plot)
        typer.echo(f"picture written to {plot}")
    if qgc is not None:
        from groundstation.qgc import fence_notes, write_qgc_plans

        paths = write_qgc_plans(plan, qgc)
        typer.echo(f"QGroundControl plans written: {', '.join(str(p) for p in paths)}")
        for note in fence_notes(plan):
            typer.echo(f"  {note}")
    return plan.satisfied and plan.floor_met


def _flight_floor(for_flight: Optional[tuple[Path, Path]]) -> float:
    """The tube the onboard controller needs with this contract table and vehicle model (m),
    0 without ``--for-flight``."""
    if for_flight is None:
        return 0.0
    from onboard.control.config import ControllerConfig
    from onboard.control.rampc import ContractMPC
    from onboard.service import SERVICE_ACTUATION
    from wire.contracts import read_contracts
    from wire.vehicle_model import read_vehicle_model

    contracts, model = for_flight
    try:
        cfg = ControllerConfig(actuation=SERVICE_ACTUATION).with_vehicle_model(read_vehicle_model(model))
        floor = ContractMPC(read_contracts(contracts), cfg).tube_needed_m()
    except ValueError as e:
        _fail(str(e))
    typer.echo(f"for flight with {contracts} and {model}: every tube at least {floor:.3f} m")
    return floor


QGC_PORT = 14550  # where QGroundControl listens for vehicles (UDP), as PX4 SITL's ground-station link sends
# s from a SITL flight's launch to t0: its processes are up and the plan accepted 5–8 s after the
# launch on a quiet 2-core machine (PX4 SITL 11 s), 10–17 s beside a second copy of the test
# suite; then take-off (3 s) and the estimator's start before t0
FLIGHT_START_IN_S = 30.0
FOR_FLIGHT_HELP = ("CONTRACTS MODEL: leave every drone the tube the onboard controller needs with this "
                   "contract table (logicflight profile) and vehicle model (logicflight identify).")


BOUND_TIME_LIMIT_S = 60.0  # per drone's MILP (plan --bounds)


def _own_task_bounds(planner) -> dict[str, float | str]:
    """Per drone, the upper bound on its own-task robustness (m), or why there is none."""
    out: dict[str, float | str] = {}
    for d in planner.mission.drones:
        try:
            out[d.id] = float(planner.own_task_bound(d.id, time_limit_s=BOUND_TIME_LIMIT_S).bound)
        except ValueError as e:  # no own task, or atoms the MILP does not take
            out[d.id] = str(e)
    return out


def _replan_inputs(mission, plan_path: Path, t_now: float, state_path: Path) -> tuple:
    """(trajectories, t_now, positions, velocities) for FleetPlanner.replan, from files."""
    import csv as csv_module

    from groundstation.plan_file import PlanFileError, read_plan, trajectories

    try:
        doc = read_plan(plan_path)
    except PlanFileError as e:
        _fail(str(e))
    by_id = trajectories(doc)
    if sorted(by_id) != sorted(mission.drone_ids):
        _fail(f"{plan_path}: drones {sorted(by_id)} do not match the mission's {sorted(mission.drone_ids)}")
    try:
        with state_path.open(newline="") as fh:
            rows = list(csv_module.DictReader(fh))
    except OSError as e:
        _fail(f"{state_path}: cannot read ({e.strerror})")
    states = {}
    for i, row in enumerate(rows, start=2):
        try:
            pos = [float(row[k]) for k in ("x", "y", "z")]
            vel = [float(row[k]) if row.get(k) not in (None, "") else 0.0 for k in ("vx", "vy", "vz")]
        except (KeyError, TypeError, ValueError):
            _fail(f"{state_path}: line {i}: expected columns id,x,y,z[,vx,vy,vz] with numbers")
        states[row.get("id")] = (pos, vel)
    missing = [d for d in mission.drone_ids if d not in states]
    if missing:
        _fail(f"{state_path}: no state for drone(s) {', '.join(missing)}")
    ids = mission.drone_ids
    return ([by_id[d] for d in ids], t_now, np.array([states[d][0] for d in ids]),
            np.array([states[d][1] for d in ids]))


@app.command()
def plan(
    mission: Path = typer.Argument(..., help="Mission YAML file."),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Write the plan JSON here."),
    csv: Optional[Path] = typer.Option(None, "--csv", help="Write the dense reference CSV here."),
    qgc: Optional[Path] = typer.Option(None, "--qgc", help="Write one QGroundControl .plan per drone here."),
    plot: Optional[Path] = typer.Option(None, "--plot", help="Write a picture (PNG) of the plan here."),
    replan_from: Optional[Path] = typer.Option(None, "--replan-from",
                                               help="Shrinking horizon: the plan JSON flown so far."),
    at: Optional[float] = typer.Option(None, "--at", help="With --replan-from: now, s since t0 (a waypoint time)."),
    state: Optional[Path] = typer.Option(None, "--state",
                                         help="With --replan-from: CSV 'id,x,y,z[,vx,vy,vz]' of the drones now."),
    mode: Literal["R", "B"] = typer.Option("R", "--mode", help="R: maximise robustness; B: stop once verified."),
    solver: Solver = typer.Option("slp", "--solver", help=SOLVER_HELP),
    allow_violating: bool = typer.Option(False, "--allow-violating",
                                         help="Write the files even if the plan does not satisfy."),
    bounds: bool = typer.Option(False, "--bounds",
                                help="Also bound each drone's best possible own-task robustness (MILP, "
                                     "seconds per drone); names a drone whose task no plan can satisfy."),
    for_flight: Optional[tuple[Path, Path]] = typer.Option(None, "--for-flight", help=FOR_FLIGHT_HELP),
    time_limit: Optional[float] = typer.Option(None, "--time-limit",
                                               help="Seconds the solve may take over all its starts "
                                                    "(default: no limit); then the best plan so far."),
) -> None:
    """Plan a fleet mission: one verified trajectory per drone, with its robustness tube.

    Example: logicflight plan mission.yaml -o plan.json --csv reference.csv --plot plan.png --qgc qgc/
    """
    from groundstation.mission import MissionError, load_mission

    if time_limit is not None and not (math.isfinite(time_limit) and time_limit > 0):
        _fail(f"--time-limit must be a number of seconds > 0, got {time_limit!r}")
    try:
        m = load_mission(mission)
    except MissionError as e:
        _fail(str(e))
    if qgc is not None and m.origin is None:
        _fail(f"{mission}: origin: --qgc needs the mission's geodetic origin (lat, lon, alt)")
    replan = None
    if replan_from is not None or at is not None or state is not None:
        if replan_from is None or at is None or state is None:
            _fail("replanning needs all of --replan-from PLAN.json, --at SECONDS and --state STATE.csv")
        if bounds:
            _fail("--bounds bounds a plan from the mission's start, not a replanned rest: drop one of them")
        replan = _replan_inputs(m, replan_from, at, state)
    ok = _plan_and_report(m, mode=mode, out=out, csv=csv, allow_violating=allow_violating, qgc=qgc,
                          plot=plot, replan=replan, solver=solver, bounds=bounds,
                          tube_floor_m=_flight_floor(for_flight), time_budget_s=time_limit)
    raise typer.Exit(0 if ok else 1)


@app.command()
def demo(
    out: Path = typer.Option(Path("out/demo"), "--out", help="Folder for the plan, logs, flight.csv and report."),
    plan_only: bool = typer.Option(False, "--plan-only", help="Only plan the mission (no flight)."),
    mode: Literal["R", "B"] = typer.Option("R", "--mode", help="Planner mode: R maximise robustness; B stop once verified."),
    controller: str = typer.Option("rampc", "--controller", help="rampc, sampc, fbl-rmpc (attitude level) or fixed:SETTING."),
    calm: bool = typer.Option(False, "--calm", help="No wind, gusts, telemetry noise or latency."),
    autopilot: Literal["emulator", "px4"] = typer.Option("emulator", "--autopilot", help=AUTOPILOT_HELP),
    position_source: Literal["mocap", "gps"] = typer.Option("mocap", "--position-source", help=POSITION_SOURCE_HELP),
) -> None:
    """The whole stack on one machine: plan the built-in 2-drone reach-avoid mission, fly it
    with the ground station, two emulated PX4 vehicles over MAVLink, two onboard services
    (rendered downward camera → anytime VO → contract-driven MPC → MAVSDK) over Zenoh, and
    score the flight (exact robustness of the true trajectories)."""
    from groundstation.examples import MISSIONS_DIR, builtin_mission

    if plan_only:
        m = builtin_mission("reach-avoid-2")
        typer.echo(f"mission {m.name}: {len(m.drones)} drones, spec: {m.formula}")
        out.mkdir(parents=True, exist_ok=True)
        ok = _plan_and_report(m, mode=mode, out=out / "plan.json", csv=out / "reference.csv",
                              allow_violating=False, live=False, plot=out / "plan.png")
        raise typer.Exit(0 if ok else 1)
    _fly(MISSIONS_DIR / "reach-avoid-2.yaml", out, controller, "vo", None, FLIGHT_START_IN_S, 150.0, mode=mode,
         calm=calm, autopilot=autopilot, position_source=position_source, gcs_port=QGC_PORT)


def _wide_console():
    """A rich console; wide enough for the fleet table when output is not a terminal."""
    import sys

    from rich.console import Console

    return Console() if sys.stdout.isatty() else Console(width=120)


def _is_loopback(endpoint: str) -> bool:
    """Whether a Zenoh endpoint (``proto/host:port``) listens on a loopback address only."""
    host = endpoint.split("/", 1)[-1].rsplit(":", 1)[0].strip("[]")
    return host in ("localhost", "::1") or host.startswith("127.")


def _session_config(mode: str, listen: list[str], connect: list[str], security: Optional[Path] = None,
                    fleet: str = "fleet"):
    """The session's config, with the security of a ``--zenoh-security`` file (ValueError if bad)."""
    from pydantic import ValidationError

    from wire.session import SessionConfig, load_zenoh_security

    try:
        config = SessionConfig(mode=mode, listen=listen, connect=connect)
    except ValidationError as e:  # a bad --listen or --connect endpoint
        first = e.errors()[0]
        raise ValueError(f"--{first['loc'][0]}: {first['msg'].removeprefix('Value error, ')}") from None
    return config if security is None else load_zenoh_security(security).apply(config, fleet)


ZENOH_SECURITY_HELP = ("A YAML file of Zenoh transport security (wire.session.ZenohSecurity): tls_root_ca, "
                       "tls_certificate, tls_private_key, mutual_tls, user, password_file, and for the router "
                       "credentials_file, acl_drones, acl_monitors (endpoints then tls/HOST:PORT).")


@app.command()
def groundstation(
    source: Path = typer.Argument(..., help="A mission YAML (planned now) or a plan JSON (flown as is)."),
    key: Path = typer.Option(..., "--key", help="The ground station's private key (logicflight keys)."),
    fleet: str = typer.Option("fleet", "--fleet", help="Fleet id: the first part of every key."),
    listen: list[str] = typer.Option(["tcp/127.0.0.1:7447"], "--listen", help="Zenoh endpoints to listen on."),
    start_in: float = typer.Option(10.0, "--start-in", help="Seconds from now to the plan's t0."),
    t0_unix: Optional[float] = typer.Option(None, "--t0", help="The plan's t0 as UNIX time (instead of --start-in)."),
    duration: Optional[float] = typer.Option(None, "--duration", help="Stop after this many seconds."),
    for_flight: Optional[tuple[Path, Path]] = typer.Option(None, "--for-flight", help="With a mission: "
                                                            + FOR_FLIGHT_HELP),
    solver: Solver = typer.Option("slp", "--solver", help="With a mission: " + SOLVER_HELP),
    mission_path: Optional[Path] = typer.Option(None, "--mission", help="With a plan JSON: the mission it "
                                                "was planned from, so that 'replan' can re-solve it."),
    drone_keys: Optional[Path] = typer.Option(None, "--drone-keys", help="A folder of the drones' public keys "
                                              "(<id>.pub): believe State, Contract and Health only when signed "
                                              "by the drone they name (without it: unauthenticated)."),
    zenoh_security: Optional[Path] = typer.Option(None, "--zenoh-security", help=ZENOH_SECURITY_HELP),
    key_passphrase_file: Optional[Path] = typer.Option(None, "--key-passphrase-file", help="The passphrase of an "
                                                       "encrypted --key (its first line)."),
) -> None:
    """Run the ground station as the fleet's Zenoh router: publish the plan, answer late
    joiners, show the live fleet table, and take commands on standard input:
    'hold d1', 'land all', 'resume d2', 'replan' (re-solve the rest of the mission from the
    drones' reported states with the shrinking-horizon planner; needs the mission: a mission
    file as SOURCE, or --mission with a plan JSON), 'quit'."""
    import queue
    import sys
    import threading
    import time

    from groundstation.fleet_service import plans_to_wire, replan_from_states
    from groundstation.mission import MissionError, load_mission
    from groundstation.plan_file import PlanFileError, plan_to_dict, read_plan, trajectories, validate_plan
    from wire.links import GroundLink
    from wire.session import open_session
    from wire.signing import load_keyring, load_private_key, read_passphrase

    planner = current = None
    try:
        signing_key = load_private_key(key, None if key_passphrase_file is None else read_passphrase(key_passphrase_file))
        keyring = None if drone_keys is None else load_keyring(drone_keys)
        if source.suffix == ".json":
            doc = read_plan(source)
            if mission_path is not None:
                from groundstation.planner import FleetPlanner

                mission = load_mission(mission_path)
                by_id = trajectories(doc)
                if sorted(by_id) != sorted(d.id for d in mission.drones):
                    _fail(f"--mission {mission_path}: its drones ({', '.join(d.id for d in mission.drones)}) "
                          f"are not the plan's ({', '.join(sorted(by_id))})")
                planner = FleetPlanner(mission)
                current = [by_id[d.id] for d in mission.drones]
        else:
            from groundstation.planner import plan_with_fallback

            mission = load_mission(source)
            floor = _flight_floor(for_flight)
            typer.echo(f"planning {mission.name}: {len(mission.drones)} drones, {mission.horizon:g} s "
                       f"({solver}{f', every tube ≥ {floor:g} m' if floor else ''})...")
            started = time.monotonic()
            planner, current = plan_with_fallback(
                mission, solver=solver, tube_floor_m={d.id: floor for d in mission.drones} if floor else None,
                say=typer.echo)
            if not current.satisfied:
                _fail(f"{source}: the plan does not satisfy the spec (robustness {current.rho:+.4f}); "
                      "not flying it", 1)
            if not current.floor_met:
                _fail(f"{source}: {current.floor_failure()}; not flying it", 1)
            typer.echo(f"planned in {time.monotonic() - started:.1f} s: robustness {current.rho:+.4f}")
            doc = validate_plan(plan_to_dict(current), str(source))
        session = open_session(_session_config("router", listen, [], zenoh_security, fleet))
    except (MissionError, PlanFileError, ValueError) as e:
        _fail(str(e))
    t0 = time.time() + start_in if t0_unix is None else t0_unix
    version = time.time_ns() // 1000
    wire_plans = {p.vehicle: p for p in plans_to_wire(doc, fleet, t0, version=version)}
    link = GroundLink(session, fleet, signing_key, keyring)
    if keyring is None:
        typer.echo("warning: no --drone-keys: the drones' telemetry is not authenticated (anyone on the "
                   "network can report a State for any drone)", err=True)
    for p in wire_plans.values():
        link.publish_plan(p)
    typer.echo(f"fleet {fleet}: {len(wire_plans)} plan(s) published, t0 in {t0 - time.time():.1f} s, "
               f"listening on {', '.join(listen)}")
    if all(_is_loopback(e) for e in listen):
        typer.echo("note: listening on loopback only, so only drones on this machine can connect; for drones "
                   "on other hosts, --listen tls/0.0.0.0:7447 with --zenoh-security (mutual TLS and the "
                   "per-drone ACL; docs/wire.md, transport security)", err=True)
    lines: queue.Queue = queue.Queue()

    def read_stdin() -> None:
        for line in sys.stdin:
            lines.put(line.strip())

    threading.Thread(target=read_stdin, daemon=True).start()
    def replan(live) -> None:
        nonlocal current
        if planner is None:
            live.console.print("replan needs the mission file (this ground station flies a plan file)")
            return
        try:
            new = replan_from_states(planner, current, link, wire_plans, time.time())
        except ValueError as e:
            live.console.print(f"replan: {e}")
            return
        if not new.satisfied:
            live.console.print(f"replan: the new plan does not satisfy (robustness {new.rho:+.4f}); kept the old one")
            return
        current = new
        newest = max(p.version for p in wire_plans.values()) + 1
        for p in plans_to_wire(validate_plan(plan_to_dict(new)), fleet, t0, version=newest):
            wire_plans[p.vehicle] = p
            link.publish_plan(p)
        live.console.print(f"replanned: version {newest}, robustness {new.rho:+.4f}")

    def tick(live) -> bool:
        while not lines.empty():
            words = lines.get().split()
            if words == ["quit"]:
                return False
            kind = words[0] if words else ""
            if words == ["replan"]:
                replan(live)
                continue
            if kind not in ("hold", "land", "resume") or len(words) != 2:
                live.console.print(f"unknown command {' '.join(words)!r}: hold|land|resume ID|all, replan, quit")
                continue
            targets = sorted(wire_plans) if words[1] == "all" else [words[1]]
            for v in targets:
                link.command(v, kind)
            live.console.print(f"sent {kind} to {', '.join(targets)}")
        return True

    _run_live(link, session, wire_plans, duration, tick)


def _run_live(link, session, plans: dict, duration: Optional[float], tick=None) -> None:
    """Show the fleet table until ``duration`` passes, ``tick(live)`` returns False or Ctrl-C;
    then close the link and the session."""
    import time

    from rich.live import Live

    from groundstation.fleet_service import fleet_table

    end = None if duration is None else time.monotonic() + duration
    try:
        with Live(fleet_table(link, plans), refresh_per_second=2, console=_wide_console()) as live:
            while end is None or time.monotonic() < end:
                if tick is not None and not tick(live):
                    break
                live.update(fleet_table(link, plans))
                time.sleep(0.1)
    except KeyboardInterrupt:
        pass
    finally:
        link.close()
        session.close()


@app.command()
def monitor(
    fleet: str = typer.Option("fleet", "--fleet", help="Fleet id."),
    connect: list[str] = typer.Option(["tcp/127.0.0.1:7447"], "--connect", help="Zenoh endpoints."),
    duration: Optional[float] = typer.Option(None, "--duration", help="Stop after this many seconds."),
    drone_keys: Optional[Path] = typer.Option(None, "--drone-keys", help="A folder of the drones' public keys "
                                              "(<id>.pub): show only telemetry they signed."),
    zenoh_security: Optional[Path] = typer.Option(None, "--zenoh-security", help=ZENOH_SECURITY_HELP),
) -> None:
    """Attach to a running fleet read-only and show the live fleet table."""
    from wire.links import GroundLink
    from wire.session import open_session
    from wire.signing import load_keyring

    try:
        keyring = None if drone_keys is None else load_keyring(drone_keys)
        session = open_session(_session_config("client", [], connect, zenoh_security, fleet))
    except ValueError as e:
        _fail(str(e))
    _run_live(GroundLink(session, fleet, None, keyring), session, {}, duration)


@app.command()
def keys(
    folder: Path = typer.Argument(..., help="Folder for the key files (a keyring: *.pub and 'revoked')."),
    name: str = typer.Option("groundstation", "--name", help="Base name of the key files."),
    passphrase_file: Optional[Path] = typer.Option(None, "--passphrase-file", help="Encrypt the private key with "
                                                   "this file's first line."),
    revoke: Optional[str] = typer.Option(None, "--revoke", help="Instead: revoke the key NAME (or a key id) of "
                                         "this keyring folder; it is never trusted again."),
) -> None:
    """Generate an Ed25519 key pair: NAME.key (private, mode 0600, optionally encrypted) and
    NAME.pub (public). The ground station's (default name) signs plans and commands: give its
    .pub to every drone (one file, or a keyring folder). A drone's (--name d1) signs its
    telemetry: give its .pub to the ground station (--drone-keys). Never overwrites a private
    key. Key rotation: generate the new key, add its .pub to every keyring, switch the signer
    to it, then --revoke the old one in every keyring."""
    from wire.signing import generate_keys, key_id_hex, load_public_key, read_passphrase, revoke_key

    try:
        if revoke is not None:
            typer.echo(f"revoked key {revoke_key(folder, revoke)} in {folder / 'revoked'}")
            return
        passphrase = None if passphrase_file is None else read_passphrase(passphrase_file)
        private, public = generate_keys(folder, name, passphrase)
    except (FileExistsError, OSError, ValueError) as e:
        _fail(str(e))
    typer.echo(f"private key: {private}{' (encrypted)' if passphrase else ''}\npublic key:  {public}\n"
               f"key id:      {key_id_hex(load_public_key(public))}")


@app.command()
def certs(
    folder: Path = typer.Argument(..., help="Folder for the certificates and keys (PEM)."),
    drone: list[str] = typer.Option(..., "--drone", help="A drone id (its client certificate's common name); repeat."),
    host: list[str] = typer.Option(..., "--host", help="An IP address or DNS name the router is reached at; repeat."),
    days: int = typer.Option(365, "--days", min=1, help="Validity of every certificate, days."),
) -> None:
    """Generate a fleet's TLS certificates for Zenoh's mutual TLS: ca.pem/ca.key (keep the key
    offline), router.pem/router.key (the ground station's), and <id>.pem/<id>.key per drone
    (keys mode 0600). Never overwrites an existing CA."""
    from wire.pki import generate_fleet_pki

    try:
        out = generate_fleet_pki(folder, drone, host, days)
    except (FileExistsError, OSError, ValueError) as e:
        _fail(str(e))
    typer.echo(f"CA: {out / 'ca.pem'}\nrouter: {out / 'router.pem'} ({', '.join(host)})\n"
               + "\n".join(f"{d}: {out / (d + '.pem')}" for d in drone))


RENDERED = "rendered"
@app.command()
def profile(
    datasets: list[str] = typer.Argument(..., help="Dataset folders (EuRoC mav0/, TUM, KITTI), pooled; "
                                         "a SITL flight's OUT recorded with --record-camera (each drone's "
                                         "frames over the plan's span); 'rendered' for the built-in rendered "
                                         "survey flights (with --estimator lidar: simulated LiDAR flights "
                                         "through the workspace in the SITL arena)."),
    estimator: Literal["vo", "lidar"] = typer.Option("vo", "--estimator", help="vo or lidar."),
    knobs: Optional[str] = typer.Option(None, "--knobs", help="Settings, cheapest first: VO max features "
                                        "(50,100,200,400; N/Lk for k pyramid levels), LiDAR voxel sizes (v2,v1,v0.5)."),
    repeat: int = typer.Option(3, "--repeat", min=1, help="Replays per setting for the delay distribution."),
    depth: Optional[str] = typer.Option(None, "--depth", help="VO depth source: ground, rgbd, stereo, mono "
                                        "(default: what the dataset has)."),
    period: float = typer.Option(0.05, "--period", help="Control period (s) for admissibility."),
    aligned: bool = typer.Option(False, "--aligned", help="ε after aligning each replay to the truth (SE(3)) "
                                 "instead of anchored at its first pose (drift included; the default)."),
    camera: str = typer.Option("profiling", "--camera", help="VO: profiling ('rendered' at 640×480, default "
                               "VO tuning) or sitl (the VO tuning of SITL flights; 'rendered' at the 320×240 camera "
                               "they render)."),
    out: Path = typer.Option(Path("contracts.json"), "-o", "--out", help="Contract table (JSON)."),
    plot: Optional[Path] = typer.Option(None, "--plot", help="Error-delay curve and per-frame traces (PNG)."),
) -> None:
    """Measure an anytime estimator's error-delay curve and write its contract table."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
    from rich.table import Table

    from profiling.datasets import DatasetError, open_dataset
    from onboard.estimation.base import SettingError
    from profiling.profile import contract_table, knobs_of, profile as run_profile, trade_off_notes
    from sitl.recordings import flown_datasets, is_recording
    from sitl.sensors.recorder import rendered_datasets, rendered_lidar_datasets

    if camera not in ("profiling", "sitl"):
        _fail(f"--camera must be profiling or sitl, got {camera!r}")
    vo_tuning = None
    if estimator == "lidar":
        built_in = rendered_lidar_datasets
    elif camera == "sitl":
        from sitl.harness import SITL_CAMERA, SITL_VO_TUNING

        built_in, vo_tuning = (lambda folder: rendered_datasets(folder, camera=SITL_CAMERA)), SITL_VO_TUNING
    else:
        built_in = rendered_datasets
    sensor = "lidar" if estimator == "lidar" else "camera"
    try:
        loaded = []
        for d in datasets:
            if d == RENDERED:
                loaded += [open_dataset(p, sensor=sensor) for p in built_in(Path("out") / "rendered")]
            elif is_recording(d):
                if estimator == "lidar":
                    raise ValueError(f"{d}: a flight's camera recording; LiDAR profiles on KITTI scans")
                loaded += flown_datasets(d)
            else:
                loaded.append(open_dataset(d, sensor=sensor))
        settings = [k.strip() for k in knobs.split(",")] if knobs else None
        if estimator == "lidar" and settings:
            settings = [k if k.startswith("v") else f"v{k}" for k in settings]
        total = sum(len(d) for d in loaded) * repeat * (len(settings) if settings else (4 if estimator == "vo" else 3))
        with Progress(TextColumn("profiling"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn()) as bar:
            task = bar.add_task("frames", total=total)
            runs = run_profile(loaded, estimator, settings, repeat, depth, progress=lambda n: bar.advance(task, n),
                               vo_tuning=vo_tuning, anchored=not aligned)
    except (DatasetError, SettingError, ValueError) as e:
        _fail(str(e))
    name = (RENDERED + (" (sitl camera)" if vo_tuning else "")) if datasets == [RENDERED] else ", ".join(d.name for d in loaded)
    table = contract_table(runs, estimator, name, period, knobs_of(estimator))
    table.write(out)
    view = Table(title=f"{estimator} contracts on {name} ({sum(len(d) for d in loaded)} frames × {repeat}; "
                       f"ε {table.error_frame})")
    for col in ("setting", "delay p50", "p90", "p99", "ε (m)", "worst set", "σ x/y/z (m)", "ATE (m)", "RPE (m)",
                "CPU/frame", "valid", "admissible"):
        view.add_column(col, justify="right")
    for s, run in zip(table.settings, runs):
        view.add_row(s.setting, f"{s.delay_s_p50 * 1e3:.2f} ms", f"{s.delay_s_p90 * 1e3:.2f} ms",
                     f"{s.delay_s_p99 * 1e3:.2f} ms", f"{s.error_m:.4f}",
                     "-" if s.error_m_worst_dataset is None else f"{s.error_m_worst_dataset:.4f}",
                     "/".join(f"{v:.4f}" for v in s.sigma_m),
                     f"{s.ate_m:.4f}", f"{s.rpe_m:.4f}", f"{s.cpu_s_per_frame * 1e3:.2f} ms",
                     f"{s.valid_rate:.0%}", "yes" if s.admissible else "no")
    console = Console(width=162)
    console.print(view)
    for d in loaded:
        for note in d.notes:
            console.print(f"note ({d.name}): {note}")
    for run in runs:
        if run.reasons:
            console.print(f"invalid frames at {run.setting}: " + ", ".join(f"{k} ×{v}" for k, v in run.reasons.items()))
    notes = trade_off_notes(table)
    console.print("\n".join(notes) if notes else "monotone trade-off: each costlier setting is slower and more accurate")
    if plot:
        from profiling.plot import plot_profile

        plot_profile(table, runs, plot)
        console.print(f"plot: {plot}")
    console.print(f"contract table: {out}")


@app.command()
def identify(
    logs: list[str] = typer.Argument(..., help="Flight logs, pooled: SITL output folders (logicflight sitl --out), "
                                     "PX4 ULogs (.ulg), or SETPOINTS.jsonl:STATE.csv pairs."),
    out: Path = typer.Option(Path("model.json"), "-o", "--out", help="Vehicle model (JSON) for the onboard config's model:."),
    quantile: float = typer.Option(0.999, "--quantile", help="W is this quantile of |one-step residual|."),
    max_dead_time: float = typer.Option(0.15, "--max-dead-time", help="Largest dead time searched, s "
                                        "(the controller predicts over its whole periods)."),
    period: float = typer.Option(0.05, "--period", help="Control period h, s."),
    no_lag: bool = typer.Option(False, "--no-lag", help="Fit a double integrator with drag (no lag state)."),
    plot: Optional[Path] = typer.Option(None, "--plot", help="Measured vs modelled one-step velocity change (PNG)."),
) -> None:
    """Identify the translational response (dead time, lag, drag) and the disturbance set W."""
    from profiling.identify import IdentifyError, format_model, identify as fit, plot_fit, read_logs

    try:
        loaded = read_logs(logs)
        model = fit(loaded, period, quantile, max_dead_time, lag=not no_lag, source=", ".join(logs))
    except IdentifyError as e:
        _fail(str(e))
    model.write(out)
    typer.echo(format_model(model))
    if plot:
        plot_fit(loaded, model, plot)
        typer.echo(f"wrote {plot}")
    typer.echo(f"wrote {out} ({len(loaded)} logs)")


@app.command()
def sitl(
    target: str = typer.Argument(..., help="'vehicles' (start emulated PX4s), a mission YAML (plan and fly it end "
                                 "to end) or a plan.json (fly it: its mission built in or beside it as mission.yaml)."),
    out: Path = typer.Option(Path("out/sitl"), "--out", help="Mission: where the logs, flight.csv and report go."),
    controller: str = typer.Option("rampc", "--controller", help="Mission: rampc, sampc, fbl-rmpc (attitude level) or fixed:SETTING."),
    estimator: Literal["vo", "lidar", "autopilot"] = typer.Option("vo", "--estimator", help="Mission: vo (downward camera), lidar (kiss-icp on "
                                  "a simulated LiDAR in an arena around the workspace) or autopilot."),
    camera_source: str = typer.Option("render", "--camera", help="Mission: 'render' (the downward camera "
                                      "rendered at each vehicle's pose) or 'replay:DIR' (the frames of a flight "
                                      "recorded with --record-camera, at the same times from t0)."),
    record_camera: bool = typer.Option(False, "--record-camera", help="Mission: write every camera frame with "
                                       "the true state to OUT/camera/<id> (EuRoC layout, replayable)."),
    contracts: Optional[str] = typer.Option(None, "--contracts", help="Mission: 'published' (VO) or a contract "
                                            "table (default: the SITL camera's VO table, the arena's for lidar)."),
    calm: bool = typer.Option(False, "--calm", help="Mission: no wind, gusts, telemetry noise or latency "
                              "(default: sitl.harness.SITL_DISTURBANCES)."),
    calibration: bool = typer.Option(False, "--calibration", help="Mission: fly without the identified vehicle "
                                     "model and tube floor (the flight logicflight identify learns it from)."),
    faults: Optional[str] = typer.Option(None, "--faults", help="Mission: DRONE:KIND@START+DURATION[:VALUE],... "
                                         "(link, camera-blackout, garbage-frames, mavlink-loss, gust, stall, "
                                         "stall-blocking, loop-exception)."),
    commands: Optional[str] = typer.Option(None, "--commands", help="Mission: operator commands typed on the "
                                           "ground station during the flight, SECONDS:COMMAND,... from t0 "
                                           "(hold|land|resume ID|all, replan), e.g. 2:hold d1,4:resume d1."),
    start_in: float = typer.Option(FLIGHT_START_IN_S, "--start-in", help="Mission: seconds from launch to the "
                                   "plan's t0 (every process starts meanwhile: imports, MAVSDK, the estimator)."),
    timeout: float = typer.Option(150.0, "--timeout", help="Mission: stop everything after this many seconds."),
    drones: Optional[int] = typer.Option(None, "--drones", min=1, help="Mission: fly only its first N drones."),
    mode: Literal["R", "B"] = typer.Option("R", "--mode", help="Mission: planner mode, R (maximise robustness, asking for "
                             "0.1 m) or B (stop at the first verified plan)."),
    solver: Solver = typer.Option("slp", "--solver", help="Mission: " + SOLVER_HELP),
    min_altitude: Optional[float] = typer.Option(None, "--min-altitude", min=0.0, help="Mission: plan no waypoint "
                                                 "below this z, m (default: 0.4 with vo, where the rendered "
                                                 "camera's VO keeps track; 0 otherwise)."),
    count: int = typer.Option(1, "--count", min=1, max=64, help="How many vehicles (system ids 1..N)."),
    base_port: int = typer.Option(14540, "--base-port", help="Companion port of vehicle 1 (vehicle i: +i-1)."),
    duration: Optional[float] = typer.Option(None, "--duration", help="Stop after this many seconds."),
    no_gps: bool = typer.Option(False, "--no-gps", help="Fly on vision only (VISION_POSITION, no GPS)."),
    wind: Optional[str] = typer.Option(None, "--wind", help="Steady wind, m/s: SPEED (from the west) or E,N,U "
                                       "(default: none for vehicles, a mission's 0.2 m/s breeze)."),
    plan: Optional[Path] = typer.Option(None, "--plan", help="Mission: fly this plan file (the mission's, e.g. "
                                        "an earlier flight's plan.json) instead of planning."),
    seed: int = typer.Option(0, "--seed", help="Mission: seeds the vehicles' gusts, telemetry noise and start "
                             "error (the same seed, the same disturbances)."),
    start_error: float = typer.Option(0.0, "--start-error", min=0.0, help="Mission: each vehicle starts up to "
                                      "this far (m, horizontally, drawn from --seed) from its planned start."),
    gust: float = typer.Option(0.0, "--gust", help="Gust σ, m/s."),
    log_dir: Optional[Path] = typer.Option(None, "--log-dir", help="Write each vehicle's true state (CSV) here."),
    gcs_port: int = typer.Option(QGC_PORT, "--gcs-port", min=0, max=65535, help="Each emulated vehicle's "
                                 "ground-station link sends to 127.0.0.1:PORT, as PX4 SITL's does (QGroundControl "
                                 "listens on 14550, so it shows the fleet); 0: no such link."),
    camera_port: Optional[int] = typer.Option(None, "--camera-port", help="Publish each vehicle's rendered downward "
                                         "camera on <fleet>/v/d<i>/camera from a Zenoh peer listening on "
                                         "tcp/127.0.0.1:(PORT+i-1)."),
    fleet_name: str = typer.Option("fleet", "--fleet", help="Fleet id for the camera topics."),
    autopilot: Literal["emulator", "px4"] = typer.Option("emulator", "--autopilot", help=AUTOPILOT_HELP),
    airframe: Literal["default", "sih"] = typer.Option("default", "--airframe", help="The emulator's airframe: "
                                                       "default, or sih (PX4 SIH's quadrotor under PX4's default "
                                                       "gains, which responds as PX4 SIH does; a mission flight on "
                                                       "it flies sitl/models/emulator-sih.json)."),
    position_source: Literal["mocap", "gps"] = typer.Option("mocap", "--position-source", help=POSITION_SOURCE_HELP),
    secure: bool = typer.Option(False, "--secure", help="Mission: the fleet's Zenoh as deployed, mutual TLS with "
                                "a PKI generated for the flight and the router's per-drone ACL."),
    rerun: bool = typer.Option(False, "--rerun", help="Mission: also write flight.rrd, a rerun recording "
                               "(rerun flight.rrd; needs rerun-sdk)."),
    camera_height: Literal["frame", "autopilot"] = typer.Option(
        "frame", "--camera-height", help="Mission, VO: where the VO's ground depth gets the camera's distance to "
        "the ground: frame (the rendered frames' rangefinder) or autopilot (frames without a range, as a real "
        "camera's; the autopilot's altitude, as on a drone with camera_height: autopilot)."),
    watchdog: Optional[str] = typer.Option(None, "--watchdog", help="Mission: the onboard services' setpoint "
                                           "watchdog, DEADLINE_S,BRAKE_MPS2: a setpoint older than the deadline "
                                           "brakes at that deceleration, then holds, then lands (default 0.2,3; "
                                           "failsafe.watchdog_deadline_s and watchdog_brake_mps2 on a drone)."),
) -> None:
    """'logicflight sitl vehicles --count N': start N emulated PX4 quadrotors speaking MAVLink 2
    over UDP as PX4 SITL does (vehicle i sends to 127.0.0.1:BASE_PORT+i-1, e.g. MAVSDK on
    udpin://0.0.0.0:14540). 'logicflight sitl MISSION.yaml': plan the mission and fly it with
    the ground station, one emulated vehicle and one onboard service per drone, all on
    loopback; write flight.csv and a report to --out."""
    wind_mps = None if wind is None else _wind_vector(wind)
    try:
        watchdog_settings = None if watchdog is None else tuple(_numbers(watchdog, "--watchdog", (2,)))
    except ValueError as e:
        _fail(f"{e} (DEADLINE_S,BRAKE_MPS2, e.g. 0.1,5)")
    if target != "vehicles":
        mission, plan, drones = _mission_and_plan(Path(target), plan, drones)
        _fly(mission, out, controller, estimator, contracts, start_in, timeout, faults, drones, min_altitude,
             mode=mode, solver=solver, camera=camera_source, record_camera=record_camera, calm=calm, calibration=calibration,
             commands=commands, autopilot=autopilot, position_source=position_source, secure=secure,
             plan_path=plan, seed=seed, wind_mps=wind_mps, start_error_m=start_error, gcs_port=gcs_port or None,
             airframe=airframe, camera_height=camera_height, watchdog=watchdog_settings, rerun=rerun)
        return
    import time

    from sitl.vehicle.fleet import Fleet
    from sitl.vehicle.px4 import VehicleConfig

    from sitl.vehicle.px4_sitl import PX4NotFound

    if autopilot == "px4" and (no_gps or wind_mps is not None or gust or airframe != "default"):
        _fail("--no-gps, --wind, --gust and --airframe are the emulator's; PX4 SIH flies its own quadrotor on its "
              "own simulated sensors")
    template = VehicleConfig(gps=not no_gps, wind_mps=wind_mps or (0.0, 0.0, 0.0), gust_sigma_mps=gust,
                             gcs_port=gcs_port or None, airframe=airframe)
    try:
        fleet = Fleet(count, base_port=base_port, template=template, duration_s=duration,
                      log_dir=None if log_dir is None else str(log_dir),
                      camera=None if camera_port is None else
                      (fleet_name, [f"tcp/127.0.0.1:{camera_port + i}" for i in range(count)]), autopilot=autopilot,
                      position_source=position_source)
    except (PX4NotFound, RuntimeError, ValueError) as e:
        _fail(str(e))
    with fleet:
        for c, home in zip(fleet.configs, fleet.homes_enu_m):
            where = (f"sends to {c.companion_host}:{c.companion_port} from 127.0.0.1:{c.port}" if autopilot == "emulator"
                     else f"PX4 instance {c.instance - 1}, sends to 127.0.0.1:{c.companion_port}")
            typer.echo(f"vehicle {c.instance}: sysid {c.instance}, {where}, home ENU "
                       f"({', '.join(f'{x:.3f}' for x in home)})")
        try:
            while fleet.alive() == count:
                time.sleep(0.2)
        except KeyboardInterrupt:
            typer.echo("stopping")
    typer.echo("all vehicles stopped")


def _numbers(text: str, option: str, count: tuple[int, ...]) -> list[float]:
    """Comma-separated finite numbers, as many as one of ``count`` (ValueError naming the option)."""
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        values = []
    if len(values) not in count or not all(np.isfinite(values)):
        raise ValueError(f"{option} takes {' or '.join(map(str, count))} comma-separated numbers, got {text!r}")
    return values


def _wind_vector(text: str) -> tuple[float, float, float]:
    """``--wind``: SPEED (m/s, from the west: blowing east) or E,N,U (m/s)."""
    try:
        parts = _numbers(text, "--wind", (1, 3))
    except ValueError:
        _fail(f"--wind {text!r}: expected SPEED or E,N,U in m/s, e.g. 0.5 or 0.3,-0.2,0")
    return tuple(parts + [0.0, 0.0]) if len(parts) == 1 else tuple(parts)


def _fly(mission: Path, out: Path, controller: str, estimator: str, contracts: Optional[str], start_in: float,
         timeout: float, faults: Optional[str] = None, drones: Optional[int] = None,
         min_altitude: Optional[float] = None, mode: str = "R", camera: str = "render",
         record_camera: bool = False, calm: bool = False, calibration: bool = False,
         commands: Optional[str] = None, autopilot: str = "emulator", position_source: str = "mocap",
         secure: bool = False, solver: str = "slp", plan_path: Optional[Path] = None, seed: int = 0,
         wind_mps: tuple[float, float, float] | None = None, start_error_m: float = 0.0,
         gcs_port: int | None = None, airframe: str = "default", camera_height: str = "frame",
         watchdog: tuple[float, float] | None = None, rerun: bool = False) -> None:
    from groundstation.mission import MissionError
    from sitl.harness import PlanNotFlyable, fly_mission
    from logicflight.status_line import status_writer

    try:
        r = fly_mission(mission, out, controller=controller, estimator=estimator, contracts=contracts,
                        start_in_s=start_in, timeout_s=timeout, faults=faults, drones=drones,
                        min_altitude_m=min_altitude, mode=mode, camera=camera, record_camera=record_camera,
                        calm=calm, calibration=calibration, commands=commands, autopilot=autopilot,
                        position_source=position_source, secure=secure, solver=solver, plan_path=plan_path,
                        seed=seed, wind_mps=wind_mps, start_error_m=start_error_m, gcs_port=gcs_port,
                        airframe=airframe, camera_height=camera_height, watchdog=watchdog, rerun=rerun,
                        progress=typer.echo,
                        status=status_writer())
    except PlanNotFlyable as e:  # the same "no" as plan's
        _fail(str(e), 1)
    except (MissionError, RuntimeError, ValueError) as e:  # PlanFileError too
        _fail(str(e))
    typer.echo(f"flown robustness {r.rho_flown:+.4f} ({'satisfied' if r.satisfied else 'VIOLATED'}), "
               f"planned {r.rho_planned:+.4f}; max tracking error "
               + ", ".join(f"{k} {v:.3f} m" for k, v in r.max_tracking_error_m.items())
               + f"; {r.wall_s:.0f} s")
    typer.echo("tube " + ("kept" if r.tube_kept else "LEFT") + ": excess "
               + ", ".join(f"{k} {v:+.3f} m" for k, v in r.tube_excess_m.items())
               + "; fallback share " + ", ".join(f"{k} {v:.0%}" for k, v in r.fallback_share.items())
               + "; settings " + ", ".join(f"{k} " + "/".join(sorted(r.setting_share[k], key=lambda s: (len(s), s)))
                                           for k in r.drones))
    accuracy = [f"{vid} {setting} {a.epsilon_m:.3f}" + ("" if a.contract_m is None else f"/{a.contract_m:.3f}")
                + ("" if a.kept is not False else " (outside)")
                for vid, per_setting in r.estimate_accuracy.items() for setting, a in per_setting.items()]
    if accuracy:
        typer.echo("estimates " + ("within their contracts" if r.contracts_kept else "OUTSIDE their contracts")
                   + " (ε flown/contract m): " + ", ".join(accuracy))
    typer.echo(f"report: {r.out_dir / 'report.md'}")
    raise typer.Exit(0 if r.satisfied else 1)


@app.command()
def campaign(
    target: Path = typer.Argument(..., help="The mission YAML, or a plan.json of a built-in mission or with its "
                                  "mission.yaml beside it."),
    runs: int = typer.Option(..., "--runs", min=1, help="How many seeded flights."),
    out: Path = typer.Option(..., "--out", help="The campaign's folder: runs/NNNN, runs.jsonl, campaign.md and .png "
                             "(a campaign there is resumed)."),
    plan: Optional[Path] = typer.Option(None, "--plan", help="Fly this plan (the mission's) in every run "
                                        "(default: planned once into OUT/plan.json)."),
    faults: Optional[str] = typer.Option(None, "--faults", help="Faults as logicflight sitl's; alternatives "
                                         "separated by '|' are flown in turn ('none': without), e.g. "
                                         "'none|d1:camera-blackout@1+2'."),
    wind: str = typer.Option("0..0.4", "--wind", help="Steady wind speed range LO..HI, m/s, from a uniform "
                             "direction (or one speed)."),
    start_error: float = typer.Option(0.0, "--start-error", min=0.0, help="Each vehicle starts up to this far "
                                      "(m, horizontally) from its planned start."),
    seed: int = typer.Option(0, "--seed", help="The campaign's seed: every run's disturbances are drawn from it."),
    workers: Optional[int] = typer.Option(None, "--workers", min=1, max=64, help="Flights at a time on this "
                                          "machine (default: a core per two drones; each flight needs its "
                                          "vehicles, services and estimators in real time)."),
    cluster: Optional[str] = typer.Option(None, "--cluster", help="A Dask scheduler's address "
                                          "(tcp://HOST:PORT); its workers fly the runs."),
    replan_each: bool = typer.Option(False, "--replan-each", help="Every run plans the mission itself."),
    drones: Optional[int] = typer.Option(None, "--drones", min=1, help="Fly only the mission's first N drones."),
    controller: str = typer.Option("rampc", "--controller", help="rampc, sampc, fbl-rmpc (attitude level) or fixed:SETTING."),
    airframe: Literal["default", "sih"] = typer.Option("default", "--airframe", help="The emulator's airframe "
                                                       "(as logicflight sitl's)."),
    start_in: float = typer.Option(FLIGHT_START_IN_S, "--start-in", help="Seconds from a run's launch to its t0."),
    deadline: float = typer.Option(240.0, "--deadline", help="A run still going after this many seconds is "
                                   "killed and counted as an error."),
) -> None:
    """Fly a mission many times under drawn wind, start errors, seeds and faults, and say how
    often it keeps its spec (a 95 % interval), how badly the worst runs fail and why."""
    from pydantic import ValidationError

    from groundstation.mission import MissionError
    from sitl.campaign import CampaignConfig, CampaignError, run_campaign, write_verdict
    from sitl.harness import PlanNotFlyable
    from wire.validation import describe

    mission, plan, drones = _mission_and_plan(target, plan, drones)
    try:
        lo, _, hi = wind.partition("..")
        wind_range = (float(lo), float(hi or lo))
    except ValueError:
        _fail(f"--wind {wind!r}: expected LO..HI or one speed in m/s, e.g. 0..0.5")
    alternatives = (None,) if faults is None else tuple(None if f.strip() in ("", "none") else f.strip()
                                                        for f in faults.split("|"))
    try:
        cfg = CampaignConfig(mission=mission.resolve(), plan=None if plan is None else plan.resolve(), runs=runs,
                             seed=seed, wind_mps=wind_range, start_error_m=start_error, faults=alternatives,
                             replan_each=replan_each, drones=drones, controller=controller, airframe=airframe,
                             start_in_s=start_in, run_deadline_s=deadline)
    except ValidationError as e:
        _fail(describe(e).replace("Value error, ", ""))
    try:
        rows = run_campaign(cfg, out, workers=workers, cluster=cluster, say=typer.echo)
    except PlanNotFlyable as e:
        _fail(str(e), 1)
    except (CampaignError, MissionError, ValueError, OSError) as e:
        _fail(str(e))
    s = write_verdict(cfg, rows, out)
    typer.echo(f"satisfied {s['satisfied']} of {s['flown']} flights ({s['satisfied_rate']:.1%}, 95 % interval "
               f"{s['ci_low']:.1%}–{s['ci_high']:.1%}), {s['errors']} errors; worst flown ρ "
               + (f"{s['rho_quantiles']['p0']:+.4f}" if s["rho_quantiles"] else "-")
               + f"; verdict: {out / 'campaign.md'}")


def _mission_and_plan(target: Path, plan: Optional[Path],
                      drones: Optional[int]) -> tuple[Path, Optional[Path], Optional[int]]:
    """(mission YAML, plan, drones) of a flight's target: a mission (with ``--plan`` or not), or
    a plan file whose mission is built in (by its name) or lies beside it as mission.yaml; a
    plan flies its own drones (the mission's first N) unless ``--drones`` says otherwise."""
    from groundstation.plan_file import read_plan

    if target.suffix == ".json":
        if plan is not None:
            _fail(f"{target} is a plan already; --plan goes with a mission YAML")
        from groundstation.examples import MISSIONS_DIR

        try:
            name = read_plan(target)["mission"]
        except ValueError as e:
            _fail(str(e))
        found = next((c for c in (target.parent / "mission.yaml", MISSIONS_DIR / f"{name}.yaml") if c.is_file()),
                     None)
        if found is None:
            _fail(f"{target}: a plan of the mission {name!r}, which is neither built in nor beside it as "
                  "mission.yaml; give the mission and the plan: MISSION.yaml --plan PLAN.json")
        target, plan = found, target
    if plan is not None and drones is None:
        try:
            drones = len(read_plan(plan)["drones"])
        except ValueError as e:
            _fail(str(e))
    return target, plan, drones


@app.command()
def camera(
    source: str = typer.Argument(..., help="A device index (0), a device path (/dev/video0), a GStreamer "
                                 "pipeline (text with '!') or a video file."),
    vehicle: str = typer.Option(..., "--vehicle", help="The drone's id: frames go to <fleet>/v/<id>/camera."),
    intrinsics: str = typer.Option(..., "--intrinsics", help="FX,FY,CX,CY of the published images, pixels."),
    size: str = typer.Option(..., "--size", help="W,H of the published images (the calibration's), pixels; "
                             "frames of another size are resized to it."),
    distortion: str = typer.Option("", "--distortion", help="K1,K2,P1,P2[,K3] (OpenCV radial-tangential)."),
    fleet: str = typer.Option("fleet", "--fleet", help="Fleet id."),
    listen: list[str] = typer.Option(["tcp/127.0.0.1:7448"], "--listen", help="The local bus's endpoint, "
                                     "where the onboard service's sensor_connect points."),
    encoding: Literal["mono8", "jpeg", "png"] = typer.Option("mono8", "--encoding", help="mono8 raw (the local "
                                                             "bus has the bandwidth), or jpeg / png."),
    fast: bool = typer.Option(False, "--fast", help="A video file as fast as it decodes (not at its frame rate)."),
    duration: Optional[float] = typer.Option(None, "--duration", help="Stop after this many seconds."),
) -> None:
    """Publish a real camera's frames for the onboard estimator, as the SITL camera does."""
    import time

    from onboard.camera import CameraSourceError, VideoCaptureSource
    from onboard.estimation.base import Camera
    from sitl.sensors.stream import CameraPublisher
    from wire.keys import vehicle_key
    from wire.session import open_session

    try:
        fx, fy, cx, cy = _numbers(intrinsics, "--intrinsics", (4,))
        width, height = (int(v) for v in _numbers(size, "--size", (2,)))
        dist = tuple(_numbers(distortion, "--distortion", (4, 5))) if distortion else ()
        cam = Camera(fx=fx, fy=fy, cx=cx, cy=cy, width=width, height=height, distortion=dist)
        vehicle_key(fleet, vehicle, "camera")  # the names, checked before anything opens
        frames = VideoCaptureSource(source, cam, realtime=not fast)
        session = open_session(_session_config("peer", listen, []))
    except (ValueError, CameraSourceError) as e:
        _fail(str(e))
    publisher = CameraPublisher(session, fleet, vehicle, frames, encoding=encoding).start()
    typer.echo(f"publishing {source} on {fleet}/v/{vehicle}/camera at {width}×{height} ({encoding}), "
               f"listening on {', '.join(listen)}")
    end = None if duration is None else time.monotonic() + duration
    try:
        while not frames.done and (end is None or time.monotonic() < end):
            time.sleep(0.1)
    except KeyboardInterrupt:
        pass
    finally:
        publisher.stop()
        session.close()
        frames.close()
    typer.echo(f"{publisher.sent} frames published" + (" (the video ended)" if frames.done else ""))


@app.command()
def onboard(
    config: Path = typer.Option(..., "--config", help="The onboard service's YAML configuration."),
    check_only: bool = typer.Option(False, "--check", help="Validate config, key, contract table and the "
                                    "autopilot link, then exit without flying."),
    dump: bool = typer.Option(False, "--dump", help="Print the configuration with every default, then exit."),
) -> None:
    """The onboard service of one drone: plan over Zenoh, anytime VO, contract MPC, MAVSDK.
    Stopped in flight (SIGTERM or Ctrl-C) it holds, then lands the drone, then exits 130."""
    import asyncio

    from onboard.service import OnboardService, ServiceError, contract_table, controller_config, load_config
    from onboard.vehicle.link import LinkError

    try:
        cfg = load_config(config)
        if dump:
            typer.echo(cfg.dump())
            return
        from onboard.service import drone_signing_key
        from wire.signing import load_trusted_keys

        load_trusted_keys(cfg.public_key)
        drone_signing_key(cfg)
        contract_table(cfg)
        controller_config(cfg)
        if cfg.zenoh_security is not None:
            cfg.zenoh_security.check_files()  # before anything connects: the message names the setting
        if check_only:
            from onboard.vehicle.link import AutopilotLink, LinkConfig

            async def probe():
                async with AutopilotLink(LinkConfig(url=cfg.mavlink_url, sysid=cfg.sysid, connect_timeout_s=5,
                                                   health_timeout_s=10)):
                    pass

            asyncio.run(probe())
            typer.echo(f"{config}: configuration, key, contract table, vehicle model, Zenoh security files and "
                       "autopilot link are fine")
            return
        async def serve() -> int:
            # SIGTERM (systemd's stop) as Ctrl-C: the service is cancelled and lands the drone first
            asyncio.get_running_loop().add_signal_handler(signal.SIGTERM, asyncio.current_task().cancel)
            return await OnboardService(cfg).run()

        try:
            code = asyncio.run(serve())
        except asyncio.CancelledError:
            raise KeyboardInterrupt from None
    except (ServiceError, ValueError, OSError, LinkError) as e:
        _fail(str(e))
    except Exception as e:  # noqa: BLE001 — a fault of the service itself: say it short, exit 3
        _fail(f"internal error ({type(e).__name__}: {e}); see the service log for what it did", 3)
    raise typer.Exit(code)


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def main() -> None:
    """Console-script entry point: exit 0 success, 1 a computed "no", 2 bad input, 3 an
    internal error (a one-line message, never a traceback), 130 interrupted. SIGTERM (a
    supervisor's stop: systemd, a campaign's deadline, ``kill``) interrupts as Ctrl-C does, so
    that every command cleans up: a campaign kills its flights, a flight stops its processes,
    the onboard service lands its drone."""
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        app()  # usage errors and typer.Exit end here with their codes (SystemExit)
    except KeyboardInterrupt:
        sys.exit(130)
    except Exception as e:  # noqa: BLE001 — the last guard: a short message and exit 3
        message = str(e).splitlines()[0][:300] if str(e) else ""
        print(f"error: internal error ({type(e).__name__}: {message}); please report it", file=sys.stderr)
        sys.exit(3)


if __name__ == "__main__":
    main()
