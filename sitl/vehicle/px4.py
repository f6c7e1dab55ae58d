"""An emulated PX4 multicopter speaking MAVLink 2 over UDP, as PX4 SITL does.

Instance i (system id i) sends from its own port to the companion's port
``14540 + i − 1`` on 127.0.0.1 (PX4 SITL's onboard link) and answers whoever writes to it.
With ``gcs_port`` (QGroundControl's 14550) it also keeps a ground-station link, as PX4 SITL
does: from a port of its own, every stream goes there too, and what the ground station
sends is answered on that link only (a QGC heartbeat makes it the data link whose loss
triggers NAV_DLL_ACT, as on PX4). What it implements (see notes/ecosystem.md §1.1 and notes/libraries.md):

* HEARTBEAT as a PX4 quadrotor with PX4 custom modes (main << 16 | sub << 24);
  SYS_STATUS health bits (gyro/accel/mag/baro, GPS when enabled, VISION_POSITION when
  flying on our odometry, PREARM_CHECK when armable); ATTITUDE_QUATERNION, LOCAL_POSITION_NED,
  GLOBAL_POSITION_INT, EXTENDED_SYS_STATE, BATTERY_STATUS, GPS_RAW_INT at their rates,
  changed by SET_MESSAGE_INTERVAL, sent once by REQUEST_MESSAGE (AUTOPILOT_VERSION,
  HOME_POSITION, …); TIMESYNC; the parameter protocol (PX4's bytewise INT32 encoding).
* Commands with COMMAND_ACK: arm/disarm (pre-arm checks), NAV_TAKEOFF (MIS_TAKEOFF_ALT),
  NAV_LAND, NAV_RETURN_TO_LAUNCH, DO_SET_MODE (OFFBOARD, AUTO.LOITER/RTL/LAND, POSCTL),
  DO_REPOSITION (COMMAND_INT); anything else is answered UNSUPPORTED.
* Offboard as PX4 enforces it: OFFBOARD is refused unless setpoints have streamed at more
  than 2 Hz for more than a second; SET_POSITION_TARGET_LOCAL_NED with its type_mask
  (position, velocity, acceleration, yaw, yaw rate; LOCAL_NED only) and SET_ATTITUDE_TARGET;
  a stream silent for COM_OF_LOSS_T triggers COM_OBL_RC_ACT; a ground station (HEARTBEAT of
  type GCS, as PX4 counts it) silent for COM_DL_LOSS_T triggers NAV_DLL_ACT; landing disarms
  after COM_DISARM_LAND.
* ODOMETRY (external vision) is received and recorded (``odometry_receipts``), not fused.
* Dynamics: :mod:`sitl.vehicle.dynamics` (rigid body, rotors, cascaded controller) at
  200 Hz, wind, telemetry noise and latency; the true state is logged as CSV (UNIX time,
  ENU position and velocity, attitude quaternion, mode, armed) at 50 Hz, and the counts of
  MAVLink messages received per type next to it (``<log>.messages.json``) when it stops.

Malformed or unexpected MAVLink is counted and ignored. Internally ENU/FLU; the wire is
NED/FRD (conversions from :mod:`onboard.vehicle.frames`).
"""

from __future__ import annotations

import collections
import json
import math
import os
import socket
import struct
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
import numpy as np  # noqa: E402
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mav  # noqa: E402

from onboard.vehicle.frames import (  # noqa: E402
    enu_of, enu_to_ned, geodetic_of, ned_to_enu, quaternion_wxyz, rotation_enu_flu_to_ned_frd, rotation_from_wxyz,
    rotation_ned_frd_to_enu_flu, yaw_enu_to_ned, yaw_ned_to_enu)
from sitl.faults import active_fault  # noqa: E402
from sitl.vehicle.dynamics import AIRFRAMES, CascadedController, Quadrotor, Setpoint, yaw_of  # noqa: E402

# PX4 custom modes: (main, sub)
MANUAL, ALTCTL, POSCTL, AUTO, OFFBOARD = 1, 2, 3, 4, 6
AUTO_READY, AUTO_TAKEOFF, AUTO_LOITER, AUTO_MISSION, AUTO_RTL, AUTO_LAND = 1, 2, 3, 4, 5, 6
MODE_NAMES = {(POSCTL, 0): "POSCTL", (AUTO, AUTO_TAKEOFF): "AUTO.TAKEOFF", (AUTO, AUTO_LOITER): "AUTO.LOITER",
              (AUTO, AUTO_RTL): "AUTO.RTL", (AUTO, AUTO_LAND): "AUTO.LAND", (OFFBOARD, 0): "OFFBOARD",
              (ALTCTL, 0): "ALTCTL", (MANUAL, 0): "MANUAL"}

INT, REAL = mav.MAV_PARAM_TYPE_INT32, mav.MAV_PARAM_TYPE_REAL32
DEFAULT_PARAMS = {  # name: (value, type) — PX4 defaults where they matter here
    "COM_OF_LOSS_T": (1.0, REAL), "COM_OBL_RC_ACT": (0, INT), "NAV_DLL_ACT": (0, INT),
    "COM_DL_LOSS_T": (10, INT), "COM_DISARM_LAND": (2.0, REAL), "COM_DISARM_PRFLT": (10.0, REAL),
    "MIS_TAKEOFF_ALT": (2.5, REAL), "RTL_RETURN_ALT": (30.0, REAL), "MPC_XY_VEL_MAX": (12.0, REAL),
    "MPC_ACC_HOR_MAX": (5.0, REAL), "MPC_LAND_SPEED": (0.7, REAL), "MPC_TKO_SPEED": (1.5, REAL),
    "EKF2_EV_CTRL": (15, INT), "SYS_AUTOSTART": (4001, INT), "MAV_SYS_ID": (1, INT),
    "BAT_LOW_THR": (0.15, REAL), "MPC_THR_HOVER": (0.5, REAL), "MPC_TILTMAX_AIR": (45.0, REAL),
}
# COM_OBL_RC_ACT: 0 position, 1 altitude, 2 manual, 3 RTL, 4 land, 5 hold, 6 terminate, 7 disarm
# NAV_DLL_ACT: 0 disabled, 1 hold, 2 RTL, 3 land, 5 terminate, 6 disarm

DEFAULT_RATES_HZ = {"HEARTBEAT": 1.0, "SYS_STATUS": 2.0, "ATTITUDE_QUATERNION": 50.0, "LOCAL_POSITION_NED": 50.0,
                    "GLOBAL_POSITION_INT": 10.0, "EXTENDED_SYS_STATE": 5.0, "BATTERY_STATUS": 1.0,
                    "GPS_RAW_INT": 5.0, "HOME_POSITION": 0.5}
HEALTH = (mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL | mav.MAV_SYS_STATUS_SENSOR_3D_MAG
          | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE)
CAPABILITIES = (mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE | mav.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
PHYSICS_HZ = 200
IDLE = Setpoint(idle=True)  # a disarmed vehicle's rotors
TICK_S = 0.005


@dataclass
class VehicleConfig:
    """One emulated vehicle. Ports: it sends to ``companion_port`` and listens on ``port``."""

    instance: int = 1
    companion_host: str = "127.0.0.1"
    companion_port: int | None = None  # default 14540 + instance − 1
    port: int | None = None  # default 18570 + instance − 1 (PX4 SITL's own side)
    home_lat: float = 47.397742
    home_lon: float = 8.545594
    home_alt: float = 488.0
    start_enu_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gps: bool = True
    vision: bool = True  # advertise VISION_POSITION (flying on our odometry)
    battery_frac: float = 1.0
    battery_drain_per_s: float = 0.0005
    wind_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_sigma_mps: float = 0.0
    position_noise_m: float = 0.0
    velocity_noise_mps: float = 0.0
    latency_s: float = 0.0  # telemetry delay
    params: dict = field(default_factory=dict)  # overrides of DEFAULT_PARAMS values
    log_path: str | None = None  # true state CSV
    seed: int = 0
    faults: tuple = ()  # ((kind, start UNIX s, end UNIX s, value), ...): gust, mavlink-loss, camera faults
    gcs_port: int | None = None  # the ground-station link's destination (QGroundControl: 14550); None: none
    gcs_host: str = "127.0.0.1"
    airframe: str = "default"  # a key of sitl.vehicle.dynamics.AIRFRAMES

    def __post_init__(self) -> None:
        if self.airframe not in AIRFRAMES:
            raise ValueError(f"airframe must be one of {', '.join(AIRFRAMES)}, got {self.airframe!r}")
        if self.companion_port is None:
            self.companion_port = 14540 + self.instance - 1
        if self.port is None:
            self.port = 18570 + self.instance - 1


class EmulatedPX4:
    """The emulator; ``start()`` runs it in a thread, ``stop()`` ends it (see the module doc)."""

    def __init__(self, config: VehicleConfig | None = None) -> None:
        self.cfg = config or VehicleConfig()
        c = self.cfg
        self.sysid = c.instance
        self.params = {k: [v, t] for k, (v, t) in DEFAULT_PARAMS.items()}
        self.params["MAV_SYS_ID"][0] = c.instance
        body, gains = AIRFRAMES[c.airframe]
        # the airframe's own hover thrust, as a tuned PX4 has it (what attitude setpoints scale by)
        self.params["MPC_THR_HOVER"][0] = round(Quadrotor(body).hover_thrust, 4)
        for k, v in c.params.items():
            if k not in self.params:
                raise ValueError(f"unknown parameter {k!r}")
            self.params[k][0] = v
        self.rng = np.random.default_rng(c.seed)
        self._steady_wind = np.array(c.wind_mps, float)  # ENU m/s
        self._gust = np.zeros(3)  # m/s: the gust's present value (first-order Gauss–Markov, 2 s)
        self.quad = Quadrotor(body, p0=np.array(c.start_enu_m, float))
        self.ctl = CascadedController(self.quad, gains)
        self.home_enu = np.array(c.start_enu_m, float)
        self.armed = False
        self.mode = (AUTO, AUTO_LOITER)
        self.sp = Setpoint(idle=True)
        self.hold_sp = Setpoint(idle=True)
        self.offboard_times: collections.deque = collections.deque(maxlen=200)
        self.offboard_sp: Setpoint | None = None
        self.last_gcs_hb: float | None = None
        self.landed_since: float | None = None
        self.armed_at = 0.0
        self.battery = c.battery_frac
        self.rates = dict(DEFAULT_RATES_HZ)
        self.next_send = {name: 0.0 for name in self.rates}
        self.outbox: collections.deque = collections.deque()
        self.counters = collections.Counter()
        self.events: list[tuple[float, str]] = []
        self.takeoff_target: float | None = None
        self.rtl_phase = ""
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._rx: threading.Thread | None = None
        self._t0 = time.monotonic()
        self._log = None
        self.link = mavutil.mavlink_connection(f"udpout:{c.companion_host}:{c.companion_port}",
                                               source_system=self.sysid, source_component=1, dialect="common")
        self.link.port.bind(("127.0.0.1", c.port))
        self.link.port.settimeout(0.1)
        self.gcs: socket.socket | None = None  # the ground-station link (``gcs_port``)
        self._gcs_parser = mav.MAVLink(None, srcSystem=self.sysid, srcComponent=1)  # its receiver thread's
        self._gcs_encoder = mav.MAVLink(None, srcSystem=self.sysid, srcComponent=1)  # its own sequence numbers
        if c.gcs_port is not None:
            self.gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.gcs.bind((c.companion_host, 0))
            self.gcs.settimeout(0.1)
        self._route: str | None = None  # while handling a message: the link it came on, for the replies
        self._gcs_rx: threading.Thread | None = None
        self.inbox: collections.deque = collections.deque()
        self.setpoint_receipts: collections.deque = collections.deque(maxlen=100_000)  # (monotonic, x, vx, afx)
        # ODOMETRY from the companion: (monotonic, frame_id, estimator_type, xyz NED, vxyz, pose covariance)
        self.odometry_receipts: collections.deque = collections.deque(maxlen=100_000)
        self.tick_lateness_s: collections.deque = collections.deque(maxlen=100_000)

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> "EmulatedPX4":
        self._thread = threading.Thread(target=self.run, name=f"px4-{self.sysid}", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        for rx in (self._rx, self._gcs_rx):
            if rx is not None:
                rx.join(timeout=1)
        self.link.close()
        if self.gcs is not None:
            self.gcs.close()
        if self._log:
            self._log.close()
            # what the vehicle received, for the harness and tests: MAVLink message counts
            Path(self.cfg.log_path).with_suffix(".messages.json").write_text(
                json.dumps(dict(sorted(self.counters.items()))))

    def now(self) -> float:
        return time.monotonic() - self._t0

    def run(self) -> None:
        if self.cfg.log_path:
            Path(self.cfg.log_path).parent.mkdir(parents=True, exist_ok=True)
            self._log = open(self.cfg.log_path, "w")
            self._log.write("t_unix,x,y,z,vx,vy,vz,qw,qx,qy,qz,mode,armed\n")
        self._rx = threading.Thread(target=self._rx_loop, args=(self.link.port, self.link.mav, "companion"),
                                    name=f"px4-rx-{self.sysid}", daemon=True)
        self._rx.start()
        if self.gcs is not None:
            self._gcs_rx = threading.Thread(target=self._rx_loop, args=(self.gcs, self._gcs_parser, "gcs"),
                                            name=f"px4-gcs-rx-{self.sysid}", daemon=True)
            self._gcs_rx.start()
        next_tick = time.monotonic()
        physics_dt = 1.0 / PHYSICS_HZ
        steps = int(round(TICK_S / physics_dt))
        last_log = -1.0
        while not self._stop.is_set():
            self._receive()
            t = self.now()
            self._supervise(t)
            for _ in range(steps):
                self._physics(physics_dt)
            self._telemetry(t)
            if self._log and t - last_log >= 0.02:
                last_log = t
                q = quaternion_wxyz(self.quad.R)
                self._log.write(",".join(f"{v:.5f}" for v in (time.time(), *self.quad.p, *self.quad.v, *q))
                                + f",{self.mode_name},{int(self.armed)}\n")
            next_tick += TICK_S
            delay = next_tick - time.monotonic()
            self.tick_lateness_s.append(max(0.0, -delay))
            if delay > 0:
                time.sleep(delay)
            elif delay < -0.5:  # fell far behind (a loaded machine): do not try to catch up
                next_tick = time.monotonic()

    # ------------------------------------------------------------------ state
    @property
    def mode_name(self) -> str:
        return MODE_NAMES.get(self.mode, f"{self.mode}")

    def _event(self, text: str, severity: int = mav.MAV_SEVERITY_INFO) -> None:
        self.events.append((self.now(), text))
        self._send(self.link.mav.statustext_encode(severity, text[:50].encode()), broadcast=True)

    def fault(self, kind: str) -> float | None:
        """The value of an active injected fault of this kind (see sitl.faults), else None."""
        return active_fault(self.cfg.faults, kind)

    def _physics(self, dt: float) -> None:
        q = self.quad
        if self.cfg.gust_sigma_mps > 0:
            decay = math.exp(-dt / 2.0)
            self._gust = self._gust * decay + self.rng.normal(
                0.0, self.cfg.gust_sigma_mps * math.sqrt(1 - decay * decay), 3)
            q.wind = self._steady_wind + self._gust
        else:
            q.wind = self._steady_wind
        gust = self.fault("gust")
        if gust is not None:
            q.wind = q.wind + np.array([gust, 0.0, 0.0])
        sp = self.sp if self.armed else IDLE
        q.step(dt, self.ctl.rotor_commands(sp, dt))
        self.battery = max(0.0, self.battery - (self.cfg.battery_drain_per_s * dt if self.armed else 0.0))

    def _hold_here(self) -> Setpoint:
        return Setpoint(position=self.quad.p.copy(), yaw=yaw_of(self.quad.R))

    def set_mode(self, main: int, sub: int, reason: str = "") -> None:
        if (main, sub) == self.mode:
            return
        self.mode = (main, sub)
        self.ctl.reset()
        if main == AUTO and sub == AUTO_LOITER or main in (POSCTL, ALTCTL, MANUAL):
            self.sp = self._hold_here() if self.armed and not self.quad.on_ground else Setpoint(idle=not self.armed)
        elif main == AUTO and sub == AUTO_LAND:
            self.sp = Setpoint(position=np.array([self.quad.p[0], self.quad.p[1], np.nan]),
                               velocity=np.array([np.nan, np.nan, -self.param("MPC_LAND_SPEED")]), yaw=yaw_of(self.quad.R))
        elif main == AUTO and sub == AUTO_RTL:
            self.rtl_phase = "climb"
        self._event(f"mode {self.mode_name}" + (f": {reason}" if reason else ""))

    def param(self, name: str) -> float:
        return self.params[name][0]

    def _supervise(self, t: float) -> None:
        """Offboard and link failsafes, takeoff/RTL progress, landing and auto-disarm."""
        q = self.quad
        if self.mode == (OFFBOARD, 0):
            last = self.offboard_times[-1] if self.offboard_times else -1e9
            if t - last > self.param("COM_OF_LOSS_T"):
                self._failsafe(int(self.param("COM_OBL_RC_ACT")), "offboard setpoints lost",
                               {0: "hold", 1: "hold", 2: "hold", 3: "rtl", 4: "land", 5: "hold", 6: "terminate",
                                7: "disarm"})
            elif self.offboard_sp is not None:
                self.sp = self.offboard_sp
        dll = int(self.param("NAV_DLL_ACT"))
        if dll and self.armed and self.last_gcs_hb is not None \
                and t - self.last_gcs_hb > self.param("COM_DL_LOSS_T"):
            self.last_gcs_hb = None
            self._failsafe(dll, "data link lost", {1: "hold", 2: "rtl", 3: "land", 5: "terminate", 6: "disarm"})
        if self.mode == (AUTO, AUTO_TAKEOFF) and self.takeoff_target is not None:
            if q.p[2] >= self.takeoff_target - 0.1:
                self.set_mode(AUTO, AUTO_LOITER, "takeoff done")
        if self.mode == (AUTO, AUTO_RTL):
            alt = max(q.p[2], self.home_enu[2] + self.param("RTL_RETURN_ALT"))
            if self.rtl_phase == "climb":
                self.sp = Setpoint(position=np.array([q.p[0], q.p[1], alt]))
                if q.p[2] >= alt - 0.2:
                    self.rtl_phase, self._rtl_alt = "return", alt
            elif self.rtl_phase == "return":
                self.sp = Setpoint(position=np.array([self.home_enu[0], self.home_enu[1], self._rtl_alt]))
                if np.linalg.norm(q.p[:2] - self.home_enu[:2]) < 0.2:
                    self.rtl_phase = ""
                    self.mode = (AUTO, AUTO_LOITER)
                    self.set_mode(AUTO, AUTO_LAND, "RTL: at home")
        # landing detection and auto-disarm
        if self.armed and q.on_ground and (self.mode == (AUTO, AUTO_LAND) or t - self.armed_at > 1.0):
            self.landed_since = self.landed_since if self.landed_since is not None else t
            limit = self.param("COM_DISARM_LAND") if self.mode == (AUTO, AUTO_LAND) else self.param("COM_DISARM_PRFLT")
            if t - self.landed_since > limit and self.mode not in ((AUTO, AUTO_TAKEOFF), (OFFBOARD, 0)):
                self._disarm("landed" if self.mode == (AUTO, AUTO_LAND) else "no takeoff")
        else:
            self.landed_since = None

    def _failsafe(self, action: int, why: str, actions: dict) -> None:
        kind = actions.get(action, "hold")
        self._event(f"Failsafe: {why}: {kind}", mav.MAV_SEVERITY_WARNING)
        if kind == "hold":
            self.set_mode(AUTO, AUTO_LOITER, why)
        elif kind == "rtl":
            self.set_mode(AUTO, AUTO_RTL, why)
        elif kind == "land":
            self.set_mode(AUTO, AUTO_LAND, why)
        else:
            self._disarm(why)

    def _disarm(self, why: str) -> None:
        self.armed = False
        self.sp = Setpoint(idle=True)
        self.mode = (AUTO, AUTO_LOITER)
        self._event(f"disarmed: {why}")

    def prearm_failures(self) -> list[str]:
        problems = []
        if not (self.cfg.gps or self.cfg.vision):
            problems.append("no position source")
        if self.battery < self.param("BAT_LOW_THR"):
            problems.append("battery low")
        if not self.quad.on_ground:
            problems.append("not on the ground")
        return problems

    # ------------------------------------------------------------------ MAVLink in
    def _rx_loop(self, sock: socket.socket, parser, route: str) -> None:
        """Receiver thread of one link (``route``: ``companion`` or ``gcs``): block on the
        socket, parse each datagram on its own (it holds whole frames, so a truncated or garbled
        one cannot swallow the next), timestamp and queue the messages; whatever fails to parse
        is counted, never raised."""
        while not self._stop.is_set():
            try:
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError, TimeoutError):
                continue
            except OSError:  # e.g. ECONNREFUSED after a send nobody received; or closed
                if self._stop.is_set():
                    return
                time.sleep(0.005)
                continue
            stamp = time.monotonic()
            loss = self.fault("mavlink-loss")
            if loss is not None and self.rng.random() < loss:
                self.counters["dropped (injected loss)"] += 1
                continue
            parser.buf, parser.buf_index = bytearray(), 0
            parser.expected_length = 8
            parser.have_prefix_error = False
            try:
                messages = parser.parse_buffer(data) or []
            except Exception:  # noqa: BLE001 — malformed input must never stop the vehicle
                self.counters["malformed"] += 1
                continue
            for msg in messages:
                if msg.get_type() == "BAD_DATA":
                    self.counters["malformed"] += 1
                else:
                    self.inbox.append((stamp, msg, route))

    def _receive(self) -> None:
        while self.inbox:
            stamp, msg, self._route = self.inbox.popleft()
            try:
                self._handle(msg, stamp)
            except Exception:  # noqa: BLE001
                self.counters["rejected"] += 1
            finally:
                self._route = None

    def _handle(self, msg, stamp: float) -> None:
        kind = msg.get_type()
        self.counters[kind] += 1
        target = getattr(msg, "target_system", self.sysid)
        if target not in (0, self.sysid):
            return
        t = self.now()
        if kind == "HEARTBEAT":
            if msg.type == mav.MAV_TYPE_GCS:  # PX4's data link is the ground station's (not the companion's)
                self.last_gcs_hb = t
        elif kind == "COMMAND_LONG":
            self._command(msg.command, [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                                        msg.param7], msg)
        elif kind == "COMMAND_INT":
            self._command(msg.command, [msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z], msg,
                          is_int=True)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            self.setpoint_receipts.append((stamp, msg.x, msg.vx, msg.afx))
            self._position_target(msg, t)
        elif kind == "SET_ATTITUDE_TARGET":
            self._attitude_target(msg, t)
        elif kind == "ODOMETRY":  # external vision for the EKF: recorded (NED, home-relative)
            self.odometry_receipts.append((stamp, msg.frame_id, msg.estimator_type, np.array([msg.x, msg.y, msg.z]),
                                           np.array([msg.vx, msg.vy, msg.vz]), list(msg.pose_covariance)))
        elif kind == "PARAM_REQUEST_LIST":
            for i, name in enumerate(self.params):
                self._send_param(name, i)
        elif kind == "PARAM_REQUEST_READ":
            name = msg.param_id if msg.param_index < 0 else list(self.params)[msg.param_index]
            if name in self.params:
                self._send_param(name)
        elif kind == "PARAM_SET":
            if msg.param_id in self.params:
                value, ptype = self.params[msg.param_id]
                self.params[msg.param_id][0] = (struct.unpack("<i", struct.pack("<f", msg.param_value))[0]
                                                if ptype == INT else float(msg.param_value))
                self._send_param(msg.param_id)
        elif kind == "TIMESYNC":
            if msg.tc1 == 0:
                self._send(self.link.mav.timesync_encode(int(time.time() * 1e9), msg.ts1))

    def _ack(self, msg, command: int, result: int) -> None:
        self._send(self.link.mav.command_ack_encode(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))

    def _command(self, command: int, p: list, msg, is_int: bool = False) -> None:
        ok, denied = mav.MAV_RESULT_ACCEPTED, mav.MAV_RESULT_DENIED
        q = self.quad
        if command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] >= 0.5:
                problems = self.prearm_failures() if not self.armed else []
                if problems and p[1] != 21196:
                    self._event("Arming denied: " + ", ".join(problems), mav.MAV_SEVERITY_CRITICAL)
                    return self._ack(msg, command, denied)
                if not self.armed:
                    self.armed, self.armed_at = True, self.now()
                    self.sp = Setpoint(idle=True) if q.on_ground else self._hold_here()
                    self._event("armed")
            elif self.armed:
                if not q.on_ground and p[1] != 21196:
                    return self._ack(msg, command, denied)
                self._disarm("commanded")
            return self._ack(msg, command, ok)
        if command == mav.MAV_CMD_NAV_TAKEOFF:
            if not self.armed:
                return self._ack(msg, command, denied)
            rel = self.param("MIS_TAKEOFF_ALT")
            if math.isfinite(p[6]) and p[6] > self.cfg.home_alt:
                rel = p[6] - self.cfg.home_alt
            self.takeoff_target = self.home_enu[2] + rel
            self.mode = (AUTO, AUTO_TAKEOFF)
            self.sp = Setpoint(position=np.array([q.p[0], q.p[1], self.takeoff_target]), yaw=yaw_of(q.R))
            self._event(f"mode AUTO.TAKEOFF to {rel:.1f} m")
            return self._ack(msg, command, ok)
        if command == mav.MAV_CMD_NAV_LAND:
            self.set_mode(AUTO, AUTO_LAND, "commanded")
            return self._ack(msg, command, ok)
        if command == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self.set_mode(AUTO, AUTO_RTL, "commanded")
            return self._ack(msg, command, ok)
        if command == mav.MAV_CMD_DO_SET_MODE:
            main, sub = int(p[1]), int(p[2])
            if main == OFFBOARD:
                if not self._offboard_stream_ok():
                    self._event("Offboard denied: no setpoint stream", mav.MAV_SEVERITY_CRITICAL)
                    return self._ack(msg, command, denied)
                self.set_mode(OFFBOARD, 0)
                self.sp = self.offboard_sp
                return self._ack(msg, command, ok)
            if (main, sub) in MODE_NAMES or (main, 0) in MODE_NAMES:
                self.set_mode(main, sub if main == AUTO else 0)
                return self._ack(msg, command, ok)
            return self._ack(msg, command, denied)
        if command == mav.MAV_CMD_DO_REPOSITION:
            if not self.armed:
                return self._ack(msg, command, denied)
            lat, lon = (p[4] * 1e-7, p[5] * 1e-7) if is_int else (p[4], p[5])
            target = self._enu_of(lat, lon, p[6]) if math.isfinite(lat) and math.isfinite(lon) else q.p.copy()
            self.set_mode(AUTO, AUTO_LOITER, "reposition")
            self.sp = Setpoint(position=target)
            return self._ack(msg, command, ok)
        if command == mav.MAV_CMD_REQUEST_MESSAGE:
            sent = self._send_named(int(p[0]))
            return self._ack(msg, command, ok if sent else mav.MAV_RESULT_UNSUPPORTED)
        if command == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._send_named(mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            return self._ack(msg, command, ok)
        if command == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = mav.mavlink_map[int(p[0])].msgname if int(p[0]) in mav.mavlink_map else None
            if name is None:
                return self._ack(msg, command, denied)
            interval = p[1]
            if interval < 0:
                self.rates[name] = 0.0
            elif interval == 0:
                self.rates[name] = DEFAULT_RATES_HZ.get(name, 1.0)
            else:
                self.rates[name] = 1e6 / interval
            self.next_send.setdefault(name, 0.0)
            return self._ack(msg, command, ok)
        return self._ack(msg, command, mav.MAV_RESULT_UNSUPPORTED)

    def _offboard_stream_ok(self) -> bool:
        """PX4: a setpoint stream above 2 Hz for more than a second, still alive."""
        t = self.now()
        times = [s for s in self.offboard_times if t - s <= 1.5]
        if not times or t - times[-1] > 0.5 or self.offboard_sp is None:
            return False
        recent = [s for s in times if t - s <= 1.0]
        return times[0] <= t - 1.0 and len(recent) > 2

    def _position_target(self, msg, t: float) -> None:
        if msg.coordinate_frame != mav.MAV_FRAME_LOCAL_NED:
            self.counters["setpoint frame not supported"] += 1
            return
        m = msg.type_mask

        def field3(bits: tuple[int, int, int], values: tuple[float, float, float]) -> np.ndarray:
            ned = np.array([np.nan if m & b else v for b, v in zip(bits, values)], dtype=float)
            return ned_to_enu(ned)

        local_origin = self.home_enu * np.array([1.0, 1.0, 0.0])  # LOCAL_NED is relative to home (x, y)
        sp = Setpoint(position=field3((1, 2, 4), (msg.x, msg.y, msg.z)) + local_origin,
                      velocity=field3((8, 16, 32), (msg.vx, msg.vy, msg.vz)),
                      acceleration=field3((64, 128, 256), (msg.afx, msg.afy, msg.afz)),
                      yaw=float("nan") if m & 1024 or not math.isfinite(msg.yaw) else yaw_ned_to_enu(msg.yaw),
                      yaw_rate=float("nan") if m & 2048 or not math.isfinite(msg.yaw_rate) else -msg.yaw_rate)
        if not (np.isfinite(sp.position).any() or np.isfinite(sp.velocity).any()
                or np.isfinite(sp.acceleration).any()):
            self.counters["setpoint without a field"] += 1
            return
        if np.isfinite(sp.position).any() and not np.isfinite(sp.position[2]) and not np.isfinite(sp.velocity[2]):
            sp.position[2] = self.quad.p[2]
        self.offboard_times.append(t)
        self.offboard_sp = sp

    def _attitude_target(self, msg, t: float) -> None:
        if msg.type_mask & 128:
            return
        q = np.array(msg.q, dtype=float)
        if not np.all(np.isfinite(q)) or abs(np.linalg.norm(q) - 1.0) > 0.1:
            self.counters["attitude setpoint not a unit quaternion"] += 1
            return
        R = rotation_ned_frd_to_enu_flu(rotation_from_wxyz(q / np.linalg.norm(q)))
        self.offboard_times.append(t)
        self.offboard_sp = Setpoint(attitude=R, thrust=float(msg.thrust))

    # ------------------------------------------------------------------ MAVLink out
    def _send(self, message, broadcast: bool = False) -> None:
        """Send on every link, or (while a message is handled, unless ``broadcast``) as a reply
        on the link it came on."""
        route = None if broadcast else self._route
        if self.cfg.latency_s > 0:
            self.outbox.append((self.now() + self.cfg.latency_s, message, route))
        else:
            self._write(message, route)

    def _write(self, message, route: str | None = None) -> None:
        loss = self.fault("mavlink-loss")
        if loss is not None and self.rng.random() < loss:
            return
        if route != "gcs":
            try:
                self.link.mav.send(message)
            except OSError:
                self.counters["send failed"] += 1  # the companion is not listening yet
        if route != "companion" and self.gcs is not None:
            buf = message.pack(self._gcs_encoder)  # each link counts its own sequence
            self._gcs_encoder.seq = (self._gcs_encoder.seq + 1) % 256
            try:
                self.gcs.sendto(buf, (self.cfg.gcs_host, self.cfg.gcs_port))
            except OSError:
                self.counters["gcs send failed"] += 1

    def _send_param(self, name: str, index: int | None = None) -> None:
        value, ptype = self.params[name]
        wire = struct.unpack("<f", struct.pack("<i", int(value)))[0] if ptype == INT else float(value)
        i = list(self.params).index(name) if index is None else index
        self._send(self.link.mav.param_value_encode(name.encode(), wire, ptype, len(self.params), i))

    def _enu_of(self, lat: float, lon: float, alt: float) -> np.ndarray:
        c = self.cfg
        p = enu_of((c.home_lat, c.home_lon, c.home_alt), lat, lon, alt if math.isfinite(alt) else c.home_alt)
        if not math.isfinite(alt):
            p[2] = self.quad.p[2]
        return p

    def _geodetic(self, p: np.ndarray) -> tuple[float, float, float]:
        c = self.cfg
        return geodetic_of((c.home_lat, c.home_lon, c.home_alt), p)

    def _telemetry(self, t: float) -> None:
        while self.outbox and self.outbox[0][0] <= t:
            self._write(*self.outbox.popleft()[1:])
        for name, rate in self.rates.items():
            if rate > 0 and t >= self.next_send.get(name, 0.0):
                self.next_send[name] = t + 1.0 / rate
                self._send_named(name)

    def _measured_state(self) -> tuple[np.ndarray, np.ndarray]:
        """The position and velocity (ENU m, m/s) as the autopilot's estimator reports them: the
        true state with the configured telemetry noise."""
        q, c = self.quad, self.cfg
        p = q.p + self.rng.normal(0.0, c.position_noise_m, 3) if c.position_noise_m else q.p
        v = q.v + self.rng.normal(0.0, c.velocity_noise_mps, 3) if c.velocity_noise_mps else q.v
        return p, v

    def _send_named(self, which) -> bool:
        """Send one telemetry message by name or message id; False if not produced here."""
        if isinstance(which, int):
            which = mav.mavlink_map[which].msgname if which in mav.mavlink_map else ""
        m, q, now_ms = self.link.mav, self.quad, int(self.now() * 1000) & 0xFFFFFFFF
        if which == "HEARTBEAT":
            base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mav.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
            main, sub = self.mode
            status = mav.MAV_STATE_ACTIVE if self.armed else mav.MAV_STATE_STANDBY
            msg = m.heartbeat_encode(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, base, (main << 16) | (sub << 24), status)
        elif which == "SYS_STATUS":
            sensors = HEALTH | (mav.MAV_SYS_STATUS_SENSOR_GPS if self.cfg.gps else 0) \
                | (mav.MAV_SYS_STATUS_SENSOR_VISION_POSITION if self.cfg.vision else 0)
            healthy = sensors | (mav.MAV_SYS_STATUS_PREARM_CHECK if not self.prearm_failures() or self.armed else 0)
            present = sensors | mav.MAV_SYS_STATUS_PREARM_CHECK
            msg = m.sys_status_encode(present, present, healthy, 200, 16000, -1, int(self.battery * 100), 0, 0, 0, 0, 0, 0)
        elif which == "ATTITUDE_QUATERNION":
            R = rotation_enu_flu_to_ned_frd(q.R)
            w = q.w * np.array([1.0, -1.0, -1.0])  # FLU → FRD rates
            msg = m.attitude_quaternion_encode(now_ms, *quaternion_wxyz(R), *w)
        elif which == "LOCAL_POSITION_NED":
            p_noisy, v_noisy = self._measured_state()
            pn, vn = enu_to_ned(p_noisy - self.home_enu * [1, 1, 0]), enu_to_ned(v_noisy)
            msg = m.local_position_ned_encode(now_ms, *pn, *vn)
        elif which == "GLOBAL_POSITION_INT":
            p_noisy, v_noisy = self._measured_state()
            lat, lon, alt = self._geodetic(p_noisy)
            vn = enu_to_ned(v_noisy)
            hdg = int((math.degrees(yaw_enu_to_ned(yaw_of(q.R))) % 360) * 100)
            msg = m.global_position_int_encode(now_ms, int(lat * 1e7), int(lon * 1e7), int(alt * 1000),
                                               int((p_noisy[2] - self.home_enu[2]) * 1000),
                                               *(int(x * 100) for x in vn), hdg)
        elif which == "EXTENDED_SYS_STATE":
            if q.on_ground:
                landed = mav.MAV_LANDED_STATE_ON_GROUND
            elif self.mode == (AUTO, AUTO_TAKEOFF):
                landed = mav.MAV_LANDED_STATE_TAKEOFF
            elif self.mode == (AUTO, AUTO_LAND):
                landed = mav.MAV_LANDED_STATE_LANDING
            else:
                landed = mav.MAV_LANDED_STATE_IN_AIR
            msg = m.extended_sys_state_encode(mav.MAV_VTOL_STATE_UNDEFINED, landed)
        elif which == "BATTERY_STATUS":
            cells = [4000] + [65535] * 9
            msg = m.battery_status_encode(0, mav.MAV_BATTERY_FUNCTION_ALL, mav.MAV_BATTERY_TYPE_LIPO, 2500, cells,
                                          -1, -1, -1, int(self.battery * 100))
        elif which == "GPS_RAW_INT":
            if not self.cfg.gps:
                return False
            lat, lon, alt = self._geodetic(q.p)
            msg = m.gps_raw_int_encode(int(time.time() * 1e6), mav.GPS_FIX_TYPE_3D_FIX, int(lat * 1e7), int(lon * 1e7),
                                       int(alt * 1000), 80, 120, 0, 65535, 14)
        elif which == "HOME_POSITION":
            lat, lon, alt = self._geodetic(self.home_enu)
            msg = m.home_position_encode(int(lat * 1e7), int(lon * 1e7), int(alt * 1000), 0.0, 0.0, 0.0,
                                         [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0)
        elif which == "AUTOPILOT_VERSION":
            msg = m.autopilot_version_encode(CAPABILITIES, 0x010F0000, 0, 0, 0, bytes(8), bytes(8), bytes(8),
                                             0x26AC, 0x0011, self.sysid)
        else:
            return False
        self._send(msg)
        return True
