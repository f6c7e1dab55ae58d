"""The vehicle link: MAVSDK 4.x (its native binding, ``mavsdk.asyncio``) to one autopilot.

One connection per vehicle, URL from the config (``udpin://0.0.0.0:14540``;
``serial:///dev/ttyACM0:921600`` on hardware). What it adds to MAVSDK:

* readiness gates with timeouts: connected (to the configured system id, if any), healthy
  (local position, home, armable), home known — a :class:`LinkError` names the gate that
  timed out or the system id that was not the configured one;
* one subscription per telemetry stream, fanned out (``latest`` and ``subscribe()``); the
  position is LOCAL_POSITION_NED itself (MAVSDK's MavlinkDirect), stamped with when the
  autopilot measured it (its ``time_boot_ms`` on this clock, :mod:`onboard.vehicle.autopilot_clock`),
  so that a position read late (a stalled loop reading a backlog) says how old it is;
* an expected-parameter check: ``arm()`` refuses when the autopilot's parameters differ
  from the configured ones (e.g. COM_OBL_RC_ACT);
* offboard entry the way PX4 accepts it: the initial setpoint streamed for a second
  before ``offboard.start()``;
* setpoints in the mission's ENU frame, converted to NED here and only here, relative to
  the vehicle's home given in that frame: position, velocity, acceleration, or attitude and
  thrust (``offboard.set_attitude``); ``refresh`` re-sends between the owner's periods
  without feeding the watchdog;
* a deadline watchdog in its own thread (:mod:`onboard.vehicle.watchdog`): MAVSDK re-sends
  the last setpoint forever, so a dead or hung control loop would never trip PX4's
  offboard-loss failsafe. If the owner misses its deadline the watchdog brakes (decelerates
  at ``brake_mps2``, then holds zero velocity); after ``hold_after_misses`` missed periods it
  commands Hold, after ``land_after_misses`` Land. A blocked event loop cannot stop it.
  Every step is an event;
* the last resort: closing the link while offboard is still active (an exception left the
  owner's ``async with``) commands Land before MAVSDK goes.
"""

from __future__ import annotations

import asyncio
import json
import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from onboard.vehicle.autopilot_clock import AutopilotClock
from onboard.vehicle.frames import (enu_to_ned, euler_zyx_deg, ned_to_enu, rotation_enu_flu_to_ned_frd, rotation_from_wxyz,
                                    yaw_enu_to_ned)
from onboard.vehicle.watchdog import SetpointWatchdog


FULL_QUALITY_FEATURES = 100
"""Features tracked (VO) or points registered (LiDAR) at which an estimate's ODOMETRY
quality is 100 %."""


def odometry_quality(features: int) -> int:
    """ODOMETRY quality (1–100 %) of a valid estimate from its features (tracked VO corners or
    registered LiDAR points): proportional up to :data:`FULL_QUALITY_FEATURES`."""
    return int(min(100, max(1, round(100 * features / FULL_QUALITY_FEATURES))))


OFFBOARD_START_TRIES = 4
"""Offboard.start calls before entering OFFBOARD is given up (a refusal DENIED is retried
once, after a full setpoint stream; NO_SETPOINT_SET at once)."""

POSE_COVARIANCE_DIAGONAL = (0, 6, 11, 15, 18, 20)
"""Where x, y, z, roll, pitch, yaw variances sit in MAVLink's 21-element pose covariance
(the upper triangle of the 6×6 matrix, row-major)."""


def pose_covariance(position_var: np.ndarray, attitude_var: np.ndarray) -> np.ndarray:
    """MAVLink's pose covariance (21,) with these diagonals (3,) each (m², rad²; NaN: unknown)
    and no correlation."""
    cov = np.zeros(21)
    cov[list(POSE_COVARIANCE_DIAGONAL)] = np.concatenate([np.asarray(position_var, float),
                                                          np.asarray(attitude_var, float)])
    return cov


class LinkError(RuntimeError):
    """The link cannot do what was asked; the message says which gate or check failed."""


class LinkConfig(BaseModel):
    """Typed link configuration (units in the names)."""

    model_config = ConfigDict(extra="forbid")

    url: str = "udpin://0.0.0.0:14540"
    sysid: int | None = Field(None, ge=1, le=255, description="the autopilot's MAVLink system id (None: any)")
    connect_timeout_s: float = Field(10.0, gt=0)
    health_timeout_s: float = Field(20.0, gt=0)
    command_timeout_s: float = Field(10.0, gt=0)
    home_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # the vehicle's home in the mission frame
    expected_params: dict[str, float] = Field(default_factory=lambda: {"COM_OF_LOSS_T": 1.0})
    takeoff_altitude_m: float = Field(2.0, gt=0)
    offboard_stream_s: float = Field(1.2, gt=1.0, description="initial setpoint stream before offboard.start()")
    period_s: float = Field(0.05, gt=0, description="the owner's setpoint period")
    # s: a setpoint older than this is a missed deadline (the watchdog brakes). Four periods:
    # a loaded companion computer's Python loop is late by two now and then
    deadline_s: float = Field(0.2, gt=0, description="a setpoint older than this is a missed deadline")
    brake_mps2: float = Field(3.0, ge=0, description="the watchdog's braking deceleration (0: velocity setpoint)")
    hold_after_misses: int = Field(10, ge=1)
    land_after_misses: int = Field(40, ge=2)


@dataclass
class SetpointENU:
    """An offboard setpoint in the mission's ENU frame (None: not given); yaw from east, rad.

    Either a position, velocity and/or acceleration setpoint, or an attitude setpoint: the
    attitude ``attitude_enu_flu`` (body FLU → world ENU, (3, 3)) with the collective thrust
    ``thrust`` (a fraction of the maximum, 0..1); ``yaw_rad`` is then the attitude's own."""

    position_m: np.ndarray | None = None
    velocity_mps: np.ndarray | None = None
    acceleration_mps2: np.ndarray | None = None
    yaw_rad: float = 0.0
    attitude_enu_flu: np.ndarray | None = None
    thrust: float | None = None


@dataclass
class Telemetry:
    """Latest values, mission ENU frame (positions relative to the mission origin)."""

    position_m: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    velocity_mps: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    attitude_wxyz_ned: np.ndarray = field(default_factory=lambda: np.full(4, np.nan))
    armed: bool = False
    flight_mode: str = ""
    landed_state: str = ""
    battery_frac: float = float("nan")
    health_ok: bool = False
    stamp: float = 0.0  # time.monotonic() when the autopilot measured the last position
    # m: the autopilot's rangefinder (DISTANCE_SENSOR, within its own limits; NaN: none), and
    # time.monotonic() of its last reading
    ground_distance_m: float = float("nan")
    ground_distance_stamp: float = 0.0


class AutopilotLink:
    """One vehicle through MAVSDK (see the module docstring). Use ``async with``."""

    def __init__(self, config: LinkConfig | None = None, on_event: Callable[[str], None] | None = None) -> None:
        """``on_event``: also called with every event's text (from the watchdog's thread, too)."""
        self.cfg = config or LinkConfig()
        self._on_event = on_event
        self.home = np.array(self.cfg.home_enu_m, float)
        self.latest = Telemetry()
        self.events: list[tuple[float, str]] = []
        self._queues: list[asyncio.Queue] = []
        self._tasks: list[asyncio.Task] = []
        self._mavsdk = None
        self.system = None
        self.watchdog: SetpointWatchdog | None = None  # from the first offboard start

    @property
    def watchdog_stage(self) -> str:
        """"" (the owner flies or offboard is off), "brake", "hold" or "land"."""
        return "" if self.watchdog is None else self.watchdog.stage

    @property
    def offboard_active(self) -> bool:
        """Offboard was started and not stopped by the owner (the watchdog is watching)."""
        return self.watchdog is not None and self.watchdog.watching

    # ------------------------------------------------------------------ connection
    async def __aenter__(self) -> "AutopilotLink":
        try:
            await self.connect()
        except BaseException:
            await self.close()
            raise
        return self

    async def __aexit__(self, *exc) -> None:
        await self.close()

    def _event(self, text: str) -> None:
        self.events.append((time.monotonic(), text))
        if self._on_event is not None:
            self._on_event(text)

    async def connect(self) -> None:
        """Connect and pass the gates: connected, healthy, home known."""
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
        from mavsdk.asyncio.plugins.mocap import MocapAsync
        from mavsdk.asyncio.plugins.offboard import OffboardAsync
        from mavsdk.asyncio.plugins.param import ParamAsync
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

        self._mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER))
        try:
            await self._mavsdk.add_any_connection(self.cfg.url)
        except Exception as exc:  # noqa: BLE001 — MAVSDK's connection errors vary by transport
            raise LinkError(f"cannot open {self.cfg.url}: {exc}") from None
        self.system = await self._mavsdk.first_autopilot(timeout_s=self.cfg.connect_timeout_s)
        if self.system is None:
            raise LinkError(f"gate 'connected': no autopilot on {self.cfg.url} within {self.cfg.connect_timeout_s} s")
        sysid = await self.system.get_system_id()
        if self.cfg.sysid is not None and sysid != self.cfg.sysid:
            raise LinkError(f"gate 'connected': the autopilot on {self.cfg.url} has system id {sysid}, "
                            f"the configuration expects {self.cfg.sysid} (another vehicle?)")
        self.telemetry = TelemetryAsync(self.system)
        self.action = ActionAsync(self.system)
        self.offboard = OffboardAsync(self.system)
        self.param = ParamAsync(self.system)
        self.mocap = MocapAsync(self.system)
        mavlink = MavlinkDirectAsync(self.system)
        self._event(f"connected to system {sysid}")
        self._tasks = [asyncio.create_task(self._stream(name, gen())) for name, gen in (
            ("position", lambda: mavlink.subscribe_message("LOCAL_POSITION_NED")),
            ("attitude", self.telemetry.subscribe_attitude_quaternion),
            ("armed", self.telemetry.subscribe_armed),
            ("mode", self.telemetry.subscribe_flight_mode),
            ("landed", self.telemetry.subscribe_landed_state),
            ("battery", self.telemetry.subscribe_battery),
            ("health", self.telemetry.subscribe_health),
            ("distance", self.telemetry.subscribe_distance_sensor))]
        await self._gate("healthy (local position, home, armable)", lambda: self.latest.health_ok,
                         self.cfg.health_timeout_s)
        home = await asyncio.wait_for(self.telemetry.home(), self.cfg.command_timeout_s)
        self._event(f"home {home.latitude_deg:.6f}, {home.longitude_deg:.6f}")

    async def _gate(self, name: str, ok, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while not ok():
            if time.monotonic() > deadline:
                raise LinkError(f"gate '{name}' not passed within {timeout_s} s")
            await asyncio.sleep(0.05)
        self._event(f"gate '{name}' passed")

    async def _stream(self, name: str, generator) -> None:
        """One subscription per stream; every value updates ``latest`` and every subscriber."""
        t = self.latest
        clock = AutopilotClock() if name == "position" else None  # the position's measurement times
        try:
            async for value in generator:
                if name == "position":  # LOCAL_POSITION_NED
                    f = json.loads(value.fields_json)
                    t.position_m = ned_to_enu(np.array([f["x"], f["y"], f["z"]], float)) + self.home
                    t.velocity_mps = ned_to_enu(np.array([f["vx"], f["vy"], f["vz"]], float))
                    t.stamp = clock.stamp(f["time_boot_ms"] / 1000.0, time.monotonic())
                elif name == "attitude":
                    t.attitude_wxyz_ned = np.array([value.w, value.x, value.y, value.z])
                elif name == "armed":
                    t.armed = bool(value)
                elif name == "mode":
                    t.flight_mode = value.name
                elif name == "landed":
                    t.landed_state = value.name
                elif name == "battery":
                    t.battery_frac = float(value.remaining_percent) / (100.0 if value.remaining_percent > 1 else 1.0)
                elif name == "health":
                    t.health_ok = bool(value.is_local_position_ok and value.is_home_position_ok and value.is_armable)
                elif name == "distance":
                    d = float(value.current_distance_m)
                    if math.isfinite(d) and value.minimum_distance_m <= d <= value.maximum_distance_m:
                        t.ground_distance_m, t.ground_distance_stamp = d, time.monotonic()
                for q in self._queues:
                    if q.full():
                        q.get_nowait()
                    q.put_nowait((name, value))
        except asyncio.CancelledError:
            raise
        except Exception as exc:  # noqa: BLE001 — a stream ending is reported, not raised
            self._event(f"telemetry stream {name} ended: {exc}")

    def subscribe(self, maxsize: int = 100) -> asyncio.Queue:
        """A queue of (stream name, value) for one more consumer (oldest dropped when full)."""
        q: asyncio.Queue = asyncio.Queue(maxsize)
        self._queues.append(q)
        return q

    async def close(self) -> None:
        if self.offboard_active and self.watchdog_stage != "land":
            self._event("link closed while in offboard: land")
            try:
                await self.land()
            except LinkError as exc:  # PX4's offboard-loss failsafe is what is left
                self._event(f"land on close failed: {exc}")
        if self.watchdog is not None:
            self.watchdog.stop()
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        self._tasks = []
        # MAVSDK aborts the process if a plugin or System outlives its Mavsdk instance:
        # destroy the plugins and drop every reference first.
        for name in ("telemetry", "action", "offboard", "param", "mocap"):
            plugin = getattr(self, name, None)
            if plugin is not None and hasattr(plugin, "destroy"):
                plugin.destroy()
            setattr(self, name, None)
        self.system = None
        import gc

        gc.collect()
        if self._mavsdk is not None:
            await self._mavsdk.__aexit__(None, None, None)
            self._mavsdk = None

    # ------------------------------------------------------------------ commands
    async def read_param(self, name: str) -> float:
        """The autopilot's parameter ``name`` (a float or an int one); LinkError if unreadable."""
        try:
            return await self.param.get_param_float(name)
        except Exception:  # noqa: BLE001 — int parameters answer only as int
            try:
                return float(await self.param.get_param_int(name))
            except Exception as exc:  # noqa: BLE001
                raise LinkError(f"{name}: unreadable ({exc})") from None

    async def check_params(self) -> None:
        """Raise LinkError listing every expected parameter the autopilot does not have."""
        wrong = []
        for name, want in self.cfg.expected_params.items():
            try:
                got = await self.read_param(name)
            except LinkError as exc:
                wrong.append(str(exc))
                continue
            if not math.isclose(got, want, rel_tol=1e-5, abs_tol=1e-6):
                wrong.append(f"{name} = {got:g}, expected {want:g}")
        if wrong:
            raise LinkError("parameters differ from the configuration: " + "; ".join(wrong))
        self._event("parameters as expected")

    async def _call(self, what: str, coro) -> None:
        try:
            await asyncio.wait_for(coro, self.cfg.command_timeout_s)
        except asyncio.TimeoutError:
            raise LinkError(f"{what}: no answer within {self.cfg.command_timeout_s} s") from None
        except Exception as exc:  # noqa: BLE001 — MAVSDK raises one error class per plugin
            raise LinkError(f"{what} refused: {exc}") from None
        self._event(what)

    async def arm(self) -> None:
        await self.check_params()
        await self._call("arm", self.action.arm())

    async def takeoff(self, altitude_m: float | None = None, wait: bool = True) -> None:
        alt = altitude_m or self.cfg.takeoff_altitude_m
        await self._call(f"set takeoff altitude {alt:g} m", self.action.set_takeoff_altitude(alt))
        await self._call("takeoff", self.action.takeoff())
        if wait:
            await self._climb_gate(alt)

    async def _climb_gate(self, alt: float) -> None:
        """Wait until within 0.2 m of the takeoff altitude while the vehicle climbs.

        The gate fails when the altitude has not risen by 0.1 m for ``command_timeout_s``
        (a refused or stalled takeoff), not at a fixed total time: a simulator starved of CPU
        climbs slowly but surely. The message says how high it got, in which mode.
        """
        name = f"at takeoff altitude {alt:g} m"
        target = self.home[2] + alt
        best = self.latest.position_m[2]
        last_progress = time.monotonic()
        while self.latest.position_m[2] <= target - 0.2:
            z = self.latest.position_m[2]
            if z > best + 0.1:
                best, last_progress = z, time.monotonic()
            if time.monotonic() - last_progress > self.cfg.command_timeout_s:
                t = self.latest
                raise LinkError(f"gate '{name}' not passed: no climb for {self.cfg.command_timeout_s} s at "
                                f"{z - self.home[2]:.2f} m above home (mode {t.flight_mode or '?'}, "
                                f"{'armed' if t.armed else 'disarmed'})")
            await asyncio.sleep(0.05)
        self._event(f"gate '{name}' passed")

    async def land(self) -> None:
        """Land (PX4 Land mode); offboard is left on purpose, so the watchdog stops watching."""
        if self.watchdog is not None:
            self.watchdog.stop()
        await self._call("land", self.action.land())

    async def hold(self) -> None:
        """Hold (PX4 Hold/Loiter); offboard is left on purpose, so the watchdog stops watching."""
        if self.watchdog is not None:
            self.watchdog.stop()
        await self._call("hold", self.action.hold())

    async def disarm(self) -> None:
        await self._call("disarm", self.action.disarm())

    # ------------------------------------------------------------------ offboard
    def _to_mavsdk(self, sp: SetpointENU):
        from mavsdk.asyncio.plugins.offboard import AccelerationNed, Attitude, PositionNedYaw, VelocityNedYaw

        yaw = math.degrees(yaw_enu_to_ned(sp.yaw_rad))
        parts = []
        if sp.attitude_enu_flu is not None or sp.thrust is not None:
            if sp.attitude_enu_flu is None or sp.thrust is None or not 0.0 <= sp.thrust <= 1.0 \
                    or not np.all(np.isfinite(sp.attitude_enu_flu)):
                raise LinkError(f"an attitude setpoint needs a finite attitude and a thrust in [0, 1], got "
                                f"thrust {sp.thrust}")
            roll, pitch, yaw_att = euler_zyx_deg(rotation_enu_flu_to_ned_frd(np.asarray(sp.attitude_enu_flu, float)))
            parts.append(("att", Attitude(float(roll), float(pitch), float(yaw_att), float(sp.thrust))))
        if sp.position_m is not None:
            n, e, d = enu_to_ned(np.asarray(sp.position_m, float) - self.home)
            parts.append(("p", PositionNedYaw(float(n), float(e), float(d), yaw)))
        if sp.velocity_mps is not None:
            n, e, d = enu_to_ned(sp.velocity_mps)
            parts.append(("v", VelocityNedYaw(float(n), float(e), float(d), yaw)))
        if sp.acceleration_mps2 is not None:
            n, e, d = enu_to_ned(sp.acceleration_mps2)
            parts.append(("a", AccelerationNed(float(n), float(e), float(d))))
        return dict(parts)

    async def _send(self, sp: SetpointENU) -> None:
        p = self._to_mavsdk(sp)
        if set(p) == {"p"}:
            await self.offboard.set_position_ned(p["p"])
        elif set(p) == {"p", "v"}:
            await self.offboard.set_position_velocity_ned(p["p"], p["v"])
        elif set(p) == {"p", "v", "a"}:
            await self.offboard.set_position_velocity_acceleration_ned(p["p"], p["v"], p["a"])
        elif set(p) == {"v"}:
            await self.offboard.set_velocity_ned(p["v"])
        elif set(p) == {"a"}:
            await self.offboard.set_acceleration_ned(p["a"])
        elif set(p) == {"att"}:
            await self.offboard.set_attitude(p["att"])
        else:
            raise LinkError(f"unsupported setpoint combination {sorted(p)} (p, p+v, p+v+a, v, a or att)")

    async def start_offboard(self, initial: SetpointENU, stream_s: float | None = None) -> None:
        """Stream ``initial`` for ``stream_s`` (default ``offboard_stream_s``), then enter
        OFFBOARD (refused DENIED: once more after another ``offboard_stream_s`` of streaming;
        NO_SETPOINT_SET: the setpoint set again and started again at once); start the
        watchdog. Re-entering after Hold needs only a short stream if the owner kept sending
        setpoints while PX4 held (:meth:`refresh`; MAVSDK stops its own resending outside
        OFFBOARD)."""
        stream = self.cfg.offboard_stream_s if stream_s is None else stream_s
        denied_once = False
        for attempt in range(1, OFFBOARD_START_TRIES + 1):
            end = time.monotonic() + stream
            while time.monotonic() < end:
                await self._send(initial)
                await asyncio.sleep(self.cfg.period_s)
            await self._send(initial)
            try:
                await self._call("offboard start", self.offboard.start())
                break
            except LinkError as exc:
                if "NO_SETPOINT_SET" in str(exc) and attempt < OFFBOARD_START_TRIES:
                    # outside OFFBOARD, MAVSDK forgets its setpoint at each autopilot heartbeat
                    # (a heartbeat came between the last setpoint and the start): set it again
                    stream = 0.0
                    self._event(f"{exc}: setting the setpoint again")
                    continue
                # PX4 refuses OFFBOARD unless the stream it saw was steady; a loaded computer's
                # first setpoints can come late, so the stream is sent once more, as long again
                if denied_once or attempt == OFFBOARD_START_TRIES or "DENIED" not in str(exc):
                    raise
                denied_once, stream = True, self.cfg.offboard_stream_s
                self._event(f"{exc}: streaming the setpoint {stream:g} s more, then once again")
        if self.watchdog is None:
            c = self.cfg
            self.watchdog = SetpointWatchdog(self.offboard._plugin, self.action._plugin, c.period_s, c.deadline_s,
                                             c.hold_after_misses, c.land_after_misses, self._event, c.brake_mps2)
        self.watchdog.start()

    async def setpoint(self, sp: SetpointENU) -> None:
        """The owner's setpoint for this period (ENU); also feeds the watchdog."""
        if self.watchdog_stage in ("hold", "land"):
            raise LinkError(f"the watchdog commanded {self.watchdog_stage}: enter offboard again first")
        await self._send(sp)
        if self.watchdog is not None:
            self.watchdog.feed(enu_to_ned(self.latest.velocity_mps))

    async def refresh(self, sp: SetpointENU) -> bool:
        """A setpoint that is not the owner's control (the attitude law at its own rate, from
        the latest velocity; the stream kept going while PX4 holds): sent only while the
        watchdog is not acting (its brake is never
        overridden), and it does not feed the watchdog — only the owner's period does. True
        when sent."""
        if self.watchdog_stage:
            return False
        await self._send(sp)
        return True

    async def send_odometry(self, t_s: float, position_m: np.ndarray, velocity_mps: np.ndarray | None = None,
                            sigma_m: np.ndarray | None = None, quality_percent: int = 0) -> None:
        """Forward an external position estimate to the autopilot's EKF as ODOMETRY.

        Args:
            t_s: when the estimate holds, UNIX seconds.
            position_m: ENU position (3,), mission frame; sent relative to home with NED axes,
                frame LOCAL_FRD (what PX4 takes for external vision; MOCAP_NED is
                deprecated in MAVLink): the mission frame is north-aligned, and EKF2 aligns
                an external-vision frame's heading itself.
            velocity_mps: optional ENU velocity (3,); sent in the body FRD frame through the
                autopilot's own attitude (NaN, i.e. not provided, while that is unknown).
            sigma_m: optional per-axis position standard deviation (3,), ENU, for the
                covariance (the estimator's contract error); unknown otherwise.
            quality_percent: MAVLink's ODOMETRY quality, 1 (worst) to 100 (best), 0 unknown
                (:func:`odometry_quality`); PX4's EKF2 drops estimates below EKF2_EV_QMIN.
        The attitude is not sent (NaN): the estimator here measures position only.
        """
        from mavsdk.asyncio.plugins.mocap import (AngularVelocityBody, Covariance, Odometry, PositionBody,
                                                  Quaternion, SpeedBody)

        n, e, d = (float(x) for x in enu_to_ned(np.asarray(position_m, float) - self.home))
        speed = np.full(3, np.nan)
        q = self.latest.attitude_wxyz_ned
        if velocity_mps is not None and np.all(np.isfinite(q)):
            speed = rotation_from_wxyz(q).T @ enu_to_ned(np.asarray(velocity_mps, float))
        pose = np.full(21, np.nan) if sigma_m is None else pose_covariance(  # no attitude: NaN
            np.asarray(enu_to_ned(np.asarray(sigma_m, float)), float) ** 2, np.full(3, np.nan))
        nan = float("nan")
        try:
            await self.mocap.set_odometry(Odometry(
                time_usec=int(t_s * 1e6), frame_id=Odometry.MavFrame.LOCAL_FRD,
                position_body=PositionBody(n, e, d), q=Quaternion(nan, nan, nan, nan),
                speed_body=SpeedBody(*(float(x) for x in speed)),
                angular_velocity_body=AngularVelocityBody(nan, nan, nan),
                pose_covariance=Covariance([float(x) for x in pose]),
                velocity_covariance=Covariance([nan] + [0.0] * 20), reset_counter=0,
                estimator_type=Odometry.MavEstimatorType.VISION,
                quality_percent=int(min(max(quality_percent, 0), 100))))
        except Exception as exc:  # noqa: BLE001 — MAVSDK raises one error class per plugin
            raise LinkError(f"odometry refused: {exc}") from None

    async def stop_offboard(self) -> None:
        """Leave offboard on purpose (the watchdog stops watching first)."""
        if self.watchdog is not None:
            self.watchdog.stop()
        await self._call("offboard stop", self.offboard.stop())
