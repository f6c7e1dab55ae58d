"""Zenoh transport security against a real router: the per-drone ACL (user/password and
certificate common names), TLS and mutual TLS with generated certificates, and the typed
security settings of the ground station, the monitor and the onboard config."""

import time

import pytest
import yaml

from tests.wire.test_plans_zenoh import free_port, wait_for
from wire.pki import generate_fleet_pki
from wire.session import SessionConfig, ZenohSecurity, load_zenoh_security, open_session

FLEET = "alpha"


def _payloads(replies) -> list[bytes]:
    return [bytes(r.ok.payload.to_bytes()) for r in replies if r.ok is not None]


def _router(endpoint: str, security: ZenohSecurity):
    """The ground station's side: a router answering plan and clock queries, with its liveliness."""
    router = open_session(security.apply(SessionConfig(mode="router", listen=[endpoint]), FLEET))
    got: list[tuple[str, bytes]] = []
    parts = [router.declare_subscriber(f"{FLEET}/**", lambda s: got.append((str(s.key_expr), s.payload.to_bytes()))),
             router.declare_queryable(f"{FLEET}/v/*/plan", lambda q: q.reply(str(q.key_expr), b"plan from gs")),
             router.declare_queryable(f"{FLEET}/gcs/time", lambda q: q.reply(f"{FLEET}/gcs/time", b"time")),
             router.liveliness().declare_token(f"{FLEET}/gcs/alive")]
    return router, got, parts


def _check_lanes(router, got, gs_token, d1, d2, monitor=None) -> None:
    """d1 and d2 do their jobs; d1 cannot step into d2's lane or the ground station's."""
    d1_heard, d2_heard, watched = [], [], []
    subs = [d1.declare_subscriber(f"{FLEET}/v/d2/plan", lambda s: d1_heard.append(s.payload.to_bytes())),
            d1.declare_subscriber(f"{FLEET}/v/d2/cmd", lambda s: d1_heard.append(s.payload.to_bytes())),
            d2.declare_subscriber(f"{FLEET}/v/d2/plan", lambda s: d2_heard.append(s.payload.to_bytes())),
            d1.declare_queryable(f"{FLEET}/v/d2/plan", lambda q: q.reply(f"{FLEET}/v/d2/plan", b"forged plan")),
            d1.liveliness().declare_token(f"{FLEET}/gcs/alive")]
    if monitor is not None:
        subs.append(monitor.declare_subscriber(f"{FLEET}/**", lambda s: watched.append(str(s.key_expr))))
    time.sleep(0.5)
    try:
        d1.put(f"{FLEET}/v/d1/state", b"own state")
        d1.put(f"{FLEET}/v/d2/state", b"forged state")
        d1.put(f"{FLEET}/v/d2/plan", b"forged plan")
        d1.put(f"{FLEET}/v/d1/cmd", b"forged command")
        d1.put(f"{FLEET}/gcs/alive", b"pretending")
        if monitor is not None:
            monitor.put(f"{FLEET}/v/d1/health", b"forged health")
        router.put(f"{FLEET}/v/d2/plan", b"d2's plan")
        router.put(f"{FLEET}/v/d2/cmd", b"d2's command")
        assert wait_for(lambda: (f"{FLEET}/v/d1/state", b"own state") in got)
        assert wait_for(lambda: d2_heard == [b"d2's plan"])
        time.sleep(0.5)
        # the ground station hears only d1's own telemetry (and its own puts)
        assert [k for k, _ in got if not k.startswith(f"{FLEET}/v/d2/")] == [f"{FLEET}/v/d1/state"], got
        assert (f"{FLEET}/v/d2/state", b"forged state") not in got
        # d1 reads neither d2's plan nor its commands (its own forged put it hears locally)
        assert b"d2's plan" not in d1_heard and b"d2's command" not in d1_heard, d1_heard
        assert d2_heard == [b"d2's plan"]  # d1's forged plan never reached d2
        assert _payloads(d2.get(f"{FLEET}/v/d2/plan", timeout=2)) == [b"plan from gs"]  # not d1's answer
        assert _payloads(d1.get(f"{FLEET}/v/d1/plan", timeout=2)) == [b"plan from gs"]  # its own: yes
        assert _payloads(d1.get(f"{FLEET}/gcs/time", timeout=2)) == [b"time"]
        assert [str(r.ok.key_expr) for r in d2.liveliness().get(f"{FLEET}/gcs/alive", timeout=2)] == [
            f"{FLEET}/gcs/alive"]
        gs_token.undeclare()  # the ground station goes: d1's token must not stand in for it
        time.sleep(0.5)
        assert [r for r in d2.liveliness().get(f"{FLEET}/gcs/alive", timeout=2) if r.ok is not None] == []
        if monitor is not None:
            assert f"{FLEET}/v/d1/state" in watched  # the monitor reads the fleet's telemetry
            assert (f"{FLEET}/v/d1/health", b"forged health") not in got  # and cannot write
    finally:
        for s in subs:
            s.undeclare()


def test_per_drone_acl_with_user_password_logins(tmp_path):
    (tmp_path / "users.txt").write_text("gs:gs-secret\nd1:d1-secret\nd2:d2-secret\nops:ops-secret\n")
    for name in ("gs", "d1", "d2", "ops"):
        (tmp_path / f"{name}.password").write_text(f"{name}-secret\n")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router, got, parts = _router(endpoint, ZenohSecurity(
        user="gs", password_file=tmp_path / "gs.password", credentials_file=tmp_path / "users.txt",
        acl_drones=["d1", "d2"], acl_monitors=["ops"]))

    def login(name):
        return open_session(ZenohSecurity(user=name, password_file=tmp_path / f"{name}.password").apply(
            SessionConfig(mode="client", connect=[endpoint])))

    d1, d2, ops = login("d1"), login("d2"), login("ops")
    try:
        _check_lanes(router, got, parts[-1], d1, d2, ops)
        (tmp_path / "bad.password").write_text("guess\n")
        with pytest.raises(ValueError, match="cannot open a Zenoh session"):
            open_session(ZenohSecurity(user="d1", password_file=tmp_path / "bad.password").apply(
                SessionConfig(mode="client", connect=[endpoint])))
    finally:
        for s in (d1, d2, ops):
            s.close()
        for p in parts[:-1]:
            p.undeclare()
        router.close()


def test_mutual_tls_with_generated_certificates(tmp_path):
    pki = generate_fleet_pki(tmp_path / "pki", ["d1", "d2"], ["127.0.0.1"])
    rogue = generate_fleet_pki(tmp_path / "rogue", ["d1"], ["127.0.0.1"], ca_name="someone else's CA")
    assert oct((pki / "d1.key").stat().st_mode & 0o777) == "0o600"
    endpoint = f"tls/127.0.0.1:{free_port()}"
    router, got, parts = _router(endpoint, ZenohSecurity(
        tls_root_ca=pki / "ca.pem", tls_certificate=pki / "router.pem", tls_private_key=pki / "router.key",
        mutual_tls=True, acl_drones=["d1", "d2"]))

    def drone(folder, name):
        return open_session(ZenohSecurity(tls_root_ca=pki / "ca.pem", tls_certificate=folder / f"{name}.pem",
                                          tls_private_key=folder / f"{name}.key", mutual_tls=True).apply(
            SessionConfig(mode="client", connect=[endpoint])))

    d1, d2 = drone(pki, "d1"), drone(pki, "d2")
    try:
        _check_lanes(router, got, parts[-1], d1, d2)  # the ACL matches the certificates' common names
        with pytest.raises(ValueError, match="cannot open a Zenoh session"):  # a certificate of another CA
            drone(rogue, "d1")
        with pytest.raises(ValueError, match="cannot open a Zenoh session"):  # no client certificate
            open_session(ZenohSecurity(tls_root_ca=pki / "ca.pem").apply(
                SessionConfig(mode="client", connect=[endpoint])))
    finally:
        d1.close()
        d2.close()
        for p in parts[:-1]:
            p.undeclare()
        router.close()


def test_certs_command_writes_a_fleet_pki_once(tmp_path):
    from cryptography import x509

    from tests.test_cli import run

    r = run("certs", str(tmp_path / "pki"), "--drone", "d1", "--drone", "d2", "--host", "127.0.0.1")
    assert r.returncode == 0, r.stdout + r.stderr
    cert = x509.load_pem_x509_certificate((tmp_path / "pki" / "d2.pem").read_bytes())
    assert cert.subject.rfc4514_string() == "CN=d2"
    r = run("certs", str(tmp_path / "pki"), "--drone", "d1", "--host", "127.0.0.1")
    assert r.returncode == 2 and "never overwritten" in r.stdout + r.stderr
    r = run("certs", str(tmp_path / "other"), "--drone", "d/1", "--host", "127.0.0.1")
    assert r.returncode == 2 and "drone id 'd/1'" in r.stdout + r.stderr


def test_security_settings_name_what_is_wrong(tmp_path):
    (tmp_path / "ca.pem").write_text("x")
    cases = [({"tls_certificate": str(tmp_path / "ca.pem")}, "tls_certificate and tls_private_key go together"),
             ({"mutual_tls": True}, "TLS needs tls_root_ca"),
             ({"tls_root_ca": str(tmp_path / "missing.pem")}, "tls_root_ca: no such file"),
             ({"user": "d1"}, "user and password_file go together"),
             ({"acl_drones": ["d1"]}, "acl_drones needs a way to tell the drones apart"),
             ({"acl_drone": ["d1"]}, "acl_drone: Extra inputs are not permitted")]
    for raw, message in cases:
        path = tmp_path / "security.yaml"
        path.write_text(yaml.safe_dump(raw))
        with pytest.raises(ValueError, match=message):
            load_zenoh_security(path)
    with pytest.raises(ValueError, match="cannot read"):
        load_zenoh_security(tmp_path / "nothing.yaml")


def test_the_ground_station_and_the_onboard_config_take_the_settings(tmp_path):
    from onboard.service import OnboardConfig
    from tests.test_cli import run

    pki = generate_fleet_pki(tmp_path / "pki", ["d1"], ["127.0.0.1"])
    cfg = OnboardConfig.model_validate({
        "vehicle": "d1", "public_key": "gs.pub",
        "zenoh_security": {"tls_root_ca": str(pki / "ca.pem"), "tls_certificate": str(pki / "d1.pem"),
                           "tls_private_key": str(pki / "d1.key"), "mutual_tls": True}})
    session = cfg.zenoh_security.apply(SessionConfig(mode="client", connect=["tls/127.0.0.1:7447"]))
    assert session.tls.connect_certificate == str(pki / "d1.pem") and session.tls.enable_mtls
    (tmp_path / "bad.yaml").write_text("mutual_tls: true\n")
    assert run("keys", str(tmp_path)).returncode == 0
    r = run("groundstation", "missing.json", "--key", str(tmp_path / "groundstation.key"),
            "--zenoh-security", str(tmp_path / "bad.yaml"))
    assert r.returncode == 2, r.stdout + r.stderr
    r = run("monitor", "--zenoh-security", str(tmp_path / "bad.yaml"), "--duration", "1")
    assert r.returncode == 2 and "TLS needs tls_root_ca" in r.stdout + r.stderr, r.stdout + r.stderr
