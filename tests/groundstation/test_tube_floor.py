"""Tube floors: the planner leaves every drone at least the tube asked for, certifies it with
the floored spec, and names the drone, time and atom where it cannot."""

import copy

import numpy as np
import pytest

from groundstation.examples import builtin_mission
from groundstation.mission import MissionError, mission_from_dict
from groundstation.planner import DENSE_FACTOR, FleetPlanner, plan_with_fallback
from groundstation.stl import Spec
from groundstation.stl.sets import Ball, Box, Polytope
from groundstation.tube_floor import TubeFloorError, floored_mission, offset_set
from tests.groundstation.test_mission import GOOD
from tests.groundstation.test_planner import BALL_GOAL


@pytest.mark.parametrize("s", [Box([-1, -1, 0], [1, 1, 1.5]), Ball([1.2, 1.2, 1.0], 0.4),
                               Polytope([[1, 1, 0], [-1, 0, 0], [0, -1, 0], [0, 0, 1]], [2, 1, 1, 1.5]),
                               Box([0, 0, 0], [1, 1, 1]).complement()])
def test_an_offset_set_moves_every_margin_by_the_room_it_needs(s):
    """margin(offset(S, r)) = margin(S) − r·L: L = 1 for boxes, the face's |a|₁ for polytopes
    (on the face that decides), √3 for balls; complements move the other way round."""
    rng = np.random.default_rng(1)
    p = rng.uniform(-2, 2, (500, 3))
    r = 0.07
    moved = offset_set(s, r, "S").margin(p)
    inner = getattr(s, "inner", s)
    if isinstance(inner, Polytope):
        L = np.abs(inner.A).sum(axis=1)  # each face moved by its own constant
        face = np.argmin(inner.b - p @ inner.A.T, axis=1)
        assert np.all(moved <= s.margin(p) - r * L[face] + 1e-12)
        assert np.all(moved >= s.margin(p) - r * L.max() - 1e-12)
    else:
        L = np.sqrt(3) if isinstance(inner, Ball) else 1.0
        np.testing.assert_allclose(moved, s.margin(p) - r * L, atol=1e-12)


@pytest.mark.parametrize("floor", [0.06, 0.1])
@pytest.mark.parametrize("which", ["builtin", "ball"])
def test_every_tube_is_at_least_its_floor_and_the_spec_still_holds(which, floor):
    mission = builtin_mission("reach-avoid-2") if which == "builtin" else mission_from_dict(BALL_GOAL)
    plan = FleetPlanner(mission, tube_floor_m={d.id: floor for d in mission.drones}).plan()
    assert plan.satisfied and plan.floor_met and plan.rho_floor > 0
    for d in plan.drones:
        assert d.tube.min() >= floor, (d.id, d.tube.min())
    # the tube is a promise: pushed to the corners of a tube of the floor's width, the drones
    # keep the mission's own spec
    m = plan.mission
    t = np.linspace(0, m.horizon, int(round(m.horizon / m.sample_period)) * DENSE_FACTOR + 1)
    spec = Spec.build(m.formula, signals={d.id: ("x", "y", "z") for d in m.drones}, sets=m.sets,
                      period=m.sample_period / DENSE_FACTOR)
    rng = np.random.default_rng(0)
    for _ in range(20):
        flown = {d.id: d.trajectory.sample(t)[0] + floor * rng.choice([-1.0, 1.0], (t.size, 3)) for d in plan.drones}
        assert spec.robustness(flown) > 0


def test_without_a_floor_the_narrowest_tube_is_narrower():
    mission = builtin_mission("reach-avoid-2")
    free = FleetPlanner(mission).plan()
    assert free.rho_floor is None and free.floor_met and free.tube_floor_m == {}
    assert min(d.tube.min() for d in free.drones) < 0.08  # the separation at the goal: 0.054 m


def test_a_floor_that_cannot_be_met_names_the_drone_the_time_and_the_atom():
    # both drones must reach the 0.5 m goal box in 6 s and, with 0.2 m tubes, keep
    # 0.2 + 2√3·0.2 m apart: the first one cannot make room for the second in time
    mission = mission_from_dict(GOOD)
    plan = FleetPlanner(mission, tube_floor_m={"d1": 0.2, "d2": 0.2}).plan()
    assert plan.satisfied and not plan.floor_met and plan.rho_floor <= 0
    message = plan.floor_failure()
    assert "the tube floor (d" in message and "0.200 m" in message and "at t = " in message and "binds" in message
    assert any(f"{d} in {s}" in message or "dist(d1, d2)" in message for d in ("d1", "d2") for s in ("unsafe", "goal"))
    assert "@" not in message  # the sets by their own names



def test_a_plan_short_of_its_floor_is_tried_with_the_other_solver():
    # satisfied but short of the floor: the fallback goes by the floored score, not by ρ alone
    heard = []
    planner, plan = plan_with_fallback(mission_from_dict(GOOD), tube_floor_m={"d1": 0.2, "d2": 0.2},
                                       say=heard.append)
    assert heard[0].startswith("slp-joint did not meet the tube floor (floored robustness ")
    assert heard[0].endswith("trying slp-blocks")
    assert heard[1].startswith("slp-blocks: robustness +") and ", floored " in heard[1]
    kept = heard[1].rsplit(" ", 1)[1]
    other = FleetPlanner(mission_from_dict(GOOD), tube_floor_m={"d1": 0.2, "d2": 0.2},
                         solver="slp-joint" if kept == "slp-blocks" else "slp-blocks").plan()
    assert planner.solver == kept and plan.score >= other.score

def test_floors_in_the_mission_file_and_their_errors():
    doc = copy.deepcopy(GOOD)
    doc["tube"] = {"min": 0.05}
    doc["drones"][1]["tube"] = {"min": 0.08}
    m = mission_from_dict(doc)
    assert [d.tube_min_m for d in m.drones] == [0.05, 0.08]
    assert FleetPlanner(m).tube_floor == {"d1": 0.05, "d2": 0.08}
    for bad, words in (({"min": -0.1}, "tube.min"), ({"min": float("inf")}, "tube.min"), ({"max": 1}, "tube")):
        doc["tube"] = bad
        with pytest.raises(MissionError, match=words):
            mission_from_dict(doc)
    with pytest.raises(ValueError, match="unknown drones"):
        FleetPlanner(mission_from_dict(GOOD), tube_floor_m={"d9": 0.1})
    with pytest.raises(TubeFloorError, match="set 'goal' is narrower than the tube floor asks"):
        floored_mission(mission_from_dict(GOOD), {"d1": 0.3})
