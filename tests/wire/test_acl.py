"""Zenoh access control generated for a fleet, enforced by a real router session."""

import time

import pytest

from tests.wire.test_plans_zenoh import free_port, wait_for
from wire.acl import fleet_acl
from wire.session import SessionConfig, open_session


def test_router_drops_plan_puts_from_drones_and_refuses_strangers(tmp_path):
    creds = tmp_path / "users.txt"
    creds.write_text("gs:gs-secret\nd1:d1-secret\n")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = open_session(SessionConfig(mode="router", listen=[endpoint], user="gs", password="gs-secret",
                                        credentials_file=str(creds),
                                        access_control=fleet_acl("alpha", ["d1"])))
    got = []
    sub = router.declare_subscriber("alpha/**", lambda s: got.append(str(s.key_expr)))
    drone = open_session(SessionConfig(mode="client", connect=[endpoint], user="d1", password="d1-secret"))
    try:
        time.sleep(0.3)
        drone.put("alpha/v/d1/plan", b"forged plan")
        drone.put("alpha/v/d2/cmd", b"forged command")
        drone.put("alpha/gcs/alive", b"pretending")
        drone.put("alpha/v/d1/state", b"telemetry is fine")
        assert wait_for(lambda: "alpha/v/d1/state" in got)
        time.sleep(0.3)
        assert got == ["alpha/v/d1/state"]
        with pytest.raises(ValueError, match="cannot open a Zenoh session"):
            open_session(SessionConfig(mode="client", connect=[endpoint], user="d1", password="wrong"))
    finally:
        sub.undeclare()
        drone.close()
        router.close()


def test_acl_needs_a_subject():
    with pytest.raises(ValueError, match="at least one"):
        fleet_acl("alpha", [])
