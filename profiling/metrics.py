"""Errors of an estimated trajectory against ground truth, with evo doing alignment and ATE/RPE.

The estimate's valid poses are paired with the ground truth interpolated at their times,
then aligned: rigid (SE(3), Umeyama) for a metric estimator, similarity (Sim(3)) for
monocular VO. ATE (RMSE of the translation error) and RPE (RMSE of the frame-to-frame
translation error) are of the aligned positions. The per-axis errors, ε = the ∞-norm over
axes of the 90th percentile of |error| (method.md §4) and σ per axis are of the aligned
positions too, or, ``anchored``, of the estimate as it is: an estimator started at the
truth's first pose, as the onboard service starts one at the autopilot's, is judged in the
frame the controller uses it in, its drift and any offset it builds up included (what an
alignment would hide). Metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from evo.core import metrics
from evo.core.trajectory import PoseTrajectory3D
from scipy.spatial.transform import Rotation

from profiling.datasets.base import Trajectory3D

MIN_POSES = 3


@dataclass
class TrajectoryErrors:
    """Errors of one run (metres); ``errors`` (K, 3) per valid frame (after alignment, or
    anchored: see the module docstring)."""

    t_s: np.ndarray
    errors: np.ndarray
    epsilon_m: float
    sigma_m: np.ndarray
    ate_m: float
    rpe_m: float
    scale: float
    aligned: np.ndarray  # (K, 3) aligned estimated positions
    reference: np.ndarray  # (K, 3) ground-truth positions


def epsilon_m(errors: np.ndarray) -> float:
    """ε of position errors (K, 3), m: the ∞-norm over axes of the 90th percentile of |error|
    (method.md §4), the contract's error bound."""
    return float(np.percentile(np.abs(np.asarray(errors, float)), 90, axis=0).max())


def _evo(t: np.ndarray, T: np.ndarray) -> PoseTrajectory3D:
    q = Rotation.from_matrix(T[:, :3, :3]).as_quat()[:, [3, 0, 1, 2]]
    return PoseTrajectory3D(positions_xyz=T[:, :3, 3].copy(), orientations_quat_wxyz=q, timestamps=t.copy())


def trajectory_errors(t_s: np.ndarray, T_est: np.ndarray, ground_truth: Trajectory3D,
                      similarity: bool = False, anchored: bool = False) -> TrajectoryErrors:
    """Align the estimate (poses T_est (K, 4, 4) at t_s (K,)) to the ground truth and measure;
    ``anchored``: ε, σ and the errors of the estimate unaligned (it started at the truth's
    first pose; not with ``similarity``, whose scale only an alignment gives)."""
    if anchored and similarity:
        raise ValueError("an anchored error needs a metric estimate; a similarity alignment has no anchor")
    t_s = np.asarray(t_s, float)
    if len(t_s) < MIN_POSES:
        raise ValueError(f"need at least {MIN_POSES} valid estimates to align, got {len(t_s)}")
    ref = _evo(t_s, ground_truth.at(t_s))
    est = _evo(t_s, np.asarray(T_est, float))
    moved = np.linalg.norm(np.ptp(ref.positions_xyz, axis=0))
    ref_positions = ref.positions_xyz.copy()
    unaligned = np.asarray(T_est, float)[:, :3, 3]
    _, _, scale = est.align(ref, correct_scale=similarity and moved > 1e-3)
    errors = (unaligned if anchored else est.positions_xyz) - ref_positions
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    rpe = metrics.RPE(metrics.PoseRelation.translation_part, delta=1, delta_unit=metrics.Unit.frames,
                      all_pairs=False)
    rpe.process_data((ref, est))
    return TrajectoryErrors(t_s=t_s, errors=errors, epsilon_m=epsilon_m(errors), sigma_m=errors.std(axis=0),
                            ate_m=float(ape.get_statistic(metrics.StatisticsType.rmse)),
                            rpe_m=float(rpe.get_statistic(metrics.StatisticsType.rmse)), scale=float(scale),
                            aligned=est.positions_xyz.copy(), reference=ref.positions_xyz.copy())
