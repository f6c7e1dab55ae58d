"""KITTI odometry (``image_0/``, ``velodyne/``, ``calib.txt``, ``poses.txt``, ``times.txt``).

``poses.txt``: 3×4 [R|t] of cam0 in cam0 of frame 0 (x right, y down, z forward), m.
``calib.txt``: P0 (and P1) rectified projections, ``Tr`` velodyne → cam0. LiDAR ground
truth T_velo(i) = Tr⁻¹ · T_cam(i) · Tr. Without ``times.txt`` the frames are assumed 0.1 s
apart (noted). Scans: float32 (x, y, z, reflectance) in the LiDAR frame (x fwd, z up).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from onboard.estimation.base import Camera, SensorFrame
from profiling.datasets.base import Dataset, DatasetError, Trajectory3D, read_image, read_rows


def read_calib(path: Path) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise DatasetError(f"{path}: no such file")
    out = {}
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if ":" not in line:
            continue
        key, values = line.split(":", 1)
        try:
            out[key.strip()] = np.array(values.split(), dtype=float).reshape(3, 4)
        except ValueError:
            raise DatasetError(f"{path}:{n}: {key.strip()} must hold 12 numbers") from None
    if "P0" not in out:
        raise DatasetError(f"{path}: no P0 projection matrix")
    return out


def _homogeneous(M: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3] = M
    return T


def read_kitti(folder: str | Path, sensor: str = "camera") -> Dataset:
    """``sensor="camera"`` (image_0, monocular) or ``"lidar"`` (velodyne scans)."""
    folder = Path(folder)
    if sensor not in ("camera", "lidar"):
        raise DatasetError(f"sensor must be 'camera' or 'lidar', got {sensor!r}")
    calib = read_calib(folder / "calib.txt")
    poses = read_rows(folder / "poses.txt", 12)
    T_cam = np.array([_homogeneous(r[:12].reshape(3, 4)) for r in poses])
    notes = []
    if (folder / "times.txt").is_file():
        times = read_rows(folder / "times.txt", 1)[:, 0]
    else:
        times = 0.1 * np.arange(len(T_cam))
        notes.append("no times.txt: frames assumed 0.1 s apart")
    P0 = calib["P0"]
    camera = Camera(P0[0, 0], P0[1, 1], P0[0, 2], P0[1, 2], 0, 0)
    if sensor == "camera":
        files = sorted((folder / "image_0").glob("*.png"))
        gt = Trajectory3D(times[:len(T_cam)], T_cam)
        source = "mono"
    else:
        if "Tr" not in calib:
            raise DatasetError(f"{folder / 'calib.txt'}: no Tr (velodyne → cam0) for LiDAR ground truth")
        Tr = _homogeneous(calib["Tr"])
        files = sorted((folder / "velodyne").glob("*.bin"))
        gt = Trajectory3D(times[:len(T_cam)], np.linalg.inv(Tr) @ T_cam @ Tr)
        source = "lidar"
    files = [f for f in files if int(f.stem) < len(T_cam)]
    if not files:
        raise DatasetError(f"{folder}: no {'image_0/*.png' if sensor == 'camera' else 'velodyne/*.bin'} with a pose")
    frame_times = np.array([times[int(f.stem)] for f in files])

    def load(i: int) -> SensorFrame:
        f = files[i]
        if sensor == "camera":
            image = read_image(f, cv2.IMREAD_GRAYSCALE)
            cam = Camera(camera.fx, camera.fy, camera.cx, camera.cy, image.shape[1], image.shape[0])
            return SensorFrame(t_s=frame_times[i], image=image, camera=cam)
        raw = np.fromfile(f, dtype=np.float32)
        if raw.size % 4:
            raise DatasetError(f"{f}: not a KITTI scan (float32 × 4 per point)")
        return SensorFrame(t_s=frame_times[i], points_m=raw.reshape(-1, 4)[:, :3].astype(np.float64))

    return Dataset(name=folder.name, kind="kitti", path=folder, timestamps=frame_times, ground_truth=gt,
                   load=load, camera=camera if sensor == "camera" else None, depth_source=source,
                   sensor=sensor, notes=notes)
