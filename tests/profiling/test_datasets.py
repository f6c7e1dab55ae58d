"""Dataset readers on the real samples, and clear errors for bad or missing files."""

import shutil

import numpy as np
import pytest

from profiling.datasets import DatasetError, open_dataset, read_kitti, read_tum, read_ulog
from tests.data import EUROC, KITTI, TUM, ULOG, data


def test_tum_reader():
    d = open_dataset(data(TUM))
    assert d.kind == "tum" and len(d) == 50 and d.depth_source == "rgbd"
    f = d.load(0)
    assert f.image.shape == (480, 640) and f.image.dtype == np.uint8
    assert f.depth_m.dtype == np.float32 and 0.3 < np.nanmax(f.depth_m) < 10  # metres (value / 5000)
    assert d.camera.fx == 517.3
    assert d.ground_truth.covers(f.t_s)


def test_euroc_reader():
    d = open_dataset(data(EUROC))
    assert d.kind == "euroc" and len(d) == 30
    f = d.load(0)
    assert f.image.shape == (480, 752) and f.right_image.shape == (480, 752)
    assert abs(np.diff(d.timestamps).mean() - 0.05) < 1e-3  # 20 Hz
    assert d.camera.distortion[0] == pytest.approx(-0.28340811)
    # camera pose = body pose × T_BS: the camera sits a few cm from the body origin
    assert 0.01 < np.linalg.norm(d.ground_truth.T[0, :3, 3] - np.array([0.878895, 2.1834, 0.948427])) < 0.2


def test_kitti_reader():
    d = open_dataset(data(KITTI))
    assert d.kind == "kitti" and len(d) == 51 and d.depth_source == "mono"
    assert "no times.txt" in d.notes[0]
    assert d.load(0).image.shape == (376, 1241)
    scans = read_kitti(data(KITTI), sensor="lidar")
    assert len(scans) == 2 and scans.load(0).points_m.shape == (122829, 3)


def test_ulog_reader():
    u = read_ulog(data(ULOG))
    assert "vehicle_local_position" in u.topics
    assert u.estimate is not None and len(u.estimate.t_s) == 636
    assert u.ground_truth is None  # a real flight: no SITL ground-truth topic
    assert np.allclose(np.linalg.det(u.estimate.T[:, :3, :3]), 1.0)


def test_bad_and_missing_files_name_what_is_wrong(tmp_path):
    with pytest.raises(DatasetError, match="no such dataset folder"):
        open_dataset(tmp_path / "none")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetError, match="not a EuRoC"):
        open_dataset(tmp_path / "empty")
    tum = tmp_path / "fr1_copy"
    shutil.copytree(data(TUM), tum)
    (tum / "groundtruth.txt").unlink()
    with pytest.raises(DatasetError, match="groundtruth.txt: no such file"):
        read_tum(tum)
    (tum / "groundtruth.txt").write_text("1.0 2.0 x\n")
    with pytest.raises(DatasetError, match="groundtruth.txt: not a numeric table"):
        read_tum(tum)
    kitti = tmp_path / "kitti"
    shutil.copytree(data(KITTI), kitti)
    (kitti / "calib.txt").write_text("P0: 1 2 3\n")
    with pytest.raises(DatasetError, match="calib.txt:1: P0 must hold 12 numbers"):
        read_kitti(kitti)
    (tmp_path / "bad.ulg").write_bytes(b"not a ulog at all")
    with pytest.raises(DatasetError, match="not a readable ULog"):
        read_ulog(tmp_path / "bad.ulg")
    euroc = tmp_path / "euroc"
    shutil.copytree(data(EUROC), euroc)
    (euroc / "mav0" / "cam0" / "sensor.yaml").write_text("intrinsics: [1, 2]\n")
    with pytest.raises(DatasetError, match="sensor.yaml: missing or malformed camera field"):
        open_dataset(euroc)
