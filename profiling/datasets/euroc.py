"""EuRoC MAV in the ASL layout (``mav0/cam0``, ``cam1``, ``state_groundtruth_estimate0``).

Timestamps are integer nanoseconds. Cameras from ``sensor.yaml`` (pinhole, radial-
tangential; ``T_BS`` = camera → body). Ground truth: the body pose from
``state_groundtruth_estimate0/data.csv`` (EuRoC CSV), or else a TUM-format
``groundtruth*.txt`` beside ``mav0`` — turned into the camera's pose with T_BS. Our own
recordings add ``mav0/range0/data.csv`` (``timestamp [ns], range [m]``, a rangefinder
along cam0's optical axis), so rendered SITL flights read back through this reader.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import yaml

from onboard.estimation.base import Camera, SensorFrame
from profiling.datasets.base import Dataset, DatasetError, Trajectory3D, read_image, read_rows


def read_sensor_yaml(path: Path) -> dict:
    """An ASL sensor.yaml (OpenCV's ``%YAML:1.0`` header dropped)."""
    if not path.is_file():
        raise DatasetError(f"{path}: no such file")
    text = "\n".join(line for line in path.read_text().splitlines() if not line.startswith("%YAML"))
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise DatasetError(f"{path}: not YAML ({exc})") from None
    if not isinstance(data, dict):
        raise DatasetError(f"{path}: expected a mapping")
    return data


def _camera(path: Path) -> tuple[Camera, np.ndarray]:
    data = read_sensor_yaml(path)
    try:
        fx, fy, cx, cy = (float(v) for v in data["intrinsics"])
        width, height = (int(v) for v in data["resolution"])
        dist = tuple(float(v) for v in data.get("distortion_coefficients", ()))
        T_BS = np.array(data["T_BS"]["data"], dtype=float).reshape(4, 4)
    except (KeyError, TypeError, ValueError) as exc:
        raise DatasetError(f"{path}: missing or malformed camera field ({exc})") from None
    return Camera(fx, fy, cx, cy, width, height, dist), T_BS


def _frame_list(cam_dir: Path) -> list[tuple[int, str]]:
    rows = []
    csv = cam_dir / "data.csv"
    if not csv.is_file():
        raise DatasetError(f"{csv}: no such file (an ASL camera folder has data.csv and data/)")
    for n, line in enumerate(csv.read_text().splitlines(), 1):
        if not line.strip() or line.startswith("#"):
            continue
        try:
            stamp, name = line.split(",")[:2]
            rows.append((int(stamp), name.strip()))
        except ValueError:
            raise DatasetError(f"{csv}:{n}: expected 'timestamp [ns],filename', got {line!r}") from None
    return rows


def _ground_truth(folder: Path) -> tuple[Trajectory3D, str]:
    csv = folder / "mav0" / "state_groundtruth_estimate0" / "data.csv"
    if csv.is_file():
        rows = read_rows(csv, 8, delimiter=",")
        tum = np.column_stack([rows[:, 0] * 1e-9, rows[:, 1:4], rows[:, 5:8], rows[:, 4]])  # w,x,y,z → x,y,z,w
        return Trajectory3D.from_tum_rows(tum), str(csv.relative_to(folder))
    candidates = sorted(folder.glob("groundtruth*.txt"))
    if candidates:
        return Trajectory3D.from_tum_rows(read_rows(candidates[0], 8)), candidates[0].name
    raise DatasetError(f"{folder}: no ground truth (mav0/state_groundtruth_estimate0/data.csv or groundtruth*.txt)")


def read_euroc(folder: str | Path) -> Dataset:
    folder = Path(folder)
    mav0 = folder / "mav0"
    if not mav0.is_dir():
        raise DatasetError(f"{folder}: no mav0/ folder (EuRoC ASL layout)")
    cam0, T_B_C0 = _camera(mav0 / "cam0" / "sensor.yaml")
    frames = _frame_list(mav0 / "cam0")
    right_frames: dict[int, str] = {}
    right = None
    if (mav0 / "cam1" / "sensor.yaml").is_file():
        cam1, T_B_C1 = _camera(mav0 / "cam1" / "sensor.yaml")
        right = Camera(cam1.fx, cam1.fy, cam1.cx, cam1.cy, cam1.width, cam1.height, cam1.distortion,
                       T_cam0_self=np.linalg.inv(T_B_C0) @ T_B_C1)
        right_frames = dict(_frame_list(mav0 / "cam1"))
    ranges: dict[int, float] = {}
    if (mav0 / "range0" / "data.csv").is_file():
        rows = read_rows(mav0 / "range0" / "data.csv", 2, delimiter=",")
        ranges = {int(r[0]): float(r[1]) for r in rows}
    body, gt_source = _ground_truth(folder)
    gt = body.transformed(right=T_B_C0)
    frames = [(s, n) for s, n in frames if gt.covers(s * 1e-9, 1e-3)]
    if not frames:
        raise DatasetError(f"{folder}: no cam0 frame lies within the ground truth's time span")

    def load(i: int) -> SensorFrame:
        stamp, name = frames[i]
        image = read_image(mav0 / "cam0" / "data" / name, cv2.IMREAD_GRAYSCALE)
        right_image = None
        if stamp in right_frames:
            right_image = read_image(mav0 / "cam1" / "data" / right_frames[stamp], cv2.IMREAD_GRAYSCALE)
        return SensorFrame(t_s=stamp * 1e-9, image=image, right_image=right_image, range_m=ranges.get(stamp),
                           camera=cam0, right_camera=right)

    source = "ground" if ranges else ("stereo" if right is not None else "mono")
    return Dataset(name=folder.name, kind="euroc", path=folder, timestamps=np.array([s * 1e-9 for s, _ in frames]),
                   ground_truth=gt, load=load, camera=cam0, right_camera=right, depth_source=source,
                   notes=[f"ground truth from {gt_source} (body pose × T_BS of cam0)"])
