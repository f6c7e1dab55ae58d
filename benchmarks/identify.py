"""Benchmark: identification of the emulated vehicle against its configured truth.

    python benchmarks/identify.py [--flights 3] [--seconds 40] [--sitl DIR ...] [--json PATH]

1. In process: ``--flights`` calibration flights of the emulator's rigid body and cascade
   (:func:`sitl.calibration.emulator_log`, 200 Hz physics, setpoints at 20 Hz), identified
   with ``profiling.identify`` (dead time searched up to its default 0.15 s); per axis and parameter the
   configured truth (:func:`sitl.calibration.emulator_truth`: the drag, and dead time + lag
   = 1/att horizontally, the motor lag vertically), the identified value and the relative
   error; the fit's W, RMS and R².
2. With ``--sitl DIR``: the same from SITL flights' output folders (the whole chain over
   MAVLink, with the default disturbances; what ``sitl/models/emulator.json`` comes from).

JSON rows: {"source", "axis", "parameter", "truth", "identified", "rel_error"} and
{"source", "axis", "w_mps2", "residual_rms_mps2", "r2"}.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]

from profiling.identify import format_model, identify, read_logs  # noqa: E402
from sitl.calibration import emulator_log, emulator_truth  # noqa: E402


def compare(source: str, model) -> list[dict]:
    rows = []
    for axis, truth in emulator_truth().items():
        a = model.axes[axis]
        for parameter, identified in (("drag_per_s", a.drag_per_s), ("delay_s", a.dead_time_s + a.lag_s)):
            rows.append({"source": source, "axis": axis, "parameter": parameter, "truth": truth[parameter],
                         "identified": identified, "rel_error": identified / truth[parameter] - 1.0})
        rows.append({"source": source, "axis": axis, "w_mps2": a.w_mps2,
                     "residual_rms_mps2": a.residual_rms_mps2, "r2": a.r2})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--flights", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=40.0)
    ap.add_argument("--sitl", nargs="*", default=[], help="SITL output folders to identify too")
    ap.add_argument("--json")
    args = ap.parse_args()
    started = time.perf_counter()
    logs = [emulator_log(args.seconds, seed) for seed in range(args.flights)]
    sources = {f"emulator in process ({args.flights} × {args.seconds:g} s)": identify(logs)}
    if args.sitl:
        sources[f"SITL flights ({', '.join(args.sitl)})"] = identify(read_logs(args.sitl))
    rows = []
    for source, model in sources.items():
        print(f"\n{source}\n{format_model(model)}")
        rows += compare(source, model)
    print(f"\n{'source':40.40s} {'axis':>4s} {'parameter':>12s} {'truth':>8s} {'identified':>10s} {'rel error':>9s}")
    for r in rows:
        if "parameter" in r:
            print(f"{r['source']:40.40s} {r['axis']:>4s} {r['parameter']:>12s} {r['truth']:8.4f} "
                  f"{r['identified']:10.4f} {r['rel_error']:+9.1%}")
    print(f"({time.perf_counter() - started:.0f} s)")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
