"""Plan distribution over real Zenoh sessions on loopback (multicast scouting off)."""

import socket
import subprocess
import sys
import textwrap
import time

import pytest

from tests.wire.test_messages import make_plan
from wire.plans import PlanClient, PlanServer
from wire.session import SessionConfig, open_session
from wire.signing import Gate, generate_keys, load_private_key, load_public_key


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture()
def fleet(tmp_path):
    private, public = generate_keys(tmp_path)
    intruder, _ = generate_keys(tmp_path, "intruder")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    gs = open_session(SessionConfig(mode="router", listen=[endpoint]))
    server = PlanServer(gs, "alpha", load_private_key(private))
    yield {"endpoint": endpoint, "server": server, "gs": gs, "public": public,
           "key": load_public_key(public), "intruder": load_private_key(intruder)}
    server.close()
    gs.close()


def wait_for(predicate, timeout=5.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.02)
    return False


def test_published_plan_arrives_and_late_joiner_gets_it_by_query(fleet):
    drone = open_session(SessionConfig(mode="client", connect=[fleet["endpoint"]]))
    try:
        client = PlanClient(drone, Gate("alpha", "d1", fleet["key"]))
        time.sleep(0.3)
        fleet["server"].publish(make_plan(version=1, expires=time.time() + 60))
        assert wait_for(lambda: client.latest is not None and client.latest.version == 1)
        fleet["server"].publish(make_plan(version=2, expires=time.time() + 60))
        assert wait_for(lambda: client.latest.version == 2)
        client.close()
        late = PlanClient(drone, Gate("alpha", "d1", fleet["key"]))  # boots after publication
        assert late.latest is None and late.request().version == 2
        late.close()
    finally:
        drone.close()


def test_a_publisher_without_the_key_cannot_make_a_drone_accept_anything(fleet):
    drone = open_session(SessionConfig(mode="client", connect=[fleet["endpoint"]]))
    stranger = open_session(SessionConfig(mode="client", connect=[fleet["endpoint"]]))
    try:
        gate = Gate("alpha", "d1", fleet["key"])
        client = PlanClient(drone, gate)
        fake = PlanServer(stranger, "alpha", fleet["intruder"])
        time.sleep(0.3)
        fake.publish(make_plan(version=99, expires=time.time() + 60))
        pub = stranger.declare_publisher("alpha/v/d1/plan")
        pub.put(b"\x93garbage")
        assert wait_for(lambda: sum(gate.rejected.values()) >= 2)
        assert client.latest is None and gate.rejected["unknown key"] == 1
        fake.close()
    finally:
        stranger.close()
        drone.close()


DRONE = textwrap.dedent("""
    import sys, time
    from wire.plans import PlanClient
    from wire.session import SessionConfig, open_session
    from wire.signing import Gate, load_public_key
    endpoint, vehicle, public = sys.argv[1:4]
    s = open_session(SessionConfig(mode="client", connect=[endpoint]))
    c = PlanClient(s, Gate("alpha", vehicle, load_public_key(public)))
    print("ready", flush=True)
    end = time.monotonic() + 20
    while time.monotonic() < end and c.latest is None:
        time.sleep(0.02)
    print("version", c.latest.version if c.latest else 0, flush=True)
    s.close()
""")


def test_plans_reach_drones_in_separate_processes(fleet):
    procs = [subprocess.Popen([sys.executable, "-c", DRONE, fleet["endpoint"], f"d{i}", str(fleet["public"])],
                              stdout=subprocess.PIPE, text=True) for i in range(1, 4)]
    try:
        for p in procs:
            assert p.stdout.readline().strip() == "ready"
        time.sleep(0.3)
        for i in range(1, 4):
            fleet["server"].publish(make_plan(version=i + 10, vehicle=f"d{i}", expires=time.time() + 60))
        for i, p in enumerate(procs, start=1):
            out, _ = p.communicate(timeout=30)
            assert out.strip() == f"version {i + 10}"
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
