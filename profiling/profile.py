"""Profile an anytime estimator: replay datasets at every setting, measure delay and error.

For every setting, every dataset is replayed ``repeat`` times from its ground-truth start
pose (the estimator's world frame is then the dataset's). Delay = wall time per frame
(all repeats), CPU time per frame = the energy proxy; errors come from the first replay
(the estimators are deterministic) and are pooled over datasets: by default a metric
estimator's errors as they are, in the frame it started in (anchored: what the controller
sees, its drift included), or, ``anchored=False``, after a rigid alignment per dataset;
monocular VO's always after a similarity alignment (its scale is unobservable); ATE and RPE
after alignment (rigid, or similarity). The contract of a setting:
``delay_s`` = p99 of the delay (what the controller budgets), p50/p90/p99, ε = ∞-norm over
axes of the p90 |error| (and, of several datasets, the ε of the least accurate one: how far
one flight strays), σ per axis, ATE and RPE (mean over datasets), the share of valid
frames, and admissibility (``delay_s`` below the control period).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from onboard.estimation.base import AnytimeEstimator
from onboard.estimation.lidar import LidarOdometry
from onboard.estimation.vo import VOConfig, VisualOdometry
from profiling.datasets.base import Dataset
from profiling.metrics import epsilon_m, trajectory_errors
from wire.contracts import ContractTable, SettingContract


@dataclass
class SettingRun:
    """Everything measured for one setting (per-frame arrays over all datasets)."""

    setting: str
    delays_s: np.ndarray
    cpu_s: np.ndarray
    errors: np.ndarray  # (K, 3) errors (anchored, or aligned for mono VO), pooled
    error_t_s: list[np.ndarray]  # per dataset: times of the valid frames
    error_norm: list[np.ndarray]  # per dataset: |error| per valid frame
    dataset_epsilon_m: list[float]  # per dataset: its own ε
    anchored: bool  # the errors as they are (True) or after alignment
    ate_m: float
    rpe_m: float
    valid_rate: float
    frames: int
    reasons: dict[str, int] = field(default_factory=dict)


def make_estimator(kind: str, dataset: Dataset, settings: list[str] | None,
                   depth_source: str | None = None, vo_tuning: dict[str, float] | None = None) -> AnytimeEstimator:
    """The estimator for a dataset: "vo" (its camera and depth source, ``vo_tuning``
    overriding VOConfig fields as ``OnboardConfig.vo_tuning`` does in flight) or "lidar"."""
    if kind == "vo":
        if dataset.camera is None:
            raise ValueError(f"{dataset.path}: no camera for VO (a LiDAR dataset?)")
        config = VOConfig.with_overrides(vo_tuning) if vo_tuning else None
        return VisualOdometry(dataset.camera, depth_source or dataset.depth_source, settings, config=config,
                              right_camera=dataset.right_camera)
    if kind == "lidar":
        if dataset.sensor != "lidar":
            raise ValueError(f"{dataset.path}: no LiDAR scans (KITTI: velodyne/)")
        return LidarOdometry(settings)
    raise ValueError(f"estimator must be 'vo' or 'lidar', got {kind!r}")


def profile(datasets: list[Dataset], kind: str, settings: list[str] | None = None, repeat: int = 3,
            depth_source: str | None = None, progress: Callable[[int], None] | None = None,
            vo_tuning: dict[str, float] | None = None, anchored: bool = True) -> list[SettingRun]:
    """Replay every dataset at every setting; ``progress(frames_done)`` after each frame;
    ``anchored``: errors as they are (see the module docstring), else after alignment."""
    estimators = [make_estimator(kind, d, settings, depth_source, vo_tuning) for d in datasets]
    names = estimators[0].settings
    runs = []
    for name in names:
        delays, cpus, pooled, times, norms, epsilons, ates, rpes, reasons = [], [], [], [], [], [], [], [], {}
        valid_frames = total_frames = 0
        every_one_anchored = True
        for d, est in zip(datasets, estimators):
            similarity = kind == "vo" and (depth_source or d.depth_source) == "mono"
            every_one_anchored &= anchored and not similarity
            for r in range(repeat):
                est.reset(d.ground_truth.at([d.timestamps[0]])[0])
                ts, Ts = [], []
                for frame in d.frames():
                    e = est.estimate(frame, name)
                    delays.append(e.compute_s)
                    cpus.append(e.cpu_s)
                    if r == 0:
                        total_frames += 1
                        if e.valid:
                            valid_frames += 1
                            ts.append(e.t_s)
                            Ts.append(e.T_world_sensor)
                        else:
                            reasons[e.reason] = reasons.get(e.reason, 0) + 1
                    if progress:
                        progress(1)
                if r == 0:
                    err = trajectory_errors(np.array(ts), np.array(Ts), d.ground_truth, similarity=similarity,
                                            anchored=anchored and not similarity)
                    pooled.append(err.errors)
                    times.append(err.t_s)
                    norms.append(np.linalg.norm(err.errors, axis=1))
                    epsilons.append(err.epsilon_m)
                    ates.append(err.ate_m)
                    rpes.append(err.rpe_m)
        runs.append(SettingRun(setting=name, delays_s=np.array(delays), cpu_s=np.array(cpus),
                               errors=np.vstack(pooled), error_t_s=times, error_norm=norms,
                               dataset_epsilon_m=epsilons, anchored=every_one_anchored,
                               ate_m=float(np.mean(ates)), rpe_m=float(np.mean(rpes)),
                               valid_rate=valid_frames / max(total_frames, 1), frames=total_frames,
                               reasons=reasons))
    return runs


def contract_table(runs: list[SettingRun], kind: str, dataset_name: str, control_period_s: float,
                   knobs: Callable[[str], dict] | None = None) -> ContractTable:
    settings = []
    for run in runs:
        p50, p90, p99 = (float(np.percentile(run.delays_s, q)) for q in (50, 90, 99))
        eps = epsilon_m(run.errors)
        sigma = [max(float(s), 1e-6) for s in run.errors.std(axis=0)]
        settings.append(SettingContract(
            setting=run.setting, knobs=knobs(run.setting) if knobs else {}, delay_s=p99, delay_s_p50=p50,
            delay_s_p90=p90, delay_s_p99=p99, error_m=max(eps, 1e-6),
            error_m_worst_dataset=max(max(run.dataset_epsilon_m), 1e-6) if len(run.dataset_epsilon_m) > 1 else None,
            sigma_m=sigma, ate_m=run.ate_m,
            rpe_m=run.rpe_m, cpu_s_per_frame=float(np.mean(run.cpu_s)), frames=run.frames,
            valid_rate=run.valid_rate, admissible=p99 < control_period_s))
    return ContractTable(estimator=kind, dataset=dataset_name, control_period_s=control_period_s,
                         error_frame="anchored" if all(run.anchored for run in runs) else "aligned", settings=settings)


def trade_off_notes(table: ContractTable) -> list[str]:
    """Where the table is not a monotone trade-off (more cost: less error, more delay)."""
    notes = []
    s = table.settings
    for a, b in zip(s, s[1:]):
        if b.error_m >= a.error_m:
            notes.append(f"not monotone: {b.setting} has no lower error than {a.setting} "
                         f"({b.error_m:.4f} m vs {a.error_m:.4f} m)")
        if b.delay_s_p90 <= a.delay_s_p90:
            notes.append(f"not monotone: {b.setting} is no slower than {a.setting} "
                         f"(p90 {b.delay_s_p90 * 1e3:.2f} ms vs {a.delay_s_p90 * 1e3:.2f} ms)")
    return notes


def knobs_of(kind: str) -> Callable[[str], dict]:
    if kind == "vo":
        from onboard.estimation.vo import VOSetting

        return lambda name: {"max_features": VOSetting.parse(name).max_features,
                             "pyramid_levels": VOSetting.parse(name).pyramid_levels}
    from onboard.estimation.lidar import LidarSetting

    return lambda name: {"voxel_m": LidarSetting.parse(name).voxel_m,
                         "points_per_voxel": LidarSetting.parse(name).points_per_voxel,
                         "max_range_m": LidarSetting.parse(name).max_range_m}
