"""The ground station (router) and two drones as separate hosts in network namespaces that
this test creates (veth pairs, its own 10.213.x.0/30 addresses, nothing routed off the
machine). One drone's link is cut and restored: the other is unaffected, the cut one sees
the ground station go and come back and then has the current plan."""

import os
import queue
import shutil
import subprocess
import sys
import textwrap
import threading
import time
import uuid

import pytest


LEASE_MS = 1000


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=10)


@pytest.fixture()
def hosts():
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("network namespaces need root and iproute2 ('ip'): not available here")
    tag = uuid.uuid4().hex[:4]
    gs, drones = f"lfgs{tag}", [f"lfd1{tag}", f"lfd2{tag}"]
    made = []
    try:
        for ns in [gs] + drones:
            _ip("netns", "add", ns)
            made.append(ns)
            _ip("-n", ns, "link", "set", "lo", "up")
        for i, ns in enumerate(drones, start=1):
            a, b = f"g{i}{tag}", f"d{i}{tag}"
            _ip("link", "add", a, "type", "veth", "peer", "name", b)
            _ip("link", "set", a, "netns", gs)
            _ip("link", "set", b, "netns", ns)
            _ip("-n", gs, "addr", "add", f"10.213.{i}.1/30", "dev", a)
            _ip("-n", ns, "addr", "add", f"10.213.{i}.2/30", "dev", b)
            _ip("-n", gs, "link", "set", a, "up")
            _ip("-n", ns, "link", "set", b, "up")
    except subprocess.CalledProcessError as e:
        for ns in made:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)
        pytest.skip(f"cannot make network namespaces here: {e.stderr.decode().strip()}")
    yield {"gs": gs, "drones": drones, "tag": tag}
    for ns in made:
        subprocess.run(["ip", "netns", "del", ns], capture_output=True)


GS = textwrap.dedent("""
    import sys, time
    sys.path.insert(0, sys.argv[3])
    from tests.wire.test_messages import make_plan
    from wire.links import GroundLink
    from wire.session import SessionConfig, open_session
    from wire.signing import load_private_key
    s = open_session(SessionConfig(mode="router", listen=["tcp/10.213.1.1:7447", "tcp/10.213.2.1:7447"],
                                   lease_ms=int(sys.argv[2])))
    link = GroundLink(s, "alpha", load_private_key(sys.argv[1]))
    print("ready", flush=True)
    for line in sys.stdin:
        words = line.split()
        if words[0] == "publish":
            for v in ("d1", "d2"):
                link.publish_plan(make_plan(version=int(words[1]), vehicle=v, expires=time.time() + 120))
            print("published", words[1], flush=True)
        elif words[0] == "quit":
            break
    link.close(); s.close()
""")

DRONE = textwrap.dedent("""
    import sys, threading, time
    sys.path.insert(0, sys.argv[5])
    from wire.links import VehicleLink
    from wire.session import SessionConfig, open_session
    from wire.signing import Gate, load_public_key
    vehicle, endpoint, public, lease = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
    s = open_session(SessionConfig(mode="client", connect=[endpoint], lease_ms=lease))
    link = VehicleLink(s, Gate("alpha", vehicle, load_public_key(public)),
                       on_plan=lambda p: print("plan", p.version, flush=True))
    done = threading.Event()
    threading.Thread(target=lambda: (sys.stdin.read(), done.set()), daemon=True).start()
    up = False  # print changes only: "gs up" once it appears
    while not done.is_set():
        if link.ground_station_alive != up:
            up = link.ground_station_alive
            print("gs up" if up else "gs down", flush=True)
        time.sleep(0.05)
    link.close(); s.close()
""")


class Proc:
    def __init__(self, ns: str, script: str, *args: str):
        self.p = subprocess.Popen(["ip", "netns", "exec", ns, sys.executable, "-c", script, *args],
                                  stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        self.lines: queue.Queue = queue.Queue()
        threading.Thread(target=lambda: [self.lines.put(x.strip()) for x in self.p.stdout], daemon=True).start()
        self.seen: list[str] = []

    def expect(self, line: str, timeout: float, count: int = 1) -> bool:
        """Wait until ``line`` has been printed ``count`` times."""
        end = time.monotonic() + timeout
        while self.seen.count(line) < count and time.monotonic() < end:
            try:
                self.seen.append(self.lines.get(timeout=0.1))
            except queue.Empty:
                pass
        return self.seen.count(line) >= count

    def send(self, line: str) -> None:
        self.p.stdin.write(line + "\n")
        self.p.stdin.flush()

    def stop(self) -> None:
        try:
            self.p.stdin.close()
            self.p.wait(timeout=10)
        except Exception:
            self.p.kill()


def test_cut_and_restore_one_drones_link(hosts, tmp_path):
    from wire.signing import generate_keys

    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    private, public = generate_keys(tmp_path)
    gs = Proc(hosts["gs"], GS, str(private), str(LEASE_MS), root)
    drones = []
    try:
        assert gs.expect("ready", 30)
        drones = [Proc(ns, DRONE, f"d{i}", f"tcp/10.213.{i}.1:7447", str(public), str(LEASE_MS), root)
                  for i, ns in enumerate(hosts["drones"], start=1)]
        for d in drones:
            assert d.expect("gs up", 30)
        gs.send("publish 1")
        for d in drones:
            assert d.expect("plan 1", 15)

        cut = f"d1{hosts['tag']}"
        _ip("-n", hosts["drones"][0], "link", "set", cut, "down")
        assert drones[0].expect("gs down", 15), drones[0].seen  # the cut drone reports link loss
        gs.send("publish 2")
        assert drones[1].expect("plan 2", 15)                    # the other one is unaffected
        assert "gs down" not in drones[1].seen
        assert "plan 2" not in drones[0].seen

        _ip("-n", hosts["drones"][0], "link", "set", cut, "up")
        assert drones[0].expect("plan 2", 40), drones[0].seen    # back, with the current plan
        assert drones[0].expect("gs up", 15, count=2)             # it saw the ground station return
        gs.send("quit")
    finally:
        for d in drones:
            d.stop()
        gs.stop()
