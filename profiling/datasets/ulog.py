"""PX4 ULog via pyulog: the estimator's trajectory and, in SITL logs, the ground truth.

Estimator: ``vehicle_local_position`` (x, y, z) with ``vehicle_attitude`` (q = w, x, y, z);
ground truth (PX4 SITL): ``vehicle_local_position_groundtruth`` with
``vehicle_attitude_groundtruth``; visual odometry fed to PX4: ``vehicle_visual_odometry``.
Frames as logged: local NED (x north, y east, z down) and FRD body; times in seconds from
the log's microseconds. A ULog has no camera frames, so it profiles nothing by itself; it
gives the autopilot's side of a flight.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from profiling.datasets.base import DatasetError, Trajectory3D


@dataclass
class ULogTrajectories:
    """What a ULog gives: trajectories by role (None where the topic is absent)."""

    path: Path
    estimate: Trajectory3D | None
    ground_truth: Trajectory3D | None
    visual_odometry: Trajectory3D | None
    topics: list[str]


def _topic(ulog, name: str):
    for d in ulog.data_list:
        if d.name == name and d.multi_id == 0:
            return d.data
    return None


def _trajectory(ulog, position: str, attitude: str) -> Trajectory3D | None:
    pos = _topic(ulog, position)
    if pos is None or len(pos["timestamp"]) == 0:
        return None
    t = pos["timestamp"] * 1e-6
    T = np.tile(np.eye(4), (len(t), 1, 1))
    T[:, 0, 3], T[:, 1, 3], T[:, 2, 3] = pos["x"], pos["y"], pos["z"]
    att = _topic(ulog, attitude)
    if att is not None and len(att["timestamp"]):
        q = np.column_stack([att[f"q[{i}]"] for i in (1, 2, 3, 0)])  # → x, y, z, w
        ok = np.linalg.norm(q, axis=1) > 0.5
        if ok.sum() >= 2:
            rot = Trajectory3D(att["timestamp"][ok] * 1e-6,
                               np.tile(np.eye(4), (int(ok.sum()), 1, 1)))
            rot.T[:, :3, :3] = Rotation.from_quat(q[ok]).as_matrix()
            T[:, :3, :3] = rot.at(t)[:, :3, :3]
    return Trajectory3D(t, T)


def read_ulog(path: str | Path) -> ULogTrajectories:
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: no such ULog file")
    try:
        from pyulog import ULog

        ulog = ULog(str(path))
    except Exception as exc:  # pyulog raises bare Exceptions on malformed files
        raise DatasetError(f"{path}: not a readable ULog ({exc})") from None
    topics = sorted({d.name for d in ulog.data_list})
    vo = _topic(ulog, "vehicle_visual_odometry")
    vo_traj = None
    if vo is not None and "position[0]" in vo:
        t = vo["timestamp"] * 1e-6
        T = np.tile(np.eye(4), (len(t), 1, 1))
        for i in range(3):
            T[:, i, 3] = vo[f"position[{i}]"]
        vo_traj = Trajectory3D(t, T)
    return ULogTrajectories(path=path,
                            estimate=_trajectory(ulog, "vehicle_local_position", "vehicle_attitude"),
                            ground_truth=_trajectory(ulog, "vehicle_local_position_groundtruth",
                                                     "vehicle_attitude_groundtruth"),
                            visual_odometry=vo_traj, topics=topics)
