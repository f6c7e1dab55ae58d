"""Record camera frames as a EuRoC (ASL) dataset with ground truth, for profiling and replay.

:class:`FrameRecorder` writes frames as they come (a SITL flight's camera, ``logicflight sitl
--record-camera``); :func:`record_rendered_flight` renders a survey flight with it.
:func:`record_lidar_flight` simulates the SITL drone's LiDAR on a survey flight in KITTI layout.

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


def record_lidar_flight(folder: str | Path, scans: int = 120, rate_hz: float = 10.0, seed: int = 0,
                        lidar: SimulatedLidar | None = None) -> Path:
    """Simulate :func:`survey_flight` (1 m up, centred in map0's workspace) with the SITL
    drone's LiDAR in its arena (:func:`sitl.sensors.lidar.drone_lidar`, :func:`arena_boxes`)
    and write it in KITTI layout: ``velodyne/%06d.bin`` (float32 x, y, z, 0), ``poses.txt``
    (T_world_lidar, 3×4 rows), ``times.txt`` (s) and ``calib.txt`` (Tr = identity: the
    LiDAR frame is the pose frame; P0 a placeholder). Returns the folder."""
    folder = Path(folder)
    lidar = lidar or drone_lidar(arena_boxes(np.array([-2.0, -2.0, 0.0]), np.array([2.0, 2.0, 2.0])))
    t, p, _, R = survey_flight(scans * 2, 2 * rate_hz, altitude_m=1.0, seed=seed)
    t, p, R = t[::2], p[::2].copy(), R[::2]
    p[:, 0] -= 0.5 * (p[:, 0].min() + p[:, 0].max())  # centred in x, as it is in y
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
RENDERED_SCANS = 120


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


def rendered_lidar_datasets(folder: str | Path, flights: int = RENDERED_FLIGHTS, scans: int = RENDERED_SCANS) -> list[Path]:
    """The built-in simulated LiDAR profiling set: ``flights`` seeded survey flights of
    ``scans`` sweeps (10 Hz) in KITTI layout under ``folder``, recorded once and reused."""
    paths = []
    for seed in range(flights):
        path = Path(folder) / f"lidar{seed}-{scans}"
        if not (path / "times.txt").is_file():
            record_lidar_flight(path, scans=scans, seed=seed)
        paths.append(path)
    return paths
