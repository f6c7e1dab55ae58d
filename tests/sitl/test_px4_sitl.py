"""The real PX4 (SITL with SIH) as a SITL vehicle: finding the build, instances, homes, the
ground-truth tap, the motion-capture position source, and PX4's own checks and failsafes
through the onboard service's link."""

import asyncio
import os
import subprocess
import time

import numpy as np
import pytest

from onboard.log_rows import read_log
from onboard.vehicle.frames import geodetic_of
from onboard.vehicle.link import AutopilotLink, LinkConfig, LinkError, SetpointENU, odometry_quality
from sitl.vehicle import px4_sitl
from sitl.vehicle.px4_sitl import PX4NotFound, SIHVehicle, claim_instances, find_px4, px4_home

pytestmark = pytest.mark.realtime  # flights against the clock: see tests/conftest.py

ORIGIN = (47.397742, 8.545594, 488.0)


needs_px4 = pytest.mark.skipif(os.environ.get("LOGICFLIGHT_NO_PX4") == "1",
                               reason="LOGICFLIGHT_NO_PX4=1: the PX4 SITL tests are switched off")
"""The tests against the real PX4 run wherever the suite runs (they fail, saying how to get a
build, when there is none); only an explicit LOGICFLIGHT_NO_PX4=1 leaves them out."""


def test_home_is_the_start_rounded_to_what_px4_stores():
    home, home_enu = px4_home(ORIGIN, (3.0, -2.0, 0.0))
    assert all(float(np.float32(x)) == x for x in home)  # PX4's SIH_LOC_* are 32-bit floats
    assert np.abs(home_enu - [3.0, -2.0, 0.0]).max() < 0.7  # a float32 step in latitude is 0.6 m here
    assert np.allclose(geodetic_of(ORIGIN, home_enu), home, rtol=0, atol=1e-9)  # where PX4 will really be


def test_a_bad_px4_sitl_dir_says_how_to_get_one(tmp_path, monkeypatch):
    monkeypatch.setenv("PX4_SITL_DIR", str(tmp_path))
    with pytest.raises(PX4NotFound, match=r"PX4_SITL_DIR=.* has no bin/px4 and etc/.*make px4_sitl_default"):
        find_px4()


def test_no_build_at_all_says_how_to_get_one(tmp_path, monkeypatch):
    monkeypatch.delenv("PX4_SITL_DIR", raising=False)
    monkeypatch.setattr(px4_sitl, "bundled_archive", lambda: tmp_path / "missing.tar.xz")
    with pytest.raises(PX4NotFound, match="PX4_SITL_DIR is not set and .*missing.tar.xz does not exist"):
        find_px4()


def test_instances_are_claimed_once(monkeypatch, tmp_path):
    monkeypatch.setattr(px4_sitl.tempfile, "gettempdir", lambda: str(tmp_path))
    first = claim_instances(2)
    try:
        second = claim_instances(1)
        try:
            assert {i for i, _ in first}.isdisjoint(i for i, _ in second)
        finally:
            for _, lock in second:
                lock.close()
        with pytest.raises(RuntimeError, match="10 PX4 instances asked for, [0-8] free of 10"):
            claim_instances(10)
    finally:
        for _, lock in first:
            lock.close()


def test_fleet_and_harness_refuse_what_px4_cannot_do(tmp_path):
    from groundstation.examples import MISSIONS_DIR
    from sitl.harness import fly_mission
    from sitl.vehicle.fleet import Fleet

    with pytest.raises(ValueError, match="autopilot must be one of emulator, px4, got 'ardupilot'"):
        Fleet(1, autopilot="ardupilot")
    with pytest.raises(ValueError, match="position_source must be one of gps, mocap, got 'rtk'"):
        Fleet(1, autopilot="px4", position_source="rtk")
    with pytest.raises(ValueError, match="the faults gust are the emulator's; PX4 SIH cannot inject them"):
        fly_mission(MISSIONS_DIR / "reach-avoid-2.yaml", tmp_path, autopilot="px4", faults="d1:gust@1+1")
    assert not (tmp_path / "plan.json").exists()  # refused before planning


def test_odometry_quality_grows_with_the_features():
    assert odometry_quality(0) == 1 and odometry_quality(50) == 50 and odometry_quality(5000) == 100


def test_the_link_refuses_another_system_id():
    from sitl.ports import free_port
    from sitl.vehicle.px4 import EmulatedPX4, VehicleConfig

    companion = free_port()
    v = EmulatedPX4(VehicleConfig(instance=1, companion_port=companion, port=free_port())).start()

    async def go():
        async with AutopilotLink(LinkConfig(url=f"udpin://127.0.0.1:{companion}", sysid=2)):
            pass

    try:
        with pytest.raises(LinkError, match="has system id 1, the configuration expects 2"):
            asyncio.run(go())
    finally:
        v.stop()


def _px4(**kw) -> tuple[SIHVehicle, LinkConfig, list]:
    claimed = claim_instances(1)
    (i, _), = claimed
    home, home_enu = px4_home(ORIGIN, (0.0, 0.0, 0.0))
    v = SIHVehicle(i, home, ORIGIN, **kw).start()
    return v, LinkConfig(url=f"udpin://127.0.0.1:{px4_sitl.OFFBOARD_PORT + i}", sysid=i + 1,
                         home_enu_m=tuple(home_enu), health_timeout_s=40.0), claimed


async def _until(cond, timeout_s: float, what: str) -> None:
    end = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < end, f"timed out waiting for {what}"
        await asyncio.sleep(0.1)


@needs_px4
def test_px4_refuses_arming_on_a_parameter_mismatch_and_holds_when_offboard_is_lost():
    # on motion capture: with GPS, EKF2's estimate (and so where Hold holds) wanders by decimetres
    v, cfg, claimed = _px4(params={"COM_OBL_RC_ACT": 5, "COM_OF_LOSS_T": 0.5}, position_source="mocap")

    async def go():
        wrong = cfg.model_copy(update={"expected_params": {"COM_OBL_RC_ACT": 4}})
        async with AutopilotLink(wrong) as link:
            with pytest.raises(LinkError, match="COM_OBL_RC_ACT = 5, expected 4"):
                await link.arm()
            await asyncio.sleep(0.5)
            assert not v.tap.armed  # refused before arming
        right = cfg.model_copy(update={"expected_params": {"COM_OBL_RC_ACT": 5, "COM_OF_LOSS_T": 0.5}})
        async with AutopilotLink(right) as link:
            await link.arm()
            await link.takeoff(1.5)  # (returns 0.2 m below the altitude, still climbing)
            await _until(lambda: abs(link.latest.velocity_mps[2]) < 0.1, 10, "the climb ended")
            await link.start_offboard(SetpointENU(position_m=link.latest.position_m.copy()))
            await _until(lambda: v.tap.mode == "OFFBOARD", 5, "OFFBOARD")
            link.watchdog.stop()  # as if the process died: no watchdog, no land on close
        # MAVSDK and its re-sending are gone: PX4's own offboard-loss failsafe must act
        await _until(lambda: v.tap.mode == "LOITER", 5, "PX4's failsafe: COM_OBL_RC_ACT = 5 (hold)")
        p = v.p.copy()
        await asyncio.sleep(2.0)
        assert v.tap.armed and np.abs(v.p - p).max() < 0.3  # holding where it was

    try:
        asyncio.run(go())
    finally:
        v.stop()
        for _, lock in claimed:
            lock.close()


@needs_px4
def test_motion_capture_is_what_px4_flies_on():
    v, cfg, claimed = _px4(position_source="mocap")

    async def go():
        async with AutopilotLink(cfg.model_copy(update={"expected_params": {}})) as link:
            await link.arm()
            await link.takeoff(1.5)
            errors = []
            for _ in range(180):  # 9 s: two periods of the sway below
                await asyncio.sleep(0.05)
                errors.append(link.latest.position_m - v.p)
            return np.array(errors)

    try:
        errors = asyncio.run(go())
    finally:
        v.stop()
        for _, lock in claimed:
            lock.close()
    # EKF2 on 2 mm motion capture: centimetres, where SIH's GPS leaves it 0.2–0.7 m off and a
    # wrong frame or origin metres. Not millimetres: PX4 hovers swaying ±0.14 m on SIH's noisy
    # IMU and EKF2's estimate trails the truth by 0.10–0.15 s (px4_sitl.MOCAP_PARAMS), so the
    # error follows the sway's speed (1.9 cm rms measured; 4 cm on EKF2's default IMU noise)
    assert np.abs(errors.mean(axis=0)).max() < 0.02, errors.mean(axis=0)  # no offset
    rms = np.sqrt(np.mean(errors ** 2, axis=0))
    assert rms.max() < 0.04, rms
    assert np.isfinite(errors).all()


@needs_px4
def test_px4_flies_the_builtin_mission_securely_through_a_ground_link_cut(tmp_path):
    """As deployed: the real autopilot, the fleet's Zenoh over mutual TLS with the per-drone
    ACL, the drones on PX4's position. What this does not assert is the tube: on PX4 it is not
    kept yet (the robust MPC is admissible only where the tube is wide; docs/sitl.md, the real PX4),
    so the test checks the spec, the chain, the failsafe path and that the controller chose
    among admissible settings wherever it was not on its fallback."""
    from groundstation.examples import MISSIONS_DIR

    r, px4s = _fly_watching_px4(["sitl", str(MISSIONS_DIR / "reach-avoid-2.yaml"), "--autopilot", "px4",
                                 "--estimator", "autopilot", "--secure", "--faults", "d1:link@1+3",
                                 "--out", str(tmp_path), "--timeout", "120"], timeout_s=300)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert "flown robustness +" in r.stdout and "(satisfied)" in r.stdout, r.stdout
    for d in ("d1", "d2"):  # d1 flies on through the cut, d2 is not touched by it
        log = (tmp_path / f"onboard_{d}.log").read_text()
        assert "plan flown" in log and "landed" in log, log[-2000:]
        assert "connected to system" in log and "parameters as expected" in log, log[-2000:]
        rows = read_log(tmp_path / f"onboard_{d}.jsonl")
        decided = [r for r in rows if not r["fallback"]]
        assert decided and all(r["setting"] in r["admissible"] for r in decided), d
    truth = np.loadtxt(tmp_path / "vehicles" / "vehicle1.csv", delimiter=",", skiprows=1, usecols=range(4))
    assert truth[:, 3].max() > 1.0  # SIH's ground truth: it really flew
    assert (tmp_path / "flight.csv").is_file() and (tmp_path / "report.md").is_file()
    assert "tls/127.0.0.1:" in (tmp_path / "onboard_d1.yaml").read_text()  # the flight's Zenoh was TLS
    assert len(px4s) == 2 and not [p.pid for p in px4s if p.is_running()]  # every PX4 it started has ended


def _fly_watching_px4(args: list[str], timeout_s: float) -> tuple[subprocess.CompletedProcess, list]:
    """Run ``logicflight ARGS`` and collect, while it runs, the PX4 processes among its
    descendants (a PX4 of another flight on the machine, a second copy of the suite's, is not
    one of them)."""
    import sys
    import threading

    import psutil

    proc = subprocess.Popen([sys.executable, "-m", "logicflight", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    seen: dict[int, psutil.Process] = {}
    done = threading.Event()

    def watch() -> None:
        flight = psutil.Process(proc.pid)
        while not done.wait(0.5):
            try:
                for child in flight.children(recursive=True):
                    if child.pid not in seen and "logicflight-px4-" in " ".join(child.cmdline()):
                        seen[child.pid] = child
            except psutil.Error:  # the flight, or the child looked at, has just ended
                pass

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    try:
        out, err = proc.communicate(timeout=timeout_s)
    finally:
        done.set()
        watcher.join()
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err), list(seen.values())


@needs_px4
@pytest.mark.slow
@pytest.mark.parametrize("fault", ["d1:stall-blocking@2+3", "d1:loop-exception@2+0", "d1:stop@2+0"])
def test_a_hung_failing_or_stopped_loop_is_caught_on_px4(tmp_path, fault):
    # the link's watchdog, the service's exception path and its stop (SIGTERM), against the
    # autopilot users fly
    import re

    from groundstation.examples import MISSIONS_DIR
    from sitl.faults import ACTIONS, parse_faults
    from tests.test_cli import run

    run("sitl", str(MISSIONS_DIR / "reach-avoid-2.yaml"), "--autopilot", "px4", "--estimator", "autopilot",
        "--faults", fault, "--out", str(tmp_path), "--timeout", "120", timeout=300)
    logs = {d: (tmp_path / f"onboard_{d}.log").read_text() for d in ("d1", "d2")}
    assert re.search(ACTIONS[parse_faults(fault, ["d1", "d2"])[0].kind], logs["d1"]), logs["d1"][-2000:]
    assert "landed" in logs["d1"], logs["d1"][-2000:]
    assert "plan flown" in logs["d2"] and "landed" in logs["d2"], logs["d2"][-2000:]  # the other flies on
    truth = np.loadtxt(tmp_path / "vehicles" / "vehicle1.csv", delimiter=",", skiprows=1, usecols=range(4))
    assert truth[-1, 3] < 0.3  # d1 is down
