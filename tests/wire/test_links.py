"""Both ends of the fleet link on loopback: telemetry, commands, liveliness, reconnection."""

import time

import numpy as np

from tests.wire.test_messages import make_plan
from tests.wire.test_plans_zenoh import free_port, wait_for
from wire.links import GroundLink, VehicleLink
from wire.messages import Health, State, encode
from wire.session import SessionConfig, open_session
from wire.signing import Gate, generate_keys, load_private_key, load_public_key


def state(version, vehicle="d1"):
    return State(fleet="alpha", vehicle=vehicle, t=time.time(), p_est_m=np.zeros(3), v_est_mps=np.zeros(3),
                 p_ap_m=np.zeros(3), v_ap_mps=np.zeros(3), attitude_q=np.array([1.0, 0, 0, 0]),
                 mode="OFFBOARD", armed=True, plan_version=version)


def test_link_round_trip_and_reconnection(tmp_path):
    private, public = generate_keys(tmp_path)
    key, trusted = load_private_key(private), load_public_key(public)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    gs_session = open_session(SessionConfig(mode="router", listen=[endpoint]))
    ground = GroundLink(gs_session, "alpha", key)
    drone_session = open_session(SessionConfig(mode="client", connect=[endpoint]))
    commands = []
    drone = VehicleLink(drone_session, Gate("alpha", "d1", trusted), on_command=commands.append)
    try:
        assert wait_for(lambda: "d1" in ground.alive and drone.ground_station_alive)
        ground.publish_plan(make_plan(version=3, expires=time.time() + 60))
        assert wait_for(lambda: drone.plans.latest is not None)
        assert ground.unconfirmed() == ["d1"]  # sent, not yet reported as flown
        drone.publish(state(3))
        assert wait_for(lambda: ground.unconfirmed() == [])
        ground.command("d1", "hold")
        assert wait_for(lambda: [c.kind for c in commands] == ["hold"])

        # the ground station goes away and comes back (a new process, same endpoint)
        ground.close()
        gs_session.close()
        assert wait_for(lambda: not drone.ground_station_alive)
        gs_session = open_session(SessionConfig(mode="router", listen=[endpoint]))
        ground = GroundLink(gs_session, "alpha", key)
        ground.publish_plan(make_plan(version=4, expires=time.time() + 60))
        assert wait_for(lambda: drone.plans.latest.version == 4, timeout=15)
        ground.command("d1", "land")
        assert wait_for(lambda: [c.kind for c in commands] == ["hold", "land"])
    finally:
        drone.close()
        drone_session.close()
        ground.close()
        gs_session.close()


def test_telemetry_from_the_wrong_vehicle_or_garbage_is_counted(tmp_path):
    private, public = generate_keys(tmp_path)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    gs_session = open_session(SessionConfig(mode="router", listen=[endpoint]))
    ground = GroundLink(gs_session, "alpha", load_private_key(private))
    other = open_session(SessionConfig(mode="client", connect=[endpoint]))
    try:
        time.sleep(0.3)
        pub = other.declare_publisher("alpha/v/d1/state")
        from wire.messages import encode

        pub.put(encode(state(1, vehicle="d2")))  # claims to be d2 on d1's key
        pub.put(b"not a message")
        hp = other.declare_publisher("alpha/v/d1/health")
        hp.put(encode(Health(fleet="alpha", vehicle="d1", t=time.time(), link_ok=True, estimator_ok=True,
                             deadline_misses=0, battery_frac=0.9, failsafe="none", plan_version=0)))
        assert wait_for(lambda: ground.rejected["misaddressed"] == 1 and ground.rejected["malformed"] == 1)
        assert wait_for(lambda: ("d1", "health") in ground.latest)
        assert ("d1", "state") not in ground.latest
    finally:
        other.close()
        ground.close()
        gs_session.close()


def test_with_drone_keys_only_a_drones_own_signed_telemetry_is_believed(tmp_path):
    from wire.signing import load_keyring, sign

    gs_private, gs_public = generate_keys(tmp_path)
    for name in ("d1", "d2"):
        generate_keys(tmp_path / "drones", name)
    keyring = load_keyring(tmp_path / "drones")
    d1_key, d2_key = (load_private_key(tmp_path / "drones" / f"{n}.key") for n in ("d1", "d2"))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    gs_session = open_session(SessionConfig(mode="router", listen=[endpoint]))
    ground = GroundLink(gs_session, "alpha", load_private_key(gs_private), keyring)
    drone_session = open_session(SessionConfig(mode="client", connect=[endpoint]))
    d1 = VehicleLink(drone_session, Gate("alpha", "d1", load_public_key(gs_public)), signing_key=d1_key)
    attacker = drone_session.declare_publisher("alpha/v/d1/state")
    phantom = drone_session.declare_publisher("alpha/v/d99/state")
    try:
        assert wait_for(lambda: d1.ground_station_alive)
        d1.publish(state(3))
        assert wait_for(lambda: ("d1", "state") in ground.latest)
        genuine = ground.latest[("d1", "state")]
        forged = state(3)
        forged.p_est_m = np.array([38.3, -41.7, 7.25])  # the attack: d1 "is" somewhere else
        attacker.put(encode(forged))  # unsigned
        attacker.put(sign(forged, d2_key))  # signed by another drone
        attacker.put(sign(genuine, d1_key))  # a replay of d1's own
        phantom.put(sign(state(1, vehicle="d99"), d2_key))  # a drone it has no key for
        assert wait_for(lambda: sum(ground.telemetry_gate.rejected.values()) == 3 and ground.unknown_drones == 1)
        assert ground.telemetry_gate.rejected == {"unsigned": 1, "not its own drone's": 1, "replayed": 1}
        assert np.array_equal(ground.latest[("d1", "state")].p_est_m, np.zeros(3))  # still d1's own
        assert ("d99", "state") not in ground.latest
    finally:
        attacker.undeclare()
        phantom.undeclare()
        d1.close()
        drone_session.close()
        ground.close()
        gs_session.close()
