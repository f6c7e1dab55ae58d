"""QGroundControl .plan export, checked against the documented format rules."""

import json

import numpy as np
import pytest

from groundstation.mission import mission_from_dict
from groundstation.planner import FleetPlanner
from groundstation.qgc import no_fly_sets, qgc_plan, write_qgc_plans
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
        assert item["command"] in (16, 21, 22) and item["frame"] == 3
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


def test_qgc_plans_follow_the_format_and_the_trajectory(tmp_path, plan):
    paths = write_qgc_plans(plan, tmp_path)
    assert [p.name for p in paths] == ["d1.plan", "d2.plan"]
    for path, drone in zip(paths, plan.drones):
        doc = json.loads(path.read_text())
        check_documented_format(doc)
        items = doc["mission"]["items"]
        assert items[0]["command"] == 22 and len(items) == len(drone.trajectory.waypoints)
        # 1 m east is about 1 / (111320 cos(lat)) degrees of longitude
        lat0, lon0 = items[0]["params"][4:6]
        lat1, lon1 = items[1]["params"][4:6]
        dx, dy = drone.trajectory.waypoints[1, :2] - drone.trajectory.waypoints[0, :2]
        assert (lon1 - lon0) * 111320 * np.cos(np.radians(lat0)) == pytest.approx(dx, abs=0.01)
        assert (lat1 - lat0) * 111132 == pytest.approx(dy, abs=0.02)
        fences = doc["geoFence"]["polygons"]
        assert [f["inclusion"] for f in fences] == [True, False]  # workspace, then "unsafe"


def test_no_fly_sets_are_the_negated_ones(plan):
    assert list(no_fly_sets(plan.mission)) == ["unsafe"]


def test_export_needs_an_origin():
    p = FleetPlanner(mission_from_dict(GOOD), mode="B").plan()
    with pytest.raises(ValueError, match="origin"):
        qgc_plan(p, p.drones[0])
