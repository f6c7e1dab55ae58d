"""The fleet bound: the least own-task MILP bound of any drone, found with as few MILPs as
the drones' solo plans allow, above every plan of the fleet, cached by mission content."""

import json

import pytest

from groundstation.examples import reach_avoid_mission
from groundstation.fleet_bound import cached_fleet_bound, fleet_bound, mission_key, solo_planners
from groundstation.mission import mission_from_dict
from groundstation.planner import FleetPlanner


@pytest.fixture(scope="module")
def doc():
    """Three drones of map0 at 10 Hz (small MILPs)."""
    d = reach_avoid_mission(3, seed=2)
    d["sample_rate"] = 10
    return d


def test_the_fleet_bound_is_the_least_own_task_bound_and_no_plan_beats_it(doc):
    result = fleet_bound(doc, time_limit_s=60, rel_tol=0.0)
    planner = FleetPlanner(mission_from_dict(doc), mode="R")
    bounds = {d.id: planner.own_task_bound(d.id, time_limit_s=60) for d in planner.mission.drones}
    assert all(b.solved for b in bounds.values())
    least = min(bounds, key=lambda k: bounds[k].bound)
    assert result.solved and result.drone == least
    assert result.bound == pytest.approx(bounds[least].bound, abs=1e-6)
    assert 1 <= result.milps <= len(bounds)
    for name, rho in result.solo_rho.items():  # each solo plan is below its drone's own bound
        assert rho <= bounds[name].bound + 1e-9
    assert planner.plan().rho <= result.bound + 1e-9
    loose = fleet_bound(doc, time_limit_s=60, rel_tol=0.5)  # fewer MILPs, still an upper bound
    assert loose.milps <= result.milps and loose.bound >= result.bound - 1e-9
    assert (1 - loose.rel_tol) * loose.bound <= result.bound + 1e-9


def test_a_cached_bound_is_read_back_and_keyed_by_the_missions_content(doc, tmp_path):
    cache = tmp_path / "bounds.json"
    first, hit = cached_fleet_bound(doc, cache, time_limit_s=60)
    assert not hit and mission_key(doc) in json.loads(cache.read_text())
    again, hit = cached_fleet_bound(doc, cache, time_limit_s=60)
    assert hit and again == first
    other = dict(doc, drones=doc["drones"][:2])
    assert mission_key(other) != mission_key(doc)


def test_each_drone_is_planned_alone_on_its_own_task():
    d = reach_avoid_mission(3, seed=0)
    d["spec"] = "F[0,6] (d1 in goal) & G[0,6] !(d2 in unsafe) & F[0,6] (d3 in goal) & G[0,6] (dist(d1, d2) >= 0.5)"
    solo = solo_planners(d)
    assert [str(p.mission.spec.formula) for p in solo.values()] == [
        "F[0,6] (d1 in goal)", "G[0,6] !(d2 in unsafe)", "F[0,6] (d3 in goal)"]
    d["spec"] = "F[0,6] (d1 in goal) & G[0,6] (dist(d2, d3) >= 0.5)"
    with pytest.raises(ValueError, match="'d2' has no task of its own"):
        solo_planners(d)
