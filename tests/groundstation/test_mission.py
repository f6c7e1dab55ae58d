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
    (lambda d: d.update(horizon=float("inf")), "horizon: Input should be a finite number"),
    (lambda d: d.update(sample_rate=float("inf")), "sample_rate: Input should be a finite number"),
    (lambda d: d["limits"].update(v_max=float("inf")), "limits.v_max: Input should be a finite number"),
    (lambda d: d.update(separation=float("nan")), "separation: Input should be a finite number"),
    (lambda d: d["sets"]["goal"]["box"].update(max=[2, 2, float("inf")]), "sets.goal"),
    (lambda d: d.update(period=1e308), "period: 1e+308 s must be a whole number of samples"),
    (lambda d: d.update(horizon=1e9), "horizon × sample_rate is 2e+10, more than the limit 20000 "
                                      "(raise it with the environment variable LOGICFLIGHT_MAX_SAMPLES)"),
    (lambda d: d.update(period=0.05, horizon=200.0, spec="G[0,6] d1.z >= 0"), "horizon / period is 4000"),
    (lambda d: d.update(drones=[{"id": f"d{i}", "start": [0, 0, 1.75]} for i in range(256)]),
     "drones: List should have at most 255 items"),
    (lambda d: d.update(drones=[{"id": f"d{i}", "start": [0, 0, 1.75]} for i in range(255)], horizon=360.0,
                        spec="G[0,6] d1.z >= 0"), "drone pairs kept apart × samples"),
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


def test_hostile_yaml_is_refused_quickly_and_named(tmp_path):
    import time

    levels = ['a0: &a0 ["x","x","x","x","x","x","x","x","x","x"]'] + [
        f"a{i}: &a{i} [" + ",".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, 9)]
    (tmp_path / "bomb.yaml").write_text("\n".join(levels) + "\n")  # 10^9 values expanded, 1 KB of text
    started = time.monotonic()
    with pytest.raises(MissionError, match="once its aliases .* are expanded .*LOGICFLIGHT_YAML_MAX_NODES"):
        load_mission(tmp_path / "bomb.yaml")
    assert time.monotonic() - started < 5
    (tmp_path / "deep.yaml").write_text("spec: " + "[" * 500 + "]" * 500 + "\n")
    with pytest.raises(MissionError, match="nested deeper than 64 levels"):
        load_mission(tmp_path / "deep.yaml")
    (tmp_path / "bin.yaml").write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(MissionError, match="bin.yaml"):
        load_mission(tmp_path / "bin.yaml")


@pytest.mark.parametrize("change, words", [
    (lambda d: d.update(horizn=d.pop("horizon")), "m.yaml: horizn: Extra inputs are not permitted (got 6.0), "
                                                  "did you mean 'horizon'?"),
    (lambda d: d["limits"].update(vmax=d["limits"].pop("v_max")), "did you mean 'v_max'?"),
    (lambda d: d.update(seperation=d.pop("separation")), "did you mean 'separation'?"),  # an optional key
    (lambda d: d.update(spec=d["spec"].replace("(d in goal)", "(d in gaol)")),
     "unknown set 'gaol', did you mean 'goal'? (known sets: goal, unsafe)"),
    (lambda d: d.update(zzz=1), "zzz: Extra inputs are not permitted (got 1)\n"),  # nothing close: no guess
    (lambda d: d["drones"][0].update(sysd=1), "drones.0.sysd: Extra inputs are not permitted (got 1), "
                                             "did you mean 'sysid'?"),  # an optional key of a drone
    # the keys where it is: a workspace written with a box's lo/hi gets no guess from elsewhere (origin.lon)
    (lambda d: d.update(workspace={"lo": [-2, -2, 0], "hi": [2, 2, 2]}), "workspace.lo: Extra inputs are not "
                                                                        "permitted (got [-2, -2, 0])\n"),
])
def test_a_misspelt_name_gets_the_nearest_known_one(change, words):
    message = _bad(change) + "\n"
    assert words in message, message


def test_a_spec_syntax_error_names_the_line_and_column_of_the_file(tmp_path):
    head = ("name: t\nhorizon: 6\nperiod: 1\nworkspace: {min: [-3, -3, 0], max: [3, 3, 3]}\n"
            "limits: {v_max: 1, a_max: 1}\nsets:\n  goal: {box: {min: [1, 1, 0], max: [2, 2, 2]}}\n"
            "drones:\n  - {id: d1, start: [-2, -2, 0]}\n")
    (tmp_path / "block.yaml").write_text(head + "spec: |\n\n  F[0,6] (d1 in goal)\n  & G[0,6] (d1 in goal &)\n")
    with pytest.raises(MissionError, match=r"block.yaml: spec: line 13, column 25: expected a formula, found '\)'"):
        load_mission(tmp_path / "block.yaml")  # the ')' of line 13, behind its two spaces of indentation
    (tmp_path / "plain.yaml").write_text(head + "spec: F[0,6] (d1 in goal) &\n")
    with pytest.raises(MissionError, match="plain.yaml: spec: line 10, column 28: expected a formula, found end"):
        load_mission(tmp_path / "plain.yaml")
