"""Every benchmark script starts: its imports resolve when run as ``python benchmarks/X.py``
(the folder holds a wire.py named like the package) and its options parse (--help)."""

import subprocess
import sys
from pathlib import Path

BENCHMARKS = sorted((Path(__file__).parents[1] / "benchmarks").glob("*.py"))


def test_every_benchmark_script_answers_help():
    assert len(BENCHMARKS) >= 10
    runs = {p.name: subprocess.Popen([sys.executable, str(p), "--help"], stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True) for p in BENCHMARKS}
    failed = {}
    for name, proc in runs.items():
        out, err = proc.communicate(timeout=120)
        if proc.returncode != 0 or "usage" not in out:
            failed[name] = err.strip().splitlines()[-1:] or out[-200:]
    assert not failed, failed
