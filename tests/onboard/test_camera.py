"""A real camera's frames on the drone's bus: a recorded video file through OpenCV's
VideoCapture, published as the estimator reads them in SITL."""

import subprocess
import sys
import time

import cv2
import numpy as np
import pytest

from onboard.camera import CameraSourceError, VideoCaptureSource
from onboard.estimation.base import Camera
from onboard.estimation.wire_frames import sensor_frame
from sitl.ports import free_tcp_endpoint
from sitl.sensors.camera import DownwardCamera
from sitl.sensors.stream import CameraPublisher
from onboard.vehicle.frames import camera_pose
from wire.keys import vehicle_key
from wire.messages import CameraFrame, decode
from wire.session import SessionConfig, open_session

CAMERA = Camera(fx=190.0, fy=190.0, cx=159.5, cy=119.5, width=320, height=240)
FPS = 20.0


def _video(path, count: int, size=(320, 240)) -> list[np.ndarray]:
    """An MJPEG AVI of the rendered ground seen while flying east; its frames, as written."""
    cam = DownwardCamera(camera=Camera(fx=190.0 * size[0] / 320, fy=190.0 * size[0] / 320, cx=size[0] / 2 - 0.5,
                                       cy=size[1] / 2 - 0.5, width=size[0], height=size[1]), noise_grey=0.0)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), FPS, size, isColor=False)
    frames = []
    for i in range(count):
        image = cam.render(camera_pose(np.array([0.02 * i, 0.0, 1.5]), np.eye(3)))
        writer.write(image)
        frames.append(image)
    writer.release()
    return frames


def _publish_all(source) -> list[CameraFrame]:
    ep = free_tcp_endpoint()
    bus = open_session(SessionConfig(mode="peer", listen=[ep]))  # the camera's side listens
    reader = open_session(SessionConfig(mode="peer", connect=[ep]))  # the estimator's connects
    got = []
    sub = reader.declare_subscriber(vehicle_key("f", "d1", "camera"), lambda s: got.append(bytes(s.payload.to_bytes())))
    time.sleep(0.5)  # the subscription reaches the publisher's side
    pub = CameraPublisher(bus, "f", "d1", source).start()
    try:
        end = time.monotonic() + 20
        while not source.done and time.monotonic() < end:
            time.sleep(0.05)
        time.sleep(0.3)
    finally:
        pub.stop()
        sub.undeclare()
        reader.close()
        bus.close()
    return [decode(b, CameraFrame)[0] for b in got]


def test_a_video_file_is_published_frame_by_frame_at_its_pace(tmp_path):
    written = _video(tmp_path / "flight.avi", 30)
    source = VideoCaptureSource(str(tmp_path / "flight.avi"), CAMERA)
    messages = _publish_all(source)
    assert len(messages) == 30 and [m.seq for m in messages] == list(range(30))
    t = np.array([m.t for m in messages])
    np.testing.assert_allclose(np.diff(t), 1.0 / FPS, atol=1e-3)  # the file's own frame times
    assert abs(t[0] - time.time()) < 30
    for m, image in zip(messages, written):
        f = sensor_frame(m)
        assert f.image.shape == (240, 320) and f.camera.fx == 190.0 and f.range_m is None
        assert np.abs(f.image.astype(int) - image).mean() < 4  # MJPEG's loss only


def test_frames_of_another_size_are_resized_to_the_calibration(tmp_path):
    _video(tmp_path / "big.avi", 5, size=(640, 480))
    source = VideoCaptureSource(str(tmp_path / "big.avi"), CAMERA, realtime=False)
    frames = []
    while not source.done:
        frames += source.due(time.time())
    assert len(frames) == 5 and all(image.shape == (240, 320) and image.dtype == np.uint8
                                    for _, image, _, _ in frames)


def test_a_source_that_is_not_there_is_named(tmp_path):
    with pytest.raises(CameraSourceError, match="nope.mp4: no such video file or device"):
        VideoCaptureSource(str(tmp_path / "nope.mp4"), CAMERA)
    (tmp_path / "junk.avi").write_bytes(b"not a video" * 100)
    with pytest.raises(CameraSourceError, match="junk.avi: OpenCV could not open it"):
        VideoCaptureSource(str(tmp_path / "junk.avi"), CAMERA)


def test_the_camera_command_publishes_a_file_and_checks_its_options(tmp_path):
    _video(tmp_path / "flight.avi", 10)
    base = [sys.executable, "-m", "logicflight", "camera", str(tmp_path / "flight.avi"), "--vehicle", "d1"]
    ok = base + ["--intrinsics", "190,190,159.5,119.5", "--size", "320,240", "--listen", free_tcp_endpoint()]
    r = subprocess.run(ok, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "10 frames published (the video ended)" in r.stdout, r.stdout + r.stderr
    r = subprocess.run(base + ["--intrinsics", "190,190,159.5", "--size", "320,240"], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and "--intrinsics takes 4 comma-separated numbers" in r.stderr
    r = subprocess.run(ok + ["--distortion", "0.1,nan,0,0"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--distortion takes 4 or 5" in r.stderr
