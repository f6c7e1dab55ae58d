"""QGroundControl .plan export, checked against the documented format rules."""

import json

import numpy as np
import pymap3d
import pytest

from groundstation.examples import builtin_mission
from groundstation.mission import mission_from_dict
from groundstation.planner import FleetPlanner
from groundstation.qgc import fence_notes, no_fly_sets, qgc_plan, write_qgc_plans
from tests.groundstation.test_mission import GOOD


def _clockwise(poly):
    """Shoelace area in (lon, lat) with lon east / lat north: negative = clockwise."""
    p = np.array([[lon, lat] for lat, lon in poly])
    x, y = p[:, 0], p[:, 1]
    return 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) < 0


def check_documented_format(doc):
    assert doc["fileType"] == "Plan" and doc["version"] == 1
    m = doc["mission"]
    assert m["version"] == 2 and m["firmwareType"] == 12 and m["vehicleType"] == 2
    assert len(m["plannedHomePosition"]) == 3 and m["items"], "a plan needs a mission item"
    for i, item in enumerate(m["items"], start=1):
        assert item["type"] == "SimpleItem" and item["doJumpId"] == i
        assert (item["command"], item["frame"]) in ((16, 3), (21, 3), (22, 3), (178, 2))
        assert len(item["params"]) == 7 and isinstance(item["autoContinue"], bool)
        assert all(v is None or np.isfinite(v) for v in item["params"])
    fence = doc["geoFence"]
    assert fence["version"] == 2
    for poly in fence["polygons"]:
        assert poly["version"] == 1 and isinstance(poly["inclusion"], bool) and len(poly["polygon"]) >= 3
        assert _clockwise(poly["polygon"])
    assert doc["rallyPoints"]["version"] == 2


@pytest.fixture(scope="module")
def plan():
    doc = dict(GOOD, origin={"lat": 47.397742, "lon": 8.545594, "alt": 488.0})
    return FleetPlanner(mission_from_dict(doc), mode="B").plan()


def _enu(doc_item_or_point, origin):
    lat, lon = doc_item_or_point
    e, n, _ = pymap3d.geodetic2enu(lat, lon, origin.alt, origin.lat, origin.lon, origin.alt)
    return np.array([e, n])


def _inside_polygon(xy, corners):
    lo, hi = corners.min(axis=0), corners.max(axis=0)  # the exported polygons are boxes' footprints
    return bool(np.all(xy >= lo - 1e-6) and np.all(xy <= hi + 1e-6))


def test_qgc_plans_follow_the_format_and_the_trajectory(tmp_path, plan):
    paths = write_qgc_plans(plan, tmp_path)
    assert [p.name for p in paths] == ["d1.plan", "d2.plan"]
    for path, drone in zip(paths, plan.drones):
        doc = json.loads(path.read_text())
        check_documented_format(doc)
        items = doc["mission"]["items"]
        W, T = drone.trajectory.waypoints, drone.trajectory.T
        assert items[0]["command"] == 22 and items[-1]["command"] == 21  # take off at the start, land at the end
        nav = [it for it in items if it["command"] == 16]
        assert len(nav) == len(W) - 1  # no waypoint of this plan is a stay
        assert doc["mission"]["plannedHomePosition"][:2] == items[0]["params"][4:6]  # home at the drone's start
        # 1 m east is about 1 / (111320 cos(lat)) degrees of longitude
        lat0, lon0 = items[0]["params"][4:6]
        lat1, lon1 = nav[0]["params"][4:6]
        dx, dy = W[1, :2] - W[0, :2]
        assert (lon1 - lon0) * 111320 * np.cos(np.radians(lat0)) == pytest.approx(dx, abs=0.01)
        assert (lat1 - lat0) * 111132 == pytest.approx(dy, abs=0.02)
        # the speed items keep the plan's timing: every leg takes one period
        speeds = [it["params"][1] for it in items if it["command"] == 178]
        legs = np.linalg.norm(np.diff(W, axis=0), axis=1)
        assert np.allclose(legs / np.array(speeds), T)


@pytest.fixture(scope="module")
def builtin_plan():
    return FleetPlanner(builtin_mission("reach-avoid-2"), mode="R").plan()


@pytest.mark.parametrize("which", ["plan", "builtin_plan"])
def test_the_fence_never_fences_in_the_path_and_says_what_it_leaves_out(request, which):
    # a 2-D exclusion stands for every height: a no-fly box the path passes over is left
    # out of that drone's fence (and said so), every other one keeps the path outside it
    plan = request.getfixturevalue(which)
    o, boxes = plan.mission.origin, no_fly_sets(plan.mission)
    notes = fence_notes(plan)
    for drone in plan.drones:
        polygons = qgc_plan(plan, drone)["geoFence"]["polygons"]
        corners = [np.array([_enu(q, o) for q in f["polygon"]]) for f in polygons]
        assert polygons[0]["inclusion"] and all(_inside_polygon(xy, corners[0]) for xy in drone.p[:, :2])
        for f, c in zip(polygons[1:], corners[1:]):
            assert not f["inclusion"] and not any(_inside_polygon(xy, c) for xy in drone.p[:, :2])
        fenced = {(round(c.min(axis=0)[0], 3), round(c.min(axis=0)[1], 3)) for c in corners[1:]}
        for name, box in boxes.items():
            over = any(_inside_polygon(xy, np.array([box.lo[:2], box.hi[:2]])) for xy in drone.p[:, :2])
            left_out = (round(box.lo[0], 3), round(box.lo[1], 3)) not in fenced
            assert not over or left_out, (drone.id, name)
            assert left_out == any(n.startswith(f"{drone.id}: no-fly set {name!r} is not in the fence") for n in notes)


def test_a_no_fly_box_the_path_keeps_clear_of_is_fenced(tmp_path):
    doc = dict(GOOD, origin={"lat": 47.397742, "lon": 8.545594, "alt": 488.0})
    doc["sets"] = dict(doc["sets"], tower={"box": {"min": [1.0, -2.0, 0.0], "max": [2.0, -1.2, 2.0]}})
    doc["spec"] = "forall d: G[0,6] !(d in tower) & G[0,6] !(d in unsafe) & F[0,6] (d in goal)"
    p = FleetPlanner(mission_from_dict(doc), mode="B").plan()
    assert p.satisfied
    tower = (1.0, -2.0)
    for drone in p.drones:
        fence = qgc_plan(p, drone)["geoFence"]["polygons"]
        lows = [tuple(np.round(np.array([_enu(q, p.mission.origin) for q in f["polygon"]]).min(axis=0), 3))
                for f in fence[1:]]
        assert tower in lows  # the path keeps clear of the tower's footprint: it is fenced


def test_no_fly_sets_are_the_negated_ones(plan):
    assert list(no_fly_sets(plan.mission)) == ["unsafe"]


def test_export_needs_an_origin():
    p = FleetPlanner(mission_from_dict(GOOD), mode="B").plan()
    with pytest.raises(ValueError, match="origin"):
        qgc_plan(p, p.drones[0])
