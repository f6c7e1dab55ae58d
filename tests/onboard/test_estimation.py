"""The anytime estimators on real data: VO (RGB-D, monocular, stereo) and kiss-icp."""

import numpy as np
import pytest

from onboard.estimation import LidarOdometry, SensorFrame, SettingError, VisualOdometry
from profiling.datasets import open_dataset
from profiling.metrics import trajectory_errors
from tests.data import EUROC, KITTI, TUM, data


def _run(d, vo, settings):
    vo.reset(d.ground_truth.at([d.timestamps[0]])[0])
    ts, Ts, results = [], [], []
    for i, frame in enumerate(d.frames()):
        e = vo.estimate(frame, settings[i % len(settings)])
        results.append(e)
        if e.valid:
            ts.append(e.t_s)
            Ts.append(e.T_world_sensor)
    return np.array(ts), np.array(Ts), results


def test_vo_tracks_tum_rgbd():
    d = open_dataset(data(TUM))
    vo = VisualOdometry(d.camera, "rgbd", ["50", "200"])
    ts, Ts, results = _run(d, vo, ["200"])
    err = trajectory_errors(ts, Ts, d.ground_truth)
    assert len(ts) == len(d)  # every frame tracked through ~97° of rotation in 1.6 s
    assert err.ate_m < 0.05, err.ate_m  # 0.020 m measured; the camera moves 0.15 m
    assert all(r.compute_s > 0 and r.features > 0 for r in results)


def test_switching_settings_every_frame_keeps_tracking():
    d = open_dataset(data(TUM))
    vo = VisualOdometry(d.camera, "rgbd", ["50", "100", "400"])
    ts, Ts, results = _run(d, vo, ["400", "50", "100"])
    assert len(ts) == len(d)
    assert [r.setting for r in results[:3]] == ["400", "50", "100"]
    assert max(r.features for r in results[1::3]) <= 50  # capped when switched down
    assert trajectory_errors(ts, Ts, d.ground_truth).ate_m < 0.05


def test_monocular_vo_on_kitti_with_similarity_alignment():
    d = open_dataset(data(KITTI))
    vo = VisualOdometry(d.camera, "mono", ["100"])
    ts, Ts, _ = _run(d, vo, ["100"])
    err = trajectory_errors(ts, Ts, d.ground_truth, similarity=True)
    path = np.linalg.norm(np.diff(d.ground_truth.positions, axis=0), axis=1).sum()
    assert len(ts) >= 0.8 * len(d)
    assert err.ate_m < 0.1 * path, (err.ate_m, path)  # 2.4 m over 52 m measured
    assert err.scale != 1.0  # the monocular scale really was aligned


def test_stereo_vo_on_the_static_euroc_slice():
    d = open_dataset(data(EUROC))
    assert d.depth_source == "stereo"
    baseline = np.linalg.norm(d.right_camera.T_cam0_self[:3, 3])
    assert abs(baseline - 0.11) < 0.01
    vo = VisualOdometry(d.camera, "stereo", ["100"], right_camera=d.right_camera)
    ts, Ts, _ = _run(d, vo, ["100"])
    assert len(ts) == len(d)
    assert np.ptp(Ts[:, :3, 3], axis=0).max() < 0.01  # the MAV stands still: VO stays within 1 cm


def test_kiss_icp_registers_the_real_kitti_scans():
    d = open_dataset(data(KITTI), sensor="lidar")
    lidar = LidarOdometry(["v1.0"])
    poses = [lidar.estimate(f, "v1.0") for f in d.frames()]
    assert all(p.valid for p in poses)
    rel_est = np.linalg.inv(poses[0].T_world_sensor) @ poses[1].T_world_sensor
    gt = d.ground_truth.T
    rel_gt = np.linalg.inv(gt[0]) @ gt[1]
    err = np.linalg.inv(rel_gt) @ rel_est
    angle = np.degrees(np.arccos(np.clip((np.trace(err[:3, :3]) - 1) / 2, -1, 1)))
    assert np.linalg.norm(err[:3, 3]) < 0.1 and angle < 0.5, (err[:3, 3], angle)


def test_lidar_setting_switch_keeps_the_pose():
    d = open_dataset(data(KITTI), sensor="lidar")
    frames = list(d.frames())
    lidar = LidarOdometry(["v2.0", "v1.0"])
    lidar.estimate(frames[0], "v2.0")
    second = lidar.estimate(frames[1], "v1.0")
    assert second.valid and 0.8 < second.position_m[0] < 1.2  # moved ~1 m forward, not restarted


def test_kiss_icp_starts_from_a_pose_read_from_text():
    # a tilted pose written with 9 decimals is orthogonal only to ~1e-9, which kiss-icp
    # (Sophus) refuses by aborting the whole process; reset makes it a rotation first
    from scipy.spatial.transform import Rotation

    d = open_dataset(data(KITTI), sensor="lidar")
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", [0.08, -0.05, 0.7]).as_matrix()
    T = np.round(T, 9)
    T[0, 1] += 3e-10
    lidar = LidarOdometry(["v1.0"])
    lidar.reset(T)
    assert abs(np.linalg.det(lidar.T[:3, :3]) - 1) < 1e-12 and np.abs(lidar.T - T).max() < 1e-8
    assert lidar.estimate(next(iter(d.frames())), "v1.0").valid
    for bad, why in ((np.eye(3), "finite 4×4"), (np.full((4, 4), np.nan), "finite 4×4"),
                     (np.diag([1.0, 1.0, -1.0, 1.0]), "not a rotation"), (np.diag([2.0, 2.0, 2.0, 1.0]), "not a rotation")):
        with pytest.raises(ValueError, match=why):
            lidar.reset(bad)


def test_garbage_in_is_reported_not_raised():
    cam_less = SensorFrame(t_s=0.0)
    d = open_dataset(data(TUM))
    vo = VisualOdometry(d.camera, "rgbd", ["50"])
    e = vo.estimate(cam_less, "50")
    assert not e.valid and "no grey uint8 image" in e.reason
    blank = SensorFrame(t_s=0.1, image=np.zeros((480, 640), np.uint8), depth_m=np.zeros((480, 640)))
    e = vo.estimate(blank, "50")
    assert not e.valid and "too few features" in e.reason
    with pytest.raises(SettingError, match="unknown VO setting"):
        vo.estimate(blank, "75")
    lidar = LidarOdometry(["v1.0"])
    bad = lidar.estimate(SensorFrame(t_s=0.0, points_m=np.full((50, 3), np.nan)), "v1.0")
    assert not bad.valid and "too few points" in bad.reason
    with pytest.raises(SettingError, match="LiDAR setting"):
        LidarOdometry(["fast"])
    with pytest.raises(ValueError, match="stereo VO needs right_camera"):
        VisualOdometry(d.camera, "stereo")


def test_vo_after_a_loss_reports_its_recovery_keyframe_invalid():
    from sitl.sensors.camera import DownwardCamera, camera_pose

    cam, rng = DownwardCamera(), np.random.default_rng(0)
    vo = VisualOdometry(cam.camera, "ground", ["200"])

    def frame(i, image=None):
        T = camera_pose(np.array([0.05 * i, 0.0, 1.0]), np.eye(3))
        return SensorFrame(t_s=0.05 * i, image=cam.render(T, rng) if image is None else image,
                           range_m=cam.range_to_ground(T), camera=cam.camera)

    vo.reset(camera_pose(np.array([0.0, 0.0, 1.0]), np.eye(3)))
    assert all(vo.estimate(frame(i), "200").valid for i in range(3))  # the start pose, then tracked
    lost = vo.estimate(frame(3, np.zeros((480, 640), np.uint8)), "200")
    assert not lost.valid and "too few features tracked" in lost.reason
    again = vo.estimate(frame(4), "200")  # a new keyframe at the last valid pose: no measurement
    assert not again.valid and again.reason.startswith("recovering")
    tracked = vo.estimate(frame(5), "200")
    assert tracked.valid and abs(tracked.position_m[0] - (0.05 * 5 - 0.05 * 2)) < 0.05  # offset by the lost frames
