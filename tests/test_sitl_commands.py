"""Operator commands typed on `logicflight groundstation`'s stdin, carried out on board in a
SITL flight: hold and resume, a replan taken over in flight, land."""

import re

import numpy as np
import pytest

from groundstation.examples import MISSIONS_DIR
from onboard.log_rows import read_log
from tests.test_cli import run

pytestmark = pytest.mark.realtime  # flights against the clock: see tests/conftest.py

MISSION = str(MISSIONS_DIR / "reach-avoid-2.yaml")
REPLAN_AT_S, HOLD_AT_S, RESUME_AT_S, LAND_AT_S = 0.5, 2.5, 3.5, 4.5


def test_hold_resume_replan_and_land_act_on_board(tmp_path):
    # the replan comes first: from a fleet on its plan it satisfies (after a hold d1 is far
    # behind, and a replan from there need not)
    commands = f"{REPLAN_AT_S}:replan,{HOLD_AT_S}:hold d1,{RESUME_AT_S}:resume d1,{LAND_AT_S}:land d2"
    r = run("sitl", MISSION, "--out", str(tmp_path), "--commands", commands, "--timeout", "150", timeout=260)
    assert "flown robustness" in r.stdout, r.stdout[-2000:] + r.stderr[-2000:]  # flown and scored
    logs = {d: (tmp_path / f"onboard_{d}.log").read_text() for d in ("d1", "d2")}
    gs = (tmp_path / "groundstation.log").read_text()
    assert "sent hold to d1" in gs and "sent resume to d1" in gs and "sent land to d2" in gs, gs[-2000:]
    assert re.search(r"replanned: version \d+", gs), gs[-3000:]

    d1 = logs["d1"]
    assert re.search(r"command hold: holding(.|\n)*command resume: back on the plan at t = ", d1), d1[-3000:]
    assert re.search(r"plan v\d+ taken over at t = \d+\.\d+ s", d1), d1[-3000:]
    assert "plan flown" in d1 and "landed" in d1, d1[-2000:]
    rows = read_log(tmp_path / "onboard_d1.jsonl")
    t = np.array([row["t"] for row in rows])
    t0 = t[0]  # d1 ticks at offset 0: its first period is at t0
    gaps = np.diff(t)
    held = int(np.argmax(gaps))  # no setpoint while PX4 holds
    assert 0.7 < gaps[held] < RESUME_AT_S - HOLD_AT_S + 0.6, gaps[held]
    assert t[held] - t0 < HOLD_AT_S + 0.4  # held within a period of the ground station's stdin handling
    versions = [row["plan_version"] for row in rows]
    assert versions[-1] > versions[0] and sorted(versions) == versions  # the new version flown to the end

    d2 = logs["d2"]
    assert "command land: landing" in d2 and "landed" in d2 and "plan flown" not in d2, d2[-2000:]


def test_operator_commands_parse_in_time_order_and_name_bad_items():
    import pytest

    from sitl.operator import parse_commands

    assert parse_commands("4:replan,1.5:hold d1,2:land all", ["d1", "d2"]) == [
        (1.5, "hold d1"), (2.0, "land all"), (4.0, "replan")]
    with pytest.raises(ValueError, match=r"'2:jump d1': expected SECONDS:COMMAND"):
        parse_commands("2:jump d1", ["d1"])
    with pytest.raises(ValueError, match="no drone 'd9'"):
        parse_commands("2:hold d9", ["d1"])
