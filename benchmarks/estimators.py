"""Benchmark: anytime estimators — time per frame and error at every setting.

    python benchmarks/estimators.py [--quick] [--repeat 3] [--json PATH]

* VO (OpenCV GFTT + LK; 50/100/200/400 features) on (a) the TUM fr1_rpy slice (RGB-D,
  640×480, 50 frames), (b) the KITTI 01 slice (monocular, 1241×376, 51 frames, similarity
  alignment), (c) the built-in rendered downward-camera set (5 survey flights × 240
  frames, 640×480, ground plane + rangefinder; errors pooled over the flights);
* kiss-icp on the two real KITTI HDL-64 scans (voxel 2/1/0.5 m): time of the second
  scan's registration and its error against the ground-truth relative pose.

Time = wall time of ``estimate`` per frame over ``--repeat`` replays (median, p90); error =
ε (∞-norm of the p90 |position error| per axis after alignment) and ATE (RMSE), metres.
JSON rows: {"estimator", "dataset", "setting", "delay_ms_p50", "delay_ms_p90", "error_m", "ate_m"}.
Real data from ../shared/data (or $LOGICFLIGHT_DATA); --quick: rendered 2 × 200 frames, 1 replay.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from profiling.datasets import open_dataset  # noqa: E402
from profiling.profile import contract_table, knobs_of, profile  # noqa: E402
from sitl.sensors.recorder import rendered_datasets  # noqa: E402

from profiling.datasets.base import default_data_dir  # noqa: E402

DATA = default_data_dir()
VO_SETTINGS = ["50", "100", "200", "400"]
LIDAR_SETTINGS = ["v2", "v1", "v0.5"]


def vo_rows(name: str, datasets, repeat: int) -> list[dict]:
    runs = profile(datasets, "vo", VO_SETTINGS, repeat)
    table = contract_table(runs, "vo", name, 0.05, knobs_of("vo"))
    return [{"estimator": "vo", "dataset": name, "setting": s.setting,
             "delay_ms_p50": float(np.median(r.delays_s) * 1e3), "delay_ms_p90": float(np.percentile(r.delays_s, 90) * 1e3),
             "error_m": s.error_m, "ate_m": s.ate_m, "valid_rate": s.valid_rate, "frames": s.frames}
            for s, r in zip(table.settings, runs)]


def lidar_rows(repeat: int) -> list[dict]:
    from onboard.estimation import LidarOdometry

    d = open_dataset(DATA / "kitti_odometry_01_000000-000050", sensor="lidar")
    frames = list(d.frames())
    rel_gt = np.linalg.inv(d.ground_truth.T[0]) @ d.ground_truth.T[1]
    rows = []
    for setting in LIDAR_SETTINGS:
        times, errs = [], []
        for _ in range(repeat):
            lidar = LidarOdometry([setting])
            first = lidar.estimate(frames[0], setting)
            second = lidar.estimate(frames[1], setting)
            times.append(second.compute_s)
            rel = np.linalg.inv(first.T_world_sensor) @ second.T_world_sensor
            errs.append(float(np.linalg.norm((np.linalg.inv(rel_gt) @ rel)[:3, 3])))
        rows.append({"estimator": "lidar", "dataset": "kitti-01 scans 0-1", "setting": setting,
                     "delay_ms_p50": float(np.median(times) * 1e3), "delay_ms_p90": float(np.percentile(times, 90) * 1e3),
                     "error_m": errs[0], "ate_m": errs[0], "points": len(frames[1].points_m)})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json")
    args = ap.parse_args()
    repeat = 1 if args.quick else args.repeat
    if not DATA.is_dir():
        sys.exit(f"real data not found at {DATA} (set LOGICFLIGHT_DATA)")
    rows = []
    rows += vo_rows("tum-fr1-rpy", [open_dataset(DATA / "tum_rgbd_freiburg1_rpy_rgb000-049")], repeat)
    rows += vo_rows("kitti-01 (mono, Sim3)", [open_dataset(DATA / "kitti_odometry_01_000000-000050")], repeat)
    flights, frames = (2, 200) if args.quick else (5, 240)
    rendered = [open_dataset(p) for p in rendered_datasets(ROOT / "out" / "rendered", flights, frames)]
    rows += vo_rows(f"rendered ({flights}×{frames} frames)", rendered, repeat)
    rows += lidar_rows(repeat)

    print(f"{'estimator':9s} {'dataset':24s} {'setting':>7s} {'p50 ms':>8s} {'p90 ms':>8s} {'ε (m)':>8s} {'ATE (m)':>8s}")
    for r in rows:
        print(f"{r['estimator']:9s} {r['dataset']:24s} {r['setting']:>7s} {r['delay_ms_p50']:8.2f} "
              f"{r['delay_ms_p90']:8.2f} {r['error_m']:8.4f} {r['ate_m']:8.4f}")
    vo_render = [r for r in rows if r["dataset"].startswith("rendered")]
    tum = [r for r in rows if r["dataset"] == "tum-fr1-rpy"]
    print(f"\ntargets: cheapest VO ≤ 5 ms per 640×480 frame (TUM p50 {tum[0]['delay_ms_p50']:.2f} ms, "
          f"rendered {vo_render[0]['delay_ms_p50']:.2f} ms); most accurate ≤ 25 ms (TUM {tum[-1]['delay_ms_p50']:.2f} ms, "
          f"rendered {vo_render[-1]['delay_ms_p50']:.2f} ms); rendered error ratio most/least accurate "
          f"{vo_render[-1]['error_m'] / vo_render[0]['error_m']:.2f} (≤ 0.5)")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
