"""Camera frames leave the simulator as a camera driver's would: over Zenoh, time-triggered.

``CameraPublisher`` publishes ``wire.CameraFrame`` on ``<fleet>/v/<id>/camera`` at a fixed
rate from a *source*: :class:`RenderedSource` renders the downward camera at the vehicle's
true pose (taken from the emulator at the frame's time), :class:`ReplaySource` plays a
logged dataset (EuRoC / TUM / KITTI via the profiling readers) at its own timestamps.
Congestion control DROP: a late frame is worth less than the next one.
"""

from __future__ import annotations

import threading
import time
from typing import Callable

import cv2
import numpy as np
import zenoh

from onboard.estimation.base import Camera
from profiling.datasets.base import Dataset
from sitl.sensors.camera import DownwardCamera, camera_pose
from wire.keys import vehicle_key
from wire.messages import CameraFrame, encode


def frame_message(fleet: str, vehicle: str, t: float, seq: int, image: np.ndarray, camera: Camera,
                  range_m: float | None = None, encoding: str = "mono8", quality: int = 95) -> CameraFrame:
    """A (H, W) uint8 grey image as a CameraFrame: ``mono8`` raw, or ``png`` / ``jpeg`` (quality)."""
    if image.ndim != 2 or image.dtype != np.uint8:
        raise ValueError(f"expected a (H, W) uint8 grey image, got {image.dtype} of shape {image.shape}")
    if encoding == "mono8":
        data = np.ascontiguousarray(image).tobytes()
    else:
        ext, params = (".png", [cv2.IMWRITE_PNG_COMPRESSION, 1]) if encoding == "png" else (
            ".jpg", [cv2.IMWRITE_JPEG_QUALITY, quality])
        ok, encoded = cv2.imencode(ext, image, params)
        if not ok:
            raise ValueError("the image could not be encoded")
        data = encoded.tobytes()
    return CameraFrame(fleet=fleet, vehicle=vehicle, t=float(t), seq=seq, encoding=encoding,
                       width=image.shape[1], height=image.shape[0],
                       intrinsics=np.array([camera.fx, camera.fy, camera.cx, camera.cy]),
                       distortion=np.array(camera.distortion, float),
                       range_m=np.array([] if range_m is None or not np.isfinite(range_m) else [range_m]),
                       image=data)


class RenderedSource:
    """The downward camera at a vehicle's true pose; ``pose()`` gives (p ENU, R body→world)."""

    def __init__(self, pose: Callable[[], tuple[np.ndarray, np.ndarray]], renderer: DownwardCamera | None = None,
                 seed: int = 0) -> None:
        self.pose, self.renderer = pose, renderer or DownwardCamera(seed=seed)
        self.rng = np.random.default_rng(seed)
        self.rate_hz: float | None = None  # the publisher's rate

    def frame(self, t: float):
        p, R = self.pose()
        if p[2] <= 0.05:  # on the ground: the camera sees nothing useful
            p = np.array([p[0], p[1], 0.05])
        T = camera_pose(p, R)
        if T[2, 2] >= 0:
            return None
        return self.renderer.render(T, self.rng), self.renderer.camera, self.renderer.range_to_ground(T)


class ReplaySource:
    """A logged sequence at its own timestamps (``t`` of the messages = the logged times)."""

    def __init__(self, dataset: Dataset) -> None:
        self.dataset = dataset
        self.index = 0
        self.rate_hz = None

    def due(self, elapsed_s: float) -> bool:
        return self.index < len(self.dataset) and \
            self.dataset.timestamps[self.index] - self.dataset.timestamps[0] <= elapsed_s

    def next(self):
        f = self.dataset.load(self.index)
        self.index += 1
        return f.t_s, f.image, f.camera or self.dataset.camera, f.range_m


class CameraPublisher:
    """Publishes a source's frames; ``start()`` / ``stop()``; counts what it sent.

    ``encoding``: ``mono8`` (raw, the default: the drone's own bus has the bandwidth, and
    neither side spends 1–2 ms per frame on a codec) or ``jpeg`` / ``png`` for thin links.
    """

    def __init__(self, session: zenoh.Session, fleet: str, vehicle: str, source, rate_hz: float = 20.0,
                 encoding: str = "mono8", fault: Callable[[str], float | None] | None = None) -> None:
        self.key = vehicle_key(fleet, vehicle, "camera")
        self.pub = session.declare_publisher(self.key, congestion_control=zenoh.CongestionControl.DROP, express=True)
        self.fleet, self.vehicle, self.source, self.rate_hz, self.encoding = fleet, vehicle, source, rate_hz, encoding
        self.sent = 0
        self.fault = fault or (lambda kind: None)  # injected camera faults (sitl.faults)
        self.render_s: list[float] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> "CameraPublisher":
        self._thread = threading.Thread(target=self._run, name=f"camera-{self.vehicle}", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread:
            self._thread.join(timeout=5)
        self.pub.undeclare()

    def _publish(self, t: float, image, camera, range_m) -> None:
        msg = frame_message(self.fleet, self.vehicle, t, self.sent, image, camera, range_m, self.encoding)
        self.pub.put(encode(msg))
        self.sent += 1

    def _run(self) -> None:
        start = time.monotonic()
        next_t = start
        while not self._stop.is_set():
            if isinstance(self.source, ReplaySource):
                if self.source.index >= len(self.source.dataset):
                    return
                while self.source.due(time.monotonic() - start):
                    self._publish(*self.source.next())
                time.sleep(0.002)
                continue
            t0 = time.perf_counter()
            out = self.source.frame(time.time())
            self.render_s.append(time.perf_counter() - t0)
            if out is not None and self.fault("camera-blackout") is None:
                if self.fault("garbage-frames") is not None:
                    out = (np.random.default_rng().integers(0, 256, out[0].shape, dtype=np.uint8),) + out[1:]
                self._publish(time.time(), *out)
            next_t += 1.0 / self.rate_hz
            time.sleep(max(0.0, next_t - time.monotonic()))
