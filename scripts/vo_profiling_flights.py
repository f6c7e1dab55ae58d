"""Fly SITL flights of the built-in mission to profile the VO on, recording every camera frame.

Each flight is the built-in map0 reach-avoid for 2 drones from a seeded start pair
(``groundstation.examples.reach_avoid_mission(2, seed)``; the SITL benchmark flies seeds
0, 1, …, these default to 100–107), flown as every SITL flight is (default disturbances, the
VO estimator on the rendered downward camera) with ``record_camera``. ``logicflight profile
OUT/s* --camera sitl`` then measures the VO on each drone's frames over the span it flew
(:func:`sitl.recordings.flown_datasets`; docs/estimators.md has what it measured). About a
minute a flight on 2 cores.

Usage: python scripts/vo_profiling_flights.py [--out out/vo-flights] [--seeds 100,101,...]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from groundstation.examples import reach_avoid_mission  # noqa: E402
from sitl.harness import fly_mission  # noqa: E402

DEFAULT_SEEDS = tuple(range(100, 108))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("out/vo-flights"), help="One folder s<seed> per flight.")
    ap.add_argument("--seeds", default=",".join(map(str, DEFAULT_SEEDS)), help="Start-pair seeds, comma-separated.")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    failed = 0
    for seed in (int(s) for s in args.seeds.split(",")):
        mission = args.out / f"reach-avoid-2-s{seed}.yaml"
        mission.write_text(yaml.safe_dump(reach_avoid_mission(2, seed=seed)))
        r = fly_mission(mission, args.out / f"s{seed}", record_camera=True, progress=lambda *_: None)
        ok = all(code == 0 for code in r.exit_codes.values())
        failed += not ok
        print(f"s{seed}: flown {r.rho_flown:+.4f}, tube {'kept' if r.tube_kept else 'LEFT'}, "
              f"exit codes {r.exit_codes}{'' if ok else '  (not a whole flight)'}")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
