"""A real camera as the estimator's frame source: OpenCV's ``VideoCapture`` (a V4L2/USB
device, a GStreamer pipeline or a video file), published on the drone's local bus as the
``wire.CameraFrame`` messages the estimator process reads in SITL (``logicflight camera``;
the publisher is :class:`sitl.sensors.stream.CameraPublisher`).

Images are published grey (8-bit), at the size of the calibration given: a capture of another
size is resized to it, so the intrinsics always describe the published image. Timestamps
(UNIX seconds) are the capture's own: a file's frame position (``CAP_PROP_POS_MSEC``) from
when playback began, played at that pace unless ``realtime`` is off; a device's buffer time
where its backend gives one on the monotonic clock (V4L2), mapped to UNIX time, else the time
the frame was grabbed. A camera gives no range: with ``camera_height: autopilot`` the onboard
service gives the VO's ground-plane depth the autopilot's rangefinder reading or altitude
instead (:mod:`onboard.estimator_process`, ``with_ground``).
"""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np

from onboard.estimation.base import Camera


class CameraSourceError(RuntimeError):
    """The capture could not be opened, or returns frames that cannot be used."""


def source_kind(source: str) -> str:
    """``device`` (an index such as ``0``, or a path under /dev), ``pipeline`` (GStreamer: any
    text with ``!``) or ``file``."""
    if source.isdigit() or source.startswith("/dev/"):
        return "device"
    return "pipeline" if "!" in source else "file"


def open_capture(source: str) -> cv2.VideoCapture:
    """A ``VideoCapture`` of a device index (``0``), a device path (``/dev/video0``), a
    GStreamer pipeline (any text with ``!``) or a video file.

    Raises:
        CameraSourceError: the source does not open (the message says what was tried).
    """
    kind = source_kind(source)
    if kind == "device":
        cap, what = cv2.VideoCapture(int(source) if source.isdigit() else source), f"camera device {source}"
    elif kind == "pipeline":
        cap, what = cv2.VideoCapture(source, cv2.CAP_GSTREAMER), f"GStreamer pipeline {source!r}"
    else:
        if not Path(source).is_file():
            raise CameraSourceError(f"{source}: no such video file or device")
        cap, what = cv2.VideoCapture(source), source
    if not cap.isOpened():
        raise CameraSourceError(f"{what}: OpenCV could not open it")
    return cap


class VideoCaptureSource:
    """The frames of a capture as a self-timed source of ``CameraPublisher``: ``due(now)``
    returns the next frame (blocking for a device, at the file's pace for a file) as
    ``[(t UNIX s, image (H, W) uint8, camera, None)]``; ``done`` once the capture ends.

    Args:
        source: see :func:`open_capture`.
        camera: the calibration of the published images (their width and height included).
        realtime: play a file at its own frame rate (True) or as fast as it decodes.
    """

    def __init__(self, source: str, camera: Camera, realtime: bool = True) -> None:
        if camera.width <= 0 or camera.height <= 0:
            raise ValueError(f"the camera's size must be positive, got {camera.width}×{camera.height}")
        self.source, self.camera, self.realtime = source, camera, realtime
        self.is_file = source_kind(source) == "file"
        self.cap = open_capture(source)
        self.done = False
        self.read = 0
        self._start: float | None = None  # UNIX time of a file's position 0

    def begin(self, now: float) -> None:
        self._start = now

    def due(self, now: float) -> list:
        if self.done:
            return []
        if not self.cap.grab():
            self.done = True
            self.cap.release()
            return []
        grabbed = time.time()
        ok, image = self.cap.retrieve()
        if not ok or image is None or image.size == 0:
            raise CameraSourceError(f"{self.source}: frame {self.read} could not be decoded")
        self.read += 1
        t = self._timestamp(grabbed)
        if self.is_file and self.realtime and t > time.time():
            time.sleep(t - time.time())
        return [(t, self._grey(image), self.camera, None)]

    def _timestamp(self, grabbed: float) -> float:
        pos_s = self.cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0
        if self.is_file:
            if self._start is None:
                self._start = grabbed
            return self._start + pos_s
        mono = time.monotonic()
        if 0.0 < mono - pos_s < 1.0:  # the driver's buffer time on the monotonic clock (V4L2)
            return grabbed - (mono - pos_s)
        return grabbed

    def _grey(self, image: np.ndarray) -> np.ndarray:
        if image.ndim == 3:
            image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY if image.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
        if image.dtype != np.uint8:
            raise CameraSourceError(f"{self.source}: frames are {image.dtype}, 8-bit images are needed")
        if image.shape != (self.camera.height, self.camera.width):
            image = cv2.resize(image, (self.camera.width, self.camera.height), interpolation=cv2.INTER_AREA)
        return image

    def close(self) -> None:
        self.cap.release()
