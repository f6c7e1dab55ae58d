"""Mission files: the documented example loads; bad files name file, key path and problem."""

import copy

import pytest

from groundstation.examples import MISSIONS_DIR, reach_avoid_mission
from groundstation.mission import MissionError, load_mission, mission_from_dict

GOOD = {
    "name": "t", "period": 1.0, "sample_rate": 20, "horizon": 6.0,
    "workspace": {"min": [-2, -2, 0], "max": [2, 2, 2]}, "limits": {"v_max": 0.751, "a_max": 1.0},
    "separation": 0.2, "trajectory": "free-velocity",
    "sets": {"unsafe": {"box": {"min": [-1, -1, 0], "max": [1, 1, 1.5]}},
             "goal": {"box": {"min": [1.5, 1.5, 0.5], "max": [2, 2, 1]}}},
    "drones": [{"id": "d1", "start": [-1.5, -1.5, 1.75]},
               {"id": "d2", "sysid": 7, "start": [-1.8, 0.5, 1.75], "limits": {"v_max": 0.7}}],
    "spec": "forall d: G[0,6] !(d in unsafe) & F[0,6] (d in goal)",
}


def test_documented_mission_loads():
    m = mission_from_dict(GOOD)
    assert [d.sysid for d in m.drones] == [1, 7]
    assert m.drones[1].v_max == 0.7 and m.drones[1].a_max == 1.0
    assert m.n_waypoints == 6 and m.samples_per_segment == 20
    assert "dist(d1, d2) >= 0.2" in str(m.spec.formula)
    assert load_mission(MISSIONS_DIR / "reach-avoid-2.yaml").drone_ids == ["d1", "d2"]


def _bad(change):
    doc = copy.deepcopy(GOOD)
    change(doc)
    with pytest.raises(MissionError) as e:
        mission_from_dict(doc, "m.yaml")
    return str(e.value)


@pytest.mark.parametrize("change, words", [
    (lambda d: d.pop("period"), "m.yaml: period: Field required"),
    (lambda d: d["drones"][1].update(start=[0, 0]), "m.yaml: drones.1.start"),
    (lambda d: d["drones"][0].update(id="bad id"), "drones.0.id"),
    (lambda d: d["drones"][1].update(id="d1"), "drones.1.id: duplicate drone id 'd1'"),
    (lambda d: d["drones"][0].update(start=[5, 0, 1]), "drones.0.start: [5.0, 0.0, 1.0] is outside the workspace"),
    (lambda d: d["limits"].update(v_max=-1), "limits.v_max"),
    (lambda d: d.update(trajectory="zigzag"), "trajectory"),
    (lambda d: d.update(horizon=6.5), "horizon: 6.5 s must be a whole number of periods"),
    (lambda d: d.update(spec="forall d: G[0,6] !(d in nowhere)"), "spec: line 1, column 20: unknown set 'nowhere'"),
    (lambda d: d.update(spec="G[0,6] (d1 in goal"), "spec: line 1"),
    (lambda d: d.update(spec="F[0,10] (d1 in goal)"), "past the mission horizon"),
    (lambda d: d["sets"].update(flat={"box": {"min": [0, 0], "max": [1, 1]}}), "sets.flat: sets are 3-D"),
    (lambda d: d.update(colour="red"), "colour: Extra inputs are not permitted"),
    (lambda d: d["drones"][0].update(sysid=7), "MAVLink system id 7 is used twice"),
])
def test_bad_missions_are_reported_clearly(change, words):
    assert words in _bad(change)


def test_several_problems_are_all_reported():
    msg = _bad(lambda d: (d.update(horizon=6.5), d["drones"][1].update(id="d1")))
    assert "horizon" in msg and "duplicate" in msg


def test_bad_yaml_names_line(tmp_path):
    (tmp_path / "m.yaml").write_text("name: x\nperiod: [1\n")
    with pytest.raises(MissionError, match="m.yaml: line 3"):
        load_mission(tmp_path / "m.yaml")


def test_benchmark_missions_are_valid():
    from groundstation.examples import long_mission, multi_mission

    for M in (1, 4, 12, 16):
        m = mission_from_dict(reach_avoid_mission(M, seed=3))
        assert len(m.drones) == M
    assert len(mission_from_dict(multi_mission(8)).drones) == 8
    m = mission_from_dict(long_mission(2, 240.0))
    assert m.n_waypoints == 240 and m.horizon == 240.0


def test_first_n_drones_only(tmp_path):
    import yaml

    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(GOOD))
    assert load_mission(path, drones=1).drone_ids == [GOOD["drones"][0]["id"]]
    assert len(load_mission(path).drones) == len(GOOD["drones"])
    with pytest.raises(MissionError, match="drones: cannot keep the first 5"):
        load_mission(path, drones=5)
