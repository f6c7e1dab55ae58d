"""The rendered downward camera: reprojection against the true pose, and the EuRoC recorder."""

import cv2
import numpy as np

from onboard.estimation import VisualOdometry
from profiling.datasets import read_euroc
from profiling.metrics import trajectory_errors
from sitl.sensors.camera import DownwardCamera, attitude_from_acceleration, camera_pose
from sitl.sensors.recorder import record_rendered_flight, survey_flight


def test_rendered_ground_points_reproject_at_the_true_pose():
    cam = DownwardCamera(noise_grey=0, blur_px=0)
    cam.texture = np.zeros_like(cam.texture)
    rng = np.random.default_rng(0)
    uv = rng.integers(0, 200, (12, 2)) + np.array([cam.texture.shape[1] // 2 - 120, cam.texture.shape[0] // 2 - 90])
    dots = np.column_stack([uv[:, 0] / cam.px_per_m - cam.size_m / 2, cam.size_m / 2 - uv[:, 1] / cam.px_per_m,
                            np.zeros(12)])  # the ground points at those texture pixels' centres
    for u, v in uv:
        cv2.circle(cam.texture, (int(u), int(v)), 3, 255, -1)
    T = camera_pose(np.array([0.05, -0.03, 1.6]), attitude_from_acceleration(np.array([0.6, -0.4, 0.0]), 0.4))
    image = cam.render(T)
    n, _, _, centres = cv2.connectedComponentsWithStats((image > 100).astype(np.uint8))
    expected = cam.project(T, dots)
    inside = (expected[:, 0] > 5) & (expected[:, 0] < 635) & (expected[:, 1] > 5) & (expected[:, 1] < 475)
    found = centres[1:]
    assert n - 1 == inside.sum() >= 6
    for e in expected[inside]:
        assert np.min(np.linalg.norm(found - e, axis=1)) < 0.5  # pixels
    assert abs(cam.range_to_ground(T) - 1.6 / -T[2, 2]) < 1e-9


def test_recorded_flight_reads_back_as_euroc(tmp_path):
    folder = record_rendered_flight(tmp_path / "flight", frames=40, seed=3)
    d = read_euroc(folder)
    assert len(d) == 40 and d.depth_source == "ground"
    assert np.allclose(np.diff(d.timestamps), 0.05, atol=1e-6)  # 20 Hz
    t, p, _, R = survey_flight(40, seed=3)
    assert np.allclose(d.ground_truth.T[:, :3, 3], p, atol=1e-6)  # camera at the body origin
    assert np.allclose(d.ground_truth.T[5], camera_pose(p[5], R[5]), atol=1e-6)
    f = d.load(5)
    assert f.image.shape == (480, 640) and abs(f.range_m - DownwardCamera.range_to_ground(d.ground_truth.T[5])) < 1e-5
    vo = VisualOdometry(d.camera, "ground", ["200"])
    vo.reset(d.ground_truth.T[0])
    est = [vo.estimate(fr, "200") for fr in d.frames()]
    assert all(e.valid for e in est)
    err = trajectory_errors(np.array([e.t_s for e in est]), np.array([e.T_world_sensor for e in est]), d.ground_truth)
    assert err.ate_m < 0.01
