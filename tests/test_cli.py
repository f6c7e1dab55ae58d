"""The logicflight command line, run as a user would (subprocess)."""

import subprocess
from pathlib import Path
import sys

import numpy as np
import pytest

from groundstation.stl.trace import write_csv


ROOT_EXAMPLE = Path(__file__).resolve().parents[1] / "deploy" / "onboard.example.yaml"


def run(*args, timeout: float = 120):
    return subprocess.run([sys.executable, "-m", "logicflight", *args], capture_output=True, text=True,
                          timeout=timeout)


def _trace(tmp_path):
    t = np.arange(21.0)
    x = np.tile([-2.0, -2.0], (21, 1))
    x[10:] = [2.25, 2.25]
    x[5] = [-1.2, -0.5]
    write_csv(tmp_path / "tr.csv", t, {"x": x}, {"x": ("x", "y")})
    return tmp_path / "tr.csv"


def test_check_prints_robustness_and_deciding_subformula(tmp_path):
    (tmp_path / "spec.yaml").write_text(
        "spec: G[0,20] !(x in Unsafe) & F[0,20] (x in Goal)\n"
        "sets:\n  Unsafe: {box: {min: [-1, -1], max: [1, 1]}}\n  Goal: {box: {min: [2, 2], max: [2.5, 2.5]}}\n")
    r = run("check", str(tmp_path / "spec.yaml"), str(_trace(tmp_path)))
    assert r.returncode == 0, r.stderr
    assert "robustness: 0.2" in r.stdout and "t =    5.000 s" in r.stdout and "x in Unsafe" in r.stdout


def test_check_violated_exits_1(tmp_path):
    r = run("check", "G[0,20] x.x >= 0", str(_trace(tmp_path)))
    assert r.returncode == 1 and "VIOLATED" in r.stdout


def test_check_bad_inputs_exit_2_with_message(tmp_path):
    trace = str(_trace(tmp_path))
    r = run("check", "G[0,20] (x.x >= ", trace)
    assert r.returncode == 2 and "line 1, column 17" in r.stderr and "Traceback" not in r.stderr
    r = run("check", "G[0,20] (x in Nowhere)", trace)
    assert r.returncode == 2 and "unknown set 'Nowhere'" in r.stderr
    r = run("check", "G[0,20] x.x >= 0", str(tmp_path / "missing.csv"))
    assert r.returncode == 2 and "missing.csv" in r.stderr
    (tmp_path / "bad.yaml").write_text("spec: [unclosed\n")
    r = run("check", str(tmp_path / "bad.yaml"), trace)
    assert r.returncode == 2 and "not valid YAML" in r.stderr


def test_demo_plans_the_built_in_mission(tmp_path):
    r = run("demo", "--plan-only", "--out", str(tmp_path))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "(satisfied)" in r.stdout and (tmp_path / "plan.json").is_file()


MISSION = """
name: cli-test
period: 1.0
sample_rate: 20
horizon: 6.0
workspace: {min: [-2, -2, 0], max: [2, 2, 2]}
limits: {v_max: 0.751, a_max: 1.0}
separation: 0.2
sets:
  unsafe: {box: {min: [-1, -1, 0], max: [1, 1, 1.5]}}
  goal:   {box: {min: [1.5, 1.5, 0.5], max: [2, 2, 1]}}
drones:
  - {id: d1, start: [-1.5, -1.5, 1.75]}
  - {id: d2, start: [-1.8, 0.5, 1.75]}
spec: |
  forall d: G[0,6] !(d in unsafe) & F[0,6] (d in goal)
"""


def test_plan_writes_plan_and_csv_that_check_accepts(tmp_path):
    (tmp_path / "m.yaml").write_text(MISSION)
    r = run("plan", str(tmp_path / "m.yaml"), "-o", str(tmp_path / "p.json"), "--csv", str(tmp_path / "r.csv"))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "satisfied" in r.stdout and "min separation" in r.stdout
    assert (tmp_path / "p.json").is_file()
    # off a terminal the planning status is plain lines, no terminal control codes
    assert r.stderr.startswith("planning ") and "\x1b" not in r.stderr and "\r" not in r.stderr, r.stderr
    r = run("check", str(tmp_path / "m.yaml"), str(tmp_path / "r.csv"))
    assert r.returncode == 0 and "satisfied" in r.stdout
    # checking the reference against the mission (separation included) gives the plan's
    # exact robustness at the sample rate
    import json

    rho_sampled = json.loads((tmp_path / "p.json").read_text())["robustness"]["rho_sampled"]
    assert float(r.stdout.split()[1]) == pytest.approx(rho_sampled, abs=1e-5)


def test_plan_for_flight_leaves_the_tube_the_services_controller_needs(tmp_path):
    """``--for-flight`` with the emulator's identified model, whose dead time spans a period:
    the floor is the service's controller's (deciding at the tick) and every tube meets it."""
    import json
    import re

    import numpy as np

    from groundstation.examples import MISSIONS_DIR
    from sitl.harness import SITL_MODEL, VO_CONTRACTS

    r = run("plan", str(MISSIONS_DIR / "reach-avoid-2.yaml"), "-o", str(tmp_path / "p.json"),
            "--for-flight", str(VO_CONTRACTS), str(SITL_MODEL))
    assert r.returncode == 0, r.stdout + r.stderr
    floor = float(re.search(r"every tube at least ([0-9.]+) m", r.stdout).group(1))
    assert floor > 0
    for d in json.loads((tmp_path / "p.json").read_text())["drones"]:
        assert np.min(d["tube_m"]) >= floor - 5e-4, d["id"]  # the printed floor is rounded to mm


def test_plan_refuses_to_write_a_violating_plan(tmp_path):
    (tmp_path / "m.yaml").write_text(MISSION.replace("horizon: 6.0", "horizon: 2.0")
                                     .replace("G[0,6]", "G[0,2]").replace("F[0,6]", "F[0,2]"))
    r = run("plan", str(tmp_path / "m.yaml"), "-o", str(tmp_path / "p.json"))
    assert r.returncode == 1 and "NOT satisfied" in r.stdout and not (tmp_path / "p.json").exists()
    r = run("plan", str(tmp_path / "m.yaml"), "-o", str(tmp_path / "p.json"), "--allow-violating")
    assert r.returncode == 1 and (tmp_path / "p.json").exists()


def test_sitl_says_no_to_an_unsatisfiable_plan_with_plans_exit_code(tmp_path):
    (tmp_path / "m.yaml").write_text(MISSION.replace("horizon: 6.0", "horizon: 2.0")
                                     .replace("G[0,6]", "G[0,2]").replace("F[0,6]", "F[0,2]"))
    r = run("sitl", str(tmp_path / "m.yaml"), "--out", str(tmp_path / "out"))
    assert r.returncode == 1 and "the plan does not satisfy" in r.stderr and "not flying it" in r.stderr, r.stderr
    assert "slp-joint did not satisfy the spec" in r.stdout and "trying slp-blocks" in r.stdout
    r = run("sitl", str(tmp_path / "m.yaml"), "--out", str(tmp_path / "out"), "--solver", "slp-blocks")
    assert r.returncode == 1 and "slp-blocks did not satisfy the spec" in r.stdout and "trying slp-joint" in r.stdout


def test_plan_bounds_name_a_task_no_plan_can_satisfy(tmp_path):
    (tmp_path / "m.yaml").write_text(MISSION.replace("horizon: 6.0", "horizon: 2.0")
                                     .replace("G[0,6]", "G[0,2]").replace("F[0,6]", "F[0,2]"))
    r = run("plan", str(tmp_path / "m.yaml"), "--bounds")
    assert r.returncode == 1 and "ρ own ≤" in r.stdout
    for drone in ("d1", "d2"):  # 2 s is too short to reach the goal from either start
        assert f"infeasible: no plan can satisfy {drone}'s own task" in r.stdout, r.stdout
    (tmp_path / "m.yaml").write_text(MISSION)
    r = run("plan", str(tmp_path / "m.yaml"), "--bounds")
    assert r.returncode == 0 and "ρ own ≤" in r.stdout and "infeasible" not in r.stdout
    r = run("plan", str(tmp_path / "m.yaml"), "--bounds", "--replan-from", "p.json", "--at", "2", "--state", "s.csv")
    assert r.returncode == 2 and "--bounds" in r.stderr


def test_version_and_short_help():
    r = run("--version")
    assert r.returncode == 0 and r.stdout.startswith("logicflight ") and r.stdout.split()[1][0].isdigit()
    for args in (("-h",), ("plan", "-h")):
        r = run(*args)
        assert r.returncode == 0 and "Usage:" in r.stdout, args


def test_lf_runs_from_any_directory_with_paths_relative_to_the_caller(tmp_path):
    lf = Path(__file__).resolve().parents[1] / "lf"
    (tmp_path / "mine.yaml").write_text(MISSION)
    link = tmp_path / "bin" / "lf"  # a symlink to it, as on a PATH
    link.parent.mkdir()
    link.symlink_to(lf)
    r = subprocess.run([str(link), "plan", "mine.yaml", "--mode", "B", "-o", "plan.json"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert (tmp_path / "plan.json").is_file()


def test_enumerated_options_are_choices_checked_before_any_work(tmp_path):
    for args in (["profile", "rendered", "--estimator", "sonar", "-o", str(tmp_path / "c.json")],
                 ["plan", "no-such.yaml", "--solver", "simplex"], ["plan", "no-such.yaml", "--mode", "C"]):
        r = run(*args)
        assert r.returncode == 2 and "Invalid value for '--" in r.stderr and "is not one of" in r.stderr, (args, r.stderr)
    assert not (tmp_path / "c.json").exists()
    r = run("sitl", "-h")
    assert "[default: R]" in r.stdout and "<R|B>" in r.stdout


def test_an_endpoint_without_its_protocol_gets_a_hint():
    r = run("monitor", "--connect", "127.0.0.1:7447", "--duration", "1")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "error: --connect: '127.0.0.1:7447' is not a Zenoh endpoint" in r.stderr
    assert "write it as tcp/127.0.0.1:7447" in r.stderr


def test_plan_time_limit_returns_the_best_plan_so_far(tmp_path):
    (tmp_path / "m.yaml").write_text(MISSION)
    r = run("plan", str(tmp_path / "m.yaml"), "--time-limit", "0.001", "--allow-violating")
    assert r.returncode in (0, 1) and "time budget of 0.001 s spent after 1 start(s)" in r.stdout, r.stdout
    for bad in ("0", "-2", "nan", "inf"):
        r = run("plan", str(tmp_path / "m.yaml"), "--time-limit", bad)
        assert r.returncode == 2 and "--time-limit must be a number of seconds > 0" in r.stderr, (bad, r.stderr)


def test_plan_bad_mission_exits_2(tmp_path):
    (tmp_path / "m.yaml").write_text(MISSION.replace("d2, start: [-1.8, 0.5, 1.75]", "d2, start: [9, 0, 1]"))
    r = run("plan", str(tmp_path / "m.yaml"))
    assert r.returncode == 2 and "drones.1.start" in r.stderr and "Traceback" not in r.stderr


def test_plan_writes_picture_and_qgc_plans(tmp_path):
    (tmp_path / "m.yaml").write_text("origin: {lat: 47.397742, lon: 8.545594, alt: 488.0}\n" + MISSION)
    r = run("plan", str(tmp_path / "m.yaml"), "--mode", "B", "--plot", str(tmp_path / "p.png"),
            "--qgc", str(tmp_path / "qgc"))
    assert r.returncode == 0, r.stdout + r.stderr
    assert (tmp_path / "p.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in (tmp_path / "qgc").iterdir()) == ["d1.plan", "d2.plan"]


def test_qgc_without_origin_is_a_clear_error(tmp_path):
    (tmp_path / "m.yaml").write_text(MISSION)
    r = run("plan", str(tmp_path / "m.yaml"), "--qgc", str(tmp_path / "qgc"))
    assert r.returncode == 2 and "origin" in r.stderr


def test_replan_from_a_plan_file_and_measured_states(tmp_path):
    (tmp_path / "m.yaml").write_text(MISSION)
    assert run("plan", str(tmp_path / "m.yaml"), "-o", str(tmp_path / "p.json")).returncode == 0
    import json

    doc = json.loads((tmp_path / "p.json").read_text())
    lines = ["id,x,y,z,vx,vy,vz"]
    for d in doc["drones"]:
        (x, y, z), (vx, vy, vz) = d["waypoints"]["p_m"][2], d["waypoints"]["v_mps"][2]
        lines.append(f"{d['id']},{x + 0.02},{y},{z},{vx},{vy},{vz}")
    (tmp_path / "state.csv").write_text("\n".join(lines) + "\n")
    r = run("plan", str(tmp_path / "m.yaml"), "--replan-from", str(tmp_path / "p.json"), "--at", "2",
            "--state", str(tmp_path / "state.csv"), "-o", str(tmp_path / "p2.json"))
    assert r.returncode == 0, r.stdout + r.stderr
    new = json.loads((tmp_path / "p2.json").read_text())
    assert new["drones"][0]["waypoints"]["p_m"][:2] == doc["drones"][0]["waypoints"]["p_m"][:2]
    r = run("plan", str(tmp_path / "m.yaml"), "--replan-from", str(tmp_path / "p.json"), "--at", "2")
    assert r.returncode == 2 and "--state" in r.stderr


def test_replan_at_a_bad_time_is_a_clear_error(tmp_path):
    (tmp_path / "m.yaml").write_text(MISSION)
    assert run("plan", str(tmp_path / "m.yaml"), "-o", str(tmp_path / "p.json"), "--mode", "B").returncode == 0
    (tmp_path / "s.csv").write_text("id,x,y,z\nd1,0,0,1.8\nd2,0.5,0.5,1.8\n")
    r = run("plan", str(tmp_path / "m.yaml"), "--replan-from", str(tmp_path / "p.json"), "--at", "2.5",
            "--state", str(tmp_path / "s.csv"))
    assert r.returncode == 2 and "waypoint time" in r.stderr and "Traceback" not in r.stderr


def test_sitl_refuses_more_drones_than_the_mission_has():
    from groundstation.examples import MISSIONS_DIR

    r = run("sitl", str(MISSIONS_DIR / "reach-avoid-2.yaml"), "--drones", "5")
    assert r.returncode == 2 and "drones: cannot keep the first 5 of 2 drones" in r.stdout + r.stderr


def test_sitl_refuses_bad_flight_options_before_starting_anything(tmp_path):
    from groundstation.examples import MISSIONS_DIR

    mission = str(MISSIONS_DIR / "reach-avoid-2.yaml")
    both = tmp_path / "both.json"
    assert run("plan", mission, "-o", str(both)).returncode == 0
    for args, words in [(["--mode", "X"], "Invalid value for '--mode'"),
                        (["--camera", "rendered"], "expected 'render' or 'replay:DIR'"),
                        (["--camera", f"replay:{tmp_path}"], "no recording.json"),
                        (["--estimator", "lidar", "--record-camera"], "for the camera; a LiDAR flight"),
                        (["--estimator", "sonar"], "Invalid value for '--estimator'"),
                        (["--autopilot", "ardupilot"], "Invalid value for '--autopilot'"),
                        (["--wind", "north"], "--wind 'north': expected SPEED or E,N,U in m/s"),
                        (["--plan", str(tmp_path / "none.json")], "none.json: cannot read"),
                        (["--plan", str(both), "--drones", "1"], "a plan of the drones d1, d2; this flight flies d1"),
                        (["--autopilot", "px4", "--wind", "0.3"], "wind, start error and airframe are the emulator's"),
                        (["--airframe", "x500"], "Invalid value for '--airframe'"),
                        (["--autopilot", "px4", "--airframe", "sih"], "wind, start error and airframe are the emul"),
                        (["--watchdog", "0.1"], "--watchdog takes 2 comma-separated numbers, got '0.1'"),
                        (["--watchdog", "0,3"], "--watchdog 0,3: watchdog_deadline_s: Input should be greater than 0"),
                        (["--watchdog", "0.1,-1"], "watchdog_brake_mps2: Input should be greater than or equal")]:
        r = run("sitl", mission, "--out", str(tmp_path / "out"), *args)
        assert r.returncode == 2 and words in r.stderr, (args, r.stderr)
    assert not (tmp_path / "out").exists()  # nothing was planned or started


def test_sitl_flies_a_plan_file_only_with_its_mission(tmp_path):
    import json

    from groundstation.examples import MISSIONS_DIR

    plan = tmp_path / "p.json"
    assert run("plan", str(MISSIONS_DIR / "reach-avoid-2.yaml"), "-o", str(plan)).returncode == 0
    doc = json.loads(plan.read_text())
    (tmp_path / "other.json").write_text(json.dumps({**doc, "mission": "my-own"}))
    r = run("sitl", str(tmp_path / "other.json"), "--out", str(tmp_path / "out"))
    assert r.returncode == 2 and "a plan of the mission 'my-own', which is neither built in nor beside it" in r.stderr
    r = run("sitl", str(plan), "--plan", str(plan), "--out", str(tmp_path / "out"))
    assert r.returncode == 2 and "is a plan already; --plan goes with a mission YAML" in r.stderr
    assert not (tmp_path / "out").exists()


def test_a_loopback_listen_endpoint_is_told_apart():
    from logicflight.cli import _is_loopback

    assert all(_is_loopback(e) for e in ("tcp/127.0.0.1:7447", "tls/localhost:7447", "tcp/[::1]:7447"))
    assert not any(_is_loopback(e) for e in ("tcp/0.0.0.0:7447", "tls/192.168.1.10:7447", "tcp/[::]:7447"))
