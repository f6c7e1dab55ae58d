"""Benchmark: validation campaigns of the built-in 2-drone mission, 1 and 2 flights at a time.

    python benchmarks/campaign.py [--runs 6] [--workers 1,2] [--mission PATH] [--json PATH]

Each campaign (``sitl.campaign.run_campaign`` on a local Dask cluster in this process) flies
the same seeded runs: the default disturbances with a steady wind of 0–0.4 m/s from any
direction and up to 5 cm of start error, every run its own ``logicflight sitl`` flight of the
plan planned once (the planning is not timed: the plan is made before the clock starts).
Columns: concurrent flights, runs, wall time of the campaign, runs per hour, the satisfied
share with its 95 % Wilson interval, deadline misses (control periods that started more than
one period late, all runs) and fallback share; then the throughput of each worker count over
one worker's, measured side by side in this run.
JSON rows: {"workers", "engine", "runs", "wall_s", "runs_per_hour", "satisfied_rate", "ci_low",
"ci_high", "deadline_miss_rate", "fallback_share"}.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]

from groundstation.examples import MISSIONS_DIR  # noqa: E402
from sitl.campaign import CampaignConfig, plan_once, run_campaign, summarise  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=6, help="runs per campaign (default 6)")
    ap.add_argument("--workers", default="1,2", help="concurrent flights to compare (default 1,2)")
    ap.add_argument("--mission", type=Path, default=MISSIONS_DIR / "reach-avoid-2.yaml")
    ap.add_argument("--json", type=Path, help="write the rows here")
    args = ap.parse_args()
    root = Path(tempfile.mkdtemp(prefix="logicflight-campaign-bench-"))
    rows = []
    try:
        base = CampaignConfig(mission=args.mission.resolve(), runs=args.runs, seed=11, wind_mps=(0.0, 0.4),
                              start_error_m=0.05)
        plan = plan_once(base, root, say=lambda _: None)
        cfg = base.model_copy(update={"plan": plan})
        for workers in (int(w) for w in args.workers.split(",")):
            out = root / f"w{workers}"
            started = time.monotonic()
            flown = run_campaign(cfg, out, workers=workers, say=lambda _: None)
            wall = time.monotonic() - started
            s = summarise(flown)
            rows.append({"workers": workers, "engine": "dask-local", "runs": len(flown), "wall_s": round(wall, 1),
                         "runs_per_hour": round(3600 * len(flown) / wall, 1), "satisfied_rate": s["satisfied_rate"],
                         "ci_low": round(s["ci_low"], 4), "ci_high": round(s["ci_high"], 4),
                         "deadline_miss_rate": s["deadline_miss_share"], "fallback_share": s["fallback_share"],
                         "errors": s["errors"]})
            print(f"  {workers} at a time: {len(flown)} runs in {wall:.0f} s", file=sys.stderr)
    finally:
        shutil.rmtree(root, ignore_errors=True)
    print(f"{'workers':>7} {'engine':>10} {'runs':>4} {'wall':>7} {'runs/h':>7} {'satisfied':>9} {'95 % CI':>13} "
          f"{'misses':>7} {'fallback':>8} {'errors':>6}")
    for r in rows:
        print(f"{r['workers']:>7} {r['engine']:>10} {r['runs']:>4} {r['wall_s']:>6.0f}s {r['runs_per_hour']:>7.1f} "
              f"{r['satisfied_rate']:>9.0%} {r['ci_low']:>6.0%}–{r['ci_high']:<6.0%} {r['deadline_miss_rate']:>7.2%} "
              f"{r['fallback_share']:>8.2%} {r['errors']:>6}")
    one = next((r for r in rows if r["workers"] == 1), None)
    for r in rows:
        if one is not None and r is not one:
            print(f"{r['workers']} at a time: {r['runs_per_hour'] / one['runs_per_hour']:.2f} × one's runs per hour "
                  f"(deadline misses {r['deadline_miss_rate']:.2%}, {'real time' if r['deadline_miss_rate'] < 1e-3 else 'NOT real time'})")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
