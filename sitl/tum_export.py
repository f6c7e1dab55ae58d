"""A SITL flight's trajectories in TUM format, for evo (``evo_traj``, ``evo_ape``, ``evo_rpe``).

Per drone ``<id>``, under ``OUT/tum/`` (written by evo's own TUM writer: one line per pose,
``timestamp x y z qx qy qz qw``, UNIX seconds, ENU metres in the mission frame):

* ``<id>.true.tum`` — the vehicle's true position and attitude (body FLU → ENU), every row of
  its log, from takeoff to landing;
* ``<id>.estimate.tum`` — the onboard estimate, every control period that had one, from
  takeoff to landing. The estimators report position only: its orientation is the identity, so compare
  translations (evo's default ``--pose_relation trans_part``)::

      evo_ape tum OUT/tum/d1.true.tum OUT/tum/d1.estimate.tum --plot
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from evo.core.trajectory import PoseTrajectory3D
from evo.tools.file_interface import write_tum_trajectory_file


def write_tum_files(folder: str | Path, true_states: dict[str, np.ndarray],
                    onboard: dict[str, list[dict]]) -> list[Path]:
    """Write the TUM files (see the module) into ``folder``; returns their paths.

    Args:
        true_states: drone id -> the vehicle log's rows (n, 11): UNIX time s, ENU position m,
            velocity m/s, attitude quaternion w, x, y, z.
        onboard: drone id -> the onboard service's log rows (``t``, ``p_est``), takeoff to landing.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for vid, rows in true_states.items():
        rows = np.asarray(rows, dtype=float)
        path = folder / f"{vid}.true.tum"
        write_tum_trajectory_file(path, PoseTrajectory3D(rows[:, 1:4], rows[:, 7:11], rows[:, 0]))
        written.append(path)
    for vid, rows in onboard.items():
        with_estimate = [(r["t"], r["p_est"]) for r in rows if r.get("p_est") is not None]
        if not with_estimate:
            continue
        t = np.array([a for a, _ in with_estimate])
        p = np.array([b for _, b in with_estimate], dtype=float)
        identity = np.tile([1.0, 0.0, 0.0, 0.0], (len(t), 1))
        path = folder / f"{vid}.estimate.tum"
        write_tum_trajectory_file(path, PoseTrajectory3D(p, identity, t))
        written.append(path)
    return written
