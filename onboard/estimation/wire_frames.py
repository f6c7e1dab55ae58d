"""Sensor messages off the wire: a ``wire.CameraFrame`` or ``wire.LidarScan`` → a
:class:`SensorFrame` for the estimators."""

from __future__ import annotations

import cv2
import numpy as np

from onboard.estimation.base import Camera, SensorFrame
from wire.messages import CameraFrame, LidarScan


def sensor_frame(msg: CameraFrame) -> SensorFrame | None:
    """Decode the image (grey); None when it does not decode to the announced size."""
    if msg.encoding == "mono8":  # raw rows (CameraFrame.check has matched the size)
        image = np.frombuffer(msg.image, np.uint8).reshape(msg.height, msg.width).copy()
    else:
        image = cv2.imdecode(np.frombuffer(msg.image, np.uint8), cv2.IMREAD_GRAYSCALE)
    if image is None or image.shape != (msg.height, msg.width):
        return None
    fx, fy, cx, cy = (float(v) for v in msg.intrinsics)
    camera = Camera(fx, fy, cx, cy, msg.width, msg.height, tuple(float(d) for d in msg.distortion))
    range_m = float(msg.range_m[0]) if len(msg.range_m) else None
    return SensorFrame(t_s=msg.t, image=image, range_m=range_m, camera=camera)


def scan_frame(msg: LidarScan) -> SensorFrame:
    """The sweep's points (N, 3), m, sensor frame (LidarScan.check has matched the size)."""
    return SensorFrame(t_s=msg.t, points_m=msg.array())
