"""The contract tables SITL flights fly with are the estimators that fly: a short fresh
profile of the VO at the SITL camera's resolution and tuning, and of kiss-icp on the SITL
LiDAR's arena flights, agrees with the checked-in table."""

import numpy as np

from profiling.datasets import open_dataset
from profiling.profile import contract_table, profile
from sitl.harness import SITL_CAMERA, SITL_VO_TUNING, VO_CONTRACTS
from sitl.sensors.recorder import rendered_datasets
from wire.contracts import read_contracts

# Tolerances: errors within a factor 2.5 (one or two short flights against the table's five or
# ten long ones: less drift, fewer frames); CPU per frame within a factor 3 (another machine's
# load, a cold cache).
ERROR_FACTOR = 2.5
CPU_FACTOR = 3.0


def test_a_short_fresh_profile_agrees_with_the_checked_in_table(tmp_path):
    table = read_contracts(VO_CONTRACTS)
    assert table.estimator == "vo" and [s.setting for s in table.settings] == ["50", "100", "200", "400"]
    paths = rendered_datasets(tmp_path, flights=1, frames=60, camera=SITL_CAMERA)
    datasets = [open_dataset(p) for p in paths]
    assert datasets[0].camera.width == SITL_CAMERA.width == 320
    runs = profile(datasets, "vo", [s.setting for s in table.settings], repeat=1, vo_tuning=SITL_VO_TUNING,
                   anchored=table.error_frame == "anchored")
    assert table.error_frame == "aligned"  # docs/estimators.md says why
    fresh = contract_table(runs, "vo", "fresh", table.control_period_s)
    for old, new in zip(table.settings, fresh.settings):
        assert new.valid_rate == 1.0, new
        assert old.error_m / ERROR_FACTOR <= new.error_m <= old.error_m * ERROR_FACTOR, (old.setting, old.error_m, new.error_m)
        assert old.cpu_s_per_frame / CPU_FACTOR <= new.cpu_s_per_frame <= old.cpu_s_per_frame * CPU_FACTOR, old.setting
    # the checked-in table is a trade-off: each costlier setting more accurate
    errors = [s.error_m for s in table.settings]
    assert np.all(np.diff(errors) < 0)


def test_a_short_fresh_lidar_profile_agrees_with_the_checked_in_table(tmp_path):
    from sitl.harness import LIDAR_CONTRACTS
    from sitl.sensors.recorder import rendered_lidar_datasets

    table = read_contracts(LIDAR_CONTRACTS)
    assert table.estimator == "lidar"
    datasets = [open_dataset(p, sensor="lidar") for p in rendered_lidar_datasets(tmp_path, flights=2, scans=60)]
    assert table.error_frame == "anchored"
    runs = profile(datasets, "lidar", [s.setting for s in table.settings], repeat=1)
    fresh = contract_table(runs, "lidar", "fresh", table.control_period_s)
    for old, new in zip(table.settings, fresh.settings):
        assert new.valid_rate == 1.0, new
        assert old.error_m / ERROR_FACTOR <= new.error_m <= old.error_m * ERROR_FACTOR, (old.setting, old.error_m, new.error_m)
        assert old.cpu_s_per_frame / CPU_FACTOR <= new.cpu_s_per_frame <= old.cpu_s_per_frame * CPU_FACTOR, old.setting
        assert old.error_m_worst_dataset >= old.error_m  # ten flights: one is the least accurate
    errors = [s.error_m for s in table.settings]
    assert np.all(np.diff(errors) < 0)
