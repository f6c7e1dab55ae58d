"""The anytime-estimator interface: sensor frames in, world-frame pose estimates out.

Frames and units. Camera frame: x right, y down, z forward (OpenCV). An estimator's world
frame is its odometry frame: the pose given at ``reset(initial_pose)`` (default: the first
frame's sensor frame). Poses are 4×4 homogeneous ``T_world_sensor`` (metres). Times are
seconds (float), on the data's own clock. Images are 8-bit grey (H, W); depth images are
metres (H, W), 0 or NaN where unknown; LiDAR points are (N, 3) metres in the sensor frame.

An estimator exposes ``settings`` ordered from cheapest to most accurate; switching
between frames is cheap and keeps tracking alive. Every call returns a
:class:`PoseEstimate` — with ``valid=False`` and a ``reason`` when it cannot (too few
features, tracking lost, degenerate geometry, no depth) — and how long it took.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class Camera:
    """Pinhole intrinsics (pixels) with OpenCV radial-tangential distortion (k1, k2, p1, p2[, k3]).

    ``T_cam0_self`` is this camera's pose in the reference camera (stereo right camera).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    distortion: tuple[float, ...] = ()
    T_cam0_self: np.ndarray | None = None

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist(self) -> np.ndarray:
        return np.array(self.distortion if self.distortion else [0.0] * 4, dtype=float)


@dataclass
class SensorFrame:
    """One time-stamped sensor frame (any of the fields may be absent).

    Attributes:
        t_s: time of the measurement, s.
        image: (H, W) uint8 grey image of the reference camera.
        depth_m: (H, W) float depth registered to ``image``, metres.
        right_image: (H, W) uint8 image of the stereo partner (``right_camera``).
        range_m: rangefinder distance along the camera's optical axis to the ground, m.
        height_m: the camera's height above the ground plane (z = 0), m, from elsewhere (the
            autopilot's altitude); the VO's ground-plane depth uses it when there is no range.
        points_m: (N, 3) LiDAR points in the sensor frame, m; ``point_times`` (N,) in [0, 1].
    """

    t_s: float
    image: np.ndarray | None = None
    depth_m: np.ndarray | None = None
    right_image: np.ndarray | None = None
    range_m: float | None = None
    height_m: float | None = None
    points_m: np.ndarray | None = None
    point_times: np.ndarray | None = None
    camera: Camera | None = None
    right_camera: Camera | None = None


@dataclass
class PoseEstimate:
    """An estimate of the sensor's pose in the estimator's world frame.

    Attributes:
        T_world_sensor: (4, 4) pose, metres; the last valid pose when ``valid`` is False.
        velocity_mps: (3,) world-frame velocity by finite difference of valid poses, or None.
        compute_s: wall time of the call, s; cpu_s: CPU time of the calling thread, s.
        features: features tracked (VO) or points registered (LiDAR) after this frame.
    """

    t_s: float
    T_world_sensor: np.ndarray
    valid: bool
    reason: str
    setting: str
    compute_s: float
    cpu_s: float
    features: int = 0
    velocity_mps: np.ndarray | None = None
    covariance: np.ndarray | None = None
    extra: dict = field(default_factory=dict)

    @property
    def position_m(self) -> np.ndarray:
        return self.T_world_sensor[:3, 3].copy()

    @property
    def rotation(self) -> np.ndarray:
        return self.T_world_sensor[:3, :3].copy()


class AnytimeEstimator(Protocol):
    """What the onboard loop and the profiler need from an estimator."""

    @property
    def settings(self) -> list[str]:
        """Setting names, cheapest first."""
        ...

    def reset(self, initial_pose: np.ndarray | None = None) -> None:
        """Forget the past; the world frame is ``initial_pose`` (default: identity)."""
        ...

    def estimate(self, frame: SensorFrame, setting: str) -> PoseEstimate:
        """Process one frame at one setting."""
        ...


class SettingError(ValueError):
    """An unknown estimator setting."""


def velocity_between(prev: tuple[float, np.ndarray] | None, t_s: float, T: np.ndarray) -> np.ndarray | None:
    """Finite-difference velocity (3,) from the previous valid (t, pose), or None."""
    if prev is None or t_s <= prev[0]:
        return None
    return (T[:3, 3] - prev[1][:3, 3]) / (t_s - prev[0])
