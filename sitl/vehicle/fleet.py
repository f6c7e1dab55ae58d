"""Many emulated vehicles at once, one process each (as PX4 SITL runs one binary per instance).

Instance i (1-based) has system id i, sends to the companion port ``base_port + i − 1``
(default 14540, 14541, …) and listens on ``18570 + i − 1``. Every child ends when the
parent asks, when the parent dies (it watches its parent's pid), or after ``duration_s``. With ``camera = (fleet,
[endpoint per vehicle])`` each vehicle also publishes its rendered downward camera at 20 Hz
on ``<fleet>/v/<name>/camera`` from a Zenoh peer listening on its own endpoint (the
drone's local bus; names default to d1, d2, …); ``camera_replay`` plays a recorded dataset
per vehicle instead (``(folder, offset_s)``: :class:`sitl.sensors.stream.ReplaySource`), and
``camera_record`` writes what each camera publishes, with the vehicle's true state, as a
EuRoC dataset per vehicle (:class:`sitl.sensors.recorder.FrameRecorder`). With
``lidar_scene`` (boxes, :func:`sitl.sensors.lidar.arena_boxes`) each vehicle publishes its
LiDAR's sweeps at 10 Hz on ``<fleet>/v/<name>/lidar`` instead of camera frames;
``camera_model`` (an ``onboard.estimation.base.Camera``) sets the rendered camera's
intrinsics and size (default: :data:`sitl.sensors.camera.DEFAULT_CAMERA`).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import time
from dataclasses import replace

import cv2

from sitl.vehicle.px4 import EmulatedPX4, VehicleConfig


def _sensor_publisher(session, fleet: str, name: str, vehicle: EmulatedPX4, seed: int,
                      replay: tuple[str, float] | None, record: str | None, lidar_scene: list | None,
                      camera_model=None):
    """The vehicle's sensor on its bus, started: (publisher, recorder or None)."""
    from sitl.sensors.stream import CameraPublisher, LidarPublisher, RenderedSource, ReplaySource

    quad = vehicle.quad
    pose = lambda: (quad.p.copy(), quad.R.copy())  # noqa: E731
    if lidar_scene is not None:
        from sitl.sensors.lidar import drone_lidar

        return LidarPublisher(session, fleet, name, pose, drone_lidar(lidar_scene), fault=vehicle.fault,
                              seed=seed).start(), None
    if replay is not None:
        from profiling.datasets import open_dataset

        source = ReplaySource(open_dataset(replay[0]), offset_s=replay[1])
        camera = source.dataset.camera
    else:
        from sitl.sensors.camera import DEFAULT_CAMERA, DownwardCamera

        renderer = DownwardCamera(camera=camera_model or DEFAULT_CAMERA, seed=seed)
        source = RenderedSource(pose, renderer)
        camera = renderer.camera
    recorder = on_published = None
    if record is not None:
        from sitl.sensors.recorder import FrameRecorder

        recorder = FrameRecorder(record, camera)
        on_published = lambda t, image, range_m: recorder.add(  # noqa: E731
            t, image, range_m, quad.p.copy(), quad.v.copy(), quad.R.copy())
    return CameraPublisher(session, fleet, name, source, fault=vehicle.fault, on_published=on_published).start(), \
        recorder


def _child(config: VehicleConfig, stop, parent_pid: int, duration_s: float | None,
           camera: tuple[str, str] | None, name: str, replay: tuple[str, float] | None = None,
           record: str | None = None, lidar_scene: list | None = None, camera_model=None) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops us
    cv2.setNumThreads(1)  # one emulator of many on this machine: rendering keeps to its own core
    vehicle = EmulatedPX4(config).start()
    publisher = session = recorder = None
    if camera is not None:  # (fleet, endpoint): the camera (rendered at 20 Hz or replayed) or the LiDAR
        from wire.session import SessionConfig, open_session

        fleet, endpoint = camera  # a local bus, as on the drone: the sensor listens, the service connects
        session = open_session(SessionConfig(mode="peer", listen=[endpoint]))
        publisher, recorder = _sensor_publisher(session, fleet, name, vehicle, config.seed, replay, record,
                                                lidar_scene, camera_model)
    end = None if duration_s is None else time.monotonic() + duration_s
    try:
        while not stop.is_set() and os.getppid() == parent_pid and (end is None or time.monotonic() < end):
            time.sleep(0.1)
    finally:
        if publisher is not None:
            publisher.stop()
            session.close()
        if recorder is not None:
            recorder.close()
        vehicle.stop()


class Fleet:
    """``count`` vehicles in child processes; ``with Fleet(...)`` stops them all on exit."""

    def __init__(self, count: int, base_port: int = 14540, vehicle_port: int = 18570,
                 template: VehicleConfig | None = None, spacing_m: float = 2.0,
                 duration_s: float | None = None, log_dir: str | None = None,
                 camera: tuple[str, list[str]] | None = None, starts: list[tuple[float, float, float]] | None = None,
                 names: list[str] | None = None, faults: dict[str, tuple] | None = None,
                 camera_replay: list[tuple[str, float]] | None = None,
                 camera_record: list[str] | None = None, lidar_scene: list | None = None,
                 camera_model=None) -> None:
        if count < 1:
            raise ValueError("count must be at least 1")
        template = template or VehicleConfig()
        starts = starts or [(spacing_m * i, 0.0, 0.0) for i in range(count)]
        self.names = names or [f"d{i}" for i in range(1, count + 1)]
        faults = faults or {}
        self.configs = [replace(template, instance=i, companion_port=base_port + i - 1, port=vehicle_port + i - 1,
                                start_enu_m=tuple(starts[i - 1]), seed=template.seed + i,
                                faults=tuple(faults.get(self.names[i - 1], ())),
                                log_path=None if log_dir is None else f"{log_dir}/vehicle{i}.csv")
                        for i in range(1, count + 1)]
        ctx = mp.get_context("spawn")
        self._stop = ctx.Event()
        for what, per_vehicle in (("camera_replay", camera_replay), ("camera_record", camera_record)):
            if per_vehicle is not None and (camera is None or lidar_scene is not None or len(per_vehicle) != count):
                raise ValueError(f"{what} needs the camera (no lidar_scene) and one entry per vehicle ({count})")
        if lidar_scene is not None and camera is None:
            raise ValueError("lidar_scene needs the sensor bus endpoints (camera=(fleet, endpoints))")
        self.processes = [ctx.Process(target=_child, args=(c, self._stop, os.getpid(), duration_s,
                                                           None if camera is None else (camera[0], camera[1][i]), name,
                                                           None if camera_replay is None else camera_replay[i],
                                                           None if camera_record is None else camera_record[i],
                                                           lidar_scene, camera_model),
                                      name=f"px4-sitl-{c.instance}", daemon=True)
                          for i, (c, name) in enumerate(zip(self.configs, self.names))]

    def __enter__(self) -> "Fleet":
        for p in self.processes:
            p.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def alive(self) -> int:
        return sum(p.is_alive() for p in self.processes)

    def stop(self, timeout_s: float = 5.0) -> None:
        self._stop.set()
        for p in self.processes:
            p.join(timeout_s)
            if p.is_alive():
                p.terminate()
                p.join(1.0)
