"""What every dataset reader yields: time-stamped sensor frames and ground-truth poses.

Poses are 4×4 ``T_world_sensor`` in metres, the world being the dataset's own (mocap,
Vicon, GPS/INS) frame; times are seconds. ``Trajectory3D.at`` interpolates (linear in
position, SLERP in rotation), because ground truth is rarely sampled at the frames' times.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Iterator

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from onboard.estimation.base import Camera, SensorFrame


def shared_dir(name: str) -> Path:
    """A folder of the project's shared material (``data``, ``px4-sitl``): ``../shared/<name>``
    beside the checkout, else beside the checkout this one was cloned from (a fresh clone
    for CI); the first of those paths if neither exists."""
    import subprocess

    root = Path(__file__).resolve().parents[2]
    here = root.parent / "shared" / name
    if here.exists():
        return here
    try:
        origin = subprocess.run(["git", "-C", str(root), "remote", "get-url", "origin"], capture_output=True,
                                text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        origin = ""
    if origin and Path(origin).is_dir():
        return Path(origin).resolve().parent / "shared" / name
    return here


def default_data_dir() -> Path:
    """The project's real sample data: $LOGICFLIGHT_DATA, else :func:`shared_dir` ``("data")``."""
    import os

    if "LOGICFLIGHT_DATA" in os.environ:
        return Path(os.environ["LOGICFLIGHT_DATA"])
    return shared_dir("data")


class DatasetError(ValueError):
    """A dataset that cannot be read; the message names the file and what was wrong."""


@dataclass
class Trajectory3D:
    """Poses T (N, 4, 4) at increasing times t_s (N,)."""

    t_s: np.ndarray
    T: np.ndarray

    def __post_init__(self) -> None:
        if len(self.t_s) != len(self.T) or len(self.t_s) == 0:
            raise DatasetError("a trajectory needs one pose per time and at least one pose")
        order = np.argsort(self.t_s, kind="stable")
        self.t_s, self.T = np.asarray(self.t_s, float)[order], np.asarray(self.T, float)[order]

    @classmethod
    def from_tum_rows(cls, rows: np.ndarray) -> "Trajectory3D":
        """Rows ``t tx ty tz qx qy qz qw`` (TUM format)."""
        T = np.tile(np.eye(4), (len(rows), 1, 1))
        T[:, :3, :3] = Rotation.from_quat(rows[:, 4:8]).as_matrix()  # scipy: x, y, z, w
        T[:, :3, 3] = rows[:, 1:4]
        return cls(rows[:, 0], T)

    @property
    def positions(self) -> np.ndarray:
        return self.T[:, :3, 3]

    def quaternions_wxyz(self) -> np.ndarray:
        xyzw = Rotation.from_matrix(self.T[:, :3, :3]).as_quat()
        return xyzw[:, [3, 0, 1, 2]]

    def covers(self, t: float, tolerance_s: float = 0.0) -> bool:
        return self.t_s[0] - tolerance_s <= t <= self.t_s[-1] + tolerance_s

    def at(self, t: np.ndarray) -> np.ndarray:
        """Interpolated poses (M, 4, 4) at times t (M,) within the trajectory's span."""
        t = np.atleast_1d(np.asarray(t, float))
        if len(self.t_s) == 1:
            return np.repeat(self.T, len(t), axis=0)
        tc = np.clip(t, self.t_s[0], self.t_s[-1])
        out = np.tile(np.eye(4), (len(t), 1, 1))
        for axis in range(3):
            out[:, axis, 3] = np.interp(tc, self.t_s, self.T[:, axis, 3])
        out[:, :3, :3] = Slerp(self.t_s, Rotation.from_matrix(self.T[:, :3, :3]))(tc).as_matrix()
        return out

    def transformed(self, left: np.ndarray | None = None, right: np.ndarray | None = None) -> "Trajectory3D":
        """left · T · right for every pose (change of world frame / of sensor)."""
        T = self.T
        if left is not None:
            T = left @ T
        if right is not None:
            T = T @ right
        return Trajectory3D(self.t_s.copy(), T)


@dataclass
class Dataset:
    """A recorded sequence: frames loaded lazily, ground truth of the sensor that estimates.

    Attributes:
        kind: "euroc", "tum", "kitti".
        timestamps: (F,) frame times, s.
        ground_truth: poses of the estimating sensor (camera; LiDAR for ``sensor="lidar"``).
        depth_source: the VO depth source the data supports best.
        notes: what the reader had to assume (shown in reports).
    """

    name: str
    kind: str
    path: Path
    timestamps: np.ndarray
    ground_truth: Trajectory3D
    load: Callable[[int], SensorFrame]
    camera: Camera | None = None
    right_camera: Camera | None = None
    depth_source: str = "mono"
    sensor: str = "camera"
    notes: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.timestamps)

    def frames(self, limit: int | None = None) -> Iterator[SensorFrame]:
        for i in range(len(self) if limit is None else min(limit, len(self))):
            yield self.load(i)

    def window(self, t_from_s: float, t_to_s: float, name: str | None = None) -> "Dataset":
        """The frames with ``t_from_s`` ≤ t ≤ ``t_to_s`` (s, the dataset's clock; frames within
        1 µs of an end count, their times being whole nanoseconds) as a dataset of their own
        (same ground truth, camera and notes; ``name`` or this one's).

        Raises:
            DatasetError: no frame lies in the window.
        """
        keep = np.flatnonzero((self.timestamps >= t_from_s - 1e-6) & (self.timestamps <= t_to_s + 1e-6))
        if len(keep) == 0:
            raise DatasetError(f"{self.path}: no frame between t = {t_from_s:.3f} and {t_to_s:.3f} s "
                               f"(its frames span {self.timestamps[0]:.3f}–{self.timestamps[-1]:.3f} s)")
        load = self.load
        return replace(self, name=name or self.name, timestamps=self.timestamps[keep],
                       load=lambda i: load(int(keep[i])), notes=list(self.notes))


def read_image(path: Path, flags: int) -> np.ndarray:
    import cv2

    image = cv2.imread(str(path), flags)
    if image is None:
        raise DatasetError(f"{path}: missing or not an image")
    return image


def read_rows(path: Path, columns: int, delimiter: str | None = None) -> np.ndarray:
    """Numeric rows of a text file (comments '#' skipped); errors name the file."""
    if not path.is_file():
        raise DatasetError(f"{path}: no such file")
    try:
        rows = np.loadtxt(path, comments="#", delimiter=delimiter, ndmin=2)
    except ValueError as exc:
        raise DatasetError(f"{path}: not a numeric table ({exc})") from None
    if rows.shape[1] < columns:
        raise DatasetError(f"{path}: expected {columns} columns, found {rows.shape[1]}")
    return rows
