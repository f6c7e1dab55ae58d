"""A simulated spinning LiDAR: rays cast against the ground (z = 0) and axis-aligned boxes.

Beams: ``beams`` elevations evenly over ±``fov_deg``/2, ``azimuth_step_deg`` apart in
azimuth (dense enough for kiss-icp: ≤ 1°, ≥ 32 beams, notes/libraries.md), each scan
starting at a random azimuth as a spinning sensor does; range noise σ; returns beyond
``max_range_m`` are dropped. The ground is rough (a smooth height field of amplitude
``ground_roughness_m``): on a perfect plane the rings of ground returns move with the
sensor and pull ICP towards zero motion. Frames: the sensor's pose T_world_lidar
(ENU, x forward, z up); points come back in the sensor frame, metres, as kiss-icp wants.
Boxes: (min (3,), max (3,)) in the world: :func:`arena_boxes` builds the flight arena the
SITL flights fly in, and :func:`drone_lidar` the sensor a SITL drone carries.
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
        if self.boxes:  # slab method, all rays and boxes at once: entry = max over axes of the near planes
            lo = np.array([b[0] for b in self.boxes], float)  # (B, 3)
            hi = np.array([b[1] for b in self.boxes], float)
            safe = np.where(np.abs(d) < 1e-12, 1e-12, d)  # no 0 × inf at an axis-parallel ray
            near = np.full((len(d), len(lo)), -np.inf)
            far = np.full((len(d), len(lo)), np.inf)
            for k in range(3):
                inv = 1.0 / safe[:, k, None]
                a, b = (lo[:, k] - o[k]) * inv, (hi[:, k] - o[k]) * inv
                np.maximum(near, np.minimum(a, b), out=near)
                np.minimum(far, np.maximum(a, b), out=far)
            entry = np.where(near > 0, near, far)
            entry = np.where((far >= np.maximum(near, 0.0)) & (entry > 0), entry, np.inf).min(axis=1)
            t = np.minimum(t, entry)
        keep = np.isfinite(t) & (t < self.max_range_m) & (t > 0.3)
        r = t[keep]
        if rng is not None and self.noise_m > 0:
            r = r + rng.normal(0.0, self.noise_m, len(r))
        return dirs[keep] * r[:, None]


def arena_boxes(lo: np.ndarray, hi: np.ndarray, margin_m: float = 1.5, clutter: int = 16,
                seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """The indoor flight arena around a workspace [lo, hi] (m, ENU): four walls ``margin_m``
    outside it, a ceiling (at the workspace top plus ``margin_m``, at least 3 m), and
    ``clutter`` seeded crates and shelves (0.3–1 m wide, 0.3–2.5 m tall) between the
    workspace and the walls, none within 0.6 m of it. LiDAR odometry needs this structure:
    over a bare floor only height, roll and pitch are observable."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    (x0, y0), (x1, y1) = lo[:2] - margin_m, hi[:2] + margin_m
    top, w = max(float(hi[2]) + margin_m, 3.0), 0.2
    z0 = -0.5  # below the rough floor's lowest point: no ray passes under a wall
    boxes = [((x0 - w, y0 - w, z0), (x1 + w, y0, top)), ((x0 - w, y1, z0), (x1 + w, y1 + w, top)),
             ((x0 - w, y0, z0), (x0, y1, top)), ((x1, y0, z0), (x1 + w, y1, top)),
             ((x0 - w, y0 - w, top), (x1 + w, y1 + w, top + w))]
    rng = np.random.default_rng(seed)
    placed = 0
    for _ in range(100 * clutter):
        if placed == clutter:
            break
        c = rng.uniform([x0 + 0.3, y0 + 0.3], [x1 - 0.3, y1 - 0.3])
        half, height = rng.uniform(0.15, 0.5, 2), rng.uniform(0.3, 2.5)
        if np.all(c + half > lo[:2] - 0.6) and np.all(c - half < hi[:2] + 0.6):
            continue  # keep the workspace and 0.6 m around it free
        boxes.append(((c[0] - half[0], c[1] - half[1], z0), (c[0] + half[0], c[1] + half[1], height)))
        placed += 1
    return [(np.array(a, float), np.array(b, float)) for a, b in boxes]


def drone_lidar(boxes: list[tuple[np.ndarray, np.ndarray]]) -> SimulatedLidar:
    """The LiDAR of a SITL drone (a 32-beam sensor with a 60° vertical field of view, 2° in
    azimuth, 20 m: 5760 rays a sweep) in a scene of ``boxes``."""
    return SimulatedLidar(beams=32, fov_deg=60.0, azimuth_step_deg=2.0, max_range_m=20.0, boxes=list(boxes))
