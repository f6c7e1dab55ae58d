"""A simulated spinning LiDAR: rays cast against the ground (z = 0) and axis-aligned boxes.

Beams: ``beams`` elevations evenly over ±``fov_deg``/2, ``azimuth_step_deg`` apart in
azimuth (dense enough for kiss-icp: ≤ 1°, ≥ 32 beams, notes/libraries.md), each scan
starting at a random azimuth as a spinning sensor does; range noise σ; returns beyond
``max_range_m`` are dropped. The ground is rough (a smooth height field of amplitude
``ground_roughness_m``): on a perfect plane the rings of ground returns move with the
sensor and pull ICP towards zero motion. Frames: the sensor's pose T_world_lidar
(ENU, x forward, z up); points come back in the sensor frame, metres, as kiss-icp wants.
Boxes: (min (3,), max (3,)) in the world, e.g. a mission's keep-out sets.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class SimulatedLidar:
    beams: int = 32
    fov_deg: float = 30.0
    azimuth_step_deg: float = 1.0
    max_range_m: float = 60.0
    noise_m: float = 0.01
    ground_roughness_m: float = 0.15
    boxes: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)

    def ground_height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        a = self.ground_roughness_m
        return a * (0.5 * np.sin(0.9 * x + 0.3) * np.cos(0.7 * y) + 0.3 * np.sin(2.3 * x - 1.7 * y)
                    + 0.2 * np.cos(3.1 * y + 1.1 * x))

    def directions(self, azimuth_offset_rad: float = 0.0) -> np.ndarray:
        el = np.radians(np.linspace(-self.fov_deg / 2, self.fov_deg / 2, self.beams))
        az = np.radians(np.arange(0.0, 360.0, self.azimuth_step_deg)) + azimuth_offset_rad
        E, A = np.meshgrid(el, az, indexing="ij")
        return np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], axis=-1).reshape(-1, 3)

    def scan(self, T_world_lidar: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """(N, 3) points in the sensor frame."""
        R, o = T_world_lidar[:3, :3], T_world_lidar[:3, 3]
        offset = float(rng.uniform(0, np.radians(self.azimuth_step_deg))) if rng is not None else 0.0
        dirs = self.directions(offset)
        d = dirs @ R.T  # world directions
        t = np.full(len(d), np.inf)
        down = d[:, 2] < -1e-9
        t[down] = -o[2] / d[down, 2]  # the mean ground, then refined on the height field
        for _ in range(3):
            hit = o + t[down, None] * d[down]
            t[down] = (self.ground_height(hit[:, 0], hit[:, 1]) - o[2]) / d[down, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / d
            for lo, hi in self.boxes:  # slab method, all rays at once
                t1, t2 = (np.asarray(lo) - o) * inv, (np.asarray(hi) - o) * inv
                near = np.nanmax(np.minimum(t1, t2), axis=1)
                far = np.nanmin(np.maximum(t1, t2), axis=1)
                hit = (far >= np.maximum(near, 0.0)) & np.isfinite(near)
                entry = np.where(near > 0, near, far)
                t = np.where(hit & (entry > 0) & (entry < t), entry, t)
        keep = np.isfinite(t) & (t < self.max_range_m) & (t > 0.3)
        r = t[keep]
        if rng is not None and self.noise_m > 0:
            r = r + rng.normal(0.0, self.noise_m, len(r))
        return dirs[keep] * r[:, None]
