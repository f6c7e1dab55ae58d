"""Sensor frames leave the simulator as a driver's would: over Zenoh, time-triggered.

``CameraPublisher`` publishes ``wire.CameraFrame`` on ``<fleet>/v/<id>/camera`` from a
*source*: :class:`RenderedSource` renders the downward camera at the vehicle's true pose
(taken from the emulator at the frame's time) at a fixed rate, :class:`ReplaySource` plays a
logged dataset (EuRoC / TUM / KITTI via the profiling readers) at its own timestamps, shifted
by an offset (a recorded flight replayed into a new one); a real camera's source is
:class:`onboard.camera.VideoCaptureSource`. Congestion control DROP: a late
frame is worth less than the next one. Camera faults (blackout, garbage) act on both.
``LidarPublisher`` publishes ``wire.LidarScan`` sweeps of :class:`sitl.sensors.lidar.SimulatedLidar`
on ``<fleet>/v/<id>/lidar`` the same way.
"""

from __future__ import annotations

import threading
import time
from typing import Callable

import cv2
import numpy as np
import zenoh

from onboard.estimation.base import Camera
from onboard.vehicle.frames import body_pose
from profiling.datasets.base import Dataset
from sitl.sensors.camera import DownwardCamera, camera_pose
from sitl.sensors.lidar import SimulatedLidar
from wire.keys import vehicle_key
from wire.messages import CameraFrame, LidarScan, encode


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
    """The downward camera at a vehicle's true pose; ``pose()`` gives (p ENU, R body→world).
    ``with_range``: the frames carry the rangefinder's range along the optical axis (False:
    none, as a real camera's)."""

    def __init__(self, pose: Callable[[], tuple[np.ndarray, np.ndarray]], renderer: DownwardCamera | None = None,
                 seed: int = 0, with_range: bool = True) -> None:
        self.pose, self.renderer = pose, renderer or DownwardCamera(seed=seed)
        self.rng = np.random.default_rng(seed)
        self.with_range = with_range

    def frame(self, t: float):
        """(image, camera, range m) at the vehicle's pose now, or None (camera not facing down)."""
        p, R = self.pose()
        if p[2] <= 0.05:  # on the ground: the camera sees nothing useful
            p = np.array([p[0], p[1], 0.05])
        T = camera_pose(p, R)
        if T[2, 2] >= 0:
            return None
        return (self.renderer.render(T, self.rng), self.renderer.camera,
                self.renderer.range_to_ground(T) if self.with_range else None)


REPLAY_MAX_LATE_S = 0.25
"""A replayed frame this much behind its send time is skipped, as a camera drops frames (a
replay joined late, or a publisher held up)."""


class ReplaySource:
    """A logged sequence at its own timestamps: frame i is sent at UNIX time
    ``timestamps[i] + offset_s`` with that time in the message. ``offset_s`` None: played
    from the publisher's start at the logged pace, the messages keeping the logged times."""

    def __init__(self, dataset: Dataset, offset_s: float | None = None) -> None:
        self.dataset, self.offset_s = dataset, offset_s
        self.index, self.skipped = 0, 0
        self._pace = 0.0 if offset_s is None else float(offset_s)  # send time = timestamp + pace

    @property
    def done(self) -> bool:
        return self.index >= len(self.dataset)

    def begin(self, now: float) -> None:
        if self.offset_s is None:
            self._pace = now - float(self.dataset.timestamps[0])

    def due(self, now: float) -> list:
        """The frames due by UNIX time ``now``: [(t, image, camera, range_m)]; those more than
        REPLAY_MAX_LATE_S late are skipped unread."""
        out = []
        ts = self.dataset.timestamps
        while not self.done and ts[self.index] + self._pace <= now:
            if ts[self.index] + self._pace < now - REPLAY_MAX_LATE_S:
                self.skipped += 1
            else:
                f = self.dataset.load(self.index)
                t = f.t_s + (0.0 if self.offset_s is None else self.offset_s)
                out.append((t, f.image, f.camera or self.dataset.camera, f.range_m))
            self.index += 1
        return out


class SensorPublisher:
    """A thread that publishes one sensor's messages on ``<fleet>/v/<id>/<topic>`` at
    ``rate_hz`` (``start()`` / ``stop()``; ``sent`` counts them); subclasses make each
    message in ``_tick()``. ``fault(kind)``: the value of an injected sensor fault now, or
    None (:mod:`sitl.faults`)."""

    topic = ""

    def __init__(self, session: zenoh.Session, fleet: str, vehicle: str, rate_hz: float,
                 fault: Callable[[str], float | None] | None = None) -> None:
        self.key = vehicle_key(fleet, vehicle, self.topic)
        self.pub = session.declare_publisher(self.key, congestion_control=zenoh.CongestionControl.DROP, express=True)
        self.fleet, self.vehicle, self.rate_hz = fleet, vehicle, rate_hz
        self.sent = 0
        self.fault = fault or (lambda kind: None)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> "SensorPublisher":
        self._thread = threading.Thread(target=self._run, name=f"{self.topic}-{self.vehicle}", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread:
            self._thread.join(timeout=5)
        self.pub.undeclare()

    def _put(self, message) -> None:
        self.pub.put(encode(message))
        self.sent += 1

    def _tick(self) -> None:
        raise NotImplementedError

    def _run(self) -> None:
        next_t = time.monotonic()
        while not self._stop.is_set():
            self._tick()
            next_t += 1.0 / self.rate_hz
            time.sleep(max(0.0, next_t - time.monotonic()))


class CameraPublisher(SensorPublisher):
    """Publishes a camera source's frames (rendered at ``rate_hz``, or replayed at their times).

    ``encoding``: ``mono8`` (raw, the default: the drone's own bus has the bandwidth, and
    neither side spends 1–2 ms per frame on a codec) or ``jpeg`` / ``png`` for thin links.
    ``on_published(t, image, range_m)``: called with every frame sent (a recorder).
    """

    topic = "camera"

    def __init__(self, session: zenoh.Session, fleet: str, vehicle: str, source, rate_hz: float = 20.0,
                 encoding: str = "mono8", fault: Callable[[str], float | None] | None = None,
                 on_published: Callable[[float, np.ndarray, float | None], None] | None = None) -> None:
        super().__init__(session, fleet, vehicle, rate_hz, fault)
        self.source, self.encoding, self.on_published = source, encoding, on_published

    def _publish(self, t: float, image, camera, range_m) -> None:
        """Send one frame, as the injected camera faults leave it."""
        if self.fault("camera-blackout") is not None:
            return
        if self.fault("garbage-frames") is not None:
            image = np.random.default_rng().integers(0, 256, image.shape, dtype=np.uint8)
        self._put(frame_message(self.fleet, self.vehicle, t, self.sent, image, camera, range_m, self.encoding))
        if self.on_published is not None:
            self.on_published(t, image, range_m)

    def _tick(self) -> None:
        out = self.source.frame(time.time())
        if out is not None:
            self._publish(time.time(), *out)

    def _run(self) -> None:
        if not hasattr(self.source, "due"):  # rendered: time-triggered at rate_hz
            return super()._run()
        # self-timed (a replay, a real camera: onboard.camera.VideoCaptureSource): its frames when due
        self.source.begin(time.time())
        while not self._stop.is_set() and not self.source.done:
            for frame in self.source.due(time.time()):
                self._publish(*frame)
            time.sleep(0.002)


def scan_message(fleet: str, vehicle: str, t: float, seq: int, points: np.ndarray) -> LidarScan:
    """(N, 3) points (m, sensor frame) as a LidarScan (float32)."""
    pts = np.ascontiguousarray(points, dtype="<f4")
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"expected (N, 3) points, got shape {pts.shape}")
    return LidarScan(fleet=fleet, vehicle=vehicle, t=float(t), seq=seq, count=len(pts), points=pts.tobytes())


class LidarPublisher(SensorPublisher):
    """Publishes a simulated LiDAR's sweeps at the vehicle's true pose (``pose()`` gives p ENU
    and R body → world; the sensor sits at the body origin, axes FLU) at ``rate_hz``. The
    camera faults act on it too: ``camera-blackout`` sends nothing, ``garbage-frames``
    sends points scattered at random."""

    topic = "lidar"

    def __init__(self, session: zenoh.Session, fleet: str, vehicle: str,
                 pose: Callable[[], tuple[np.ndarray, np.ndarray]], lidar: SimulatedLidar, rate_hz: float = 10.0,
                 fault: Callable[[str], float | None] | None = None, seed: int = 0) -> None:
        super().__init__(session, fleet, vehicle, rate_hz, fault)
        self.pose, self.lidar = pose, lidar
        self.rng = np.random.default_rng(seed)

    def _tick(self) -> None:
        if self.fault("camera-blackout") is not None:
            return
        t = time.time()
        points = self.lidar.scan(body_pose(*self.pose()), self.rng)
        if self.fault("garbage-frames") is not None:
            points = self.rng.uniform(-self.lidar.max_range_m, self.lidar.max_range_m, points.shape)
        self._put(scan_message(self.fleet, self.vehicle, t, self.sent, points))
