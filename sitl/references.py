"""The two references of the published RAMPC experiments, built from the planner's primitives.

* :func:`hourglass`: the hourglass at 1 m altitude — bottom edge, diagonal, top edge,
  diagonal back (1.5 m × 2 m), stop-and-go quintics through the four corners, 3.5 s each
  (14 s per lap). The tube narrows to ``waist_m`` where the diagonals cross (as if a gate stood
  there) and is ``tube_m`` elsewhere.
* :func:`window_pass`: back and forth through a window in a wall (0.11 m tube at the window,
  0.35 m elsewhere, widening over 0.6 m either side): where the tube narrows only the
  accurate settings fit, and where it is wide a cheap one can fly.
* :func:`spiral`: 1.5 turns with the radius growing 0.4 → 1.0 m and the altitude
  1 + 0.3 sin(2π t / 8.5) m, free-velocity quintics through waypoints every second (17 s),
  tube ``tube_m``.

Frame ENU, metres, seconds; sampled at ``rate_hz`` like a plan's reference.
"""

from __future__ import annotations

import numpy as np

from groundstation.trajectory import Trajectory
from onboard.reference import Reference


def _sampled(traj: Trajectory, tube_of, rate_hz: float) -> Reference:
    t = np.arange(0.0, traj.duration + 1e-9, 1.0 / rate_hz)
    p, v, a = traj.sample(t)
    return Reference(t, p, v, a, tube_of(p))


def hourglass(tube_m: float = 0.25, waist_m: float = 0.16, rate_hz: float = 20.0,
              laps: int = 1) -> Reference:
    lap = np.array([[-0.75, -1.0, 1.0], [0.75, -1.0, 1.0], [-0.75, 1.0, 1.0], [0.75, 1.0, 1.0]])
    corners = np.vstack([np.tile(lap, (laps, 1)), lap[:1]])
    traj = Trajectory(corners, 3.5, "stop-and-go")

    def tube(p: np.ndarray) -> np.ndarray:
        near = np.clip(np.linalg.norm(p[:, :2], axis=1) / 0.5, 0.0, 1.0)
        return waist_m + (tube_m - waist_m) * near

    return _sampled(traj, tube, rate_hz)


def window_pass(tube_m: float = 0.35, window_m: float = 0.11, rate_hz: float = 20.0,
                passes: int = 2) -> Reference:
    ends = np.array([[-1.5, 0.0, 1.0], [1.5, 0.3, 1.2]])
    wp = np.array([ends[i % 2] for i in range(passes + 1)])
    traj = Trajectory(wp, 6.0, "stop-and-go")

    def tube(p: np.ndarray) -> np.ndarray:
        near = np.clip((np.abs(p[:, 0]) - 0.1) / 0.6, 0.0, 1.0)
        return window_m + (tube_m - window_m) * near

    return _sampled(traj, tube, rate_hz)


def spiral(tube_m: float = 0.22, rate_hz: float = 20.0) -> Reference:
    k = np.arange(18.0)
    angle = 1.5 * 2 * np.pi * k / 17
    radius = 0.4 + 0.6 * k / 17
    wp = np.stack([radius * np.cos(angle), radius * np.sin(angle), 1.0 + 0.3 * np.sin(2 * np.pi * k / 8.5)], axis=1)
    v0 = wp[1] - wp[0]
    traj = Trajectory(wp, 1.0, "free-velocity", v0=v0)
    return _sampled(traj, lambda p: np.full(len(p), tube_m), rate_hz)
