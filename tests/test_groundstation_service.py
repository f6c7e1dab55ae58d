"""`logicflight groundstation` and `monitor` as processes, with a drone link in the test."""

import contextlib
import subprocess
import sys
import time

import numpy as np

from groundstation.examples import builtin_mission
from groundstation.plan_file import write_plan
from groundstation.planner import FleetPlanner
from tests.wire.test_plans_zenoh import free_port, wait_for
from wire.links import VehicleLink
from wire.messages import State
from wire.session import SessionConfig, open_session
from wire.signing import Gate, generate_keys, load_public_key


@contextlib.contextmanager
def groundstation_and_client(source, private, start_in: float, duration: float):
    """A `logicflight groundstation` process and a client session to it; both end after."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    gs = start_groundstation(source, private, endpoint, start_in, duration)
    session = None
    try:
        session = connect(endpoint)
        yield gs, session
    finally:
        if gs.poll() is None:
            gs.kill()
        if session is not None:
            session.close()


def send(gs: subprocess.Popen, line: str) -> None:
    gs.stdin.write(line + "\n")
    gs.stdin.flush()


def start_groundstation(source, private, endpoint, start_in: float, duration: float) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "logicflight", "groundstation", str(source),
                             "--key", str(private), "--fleet", "alpha", "--listen", endpoint,
                             "--start-in", str(start_in), "--duration", str(duration)],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def connect(endpoint: str, timeout: float = 20.0):
    """A client session, once the ground station listens (it may plan first)."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            return open_session(SessionConfig(mode="client", connect=[endpoint]))
        except ValueError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.3)


def report(drone: VehicleLink, plan, p: np.ndarray) -> None:
    """Publish a State at position p (flying ``plan``)."""
    drone.publish(State(fleet="alpha", vehicle=drone.vehicle, t=time.time(), p_est_m=p, v_est_mps=np.zeros(3),
                        p_ap_m=p, v_ap_mps=np.zeros(3), attitude_q=np.array([1.0, 0, 0, 0]),
                        mode="OFFBOARD", armed=True, plan_version=plan.version))


def test_groundstation_publishes_and_sees_the_drone_confirm(tmp_path):
    private, public = generate_keys(tmp_path)
    write_plan(FleetPlanner(builtin_mission("reach-avoid-2"), mode="B").plan(), tmp_path / "plan.json")
    with groundstation_and_client(tmp_path / "plan.json", private, start_in=1, duration=6) as (gs, session):
        commands = []
        drone = VehicleLink(session, Gate("alpha", "d1", load_public_key(public)), on_command=commands.append)
        assert wait_for(lambda: drone.plans.latest is not None, timeout=10)  # by query: a late joiner
        plan = drone.plans.latest
        report(drone, plan, plan.p_m[0])
        send(gs, "hold d1")
        assert wait_for(lambda: [c.kind for c in commands] == ["hold"], timeout=10)
        out, err = gs.communicate(timeout=20)
        assert gs.returncode == 0, err
        assert "d1" in out and "ok" in out and "NOT CONFIRMED" in out  # d2 never answered
        drone.close()


def test_groundstation_without_a_key_is_a_clear_error(tmp_path):
    r = subprocess.run([sys.executable, "-m", "logicflight", "groundstation", "x.json", "--key",
                        str(tmp_path / "none.key")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "none.key" in r.stderr and "Traceback" not in r.stderr


def test_monitor_runs_read_only_and_ends(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = open_session(SessionConfig(mode="router", listen=[endpoint]))
    try:
        r = subprocess.run([sys.executable, "-m", "logicflight", "monitor", "--fleet", "alpha", "--connect", endpoint,
                            "--duration", "1.5"], capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        assert "fleet alpha" in r.stdout
    finally:
        router.close()


def test_groundstation_replans_from_reported_states(tmp_path):
    from groundstation.examples import MISSIONS_DIR

    private, public = generate_keys(tmp_path)
    with groundstation_and_client(MISSIONS_DIR / "reach-avoid-2.yaml", private, start_in=0,
                                  duration=15) as (gs, session):
        versions = []
        drone = VehicleLink(session, Gate("alpha", "d1", load_public_key(public)),
                            on_plan=lambda p: versions.append(p.version))
        assert wait_for(lambda: len(versions) == 1, timeout=10)
        plan = drone.plans.latest
        now = time.time()
        here = np.array([np.interp(now - plan.t0, plan.t_s, plan.p_m[:, i]) for i in range(3)]) + [0.03, 0, 0]
        report(drone, plan, here)
        time.sleep(0.3)
        send(gs, "replan")
        assert wait_for(lambda: len(versions) == 2, timeout=15)
        assert versions[1] == versions[0] + 1
        send(gs, "quit")
        out, err = gs.communicate(timeout=30)
        assert "replanned: version" in out, out + err
        assert "planning reach-avoid-2: 2 drones, 6 s (slp)..." in out and "planned in " in out  # not silently
        drone.close()
