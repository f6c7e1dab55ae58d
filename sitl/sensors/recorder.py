"""Record a rendered flight as a EuRoC (ASL) dataset with ground truth, for profiling.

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
from onboard.vehicle.frames import R_BODY_CAM
from sitl.sensors.camera import DownwardCamera, attitude_from_acceleration, camera_pose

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


def record_rendered_flight(folder: str | Path, frames: int = 240, rate_hz: float = 20.0, seed: int = 0,
                           renderer: DownwardCamera | None = None, t0_s: float = 1.0e9) -> Path:
    """Render :func:`survey_flight` and write it in EuRoC layout; returns the folder."""
    folder = Path(folder)
    renderer = renderer or DownwardCamera(seed=seed)
    t, p, v, R = survey_flight(frames, rate_hz, seed=seed)
    cam_dir = folder / "mav0" / "cam0"
    (cam_dir / "data").mkdir(parents=True, exist_ok=True)
    gt_dir = folder / "mav0" / "state_groundtruth_estimate0"
    gt_dir.mkdir(parents=True, exist_ok=True)
    rng_dir = folder / "mav0" / "range0"
    rng_dir.mkdir(parents=True, exist_ok=True)
    T_BS = np.eye(4)
    T_BS[:3, :3] = R_BODY_CAM
    c = renderer.camera
    (cam_dir / "sensor.yaml").write_text(SENSOR_YAML.format(
        tbs=", ".join(f"{x:.12g}" for x in T_BS.ravel()), rate=rate_hz, w=c.width, h=c.height,
        fx=c.fx, fy=c.fy, cx=c.cx, cy=c.cy))
    noise = np.random.default_rng(seed + 1)
    cam_rows, gt_rows, range_rows = ["#timestamp [ns],filename"], [
        "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], "
        "v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], "
        "b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]"], [
        "#timestamp [ns],range [m]"]
    for i in range(frames):
        stamp = int(round((t0_s + t[i]) * 1e9))
        T_wc = camera_pose(p[i], R[i])
        cv2.imwrite(str(cam_dir / "data" / f"{stamp}.png"), renderer.render(T_wc, noise))
        cam_rows.append(f"{stamp},{stamp}.png")
        x, y, z, w = Rotation.from_matrix(R[i]).as_quat()
        gt_rows.append(",".join([str(stamp)] + [f"{q:.9f}" for q in (*p[i], w, x, y, z, *v[i])] + ["0"] * 6))
        range_rows.append(f"{stamp},{renderer.range_to_ground(T_wc):.6f}")
    (cam_dir / "data.csv").write_text("\n".join(cam_rows) + "\n")
    (gt_dir / "data.csv").write_text("\n".join(gt_rows) + "\n")
    (rng_dir / "data.csv").write_text("\n".join(range_rows) + "\n")
    return folder


RENDERED_FLIGHTS = 5
RENDERED_FRAMES = 240


def rendered_datasets(folder: str | Path, flights: int = RENDERED_FLIGHTS, frames: int = RENDERED_FRAMES) -> list[Path]:
    """The built-in rendered profiling set: ``flights`` seeded survey flights of ``frames``
    frames (20 Hz, 640×480) in EuRoC layout under ``folder``, recorded once and reused."""
    paths = []
    for seed in range(flights):
        path = Path(folder) / f"flight{seed}-{frames}"
        if not (path / "mav0" / "cam0" / "data.csv").is_file():
            record_rendered_flight(path, frames=frames, seed=seed)
        paths.append(path)
    return paths
