"""Anytime LiDAR odometry with kiss-icp (Vizzo et al. 2023), its Python API used directly.

The knob is kiss-icp's voxel size (about ×4 the time per halving, libraries.md), with
``max_points_per_voxel`` and ``max_range`` as further knobs. Settings are named like
``"v1.0"`` or ``"v0.5/p10/r60"`` (voxel m / points per voxel / range m), cheapest
(largest voxel) first. Each setting keeps its own ``KissICP``; on a switch the new one
takes over the current pose, the motion prior and the points of the local map (re-binned
into its voxels), so the next scan is registered at once and tracking never restarts. Points: (N, 3) metres in the LiDAR frame; the world
frame is the first scan's (or ``reset(initial_pose)``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from onboard.estimation.base import PoseEstimate, SensorFrame, SettingError, velocity_between

MIN_POINTS = 100
MAX_STEP_M = 10.0  # a registration that jumps further in one scan has diverged


@dataclass(frozen=True)
class LidarSetting:
    voxel_m: float
    points_per_voxel: int = 20
    max_range_m: float = 100.0

    @property
    def name(self) -> str:
        base = f"v{self.voxel_m:g}"
        if self.points_per_voxel != 20:
            base += f"/p{self.points_per_voxel}"
        if self.max_range_m != 100.0:
            base += f"/r{self.max_range_m:g}"
        return base

    @classmethod
    def parse(cls, text: str) -> "LidarSetting":
        """"v1.0", "1.0", "v0.5/p10/r60"."""
        try:
            parts = text.split("/")
            kw = {"voxel_m": float(parts[0].lstrip("v"))}
            for p in parts[1:]:
                if p.startswith("p"):
                    kw["points_per_voxel"] = int(p[1:])
                elif p.startswith("r"):
                    kw["max_range_m"] = float(p[1:])
                else:
                    raise ValueError(p)
            return cls(**kw)
        except ValueError:
            raise SettingError(f"LiDAR setting {text!r}: expected vVOXEL[/pN][/rRANGE], e.g. v1.0/p20/r100") from None


def rigid_pose(T: np.ndarray) -> np.ndarray:
    """T (4, 4) with its rotation projected onto SO(3) (the nearest rotation, by SVD).

    Raises:
        ValueError: T is not a finite 4×4 pose with a proper rotation part.
    """
    T = np.array(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"a pose is a finite 4×4 matrix, got shape {T.shape}")
    U, _, Vt = np.linalg.svd(T[:3, :3])
    R = U @ Vt
    if np.linalg.det(R) < 0 or np.abs(R - T[:3, :3]).max() > 1e-3:
        raise ValueError("the pose's rotation part is not a rotation")
    T[:3, :3], T[3] = R, [0.0, 0.0, 0.0, 1.0]
    return T


class LidarOdometry:
    """kiss-icp at several settings (see the module docstring)."""

    def __init__(self, settings: list[str] | None = None, deskew: bool = False, threads: int = 0) -> None:
        """``threads``: kiss-icp's registration threads (0: one per core)."""
        parsed = [LidarSetting.parse(s) for s in (settings or ["v2.0", "v1.0", "v0.5"])]
        self._settings = {s.name: s for s in parsed}
        self.deskew, self.threads = deskew, threads
        self.reset()

    @property
    def settings(self) -> list[str]:
        return list(self._settings)

    def reset(self, initial_pose: np.ndarray | None = None) -> None:
        """Start again at ``initial_pose`` (T_world_lidar, (4, 4); default the identity). Its
        rotation is made orthonormal first: kiss-icp aborts the process on one that is off by
        more than its tolerance (~1e-10), which a pose read from text already is."""
        self._odoms: dict[str, object] = {}
        self._active: str | None = None
        self.T = np.eye(4) if initial_pose is None else rigid_pose(initial_pose)
        self.delta = np.eye(4)
        self.last_valid: tuple[float, np.ndarray] | None = None

    def _odometry(self, s: LidarSetting):
        from kiss_icp.config import load_config
        from kiss_icp.kiss_icp import KissICP

        odom = self._odoms.get(s.name)
        if odom is None:
            cfg = load_config(None)
            cfg.mapping.voxel_size = s.voxel_m
            cfg.mapping.max_points_per_voxel = s.points_per_voxel
            cfg.data.max_range = s.max_range_m
            cfg.data.deskew = self.deskew
            cfg.registration.max_num_threads = self.threads
            odom = self._odoms[s.name] = KissICP(cfg)
        if self._active != s.name:  # take over pose, motion prior and the map's points
            previous = self._odoms.get(self._active) if self._active else None
            odom.local_map.clear()
            if previous is not None and not previous.local_map.empty():
                odom.local_map.add_points(previous.local_map.point_cloud())
            odom.last_pose, odom.last_delta = self.T.copy(), self.delta.copy()
            self._active = s.name
        return odom

    def estimate(self, frame: SensorFrame, setting: str) -> PoseEstimate:
        start, cpu0 = time.perf_counter(), time.thread_time()
        if setting not in self._settings:  # "v1.0" and "v1" name the same setting
            canonical = LidarSetting.parse(setting).name
            if canonical not in self._settings:
                raise SettingError(f"unknown LiDAR setting {setting!r}; known: {self.settings}")
            setting = canonical
        pts = frame.points_m
        valid, reason, used = True, "", 0
        if pts is None or pts.ndim != 2 or pts.shape[1] != 3:
            valid, reason = False, "no (N, 3) point cloud in the frame"
        else:
            pts = np.asarray(pts, dtype=np.float64)
            pts = pts[np.all(np.isfinite(pts), axis=1)]
            if len(pts) < MIN_POINTS:
                valid, reason = False, f"too few points ({len(pts)})"
        if valid:
            odom = self._odometry(self._settings[setting])
            stamps = frame.point_times if frame.point_times is not None else np.zeros(len(pts))
            before = odom.last_pose.copy()
            _, source = odom.register_frame(pts, stamps)
            used = len(source)
            step = np.linalg.norm(odom.last_pose[:3, 3] - before[:3, 3])
            if not np.all(np.isfinite(odom.last_pose)) or step > MAX_STEP_M:
                valid, reason = False, f"registration diverged ({step:.1f} m in one scan)"
                odom.last_pose, odom.last_delta = before, np.eye(4)
                odom.local_map.clear()
            else:
                self.T, self.delta = odom.last_pose.copy(), odom.last_delta.copy()
        vel = velocity_between(self.last_valid, frame.t_s, self.T) if valid else None
        if valid:
            self.last_valid = (frame.t_s, self.T.copy())
        return PoseEstimate(t_s=frame.t_s, T_world_sensor=self.T.copy(), valid=valid, reason=reason,
                            setting=setting, compute_s=time.perf_counter() - start,
                            cpu_s=time.thread_time() - cpu0, features=used, velocity_mps=vel)
