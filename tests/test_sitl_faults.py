"""Faults in SITL flights: each configured action happens, and the other drone keeps flying."""

import re

import pytest

from groundstation.examples import MISSIONS_DIR
from sitl.faults import ACTIONS, parse_faults
from tests.test_cli import run

MISSION = str(MISSIONS_DIR / "reach-avoid-2.yaml")


def _fly(tmp_path, faults):
    r = run("sitl", MISSION, "--out", str(tmp_path), "--faults", faults, "--timeout", "120", timeout=240)
    logs = {d: (tmp_path / f"onboard_{d}.log").read_text() for d in ("d1", "d2")}
    assert "plan flown" in logs["d2"] and "landed" in logs["d2"], logs["d2"][-1500:]  # the other one flies on
    return r, logs


def _kind(fault: str) -> str:
    return parse_faults(fault, ["d1", "d2"])[0].kind


@pytest.mark.parametrize("fault", ["d1:camera-blackout@1+4", "d1:garbage-frames@1+4", "d1:stall@2+2",
                                   "d1:stall-blocking@2+3", "d1:loop-exception@2+0"])
def test_fault_triggers_its_action(tmp_path, fault):
    r, logs = _fly(tmp_path, fault)
    assert re.search(ACTIONS[_kind(fault)], logs["d1"]), logs["d1"][-2000:]
    assert "landed" in logs["d1"]  # the action ends on the ground, not in a crash


@pytest.mark.parametrize("fault", ["d1:link@0+4", "d1:mavlink-loss@0+6:0.2", "d1:gust@2+1:2.0"])
def test_drone_flies_through_fault(tmp_path, fault):
    r, logs = _fly(tmp_path, fault)
    assert re.search(ACTIONS[_kind(fault)], logs["d1"]), logs["d1"][-2000:]
    assert "flown robustness" in r.stdout


def test_vo_restarts_from_the_autopilot_after_a_short_loss(tmp_path):
    # 0.15 s of noise frames: the VO loses track, the service restarts it from the autopilot's
    # pose (not from its own last valid pose, behind the drone) and flies on
    r, logs = _fly(tmp_path, "d1:garbage-frames@2+0.15")
    assert re.search(r"estimator restarted from the autopilot's pose \((invalid: .+|rejected by the gate|outside its contract)\)",
                     logs["d1"]), logs["d1"][-2000:]
    assert "plan flown" in logs["d1"] and "landed" in logs["d1"], logs["d1"][-2000:]
    assert re.search(r"[1-9]\d* estimator restarts", logs["d1"])
