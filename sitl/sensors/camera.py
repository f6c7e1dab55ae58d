"""A downward camera rendered from the true pose over a textured ground, plus a rangefinder.

The ground is the world plane z = 0 (ENU, metres) covered by a procedural, feature-rich
texture (multi-scale noise and random shapes), ``size_m`` wide and centred on the origin.
An image is one OpenCV perspective warp of the texture: for T_cam_world = [R | t] the plane
maps to the image by H = K [r1 r2 t] M, with M taking texture pixels to ground metres.
Sensor effects: Gaussian pixel noise and a slight blur. Camera frame: OpenCV (x right,
y down, z forward); the default mount looks straight down from the body (FLU):
camera x = body −y, camera y = body −x, camera z = body −z. Images 640×480, 8-bit grey.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from onboard.estimation.base import Camera
from onboard.vehicle.frames import camera_pose  # noqa: F401  (re-exported: the mount lives with the frames)

DEFAULT_CAMERA = Camera(fx=380.0, fy=380.0, cx=319.5, cy=239.5, width=640, height=480)


@lru_cache(maxsize=4)
def ground_texture(size_m: float = 24.0, px_per_m: int = 160, seed: int = 0) -> np.ndarray:
    """A (N, N) uint8 texture: multi-octave noise, blobs, rectangles and lines (cached)."""
    rng = np.random.default_rng(seed)
    n = int(size_m * px_per_m)
    tex = np.zeros((n, n), np.float32)
    for cells, weight in ((8, 0.35), (40, 0.25), (200, 0.2), (n // 4, 0.2)):
        small = rng.random((cells, cells)).astype(np.float32)
        tex += weight * cv2.resize(small, (n, n), interpolation=cv2.INTER_CUBIC)
    tex = cv2.normalize(tex, None, 30, 200, cv2.NORM_MINMAX)
    img = tex.astype(np.uint8)
    count = int(size_m * size_m * 60)
    for _ in range(count):
        x, y = (int(v) for v in rng.integers(0, n, 2))
        shade = int(rng.integers(0, 256))
        kind = rng.choice(3, p=(0.2, 0.55, 0.25))  # circle, rectangle (corners), line
        r = int(rng.integers(px_per_m // 40 + 2, px_per_m // 6 + 3))
        if kind == 0:
            cv2.circle(img, (x, y), r, shade, -1)
        elif kind == 1:
            cv2.rectangle(img, (x, y), (x + r, y + int(rng.integers(2, 2 * r + 3))), shade, -1)
        else:
            cv2.line(img, (x, y), (x + int(rng.integers(-3 * r, 3 * r)), y + int(rng.integers(-3 * r, 3 * r))),
                     shade, 2)
    return img


@dataclass
class DownwardCamera:
    """Renders what a camera at T_world_cam sees of the textured ground.

    Args:
        camera: intrinsics of the rendered image (no distortion).
        noise_grey: σ of the Gaussian pixel noise, grey levels.
        blur_px: σ of the Gaussian blur, pixels (0: none).
    """

    camera: Camera = DEFAULT_CAMERA
    size_m: float = 24.0
    px_per_m: int = 160
    seed: int = 0
    noise_grey: float = 6.0
    blur_px: float = 0.7

    def __post_init__(self) -> None:
        self.texture = ground_texture(self.size_m, self.px_per_m, self.seed)
        self._noise: np.ndarray | None = None  # the noise field (see _noise_window)
        half = self.size_m / 2
        s = 1.0 / self.px_per_m
        # texture pixel (u, v, 1) → ground (x, y, 1): u grows east, v grows south
        self.M = np.array([[s, 0.0, -half], [0.0, -s, half], [0.0, 0.0, 1.0]])

    def homography(self, T_world_cam: np.ndarray) -> np.ndarray:
        T_cw = np.linalg.inv(T_world_cam)
        Rt = np.column_stack([T_cw[:3, 0], T_cw[:3, 1], T_cw[:3, 3]])
        return self.camera.K @ Rt @ self.M

    def render(self, T_world_cam: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """(H, W) uint8 image of the ground from T_world_cam (the camera must look down)."""
        if T_world_cam[2, 3] <= 0 or T_world_cam[2, 2] >= 0:
            raise ValueError("the camera must be above the ground (z > 0) and look down")
        H = self.homography(T_world_cam)
        size = (self.camera.width, self.camera.height)
        image = cv2.warpPerspective(self.texture, H, size, flags=cv2.INTER_LINEAR, borderValue=0)
        if self.blur_px > 0:
            image = cv2.GaussianBlur(image, (0, 0), self.blur_px)
        if self.noise_grey > 0:
            rng = rng or np.random.default_rng()
            image = cv2.add(image, self._noise_window(image.shape, rng), dtype=cv2.CV_8U)  # saturates
        return image

    def _noise_window(self, shape: tuple[int, int], rng: np.random.Generator) -> np.ndarray:
        """Gaussian pixel noise (int16, σ = noise_grey) of ``shape``: a window at a random
        offset into a field of twice the size, drawn once (OpenCV's generator, seeded from
        rng). Every frame's noise is white; two frames share it only under the shift between
        their offsets, a random one, never a motion LK could follow. Fresh noise per frame
        cost 1.5 ms, a third of a rendered frame; the window costs 0.1 ms."""
        h, w = shape
        if self._noise is None or self._noise.shape != (2 * h, 2 * w):
            cv2.setRNGSeed(int(rng.integers(2**31)))
            self._noise = np.empty((2 * h, 2 * w), np.int16)
            cv2.randn(self._noise, 0.0, self.noise_grey)
        dy, dx = (int(v) for v in rng.integers(0, (h, w)))
        return self._noise[dy:dy + h, dx:dx + w]

    @staticmethod
    def range_to_ground(T_world_cam: np.ndarray) -> float:
        """Rangefinder along the optical axis to z = 0, metres (inf if it looks up)."""
        axis_z = T_world_cam[2, 2]
        return float(-T_world_cam[2, 3] / axis_z) if axis_z < 0 else float("inf")

    def project(self, T_world_cam: np.ndarray, points_w: np.ndarray) -> np.ndarray:
        """Pixels (N, 2) of world points (N, 3) (the reprojection test's reference)."""
        T_cw = np.linalg.inv(T_world_cam)
        X = points_w @ T_cw[:3, :3].T + T_cw[:3, 3]
        uv = X @ self.camera.K.T
        return uv[:, :2] / uv[:, 2:3]


def attitude_from_acceleration(a_world: np.ndarray, yaw_rad: float, g: float = 9.81) -> np.ndarray:
    """The body attitude (3, 3) of a multirotor producing acceleration a (ENU) at a yaw."""
    thrust = np.array([a_world[0], a_world[1], a_world[2] + g])
    z_b = thrust / np.linalg.norm(thrust)
    x_c = np.array([np.cos(yaw_rad), np.sin(yaw_rad), 0.0])
    y_b = np.cross(z_b, x_c)
    y_b /= np.linalg.norm(y_b)
    x_b = np.cross(y_b, z_b)
    return np.column_stack([x_b, y_b, z_b])
