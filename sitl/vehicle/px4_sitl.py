"""The real PX4 autopilot as a SITL vehicle: PX4 SITL with its built-in SIH quadrotor simulator.

One ``bin/px4`` process per drone (PX4's own EKF2, commander, navigator, flight-mode manager
and multicopter controllers; SIH simulates the rigid body, IMU, baro, magnetometer and GPS
inside the process, in lockstep with real time). The build is found in this order:

1. ``$PX4_SITL_DIR``: any ``build/px4_sitl_default`` of a PX4 checkout (``make px4_sitl_default``),
   a folder with ``bin/px4`` and ``etc/``;
2. the bundled build, ``../shared/px4-sitl/px4-sitl-sih.tar.xz`` (see its SOURCE.md), unpacked
   once into ``${XDG_CACHE_HOME:-~/.cache}/logicflight/px4-sitl-<hash>``.

Ports are PX4's own and fixed per instance i (0..9; PX4's start script gives instances above 9
one shared port): it sends the offboard/API link to 127.0.0.1:14540+i (MAVSDK
``udpin://127.0.0.1:14540+i``; system id i+1), listens for a ground station on 18570+i, and
sends ``HIL_STATE_QUATERNION`` (SIH's ground truth) to 19410+i. Instances are claimed with a
lock file each (:func:`claim_instances`), so SITL runs on one machine never share one.

The ground truth: :class:`GroundTruthTap` listens on 19410+i and asks PX4 for
HIL_STATE_QUATERNION at 100 Hz (PX4's start script streams it at 25 Hz). PX4 fills it from
SIH's ``vehicle_*_groundtruth`` topics: latitude and longitude in 1e-7° (1.1 cm north,
0.75 cm east at 47°: the quantisation of every true position here), altitude in mm,
velocity in cm/s, the attitude quaternion exact. It arrives 0–10 ms after SIH's step (the
stream's scheduling; loopback adds microseconds); camera frames are rendered at the pose
extrapolated with the velocity to the frame's time.

Position source (``position_source``): ``gps`` — SIH's simulated GPS (a correlated noise of
tens of centimetres, PX4's EKF2 defaults: position wanders 0.2–0.7 m, as on a real GPS
drone); ``mocap`` — a motion-capture system as in a lab: the tap sends PX4 SIH's ground
truth as ODOMETRY (``MAV_ESTIMATOR_TYPE_VISION``, frame LOCAL_NED relative to the drone's home,
with the attitude) at :data:`MOCAP_RATE_HZ`, with :data:`MOCAP_NOISE_M` white noise, after
:data:`MOCAP_DELAY_S`; the GPS is off and EKF2 fuses external vision for position, height and
heading (:data:`MOCAP_PARAMS`), its global origin set to the home (SET_GPS_GLOBAL_ORIGIN).

Home: SIH starts at ``SIH_LOC_LAT0/LON0/H0`` (``PX4_HOME_LAT/LON/ALT``), parameters PX4 stores
as 32-bit floats (0.6 m steps in latitude at 47°). :func:`px4_home` rounds a drone's start to
what PX4 will hold and returns where that puts it in the mission frame, so that the onboard
service converts PX4's local frame with the home the vehicle really has.
"""

from __future__ import annotations

import collections
import fcntl
import hashlib
import os
import shutil
import signal
import subprocess
import tarfile
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
import numpy as np  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from onboard.vehicle.frames import (  # noqa: E402
    enu_of, enu_to_ned, geodetic_of, ned_to_enu, quaternion_wxyz, rotation_enu_flu_to_ned_frd, rotation_from_wxyz,
    rotation_ned_frd_to_enu_flu)
from onboard.vehicle.link import pose_covariance  # noqa: E402

MAX_INSTANCES = 10  # PX4's start script: instances above 9 share port 14549
OFFBOARD_PORT = 14540  # + instance: PX4 sends the offboard/API link here
OFFBOARD_PX4_PORT = 14580  # + instance: PX4's own end of that link (it listens here)
GCS_PORT = 18570  # + instance: PX4 listens for a ground station here
TRUTH_PORT = 19410  # + instance: PX4 sends SIH's HIL_STATE_QUATERNION here
TRUTH_PX4_PORT = 19450  # + instance: PX4's own end of that link
TRUTH_RATE_HZ = 100.0
STARTUP_TIMEOUT_S = 30.0  # first ground-truth message after start (PX4 boots in ~1 s, 2-core CI: more)
GET_PX4 = ("point PX4_SITL_DIR at a PX4 SITL build (a folder with bin/px4 and etc/: in a PX4-Autopilot "
           "checkout, 'make px4_sitl_default' builds build/px4_sitl_default), or put the bundled build "
           "px4-sitl-sih.tar.xz in ../shared/px4-sitl/ beside the checkout")


POSITION_SOURCES = ("gps", "mocap")
MOCAP_RATE_HZ = 50.0
MOCAP_NOISE_M = 0.002  # σ per axis (a lab motion-capture system: millimetres)
MOCAP_DELAY_S = 0.01
MOCAP_ATTITUDE_NOISE_RAD = 0.01  # the attitude's stated σ (sent exact)
ORIGIN_AFTER_S = 2.0  # the global origin is sent this long after the first ground truth (EKF2 is up)
MOCAP_PARAMS = {"SENS_EN_GPSSIM": 0, "SYS_HAS_GPS": 0, "EKF2_GPS_CTRL": 0, "EKF2_EV_CTRL": 11,  # pos, hgt, yaw
                "EKF2_HGT_REF": 3, "EKF2_EV_DELAY": 1e3 * MOCAP_DELAY_S, "EKF2_EVP_NOISE": 0.005,
                "EKF2_EVA_NOISE": 0.02, "EKF2_BARO_CTRL": 0, "EKF2_RNG_CTRL": 0,
                "EKF2_ACC_NOISE": 1.0, "EKF2_GYR_NOISE": 0.1, "EKF2_TAU_POS": 0.1, "EKF2_TAU_VEL": 0.1}
"""PX4 parameters of the ``mocap`` position source (EKF2 on external vision only).

The last four match EKF2 to SIH's IMU: in flight SIH adds accelerometer noise of σ 0.5–1.7
m/s² and gyro noise of σ 0.03–0.14 rad/s per axis (PX4's ``sih.cpp``), far above EKF2's
defaults (0.35 m/s², 0.015 rad/s). On the defaults the IMU-propagated output drifts and
EKF2's output filter (time constants 0.25 s) pulls it back with a lag: the estimate trails
the truth by 0.25–0.3 s and the hover sways 0.42 m peak to peak. With these it trails by
0.10–0.15 s, 1.9 cm rms, 0.28 m peak to peak (a 15 s hover at 1.5 m). A real vehicle's
EKF2 is tuned to its own IMU; these values are SIH's."""


class PX4NotFound(RuntimeError):
    """No PX4 SITL build: the message says how to get one."""


def _cache_root() -> Path:
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "logicflight"


def bundled_archive() -> Path:
    from profiling.datasets.base import shared_dir

    return shared_dir("px4-sitl") / "px4-sitl-sih.tar.xz"


def find_px4() -> Path:
    """The PX4 SITL build to run (a folder with ``bin/px4`` and ``etc/``); see the module.

    Raises:
        PX4NotFound: ``$PX4_SITL_DIR`` is set but holds no build, or there is no build at all.
    """
    given = os.environ.get("PX4_SITL_DIR")
    if given:
        folder = Path(given).expanduser()
        if not (folder / "bin" / "px4").is_file() or not (folder / "etc").is_dir():
            raise PX4NotFound(f"PX4_SITL_DIR={given} has no bin/px4 and etc/: {GET_PX4}")
        return folder
    archive = bundled_archive()
    if not archive.is_file():
        raise PX4NotFound(f"no PX4 SITL build (PX4_SITL_DIR is not set and {archive} does not exist): {GET_PX4}")
    digest = hashlib.sha256(archive.read_bytes()).hexdigest()[:16]
    folder = _cache_root() / f"px4-sitl-{digest}"
    if (folder / "bin" / "px4").is_file():
        return folder
    folder.parent.mkdir(parents=True, exist_ok=True)
    with open(folder.parent / f".px4-sitl-{digest}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # two runs starting at once unpack it once
        if not (folder / "bin" / "px4").is_file():
            staging = Path(tempfile.mkdtemp(dir=folder.parent, prefix=".unpack-"))
            try:
                with tarfile.open(archive, "r:xz") as tar:
                    members = []
                    for m in tar.getmembers():  # strip the top folder
                        parts = Path(m.name).parts[1:]
                        if parts:
                            m.name = str(Path(*parts))
                            members.append(m)
                    tar.extractall(staging, members=members, filter="tar")
                if not (staging / "bin" / "px4").is_file():
                    raise PX4NotFound(f"{archive} holds no bin/px4: {GET_PX4}")
                staging.rename(folder)
            finally:
                shutil.rmtree(staging, ignore_errors=True)
    return folder


def claim_instances(count: int) -> list[tuple[int, object]]:
    """``count`` PX4 instance numbers nobody on this machine uses, each with its held lock
    (closing the lock's file releases it): ``[(instance, lock file), ...]``.

    Raises:
        RuntimeError: fewer than ``count`` of the 10 instances are free.
    """
    folder = Path(tempfile.gettempdir()) / "logicflight-px4-instances"
    folder.mkdir(exist_ok=True)
    claimed = []
    for i in range(MAX_INSTANCES):
        if len(claimed) == count:
            break
        f = open(folder / f"{i}.lock", "w")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        if not _ports_free(i):  # a PX4 not started by us holds them
            f.close()
            continue
        claimed.append((i, f))
    if len(claimed) < count:
        for _, f in claimed:
            f.close()
        raise RuntimeError(f"{count} PX4 instances asked for, {len(claimed)} free of {MAX_INSTANCES} "
                           "(PX4 SITL gives each instance fixed ports: other SITL runs hold the rest)")
    return claimed


def _ports_free(instance: int) -> bool:
    import socket

    for port in (OFFBOARD_PX4_PORT + instance, GCS_PORT + instance, TRUTH_PX4_PORT + instance,
                 OFFBOARD_PORT + instance, TRUTH_PORT + instance):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                return False
    return True


def px4_home(origin: tuple[float, float, float], start_enu_m) -> tuple[tuple[float, float, float], np.ndarray]:
    """Where PX4 SIH will put a drone asked to start at ``start_enu_m`` (3,) from the mission
    ``origin`` (lat °, lon °, alt m): (the home as PX4 stores it, lat °/lon ° as 32-bit floats;
    that home in the mission frame, ENU m)."""
    lat, lon, alt = geodetic_of(origin, np.asarray(start_enu_m, float))
    home = (float(np.float32(lat)), float(np.float32(lon)), float(np.float32(alt)))
    return home, enu_of(origin, *home)


@dataclass
class TruthSample:
    """One ground-truth sample, mission frame: ENU position (3,) m, velocity (3,) m/s,
    attitude R_enu_flu (3, 3); ``stamp``: time.time() at receipt."""

    p: np.ndarray
    v: np.ndarray
    R: np.ndarray
    stamp: float


class GroundTruthTap:
    """SIH's ground truth of one instance (see the module): the latest sample, and every
    sample written to a CSV like the emulator's (``t_unix,x,y,z,vx,vy,vz,qw,qx,qy,qz,mode,armed``)."""

    def __init__(self, instance: int, origin: tuple[float, float, float], log_path: str | None = None,
                 mocap_home: tuple[tuple[float, float, float], np.ndarray] | None = None, seed: int = 0) -> None:
        """``mocap_home``: (home lat/lon/alt, home ENU in the mission frame) to send the truth to
        PX4 as motion capture (see the module); None: only listen."""
        self.instance, self.origin, self.mocap_home = instance, origin, mocap_home
        self._rng = np.random.default_rng(seed)
        self._mocap_queue: collections.deque[tuple[float, TruthSample]] = collections.deque()
        self._next_mocap = 0.0
        self._origin_at: float | None = None  # when to send the global origin (0: sent)
        self.link = mavutil.mavlink_connection(f"udpin:127.0.0.1:{TRUTH_PORT + instance}", dialect="common",
                                               source_system=255, source_component=190)
        self.latest: TruthSample | None = None
        self.mode, self.armed = "", False
        self.messages = 0
        self._log = None
        if log_path is not None:
            Path(log_path).parent.mkdir(parents=True, exist_ok=True)
            self._log = open(log_path, "w")
            self._log.write("t_unix,x,y,z,vx,vy,vz,qw,qx,qy,qz,mode,armed\n")
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"px4-truth-{instance}", daemon=True)

    def start(self) -> "GroundTruthTap":
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.link.close()
        if self._log is not None:
            self._log.close()

    def wait(self, timeout_s: float) -> bool:
        """True once a sample has arrived (within ``timeout_s``)."""
        end = time.monotonic() + timeout_s
        while self.latest is None and time.monotonic() < end and not self._stop.is_set():
            time.sleep(0.05)
        return self.latest is not None

    def pose(self, at: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(p (3,), R (3, 3)) ENU/FLU at UNIX time ``at`` (default now): the latest sample's
        position moved on with its velocity."""
        s = self.latest
        if s is None:
            return np.full(3, np.nan), np.eye(3)
        dt = min(max((time.time() if at is None else at) - s.stamp, 0.0), 0.05)
        return s.p + s.v * dt, s.R

    def _request_rate(self) -> None:
        self.link.mav.command_long_send(self.instance + 1, 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                        mavutil.mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION,
                                        1e6 / TRUTH_RATE_HZ, 0, 0, 0, 0, 0)

    def _run(self) -> None:
        asked = 0.0
        while not self._stop.is_set():
            msg = self.link.recv_match(type=["HIL_STATE_QUATERNION", "HEARTBEAT"], blocking=True, timeout=0.2)
            if msg is None:
                continue
            now = time.time()
            if msg.get_type() == "HEARTBEAT":
                if msg.get_srcComponent() == 1:
                    self.mode = mavutil.mode_string_v10(msg)
                    self.armed = bool(msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                continue
            self.messages += 1
            if now - asked > 5.0 and self.messages < 10 * TRUTH_RATE_HZ:  # until the rate has taken
                asked = now
                self._request_rate()
            p = enu_of(self.origin, msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3)
            v = ned_to_enu(np.array([msg.vx, msg.vy, msg.vz], float) * 1e-2)
            R = rotation_ned_frd_to_enu_flu(rotation_from_wxyz(np.asarray(msg.attitude_quaternion, float)))
            self.latest = TruthSample(p, v, R, now)
            if self.mocap_home is not None:
                self._mocap(self.latest)
            if self._log is not None:
                q = quaternion_wxyz(R)
                self._log.write(",".join(f"{x:.5f}" for x in (now, *p, *v, *q)) + f",{self.mode},{int(self.armed)}\n")

    def _mocap(self, sample: TruthSample) -> None:
        """Queue the sample at the mocap rate; send what is :data:`MOCAP_DELAY_S` old."""
        home_geo, home_enu = self.mocap_home
        if self._origin_at is None:
            self._origin_at = sample.stamp + ORIGIN_AFTER_S
        elif self._origin_at and sample.stamp >= self._origin_at:  # once: every one resets EKF2's local frame
            lat, lon, alt = home_geo  # EKF2's global origin: the home (a mocap lab's fixed survey point)
            self.link.mav.set_gps_global_origin_send(self.instance + 1, int(round(lat * 1e7)), int(round(lon * 1e7)),
                                                     int(round(alt * 1e3)))
            self._origin_at = 0.0
        if sample.stamp >= self._next_mocap:
            self._next_mocap = max(self._next_mocap + 1.0 / MOCAP_RATE_HZ, sample.stamp)
            self._mocap_queue.append((sample.stamp + MOCAP_DELAY_S, sample))
        while self._mocap_queue and self._mocap_queue[0][0] <= sample.stamp:
            _, s = self._mocap_queue.popleft()
            n, e, d = (float(x) for x in enu_to_ned(s.p - home_enu + self._rng.normal(0.0, MOCAP_NOISE_M, 3)))
            q = quaternion_wxyz(rotation_enu_flu_to_ned_frd(s.R))
            pose = pose_covariance(np.full(3, MOCAP_NOISE_M ** 2), np.full(3, MOCAP_ATTITUDE_NOISE_RAD ** 2))
            nan = float("nan")
            # time_usec in UNIX µs: without a timesync on this link PX4 stamps it on receipt,
            # and EKF2_EV_DELAY (= MOCAP_DELAY_S) shifts it back
            self.link.mav.odometry_send(int(s.stamp * 1e6), mavutil.mavlink.MAV_FRAME_LOCAL_NED,
                                        mavutil.mavlink.MAV_FRAME_BODY_FRD, n, e, d, [float(x) for x in q],
                                        nan, nan, nan, nan, nan, nan, [float(x) for x in pose], [nan] + [0.0] * 20, 0,
                                        mavutil.mavlink.MAV_ESTIMATOR_TYPE_VISION, 100)


class SIHVehicle:
    """One PX4 SITL instance with SIH and its ground-truth tap; ``start()``, ``stop()``.

    ``quad``-like attributes for the sensor renderers (``p``, ``R``, ``v``: the ground truth
    now) and ``fault(kind)`` make it a drop-in for the emulator in :mod:`sitl.vehicle.fleet`."""

    def __init__(self, instance: int, home: tuple[float, float, float], origin: tuple[float, float, float],
                 params: dict[str, float] | None = None, log_dir: str | None = None,
                 log_path: str | None = None, faults: tuple = (), position_source: str = "gps",
                 seed: int = 0) -> None:
        if position_source not in POSITION_SOURCES:
            raise ValueError(f"position_source must be one of {', '.join(POSITION_SOURCES)}, got {position_source!r}")
        self.instance, self.home, self.origin = instance, home, origin
        self.position_source, self.seed = position_source, seed
        self.params = {**(MOCAP_PARAMS if position_source == "mocap" else {}), **(params or {})}
        self.log_dir, self.log_path, self.faults = log_dir, log_path, faults
        self.process: subprocess.Popen | None = None
        self.tap: GroundTruthTap | None = None
        self._work: tempfile.TemporaryDirectory | None = None
        self._out = None

    @property
    def quad(self) -> "SIHVehicle":
        return self

    @property
    def p(self) -> np.ndarray:
        return self.tap.pose()[0]

    @property
    def R(self) -> np.ndarray:
        return self.tap.pose()[1]

    @property
    def v(self) -> np.ndarray:
        s = self.tap.latest
        return np.zeros(3) if s is None else s.v.copy()

    def fault(self, kind: str) -> float | None:
        from sitl.faults import active_fault

        return active_fault(self.faults, kind)

    def start(self) -> "SIHVehicle":
        build = find_px4()
        self._work = tempfile.TemporaryDirectory(prefix=f"logicflight-px4-{self.instance}-")
        env = {k: v for k, v in os.environ.items() if not k.startswith("PX4_")}
        env.update(PX4_SIM_MODEL="sihsim_quadx", PX4_SIMULATOR="sihsim",
                   PX4_HOME_LAT=repr(self.home[0]), PX4_HOME_LON=repr(self.home[1]), PX4_HOME_ALT=repr(self.home[2]),
                   PX4_PARAM_SDLOG_MODE="-1")  # no ULog files
        for name, value in self.params.items():
            env[f"PX4_PARAM_{name}"] = repr(value)
        out = subprocess.DEVNULL
        if self.log_dir is not None:
            Path(self.log_dir).mkdir(parents=True, exist_ok=True)
            out = self._out = open(Path(self.log_dir) / f"px4-{self.instance}.log", "w")
        mocap = (self.home, enu_of(self.origin, *self.home)) if self.position_source == "mocap" else None
        self.tap = GroundTruthTap(self.instance, self.origin, self.log_path, mocap, self.seed).start()
        self.process = subprocess.Popen([str(build / "bin" / "px4"), "-d", "-i", str(self.instance), "-w",
                                         self._work.name, str(build / "etc")], stdin=subprocess.DEVNULL,
                                        stdout=out, stderr=subprocess.STDOUT, env=env, preexec_fn=_die_with_parent)
        if not self.tap.wait(STARTUP_TIMEOUT_S):
            code = self.process.poll()
            self.stop()
            raise RuntimeError(f"PX4 instance {self.instance} ({build}) sent no ground truth within "
                               f"{STARTUP_TIMEOUT_S:g} s" + ("" if code is None else f" (it exited with {code})")
                               + (f"; see {self.log_dir}/px4-{self.instance}.log" if self.log_dir else ""))
        return self

    def stop(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(10)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(5)
        if self.tap is not None:
            self.tap.stop()
        if self._out is not None:
            self._out.close()
        if self._work is not None:
            self._work.cleanup()


def _die_with_parent() -> None:
    """In the PX4 child before exec: SIGTERM when the process that started it dies (Linux)."""
    import ctypes

    PR_SET_PDEATHSIG = 1
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)

