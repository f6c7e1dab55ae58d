"""Camera frames over Zenoh (rendered at the vehicle's pose, or replayed), and the simulated LiDAR."""

import time

import msgpack
import numpy as np
import pytest

from onboard.estimation import LidarOdometry, SensorFrame
from onboard.estimation.base import Camera
from onboard.estimation.wire_frames import sensor_frame
from profiling.datasets import open_dataset
from sitl.sensors.lidar import SimulatedLidar
from sitl.ports import free_tcp_endpoint
from sitl.sensors.stream import CameraPublisher, RenderedSource, ReplaySource, frame_message
from sitl.vehicle.dynamics import Quadrotor
from tests.data import TUM, data
from wire.keys import vehicle_key
from wire.messages import CameraFrame, decode, encode
from wire.session import SessionConfig, open_session


@pytest.fixture()
def sessions():
    ep = free_tcp_endpoint()
    router = open_session(SessionConfig(mode="router", listen=[ep]))
    client = open_session(SessionConfig(mode="client", connect=[ep]))
    yield router, client
    client.close()
    router.close()


def _collect(session, key):
    got = []
    sub = session.declare_subscriber(key, lambda s: got.append((time.monotonic(), bytes(s.payload.to_bytes()))))
    return got, sub


def test_rendered_camera_at_20_hz_over_zenoh(sessions):
    router, client = sessions
    quad = Quadrotor(p0=np.array([0.3, -0.2, 1.5]))
    got, sub = _collect(router, vehicle_key("f", "d1", "camera"))
    pub = CameraPublisher(client, "f", "d1", RenderedSource(lambda: (quad.p.copy(), quad.R.copy()))).start()
    time.sleep(2.2)
    pub.stop()
    sub.undeclare()
    frames = [decode(b, CameraFrame)[0] for _, b in got]
    assert all(f is not None for f in frames)
    arrivals = np.array([t for t, _ in got])
    rate = (len(arrivals) - 1) / (arrivals[-1] - arrivals[0])
    assert 18.0 < rate < 21.0, rate
    f = sensor_frame(frames[-1])
    assert f.image.shape == (480, 640) and f.camera.fx == 380.0 and abs(f.range_m - 1.5) < 1e-6
    assert f.image.std() > 20  # the textured ground, not a blank frame
    assert [m.seq for m in frames] == list(range(frames[0].seq, frames[0].seq + len(frames)))


def test_replay_plays_a_logged_sequence_at_its_own_timestamps(sessions):
    router, client = sessions
    d = open_dataset(data(TUM))
    got, sub = _collect(router, vehicle_key("f", "d2", "camera"))
    start = time.monotonic()
    source = ReplaySource(d)
    pub = CameraPublisher(client, "f", "d2", source).start()  # raw mono8, as the flights publish
    pub._thread.join(timeout=10)
    pub.stop()
    time.sleep(0.3)
    sub.undeclare()
    frames = [decode(b, CameraFrame)[0] for _, b in got]
    # every frame arrives, or was skipped as a camera drops a frame held up past
    # REPLAY_MAX_LATE_S (a busy machine: a few at most)
    assert len(frames) + source.skipped == len(d) and source.skipped <= 0.1 * len(d), (len(frames), source.skipped)
    sent = [m.t for m in frames]
    assert np.allclose(sent, [t for t in d.timestamps if np.min(np.abs(np.array(sent) - t)) < 1e-9])
    assert frames[0].t == d.timestamps[0] or source.skipped  # the logged times travel with the frames
    span = got[-1][0] - start
    assert abs(span - (d.timestamps[-1] - d.timestamps[0])) < 0.3  # played in real time
    first = sensor_frame(frames[0])
    assert np.array_equal(first.image, d.load(0).image)  # raw: lossless
    assert first.camera.distortion[0] == pytest.approx(0.2624)


def test_simulated_lidar_hits_the_ground_and_the_boxes():
    box = (np.array([4.0, -1.0, 0.0]), np.array([5.0, 1.0, 3.0]))
    lidar = SimulatedLidar(boxes=[box], ground_roughness_m=0.0, noise_m=0.0)
    T = np.eye(4)
    T[2, 3] = 1.5
    pts = lidar.scan(T)
    world = pts + T[:3, 3]
    on_ground = np.abs(world[:, 2]) < 1e-9
    on_box = (np.abs(world[:, 0] - 4.0) < 1e-9) & (np.abs(world[:, 1]) <= 1.0 + 1e-9) & (world[:, 2] <= 3.0 + 1e-9)
    assert np.all(on_ground | on_box) and on_box.sum() > 100
    ahead = (np.abs(np.arctan2(pts[:, 1], pts[:, 0])) < np.radians(5)) & (pts[:, 2] > -1.0)
    assert np.allclose(pts[ahead, 0], 4.0)  # nothing seen through the box


def test_kiss_icp_follows_simulated_scans():
    """Known limitation: on synthetic scenes kiss-icp under-estimates the first metres; it
    must still follow within 20 % of the distance travelled."""
    rng = np.random.default_rng(0)
    boxes = []
    for _ in range(40):
        c = rng.uniform(-25, 25, 2)
        if np.linalg.norm(c) > 4:
            s, h = rng.uniform(0.5, 3, 2), rng.uniform(1, 5)
            boxes.append((np.array([c[0] - s[0], c[1] - s[1], 0]), np.array([c[0] + s[0], c[1] + s[1], h])))
    lidar = SimulatedLidar(beams=64, azimuth_step_deg=0.5, boxes=boxes)
    odom = LidarOdometry(["v0.5"])
    for k in range(20):
        yaw = 0.02 * k
        T = np.eye(4)
        T[:3, :3] = [[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]]
        T[:3, 3] = [0.1 * k * (k > 2), 0.02 * k, 1.5]
        if k == 0:
            T0 = T.copy()
        est = odom.estimate(SensorFrame(t_s=0.1 * k, points_m=lidar.scan(T, rng)), "v0.5")
        assert est.valid
    truth = np.linalg.inv(T0) @ T
    travelled = np.linalg.norm(truth[:3, 3])
    assert np.linalg.norm(est.T_world_sensor[:3, 3] - truth[:3, 3]) < 0.2 * travelled


@pytest.mark.parametrize("encoding", ["mono8", "png", "jpeg"])
def test_frame_encodings_round_trip(encoding):
    image = np.random.default_rng(0).integers(0, 256, (48, 64), dtype=np.uint8)
    msg = frame_message("f", "d1", 12.5, 3, image, Camera(50.0, 50.0, 31.5, 23.5, 64, 48), 1.2, encoding)
    back, error = decode(encode(msg), CameraFrame)
    assert error is None and back.encoding == encoding
    frame = sensor_frame(back)
    assert frame.image.shape == (48, 64) and frame.t_s == 12.5 and frame.range_m == pytest.approx(1.2)
    if encoding != "jpeg":  # lossless
        assert np.array_equal(frame.image, image)


def test_mono8_frame_of_the_wrong_size_is_refused():
    image = np.zeros((48, 64), np.uint8)
    doc = msgpack.unpackb(encode(frame_message("f", "d1", 0.0, 0, image, Camera(50.0, 50.0, 31.5, 23.5, 64, 48))))
    doc["body"]["image"] = doc["body"]["image"][:-1]  # forged: one byte short of 64 × 48
    back, error = decode(msgpack.packb(doc, use_bin_type=True), CameraFrame)
    assert back is None and "field image" in error and "3072 bytes, got 3071" in error
    with pytest.raises(ValueError, match="uint8 grey image"):
        frame_message("f", "d1", 0.0, 0, np.zeros((48, 64, 3), np.uint8), Camera(50.0, 50.0, 31.5, 23.5, 64, 48))


def test_lidar_sweeps_at_10_hz_over_zenoh_and_the_camera_faults_act_on_them(sessions):
    from sitl.sensors.lidar import arena_boxes, drone_lidar
    from sitl.sensors.stream import LidarPublisher
    from wire.messages import LidarScan

    router, client = sessions
    lidar = drone_lidar(arena_boxes(np.array([-2.0, -2.0, 0.0]), np.array([2.0, 2.0, 2.0])))
    faults = {"now": None}
    got, sub = _collect(router, vehicle_key("f", "d1", "lidar"))
    pub = LidarPublisher(client, "f", "d1", lambda: (np.array([0.0, 0.0, 1.0]), np.eye(3)), lidar,
                         fault=lambda kind: 1.0 if kind == faults["now"] else None).start()
    time.sleep(1.25)
    faults["now"] = "camera-blackout"
    time.sleep(0.5)
    n_clean = len(got)
    faults["now"] = "garbage-frames"
    time.sleep(0.35)
    pub.stop()
    sub.undeclare()
    scans = [decode(b, LidarScan)[0] for _, b in got]
    assert all(s is not None for s in scans)
    arrivals = np.array([t for t, _ in got[:n_clean]])
    assert 9.0 < (len(arrivals) - 1) / (arrivals[-1] - arrivals[0]) < 11.0  # 10 Hz, nothing in the blackout
    assert arrivals[-1] - arrivals[0] < 1.3
    clean, garbage = scans[n_clean - 1].array(), scans[-1].array()
    assert clean.shape == (5760, 3) and np.abs(clean).max() < 20.0
    world = clean + [0.0, 0.0, 1.0]
    assert np.all(world[:, 2] > -0.2) and np.all(np.abs(world[:, :2]) <= 3.5 + 0.2 + 1e-6)  # inside the arena
    assert np.abs(garbage).max() > 10.0  # scattered at random, not the arena


def test_the_arena_keeps_the_workspace_free_and_is_closed():
    from sitl.sensors.lidar import arena_boxes, drone_lidar

    lo, hi = np.array([-2.0, -2.0, 0.0]), np.array([2.0, 2.0, 2.0])
    boxes = arena_boxes(lo, hi)
    assert len(boxes) == 5 + 16
    for a, b in boxes[5:]:  # the clutter: nowhere within 0.6 m of the workspace's footprint
        assert np.any(b[:2] <= lo[:2] - 0.6) or np.any(a[:2] >= hi[:2] + 0.6)
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, 1.0]
    assert len(drone_lidar(boxes).scan(T)) == 5760  # walls, floor and ceiling: every ray returns


def test_a_simulated_lidar_flight_reads_back_as_kitti(tmp_path):
    from profiling.datasets import open_dataset
    from sitl.sensors.recorder import record_lidar_flight

    d = open_dataset(record_lidar_flight(tmp_path / "l", scans=12, seed=2), sensor="lidar")
    assert len(d) == 12 and d.sensor == "lidar"
    assert np.allclose(np.diff(d.timestamps), 0.1)
    assert d.load(4).points_m.shape == (5760, 3)
    assert np.all(np.abs(d.ground_truth.positions[:, :2]) < 2.0)  # within the workspace
    odom = LidarOdometry(["v0.4/r20"])
    odom.reset(d.ground_truth.T[0])
    est = [odom.estimate(f, "v0.4/r20") for f in d.frames()]
    assert all(e.valid for e in est)
    assert np.abs(est[-1].position_m - d.ground_truth.T[-1][:3, 3]).max() < 0.1
