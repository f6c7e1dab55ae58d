"""Validation campaigns (sitl.campaign): the draws, the verdict, resuming, the deadline, and
real campaigns of SITL flights on this machine and on a Dask cluster started on loopback."""

import json
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from groundstation.examples import MISSIONS_DIR
from sitl.campaign import (CampaignConfig, CampaignError, draw_runs, fly_run, read_rows, run_campaign, run_command,
                           summarise, wilson_interval, write_verdict)
from sitl.harness import start_offsets_m
from sitl.ports import free_port
from sitl.vehicle.px4 import EmulatedPX4, VehicleConfig

pytestmark = pytest.mark.realtime  # flights against the clock: see tests/conftest.py

MISSION = MISSIONS_DIR / "reach-avoid-2.yaml"


def _cfg(**kw) -> CampaignConfig:
    return CampaignConfig(**{"mission": MISSION, "runs": 4, **kw})


def test_the_same_seed_draws_the_same_runs():
    a, b = draw_runs(_cfg(seed=7, wind_mps=(0.1, 0.5))), draw_runs(_cfg(seed=7, wind_mps=(0.1, 0.5)))
    assert a == b
    assert draw_runs(_cfg(seed=7, runs=2, wind_mps=(0.1, 0.5))) == a[:2]  # more runs: the same first ones
    assert draw_runs(_cfg(seed=8, wind_mps=(0.1, 0.5))) != a
    speeds = [np.hypot(*r.wind_mps[:2]) for r in a]
    assert all(0.1 - 1e-3 <= s <= 0.5 + 1e-3 for s in speeds) and len({r.seed for r in a}) == 4
    faults = draw_runs(_cfg(faults=(None, "d1:gust@1+1")))
    assert [r.faults for r in faults] == [None, "d1:gust@1+1", None, "d1:gust@1+1"]


def test_the_same_seed_gives_the_same_disturbances():
    """What a run's seed decides in the flight: the start error and the emulator's gusts."""
    assert np.array_equal(start_offsets_m(3, 0.2, 5), start_offsets_m(3, 0.2, 5))
    assert not np.array_equal(start_offsets_m(3, 0.2, 5), start_offsets_m(3, 0.2, 6))
    assert np.all(np.hypot(*start_offsets_m(50, 0.2, 5).T) <= 0.2)
    assert np.array_equal(start_offsets_m(2, 0.0, 5), np.zeros((2, 2)))

    def gusts(seed: int) -> np.ndarray:
        v = EmulatedPX4(VehicleConfig(companion_port=free_port(), port=free_port(), seed=seed,
                                      wind_mps=(0.2, 0.0, 0.0), gust_sigma_mps=0.1))
        try:
            out = []
            for _ in range(50):
                v._physics(0.005)
                out.append(v.quad.wind.copy())
            return np.array(out)
        finally:
            v.stop()

    assert np.array_equal(gusts(3), gusts(3)) and not np.array_equal(gusts(3), gusts(4))


def test_bad_settings_are_named():
    with pytest.raises(ValueError, match=r"wind range 0.5..0.1: expected 0 ≤ LO ≤ HI"):
        _cfg(wind_mps=(0.5, 0.1))
    with pytest.raises(ValueError, match="a plan file and replan_each exclude each other"):
        _cfg(plan=Path("plan.json"), replan_each=True)
    with pytest.raises(ValueError, match="runs"):
        _cfg(runs=0)
    with pytest.raises(ValueError, match="airframe must be one of default, sih, got 'x500'"):
        _cfg(airframe="x500")


def test_a_run_flies_the_campaigns_airframe(tmp_path):
    spec = draw_runs(_cfg())[0]
    assert "--airframe" not in run_command(_cfg(), spec, None, tmp_path)
    assert run_command(_cfg(airframe="sih"), spec, None, tmp_path)[-2:] == ["--airframe", "sih"]


def test_the_wilson_interval():
    low, high = wilson_interval(19, 20)
    assert low == pytest.approx(0.7639, abs=1e-3) and high == pytest.approx(0.9911, abs=1e-3)
    assert wilson_interval(0, 0) == (0.0, 1.0)


def _row(run: int, status: str, rho: float | None = None, faults=None) -> dict:
    row = {"run": run, "seed": 100 + run, "wind_mps": [0.1, 0.0, 0.0], "faults": faults, "status": status,
           "command": f"logicflight sitl m.yaml --seed {100 + run}", "reason": "x"}
    if rho is not None:
        row.update(rho_flown=rho, rho_planned=0.1, periods=100, fallbacks=1, deadline_misses=0)
    return row


def test_the_verdict_counts_errors_apart(tmp_path):
    rows = [_row(0, "satisfied", 0.1), _row(1, "violated", -0.02, "d1:gust@1+1"), _row(2, "error"),
            _row(3, "satisfied", 0.12)]
    s = write_verdict(_cfg(), rows, tmp_path)
    assert (s["flown"], s["satisfied"], s["errors"]) == (3, 2, 1)
    assert s["satisfied_rate"] == pytest.approx(2 / 3) and s["rho_quantiles"]["p0"] == pytest.approx(-0.02)
    assert s["fallback_share"] == pytest.approx(0.01)
    md = (tmp_path / "campaign.md").read_text()
    assert "satisfied 2 of 3 flights" in md and "1 errors" in md
    worst = md.split("## Worst runs")[1]
    assert worst.index("| 2 | 102 | error") < worst.index("| 1 | 101 | violated")  # errors first, then the lowest ρ
    assert "| d1:gust@1+1 | 1 | 0 | 0 |" in md and (tmp_path / "campaign.png").stat().st_size > 0
    assert summarise([_row(0, "error")])["flown"] == 0


def test_a_row_cut_short_by_a_kill_is_dropped_and_a_broken_file_named(tmp_path):
    (tmp_path / "runs.jsonl").write_text(json.dumps(_row(0, "satisfied", 0.1)) + "\n" + '{"run": 1, "sta')
    assert [r["run"] for r in read_rows(tmp_path)] == [0]
    (tmp_path / "runs.jsonl").write_text('{"run": 1, "sta\n' + json.dumps(_row(0, "satisfied", 0.1)) + "\n")
    with pytest.raises(CampaignError, match="line 1 is not a verdict row"):
        read_rows(tmp_path)


def test_a_run_past_its_deadline_is_killed_with_its_children_and_counted_as_an_error(tmp_path):
    marker = tmp_path / "child.pid"
    cmd = [sys.executable, "-c", "import subprocess, sys, time; "
           f"p = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)']); "
           f"open({str(marker)!r}, 'w').write(str(p.pid)); time.sleep(60)"]
    started = time.monotonic()
    row = fly_run(cmd, str(tmp_path / "run"), 3.0, {"run": 0})
    assert time.monotonic() - started < 20
    assert row["status"] == "error" and "still running at the 3 s deadline: killed" in row["reason"]
    stat = Path(f"/proc/{int(marker.read_text())}/stat")
    time.sleep(0.5)
    assert not stat.exists() or stat.read_text().split(") ")[1][0] == "Z"  # its children went with it
    row = fly_run([sys.executable, "-c", "print('no autopilot within 10 s')"], str(tmp_path / "r2"), 30, {"run": 1})
    assert row["status"] == "error" and "no report (exit code 0): no autopilot within 10 s" in row["reason"]


def test_a_campaign_folder_resumes_only_with_its_own_settings(tmp_path):
    cfg = _cfg(runs=1, seed=1)
    (tmp_path / "runs.jsonl").write_text(json.dumps(_row(0, "satisfied", 0.1)) + "\n")
    (tmp_path / "campaign.json").write_text(cfg.model_dump_json())
    rows = run_campaign(cfg, tmp_path, say=lambda _: None)  # nothing left to fly
    assert [r["run"] for r in rows] == [0] and not (tmp_path / "plan.json").exists()
    with pytest.raises(CampaignError, match=r"other settings \(seed\)"):
        run_campaign(_cfg(runs=1, seed=2), tmp_path, say=lambda _: None)


def _campaign(out: Path, *extra: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "logicflight", "campaign", str(MISSION), "--out", str(out),
                           "--drones", "1", "--start-in", "15", "--wind", "0..0.3", "--start-error", "0.03", *extra],
                          capture_output=True, text=True, timeout=timeout)


def _check_flown(out: Path, runs: int) -> list[dict]:
    rows = sorted(read_rows(out), key=lambda r: r["run"])
    assert [r["run"] for r in rows] == list(range(runs))
    for r in rows:
        assert r["status"] in ("satisfied", "violated"), r  # flown and scored, no errors
        assert (Path(r["out"]) / "flight.csv").exists() and (Path(r["out"]) / "report.md").exists()
        assert json.loads((Path(r["out"]) / "plan.json").read_text()) == json.loads((out / "plan.json").read_text())
    assert len({r["seed"] for r in rows}) == runs
    assert "satisfied" in (out / "campaign.md").read_text()
    return rows


def test_a_campaign_of_four_flights_two_at_a_time_interrupted_and_resumed(tmp_path):
    out = tmp_path / "c"
    args = [sys.executable, "-m", "logicflight", "campaign", str(MISSION), "--out", str(out), "--drones", "1",
            "--start-in", "15", "--wind", "0..0.3", "--start-error", "0.03", "--runs", "4", "--workers", "2",
            "--seed", "3"]
    first = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 300
        while not read_rows(out) and first.poll() is None:
            assert time.monotonic() < deadline, "no run ended within 300 s"
            time.sleep(0.5)
        # stopped while its other runs fly: SIGTERM, which every command takes as Ctrl-C (a SIGINT
        # is ignored by a process that a shell started in the background, as CI may start the suite)
        first.send_signal(signal.SIGTERM)
        first.wait(60)
    finally:
        if first.poll() is None:
            first.kill()
            first.wait(10)
    done = read_rows(out)
    assert 1 <= len(done) < 4 and first.returncode != 0, first.stdout.read()[-3000:]
    time.sleep(1.0)
    flying = subprocess.run(["pgrep", "-f", str(out)], capture_output=True, text=True).stdout.split()
    assert not flying, f"flights outlived the stopped campaign: {flying}"
    r = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert f"resuming: {len(done)} runs done, {4 - len(done)} to fly" in r.stdout, r.stdout[-3000:]
    rows = _check_flown(out, 4)
    assert [x for x in rows if x["run"] in {d["run"] for d in done}] == sorted(done, key=lambda x: x["run"])
    assert [x["seed"] for x in rows] == [s.seed for s in draw_runs(_cfg(runs=4, seed=3))]
    assert "satisfied" in r.stdout and "95 % interval" in r.stdout


def test_a_real_flight_past_its_deadline_is_killed_with_every_process_and_counted_as_an_error(tmp_path):
    out = tmp_path / "c"
    r = _campaign(out, "--runs", "1", "--deadline", "12", timeout=240)  # the flight needs 15 s to its t0 alone
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    (row,) = read_rows(out)
    assert row["status"] == "error" and row["reason"] == "still running at the 12 s deadline: killed", row
    assert "0 of 0 flights" in (out / "campaign.md").read_text() and "1 errors" in r.stdout
    time.sleep(1.0)
    left = subprocess.run(["pgrep", "-f", str(out)], capture_output=True, text=True).stdout.split()
    assert not left, f"processes of the killed run are still there: {left}"
    started = (Path(row["out"]) / "sitl.log").read_text()
    assert "started the ground station, 1 vehicles and 1 onboard services" in started  # it was flying


def test_the_default_is_a_flight_per_core_per_two_drones():
    from sitl.campaign import default_workers

    assert (default_workers(2, 2), default_workers(1, 2), default_workers(4, 2), default_workers(4, 16)) == (2, 2, 1, 8)


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_the_same_campaign_on_a_dask_cluster_on_loopback(tmp_path):
    port = _port()
    bin_dir = Path(sys.executable).parent
    procs = [subprocess.Popen([str(bin_dir / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        procs.append(subprocess.Popen([str(bin_dir / "dask"), "worker", f"tcp://127.0.0.1:{port}", "--host",
                                       "127.0.0.1", "--nworkers", "2", "--nthreads", "1", "--no-dashboard"],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        out = tmp_path / "c"
        r = _campaign(out, "--runs", "2", "--cluster", f"tcp://127.0.0.1:{port}", "--seed", "3")
        assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
        rows = _check_flown(out, 2)
        assert [x["seed"] for x in rows] == [s.seed for s in draw_runs(_cfg(runs=2, seed=3))]
    finally:
        for p in reversed(procs):
            p.terminate()
            try:
                p.wait(20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)


def test_campaign_bad_input_is_named_before_anything_flies(tmp_path):
    def campaign(*args):
        return subprocess.run([sys.executable, "-m", "logicflight", "campaign", *args], capture_output=True, text=True,
                              timeout=120)

    out = tmp_path / "c"
    r = campaign(str(MISSION), "--runs", "1", "--out", str(out), "--wind", "fast")
    assert r.returncode == 2 and "--wind 'fast': expected LO..HI" in r.stderr
    r = campaign(str(MISSION), "--runs", "1", "--out", str(out), "--wind", "0.5..0.1")
    assert r.returncode == 2 and "wind range 0.5..0.1" in r.stderr
    (tmp_path / "p.json").write_text("{}")
    r = campaign(str(tmp_path / "p.json"), "--runs", "1", "--out", str(out))
    assert r.returncode == 2 and "p.json: schema" in r.stderr
    assert not (out / "runs.jsonl").exists()
