"""Dataset readers: EuRoC (ASL, also our own SITL recordings), TUM RGB-D, KITTI odometry, PX4 ULog.

``open_dataset(path)`` tells the layout from the folder: ``mav0/`` → EuRoC, ``rgb.txt`` →
TUM, ``poses.txt`` with ``image_0/`` or ``velodyne/`` → KITTI.
"""

from __future__ import annotations

from pathlib import Path

from profiling.datasets.base import Dataset, DatasetError, Trajectory3D
from profiling.datasets.euroc import read_euroc
from profiling.datasets.kitti import read_kitti
from profiling.datasets.tum import read_tum
from profiling.datasets.ulog import ULogTrajectories, read_ulog

__all__ = ["Dataset", "DatasetError", "Trajectory3D", "ULogTrajectories", "open_dataset", "read_euroc",
           "read_kitti", "read_tum", "read_ulog"]


def open_dataset(path: str | Path, sensor: str = "camera") -> Dataset:
    """The dataset at ``path`` (``sensor="lidar"`` for KITTI scans)."""
    path = Path(path)
    if not path.exists():
        raise DatasetError(f"{path}: no such dataset folder")
    if path.is_file():
        raise DatasetError(f"{path}: a dataset is a folder (a .ulg log has no frames; use read_ulog)")
    if (path / "mav0").is_dir():
        return read_euroc(path)
    if (path / "rgb.txt").is_file():
        return read_tum(path)
    if (path / "poses.txt").is_file():
        return read_kitti(path, sensor=sensor)
    raise DatasetError(f"{path}: not a EuRoC (mav0/), TUM (rgb.txt) or KITTI (poses.txt) folder")
