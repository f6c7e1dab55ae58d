"""Faults in SITL flights: each configured action happens, and the other drone keeps flying."""

import json
import re

import pytest

from groundstation.examples import MISSIONS_DIR
from onboard.service import EXIT_ESTIMATOR_LOST, EXIT_WATCHDOG
from sitl.faults import ACTIONS, KINDS, parse_faults
from tests.test_cli import run

pytestmark = pytest.mark.realtime  # flights against the clock: see tests/conftest.py

MISSION = str(MISSIONS_DIR / "reach-avoid-2.yaml")


def _fly(tmp_path, faults):
    r = run("sitl", MISSION, "--out", str(tmp_path), "--faults", faults, "--timeout", "120", timeout=240)
    logs = {d: (tmp_path / f"onboard_{d}.log").read_text() for d in ("d1", "d2")}
    assert "plan flown" in logs["d2"] and "landed" in logs["d2"], logs["d2"][-1500:]  # the other one flies on
    return r, logs


def _kind(fault: str) -> str:
    return parse_faults(fault, ["d1", "d2"])[0].kind


# One flight tests two faults, so that the suite stays fast: d1's ends in its action (it
# lands), while d2 flies through one of its own and its whole plan.
FLIGHTS = [("d1:camera-blackout@1+4", "d2:link@0+4"), ("d1:garbage-frames@1+4", "d2:mavlink-loss@0+6:0.2"),
           ("d1:stall@2+2", "d2:gust@2+1:2.0"), ("d1:stall-blocking@2+3", "d2:garbage-frames@2+0.15"),
           ("d1:loop-exception@2+0", None), ("d1:stop@2+0", None)]


# The onboard service's exit code after each action (3: the CLI's internal error, 130: stopped)
ACTION_EXIT_CODES = {"camera-blackout": EXIT_ESTIMATOR_LOST, "garbage-frames": EXIT_ESTIMATOR_LOST,
                     "stall": EXIT_WATCHDOG, "stall-blocking": EXIT_WATCHDOG, "loop-exception": 3, "stop": 130}


@pytest.mark.parametrize("action_fault, through_fault", FLIGHTS)
def test_fault_triggers_its_action_while_the_other_drone_flies_through_its_own(tmp_path, action_fault, through_fault):
    r, logs = _fly(tmp_path, action_fault if through_fault is None else f"{action_fault},{through_fault}")
    assert re.search(ACTIONS[_kind(action_fault)], logs["d1"]), logs["d1"][-2000:]
    assert "landed" in logs["d1"]  # the action ends on the ground, not in a crash
    last = (tmp_path / "vehicles" / "vehicle1.csv").read_text().strip().splitlines()[-1].split(",")
    assert float(last[3]) < 0.1 and last[-1] == "0", last  # d1's true state: down and disarmed
    exit_codes = json.loads((tmp_path / "report.json").read_text())["exit_codes"]
    assert exit_codes["d1"] == ACTION_EXIT_CODES[_kind(action_fault)], exit_codes
    if through_fault is None:
        return
    if _kind(through_fault) == "garbage-frames":
        # 0.15 s of noise frames: the VO loses track, the service restarts it from the autopilot's
        # pose (not from its own last valid pose, behind the drone) and flies on
        assert re.search(r"estimator restarted from the autopilot's pose \((invalid: .+|rejected by the gate|outside "
                         r"its contract)\)", logs["d2"]), logs["d2"][-2000:]
        assert re.search(r"[1-9]\d* estimator restarts", logs["d2"]), logs["d2"][-2000:]
    else:
        assert re.search(ACTIONS[_kind(through_fault)], logs["d2"]), logs["d2"][-2000:]
    assert "flown robustness" in r.stdout


def test_every_fault_kind_is_flown_by_a_test():
    kinds = {_kind(f) for pair in FLIGHTS for f in pair if f is not None}
    assert kinds == set(KINDS)
