"""Profiling: contract tables from real and rendered data, the CLI, the controller loading them."""

import json

import pytest
from typer.testing import CliRunner

from logicflight.cli import app
from sitl.sensors.recorder import rendered_datasets
from onboard.control.rampc import ContractMPC
from profiling.datasets import open_dataset
from profiling.profile import contract_table, knobs_of, profile, trade_off_notes
from tests.data import TUM, data
from wire.contracts import read_contracts


def test_profile_cli_on_tum_writes_a_table_the_controller_loads(tmp_path):
    out, png = tmp_path / "contracts.json", tmp_path / "curves.png"
    result = CliRunner().invoke(app, ["profile", str(data(TUM)), "--knobs", "50,200", "--repeat", "2",
                                      "-o", str(out), "--plot", str(png)])
    assert result.exit_code == 0, result.output
    table = read_contracts(out)
    assert [s.setting for s in table.settings] == ["50", "200"]
    s = table.settings[0]
    assert s.frames == 50 and s.valid_rate == 1.0 and s.delay_s == s.delay_s_p99
    assert s.delay_s_p50 <= s.delay_s_p90 <= s.delay_s_p99 and s.error_m > 0 and s.ate_m < 0.05
    assert s.knobs == {"max_features": 50, "pyramid_levels": 3}
    assert png.stat().st_size > 10_000
    assert "contract table" in result.output
    ContractMPC(table)  # the controller takes it as it is


def test_profile_cli_errors_are_clear(tmp_path):
    runner = CliRunner()
    r = runner.invoke(app, ["profile", str(tmp_path / "nothing")])
    assert r.exit_code == 2 and "no such dataset folder" in r.output
    r = runner.invoke(app, ["profile", str(data(TUM)), "--estimator", "lidar"])
    assert r.exit_code == 2 and "no LiDAR scans" in r.output
    r = runner.invoke(app, ["profile", str(data(TUM)), "--knobs", "fifty"])
    assert r.exit_code == 2 and "VO setting 'fifty'" in r.output


def test_profile_cli_on_a_recorded_flight_profiles_each_drone_over_its_plan(tmp_path):
    from sitl.harness import SITL_CAMERA
    from sitl.recordings import write_recording_index
    from sitl.sensors.camera import DownwardCamera
    from sitl.sensors.recorder import record_rendered_flight

    camera = tmp_path / "flight" / "camera"
    for i, d in enumerate(("d1", "d2")):  # 3 s of frames from t = 99 s, a 1.5 s plan from t0 = 100 s
        record_rendered_flight(camera / d, frames=60, seed=i, t0_s=99.0,
                               renderer=DownwardCamera(camera=SITL_CAMERA, seed=i))
    write_recording_index(camera, 100.0, ["d1", "d2"], "m", horizon_s=1.5)
    out = tmp_path / "c.json"
    r = CliRunner().invoke(app, ["profile", str(tmp_path / "flight"), "--camera", "sitl", "--knobs", "50,200",
                                 "--repeat", "1", "-o", str(out)])
    assert r.exit_code == 0, r.output
    table = read_contracts(out)
    assert table.dataset == "flight/d1, flight/d2" and table.error_frame == "anchored"
    assert [s.frames for s in table.settings] == [62, 62]  # 31 frames of each drone's plan
    r = CliRunner().invoke(app, ["profile", str(tmp_path / "flight"), "--estimator", "lidar", "-o", str(out)])
    assert r.exit_code == 2 and "a flight's camera recording; LiDAR profiles on KITTI scans" in r.output


def test_rendered_profile_trades_error_for_delay(tmp_path):
    """Three rendered survey flights: 400 features have at most half the error of 50, and
    take longer."""
    flights = [open_dataset(p) for p in rendered_datasets(tmp_path, flights=3, frames=200)]
    runs = profile(flights, "vo", ["50", "400"], repeat=1)
    table = contract_table(runs, "vo", "rendered", 0.05, knobs_of("vo"))
    cheap, best = table.settings
    assert best.error_m <= 0.5 * cheap.error_m, (cheap.error_m, best.error_m)
    assert best.delay_s_p90 > cheap.delay_s_p90 and best.cpu_s_per_frame > cheap.cpu_s_per_frame
    assert trade_off_notes(table) == []


@pytest.mark.slow
def test_builtin_rendered_profile_is_monotone(tmp_path):
    """``logicflight profile rendered``: 5 flights × 240 frames, 50/100/200/400 features."""
    out = tmp_path / "c.json"
    result = CliRunner().invoke(app, ["profile", "rendered", "--repeat", "1", "-o", str(out)])
    assert result.exit_code == 0, result.output
    assert "monotone trade-off" in result.output
    table = json.loads(out.read_text())
    errors = [s["error_m"] for s in table["settings"]]
    assert errors == sorted(errors, reverse=True)


def test_an_anchored_error_keeps_the_drift_an_alignment_hides():
    import numpy as np

    from profiling.datasets.base import Trajectory3D
    from profiling.metrics import trajectory_errors

    t = np.linspace(0.0, 4.0, 41)
    truth = np.tile(np.eye(4), (len(t), 1, 1))
    truth[:, 0, 3], truth[:, 2, 3] = 0.5 * t, 1.0 + 0.2 * np.sin(t)
    estimate = truth.copy()
    estimate[:, 2, 3] += 0.05  # an offset built up before these frames: every estimate 5 cm high
    gt = Trajectory3D(t, truth)
    aligned = trajectory_errors(t, estimate, gt)
    anchored = trajectory_errors(t, estimate, gt, anchored=True)
    assert aligned.epsilon_m < 1e-9  # a rigid alignment takes the offset out
    assert abs(anchored.epsilon_m - 0.05) < 1e-9 and np.allclose(anchored.errors, [0.0, 0.0, 0.05])
    assert anchored.ate_m == pytest.approx(aligned.ate_m)  # ATE and RPE stay after alignment
    with pytest.raises(ValueError, match="anchored error needs a metric estimate"):
        trajectory_errors(t, estimate, gt, similarity=True, anchored=True)
