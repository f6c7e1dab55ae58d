"""The flight's logs for other tools: the MCAP file (Foxglove's schemas and our own, read back
with the mcap reader and its protobuf decoder) and the TUM trajectories (read back by evo)."""

import copy
import json

import cv2
import numpy as np
from evo.tools.file_interface import read_tum_trajectory_file
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from groundstation.mission import mission_from_dict
from onboard.reference import Reference
from sitl.flight_log import SCHEMAS, write_flight_mcap
from sitl.recordings import write_recording_index
from sitl.tum_export import write_tum_files
from tests.groundstation.test_mission import GOOD

T0 = 1.8e9


def _flight():
    doc = copy.deepcopy(GOOD)
    doc["drones"] = doc["drones"][:1]
    doc["sets"]["post"] = {"ball": {"center": [0, 1.5, 1], "radius": 0.3}}
    doc["sets"]["hut"] = {"polytope": {"A": [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]],
                                       "b": [1.8, -1.2, 1.8, -1.2, 0.5, 0.0]}}
    doc["spec"] = ("forall d: G[0,6] !(d in unsafe) & F[0,6] (d in goal) & G[0,6] !(d in hut)"
                   " & G[0,4] F[0,2] (d in post)")
    mission = mission_from_dict(doc)
    plan = {"drones": [{"id": "d1", "tube_m": [0.1, 0.2],
                        "reference": {"t_s": [0.0, 0.05], "p_m": [[0, 0, 1], [0.01, 0, 1]],
                                      "v_mps": [[0, 0, 0]] * 2, "a_mps2": [[0, 0, 0]] * 2}}]}
    # vehicle rows: t, position, velocity, attitude w x y z (a quarter turn about up)
    q = [np.cos(np.pi / 8), 0, 0, np.sin(np.pi / 8)]
    true = {"d1": np.column_stack([T0 - 1 + np.arange(5) * 0.5, np.arange(5) * 0.1, np.zeros((5, 1)), np.ones(5),
                                   np.zeros((5, 3)), np.tile(q, (5, 1))])}
    onboard = {"d1": [{"t": T0 + 0.05 * k, "p_est": None if k == 1 else [0, 0, 1], "p_ap": [0, 0, 1],
                       "u": [0, 0, 0.1], "setting": ["400", "200", "400"][k], "fallback": "soft" if k == 2 else "",
                       "solve_s": 0.001, "late_s": 0.0002, "est_cpu_s": 0.003 * k,
                       "events": ["deadline miss"] if k == 2 else []} for k in range(3)]}
    return mission, plan, true, onboard


def _tracking(plan, signals, t):
    """(|true − planned|∞, tube) per drone at ``t``, as the flight's scoring computes them."""
    out = {}
    for d in plan["drones"]:
        planned, _, _, tube = Reference.from_plan_entry(d).at(t)
        out[d["id"]] = (np.abs(signals[d["id"]] - planned).max(axis=1), tube)
    return out


def test_flight_mcap_has_foxglove_schemas_and_our_own(tmp_path):
    mission, plan, true, onboard = _flight()
    t = np.arange(121) * 0.05
    signals = {"d1": np.column_stack([np.linspace(-1.5, 1.7, t.size), np.linspace(-1.5, 1.7, t.size),
                                      np.full(t.size, 1.75)])}
    camera = tmp_path / "camera"
    images = camera / "d1" / "mav0" / "cam0"
    (images / "data").mkdir(parents=True)
    write_recording_index(camera, T0, ["d1"], mission.name)
    rows = ["#timestamp [ns],filename"]
    for k in range(12):  # 20 Hz frames over 0.55 s: at 2 Hz, those at 0 and 0.5 s are logged
        stamp = int((T0 + 0.05 * k) * 1e9)
        cv2.imwrite(str(images / "data" / f"{stamp}.png"), np.full((8, 8), 10 * k, np.uint8))
        rows.append(f"{stamp},{stamp}.png")
    (images / "data.csv").write_text("\n".join(rows) + "\n")

    tracking = _tracking(plan, signals, t)
    n = write_flight_mcap(tmp_path / "f.mcap", plan, T0, true, onboard, mission, signals, t, tracking,
                          camera_dir=camera)
    topics: dict[str, list] = {}
    protobuf_topics = set()
    with open(tmp_path / "f.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message in reader.iter_messages():
            body = json.loads(message.data) if channel.message_encoding == "json" else None
            topics.setdefault(channel.topic, []).append((schema.name, message.log_time, body))
            if channel.message_encoding == "protobuf":
                protobuf_topics.add(channel.topic)
        f.seek(0)
        decoded = {}
        for _, channel, _, proto in reader.iter_decoded_messages(topics=sorted(protobuf_topics)):
            decoded.setdefault(channel.topic, []).append(proto)
    assert sum(len(v) for v in topics.values()) == n
    names = {topic: {s for s, _, _ in v} for topic, v in topics.items()}
    assert names["/d1/pose"] == {"foxglove.PoseInFrame"} and names["/tf"] == {"foxglove.FrameTransform"}
    assert names["/scene"] == {"foxglove.SceneUpdate"} and names["/d1/tube"] == {"foxglove.SceneUpdate"}
    assert names["/d1/estimate"] == {"foxglove.Point3InFrame"}
    assert names["/d1/camera"] == {"foxglove.CompressedImage"}
    for topic in ("/d1/plan", "/d1/state/estimated", "/d1/contract", "/d1/margin", "/robustness", "/d1/events"):
        assert names[topic] <= set(SCHEMAS), topic
    # true poses from takeoff (before t0) on, with their attitude, in the enu frame
    poses = decoded["/d1/pose"]
    assert len(poses) == 5 and poses[0].frame_id == "enu"
    assert poses[2].pose.position.x == 0.2 and abs(poses[2].pose.orientation.z - np.sin(np.pi / 8)) < 1e-12
    assert topics["/d1/pose"][0][1] == int((T0 - 1) * 1e9)
    assert decoded["/tf"][0].child_frame_id == "d1" and decoded["/tf"][0].parent_frame_id == "enu"
    assert len(decoded["/d1/estimate"]) == 2  # the period without an estimate has none
    # the scene: workspace, every set with its role, the plan with its tube
    scene = {e.id: e for e in decoded["/scene"][0].entities}
    assert set(scene) == {"workspace", "set/unsafe", "set/goal", "set/post", "set/hut", "plan/d1"}
    roles = {k: e.metadata[0].value for k, e in scene.items() if k.startswith("set/")}
    assert roles == {"set/unsafe": "no-fly", "set/goal": "goal", "set/post": "patrol", "set/hut": "no-fly"}
    assert len(scene["set/post"].spheres) == 1 and scene["set/post"].spheres[0].size.x == 0.6
    hut = np.array([[p.x, p.y, p.z] for p in scene["set/hut"].triangles[0].points])
    assert len(hut) == 36 and np.allclose(hut.min(axis=0), [1.2, 1.2, 0]) and np.allclose(hut.max(axis=0),
                                                                                           [1.8, 1.8, 0.5])
    assert scene["set/unsafe"].cubes[0].color.r > 0.8  # no-fly red
    assert scene["plan/d1"].cubes[0].size.x == 0.2  # the tube's cube, 2 × 0.1 m
    # our own: plan, estimates, contracts (with the setting's rank), margins, robustness, events
    assert topics["/d1/plan"][0][2]["tube_m"] == [0.1, 0.2]
    assert [b["p_m"] for _, _, b in topics["/d1/state/estimated"]][1] is None
    contracts = [b for _, _, b in topics["/d1/contract"]]
    assert [b["fallback"] for b in contracts] == ["", "", "soft"]
    assert [b["setting_index"] for b in contracts] == [1, 0, 1]  # "200" < "400"
    margins = [b for _, _, b in topics["/d1/margin"]]
    assert len(margins) == t.size and all(abs(b["margin_m"] - (b["tube_m"] - b["error_m"])) < 1e-12 for b in margins)
    np.testing.assert_allclose([b["error_m"] for b in margins], tracking["d1"][0])  # the scoring's numbers
    np.testing.assert_allclose([b["tube_m"] for b in margins], tracking["d1"][1])
    robustness = topics["/robustness"][0][2]["conjuncts"]
    assert any("!(d1 in unsafe)" in k for k in robustness) and any("d1 in goal" in k for k in robustness)
    assert [b for _, _, b in topics["/d1/events"]] == [{"events": ["deadline miss"]}]
    frames = decoded["/d1/camera"]
    np.testing.assert_allclose([m.timestamp.seconds + m.timestamp.nanos * 1e-9 for m in frames], [T0, T0 + 0.5])
    assert frames[1].format == "png" and cv2.imdecode(np.frombuffer(frames[1].data, np.uint8), 0)[0, 0] == 100


def test_tum_files_read_back_by_evo(tmp_path):
    _, _, true, onboard = _flight()
    paths = write_tum_files(tmp_path / "tum", true, onboard)
    assert [p.name for p in paths] == ["d1.true.tum", "d1.estimate.tum"]
    truth = read_tum_trajectory_file(paths[0])
    np.testing.assert_allclose(truth.timestamps, true["d1"][:, 0])
    np.testing.assert_allclose(truth.positions_xyz, true["d1"][:, 1:4])
    np.testing.assert_allclose(truth.orientations_quat_wxyz, true["d1"][:, 7:11])
    estimate = read_tum_trajectory_file(paths[1])
    assert estimate.num_poses == 2  # the period without an estimate is left out
    np.testing.assert_allclose(estimate.timestamps, [T0, T0 + 0.1])


def test_rerun_recording_reads_back_with_every_entity(tmp_path):
    from rerun.chunk import RrdReader

    from sitl.rerun_export import write_rerun_recording

    mission, plan, true, onboard = _flight()
    t = np.arange(121) * 0.05
    signals = {"d1": np.column_stack([np.linspace(-1.5, 1.7, t.size), np.linspace(-1.5, 1.7, t.size),
                                      np.full(t.size, 1.75)])}
    path = write_rerun_recording(tmp_path / "flight.rrd", mission, plan, T0, true, onboard, t,
                                 _tracking(plan, signals, t))
    summary = str(RrdReader(path).store().summary())
    entities = {line.split()[0] for line in summary.splitlines() if line.startswith("/")}
    assert {"/world/workspace", "/world/sets/unsafe", "/world/sets/goal", "/world/sets/post", "/world/d1/plan",
            "/world/d1/body", "/world/d1/estimate", "/world/d1/tube", "/plots/d1/margin_m",
            "/plots/d1/error_m"} <= entities, entities
    body = next(line for line in summary.splitlines() if line.startswith("/world/d1/body ") and "static=False" in line)
    assert "rows=5" in body  # every row of the vehicle's log
