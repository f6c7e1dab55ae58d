"""Many SITL vehicles at once, one process each (as PX4 SITL runs one binary per instance).

``autopilot="emulator"`` (default): emulated PX4s (:mod:`sitl.vehicle.px4`); instance i
(1-based) has system id i, sends to the companion port ``base_port + i − 1`` (default 14540,
14541, …) and listens on ``vehicle_port + i − 1``. ``autopilot="px4"``: the real PX4 with SIH
(:mod:`sitl.vehicle.px4_sitl`), one ``bin/px4`` per vehicle on PX4's fixed ports: the fleet
claims free PX4 instances k (system id k + 1, companion port 14540 + k; ``configs[i]`` says
which), and starts each vehicle at its start point rounded to what PX4 stores
(``homes_enu_m[i]``, mission frame), flying on ``position_source`` ``mocap`` (default) or ``gps``. Vehicle configs' ``home_lat/lon/alt`` are the mission
origin in both cases. Every child ends when the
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
intrinsics and size (default: :data:`sitl.sensors.camera.DEFAULT_CAMERA`); ``camera_range``
False renders frames without the rangefinder's range (a real camera's).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import time
from dataclasses import replace

import cv2

from sitl.vehicle.px4 import EmulatedPX4, VehicleConfig

AUTOPILOTS = ("emulator", "px4")


def _sensor_publisher(session, fleet: str, name: str, vehicle: EmulatedPX4, seed: int,
                      replay: tuple[str, float] | None, record: str | None, lidar_scene: list | None,
                      camera_model=None, camera_range: bool = True):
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
        source = RenderedSource(pose, renderer, with_range=camera_range)
        camera = renderer.camera
    recorder = on_published = None
    if record is not None:
        from sitl.sensors.recorder import FrameRecorder

        recorder = FrameRecorder(record, camera)
        on_published = lambda t, image, range_m: recorder.add(  # noqa: E731
            t, image, range_m, quad.p.copy(), quad.v.copy(), quad.R.copy())
    return CameraPublisher(session, fleet, name, source, fault=vehicle.fault, on_published=on_published).start(), \
        recorder


def _start_vehicle(config: VehicleConfig, autopilot: str, px4: dict | None):
    """The vehicle, started: an emulated PX4, or PX4 SITL instance ``config.instance − 1`` with
    ``px4`` = {"home": (lat, lon, alt), "position_source": "gps" | "mocap"}."""
    if autopilot == "emulator":
        return EmulatedPX4(config).start()
    from sitl.vehicle.px4_sitl import SIHVehicle

    log_dir = None if config.log_path is None else os.path.dirname(config.log_path)
    return SIHVehicle(config.instance - 1, px4["home"], (config.home_lat, config.home_lon, config.home_alt),
                      params=config.params, log_dir=log_dir, log_path=config.log_path, faults=config.faults,
                      position_source=px4["position_source"], seed=config.seed).start()


def _child(config: VehicleConfig, stop, parent_pid: int, duration_s: float | None,
           camera: tuple[str, str] | None, name: str, replay: tuple[str, float] | None = None,
           record: str | None = None, lidar_scene: list | None = None, camera_model=None,
           autopilot: str = "emulator", px4: dict | None = None, camera_range: bool = True) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops us
    cv2.setNumThreads(1)  # one vehicle of many on this machine: rendering keeps to its own core
    vehicle = _start_vehicle(config, autopilot, px4)
    publisher = session = recorder = None
    if camera is not None:  # (fleet, endpoint): the camera (rendered at 20 Hz or replayed) or the LiDAR
        from wire.session import SessionConfig, open_session

        fleet, endpoint = camera  # a local bus, as on the drone: the sensor listens, the service connects
        session = open_session(SessionConfig(mode="peer", listen=[endpoint]))
        publisher, recorder = _sensor_publisher(session, fleet, name, vehicle, config.seed, replay, record,
                                                lidar_scene, camera_model, camera_range)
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
    """``count`` vehicles in child processes; ``with Fleet(...)`` stops them all on exit.

    Raises:
        ValueError: inconsistent options, or an autopilot not in :data:`AUTOPILOTS`.
        sitl.vehicle.px4_sitl.PX4NotFound: ``autopilot="px4"`` and no PX4 SITL build.
        RuntimeError: ``autopilot="px4"`` and fewer than ``count`` PX4 instances free.
    """

    def __init__(self, count: int, base_port: int = 14540, vehicle_port: int = 18570,
                 template: VehicleConfig | None = None, spacing_m: float = 2.0,
                 duration_s: float | None = None, log_dir: str | None = None,
                 camera: tuple[str, list[str]] | None = None, starts: list[tuple[float, float, float]] | None = None,
                 names: list[str] | None = None, faults: dict[str, tuple] | None = None,
                 camera_replay: list[tuple[str, float]] | None = None,
                 camera_record: list[str] | None = None, lidar_scene: list | None = None,
                 camera_model=None, autopilot: str = "emulator", position_source: str = "mocap",
                 camera_range: bool = True) -> None:
        if count < 1:
            raise ValueError("count must be at least 1")
        if autopilot not in AUTOPILOTS:
            raise ValueError(f"autopilot must be one of {', '.join(AUTOPILOTS)}, got {autopilot!r}")
        template = template or VehicleConfig()
        starts = starts or [(spacing_m * i, 0.0, 0.0) for i in range(count)]
        self.names = names or [f"d{i}" for i in range(1, count + 1)]
        self.autopilot = autopilot
        faults = faults or {}
        self._locks: list = []
        homes: list = [None] * count
        self.homes_enu_m = [tuple(float(x) for x in s) for s in starts]
        if autopilot == "px4":
            from sitl.vehicle.px4_sitl import OFFBOARD_PORT, POSITION_SOURCES, claim_instances, find_px4, px4_home

            if position_source not in POSITION_SOURCES:
                raise ValueError(f"position_source must be one of {', '.join(POSITION_SOURCES)}, "
                                 f"got {position_source!r}")
            find_px4()  # fails here, with how to get one, before anything starts
            claimed = claim_instances(count)
            self._locks = [lock for _, lock in claimed]
            origin = (template.home_lat, template.home_lon, template.home_alt)
            for i, start in enumerate(starts):
                home, home_enu = px4_home(origin, start)
                homes[i] = {"home": home, "position_source": position_source}
                self.homes_enu_m[i] = tuple(float(x) for x in home_enu)
            instances = [k + 1 for k, _ in claimed]  # VehicleConfig counts from 1
            ports = [OFFBOARD_PORT + k for k, _ in claimed]
        else:
            instances = list(range(1, count + 1))
            ports = [base_port + i for i in range(count)]
        self.configs = [replace(template, instance=inst, companion_port=port, port=vehicle_port + i - 1,
                                start_enu_m=tuple(starts[i - 1]), seed=template.seed + i,
                                faults=tuple(faults.get(self.names[i - 1], ())),
                                log_path=None if log_dir is None else f"{log_dir}/vehicle{i}.csv")
                        for i, inst, port in zip(range(1, count + 1), instances, ports)]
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
                                                           lidar_scene, camera_model, autopilot, homes[i],
                                                           camera_range),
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
            if p.pid is None:  # never started
                continue
            p.join(timeout_s + (10.0 if self.autopilot == "px4" else 0.0))  # PX4 takes seconds to stop
            if p.is_alive():
                p.terminate()
                p.join(1.0)
        for lock in self._locks:
            lock.close()
        self._locks = []
