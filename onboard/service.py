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
4. publish State (10 Hz), Contract and Health (2 Hz); at the plan's end hold, then land.

Failsafes (``FailsafePolicy``): plan loss (none arrives in time) → land or hold; ground
station loss → continue within the tube (the plan is on board) or hold; estimator loss
(no valid estimate for ``estimator_timeout_s``) → hold or land, and before that, after an
invalid or gated estimate, the estimator restarts from the autopilot's pose (at most every
``estimator_reanchor_s``; each restart is an event); controller fallback
(soft/brake) is reported in Health and flying continues. The autopilot link's watchdog
brakes, holds and lands on its own if this loop dies.
"""

from __future__ import annotations

import asyncio
import json
import math
import threading
import time
from pathlib import Path
from typing import Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from onboard.control.config import ControllerConfig
from onboard.control.rampc import ContractMPC
from onboard.estimation.vo import VOConfig
from onboard.estimator_process import EstimatorError, EstimatorProcess
from onboard.reference import Reference
from onboard.vehicle.frames import body_pose, camera_pose, rotation_from_wxyz, rotation_ned_frd_to_enu_flu
from onboard.vehicle.link import AutopilotLink, LinkConfig, LinkError, SetpointENU
from wire.contracts import published_svo_table, read_contracts
from wire.keys import vehicle_key
from wire.messages import Contract, Health, Plan, State
from wire.session import SessionConfig, open_session
from wire.signing import Gate, load_public_key
from wire.vehicle_model import read_vehicle_model
from wire.validation import describe



VO_ANCHOR_LEAD_S = 0.3  # s before t0: the VO restarts from the autopilot's pose (its first estimates are ready by t0)
ESTIMATOR_FIRST_WAIT_S = 6.0  # s: a first estimator process with no sensor frame by then is started again
ESTIMATOR_RESTART_LEAD_S = 2.0  # s before t0: the latest it is


class ServiceError(RuntimeError):
    """The service cannot start or fly; the message says why."""


class FailsafePolicy(BaseModel):
    model_config = ConfigDict(extra="forbid")
    plan_loss: Literal["hold", "land"] = "land"
    link_loss: Literal["continue", "hold"] = "continue"
    estimator_loss: Literal["hold", "land"] = "hold"
    estimator_timeout_s: float = Field(0.5, gt=0)
    estimator_gate_m: float = Field(0.5, gt=0, description="reject an estimate this far from the autopilot's")
    # s: an estimate whose frame is this old at the tick is stale (not used); None: three
    # control periods. A 10 Hz LiDAR's sweeps are up to 0.1 s old when they arrive and the
    # next comes 0.1 s later: its flights need more (the SITL harness sets 0.25 s)
    estimate_max_age_s: float | None = Field(None, gt=0)
    # s: after an invalid or gated estimate, restart the VO from the autopilot's pose, at most
    # this often (a VIO reset against EKF2); None: never (the VO restarts from its own last
    # valid pose, which after a loss is behind the drone)
    estimator_reanchor_s: float | None = Field(0.2, gt=0)
    plan_wait_s: float = Field(30.0, gt=0)


class OnboardConfig(BaseModel):
    """The onboard service's configuration (YAML; ``dump()`` writes every default)."""

    model_config = ConfigDict(extra="forbid")
    vehicle: str
    fleet: str = "fleet"
    public_key: Path
    connect: list[str] = ["tcp/127.0.0.1:7447"]  # the ground station's router
    sensor_connect: list[str] = []  # the drone's local bus with the camera or LiDAR (empty: the fleet session)
    mavlink_url: str = "udpin://0.0.0.0:14540"
    home_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # vo: downward camera frames on <fleet>/v/<id>/camera; lidar: LiDAR sweeps on .../lidar
    # (kiss-icp); autopilot: the autopilot's own position (no estimator in the loop)
    estimator: Literal["vo", "lidar", "autopilot"] = "vo"
    vo_settings: list[str] = ["50", "100", "200", "400"]
    # "published" (the SVO paper's VO table) or a contract-table path (logicflight profile)
    contracts: str = "published"
    controller: str = "rampc"  # rampc | sampc | fixed:SETTING
    # an identified vehicle model (logicflight identify): its axes (dead time, lag, drag) and
    # W replace those of ``control``; None: ``control`` as written
    model: Path | None = None
    control: ControllerConfig = Field(default_factory=ControllerConfig)
    failsafe: FailsafePolicy = Field(default_factory=FailsafePolicy)
    log_path: Path | None = None  # JSON lines: every period's estimate, decision, setpoint
    stall_faults: list[tuple[float, float]] = []  # SITL fault injection: (start s from t0, duration s)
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


def load_config(path: str | Path) -> OnboardConfig:
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise ServiceError(f"{path}: no such config file") from None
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
    ``model`` is set) and the policy of ``controller``; ValueError names a bad model file."""
    control = cfg.control
    if cfg.model is not None:
        control = control.with_vehicle_model(read_vehicle_model(cfg.model))
    return control.model_copy(update={"policy": "chance" if cfg.controller == "sampc" else "robust"})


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


def _error_note(worker: EstimatorProcess | None) -> str:
    """" (estimator: <its last error>)", or "" when it has none."""
    return f" (estimator: {worker.error})" if worker is not None and worker.error else ""


class OnboardService:
    def __init__(self, cfg: OnboardConfig) -> None:
        self.cfg = cfg
        self.plan: Plan | None = None
        self._plan_event = threading.Event()
        self.events: list[str] = []
        self._log = open(cfg.log_path, "w") if cfg.log_path else None

    def _event(self, text: str) -> None:
        self.events.append(text)
        print(f"[{self.cfg.vehicle}] {text}", flush=True)

    def _on_plan(self, plan: Plan) -> None:
        self.plan = plan
        self._plan_event.set()

    async def run(self) -> int:
        from wire.links import VehicleLink

        cfg = self.cfg
        gate = Gate(cfg.fleet, cfg.vehicle, load_public_key(cfg.public_key))
        session = open_session(SessionConfig(mode="client", connect=cfg.connect))
        fleet_link = VehicleLink(session, gate, on_plan=self._on_plan)
        worker = None
        try:
            async with AutopilotLink(LinkConfig(url=cfg.mavlink_url, home_enu_m=cfg.home_enu_m,
                                                period_s=cfg.control.period_s,
                                                expected_params={})) as ap:
                self._event("autopilot ready")
                if not await asyncio.to_thread(self._plan_event.wait, cfg.failsafe.plan_wait_s):
                    self._event(f"no plan within {cfg.failsafe.plan_wait_s} s: {cfg.failsafe.plan_loss}")
                    return 1
                plan = self.plan
                self._event(f"plan {plan.plan_id} v{plan.version} accepted, t0 in {plan.t0 - time.time():.1f} s")
                ref = Reference.from_plan(plan)
                start = plan.p_m[0]
                # Everything the loop needs is built before take-off, so the first period is on
                # time: the estimator's process starts now (its imports take seconds on a busy
                # computer) and restarts from the autopilot's pose just before t0.
                table = contract_table(cfg)
                only = cfg.controller.split(":", 1)[1] if cfg.controller.startswith("fixed:") else None
                ctl = self.ctl = ContractMPC(table, controller_config(cfg), only=only)
                if cfg.estimator != "autopilot":
                    worker = self._start_estimator(ctl, ap)
                await ap.arm()
                await ap.takeoff(float(start[2] - cfg.home_enu_m[2]))
                await ap.start_offboard(SetpointENU(position_m=start))
                anchored = worker is None  # the estimator ran while hovering; it restarts from the autopilot's pose
                restarted = False  # a silent sensor bus gets one new estimator process (a new session)
                while time.time() < plan.t0 - cfg.control.period_s:
                    if worker is not None and not worker.ready:
                        try:
                            worker.check_ready(None if restarted else ESTIMATOR_FIRST_WAIT_S)
                        except EstimatorError as exc:
                            if restarted or time.time() > plan.t0 - ESTIMATOR_RESTART_LEAD_S:
                                raise ServiceError(f"{self._sensor_key}: {exc}") from None
                            self._event(f"{self._sensor_key}: {exc}; the estimator starts again")
                            worker.stop()
                            worker, restarted = self._start_estimator(ctl, ap), True
                    if not anchored and time.time() >= plan.t0 - VO_ANCHOR_LEAD_S:
                        _reanchor(worker, ap.latest, cfg.estimator)
                        anchored = True
                    await ap.setpoint(SetpointENU(position_m=start))
                    await asyncio.sleep(min(cfg.control.period_s, max(0.0, plan.t0 - cfg.control.period_s - time.time())))
                if not anchored:
                    _reanchor(worker, ap.latest, cfg.estimator)
                tel = ap.latest
                notes = ctl.start(ref, tel.position_m, tel.velocity_mps, phase_s=cfg.tick_offset_s)
                for n in notes:
                    self._event(n)
                if worker is not None:
                    worker.setting = ctl.ings[ctl.sigma].name
                code = await self._fly(ap, ctl, ref, plan, fleet_link, gate, worker)
                try:
                    await ap.stop_offboard()
                except Exception as exc:  # noqa: BLE001 — not in offboard any more (a failsafe acted)
                    self._event(f"offboard stop: {exc}")
                await ap.land()
                end = time.monotonic() + 20
                while ap.latest.armed and time.monotonic() < end:
                    await asyncio.sleep(0.2)
                self._event("landed" if not ap.latest.armed else "land did not finish in 20 s")
                return code
        finally:
            if worker is not None:
                worker.stop()
            fleet_link.close()
            session.close()
            if self._log:
                self._log.close()

    @property
    def _sensor_key(self) -> str:
        return vehicle_key(self.cfg.fleet, self.cfg.vehicle, "lidar" if self.cfg.estimator == "lidar" else "camera")

    def _start_estimator(self, ctl: ContractMPC, ap: AutopilotLink) -> EstimatorProcess:
        """The estimator in its own process on the sensor's bus, from the autopilot's pose."""
        cfg = self.cfg
        return EstimatorProcess(cfg.sensor_connect or cfg.connect, self._sensor_key,
                                [g.name for g in ctl.ings], ctl.ings[ctl.accurate].name,
                                _sensor_pose_of(ap.latest, cfg.estimator), cfg.opencv_threads, cfg.vo_tuning,
                                kind=cfg.estimator)

    async def _fly(self, ap, ctl: ContractMPC, ref: Reference, plan: Plan, fleet_link, gate, worker) -> int:
        sigma = {s.setting: np.array(s.sigma_m) for s in ctl.table.settings}  # for ODOMETRY
        odometry_lost = 0  # ODOMETRY is best effort: a refused one never stops the flight
        cfg, h = self.cfg, self.cfg.control.period_s
        k, misses, last_valid, rejected = 0, 0, time.monotonic(), 0
        reanchors, last_reanchor = 0, -math.inf  # VO restarts from the autopilot's pose (monotonic s)
        restarted_after = ""  # why the VO was last restarted, until its next estimate
        fallback_count = 0
        end_t = plan.t0 + ref.duration_s
        stalls = list(cfg.stall_faults)
        while True:
            if stalls and time.time() - plan.t0 >= stalls[0][0]:  # SITL: the control loop stalls
                start, duration = stalls.pop(0)
                self._event(f"fault: control loop stalls for {duration:g} s")
                await asyncio.sleep(duration)
                if ap.watchdog_stage in ("hold", "land"):
                    self._event(f"the autopilot link's watchdog commanded {ap.watchdog_stage}")
                    return 3
            tick = plan.t0 + cfg.tick_offset_s + k * h
            await asyncio.sleep(max(0.0, tick - time.time()))
            now = time.time()
            if now > end_t:
                break
            if now - tick > h:
                misses += 1  # this loop itself was late
            tel = ap.latest
            p_est, missing = None, ""  # missing: why there is no estimate this period
            lost_track = False  # an invalid or gated estimate: the VO restarts from the autopilot's pose
            est_age_s = est_compute_s = None  # s: the estimate's frame age at the tick, its compute time
            if cfg.estimator == "autopilot":
                p_est = tel.position_m
                last_valid = time.monotonic()
            elif (est := None if worker is None else worker.poll()) is None:
                missing = (f"restarting after {restarted_after}" if restarted_after else "no estimate yet") \
                    + _error_note(worker)
            else:
                restarted_after = ""
                est_age_s, est_compute_s = now - est.t_s, est.compute_s
                if not est.valid:
                    missing, lost_track = f"invalid: {est.reason}", True
                elif now - est.t_s >= (cfg.failsafe.estimate_max_age_s or 3 * h):
                    missing = f"stale: frame {1e3 * (now - est.t_s):.0f} ms old" + _error_note(worker)
                else:
                    p_est = est.position_m + tel.velocity_mps * (tick - est.t_s)  # carried to the tick
                    if np.abs(p_est - tel.position_m).max() > cfg.failsafe.estimator_gate_m:
                        rejected += 1  # garbage: far from what the autopilot believes
                        p_est, missing, lost_track = None, "rejected by the gate", True
                    else:
                        last_valid = time.monotonic()
                        if cfg.forward_odometry:
                            try:
                                await ap.send_odometry(est.t_s, est.position_m, est.velocity_mps,
                                                       sigma.get(est.setting))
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
                return 2
            d = ctl.step(tick - plan.t0, p_est, tel.velocity_mps)
            if worker is not None:
                worker.setting = d.setting
            fallback_count += bool(d.fallback)
            await ap.setpoint(SetpointENU(acceleration_mps2=d.u_mps2))
            if self._log:
                self._log.write(json.dumps({"t": tick, "late_s": now - tick,
                                            "p_est": None if p_est is None else p_est.tolist(), "missing": missing,
                                            "p_ap": tel.position_m.tolist(), "u": d.u_mps2.tolist(),
                                            "setting": d.setting, "admissible": d.admissible,
                                            "fallback": d.fallback, "solve_s": d.solve_s,
                                            "est_cpu_s": None if worker is None else worker.cpu_s,
                                            "est_age_s": est_age_s, "est_compute_s": est_compute_s,
                                            "events": d.events}) + "\n")
            if k % 2 == 0:
                self._publish(fleet_link, gate, tel, p_est, d, plan, misses)
            k += 1
        self._event(f"plan flown: {k} periods, {misses} late, {fallback_count} fallback decisions, "
                    f"{ctl.misses} estimates missed, {rejected} rejected by the gate, "
                    f"{reanchors} estimator restarts, "
                    f"{odometry_lost} ODOMETRY not forwarded")
        return 0

    def _publish(self, link, gate, tel, p_est, d, plan, misses) -> None:
        cfg, now = self.cfg, time.time()
        p = tel.position_m if p_est is None else p_est
        try:
            link.publish(State(fleet=cfg.fleet, vehicle=cfg.vehicle, t=now, p_est_m=np.asarray(p, float),
                               v_est_mps=tel.velocity_mps, p_ap_m=tel.position_m, v_ap_mps=tel.velocity_mps,
                               attitude_q=np.nan_to_num(tel.attitude_wxyz_ned), mode=tel.flight_mode or "?",
                               armed=tel.armed, plan_version=plan.version))
            error_m = next(g.contract.error_m for g in self.ctl.ings if g.name == d.setting)
            link.publish(Contract(fleet=cfg.fleet, vehicle=cfg.vehicle, t=now, setting=d.setting,
                                  delay_s=d.delay_s, error_m=error_m, solve_s=d.solve_s,
                                  tube_margin_m=float(np.nan_to_num(d.tube_margin_m, neginf=-1.0))))
            link.publish(Health(fleet=cfg.fleet, vehicle=cfg.vehicle, t=now, link_ok=link.ground_station_alive,
                                estimator_ok=p_est is not None, deadline_misses=misses,
                                battery_frac=float(np.clip(np.nan_to_num(tel.battery_frac, nan=1.0), 0, 1)),
                                failsafe=d.failsafe, plan_version=plan.version, rejected=dict(gate.rejected)))
        except Exception as exc:  # noqa: BLE001 — telemetry must never stop the control loop
            self._event(f"telemetry not sent: {exc}")
