"""End to end: `logicflight demo` flies 2 drones through real MAVSDK, real Zenoh and real VO on
rendered frames, and the flown trajectory satisfies the mission."""

import re
import subprocess
import time

import pytest

from onboard.log_rows import read_log
from tests.test_cli import run

pytestmark = pytest.mark.realtime  # flights against the clock: see tests/conftest.py


def test_demo_flies_the_mission_end_to_end(tmp_path):
    started = time.monotonic()
    r = run("demo", "--out", str(tmp_path), timeout=240)
    wall = time.monotonic() - started
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert "(satisfied)" in r.stdout and "flown robustness +" in r.stdout
    for name in ("plan.json", "flight.csv", "report.md", "flight.png", "onboard_d1.jsonl", "onboard_d2.jsonl",
                 "vehicles/vehicle1.csv", "groundstation.log"):
        assert (tmp_path / name).is_file(), name
    # the flown trajectory, checked on its own by `logicflight check` against the mission
    from groundstation.examples import MISSIONS_DIR

    c = run("check", str(MISSIONS_DIR / "reach-avoid-2.yaml"), str(tmp_path / "flight.csv"))
    assert c.returncode == 0 and "(satisfied)" in c.stdout, c.stdout + c.stderr
    # both onboard services flew the plan with the contract MPC and VO, and landed
    import json

    for d in ("d1", "d2"):
        log = (tmp_path / f"onboard_{d}.log").read_text()
        assert "plan flown" in log and "landed" in log, log[-2000:]
        assert "\x1b" not in log and "MAVSDK version" in log  # plain text: MAVSDK's colours stripped
        rows = read_log(tmp_path / f"onboard_{d}.jsonl")
        cpu = [r["est_cpu_s"] for r in rows]
        assert cpu[-1] > 0 and all(b >= a for a, b in zip(cpu, cpu[1:]))  # the estimator's CPU time, growing
        # the log covers takeoff to landing: every phase in order, the autopilot's position in each
        every = read_log(tmp_path / f"onboard_{d}.jsonl", ("takeoff", "hover", "plan", "landing"))
        phases = [r["phase"] for r in every]
        assert [p for i, p in enumerate(phases) if i == 0 or p != phases[i - 1]] == ["takeoff", "hover", "plan",
                                                                                   "landing"]
        assert every[-1]["p_ap"][2] < 0.2  # down
        assert min(r["t_plan"] for r in every) < -5 and all(r["p_ap"] is not None for r in every[5:])
    from mcap.reader import make_reader

    with open(tmp_path / "flight.mcap", "rb") as f:
        topics = {channel.topic for _, channel, _ in make_reader(f).iter_messages()}
    for d in ("d1", "d2"):
        assert {f"/{d}/plan", f"/{d}/pose", f"/{d}/state/estimated", f"/{d}/contract", f"/{d}/margin"} <= topics, topics
    assert {"/scene", "/tf", "/robustness"} <= topics
    assert {p.name for p in (tmp_path / "tum").iterdir()} == {f"{d}.{k}.tum" for d in ("d1", "d2")
                                                              for k in ("true", "estimate")}
    for i in (1, 2):  # the VO estimates also reached the autopilots as ODOMETRY
        received = json.loads((tmp_path / "vehicles" / f"vehicle{i}.messages.json").read_text())
        assert received.get("ODOMETRY", 0) > 50, received
    report = (tmp_path / "report.md").read_text()
    assert "estimator CPU s (energy J" in report and "the contract (setting)" in report
    _assert_the_promise_was_kept(tmp_path)
    # nothing is left running
    left = subprocess.run(["pgrep", "-f", str(tmp_path)], capture_output=True, text=True).stdout.split()
    assert left == [], left
    assert wall < 120, wall  # the demo's budget: 2 minutes


def _assert_the_promise_was_kept(out, fallback_share_max=0.05):
    """The plan's tube is a promise: the true state inside it at every 20 Hz sample, the
    robust MPC (not its fallback) in at least 95 % of the periods, and the controller really
    choosing: more than one setting admissible at times, what it flies one of them, and at
    least two settings flown where the tube has narrow and wide parts. And the contracts it
    chose by are checked against the flight: every setting flown for a second or more judged,
    its flown ε against the true position beside the table's. Whether one flight keeps them
    is not asserted: a fresh flight's ε lies beyond the least accurate of the n flights a
    table was profiled on about once in n + 1 (LiDAR: 1 of 8 start sets of the SITL benchmark,
    whose contracts column measures that rate; VO: 4 of 8)."""
    import json

    import numpy as np

    from onboard.reference import Reference
    from sitl.estimates_in_flight import MIN_ESTIMATES

    accuracy = json.loads((out / "report.json").read_text())["estimate_accuracy"]
    for vid, per_setting in accuracy.items():
        for setting, a in per_setting.items():
            assert np.isfinite(a["epsilon_m"]) and a["contract_m"] is not None, (vid, setting, a)
            assert (a["kept"] is None) == (a["estimates"] < MIN_ESTIMATES), (vid, setting, a)
    assert any(a["kept"] is not None for per_setting in accuracy.values() for a in per_setting.values()), accuracy
    plan = json.loads((out / "plan.json").read_text())
    flown = np.genfromtxt(out / "flight.csv", delimiter=",", names=True)
    used = set()
    for d in plan["drones"]:
        ref = Reference.from_plan_entry(d)
        p_ref, _, _, tube = ref.at(flown["t"])
        true = np.column_stack([flown[f"{d['id']}{axis}"] for axis in ("x", "y", "z")])
        excess = np.abs(true - p_ref).max(axis=1) - tube
        assert excess.max() <= 0, f"{d['id']} left its tube by {excess.max():.4f} m at t = {flown['t'][excess.argmax()]:.2f} s"
        rows = read_log(out / f"onboard_{d['id']}.jsonl")
        logged_ref, _, _, logged_tube = ref.at(np.array([r["t_plan"] for r in rows]))  # the log's reference columns
        assert np.allclose([r["p_ref"] for r in rows], logged_ref) and np.allclose([r["tube_m"] for r in rows], logged_tube)
        fallback = np.mean([bool(r["fallback"]) for r in rows])
        assert fallback <= fallback_share_max, f"{d['id']}: {fallback:.0%} of the periods on the fallback"
        chosen = [r for r in rows if not r["fallback"] and r["p_est"] is not None]  # the periods that decided
        assert all(r["setting"] in r["admissible"] for r in chosen)
        assert any(len(r["admissible"]) >= 2 for r in chosen)
        used |= {r["setting"] for r in chosen}
        assert np.min(d["tube_m"]) < 0.5 * np.max(d["tube_m"])  # narrow and wide parts
    assert len(used) >= 2, used


def test_a_recorded_flight_replays_into_a_new_one(tmp_path):
    import json

    import numpy as np

    from groundstation.examples import MISSIONS_DIR
    from profiling.datasets import read_euroc

    mission = str(MISSIONS_DIR / "reach-avoid-2.yaml")
    a, b = tmp_path / "a", tmp_path / "b"
    # both calm: b's estimate follows a's images, i.e. a's true path, so wind and gusts of b's
    # own would go uncorrected (open loop); in the same calm world b flies a's flight again
    r = run("sitl", mission, "--drones", "1", "--out", str(a), "--record-camera", "--calm", timeout=240)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    # b flies a's plan (a plan file as the target: its mission is the built-in one it names),
    # replays a's frames and records what its camera published, to compare
    r = run("sitl", str(a / "plan.json"), "--out", str(b), "--camera", f"replay:{a}", "--record-camera",
            "--calm", timeout=240)
    assert r.returncode == 0 and "(satisfied)" in r.stdout, r.stdout[-3000:] + r.stderr[-3000:]
    assert f"flying the plan {a / 'plan.json'}: 1 drones" in r.stdout
    assert json.loads((b / "plan.json").read_text()) == json.loads((a / "plan.json").read_text())
    log = (b / "onboard_d1.log").read_text()
    assert "plan flown" in log and "0 rejected by the gate" in log and "landed" in log, log[-2000:]
    ra, rb = read_euroc(a / "camera" / "d1"), read_euroc(b / "camera" / "d1")
    t0a, t0b = (json.loads((x / "camera" / "recording.json").read_text())["t0_unix_s"] for x in (a, b))
    rel_a, rel_b = ra.timestamps - t0a, rb.timestamps - t0b
    flown = np.flatnonzero((rel_b >= 0) & (rel_b <= 6.0))
    assert len(flown) > 100  # the plan's 6 s at 20 Hz, less what a busy machine drops
    for i in flown[::20]:  # the same images at the same times from t0
        j = int(np.argmin(np.abs(rel_a - rel_b[i])))
        assert abs(rel_a[j] - rel_b[i]) < 1e-6
        assert np.array_equal(ra.load(j).image, rb.load(i).image)


def test_lidar_flight_flies_on_kiss_icp(tmp_path):
    """kiss-icp on the simulated LiDAR flies the mission and keeps its promise: the tube and
    the robust MPC's choice among admissible settings; each setting's estimates checked
    against the arena's contract table."""
    from groundstation.examples import MISSIONS_DIR
    from sitl.harness import LIDAR_CONTRACTS
    from wire.contracts import read_contracts

    r = run("sitl", str(MISSIONS_DIR / "reach-avoid-2.yaml"), "--estimator", "lidar", "--out", str(tmp_path),
            timeout=240)
    assert r.returncode == 0 and "(satisfied)" in r.stdout, r.stdout[-3000:] + r.stderr[-3000:]
    table = {s.setting for s in read_contracts(LIDAR_CONTRACTS).settings}
    for d in ("d1", "d2"):
        log = (tmp_path / f"onboard_{d}.log").read_text()
        assert "plan flown" in log and "0 rejected by the gate" in log and "landed" in log, log[-2000:]
        rows = read_log(tmp_path / f"onboard_{d}.jsonl")
        assert {row["setting"] for row in rows} <= table
        estimated = [row for row in rows if row["p_est"] is not None]
        assert len(estimated) > 0.9 * len(rows)
    assert re.search(r"estimates (within|OUTSIDE) their contracts", r.stdout), r.stdout[-3000:]
    _assert_the_promise_was_kept(tmp_path)


def test_vo_flight_on_px4_sihs_airframe_keeps_its_tube(tmp_path):
    """The emulator flying as PX4 SIH responds (the sih airframe: twice the lag of the default,
    four times the drag), under the default wind, gusts and telemetry noise, with its own
    identified model: the planner leaves the tube that controller needs and the flight keeps
    it, the controller choosing among admissible settings (the dead time of about two periods
    predicted over). Not the default airframe's 5 % fallback share with room to spare: 4–5 %
    in the flight measured (docs/sitl.md). Those periods break the input bound, not the tube:
    the acceleration the plan asks of this draggy, lagging vehicle (drag 0.5–1 /s, lag 0.2 s) plus the input tightening exceeds the 4 m/s²
    (z: 3) bound by up to 0.04 m/s², which the planner's own acceleration limit does not
    foresee; so this asserts the 25 % it does keep."""
    from groundstation.examples import MISSIONS_DIR

    r = run("sitl", str(MISSIONS_DIR / "reach-avoid-2.yaml"), "--airframe", "sih", "--out", str(tmp_path),
            timeout=240)
    assert r.returncode == 0 and "(satisfied)" in r.stdout, r.stdout[-3000:] + r.stderr[-3000:]
    assert "the identified vehicle model sitl/models/emulator-sih.json" in r.stdout
    assert "vehicles: emulated (sih airframe), wind, gusts" in r.stdout
    _assert_the_promise_was_kept(tmp_path, fallback_share_max=0.25)


@pytest.mark.slow
def test_vo_flight_on_the_real_px4_keeps_its_tube(tmp_path):
    """The VO mission on the real PX4 (SITL with SIH, motion capture) with PX4's identified
    model (72–92 ms of dead time in x/y, predicted over): the planner leaves the 0.161 m the
    controller needs, and the flight keeps it. Its fallback share is PX4's slower, noisier
    response's: 22–23 % and 1 % in the two flights measured (docs/sitl.md), so this asserts 30 %."""
    from groundstation.examples import MISSIONS_DIR

    r = run("sitl", str(MISSIONS_DIR / "reach-avoid-2.yaml"), "--autopilot", "px4", "--out", str(tmp_path),
            timeout=300)
    assert r.returncode == 0 and "(satisfied)" in r.stdout, r.stdout[-3000:] + r.stderr[-3000:]
    assert "the identified vehicle model sitl/models/px4-sih.json" in r.stdout
    _assert_the_promise_was_kept(tmp_path, fallback_share_max=0.30)


def test_fbl_rmpc_flies_attitude_setpoints_inside_its_tube(tmp_path):
    """The built-in mission with ``--controller fbl-rmpc``: the contract MPC on the linearised
    translational dynamics (the emulator's response through the thrust-attitude law,
    identified), its input box from the thrust and tilt limits, attitude and thrust setpoints
    over MAVLink at the law's rate; the promise is kept as with the acceleration-level MPC."""
    import json

    import numpy as np

    from groundstation.examples import MISSIONS_DIR

    r = run("sitl", str(MISSIONS_DIR / "reach-avoid-2.yaml"), "--controller", "fbl-rmpc",
            "--out", str(tmp_path),
            timeout=240)
    assert r.returncode == 0 and "(satisfied)" in r.stdout, r.stdout[-3000:] + r.stderr[-3000:]
    assert "the identified vehicle model sitl/models/emulator-fbl.json, attitude setpoints" in r.stdout
    _assert_the_promise_was_kept(tmp_path)
    for i, d in enumerate(("d1", "d2"), start=1):
        log = (tmp_path / f"onboard_{d}.log").read_text()
        assert "hover thrust 0.1" in log and "(the autopilot's MPC_THR_HOVER)" in log
        assert "input box" in log and "needs more" not in log  # the tube MPC's input need fits the limits
        rows = read_log(tmp_path / f"onboard_{d}.jsonl")
        assert all(0 < row["thrust"] <= 0.9 and not row["thrust_limited"] for row in rows)
        received = json.loads((tmp_path / "vehicles" / f"vehicle{i}.messages.json").read_text())
        flown_s = np.ptp([row["t_plan"] for row in rows])
        assert received["SET_ATTITUDE_TARGET"] >= 50 * flown_s, (received, flown_s)  # 50–100 Hz


@pytest.mark.slow
def test_vo_on_frames_without_a_range_flies_on_the_autopilots_altitude(tmp_path):
    # a real camera's frames carry no range: the service gives the VO the autopilot's altitude
    import json

    import numpy as np

    from groundstation.examples import MISSIONS_DIR

    r = run("sitl", str(MISSIONS_DIR / "reach-avoid-2.yaml"), "--camera-height", "autopilot", "--out",
            str(tmp_path), timeout=240)
    assert r.returncode == 0 and "(satisfied)" in r.stdout, r.stdout[-3000:] + r.stderr[-3000:]
    for d in ("d1", "d2"):
        log = (tmp_path / f"onboard_{d}.log").read_text()
        assert "plan flown" in log and "0 rejected by the gate" in log and "landed" in log, log[-2000:]
        assert json.loads((tmp_path / f"onboard_{d}.yaml").read_text())["camera_height"] == "autopilot"
        rows = read_log(tmp_path / f"onboard_{d}.jsonl")
        estimated = [row for row in rows if row["p_est"] is not None]
        assert len(estimated) > 0.9 * len(rows)
        truth = np.loadtxt(tmp_path / "vehicles" / f"vehicle{d[1]}.csv", delimiter=",", skiprows=1, usecols=range(4))
        error = [np.abs(np.array(row["p_est"]) - [np.interp(row["t"], truth[:, 0], truth[:, k]) for k in (1, 2, 3)])
                 .max() for row in estimated]
        assert np.percentile(error, 90) < 0.03, np.percentile(error, 90)
    _assert_the_promise_was_kept(tmp_path)
