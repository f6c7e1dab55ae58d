"""How the SITL harness plans a flight: within the estimator's altitude envelope, asking
for a margin wider than the tracking error."""

import re

import numpy as np
import pytest
import yaml

from groundstation.examples import reach_avoid_mission
from groundstation.mission import mission_from_dict
from sitl.harness import FLIGHT_TARGET_RHO_M, VO_MIN_ALTITUDE_M, flight_mission, fly_mission, plan_flight


def test_vo_flight_keeps_above_the_minimum_altitude():
    # map0, 2 drones, start set 9: planned on the mission's own workspace, d2 skims the
    # ground (z ≈ 0.1 m) where the downward camera's VO loses track
    mission = mission_from_dict(yaml.safe_load(yaml.safe_dump(reach_avoid_mission(2, seed=9))))
    plan = plan_flight(mission, "vo")
    assert plan.satisfied and plan.rho >= FLIGHT_TARGET_RHO_M
    for d in plan.drones:
        assert d.p[:, 2].min() >= VO_MIN_ALTITUDE_M
        assert d.trajectory.sample(np.linspace(0, mission.horizon, 601))[0][:, 2].min() >= VO_MIN_ALTITUDE_M
    # scored against the mission itself: the plan satisfies its spec too
    dense = {d.id: d.p for d in plan.drones}
    assert mission.spec.robustness(dense) > 0


def test_other_estimators_plan_on_the_whole_workspace():
    mission = mission_from_dict(yaml.safe_load(yaml.safe_dump(reach_avoid_mission(2, seed=9))))
    assert flight_mission(mission, 0.0) is mission
    plan = plan_flight(mission, "autopilot")
    # planned on the mission's own workspace (the VO's is raised to its floor)
    assert plan.satisfied and plan.mission.workspace.lo[2] == mission.workspace.lo[2] == 0.0
    assert plan_flight(mission, "vo").mission.workspace.lo[2] == VO_MIN_ALTITUDE_M


def test_floor_above_a_start_or_the_workspace_is_named():
    doc = reach_avoid_mission(2, seed=0)
    doc["drones"][0]["start"] = [-1.6, -1.6, 0.3]
    with pytest.raises(ValueError, match=r"drone d1 starts at z = 0\.3 m, below .* 0\.4 m"):
        flight_mission(mission_from_dict(doc), 0.4)
    with pytest.raises(ValueError, match="not below the workspace's top"):
        flight_mission(mission_from_dict(reach_avoid_mission(2, seed=0)), 2.5)


def test_mode_b_flight_plans_stop_at_the_first_verified_plan():
    mission = mission_from_dict(yaml.safe_load(yaml.safe_dump(reach_avoid_mission(2, seed=9))))
    plan = plan_flight(mission, "vo", mode="B")
    assert plan.mode == "B" and plan.satisfied and plan.starts == 1
    assert min(d.p[:, 2].min() for d in plan.drones) >= VO_MIN_ALTITUDE_M


def test_flights_leave_the_controller_its_tube_or_say_where_they_cannot():
    from sitl.harness import VO_CONTRACTS, flight_tube_floor_m

    floor = flight_tube_floor_m(VO_CONTRACTS)
    assert 0.03 < floor < 0.15  # the SITL VO and the emulator's model
    assert flight_tube_floor_m(VO_CONTRACTS, "autopilot") == 0.0
    mission = mission_from_dict(yaml.safe_load(yaml.safe_dump(reach_avoid_mission(2, seed=9))))
    plan = plan_flight(mission, "vo", tube_floor_m=floor)
    assert plan.floor_met and all(d.tube.min() >= floor for d in plan.drones)
    with pytest.raises(RuntimeError, match=r"the tube floor \(d[12] 0\.245 m\) cannot be met: at t = \d"):
        plan_flight(mission, "vo", tube_floor_m=0.245)  # the goal box is 0.5 m wide
    with pytest.raises(ValueError, match="set 'goal' is narrower than the tube floor asks"):
        plan_flight(mission, "vo", tube_floor_m=0.25)


@pytest.mark.parametrize("controller, words", [
    ("mpc", "controller must be rampc, sampc, fbl-rmpc or fixed:SETTING, got 'mpc'"),
    ("fixed:999", "controller fixed:999: '999' is not a setting of"),
])
def test_a_bad_controller_is_refused_before_anything_is_planned(tmp_path, controller, words):
    with pytest.raises(ValueError, match=re.escape(words)):  # the mission file is not even read
        fly_mission(tmp_path / "no-such-mission.yaml", tmp_path / "out", controller=controller)
    assert not (tmp_path / "out").exists()
