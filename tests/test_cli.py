"""The logicflight command line, run as a user would (subprocess)."""

import subprocess
import sys

import numpy as np

from groundstation.stl.trace import write_csv


def run(*args):
    return subprocess.run([sys.executable, "-m", "logicflight", *args], capture_output=True, text=True,
                          timeout=120)


def _trace(tmp_path):
    t = np.arange(21.0)
    x = np.tile([-2.0, -2.0], (21, 1))
    x[10:] = [2.25, 2.25]
    x[5] = [-1.2, -0.5]
    write_csv(tmp_path / "tr.csv", t, {"x": x}, {"x": ("x", "y")})
    return tmp_path / "tr.csv"


def test_check_prints_robustness_and_deciding_subformula(tmp_path):
    (tmp_path / "spec.yaml").write_text(
        "spec: G[0,20] !(x in Unsafe) & F[0,20] (x in Goal)\n"
        "sets:\n  Unsafe: {box: {min: [-1, -1], max: [1, 1]}}\n  Goal: {box: {min: [2, 2], max: [2.5, 2.5]}}\n")
    r = run("check", str(tmp_path / "spec.yaml"), str(_trace(tmp_path)))
    assert r.returncode == 0, r.stderr
    assert "robustness: 0.2" in r.stdout and "t =    5.000 s" in r.stdout and "x in Unsafe" in r.stdout


def test_check_violated_exits_1(tmp_path):
    r = run("check", "G[0,20] x.x >= 0", str(_trace(tmp_path)))
    assert r.returncode == 1 and "VIOLATED" in r.stdout


def test_check_bad_inputs_exit_2_with_message(tmp_path):
    trace = str(_trace(tmp_path))
    r = run("check", "G[0,20] (x.x >= ", trace)
    assert r.returncode == 2 and "line 1, column 17" in r.stderr and "Traceback" not in r.stderr
    r = run("check", "G[0,20] (x in Nowhere)", trace)
    assert r.returncode == 2 and "unknown set 'Nowhere'" in r.stderr
    r = run("check", "G[0,20] x.x >= 0", str(tmp_path / "missing.csv"))
    assert r.returncode == 2 and "missing.csv" in r.stderr
    (tmp_path / "bad.yaml").write_text("spec: [unclosed\n")
    r = run("check", str(tmp_path / "bad.yaml"), trace)
    assert r.returncode == 2 and "not valid YAML" in r.stderr


def test_demo_runs_the_built_in_example():
    r = run("demo")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "exact robustness" in r.stdout and "(satisfied)" in r.stdout
