"""The onboard service: plan in over Zenoh, estimate, decide, fly — one per companion computer.

``logicflight onboard --config onboard.yaml``. Flow:

1. connect to the fleet (Zenoh client of the ground station's router) and to the
   autopilot (MAVSDK, readiness gates); ask for the plan and verify it (the drone's Gate:
   signed by the configured key, addressed to this vehicle, newer, unexpired);
2. build the controller and start the estimator (restarted from the autopilot's pose just
   before t0), then arm, take off to the plan's first altitude and fly to its first point,
   so that the first period is on time;
3. from t0 on, time-triggered at the control period h (plus ``tick_offset_s``): the latest
   estimate (an anytime VO on the downward camera, or kiss-icp on the LiDAR, in its own
   process, :mod:`onboard.estimator_process`,
   run at the setting the controller chose last period, carried forward to the tick with
   the autopilot's velocity) → the contract-driven MPC → an acceleration setpoint through
   the autopilot link (ENU → NED there);
4. publish State (10 Hz, with the plan version flown), Contract and Health (2 Hz); at the
   plan's end hold, then land.

Operator commands and replans (signed, through the drone's Gate) act at the next period:
``hold`` (PX4 Hold; no setpoints), ``resume`` (offboard again, the controller restarted from
the present state on the plan as it stands now), ``land``; a new plan version is taken over
when it has the flown plan's t0 and its reference now lies within its tube of the flown
one's (a replan keeps the elapsed part), else refused with an event. Periods are timed on
``time.monotonic``; a late loop skips to the present period, never catches up in a burst.

Failsafes (``FailsafePolicy``): plan loss (none arrives in time) → land or hold; a plan
whose t0 has passed is refused (so is, after a restart, every plan version the gate's
memory in ``state_dir`` has seen: a restarted service never re-flies on its own); ground
station loss → continue within the tube (the plan is on board) or hold; estimator loss
(no valid estimate for ``estimator_timeout_s``) → hold or land, and before that, after an
invalid or gated estimate, the estimator restarts from the autopilot's pose (at most every
``estimator_reanchor_s``; each restart is an event); autopilot telemetry older than
``telemetry_max_age_s`` → hold, then land; controller fallback (soft/brake) is reported in
Health and flying continues; any exception in flight → hold, then land, then the error; a
stop in flight (SIGTERM, as systemd's ``systemctl stop``, or Ctrl-C) → hold, then land, then exit
130 (a second stop exits at once).
The autopilot link's watchdog (its own thread) brakes, holds and lands on its own if this
loop hangs or dies.

Exit codes: ``EXIT_FLOWN`` 0, ``EXIT_NO_PLAN`` 1, ``EXIT_ESTIMATOR_LOST`` 4, ``EXIT_WATCHDOG`` 5,
``EXIT_LANDED_ON_COMMAND`` 6, ``EXIT_TELEMETRY_LOST`` 7, ``EXIT_CLOCK`` 8 (the clock offset to the
ground station beyond ``max_clock_offset_s``, or not measurable: not flown); a configuration or
start-up error 2, an internal error 3 (with its message).
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import queue
import time
from pathlib import Path
from typing import Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from onboard.control.config import ControllerConfig
from onboard.control.fbl.quadrotor import AttitudeConfig, AttitudeSetpoint, FblQuadrotorMPC
from onboard.control.rampc import ContractMPC
from onboard.estimation.vo import VOConfig
from onboard.estimator_process import GROUND_MAX_AGE_S, EstimatorError, EstimatorProcess
from onboard.log_rows import PLAN
from onboard.reference import Reference
from onboard.vehicle.frames import (body_pose, camera_pose, euler_zyx_deg, rotation_from_wxyz,
                                    rotation_ned_frd_to_enu_flu, yaw_ned_to_enu)
from onboard.vehicle.link import AutopilotLink, LinkConfig, LinkError, SetpointENU, odometry_quality
from wire.clock import ClockUnmeasured
from wire.contracts import published_svo_table, read_contracts
from wire.keys import vehicle_key
from wire.messages import Contract, Health, Plan, State
from wire.session import SessionConfig, ZenohSecurity, open_session
from wire.signing import Gate, load_private_key, load_trusted_keys, read_passphrase
from wire.vehicle_model import read_vehicle_model
from wire.validation import YAMLInputError, describe, load_yaml_file



VO_ANCHOR_LEAD_S = 0.3  # s before t0: the VO restarts from the autopilot's pose (its first estimates are ready by t0)
ESTIMATOR_FIRST_WAIT_S = 6.0  # s after listening: a first estimator process that heard no frame is started again
ESTIMATOR_RESTART_LEAD_S = 2.0  # s before t0: the latest it is
STOP_LANDING_WAIT_S = 15.0  # s a stopped service waits for the landing it commanded (the unit allows 45 s)
CLOCK_ATTEMPTS = 3  # rounds of clock queries before the offset counts as unmeasurable


# How a flight ended: the process's exit code (2 and 3 are the command line's bad input and
# internal error)
EXIT_FLOWN, EXIT_NO_PLAN = 0, 1
EXIT_ESTIMATOR_LOST, EXIT_WATCHDOG, EXIT_LANDED_ON_COMMAND, EXIT_TELEMETRY_LOST, EXIT_CLOCK = 4, 5, 6, 7, 8


def default_state_dir() -> Path:
    """$XDG_STATE_HOME/logicflight (default ~/.local/state/logicflight)."""
    return Path(os.environ.get("XDG_STATE_HOME") or Path.home() / ".local" / "state") / "logicflight"


def outside_its_contract(apart_m: float, contract_error_m: float | None,
                         autopilot_error_m: float | None) -> bool:
    """An estimate ``apart_m`` (∞-norm, m) from the autopilot's position breaks its setting's
    contract (error ≤ ``contract_error_m``) when the autopilot's own position is within
    ``autopilot_error_m`` of the truth: apart > contract + autopilot. Never when either is
    unknown (None)."""
    if contract_error_m is None or autopilot_error_m is None:
        return False
    return apart_m > contract_error_m + autopilot_error_m


def _finite_list(x) -> list[float] | None:
    """A vector as a JSON list, or None while it is unknown (not finite)."""
    x = np.asarray(x, float)
    return x.tolist() if np.all(np.isfinite(x)) else None


def keep_previous_log(path: Path) -> Path:
    """``path``, after moving a non-empty log already there aside to ``<stem>.<its time>
    <suffix>`` (its modification time, UTC, to the second): a restarted service keeps the log of
    the run before it."""
    path = Path(path)
    if path.is_file() and path.stat().st_size > 0:
        stamp = time.strftime("%Y%m%dT%H%M%S", time.gmtime(path.stat().st_mtime))
        aside = path.with_name(f"{path.stem}.{stamp}{path.suffix}")
        k = 1
        while aside.exists():
            aside, k = path.with_name(f"{path.stem}.{stamp}-{k}{path.suffix}"), k + 1
        path.rename(aside)
    return path


def unix_time_of(monotonic_s: float, now_unix_s: float, now_monotonic_s: float) -> float:
    """A ``time.monotonic()`` stamp as UNIX time (s), given this moment on both clocks."""
    return now_unix_s - (now_monotonic_s - monotonic_s)


def autopilot_position_at(tel, tick_unix_s: float, now_unix_s: float, now_monotonic_s: float) -> np.ndarray:
    """The autopilot's last position (ENU m) carried at its velocity from when the autopilot
    measured it (``tel.stamp``, monotonic s) to the period's time ``tick_unix_s`` (UNIX s);
    this moment is ``now_unix_s`` (UNIX) and ``now_monotonic_s`` (monotonic)."""
    measured_unix_s = unix_time_of(tel.stamp, now_unix_s, now_monotonic_s)
    return tel.position_m + tel.velocity_mps * (tick_unix_s - measured_unix_s)


class ServiceError(RuntimeError):
    """The service cannot start or fly; the message says why."""


class FailsafePolicy(BaseModel):
    model_config = ConfigDict(extra="forbid")
    plan_loss: Literal["hold", "land"] = "land"
    link_loss: Literal["continue", "hold"] = "continue"
    estimator_loss: Literal["hold", "land"] = "hold"
    estimator_timeout_s: float = Field(0.5, gt=0)
    estimator_gate_m: float = Field(0.5, gt=0, description="reject an estimate this far from the autopilot's")
    # m: how far the autopilot's own position may be from the truth at a tick (noise and
    # latency; motion capture: millimetres, GPS: metres). Set, an estimate further from the
    # autopilot's position (∞-norm) than its setting's contract error (the table's error_m)
    # plus this is outside its contract — the controller's tube does not cover it — and is
    # rejected as a gated one is (the VO restarts from the autopilot's pose). None: only
    # estimator_gate_m applies
    autopilot_position_error_m: float | None = Field(None, gt=0)
    # s: an estimate whose frame is this old at the tick is stale (not used); None: three
    # control periods. A 10 Hz LiDAR's sweeps are up to 0.1 s old when they arrive and the
    # next comes 0.1 s later: its flights need more (the SITL harness sets 0.25 s)
    estimate_max_age_s: float | None = Field(None, gt=0)
    # s: after an invalid or gated estimate, restart the VO from the autopilot's pose, at most
    # this often (a VIO reset against EKF2); None: never (the VO restarts from its own last
    # valid pose, which after a loss is behind the drone)
    estimator_reanchor_s: float | None = Field(0.2, gt=0)
    plan_wait_s: float = Field(30.0, gt=0)
    # s: autopilot telemetry (its position) older than this at a tick → hold, then land (the
    # MAVLink stream ended or froze: nothing may steer on its last value)
    telemetry_max_age_s: float = Field(0.5, gt=0)
    # s: the drone's clock may differ from the ground station's by at most this (measured over
    # Zenoh before take-off, reported in Health); beyond it, or with no answer, it does not fly.
    # The plan's times are the ground station's: 0.1 s at 0.75 m/s is 7.5 cm of tube. None: not checked
    max_clock_offset_s: float | None = Field(0.1, gt=0)
    # the autopilot link's watchdog (its own thread, onboard.vehicle.watchdog): a setpoint
    # older than watchdog_deadline_s → brake at watchdog_brake_mps2, then hold, then land. A
    # stall at speed v runs on v·deadline before the brake is sent, then as far as the vehicle
    # needs to stop (measured from 1.05 m/s on the emulator: 0.55 m in all at the defaults,
    # 0.36 m at 0.08 s and 5 m/s²). A shorter deadline also brakes on a loop that is only late
    # (the default is four periods of 50 ms)
    watchdog_deadline_s: float = Field(0.2, gt=0)
    watchdog_brake_mps2: float = Field(3.0, ge=0, description="0: a zero-velocity setpoint at once")


class LoopFault(BaseModel):
    """SITL fault injection into the control loop, ``start_s`` after t0 (the kinds of
    :mod:`sitl.faults`): ``stall`` stops it for ``duration_s`` cooperatively (an ``await``:
    other coroutines run), ``stall-blocking`` holds the event loop itself (as a C call or a
    blocking write would), ``loop-exception`` raises in it (a bug)."""

    model_config = ConfigDict(extra="forbid")
    kind: Literal["stall", "stall-blocking", "loop-exception"] = "stall"
    start_s: float = Field(ge=0)
    duration_s: float = Field(0.0, ge=0)



def link_config(cfg: "OnboardConfig") -> LinkConfig:
    """The autopilot link of a configuration: its MAVLink URL and system id, home, the
    controller's period, the parameters to check, and the watchdog's deadline and brake."""
    return LinkConfig(url=cfg.mavlink_url, sysid=cfg.sysid, home_enu_m=cfg.home_enu_m, period_s=cfg.control.period_s,
                      expected_params=cfg.expected_params, deadline_s=cfg.failsafe.watchdog_deadline_s,
                      brake_mps2=cfg.failsafe.watchdog_brake_mps2)


CONTROLLERS = "rampc, sampc, fbl-rmpc or fixed:SETTING"


def controller_kind(name: str) -> tuple[str, str | None]:
    """A controller's name → (policy, the one setting it flies or None): "rampc" the robust
    contract MPC, "sampc" the chance-constrained one, "fbl-rmpc" the robust one at attitude
    level (:func:`attitude_level`), "fixed:SETTING" the robust MPC held at one setting of the
    table. ValueError for anything else."""
    if name in ("rampc", "sampc", "fbl-rmpc"):
        return ("chance" if name == "sampc" else "robust"), None
    if name.startswith("fixed:") and name.removeprefix("fixed:"):
        return "robust", name.removeprefix("fixed:")
    raise ValueError(f"controller must be {CONTROLLERS}, got {name!r}")


def attitude_level(name: str) -> bool:
    """Whether the controller ``name`` commands attitude and thrust (FBL-RMPC,
    :mod:`onboard.control.fbl.quadrotor`) rather than accelerations."""
    return name == "fbl-rmpc"


SERVICE_ACTUATION = "at_tick"
"""When the service's inputs act (``ControllerConfig.actuation``): each period decides at its tick
on the latest estimate carried to the tick and sends the setpoint at once, so an input acts the
identified dead time after the tick, whatever the setting. Every controller that stands for the
service's (SITL flights, ``plan --for-flight``) takes this."""


class OnboardConfig(BaseModel):
    """The onboard service's configuration (YAML; ``dump()`` writes every default)."""

    model_config = ConfigDict(extra="forbid")
    vehicle: str
    fleet: str = "fleet"
    # the ground station's public key (a .pub file), or a keyring folder of its keys (*.pub
    # and a 'revoked' list: during a key rotation both the old and the new key are trusted)
    public_key: Path
    # the drone's own private key (logicflight keys DIR --name d1): its State, Contract and
    # Health are signed with it, so that the ground station believes them only from this drone
    # (its --drone-keys holds d1.pub); None: unsigned telemetry
    private_key: Path | None = None
    private_key_passphrase_file: Path | None = None  # the passphrase of an encrypted private_key
    connect: list[str] = ["tcp/127.0.0.1:7447"]  # the ground station's router
    # TLS / mutual TLS (this drone's certificate, its common name the drone's id) and its
    # login on the router (wire.session.ZenohSecurity); None: plain TCP, no login
    zenoh_security: ZenohSecurity | None = None
    sensor_connect: list[str] = []  # the drone's local bus with the camera or LiDAR (empty: the fleet session)
    mavlink_url: str = "udpin://0.0.0.0:14540"
    # the autopilot's MAVLink system id: the link refuses any other (None: the first autopilot)
    sysid: int | None = Field(None, ge=1, le=255)
    # parameters the autopilot must have before arming (the offboard-loss failsafe the
    # watchdog relies on: COM_OF_LOSS_T s, COM_OBL_RC_ACT 0 position .. 4 land, 5 hold; the
    # ground-link loss action NAV_DLL_ACT); arming is refused, naming each that differs
    expected_params: dict[str, float] = {"COM_OF_LOSS_T": 1.0}
    home_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # vo: downward camera frames on <fleet>/v/<id>/camera; lidar: LiDAR sweeps on .../lidar
    # (kiss-icp); autopilot: the autopilot's own position (no estimator in the loop)
    estimator: Literal["vo", "lidar", "autopilot"] = "vo"
    # where the VO's ground-plane depth gets the camera's distance to the ground: "frame", the
    # camera frames' own range (the SITL camera's rangefinder); "autopilot", for frames without
    # one (a real camera's), the autopilot's rangefinder (DISTANCE_SENSOR, taken along the
    # camera's axis) while it reads, else its altitude above the mission's ground plane z = 0
    # (flat ground)
    camera_height: Literal["frame", "autopilot"] = "frame"
    vo_settings: list[str] = ["50", "100", "200", "400"]
    # "published" (the SVO paper's VO table) or a contract-table path (logicflight profile)
    contracts: str = "published"
    controller: str = "rampc"  # rampc | sampc | fbl-rmpc | fixed:SETTING (:func:`controller_kind`)
    # fbl-rmpc: the thrust-attitude law and its limits (hover thrust: the autopilot's MPC_THR_HOVER)
    attitude: AttitudeConfig = Field(default_factory=AttitudeConfig)
    # an identified vehicle model (logicflight identify): its axes (dead time, lag, drag) and
    # W replace those of ``control``; None: ``control`` as written
    model: Path | None = None
    # the controller's weights and model; the service decides at the tick (SERVICE_ACTUATION)
    control: ControllerConfig = Field(default_factory=lambda: ControllerConfig(actuation=SERVICE_ACTUATION))
    failsafe: FailsafePolicy = Field(default_factory=FailsafePolicy)
    log_path: Path | None = None  # JSON lines, a row per control period from takeoff to landing (onboard.log_rows)
    # the gate's memory: the last accepted plan version and command id survive a restart, so
    # that a restarted service flies no plan it accepted before and obeys no captured command
    state_dir: Path = Field(default_factory=default_state_dir)
    loop_faults: list[LoopFault] = []  # SITL fault injection
    forward_odometry: bool = False  # also send each accepted VO estimate to PX4 as ODOMETRY (EKF2)
    # s after t0 + k·h at which period k runs (0 ≤ offset < h): services sharing a computer
    # (SITL) are staggered so that they do not all wake at once; the reference is continuous
    tick_offset_s: float = Field(0.0, ge=0)
    # threads the estimator's library may use in its process (OpenCV, kiss-icp; None: its
    # default, one per core); services that share a computer (SITL) take 1: on a busy machine
    # a second thread costs ~50 % more CPU
    opencv_threads: int | None = Field(None, ge=1)
    # VO tuning that is not a knob (``onboard.estimation.vo.VOConfig`` fields, e.g. window_px,
    # detect_scale); empty: its defaults
    vo_tuning: dict[str, float] = {}

    @model_validator(mode="after")
    def _known_vo_tuning(self) -> "OnboardConfig":
        try:
            VOConfig.with_overrides(self.vo_tuning)
        except ValueError as exc:
            raise ValueError(f"vo_tuning: {exc}") from None
        return self

    @field_validator("control", mode="before")
    @classmethod
    def _decided_at_the_tick(cls, value):
        if isinstance(value, ControllerConfig):
            value = value.model_dump(include=value.model_fields_set)
        if isinstance(value, dict):
            if value.get("actuation", SERVICE_ACTUATION) != SERVICE_ACTUATION:
                raise ValueError(f"actuation: the onboard service decides at the tick on the estimate carried "
                                 f"to it ({SERVICE_ACTUATION}), not {value['actuation']!r}")
            return {**value, "actuation": SERVICE_ACTUATION}
        return value

    @field_validator("controller")
    @classmethod
    def _known_controller(cls, name: str) -> str:
        controller_kind(name)
        return name

    @model_validator(mode="after")
    def _contracts_for_the_estimator(self) -> "OnboardConfig":
        if self.estimator == "lidar" and self.contracts == "published":
            raise ValueError("contracts: there is no published LiDAR contract table; give the path of one "
                             "measured with logicflight profile ... --estimator lidar")
        return self

    @model_validator(mode="after")
    def _offset_within_period(self) -> "OnboardConfig":
        if self.tick_offset_s >= self.control.period_s:
            raise ValueError(f"tick_offset_s ({self.tick_offset_s}) must be below the control period "
                             f"({self.control.period_s} s)")
        return self

    def dump(self) -> str:
        return yaml.safe_dump(json.loads(self.model_dump_json()), sort_keys=False)


def drone_signing_key(cfg: OnboardConfig):
    """The drone's own private key (None without one), decrypted with its passphrase file."""
    if cfg.private_key is None:
        return None
    passphrase = None if cfg.private_key_passphrase_file is None else read_passphrase(cfg.private_key_passphrase_file)
    return load_private_key(cfg.private_key, passphrase)


def load_config(path: str | Path) -> OnboardConfig:
    path = Path(path)
    try:
        data = load_yaml_file(path)
    except FileNotFoundError:
        raise ServiceError(f"{path}: no such config file") from None
    except YAMLInputError as exc:
        raise ServiceError(str(exc)) from None
    except yaml.YAMLError as exc:
        raise ServiceError(f"{path}: not YAML ({exc})") from None
    try:
        return OnboardConfig.model_validate(data or {})
    except ValidationError as exc:
        raise ServiceError(f"{path}: {describe(exc)}") from None


def contract_table(cfg: OnboardConfig):
    """The configured contract table; ValueError if it is not the estimator's."""
    table = published_svo_table(cfg.control.period_s) if cfg.contracts == "published" else read_contracts(cfg.contracts)
    if cfg.estimator != "autopilot" and (cfg.estimator == "lidar") != (table.estimator == "lidar"):
        raise ValueError(f"{cfg.contracts}: a contract table of the {table.estimator} estimator, "
                         f"but this service flies {cfg.estimator}")
    return table


def controller_config(cfg: OnboardConfig) -> ControllerConfig:
    """The controller's configuration: ``control`` with the vehicle model's axes and W (if
    ``model`` is set) and the policy of ``controller``, with the service's timing, which
    ``OnboardConfig.control`` always has (``at_tick``: each period decides at its tick on the
    latest estimate carried to the tick, and the setpoint goes out at once; the identified dead
    time runs from the tick); ValueError names a bad model file."""
    control = cfg.control
    if cfg.model is not None:
        # fbl-rmpc's law cancels the model's bias (unless the config gives its own)
        compensated = attitude_level(cfg.controller) and cfg.attitude.bias_mps2 is None
        control = control.with_vehicle_model(read_vehicle_model(cfg.model), bias_compensated=compensated)
    return control.model_copy(update={"policy": controller_kind(cfg.controller)[0]})


def attitude_setpoint(sp: AttitudeSetpoint) -> SetpointENU:
    """The link's setpoint of the attitude law's output."""
    return SetpointENU(attitude_enu_flu=sp.R_enu_flu, thrust=sp.thrust)


def _heading_enu(q_wxyz_ned: np.ndarray) -> float:
    """The heading (ENU, rad from east) of an attitude quaternion body FRD → NED (east if unknown)."""
    if not np.all(np.isfinite(q_wxyz_ned)):
        return 0.0
    return yaw_ned_to_enu(math.radians(euler_zyx_deg(rotation_from_wxyz(q_wxyz_ned))[2]))


def _sensor_pose_of(tel, estimator: str) -> np.ndarray:
    """The estimator's sensor pose T_world_sensor (4×4, mission ENU) that the autopilot's
    telemetry implies: the downward camera's (vo), or the body's (lidar: the LiDAR sits at
    the body origin, axes FLU)."""
    R = rotation_ned_frd_to_enu_flu(rotation_from_wxyz(tel.attitude_wxyz_ned))
    return (body_pose if estimator == "lidar" else camera_pose)(tel.position_m, R)


def _reanchor(worker: EstimatorProcess, tel, estimator: str) -> None:
    """Restart the estimator from the autopilot's sensor pose, at the UNIX time of that position
    (the telemetry's stamp is time.monotonic()) and with its velocity."""
    worker.reanchor(_sensor_pose_of(tel, estimator), time.time() - (time.monotonic() - tel.stamp),
                    tel.velocity_mps)


async def _take_in_what_arrived() -> None:
    """Let the link's streams read what has arrived before the period decides: MAVSDK hands a
    message to the event loop from its own thread (one turn delivers it, a second lets the
    stream's task read it), and a loop that woke late has a backlog waiting."""
    for _ in range(2):
        await asyncio.sleep(0)


def _error_note(worker: EstimatorProcess | None) -> str:
    """" (estimator: <its last error>)", or "" when it has none."""
    return f" (estimator: {worker.error})" if worker is not None and worker.error else ""


class OnboardService:
    def __init__(self, cfg: OnboardConfig) -> None:
        self.cfg = cfg
        self.plan: Plan | None = None  # the newest accepted plan (from the link's thread)
        self._commands: queue.SimpleQueue = queue.SimpleQueue()  # accepted Commands (from the link's thread)
        self.events: list[str] = []
        self._log = open(keep_previous_log(cfg.log_path), "w") if cfg.log_path else None
        self._worker: EstimatorProcess | None = None
        self._phase = ""  # takeoff, hover, plan, landing (onboard.log_rows): what the log rows say
        # fbl-rmpc: this period's commanded acceleration (ENU m/s², (3,)) and until when (monotonic s)
        # the attitude law may re-send it
        self._held: tuple[np.ndarray, float] | None = None
        self.clock_offset_s = 0.0  # s: the ground station's clock minus this one's (Health)

    def _event(self, text: str) -> None:
        self.events.append(text)
        print(f"[{self.cfg.vehicle}] {text}", flush=True)

    def _link_event(self, text: str) -> None:
        if text.startswith(("watchdog", "owner back", "link closed", "land on close", "connected to system",
                            "parameters as expected", "offboard start refused")):
            self._event(text)  # what the link does or checks on its own (the rest is the service's own doing)

    def _on_plan(self, plan: Plan) -> None:
        self.plan = plan

    @property
    def gate_memory_path(self) -> Path:
        return self.cfg.state_dir / f"{self.cfg.fleet}-{self.cfg.vehicle}.gate.json"

    async def _wait_for_plan(self) -> Plan | None:
        """The first accepted plan whose t0 is still ahead; None after ``plan_wait_s``. A plan
        whose t0 has passed is refused (a late or restarted service never catches up)."""
        deadline = time.monotonic() + self.cfg.failsafe.plan_wait_s
        refused = 0
        while time.monotonic() < deadline:
            plan = self.plan
            if plan is not None and plan.version > refused:
                if plan.t0 > time.time():
                    return plan
                self._event(f"plan {plan.plan_id} v{plan.version} refused: its t0 passed "
                            f"{time.time() - plan.t0:.1f} s ago (never caught up); waiting for a newer version")
                refused = plan.version
            await asyncio.sleep(0.05)
        return None

    async def _clock_ok(self, fleet_link) -> bool:
        """Measure the clock offset to the ground station (kept for Health); False (with an
        event) when it is beyond ``max_clock_offset_s`` or cannot be measured."""
        limit = self.cfg.failsafe.max_clock_offset_s
        for _ in range(CLOCK_ATTEMPTS):  # a busy ground station may miss a round
            try:
                measured = await asyncio.to_thread(fleet_link.clock_offset)
                break
            except ClockUnmeasured as exc:
                why = str(exc)
                await asyncio.sleep(0.5)
        else:
            self._event(f"clock offset to the ground station not measured ({why})"
                        + (": not flying" if limit is not None else ""))
            return limit is None
        self.clock_offset_s = measured.offset_s
        self._event(f"clock offset to the ground station {1e3 * measured.offset_s:+.1f} ms "
                    f"(± {1e3 * measured.rtt_s / 2:.1f} ms)")
        if limit is not None and abs(measured.offset_s) > limit:
            self._event(f"clock offset {measured.offset_s:+.3f} s beyond failsafe.max_clock_offset_s ({limit:g} s): "
                        "not flying (synchronise the clocks, e.g. chrony against the ground station)")
            return False
        return True

    async def _hold_then_land(self, ap: AutopilotLink, landing_wait_s: float = 20.0) -> None:
        """The end of every failure in flight: Hold (brake to a stop), then Land, each tried,
        and wait for the landing (up to ``landing_wait_s``)."""
        if not ap.latest.armed:
            return
        for what, call in (("holding", ap.hold), ("landing", ap.land)):
            try:
                await call()
                self._event(what)
            except Exception as exc:  # noqa: BLE001 — try the next step whatever this one did
                self._event(f"{what} failed: {exc}")
            if what == "holding":
                await asyncio.sleep(1.0)
        await self._wait_landed(ap, landing_wait_s)

    async def _wait_landed(self, ap: AutopilotLink, timeout_s: float = 20.0) -> None:
        end = time.monotonic() + timeout_s
        while ap.latest.armed and time.monotonic() < end:
            await asyncio.sleep(0.2)
        self._event("landed" if not ap.latest.armed else f"land did not finish in {timeout_s:g} s")

    async def run(self) -> int:
        from wire.links import VehicleLink

        cfg = self.cfg
        gate = Gate(cfg.fleet, cfg.vehicle, load_trusted_keys(cfg.public_key), memory=self.gate_memory_path)
        if gate.plan_version:
            self._event(f"plan versions up to {gate.plan_version} were accepted before this start "
                        f"({self.gate_memory_path}): only a newer one is flown")
        session_config = SessionConfig(mode="client", connect=cfg.connect)
        if cfg.zenoh_security is not None:
            session_config = cfg.zenoh_security.apply(session_config, cfg.fleet)
        session = open_session(session_config)
        fleet_link = VehicleLink(session, gate, on_plan=self._on_plan, on_command=self._commands.put,
                                 signing_key=drone_signing_key(cfg))
        try:
            async with AutopilotLink(link_config(cfg), on_event=self._link_event) as ap:
                self._event("autopilot ready")
                plan = await self._wait_for_plan()
                if plan is None:
                    self._event(f"no plan within {cfg.failsafe.plan_wait_s} s: {cfg.failsafe.plan_loss}")
                    return EXIT_NO_PLAN
                if not await self._clock_ok(fleet_link):
                    return EXIT_CLOCK
                self._phase = "takeoff"
                phases = asyncio.create_task(self._log_phases(ap, plan)) if self._log else None
                try:
                    return await self._take_off_and_fly(ap, plan, fleet_link, gate)
                except asyncio.CancelledError:
                    # stopped (SIGTERM, as systemd's stop, or Ctrl-C): never leave the drone in the air
                    self._phase = "landing"
                    self._event("stopped in flight (SIGTERM or Ctrl-C): hold, then land")
                    await self._hold_then_land(ap, STOP_LANDING_WAIT_S)
                    raise
                except Exception as exc:
                    self._phase = "landing"
                    self._event(f"failure in flight ({type(exc).__name__}: {exc}): hold, then land")
                    await self._hold_then_land(ap)
                    raise
                finally:
                    if phases is not None:
                        phases.cancel()
        finally:
            if self._worker is not None:
                self._worker.stop()
            fleet_link.close()
            session.close()
            if self._log:
                self._log.close()

    async def _take_off_and_fly(self, ap: AutopilotLink, plan: Plan, fleet_link, gate) -> int:
        """Build the controller, start the estimator, take off to the plan's start, fly it, land."""
        cfg = self.cfg
        worker = None
        self._event(f"plan {plan.plan_id} v{plan.version} accepted, t0 in {plan.t0 - time.time():.1f} s")
        ref = Reference.from_plan(plan)
        # Everything the loop needs is built before take-off, so the first period is on
        # time: the estimator's process starts now (its imports take seconds on a busy
        # computer) and restarts from the autopilot's pose just before t0.
        table = contract_table(cfg)
        only = controller_kind(cfg.controller)[1]
        if attitude_level(cfg.controller):
            hover = cfg.attitude.hover_thrust
            if hover is None:
                hover = await ap.read_param("MPC_THR_HOVER")
                self._event(f"hover thrust {hover:g} (the autopilot's MPC_THR_HOVER)")
            bias = None if cfg.model is None else read_vehicle_model(cfg.model).per_axis("bias_mps2")
            try:
                ctl = self.ctl = FblQuadrotorMPC(table, controller_config(cfg), cfg.attitude, hover, bias)
            except ValueError as exc:
                raise ServiceError(f"fbl-rmpc: {exc}") from None
        else:
            ctl = self.ctl = ContractMPC(table, controller_config(cfg), only=only)
        if cfg.estimator != "autopilot":
            worker = self._worker = self._start_estimator(ctl, ap)
        feeder = asyncio.create_task(self._feed_camera_height(ap)) \
            if cfg.estimator == "vo" and cfg.camera_height == "autopilot" else None
        try:
            return await self._take_off_fly_land(ap, ctl, plan, ref, worker, fleet_link, gate)
        finally:
            if feeder is not None:
                feeder.cancel()

    async def _take_off_fly_land(self, ap: AutopilotLink, ctl: ContractMPC, plan: Plan, ref: Reference,
                                 worker: EstimatorProcess | None, fleet_link, gate) -> int:
        """Take off to the plan's start, hover until t0, fly the plan, land; the exit code (``EXIT_*``)."""
        cfg, start = self.cfg, plan.p_m[0]
        await ap.arm()
        await ap.takeoff(float(start[2] - cfg.home_enu_m[2]))
        await ap.start_offboard(SetpointENU(position_m=start))
        self._phase = "hover"
        worker = await self._hover_until_t0(ap, ctl, plan, worker)
        tel = ap.latest
        law = None  # fbl-rmpc: the attitude law at its own rate
        if isinstance(ctl, FblQuadrotorMPC):
            notes = ctl.start(ref, tel.position_m, tel.velocity_mps, phase_s=cfg.tick_offset_s,
                              yaw_rad=_heading_enu(tel.attitude_wxyz_ned))
            law = asyncio.create_task(self._attitude_law(ap, ctl))
        else:
            notes = ctl.start(ref, tel.position_m, tel.velocity_mps, phase_s=cfg.tick_offset_s)
        for n in notes:
            self._event(n)
        if worker is not None:
            worker.setting = ctl.ings[ctl.sigma].name
        self._phase = PLAN
        try:
            code = await self._fly(ap, ctl, ref, plan, fleet_link, gate, worker)
        finally:
            self._held = None
            if law is not None:
                law.cancel()
        self._phase = "landing"
        if code != EXIT_LANDED_ON_COMMAND:
            try:
                await ap.stop_offboard()
            except Exception as exc:  # noqa: BLE001 — not in offboard any more (a failsafe acted)
                self._event(f"offboard stop: {exc}")
            await ap.land()
        await self._wait_landed(ap)
        return code

    async def _attitude_law(self, ap: AutopilotLink, ctl: FblQuadrotorMPC) -> None:
        """The linearising law between the MPC's periods, at ``attitude.rate_hz``: this
        period's commanded acceleration (``_held``, valid until the next period's) at the
        latest velocity, sent without feeding the watchdog (:meth:`AutopilotLink.refresh`).
        Nothing is sent once the held acceleration is a period old: a control loop that
        stops deciding is the watchdog's to brake."""
        dt, failed = 1.0 / self.cfg.attitude.rate_hz, False
        while True:
            await asyncio.sleep(dt)
            held = self._held
            if held is None or time.monotonic() >= held[1]:
                continue
            try:
                await ap.refresh(attitude_setpoint(ctl.setpoint(held[0], ap.latest.velocity_mps)))
            except LinkError as exc:
                if not failed:
                    self._event(f"attitude setpoint between periods not sent ({exc})")
                failed = True

    async def _log_phases(self, ap: AutopilotLink, plan: Plan) -> None:
        """A log row every control period outside the plan's (takeoff, hover, landing:
        :mod:`onboard.log_rows`); the plan's own rows are ``_fly``'s. Runs until cancelled."""
        while True:
            if self._phase != PLAN:
                tel, now = ap.latest, time.time()
                est = None if self._worker is None else self._worker.poll()
                self._log.write(json.dumps({
                    "t": now, "phase": self._phase, "t_plan": now - plan.t0, "p_ap": _finite_list(tel.position_m),
                    "v_ap": _finite_list(tel.velocity_mps), "mode": tel.flight_mode, "armed": tel.armed,
                    "landed": tel.landed_state,
                    "p_est": _finite_list(est.position_m) if est is not None and est.valid else None}) + "\n")
            await asyncio.sleep(self.cfg.control.period_s)

    async def _feed_camera_height(self, ap: AutopilotLink) -> None:
        """Every control period, tell the estimator the camera's distance to the ground (for
        frames without a range, ``camera_height: autopilot``): the autopilot's rangefinder
        reading if it is fresh, else its altitude above z = 0; each at the UNIX time it was
        received. Runs until cancelled."""
        while True:
            worker, tel = self._worker, ap.latest
            if worker is not None and tel.stamp > 0:
                now, now_mono = time.time(), time.monotonic()
                if now_mono - tel.ground_distance_stamp <= GROUND_MAX_AGE_S:
                    worker.ground(unix_time_of(tel.ground_distance_stamp, now, now_mono),
                                  range_m=tel.ground_distance_m)
                else:
                    worker.ground(unix_time_of(tel.stamp, now, now_mono), height_m=float(tel.position_m[2]),
                                  climb_mps=float(tel.velocity_mps[2]))
            await asyncio.sleep(self.cfg.control.period_s)

    @property
    def _sensor_key(self) -> str:
        return vehicle_key(self.cfg.fleet, self.cfg.vehicle, "lidar" if self.cfg.estimator == "lidar" else "camera")

    async def _hover_until_t0(self, ap: AutopilotLink, ctl: ContractMPC, plan: Plan,
                              worker: EstimatorProcess | None) -> EstimatorProcess | None:
        """Hold the plan's start in offboard until t0, streaming setpoints every period; an
        estimator with no sensor frame within ESTIMATOR_FIRST_WAIT_S is started again once,
        off the loop; the VO restarts from the autopilot's pose just before t0. Returns the
        estimator that flies (ServiceError if it cannot be ready)."""
        cfg, start = self.cfg, plan.p_m[0]
        anchored = worker is None  # the estimator ran while hovering; it restarts from the autopilot's pose
        restarted = False  # a silent sensor bus gets one new estimator process (a new session)
        restarting: asyncio.Task | None = None  # that process, being started off the loop
        while time.time() < plan.t0 - cfg.control.period_s:
            if restarting is not None and restarting.done():
                worker, restarting = restarting.result(), None
                self._worker = worker
            if worker is not None and restarting is None and not worker.ready:
                try:
                    worker.check_ready(None if restarted else ESTIMATOR_FIRST_WAIT_S)
                except EstimatorError as exc:
                    if restarted or time.time() > plan.t0 - ESTIMATOR_RESTART_LEAD_S:
                        raise ServiceError(f"{self._sensor_key}: {exc}") from None
                    self._event(f"{self._sensor_key}: {exc}; the estimator starts again")
                    self._worker = None  # the restart owns it now
                    restarting = asyncio.create_task(self._restart_estimator(worker, ctl, ap))
                    restarted = True
            if not anchored and restarting is None and time.time() >= plan.t0 - VO_ANCHOR_LEAD_S:
                _reanchor(worker, ap.latest, cfg.estimator)
                anchored = True
            await ap.setpoint(SetpointENU(position_m=start))
            await asyncio.sleep(min(cfg.control.period_s, max(0.0, plan.t0 - cfg.control.period_s - time.time())))
        if restarting is not None:
            worker = self._worker = await restarting
        if not anchored:
            _reanchor(worker, ap.latest, cfg.estimator)
        return worker

    async def _restart_estimator(self, old: EstimatorProcess, ctl: ContractMPC, ap: AutopilotLink) -> EstimatorProcess:
        """Stop ``old`` and start a new estimator process, in a thread: stopping waits up to
        3 s for the old process and starting spawns an interpreter, and the hover setpoints
        must stream on meanwhile (a blocked loop is a stalled one to the watchdog)."""
        def restart() -> EstimatorProcess:
            old.stop()
            return self._start_estimator(ctl, ap)

        return await asyncio.to_thread(restart)

    def _start_estimator(self, ctl: ContractMPC, ap: AutopilotLink) -> EstimatorProcess:
        """The estimator in its own process on the sensor's bus, from the autopilot's pose."""
        cfg = self.cfg
        return EstimatorProcess(cfg.sensor_connect or cfg.connect, self._sensor_key,
                                [g.name for g in ctl.ings], ctl.ings[ctl.accurate].name,
                                _sensor_pose_of(ap.latest, cfg.estimator), cfg.opencv_threads, cfg.vo_tuning,
                                kind=cfg.estimator)

    async def _fly(self, ap, ctl: ContractMPC, ref: Reference, plan: Plan, fleet_link, gate, worker) -> int:
        """Fly ``plan`` from t0 to its end; the exit code says how it ended (``EXIT_*``).

        Periods are timed on ``time.monotonic`` (a wall-clock step moves nothing); a loop that
        falls more than a period behind skips to the present period, never catches up in a
        burst. Commands and new plan versions are taken at the start of the next period."""
        sigma = {s.setting: np.array(s.sigma_m) for s in ctl.table.settings}  # for ODOMETRY
        contract_error = {s.setting: s.error_m for s in ctl.table.settings}
        odometry_lost = 0  # ODOMETRY is best effort: a refused one never stops the flight
        cfg, h = self.cfg, self.cfg.control.period_s
        k, misses, skipped, last_valid, rejected, outside_contract = 0, 0, 0, time.monotonic(), 0, 0
        reanchors, last_reanchor = 0, -math.inf  # VO restarts from the autopilot's pose (monotonic s)
        restarted_after = ""  # why the VO was last restarted, until its next estimate
        fallback_count = 0
        holding = False  # an operator's hold: PX4 holds, no setpoints until resume
        refused = plan.version  # the newest version not to take over
        t0_mono = plan.t0 - time.time() + time.monotonic()  # t0 on the monotonic clock
        faults = sorted(cfg.loop_faults, key=lambda f: f.start_s)
        while True:
            if faults and time.monotonic() - t0_mono >= faults[0].start_s:  # SITL: the control loop fails
                fault = faults.pop(0)
                if fault.kind == "loop-exception":
                    self._event("fault: the control loop raises")
                    raise RuntimeError("injected fault: the control loop raised")
                self._event(f"fault: control loop stalls for {fault.duration_s:g} s"
                            + (" (blocking the event loop)" if fault.kind == "stall-blocking" else ""))
                if fault.kind == "stall-blocking":
                    time.sleep(fault.duration_s)
                else:
                    await asyncio.sleep(fault.duration_s)
                if ap.watchdog_stage in ("hold", "land"):
                    self._event(f"the autopilot link's watchdog commanded {ap.watchdog_stage}")
                    return EXIT_WATCHDOG
            await asyncio.sleep(max(0.0, t0_mono + cfg.tick_offset_s + k * h - time.monotonic()))
            await _take_in_what_arrived()
            behind = int((time.monotonic() - t0_mono - cfg.tick_offset_s) / h) - k
            if behind >= 1:  # this loop itself was late by more than a period: on to the present one
                misses += behind
                skipped += behind
                k += behind
            t_s = cfg.tick_offset_s + k * h  # this period's frame, s since t0
            tick = plan.t0 + t_s  # ... as UNIX time (the estimates' stamps are)
            now, now_mono = time.time(), time.monotonic()
            if t_s > ref.duration_s:
                break
            tel = ap.latest
            ap_position_m, ap_stamp = tel.position_m, tel.stamp  # (the log's: tel changes at every await)
            if time.monotonic() - tel.stamp > cfg.failsafe.telemetry_max_age_s:
                self._event(f"autopilot telemetry {time.monotonic() - tel.stamp:.2f} s old "
                            f"(limit {cfg.failsafe.telemetry_max_age_s} s): hold, then land")
                await ap.hold()
                await asyncio.sleep(1.0)  # brake to a stop, then land (the caller lands)
                return EXIT_TELEMETRY_LOST
            while not self._commands.empty():
                kind = self._commands.get_nowait().kind
                if kind == "land":
                    self._event("command land: landing")
                    await ap.land()
                    return EXIT_LANDED_ON_COMMAND
                if kind == "hold" and not holding:
                    self._event("command hold: holding (resume continues the plan)")
                    self._held = None
                    await ap.hold()
                    holding = True
                elif kind == "resume" and holding:
                    self._event(f"command resume: back on the plan at t = {t_s:.2f} s")
                    await ap.start_offboard(SetpointENU(position_m=tel.position_m), stream_s=2 * h)
                    ctl.start(ref, tel.position_m, tel.velocity_mps, setting=ctl.ings[ctl.sigma].name,
                              phase_s=cfg.tick_offset_s)
                    holding, last_valid = False, time.monotonic()
                else:
                    self._event(f"command {kind} ignored while {'holding' if holding else 'flying'}")
            new = self.plan
            if new is not None and new.version > refused:
                refused = new.version
                taken = self._take_over(ref, plan, new, tick)
                if taken is not None:
                    ref, plan = taken, new
                    ctl.retarget(ref)
            if holding:
                # the setpoint stream goes on while PX4 holds (which ignores it): MAVSDK stops its
                # own outside OFFBOARD, and PX4 takes "resume" at once only after a steady stream
                await ap.refresh(SetpointENU(position_m=tel.position_m))
                if k % 2 == 0:
                    self._publish(fleet_link, gate, tel, None, None, plan, misses)
                k += 1
                continue
            p_est, missing = None, ""  # missing: why there is no estimate this period
            p_refused = None  # an estimate the gate or the contract check refused (carried to the tick)
            lost_track = False  # an invalid or gated estimate: the VO restarts from the autopilot's pose
            est_age_s = est_compute_s = None  # s: the estimate's frame age at the tick, its compute time
            est_setting = None  # the setting the estimate was computed at
            if cfg.estimator == "autopilot":
                p_est = tel.position_m
                last_valid = time.monotonic()
            elif (est := None if worker is None else worker.poll()) is None:
                missing = (f"restarting after {restarted_after}" if restarted_after else "no estimate yet") \
                    + _error_note(worker)
            else:
                restarted_after = ""
                est_age_s, est_compute_s, est_setting = now - est.t_s, est.compute_s, est.setting
                if not est.valid:
                    missing, lost_track = f"invalid: {est.reason}", True
                elif now - est.t_s >= (cfg.failsafe.estimate_max_age_s or 3 * h):
                    missing = f"stale: frame {1e3 * (now - est.t_s):.0f} ms old" + _error_note(worker)
                else:
                    p_est = est.position_m + tel.velocity_mps * (tick - est.t_s)  # carried to the tick
                    apart = float(np.abs(p_est - tel.position_m).max())
                    if apart > cfg.failsafe.estimator_gate_m:
                        rejected += 1  # garbage: far from what the autopilot believes
                        p_est, p_refused, missing, lost_track = None, p_est, "rejected by the gate", True
                    elif outside_its_contract(
                            float(np.abs(p_est - autopilot_position_at(tel, tick, now, now_mono)).max()),
                            contract_error.get(est.setting), cfg.failsafe.autopilot_position_error_m):
                        outside_contract += 1
                        p_est, p_refused, missing, lost_track = None, p_est, "outside its contract", True
                    else:
                        last_valid = time.monotonic()
                        if cfg.forward_odometry:
                            try:
                                await ap.send_odometry(est.t_s, est.position_m, est.velocity_mps,
                                                       sigma.get(est.setting), odometry_quality(est.features))
                            except LinkError as exc:
                                if not odometry_lost:
                                    self._event(f"ODOMETRY not forwarded ({exc}); flying on")
                                odometry_lost += 1
            if (lost_track and cfg.failsafe.estimator_reanchor_s is not None
                    and time.monotonic() - last_reanchor >= cfg.failsafe.estimator_reanchor_s):
                _reanchor(worker, tel, cfg.estimator)
                reanchors, last_reanchor, restarted_after = reanchors + 1, time.monotonic(), missing
                self._event(f"estimator restarted from the autopilot's pose ({missing})")
            if time.monotonic() - last_valid > cfg.failsafe.estimator_timeout_s:
                self._event(f"estimator lost for {cfg.failsafe.estimator_timeout_s} s ({missing}): "
                            f"{cfg.failsafe.estimator_loss}")
                if cfg.failsafe.estimator_loss == "hold":
                    await ap.hold()
                    await asyncio.sleep(2.0)  # hold where it is, then land (the caller lands)
                return EXIT_ESTIMATOR_LOST
            d = ctl.step(t_s, p_est, tel.velocity_mps)
            if worker is not None:
                worker.setting = d.setting
            fallback_count += bool(d.fallback)
            att = None
            if isinstance(ctl, FblQuadrotorMPC):
                att = ctl.setpoint(d.u_mps2, tel.velocity_mps)
                await ap.setpoint(attitude_setpoint(att))
                self._held = (d.u_mps2, time.monotonic() + h)
            else:
                await ap.setpoint(SetpointENU(acceleration_mps2=d.u_mps2))
            if self._log:
                p_ref, _, _, tube = ref.at(t_s)
                self._log.write(json.dumps({"t": tick, "phase": PLAN, "late_s": now - tick,
                                            "plan_version": plan.version,
                                            "t_plan": t_s, "p_ref": p_ref[0].tolist(), "tube_m": float(tube[0]),
                                            "p_est": None if p_est is None else p_est.tolist(), "missing": missing,
                                            "p_refused": None if p_refused is None else _finite_list(p_refused),
                                            "p_ap": ap_position_m.tolist(), "ap_age_s": tick - unix_time_of(ap_stamp, now, now_mono),
                                            "u": d.u_mps2.tolist(),
                                            **({} if att is None else {"thrust": att.thrust,
                                                                       "thrust_limited": att.limited}),
                                            "setting": d.setting, "admissible": d.admissible,
                                            "fallback": d.fallback, "solve_s": d.solve_s,
                                            "est_cpu_s": None if worker is None else worker.cpu_s,
                                            "est_age_s": est_age_s, "est_compute_s": est_compute_s,
                                            "est_setting": est_setting, "events": d.events}) + "\n")
            if k % 2 == 0:
                self._publish(fleet_link, gate, tel, p_est, d, plan, misses)
            k += 1
        self._event(f"plan flown: {k} periods, {misses} late ({skipped} skipped), {fallback_count} fallback "
                    f"decisions, {ctl.misses} estimates missed, {rejected} rejected by the gate, "
                    f"{outside_contract} outside their contract, "
                    f"{reanchors} estimator restarts, "
                    f"{odometry_lost} ODOMETRY not forwarded")
        return EXIT_FLOWN

    def _take_over(self, ref: Reference, plan: Plan, new: Plan, tick: float) -> Reference | None:
        """The new plan version's reference if it can be flown on from this period (the same
        t0, and its position now within its tube of the flown one's); None, with an event
        saying why, if not."""
        if abs(new.t0 - plan.t0) > 1e-6:
            self._event(f"plan v{new.version} not taken over in flight: its t0 differs from the flown "
                        f"plan's by {new.t0 - plan.t0:+.2f} s (land, then fly it from its start)")
            return None
        new_ref = Reference.from_plan(new)
        t = np.array([tick - plan.t0])
        p_new, _, _, tube_new = new_ref.at(t)
        gap, tube = float(np.abs(p_new[0] - ref.at(t)[0][0]).max()), float(tube_new[0])
        if gap > tube:
            self._event(f"plan v{new.version} not taken over: at t = {t[0]:.2f} s its reference is {gap:.3f} m "
                        f"from the flown one's, beyond its tube ({tube:.3f} m)")
            return None
        self._event(f"plan v{new.version} taken over at t = {t[0]:.2f} s (reference moved {gap:.3f} m)")
        return new_ref

    def _publish(self, link, gate, tel, p_est, d, plan, misses) -> None:
        """State, Contract and Health of this period (``d`` None: holding, no decision; no Contract)."""
        cfg, now = self.cfg, time.time()
        p = tel.position_m if p_est is None else p_est
        try:
            link.publish(State(fleet=cfg.fleet, vehicle=cfg.vehicle, t=now, p_est_m=np.asarray(p, float),
                               v_est_mps=tel.velocity_mps, p_ap_m=tel.position_m, v_ap_mps=tel.velocity_mps,
                               attitude_q=np.nan_to_num(tel.attitude_wxyz_ned), mode=tel.flight_mode or "?",
                               armed=tel.armed, plan_version=plan.version))
            if d is not None:
                error_m = next(g.contract.error_m for g in self.ctl.ings if g.name == d.setting)
                link.publish(Contract(fleet=cfg.fleet, vehicle=cfg.vehicle, t=now, setting=d.setting,
                                      delay_s=d.delay_s, error_m=error_m, solve_s=d.solve_s,
                                      tube_margin_m=float(np.nan_to_num(d.tube_margin_m, neginf=-1.0))))
            link.publish(Health(fleet=cfg.fleet, vehicle=cfg.vehicle, t=now, link_ok=link.ground_station_alive,
                                estimator_ok=p_est is not None, deadline_misses=misses,
                                battery_frac=float(np.clip(np.nan_to_num(tel.battery_frac, nan=1.0), 0, 1)),
                                failsafe="operator hold" if d is None else d.failsafe, plan_version=plan.version,
                                rejected=dict(gate.rejected), clock_offset_s=self.clock_offset_s))
        except Exception as exc:  # noqa: BLE001 — telemetry must never stop the control loop
            self._event(f"telemetry not sent: {exc}")
