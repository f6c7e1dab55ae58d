"""The companion computer's install: the onboard-only lock, the install script, the units."""

import subprocess
import sys

import pytest

from onboard.service import keep_previous_log
from scripts.onboard_lock import ONBOARD_LOCK, ROOT, RUNTIME_LOCK, imported_distributions, normalise

INSTALL = ROOT / "scripts" / "install-onboard.sh"


def _pins(path):
    return {normalise(line.split("==")[0]): line for line in path.read_text().splitlines()
            if "==" in line and not line.startswith("#")}


def test_the_onboard_lock_is_what_the_onboard_modules_import():
    r = subprocess.run([sys.executable, "scripts/onboard_lock.py", "--check"], cwd=ROOT, capture_output=True,
                       text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    onboard, runtime = _pins(ONBOARD_LOCK), _pins(RUNTIME_LOCK)
    assert set(onboard.items()) <= set(runtime.items())  # the same pins, fewer of them
    assert {"mavsdk", "eclipse-zenoh", "osqp", "opencv-python-headless", "kiss-icp"} <= set(onboard)
    # nothing of the ground station's, the SITL's or the tests'
    assert not {"casadi", "highspy", "matplotlib", "distributed", "pymavlink", "evo", "foxglove-sdk",
                "pytest"} & set(onboard)
    imported = {normalise(d) for d in imported_distributions()} - {"logicflight", "setuptools"}
    assert imported <= set(onboard), imported - set(onboard)


def test_the_units_are_valid_systemd_units(tmp_path):
    logicflight = ROOT / ".venv" / "bin" / "logicflight"
    for unit in ("logicflight-onboard.service", "logicflight-camera.service"):
        text = (ROOT / "deploy" / unit).read_text().replace("/opt/logicflight/.venv/bin/logicflight", str(logicflight))
        (tmp_path / unit).write_text(text)
        assert "User=logicflight" in text and "NoNewPrivileges=yes" in text and "ProtectSystem=strict" in text
    r = subprocess.run(["systemd-analyze", "verify", *(str(p) for p in sorted(tmp_path.glob("*.service")))],
                       capture_output=True, text=True)
    assert r.returncode == 0 and r.stderr.strip() == "", r.stderr
    onboard = (tmp_path / "logicflight-onboard.service").read_text()
    assert "LogsDirectory=logicflight" in onboard and "SupplementaryGroups=dialout video" in onboard


def test_install_script_refuses_bad_options_and_says_what_it_needs(tmp_path):
    r = subprocess.run(["bash", str(INSTALL), "--bogus"], capture_output=True, text=True)
    assert r.returncode == 2 and "unknown option '--bogus'" in r.stderr
    r = subprocess.run(["bash", str(INSTALL), "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "--venv-only" in r.stdout
    r = subprocess.run(["bash", str(INSTALL), "--venv-only", "--prefix", str(tmp_path)], capture_output=True,
                       text=True, env={"PATH": "/usr/bin:/bin", "PYTHON": "/nonexistent/python3"})
    assert r.returncode == 2 and "need Python >= 3.10" in r.stderr


@pytest.mark.slow
def test_an_onboard_only_install_runs_the_service_without_the_ground_stations_packages(tmp_path):
    prefix = tmp_path / "opt"
    r = subprocess.run(["bash", str(INSTALL), "--venv-only", "--prefix", str(prefix)], capture_output=True,
                       text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    py = prefix / ".venv" / "bin" / "python"
    have = subprocess.run([str(py), "-m", "pip", "list", "--format=freeze"], capture_output=True, text=True).stdout
    assert "mavsdk==" in have and "casadi" not in have and "matplotlib" not in have
    r = subprocess.run([str(prefix / ".venv" / "bin" / "logicflight"), "onboard", "--config",
                        str(ROOT / "deploy" / "onboard.example.yaml"), "--dump"], capture_output=True, text=True)
    assert r.returncode == 0 and "estimator_gate_m" in r.stdout, r.stderr[-2000:]
    r = subprocess.run([str(prefix / ".venv" / "bin" / "logicflight"), "camera", "--help"], capture_output=True,
                       text=True)
    assert r.returncode == 0 and "--intrinsics" in r.stdout


def test_a_restarted_service_keeps_the_log_of_the_run_before(tmp_path):
    log = tmp_path / "onboard.jsonl"
    assert keep_previous_log(log) == log and not log.exists()  # nothing to keep
    log.write_text('{"t": 1}\n')
    assert keep_previous_log(log) == log and not log.exists()
    kept = list(tmp_path.glob("onboard.*.jsonl"))
    assert len(kept) == 1 and kept[0].read_text() == '{"t": 1}\n'
    log.write_text('{"t": 2}\n')
    keep_previous_log(log)  # within the same second: a second name
    assert sorted(p.read_text() for p in tmp_path.glob("onboard.*.jsonl")) == ['{"t": 1}\n', '{"t": 2}\n']
    log.write_text("")
    keep_previous_log(log)  # an empty log is simply reused
    assert len(list(tmp_path.glob("onboard.*.jsonl"))) == 2
