"""The SITL harness: plan a mission, fly it with the whole stack on loopback, score the flight.

``fly_mission(mission.yaml, out_dir)`` runs, as separate processes talking over real
Zenoh and real MAVLink/UDP:

* the ground station (``logicflight groundstation plan.json``: the Zenoh router, signed plans);
* one emulated PX4 per drone (``sitl.vehicle.fleet``) on the ground under its start
  point, publishing its rendered downward camera at 20 Hz over Zenoh (or replaying a
  recorded flight's frames, ``camera="replay:DIR"``; ``record_camera`` records them:
  :mod:`sitl.recordings`);
* one onboard service per drone (``logicflight onboard``: MAVSDK, VO, contract MPC).

It waits for the onboard services to land (or a timeout), stops everything — also on
Ctrl-C or an error: no process is left behind — and writes into ``out_dir``: ``plan.json``,
``flight.csv`` (column ``t`` in s since the plan's t0, ``<id>.x,<id>.y,<id>.z`` from the
vehicles' true state, ENU; readable by ``logicflight check``), ``flight.mcap`` (Foxglove's
schemas and logicflight's: :mod:`sitl.flight_log`), ``tum/`` (trajectories for evo:
:mod:`sitl.tum_export`), the processes' logs, the onboard services' per-period logs (JSON
lines) and ``report.md`` with ``flight.png`` (:mod:`sitl.flight_figure`).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from typing import Callable
from pathlib import Path

import numpy as np
import yaml
from pydantic import ValidationError

from groundstation.mission import Mission, load_mission
from groundstation.plan_file import read_plan, write_plan
from groundstation.planner import FleetPlan, plan_with_fallback
from groundstation.stl.exact import explain
from groundstation.stl.syntax import Not
from groundstation.stl.sets import Box
from groundstation.stl.trace import write_csv
from onboard.control.config import ControllerConfig
from onboard.control.fbl.quadrotor import AttitudeConfig, fbl_controller_config
from onboard.control.rampc import ContractMPC
from onboard.estimation.base import Camera
from onboard.log_rows import PHASES, PLAN, read_log
from onboard.reference import Reference
from onboard.service import SERVICE_ACTUATION, FailsafePolicy, attitude_level, controller_kind
from sitl.estimates_in_flight import SettingAccuracy, estimate_accuracy
from sitl.faults import EMULATOR_FAULTS, LOOP_FAULTS, parse_faults
from sitl.flight_figure import CORE_WATTS, plot_flight
from sitl.flight_log import write_flight_mcap
from sitl.link_proxy import LinkProxy
from sitl.live_status import fleet_status
from sitl.operator import OperatorScript, parse_commands
from sitl.ports import claim_udp_block, free_port, free_tcp_endpoint
from sitl.recordings import parse_camera, replay_sources, write_recording_index
from sitl.sensors.lidar import arena_boxes
from sitl.rerun_export import check_rerun, write_rerun_recording
from sitl.tum_export import write_tum_files
from sitl.vehicle.dynamics import AIRFRAMES
from sitl.vehicle.fleet import AUTOPILOTS, Fleet
from sitl.vehicle.px4 import VehicleConfig
from wire.contracts import SettingContract, published_svo_table, read_contracts
from wire.signing import generate_keys
from wire.validation import describe, load_yaml_file
from wire.vehicle_model import read_vehicle_model


SITL_MODEL = Path(__file__).resolve().parent / "models" / "emulator.json"
"""The emulated vehicle's identified model (dead time, lag, drag and W per axis), which every
SITL flight's controller flies with (``OnboardConfig.model``): ``logicflight identify`` on
a calibration flight of the built-in mission on the autopilot's position, under the
default disturbances (:data:`SITL_DISTURBANCES`); ``scripts/sitl_tables.sh`` regenerates it."""

SIH_AIRFRAME_MODEL = Path(__file__).resolve().parent / "models" / "emulator-sih.json"
"""The same for the emulator's ``sih`` airframe (``--airframe sih``: PX4 SIH's quadrotor and
gains, :data:`sitl.vehicle.dynamics.AIRFRAMES`), from its own calibration flight."""

PX4_MODEL = Path(__file__).resolve().parent / "models" / "px4-sih.json"
"""The same for the real PX4 with SIH (``--autopilot px4``): identified from a calibration
flight of the built-in mission on PX4 SIH (``scripts/sitl_tables.sh``)."""

PX4_PARAMS = {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 5, "NAV_DLL_ACT": 0, "COM_DISARM_LAND": 2.0}
"""What every SITL vehicle is set to and every onboard service checks before arming
(``OnboardConfig.expected_params``): offboard lost for 1 s → Hold (PX4's own failsafe behind
the link's watchdog; PX4's default action is Position mode, which needs a pilot); no
ground-link-loss action (the onboard service decides: its ground link is Zenoh, not MAVLink);
disarm 2 s after landing."""


def vehicle_model_path(autopilot: str = "emulator", airframe: str = "default", controller: str = "rampc") -> Path:
    """The identified model SITL flights on ``autopilot`` (the emulator: on ``airframe``) fly
    with (:data:`SITL_MODEL`, :data:`SIH_AIRFRAME_MODEL`, :data:`PX4_MODEL`); for an
    attitude-level ``controller`` (fbl-rmpc) the same vehicle's response through the
    thrust-attitude law, identified on its own calibration flight (``<name>-fbl.json``)."""
    path = PX4_MODEL if autopilot == "px4" else SIH_AIRFRAME_MODEL if airframe == "sih" else SITL_MODEL
    return path.with_name(path.stem + "-fbl.json") if attitude_level(controller) else path


def flight_attitude(autopilot: str = "emulator", airframe: str = "default") -> AttitudeConfig:
    """The thrust-attitude law of SITL fbl-rmpc flights: it compensates the drag identified at
    acceleration level (:func:`vehicle_model_path` of ``rampc``; none without that model), the
    hover thrust is the autopilot's MPC_THR_HOVER."""
    model = vehicle_model_path(autopilot, airframe)
    drag = read_vehicle_model(model).per_axis("drag_per_s") if model.exists() else (0.0, 0.0, 0.0)
    return AttitudeConfig(drag_per_s=tuple(float(c) for c in drag))

SITL_CONTROL = {"r_input": 0.3, "q_velocity": 2.0, "lqr_q": (400.0, 10.0, 0.0), "lag_s": 0.06,
                "a_max_mps2": (4.0, 4.0, 3.0)}
"""The SITL flights' controller weights: the LQR gain weighs position deviations 400 (the
VO's millimetre errors let it be stiff, which shrinks the disturbance's share of the tube);
the acceleration bound is the emulated vehicle's (PX4's MPC_ACC_HOR_MAX 5 m/s² less a margin;
3 m/s² down); ``lag_s`` is used only while :data:`SITL_MODEL` does not exist (the
calibration flight)."""

PX4_CONTROL = {**SITL_CONTROL, "lqr_q": (200.0, 10.0, 0.0)}
"""The controller weights of flights on PX4 SIH and on the emulator's ``sih`` airframe: their
identified response (:data:`PX4_MODEL`: a 0.19–0.25 s lag after 72–92 ms in x/y; :data:`SIH_AIRFRAME_MODEL`:
0.16–0.18 s after about 100 ms; the default airframe's 0.08–0.09 s after 55–60 ms) leaves no box
that the 400-weighted LQR gain contracts on PX4; 200 contracts (tube 0.161 m with the VO table
on PX4, 0.146 m on the airframe)."""

LIDAR_LQR_Q = (100.0, 10.0, 0.0)
"""The LQR weights of LiDAR flights, on any vehicle: kiss-icp's centimetre errors
(:data:`LIDAR_CONTRACTS`) fed back through the 400-weighted gain take 3.0 of the 3 m/s²
vertical bound at the most accurate setting (its stationary input bound) before the plan asks
for any acceleration (2.3 at 200); 100 takes 1.8 and leaves 1.2 m/s² for the plan's ≤ 1 m/s²,
for a tube floor of 0.135 m instead of 0.112 m (the ingredients of ``ContractMPC`` with the
table and the emulator's model)."""

SITL_DISTURBANCES = {"wind_mps": (0.2, 0.0, 0.0), "gust_sigma_mps": 0.1, "position_noise_m": 0.003,
                     "velocity_noise_mps": 0.01, "latency_s": 0.005}
"""What every SITL flight's vehicles feel unless ``calm``: a light breeze of 0.2 m/s from the
west with gusts of σ 0.1 m/s (2 s correlation; through the 0.25 /s drag about 0.05 m/s² steady
and 0.025 m/s² σ), telemetry noise of 3 mm and 0.01 m/s, and 5 ms telemetry latency."""

SITL_AUTOPILOT_POSITION_ERROR_M = 0.02
"""How far an emulated vehicle's reported position may be from its true one at a control
period, m (``FailsafePolicy.autopilot_position_error_m`` of emulator flights): 4 σ of the 3 mm
telemetry noise plus the 5 ms latency at 1 m/s, rounded up. An estimate further from it than
its setting's contract error plus this is outside its contract, and the VO restarts from the
autopilot's pose. VO flights only: flights on PX4 leave it unset (EKF2's own error is not
bounded here), and so do LiDAR flights (their 10 Hz sweeps arrive up to 0.25 s old and are
carried to the period at the telemetry's velocity, an error the check does not bound, and
kiss-icp takes more than the 0.5 s estimator timeout to settle after a restart: with the check,
the built-in mission's LiDAR drones were restarted until their estimator-loss failsafe landed
them); only the 0.5 m gate applies there."""

SITL_CAMERA = Camera(fx=190.0, fy=190.0, cx=159.5, cy=119.5, width=320, height=240)
"""The downward camera a SITL flight renders: 320×240 with the field of view (80° × 65°) of
the 640×480 profiling camera, as a small downward flow camera. Measured on rendered straight
flights at 0.4, 1.0 and 1.75 m (0.75 m/s per axis) and two survey flights, setting 200, one
OpenCV thread, each camera at its tuning: VO CPU 2.0–3.1 ms a frame (640×480: 3.7–5.7 ms),
rendering 0.34 ms (1.28 ms), a quarter of the bytes on the bus, p90 error 3–10 mm (1–6 mm),
no frame lost."""

SITL_VO_TUNING = {"window_px": 11, "detect_scale": 1}
"""The VO's tuning for :data:`SITL_CAMERA` (``OnboardConfig.vo_tuning``): an 11 px LK window
(21 by default), corners detected at full size (the 640×480 camera used a 15 px window and
half size: the same ground patch in pixels). The defaults stay as they are: KITTI's large
monocular motion needs the 21 px window."""

VO_MIN_ALTITUDE_M = 0.4
"""Lowest altitude a VO flight is planned at (the waypoints' workspace floor). The rendered
downward camera (:data:`SITL_CAMERA`) sees a 17 cm wide patch at 0.1 m, and at
0.75 m/s per axis the image moves f·v/(z·20 Hz) px per frame: measured on straight flights at
that speed (setting 200, 60 frames), 46 frames lost at 0.10 m, 30 at 0.15 m, 2 (and 0.3 m
median error) at 0.20 m, 15 mm median error at 0.25 m, 2–3 mm from 0.3 m up (640×480: much
the same). 0.4 m leaves room for tracking error and the gust fault."""

FLIGHT_TARGET_RHO_M = 0.1
"""The planned robustness a flight asks for (``FleetPlanner.target_rho``): the flown
trajectory deviates from the plan by several centimetres (the demo: 0.08 m at most), so a
plan with a thinner margin is flown only if no start of the planner finds a wider one."""

FLIGHT_MAX_STARTS = 8
"""Planner starts for a flight. On the whole workspace the 2-drone map0 start set of seed
12 reaches ρ ≥ 0.1 only at the fifth; with the VO floor, on the 20 benchmark start sets:
0.16–0.50 s for 2 drones, 0.55–3.7 s for 4, at most 4 starts used."""


VO_CONTRACTS = Path(__file__).resolve().parent / "contracts" / "vo-sitl.json"
"""The VO contract table a SITL flight flies with: the OpenCV VO at the SITL camera's
resolution and tuning (:data:`SITL_CAMERA`, :data:`SITL_VO_TUNING`) on the rendered survey
flights, ε after alignment, ``logicflight profile rendered --camera sitl --aligned --repeat 3 -o
sitl/contracts/vo-sitl.json`` (``scripts/sitl_tables.sh``). Anchored, its ε are 7–26 % larger;
on recorded flights of the built-in mission (``scripts/vo_profiling_flights.py``) 6–69 %
larger, their worst flight 2.7–5.8× this table's worst (docs/estimators.md)."""

LIDAR_CONTRACTS = Path(__file__).resolve().parent / "contracts" / "lidar-arena.json"
"""The LiDAR contract table a SITL flight flies with (kiss-icp on the SITL drone's LiDAR in
its arena, on ten flights through the workspace at the missions' speeds, ε anchored), measured by
``logicflight profile rendered --estimator lidar --knobs v1/p3/r20,v0.75/p3/r20,v0.5/p3/r20,v0.3/p2/r20
--repeat 3 -o sitl/contracts/lidar-arena.json`` (``scripts/sitl_tables.sh``). Few points per
voxel (3, 2): 1.6–3× more accurate on these flights than kiss-icp's default 20
(docs/estimators.md); finer voxels than 0.3 m take 17–22 ms and more at p99 (not profiled here)."""


LIDAR_MAX_AGE_S = 0.4
"""The oldest LiDAR estimate a SITL flight uses (``FailsafePolicy.estimate_max_age_s``): the
simulated LiDAR sweeps at 10 Hz, so a sweep is 45–145 ms old at the tick on a quiet machine
and 250–350 ms on a busy one (measured); three control periods (0.15 s) dropped one estimate
in six. Carried to the tick with the autopilot's velocity, a 0.4 s old estimate costs a few
millimetres."""


def flight_mission(mission: Mission, min_altitude_m: float) -> Mission:
    """The mission as planned for flight: the workspace floor raised to ``min_altitude_m``
    (the spec, and so the score of the flown trajectory, is the mission's own).

    Raises:
        ValueError: a drone starts below the floor, or the floor is above the workspace.
    """
    lo, hi = mission.workspace.lo.copy(), mission.workspace.hi
    if min_altitude_m <= lo[2]:
        return mission
    if min_altitude_m >= hi[2]:
        raise ValueError(f"{mission.source}: the estimator's minimum altitude {min_altitude_m:g} m is not "
                         f"below the workspace's top z = {hi[2]:g} m")
    for d in mission.drones:
        if d.start[2] < min_altitude_m:
            raise ValueError(f"{mission.source}: drone {d.id} starts at z = {d.start[2]:g} m, below the "
                             f"estimator's minimum altitude {min_altitude_m:g} m")
    lo[2] = min_altitude_m
    return mission.model_copy(update={"workspace": Box(lo, hi)})


def flight_control(autopilot: str = "emulator", airframe: str = "default", estimator: str = "vo") -> dict:
    """The controller weights of SITL flights on ``autopilot``: :data:`SITL_CONTROL`, or
    :data:`PX4_CONTROL` on PX4 and on the emulator's PX4-like ``sih`` airframe; LiDAR flights
    with the gain of :data:`LIDAR_LQR_Q`."""
    control = PX4_CONTROL if autopilot == "px4" or airframe == "sih" else SITL_CONTROL
    return {**control, "lqr_q": LIDAR_LQR_Q} if estimator == "lidar" else control


def flight_controller_config(calibration: bool = False, autopilot: str = "emulator",
                             airframe: str = "default", controller: str = "rampc",
                             estimator: str = "vo") -> ControllerConfig:
    """The controller configuration of SITL flights: :func:`flight_control` with the identified
    model of ``autopilot``, ``airframe`` and ``controller`` (:func:`vehicle_model_path`;
    ``calibration`` or no model file: the configured lag alone), as the onboard service's
    ``controller_config`` builds it (fbl-rmpc: the W with the model's bias cancelled; the
    controller adds its law's share itself)."""
    cfg = ControllerConfig(**flight_control(autopilot, airframe, estimator), actuation=SERVICE_ACTUATION)
    model = vehicle_model_path(autopilot, airframe, controller)
    if not calibration and model.exists():
        cfg = cfg.with_vehicle_model(read_vehicle_model(model), bias_compensated=attitude_level(controller))
    return cfg


def flight_contract_table(contracts: str | Path):
    """A SITL flight's contract table: ``published`` (the SVO paper's) or a table's path."""
    return published_svo_table() if str(contracts) == "published" else read_contracts(contracts)


def flight_tube_floor_m(contracts: str | Path, estimator: str = "vo", autopilot: str = "emulator",
                        airframe: str = "default", controller: str = "rampc") -> float:
    """The least tube a SITL flight's controller can keep: what its most accurate setting
    needs (:meth:`ContractMPC.tube_needed_m`) with the flight's model and contract table;
    0 for flights on the autopilot's position."""
    if estimator == "autopilot":
        return 0.0
    table = flight_contract_table(contracts)
    cfg = flight_controller_config(autopilot=autopilot, airframe=airframe, controller=controller, estimator=estimator)
    if attitude_level(controller):  # the tube MPC of FblQuadrotorMPC: W with its law's share
        cfg = fbl_controller_config(cfg, flight_attitude(autopilot, airframe))
    return ContractMPC(table, cfg).tube_needed_m()


class PlanNotFlyable(RuntimeError):
    """The planner's answer is "no": the plan does not satisfy, or leaves less tube than the
    controller needs (a computed result, exit code 1, not bad input)."""


def plan_flight(mission: Mission, estimator: str = "vo", min_altitude_m: float | None = None,
                mode: str = "R", tube_floor_m: float = 0.0, say: Callable[[str], None] | None = None,
                solver: str = "slp") -> FleetPlan:
    """Plan a mission for a SITL flight: within the estimator's altitude envelope
    (``min_altitude_m``, default :data:`VO_MIN_ALTITUDE_M` for VO, none otherwise), in the
    planner's ``mode``, asking in mode R for :data:`FLIGHT_TARGET_RHO_M` (mode B stops at the
    first verified plan), with every drone's tube at least ``tube_floor_m`` (the room the
    controller needs, :func:`flight_tube_floor_m`; the mission's own ``tube`` floor if larger);
    with ``solver`` (FleetPlanner's); a plan that does not satisfy is tried with the other
    solver (``say`` hears it). Raises
    PlanNotFlyable if the plan does not satisfy or the floor cannot be met (naming the drone,
    the time and the atom that binds)."""
    if min_altitude_m is None:
        min_altitude_m = VO_MIN_ALTITUDE_M if estimator == "vo" else 0.0
    floors = {d.id: tube_floor_m for d in mission.drones} if tube_floor_m > 0 else None
    _, result = plan_with_fallback(flight_mission(mission, min_altitude_m), solver=solver, mode=mode,
                                   max_starts=FLIGHT_MAX_STARTS,
                                   target_rho=FLIGHT_TARGET_RHO_M if mode == "R" else 0.0, tube_floor_m=floors,
                                   say=say)
    if not result.satisfied:
        raise PlanNotFlyable(f"{mission.source}: the plan does not satisfy (robustness {result.rho:+.4f}"
                           f"{f', workspace floor {min_altitude_m:g} m' if min_altitude_m > 0 else ''}); not flying it")
    if not result.floor_met:
        raise PlanNotFlyable(f"{mission.source}: {result.floor_failure()}; not flying it")
    return result


@dataclass
class FlightReport:
    out_dir: Path
    rho_planned: float
    rho_flown: float
    drones: list[str]
    max_tracking_error_m: dict[str, float]
    fallbacks: dict[str, int]
    setting_share: dict[str, dict[str, float]]
    exit_codes: dict[str, int | None]
    wall_s: float
    estimator_cpu_s: dict[str, float | None]
    tube_excess_m: dict[str, float]  # max over the 20 Hz samples of |true − planned|∞ − tube (≤ 0: inside)
    fallback_share: dict[str, float]  # share of control periods on the soft fallback or braking
    periods: dict[str, int]  # control periods of the flight: decided (a jsonl row each) or skipped by a late loop
    deadline_misses: dict[str, int]  # of those, skipped or started more than one period late (missed_periods)
    decided_by: str  # the atom that decides the flown robustness, at its time (stl.exact.explain)
    estimate_accuracy: dict[str, dict[str, SettingAccuracy]]  # drone -> setting -> flown ε beside the contract's

    @property
    def contracts_kept(self) -> bool:
        """No setting's estimates outside their contract (:attr:`SettingAccuracy.kept`; settings
        not judged count for none)."""
        return all(a.kept is not False for per_drone in self.estimate_accuracy.values() for a in per_drone.values())

    @property
    def satisfied(self) -> bool:
        return self.rho_flown > 0

    @property
    def tube_kept(self) -> bool:
        """Every drone's true state inside its plan's tube at every sample."""
        return all(v <= 0 for v in self.tube_excess_m.values())

    def settings_used(self, drone: str) -> int:
        return len(self.setting_share[drone])

    def to_json(self) -> dict:
        """The report as written to ``report.json`` beside ``report.md``."""
        doc = {k: v for k, v in self.__dict__.items() if k not in ("out_dir", "estimate_accuracy")}
        accuracy = {vid: {s: a.to_json() for s, a in per.items()} for vid, per in self.estimate_accuracy.items()}
        return {**doc, "estimate_accuracy": accuracy, "satisfied": self.satisfied, "tube_kept": self.tube_kept,
                "contracts_kept": self.contracts_kept}


def _kill(proc: subprocess.Popen) -> int | None:
    """Stop one of the flight's processes: SIGTERM (every logicflight command stops on it as
    on Ctrl-C, also where a background start left SIGINT ignored), then after 5 s SIGKILL."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
    return proc.returncode


def fly_mission(mission_path: str | Path, out_dir: str | Path, *, controller: str = "rampc",
                contracts: str | None = None, estimator: str = "vo", start_in_s: float = 30.0,
                timeout_s: float = 150.0, fleet: str = "fleet", faults: str | None = None,
                drones: int | None = None, min_altitude_m: float | None = None, mode: str = "R",
                camera: str = "render", record_camera: bool = False, calm: bool = False,
                calibration: bool = False, commands: str | None = None, autopilot: str = "emulator",
                position_source: str = "mocap", secure: bool = False, solver: str = "slp",
                plan_path: str | Path | None = None, seed: int = 0,
                wind_mps: tuple[float, float, float] | None = None, start_error_m: float = 0.0,
                gcs_port: int | None = None, airframe: str = "default", camera_height: str = "frame",
                watchdog: tuple[float, float] | None = None, rerun: bool = False, progress=print,
                status: Callable[[str], None] | None = None) -> FlightReport:
    """Plan and fly a mission (``drones`` = N: only its first N drones; ``min_altitude_m`` and
    the planner's ``mode`` and ``solver``: see :func:`plan_flight`; ``camera`` ``render`` or ``replay:DIR``,
    ``record_camera``: see :mod:`sitl.recordings`); see the module. ``estimator``: ``vo``
    (the downward camera), ``lidar`` (kiss-icp; the vehicles publish LiDAR sweeps of the
    arena around the workspace, :func:`sitl.sensors.lidar.arena_boxes`) or ``autopilot``;
    ``contracts``: a contract table's path, or ``published`` (VO); default:
    :data:`VO_CONTRACTS` for VO, :data:`LIDAR_CONTRACTS` for LiDAR. The vehicles feel
    :data:`SITL_DISTURBANCES` unless ``calm``; the controllers fly :data:`SITL_MODEL`
    (``calibration``: without it, the flight that identifies it) and the plan leaves every
    drone the tube its controller needs (:func:`flight_tube_floor_m`). ``commands``: operator
    commands typed on the ground station's stdin during the flight (:mod:`sitl.operator`;
    with ``replan`` the ground station gets the mission as flown, ``mission.yaml``).
    ``autopilot``: ``emulator`` (:mod:`sitl.vehicle.px4`) or ``px4`` (the real PX4 with SIH,
    :mod:`sitl.vehicle.px4_sitl`: its own sensor noise and estimator; the disturbances and the
    vehicle faults gust and mavlink-loss are the emulator's), flying on ``position_source``:
    ``mocap`` (a motion-capture system's ODOMETRY, EKF2 on external vision; the drones' VO is
    not forwarded) or ``gps`` (SIH's GPS; the VO's ODOMETRY is forwarded, EKF2 leaves it unused).
    ``secure``: the fleet's Zenoh as deployed: mutual TLS with a PKI generated for the flight
    (``out/pki``, :mod:`wire.pki`) and the router's per-drone ACL (:mod:`wire.acl`), the ground
    station and the onboard services configured through their security settings.
    ``plan_path``: fly this plan file (the mission's, e.g. an earlier flight's ``plan.json``)
    instead of planning. ``seed``: the vehicles' disturbances (gusts, telemetry noise) and the
    start error; the same seed draws the same ones. ``wind_mps``: the steady wind (ENU, m/s) in
    place of the default breeze. ``start_error_m``: each vehicle starts up to this far
    (horizontally, uniform in the disc, drawn from ``seed``) from its planned start.
    ``gcs_port``: each emulated vehicle's ground-station link sends there (QGroundControl's
    14550: it shows the fleet flying); PX4 SITL keeps its own. ``airframe``: the emulator's
    (:data:`sitl.vehicle.dynamics.AIRFRAMES`; ``sih`` flies :data:`SIH_AIRFRAME_MODEL`).
    ``camera_height``: ``frame`` (the rendered frames carry their rangefinder's range) or
    ``autopilot`` (they carry none, as a real camera's, and the onboard services give the VO
    the autopilot's altitude: ``OnboardConfig.camera_height``).
    ``watchdog``: (deadline s, brake m/s²) of every onboard service's setpoint watchdog
    (``FailsafePolicy.watchdog_deadline_s`` and ``watchdog_brake_mps2``; None: their defaults).
    ``rerun``: also write ``flight.rrd``, a rerun recording (:mod:`sitl.rerun_export`; needs rerun-sdk).
    ``status``: called twice a second while the drones fly with the fleet's status line
    (:func:`sitl.live_status.fleet_status`), and with "" when they are done.

    Raises:
        RecordingError: ``camera`` is neither, or DIR is not a recording of these drones.
        ValueError: an unknown estimator, autopilot or controller (or a fixed setting the
            table lacks), camera options with the LiDAR, an emulator-only fault or disturbance
            on PX4, a watchdog deadline ≤ 0 or a negative brake, or a plan file of other drones.
        groundstation.plan_file.PlanFileError: ``plan_path`` cannot be read as a plan.
        sitl.vehicle.px4_sitl.PX4NotFound: ``autopilot="px4"`` without a PX4 SITL build.
    """
    started = time.monotonic()
    out = Path(out_dir)
    if estimator not in ("vo", "lidar", "autopilot"):
        raise ValueError(f"estimator must be vo, lidar or autopilot, got {estimator!r}")
    if autopilot not in AUTOPILOTS:
        raise ValueError(f"autopilot must be one of {', '.join(AUTOPILOTS)}, got {autopilot!r}")
    replay_dir = parse_camera(camera)
    if rerun:
        check_rerun()
    if camera_height not in ("frame", "autopilot"):
        raise ValueError(f"camera_height must be frame or autopilot, got {camera_height!r}")
    if camera_height == "autopilot" and (estimator != "vo" or replay_dir is not None):
        raise ValueError("camera_height autopilot is for the rendered camera's VO (its frames then carry no range)")
    if estimator == "lidar" and (replay_dir is not None or record_camera):
        raise ValueError("--camera replay and --record-camera are for the camera; a LiDAR flight renders its sweeps")
    if contracts is None:
        contracts = str(LIDAR_CONTRACTS) if estimator == "lidar" else str(VO_CONTRACTS)
    table = flight_contract_table(contracts)
    only = controller_kind(controller)[1]  # before anything is planned or started
    if only is not None:
        if only not in (names := [s.setting for s in table.admissible()]):
            raise ValueError(f"controller {controller}: {only!r} is not a setting of {contracts} ({', '.join(names)})")
    mission = load_mission(mission_path, drones)
    ids = [d.id for d in mission.drones]
    if replay_dir is not None:
        replay_sources(replay_dir, ids, 0.0)  # fails here, before anything starts, if it cannot be played
    if plan_path is not None:
        planned_rho = _given_plan_rho(plan_path, ids)
        if any(line == "replan" for _, line in parse_commands(commands, ids)):
            raise ValueError("--commands replan re-plans the mission; it needs a flight that plans (no plan file)")
    if autopilot == "px4" and (wind_mps is not None or start_error_m > 0 or airframe != "default"):
        raise ValueError("wind, start error and airframe are the emulator's; PX4 SIH flies its own quadrotor, "
                         "from where its home is, without wind")
    if airframe not in AIRFRAMES:
        raise ValueError(f"airframe must be one of {', '.join(AIRFRAMES)}, got {airframe!r}")
    watchdog_policy = {} if watchdog is None else {"watchdog_deadline_s": watchdog[0], "watchdog_brake_mps2": watchdog[1]}
    try:
        FailsafePolicy(**watchdog_policy)
    except ValidationError as e:
        raise ValueError(f"--watchdog {watchdog[0]:g},{watchdog[1]:g}: {describe(e)}") from None
    out.mkdir(parents=True, exist_ok=True)
    injected = parse_faults(faults, ids)
    emulator_only = sorted({f.kind for f in injected if f.kind in EMULATOR_FAULTS})
    if autopilot == "px4" and emulator_only:
        raise ValueError(f"the faults {', '.join(emulator_only)} are the emulator's; PX4 SIH cannot inject them")
    control = flight_controller_config(calibration, autopilot, airframe, controller, estimator)
    floor = 0.0 if calibration else flight_tube_floor_m(contracts, estimator, autopilot, airframe, controller)
    if plan_path is None:
        result = plan_flight(mission, estimator, min_altitude_m, mode, floor, say=progress, solver=solver)
        write_plan(result, out / "plan.json")
        planned_rho = float(result.rho)
        progress(f"planned {mission.name}: {len(mission.drones)} drones, robustness {planned_rho:+.4f}"
                 + (f", every tube ≥ {floor:.3f} m (what the controller needs)" if floor > 0 else ""))
    else:
        if Path(plan_path).resolve() != (out / "plan.json").resolve():
            shutil.copyfile(plan_path, out / "plan.json")
        progress(f"flying the plan {plan_path}: {len(ids)} drones, robustness {planned_rho:+.4f}")
    model = vehicle_model_path(autopilot, airframe, controller)
    model_note = (f"the identified vehicle model sitl/models/{model.name}" if not calibration and model.exists()
                  else f"a {control.lag_s[0]:g} s lag, no identified model (calibration)")
    if attitude_level(controller):
        model_note += (", attitude setpoints (the thrust-attitude law compensating a drag of "
                       + "/".join(f"{c:.2f}" for c in flight_attitude(autopilot, airframe).drag_per_s) + " /s)")
    vehicles_note = (f"PX4 SITL with SIH (EKF2 on {'motion capture' if position_source == 'mocap' else 'GPS'})"
                     if autopilot == "px4" else
                     "emulated" + (f" ({airframe} airframe)" if airframe != "default" else "") + ", "
                     + ("calm" if calm else
                                     "wind, gusts, telemetry noise and latency (SITL_DISTURBANCES)")
                     + ("" if wind_mps is None else f", wind ({', '.join(f'{x:g}' for x in wind_mps)}) m/s ENU")
                     + (f", seed {seed}" if seed else "")
                     + (f", starts up to {start_error_m:g} m off" if start_error_m > 0 else ""))
    progress(f"controllers: {model_note}, contracts {Path(contracts).name}; vehicles: {vehicles_note}")
    if replay_dir is not None and not calm and autopilot != "px4":
        progress("note: the replayed frames show the recorded flight's path, so this flight's own wind and "
                 "gusts go uncorrected; --calm (recorded calm too) flies the recorded flight again")
    keys = out / "keys"
    for name in ["groundstation"] + [d.id for d in mission.drones]:  # each drone signs its own telemetry
        if not (keys / f"{name}.key").exists():
            generate_keys(keys, name)
    router_port = free_port(socket.SOCK_STREAM)
    scheme = "tls" if secure else "tcp"
    endpoint = f"{scheme}/127.0.0.1:{router_port}"
    if secure:
        gs_security, drone_security = _flight_pki(out, ids)
    operator = parse_commands(commands, ids)
    gs_args = ["--zenoh-security", str(gs_security)] if secure else []
    if any(line == "replan" for _, line in operator):
        gs_args += ["--mission", str(_write_flight_mission(mission_path, out, ids, result, floor))]
    t0 = time.time() + start_in_s

    def window(f):
        return (f.kind, t0 + f.start_s, t0 + f.start_s + f.duration_s, f.value)

    vehicle_faults = {vid: [window(f) + () for f in injected if f.drone == vid and f.kind in
                            ("camera-blackout", "garbage-frames", "gust", "mavlink-loss")] for vid in ids}
    for vid in ids:  # defaults of the values
        vehicle_faults[vid] = [(k, a, b, v if v is not None else {"gust": 3.0, "mavlink-loss": 0.3}.get(k, 1.0))
                               for k, a, b, v in vehicle_faults[vid]]
    proxies = {vid: LinkProxy(("127.0.0.1", router_port),
                              [(window(f)[1], window(f)[2]) for f in injected if f.drone == vid and f.kind == "link"])
               for vid in ids}
    cameras = [free_tcp_endpoint() for _ in ids]
    base, port_locks = claim_udp_block(2 * len(ids))  # held until the flight's processes have stopped
    py = [sys.executable, "-m", "logicflight"]
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    procs: dict[str, subprocess.Popen] = {}
    logs = []
    starts = [tuple(float(x) for x in d.start) for d in mission.drones]
    origin = {} if mission.origin is None else {"home_lat": mission.origin.lat, "home_lon": mission.origin.lon,
                                                "home_alt": mission.origin.alt}
    disturbances = {} if calm or autopilot == "px4" else dict(SITL_DISTURBANCES)
    if wind_mps is not None:
        disturbances["wind_mps"] = tuple(float(x) for x in wind_mps)
    template = VehicleConfig(**origin, params=dict(PX4_PARAMS), seed=seed, gcs_port=gcs_port, airframe=airframe,
                             **disturbances)
    offsets = start_offsets_m(len(ids), start_error_m, seed)
    recording = script = None
    if record_camera:
        recording = [str(out / "camera" / vid) for vid in ids]
        write_recording_index(out / "camera", t0, ids, mission.name, horizon_s=mission.horizon)
    fleet_runner = Fleet(len(ids), base_port=base, vehicle_port=base + len(ids), template=template,
                         log_dir=str(out / "vehicles"), camera=(fleet, cameras),
                         starts=[(s[0] + dx, s[1] + dy, 0.0) for s, (dx, dy) in zip(starts, offsets)],
                         names=ids, faults=vehicle_faults,
                         camera_replay=None if replay_dir is None else replay_sources(replay_dir, ids, t0),
                         camera_record=recording,
                         lidar_scene=arena_boxes(mission.workspace.lo, mission.workspace.hi)
                         if estimator == "lidar" else None, camera_model=SITL_CAMERA, autopilot=autopilot,
                         position_source=position_source, camera_range=camera_height == "frame")
    try:
        gs_log = open(out / "groundstation.log", "w")
        logs.append(gs_log)
        procs["groundstation"] = subprocess.Popen(
            py + ["groundstation", str(out / "plan.json"), "--key", str(keys / "groundstation.key"), "--fleet", fleet,
                  "--listen", endpoint, "--t0", repr(t0), "--duration", str(timeout_s),
                  "--drone-keys", str(keys)] + gs_args,
            stdout=gs_log, stderr=subprocess.STDOUT, stdin=subprocess.PIPE if operator else subprocess.DEVNULL,
            env=env, text=True)
        if operator:
            script = OperatorScript(procs["groundstation"].stdin, t0, operator)
        time.sleep(1.0)
        fleet_runner.__enter__()
        for i, vid in enumerate(ids):
            cfg = out / f"onboard_{vid}.yaml"
            vehicle = fleet_runner.configs[i]
            cfg.write_text(json.dumps({
                "vehicle": vid, "fleet": fleet, "public_key": str(keys / "groundstation.pub"),
                "private_key": str(keys / f"{vid}.key"),
                "connect": [proxies[vid].endpoint.replace("tcp/", f"{scheme}/", 1)], "sensor_connect": [cameras[i]],
                "zenoh_security": drone_security[vid] if secure else None,
                "loop_faults": [{"kind": f.kind, "start_s": f.start_s, "duration_s": f.duration_s}
                                for f in injected if f.drone == vid and f.kind in LOOP_FAULTS],
                "mavlink_url": f"udpin://127.0.0.1:{vehicle.companion_port}", "sysid": vehicle.instance,
                "expected_params": PX4_PARAMS, "home_enu_m": list(fleet_runner.homes_enu_m[i]),
                "estimator": estimator, "contracts": contracts, "controller": controller,
                "camera_height": camera_height,
                # the VO's ODOMETRY to EKF2 (on PX4 with motion capture, that is its external vision)
                "forward_odometry": estimator != "autopilot"
                and not (autopilot == "px4" and position_source == "mocap"),
                # one machine hosts every drone: ticks staggered, one OpenCV thread each
                "tick_offset_s": i * control.period_s / len(ids), "opencv_threads": 1,
                "vo_tuning": SITL_VO_TUNING,
                "control": flight_control(autopilot, airframe, estimator),
                "attitude": flight_attitude(autopilot, airframe).model_dump(mode="json"),
                "model": None if calibration or not model.exists() else str(model),
                "failsafe": ({"estimate_max_age_s": LIDAR_MAX_AGE_S} if estimator == "lidar" else {})
                | ({"autopilot_position_error_m": SITL_AUTOPILOT_POSITION_ERROR_M}
                   if autopilot == "emulator" and estimator == "vo" else {}) | watchdog_policy,
                "log_path": str(out / f"onboard_{vid}.jsonl"), "state_dir": str(out / "state")}))
            log = open(out / f"onboard_{vid}.log", "w")
            logs.append(log)
            procs[vid] = subprocess.Popen(py + ["onboard", "--config", str(cfg)], stdout=log,
                                          stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env)
        progress(f"started the ground station, {len(ids)} vehicles and {len(ids)} onboard services")
        stops = {f.drone: t0 + f.start_s for f in injected if f.kind == "stop"}  # SIGTERM to the service then
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and any(procs[v].poll() is None for v in ids):
            if status is not None:
                status(fleet_status(out, ids, t0, mission.horizon, time.time()))
            for vid, at in list(stops.items()):
                if time.time() >= at:
                    procs[vid].send_signal(signal.SIGTERM)
                    del stops[vid]
            time.sleep(0.1 if stops else 0.5)
    finally:
        if status is not None:
            status("")
        if script is not None:
            script.stop()
        codes = {name: _kill(p) for name, p in procs.items()}
        fleet_runner.stop()
        for lock in port_locks:
            lock.close()
        for proxy in proxies.values():
            proxy.close()
        for f in logs:
            f.close()
            _strip_terminal_colours(Path(f.name))
    progress("all processes stopped; scoring the flight")
    flown_contracts = {} if estimator == "autopilot" else {c.setting: c for c in table.settings}
    return _score(mission, planned_rho, out, ids, codes, time.monotonic() - started, control.period_s,
                  flown_contracts, rerun)


def start_offsets_m(n: int, radius_m: float, seed: int) -> np.ndarray:
    """(n, 2) horizontal offsets (east, north; m) of n vehicles' starts, uniform in the disc of
    ``radius_m``, drawn from ``seed`` (zeros when the radius is 0)."""
    if radius_m <= 0:
        return np.zeros((n, 2))
    rng = np.random.default_rng([seed, 0x57A127])  # a stream of its own beside the vehicles'
    r, angle = radius_m * np.sqrt(rng.uniform(size=n)), rng.uniform(0.0, 2 * np.pi, size=n)
    return np.column_stack([r * np.cos(angle), r * np.sin(angle)])


def _given_plan_rho(plan_path: str | Path, ids: list[str]) -> float:
    """The planned robustness of a plan file, checked to be one of these drones (``ids``, in order)."""
    doc = read_plan(plan_path)
    planned = [d["id"] for d in doc["drones"]]
    if planned != ids:
        raise ValueError(f"{plan_path}: a plan of the drones {', '.join(planned)}; this flight flies {', '.join(ids)}")
    return float(doc["robustness"]["rho"])


ANSI_ESCAPE = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")


def _strip_terminal_colours(log: Path) -> None:
    """Rewrite a process log as plain text (MAVSDK colours its lines even into a file)."""
    text = log.read_text(errors="replace")
    if "\x1b" in text:
        log.write_text(ANSI_ESCAPE.sub("", text))


def _flight_pki(out: Path, ids: list[str]) -> tuple[Path, dict[str, dict]]:
    """A PKI for the flight (``out/pki``, kept for a flight again into the same folder): the
    ground station's security file (mutual TLS, the per-drone ACL) and each drone's
    ``zenoh_security`` settings."""
    from wire.pki import generate_fleet_pki
    from wire.session import ZenohSecurity

    pki = out / "pki"
    if not all((pki / f"{name}.pem").exists() for name in ["ca", "router", *ids]):
        generate_fleet_pki(pki, ids, ["127.0.0.1"])  # refuses to overwrite another flight's CA

    def security(name: str, **router) -> ZenohSecurity:
        return ZenohSecurity(tls_root_ca=pki / "ca.pem", tls_certificate=pki / f"{name}.pem",
                             tls_private_key=pki / f"{name}.key", mutual_tls=True, **router)

    gs = out / "zenoh-groundstation.yaml"
    router = security("router", acl_drones=list(ids))
    gs.write_text(yaml.safe_dump(router.model_dump(mode="json", exclude_defaults=True)))
    return gs, {vid: security(vid).model_dump(mode="json", exclude_defaults=True) for vid in ids}


def _write_flight_mission(mission_path: str | Path, out: Path, ids: list[str], result: FleetPlan,
                          floor_m: float) -> Path:
    """``out/mission.yaml``: the mission as this flight planned it (its drones, the workspace
    floor of the plan, every tube at least ``floor_m``), for the ground station's replans."""
    raw = load_yaml_file(mission_path)
    raw["drones"] = [d for d in raw["drones"] if d["id"] in ids]
    raw["workspace"]["min"][2] = max(float(raw["workspace"]["min"][2]), float(result.mission.workspace.lo[2]))
    raw["tube"] = {"min": max(floor_m, float((raw.get("tube") or {}).get("min", 0.0)))}
    path = out / "mission.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return path


def missed_periods(rows: list[dict], period_s: float) -> tuple[int, int]:
    """(missed, skipped) control periods of an onboard jsonl log: a loop more than a period
    late skips to the present period (no row for the skipped ones: gaps in ``t_plan``), and a
    row whose period started more than a period late (``late_s``) is missed too."""
    t = [r["t_plan"] for r in rows]
    skipped = sum(max(0, round((b - a) / period_s) - 1) for a, b in zip(t, t[1:]))
    return skipped + sum(1 for r in rows if r.get("late_s", 0.0) > period_s), skipped


def _score(mission, rho_planned: float, out: Path, ids: list[str], codes: dict, wall_s: float,
           period_s: float, contracts: dict[str, SettingContract], rerun: bool = False) -> FlightReport:
    """The flight in ``out`` scored; ``contracts``: its contract table's settings by name."""
    t0 = None
    per_drone_logs, every_row = {}, {}  # the plan's rows; every row from takeoff to landing
    for vid in ids:
        log = out / f"onboard_{vid}.jsonl"
        every_row[vid] = read_log(log, PHASES) if log.exists() else []
        rows = per_drone_logs[vid] = [r for r in every_row[vid] if r.get("phase", PLAN) == PLAN]
        if rows and t0 is None:
            t0 = rows[0]["t"]
    if t0 is None:
        raise RuntimeError(f"no onboard service flew (see {out}/onboard_*.log)")
    rate = round(1.0 / mission.sample_period)
    t = np.arange(0, int(round(mission.horizon * rate)) + 1) / rate
    signals, components, true_states = {}, {}, {}
    for i, vid in enumerate(ids):
        data = np.loadtxt(out / "vehicles" / f"vehicle{i + 1}.csv", delimiter=",", skiprows=1, usecols=range(0, 11),
                          ndmin=2)
        true_states[vid] = data
        unix = data[:, 0]
        signals[vid] = np.column_stack([np.interp(t0 + t, unix, data[:, k]) for k in (1, 2, 3)])
        components[vid] = ("x", "y", "z")
    write_csv(out / "flight.csv", t, signals, components)
    rho = float(mission.spec.robustness(signals))
    errors, fallbacks, shares, excess, periods = {}, {}, {}, {}, {}
    misses = {}
    for vid in ids:
        rows = per_drone_logs[vid]
        misses[vid], skipped = missed_periods(rows, period_s)
        periods[vid] = len(rows) + skipped
        fallbacks[vid] = sum(1 for r in rows if r["fallback"])
        counts: dict[str, int] = {}
        for r in rows:
            counts[r["setting"]] = counts.get(r["setting"], 0) + 1
        shares[vid] = {k: v / max(len(rows), 1) for k, v in counts.items()}
    doc = json.loads((out / "plan.json").read_text())
    tracking = {}  # drone id -> (|true − planned|∞, tube) at the scoring samples, m
    for d in doc["drones"]:
        planned, _, _, tube = Reference.from_plan_entry(d).at(t)
        error = np.abs(signals[d["id"]] - planned).max(axis=1)
        tracking[d["id"]] = (error, tube)
        errors[d["id"]] = float(error.max())
        excess[d["id"]] = float((error - tube).max())
    write_flight_mcap(out / "flight.mcap", doc, t0, true_states, every_row, mission, signals, t, tracking,
                      camera_dir=out / "camera" if (out / "camera").is_dir() else None)
    write_tum_files(out / "tum", true_states, every_row)
    if rerun:
        write_rerun_recording(out / "flight.rrd", mission, doc, t0, true_states, every_row, t, tracking)
    cpu = {vid: next((r["est_cpu_s"] for r in reversed(per_drone_logs[vid]) if r.get("est_cpu_s") is not None),
                     None) for vid in ids}
    chain = explain(mission.spec, signals)
    atom = chain[-2] if len(chain) > 1 and isinstance(chain[-2].formula, Not) else chain[-1]  # "!(d1 in unsafe)"
    accuracy = {vid: estimate_accuracy(per_drone_logs[vid], true_states[vid], contracts) for vid in ids}
    report = FlightReport(out, rho_planned, rho, ids, errors, fallbacks, shares, codes, wall_s, cpu, excess,
                          {vid: fallbacks[vid] / max(periods[vid], 1) for vid in ids}, periods, misses,
                          f"{atom.formula} at t = {atom.time_s:.2f} s (ρ {atom.value:+.4f})", accuracy)
    _write_report(report, mission, doc, signals, t, tracking, true_states, per_drone_logs, period_s)
    (out / "report.json").write_text(json.dumps(report.to_json(), indent=1))
    return report


def _write_report(r: FlightReport, mission: Mission, doc: dict, signals: dict, t: np.ndarray, tracking: dict,
                  true_states: dict[str, np.ndarray], logs: dict[str, list[dict]], period_s: float) -> None:
    plot_flight(r.out_dir / "flight.png", mission, doc, signals, t, tracking, true_states, logs, period_s)
    lines = [f"# SITL flight: {doc['mission']}", "",
             f"- planned robustness (continuous-time bound): {r.rho_planned:+.4f}",
             f"- **flown robustness** (exact, true state at {1 / doc['sample_period_s']:g} Hz): {r.rho_flown:+.4f} "
             f"({'satisfied' if r.satisfied else 'VIOLATED'}), decided by {r.decided_by}",
             f"- wall time {r.wall_s:.0f} s; exit codes {r.exit_codes}", "",
             "| drone | max tracking error m | narrowest tube m | tube excess m (≤ 0: inside) | controller "
             f"fallbacks | setting share | estimator CPU s (energy J at {CORE_WATTS:g} W) |",
             "|---|---|---|---|---|---|---|"]
    for d in doc["drones"]:
        vid = d["id"]
        share = ", ".join(f"{k}: {v:.0%}" for k, v in sorted(r.setting_share[vid].items(), key=lambda kv: (len(kv[0]), kv[0])))
        cpu = r.estimator_cpu_s.get(vid)
        energy = "-" if cpu is None else f"{cpu:.2f} ({CORE_WATTS * cpu:.1f})"
        lines.append(f"| {vid} | {r.max_tracking_error_m[vid]:.3f} | {np.min(d['tube_m']):.3f} | "
                     f"{r.tube_excess_m[vid]:+.3f} | {r.fallbacks[vid]} of {r.periods[vid]} | {share} | {energy} |")
    if any(r.estimate_accuracy.values()):
        lines += ["", "Estimates against the true position, per setting (ε: ∞-norm over axes of the 90th "
                  "percentile of |error|, m), beside the contract's ε and that of its least accurate profiling "
                  "flight; kept: within the latter:", "",
                  "| drone | setting | estimates | ε flown | ε contract | worst profiled | kept |",
                  "|---|---|---|---|---|---|---|"]
        for vid, per_setting in r.estimate_accuracy.items():
            for setting, a in per_setting.items():
                contract, worst = ("-" if v is None else f"{v:.4f}" for v in (a.contract_m, a.contract_worst_m))
                kept = "not judged" if a.kept is None else ("yes" if a.kept else "**no**")
                lines.append(f"| {vid} | {setting} | {a.estimates} | {a.epsilon_m:.4f} | {contract} | {worst} | {kept} |")
    lines += ["", "![flight](flight.png)", "", "## Events", ""]
    for d in doc["drones"]:
        log = r.out_dir / f"onboard_{d['id']}.log"
        events = [ln for ln in log.read_text().splitlines() if ln.startswith(f"[{d['id']}]")] if log.exists() else []
        lines += [f"- {e}" for e in events]
    lines += ["", "Files: plan.json, flight.csv (`logicflight check` reads it), flight.mcap (opens in Foxglove:",
              "poses, frames, the scene with sets, plans and tubes, estimates, contracts, tube margins, robustness,",
              "events), tum/*.tum (true and estimated trajectories for evo), vehicles/*.csv (true state),",
              "onboard_*.jsonl (every period: reference and tube, estimate, autopilot position, setpoint, "
              "setting, fallback, solve",
              "time, lateness, the estimator's CPU time so far), *.log. flight.png: sets by role with the planned",
              "and flown paths and tubes from above, altitude, tracking error against the tube, estimate error,",
              "the flown robustness over time, the contract (setting), the estimator's energy, lateness."]
    (r.out_dir / "report.md").write_text("\n".join(lines) + "\n")
