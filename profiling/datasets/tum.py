"""TUM RGB-D (``rgb.txt``, ``depth.txt``, ``groundtruth.txt``; Sturm et al. 2012).

Depth PNGs are 16-bit with depth = value / 5000 m (0: none), associated to each RGB frame
by the nearest timestamp (within 20 ms). Intrinsics: the TUM calibration of the Freiburg
camera named in the folder (``freiburg1``/``fr1`` …), or the ``camera`` argument. Ground
truth: the colour camera's optical centre in the mocap frame (100 Hz, interpolated).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from onboard.estimation.base import Camera, SensorFrame
from profiling.datasets.base import Dataset, DatasetError, Trajectory3D, read_image, read_rows

TUM_CAMERAS = {  # fx, fy, cx, cy, distortion (k1, k2, p1, p2, k3)
    "freiburg1": (517.3, 516.5, 318.6, 255.3, (0.2624, -0.9531, -0.0054, 0.0026, 1.1633)),
    "freiburg2": (520.9, 521.0, 325.1, 249.7, (0.2312, -0.7849, -0.0033, -0.0001, 0.9172)),
    "freiburg3": (535.4, 539.2, 320.1, 247.6, ()),
}
ASSOCIATE_S = 0.02


def _listing(path: Path) -> list[tuple[float, str]]:
    if not path.is_file():
        raise DatasetError(f"{path}: no such file (a TUM RGB-D folder has rgb.txt, depth.txt, groundtruth.txt)")
    out = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip() or line.startswith("#"):
            continue
        parts = line.split()
        try:
            out.append((float(parts[0]), parts[1]))
        except (ValueError, IndexError):
            raise DatasetError(f"{path}:{n}: expected 'timestamp filename', got {line!r}") from None
    return out


def camera_for(folder: Path) -> Camera:
    name = folder.name.lower()
    for key, (fx, fy, cx, cy, dist) in TUM_CAMERAS.items():
        if key in name or key.replace("freiburg", "fr") in name:
            return Camera(fx, fy, cx, cy, 640, 480, dist)
    raise DatasetError(f"{folder}: cannot tell the Freiburg camera from the folder name; pass camera=")


def read_tum(folder: str | Path, camera: Camera | None = None) -> Dataset:
    folder = Path(folder)
    rgb = _listing(folder / "rgb.txt")
    depth = _listing(folder / "depth.txt") if (folder / "depth.txt").exists() else []
    gt = Trajectory3D.from_tum_rows(read_rows(folder / "groundtruth.txt", 8))
    camera = camera or camera_for(folder)
    d_times = np.array([t for t, _ in depth]) if depth else np.zeros(0)
    rgb = [(t, f) for t, f in rgb if gt.covers(t)]
    if not rgb:
        raise DatasetError(f"{folder}: no RGB frame lies within the ground truth's time span")
    times = np.array([t for t, _ in rgb])

    def load(i: int) -> SensorFrame:
        t, name = rgb[i]
        image = read_image(folder / name, cv2.IMREAD_GRAYSCALE)
        depth_m = None
        if len(d_times):
            j = int(np.argmin(np.abs(d_times - t)))
            if abs(d_times[j] - t) <= ASSOCIATE_S:
                raw = read_image(folder / depth[j][1], cv2.IMREAD_UNCHANGED)
                depth_m = raw.astype(np.float32) / 5000.0
        return SensorFrame(t_s=t, image=image, depth_m=depth_m, camera=camera)

    return Dataset(name=folder.name, kind="tum", path=folder, timestamps=times, ground_truth=gt, load=load,
                   camera=camera, depth_source="rgbd" if depth else "mono",
                   notes=["depth associated to RGB by nearest timestamp (not registered)"] if depth else [])
