"""Where the real recorded test data lives: $LOGICFLIGHT_DATA, else ../shared/data beside the
project, else beside the checkout this one was cloned from (a fresh clone for CI)."""

from pathlib import Path

import pytest

from profiling.datasets.base import default_data_dir


DATA = default_data_dir()
TUM = "tum_rgbd_freiburg1_rpy_rgb000-049"
KITTI = "kitti_odometry_01_000000-000050"
EUROC = "euroc_V1_01_easy_frames000-029"
ULOG = "px4_ulog_pyulog_sample_log_small/sample_log_small.ulg"


def data(name: str) -> Path:
    """The path of a real sample, or skip with a message saying where it was looked for."""
    if not DATA.is_dir():
        pytest.skip(f"real test data not found: {DATA} is missing (set LOGICFLIGHT_DATA to its folder)")
    path = DATA / name
    if not path.exists():
        pytest.skip(f"real test data not found: {path} is missing")
    return path
