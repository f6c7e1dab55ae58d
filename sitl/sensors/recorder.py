"""Record camera frames as a EuRoC (ASL) dataset with ground truth, for profiling and replay.

:class:`FrameRecorder` writes frames as they come (a SITL flight's camera, ``logicflight sitl
--record-camera``); :func:`record_rendered_flight` renders a survey flight with it.
:func:`record_lidar_flight` simulates the SITL drone's LiDAR in KITTI layout on a
:func:`workspace_flight`, through the missions' workspace at their speeds.

Layout written (readable by ``profiling.datasets.read_euroc``)::

    mav0/cam0/data/<ns>.png, mav0/cam0/data.csv, mav0/cam0/sensor.yaml (T_BS = the mount)
    mav0/state_groundtruth_estimate0/data.csv   EuRoC CSV: t[ns], p (3), q (w, x, y, z), v (3), 0 biases
    mav0/range0/data.csv                        t[ns], range [m] along the optical axis

The body frame is FLU in the ENU world; images are the downward camera of
:mod:`sitl.sensors.camera`.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from groundstation.trajectory import Trajectory
from onboard.estimation.base import Camera
from onboard.vehicle.frames import R_BODY_CAM, body_pose
from sitl.sensors.camera import DownwardCamera, attitude_from_acceleration, camera_pose
from sitl.sensors.lidar import SimulatedLidar, arena_boxes, drone_lidar

SENSOR_YAML = """%YAML:1.0
sensor_type: camera
comment: logicflight rendered downward camera
T_BS:
  cols: 4
  rows: 4
  data: [{tbs}]
rate_hz: {rate}
resolution: [{w}, {h}]
camera_model: pinhole
intrinsics: [{fx}, {fy}, {cx}, {cy}]
distortion_model: radial-tangential
distortion_coefficients: [0.0, 0.0, 0.0, 0.0]
"""


def survey_flight(frames: int = 240, rate_hz: float = 20.0, altitude_m: float = 1.5, seed: int = 0):
    """A lawn-mower-like survey at ``altitude_m`` with gentle altitude changes and a slow yaw.

    Returns (t (F,), p (F, 3), v (F, 3), R_world_body (F, 3, 3)).
    """
    rng = np.random.default_rng(seed)
    duration = frames / rate_hz
    k = int(np.ceil(duration / 1.0)) + 1
    wp = np.zeros((k, 3))
    wp[:, 0] = np.cumsum(np.r_[0.0, rng.uniform(0.15, 0.45, k - 1)]) - 1.0
    wp[:, 1] = 0.6 * np.sin(np.arange(k) * 0.7) + rng.uniform(-0.1, 0.1, k)
    wp[:, 2] = altitude_m + 0.25 * np.sin(np.arange(k) * 0.45)
    traj = Trajectory(wp, 1.0, "free-velocity", v0=np.zeros(3))
    t = np.arange(frames) / rate_hz
    p, v, a = traj.sample(t)
    yaw = 0.3 * np.sin(2 * np.pi * t / duration)
    R = np.array([attitude_from_acceleration(a[i], yaw[i]) for i in range(frames)])
    return t, p, v, R


MAP0_WORKSPACE = (np.array([-2.0, -2.0, 0.0]), np.array([2.0, 2.0, 2.0]))
"""The workspace of the built-in missions (map0), m ENU: where the profiling flights fly."""


def workspace_flight(frames: int, rate_hz: float, floor_m: float, seed: int = 0,
                     speed_mps: np.ndarray = np.array([0.75, 0.75, 0.75]), accelerate_s: float = 0.75,
                     workspace: tuple[np.ndarray, np.ndarray] = MAP0_WORKSPACE):
    """A flight through ``workspace`` (lo, hi; m ENU) as the missions fly it: from rest, each
    axis swinging across it (horizontally to 0.2 m inside its sides, vertically from
    ``floor_m`` to its top) at up to ``speed_mps`` per axis (m/s, seeded ×0.8–1; the missions'
    v_max), accelerating within ``accelerate_s`` (s; 1 m/s² at the defaults, their a_max),
    tilting with its acceleration, with a slow yaw.

    Returns (t (F,), p (F, 3), v (F, 3), R_world_body (F, 3, 3)), F = ``frames``.
    """
    rng = np.random.default_rng(seed)
    lo, hi = workspace
    inner_lo = np.array([lo[0] + 0.2, lo[1] + 0.2, floor_m])
    inner_hi = np.array([hi[0] - 0.2, hi[1] - 0.2, hi[2]])
    centre, amplitude = 0.5 * (inner_lo + inner_hi), 0.5 * (inner_hi - inner_lo)
    omega = np.asarray(speed_mps, float) * rng.uniform(0.8, 1.0, 3) / amplitude  # rad/s
    phase = rng.uniform(0.0, 2 * np.pi, 3)
    t = np.arange(frames) / rate_hz
    ramp = np.exp(-t / accelerate_s)
    s, ds, dds = t - accelerate_s * (1 - ramp), 1 - ramp, ramp / accelerate_s  # a warped clock that starts at rest
    theta = np.outer(s, omega) + phase
    p = centre + amplitude * np.sin(theta)
    v = amplitude * omega * np.cos(theta) * ds[:, None]
    a = amplitude * omega * (np.cos(theta) * dds[:, None] - omega * np.sin(theta) * ds[:, None] ** 2)
    yaw = 0.3 * np.sin(2 * np.pi * t / max(t[-1], 1e-9))
    R = np.array([attitude_from_acceleration(a[i], yaw[i]) for i in range(frames)])
    return t, p, v, R


LIDAR_FLOOR_M = 0.3
"""The lowest point of the simulated LiDAR flights, m (LiDAR flights have no floor)."""


GROUND_TRUTH_HEADER = (
    "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], "
    "v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], "
    "b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]")


class FrameRecorder:
    """Writes downward-camera frames with the body's true state in EuRoC layout, frame by
    frame: every row is on disk (flushed) once ``add`` returns, so a crash loses nothing
    but the frame in flight. ``close()`` when done.

    Args:
        folder: the dataset folder (``mav0/`` is made under it).
        camera: the camera the images come from (intrinsics for ``sensor.yaml``).
        rate_hz: the nominal frame rate (for ``sensor.yaml``).
    """

    def __init__(self, folder: str | Path, camera, rate_hz: float = 20.0) -> None:
        self.folder = Path(folder)
        mav0 = self.folder / "mav0"
        self._images = mav0 / "cam0" / "data"
        self._images.mkdir(parents=True, exist_ok=True)
        for sub in ("state_groundtruth_estimate0", "range0"):
            (mav0 / sub).mkdir(parents=True, exist_ok=True)
        T_BS = np.eye(4)
        T_BS[:3, :3] = R_BODY_CAM
        (mav0 / "cam0" / "sensor.yaml").write_text(SENSOR_YAML.format(
            tbs=", ".join(f"{x:.12g}" for x in T_BS.ravel()), rate=rate_hz, w=camera.width, h=camera.height,
            fx=camera.fx, fy=camera.fy, cx=camera.cx, cy=camera.cy))
        self._cam = open(mav0 / "cam0" / "data.csv", "w")
        self._gt = open(mav0 / "state_groundtruth_estimate0" / "data.csv", "w")
        self._range = open(mav0 / "range0" / "data.csv", "w")
        self._write(self._cam, "#timestamp [ns],filename")
        self._write(self._gt, GROUND_TRUTH_HEADER)
        self._write(self._range, "#timestamp [ns],range [m]")
        self.frames = 0

    @staticmethod
    def _write(f, line: str) -> None:
        f.write(line + "\n")
        f.flush()

    def add(self, t_s: float, image: np.ndarray, range_m: float | None, p: np.ndarray, v: np.ndarray,
            R_world_body: np.ndarray) -> None:
        """One frame: time t_s (s, the dataset's clock), the (H, W) uint8 image, the range along
        the optical axis (m, or None), the body's position p and velocity v (m, m/s, world)
        and attitude R (3×3 body FLU → world)."""
        stamp = int(round(t_s * 1e9))
        cv2.imwrite(str(self._images / f"{stamp}.png"), image, [cv2.IMWRITE_PNG_COMPRESSION, 1])
        self._write(self._cam, f"{stamp},{stamp}.png")
        x, y, z, w = Rotation.from_matrix(R_world_body).as_quat()
        self._write(self._gt, ",".join([str(stamp)] + [f"{q:.9f}" for q in (*p, w, x, y, z, *v)] + ["0"] * 6))
        if range_m is not None and np.isfinite(range_m):
            self._write(self._range, f"{stamp},{range_m:.6f}")
        self.frames += 1

    def close(self) -> None:
        for f in (self._cam, self._gt, self._range):
            f.close()


def record_rendered_flight(folder: str | Path, frames: int = 240, rate_hz: float = 20.0, seed: int = 0,
                           renderer: DownwardCamera | None = None, t0_s: float = 1.0e9) -> Path:
    """Render :func:`survey_flight` and write it in EuRoC layout; returns the folder."""
    renderer = renderer or DownwardCamera(seed=seed)
    t, p, v, R = survey_flight(frames, rate_hz, seed=seed)
    recorder = FrameRecorder(folder, renderer.camera, rate_hz)
    noise = np.random.default_rng(seed + 1)
    try:
        for i in range(frames):
            T_wc = camera_pose(p[i], R[i])
            recorder.add(t0_s + t[i], renderer.render(T_wc, noise), renderer.range_to_ground(T_wc), p[i], v[i], R[i])
    finally:
        recorder.close()
    return Path(folder)


def record_lidar_flight(folder: str | Path, scans: int = 80, rate_hz: float = 10.0, seed: int = 0,
                        lidar: SimulatedLidar | None = None) -> Path:
    """Simulate :func:`workspace_flight` (from :data:`LIDAR_FLOOR_M` up) with the SITL drone's
    LiDAR in its arena (:func:`sitl.sensors.lidar.drone_lidar`, :func:`arena_boxes`) and write it in KITTI
    layout: ``velodyne/%06d.bin`` (float32 x, y, z, 0), ``poses.txt`` (T_world_lidar, 3×4
    rows), ``times.txt`` (s) and ``calib.txt`` (Tr = identity: the LiDAR frame is the pose
    frame; P0 a placeholder). Returns the folder."""
    folder = Path(folder)
    lidar = lidar or drone_lidar(arena_boxes(*MAP0_WORKSPACE))
    t, p, _, R = workspace_flight(scans, rate_hz, LIDAR_FLOOR_M, seed=seed)
    (folder / "velodyne").mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed + 1)
    poses = []
    for i in range(len(t)):
        T = body_pose(p[i], R[i])
        points = lidar.scan(T, rng)
        np.column_stack([points, np.zeros(len(points))]).astype(np.float32).tofile(folder / "velodyne" / f"{i:06d}.bin")
        poses.append(" ".join(f"{x:.9f}" for x in T[:3].ravel()))
    (folder / "poses.txt").write_text("\n".join(poses) + "\n")
    (folder / "times.txt").write_text("\n".join(f"{x:.6f}" for x in t) + "\n")
    identity = " ".join(f"{x:g}" for x in np.eye(4)[:3].ravel())
    (folder / "calib.txt").write_text(f"P0: 1 0 0 0 0 1 0 0 0 0 1 0\nTr: {identity}\n")
    return folder


RENDERED_FLIGHTS = 5
RENDERED_FRAMES = 240
RENDERED_SCANS = 80
RENDERED_LIDAR_FLIGHTS = 10


def rendered_datasets(folder: str | Path, flights: int = RENDERED_FLIGHTS, frames: int = RENDERED_FRAMES,
                      camera: Camera | None = None) -> list[Path]:
    """The built-in rendered profiling set: ``flights`` seeded survey flights of ``frames``
    frames (20 Hz; 640×480, or ``camera``'s intrinsics) in EuRoC layout under ``folder``,
    recorded once and reused."""
    paths = []
    for seed in range(flights):
        size = "" if camera is None else f"-{camera.width}x{camera.height}"
        path = Path(folder) / f"flight{seed}-{frames}{size}"
        if not (path / "mav0" / "cam0" / "data.csv").is_file():
            renderer = None if camera is None else DownwardCamera(camera=camera, seed=seed)
            record_rendered_flight(path, frames=frames, seed=seed, renderer=renderer)
        paths.append(path)
    return paths


def rendered_lidar_datasets(folder: str | Path, flights: int = RENDERED_LIDAR_FLIGHTS,
                            scans: int = RENDERED_SCANS) -> list[Path]:
    """The built-in simulated LiDAR profiling set: ``flights`` seeded workspace flights of
    ``scans`` sweeps (10 Hz) in KITTI layout under ``folder``, recorded once and reused."""
    paths = []
    for seed in range(flights):
        path = Path(folder) / f"lidar-workspace{seed}-{scans}"
        if not (path / "times.txt").is_file():
            record_lidar_flight(path, scans=scans, seed=seed)
        paths.append(path)
    return paths
