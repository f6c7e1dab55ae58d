"""Keys as operated: encrypted private keys, keyrings with rotation and revocation, and
plans that are not valid before they were signed."""

import time

import pytest

from tests.test_cli import run
from tests.wire.test_messages import make_plan
from wire.signing import (Gate, generate_keys, key_id_hex, load_keyring, load_private_key, load_public_key,
                          load_trusted_keys, read_passphrase, revoke_key, sign)


def test_an_encrypted_private_key_needs_its_passphrase(tmp_path):
    (tmp_path / "pass").write_text("correct horse battery staple\n")
    private, _ = generate_keys(tmp_path, "gs", read_passphrase(tmp_path / "pass"))
    assert b"ENCRYPTED" in private.read_bytes() and oct(private.stat().st_mode & 0o777) == "0o600"
    with pytest.raises(ValueError, match="encrypted: give its passphrase file"):
        load_private_key(private)
    with pytest.raises(ValueError, match="wrong passphrase"):
        load_private_key(private, b"guess")
    assert load_private_key(private, read_passphrase(tmp_path / "pass"))
    plain, _ = generate_keys(tmp_path, "plain")
    with pytest.raises(ValueError, match="not encrypted, but a passphrase was given"):
        load_private_key(plain, b"x")
    (tmp_path / "empty").write_text("\n")
    with pytest.raises(ValueError, match="passphrase file is empty"):
        read_passphrase(tmp_path / "empty")


def test_keys_command_encrypts_and_revokes(tmp_path):
    (tmp_path / "pass").write_text("s3cret\n")
    r = run("keys", str(tmp_path / "ring"), "--name", "gs-2026", "--passphrase-file", str(tmp_path / "pass"))
    assert r.returncode == 0 and "(encrypted)" in r.stdout, r.stdout + r.stderr
    kid = key_id_hex(load_public_key(tmp_path / "ring" / "gs-2026.pub"))
    assert f"key id:      {kid}" in r.stdout
    r = run("keys", str(tmp_path / "ring"), "--revoke", "gs-2026")
    assert r.returncode == 0 and kid in r.stdout, r.stdout + r.stderr
    r = run("keys", str(tmp_path / "ring"), "--revoke", "nobody")
    assert r.returncode == 2 and "neither a key" in r.stdout + r.stderr


def test_a_keyring_rotates_and_revokes_the_ground_stations_key(tmp_path):
    ring = tmp_path / "ring"
    old_private, _ = generate_keys(ring, "gs-old")
    new_private, _ = generate_keys(ring, "gs-new")
    old, new = load_private_key(old_private), load_private_key(new_private)
    gate = Gate("alpha", "d1", load_trusted_keys(ring))  # the change-over: both trusted
    assert gate.accept_plan(sign(make_plan(version=1), old)) is not None
    assert gate.accept_plan(sign(make_plan(version=2), new)) is not None
    revoke_key(ring, "gs-old")
    assert set(load_keyring(ring)) == {"gs-new"}
    gate = Gate("alpha", "d1", load_trusted_keys(ring), memory=None)
    assert gate.accept_plan(sign(make_plan(version=3), old)) is None and gate.last_reason == "unknown key"
    assert gate.accept_plan(sign(make_plan(version=4), new)) is not None
    revoke_key(ring, key_id_hex(load_public_key(ring / "gs-new.pub")))  # by id, as a listing shows it
    with pytest.raises(ValueError, match="every key in the keyring is revoked"):
        load_trusted_keys(ring)
    (ring / "revoked").write_text("not-a-key-id\n")
    with pytest.raises(ValueError, match=r"revoked:1: not a key id"):
        load_keyring(ring)


def test_a_plan_is_not_valid_before_it_was_signed(tmp_path):
    private, public = generate_keys(tmp_path)
    key = load_private_key(private)
    now = time.time()
    gate = Gate("alpha", "d1", load_public_key(public), clock=lambda: now)
    early = make_plan(version=1)
    early.not_before = now + 60.0  # signed with a clock a minute ahead, or issued for later
    assert gate.accept_plan(sign(early, key)) is None and gate.last_reason == "not yet valid"
    on_time = make_plan(version=2)
    on_time.not_before = now - 1.0
    assert gate.accept_plan(sign(on_time, key)) is not None


def test_the_ground_station_signs_plans_valid_from_now():
    from groundstation.fleet_service import plans_to_wire
    from groundstation.examples import builtin_mission
    from groundstation.plan_file import plan_to_dict, validate_plan
    from groundstation.planner import FleetPlanner

    doc = validate_plan(plan_to_dict(FleetPlanner(builtin_mission("reach-avoid-2")).plan()), "builtin")
    before = time.time()
    plans = plans_to_wire(doc, "alpha", before + 30.0, 1)
    assert all(before <= p.not_before <= time.time() for p in plans)
    assert all(p.expires == pytest.approx(p.t0 + doc["horizon_s"] + 60.0) for p in plans)
