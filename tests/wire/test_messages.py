"""Wire messages and signing: round trips, and every kind of bad payload is dropped, counted."""

import copy

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from wire.messages import (
    MAX_MESSAGE_BYTES, SCHEMA_VERSION, Command, Contract, Health, Plan, State, WireError, decode, encode,
)
from wire.signing import Gate, generate_keys, load_private_key, load_public_key, sign

NOW = 1_800_000_000.0


def make_plan(version=1, vehicle="d1", fleet="alpha", expires=NOW + 600, S=121):
    t = np.arange(S) * 0.05
    p = np.column_stack([t, np.zeros(S), np.ones(S)])
    return Plan(fleet=fleet, vehicle=vehicle, plan_id="p-1", version=version, t0=NOW,
                sample_period_s=0.05, t_s=t, p_m=p, v_mps=np.zeros((S, 3)), a_mps2=np.zeros((S, 3)),
                tube_m=np.full(S, 0.1), waypoints_t_s=np.arange(7.0), waypoints_p_m=np.zeros((7, 3)),
                rho=0.2, expires=expires)


def make_command(command_id=1, kind="hold", expires=NOW + 10):
    return Command(fleet="alpha", vehicle="d1", command_id=command_id, kind=kind, t=NOW, expires=expires)


@pytest.fixture(scope="module")
def keys(tmp_path_factory):
    folder = tmp_path_factory.mktemp("keys")
    gs_private, gs_public = generate_keys(folder)
    other_private, _ = generate_keys(folder, "intruder")
    return load_private_key(gs_private), load_public_key(gs_public), load_private_key(other_private)


def gate(keys):
    return Gate("alpha", "d1", keys[1], clock=lambda: NOW)


def test_round_trips():
    messages = [
        make_plan(), make_command(),
        State(fleet="alpha", vehicle="d1", t=NOW, p_est_m=np.zeros(3), v_est_mps=np.zeros(3),
              p_ap_m=np.ones(3), v_ap_mps=np.zeros(3), attitude_q=np.array([1.0, 0, 0, 0]),
              mode="OFFBOARD", armed=True, plan_version=3),
        Contract(fleet="alpha", vehicle="d1", t=NOW, setting="orb-200", delay_s=0.03, error_m=0.05,
                 solve_s=0.0004, tube_margin_m=0.02),
        Health(fleet="alpha", vehicle="d1", t=NOW, link_ok=True, estimator_ok=False, deadline_misses=2,
               battery_frac=0.8, failsafe="none", plan_version=3, rejected={"bad signature": 4}),
    ]
    for m in messages:
        back, reason = decode(encode(m))
        assert reason is None and type(back) is type(m)
        for name, value in vars(m).items():
            if isinstance(value, np.ndarray):
                np.testing.assert_array_equal(getattr(back, name), value)
            else:
                assert getattr(back, name) == value


def test_plan_of_a_minute_is_compact():
    assert len(encode(make_plan(S=1201))) < 150_000  # 60 s at 20 Hz: ~10 float64 per sample


@pytest.mark.parametrize("bad, words", [
    (lambda p: setattr(p, "p_m", np.zeros((121, 2))), "field p_m"),
    (lambda p: setattr(p, "tube_m", np.full(120, 0.1)), "equally long"),
    (lambda p: setattr(p, "rho", float("nan")), "field rho: expected a finite number"),
    (lambda p: setattr(p, "vehicle", "d 1"), "field vehicle"),
    (lambda p: setattr(p, "version", -1), "field version"),
])
def test_invalid_messages_are_not_sent(bad, words):
    p = make_plan()
    bad(p)
    with pytest.raises(WireError, match=words):
        encode(p)


def test_decode_names_what_is_wrong():
    doc = msgpack.unpackb(encode(make_plan()), raw=False)
    doc["body"]["p_m"]["f8"] = doc["body"]["p_m"]["f8"][:-8]  # truncated array
    assert decode(msgpack.packb(doc, use_bin_type=True)) == (None, "Plan: field p_m: array data does not match its shape")
    doc = msgpack.unpackb(encode(make_plan()), raw=False)
    doc["schema"] = 99
    assert decode(msgpack.packb(doc, use_bin_type=True))[1] == "unsupported schema version 99"
    doc = msgpack.unpackb(encode(make_plan()), raw=False)
    del doc["body"]["rho"]
    assert "fields do not match" in decode(msgpack.packb(doc, use_bin_type=True))[1]
    assert decode(b"\xc1")[1].startswith("malformed")
    assert decode(b"x" * (MAX_MESSAGE_BYTES + 1))[1] == "too large"
    assert decode(encode(make_command()), expect=Plan)[1] == "expected Plan, got Command"


def test_gate_accepts_signed_new_plans_and_commands(keys):
    g = gate(keys)
    assert g.accept_plan(sign(make_plan(version=1), keys[0])).version == 1
    assert g.accept_plan(sign(make_plan(version=2), keys[0])).version == 2
    assert g.accept_command(sign(make_command(1, "land"), keys[0])).kind == "land"
    assert g.plan_version == 2 and not g.rejected


@pytest.mark.parametrize("payload, reason", [
    (lambda k: sign(make_plan(), k[2]), "unknown key"),                    # signed by a stranger
    (lambda k: encode(make_plan()), "unsigned"),                           # not signed at all
    (lambda k: sign(make_plan(vehicle="d2"), k[0]), "other vehicle"),     # misaddressed
    (lambda k: sign(make_plan(fleet="beta"), k[0]), "other fleet"),
    (lambda k: sign(make_plan(expires=NOW - 1), k[0]), "expired"),
    (lambda k: sign(make_plan(), k[0])[:-10], "malformed"),                # truncated
    (lambda k: b"\x00" * 64, "malformed"),                                 # garbage
    (lambda k: b"z" * (MAX_MESSAGE_BYTES + 1000), "too large"),            # oversized
])
def test_gate_drops_and_counts_bad_plans(keys, payload, reason):
    g = gate(keys)
    assert g.accept_plan(payload(keys)) is None
    assert g.rejected[reason] == 1 and g.plan_version == 0


def test_forged_signature_and_tampered_message_are_dropped(keys):
    g = gate(keys)
    env = msgpack.unpackb(sign(make_plan(), keys[0]), raw=False)
    forged = dict(env, sig=bytes(64))
    assert g.accept_plan(msgpack.packb(forged, use_bin_type=True)) is None
    tampered = dict(env, msg=env["msg"].replace(b"p-1", b"p-2"))
    assert g.accept_plan(msgpack.packb(tampered, use_bin_type=True)) is None
    assert g.rejected["bad signature"] == 2


def test_replayed_plans_and_commands_are_dropped(keys):
    g = gate(keys)
    old = sign(make_plan(version=5), keys[0])
    assert g.accept_plan(old) is not None
    assert g.accept_plan(old) is None and g.accept_plan(sign(make_plan(version=4), keys[0])) is None
    assert g.rejected["replayed"] == 2
    cmd = sign(make_command(7), keys[0])
    assert g.accept_command(cmd) is not None and g.accept_command(cmd) is None
    assert g.accept_command(sign(make_plan(version=9), keys[0])) is None  # a plan is no command


def test_a_restarted_gate_remembers_what_it_accepted(keys, tmp_path):
    memory = tmp_path / "state" / "alpha-d1.gate.json"
    g = Gate("alpha", "d1", keys[1], clock=lambda: NOW, memory=memory)
    plan, superseded, cmd = (sign(make_plan(version=5), keys[0]), sign(make_plan(version=4), keys[0]),
                             sign(make_command(7, "land"), keys[0]))
    assert g.accept_plan(plan) is not None and g.accept_command(cmd) is not None
    assert memory.stat().st_mode & 0o777 == 0o600
    rebooted = Gate("alpha", "d1", keys[1], clock=lambda: NOW, memory=memory)
    assert (rebooted.plan_version, rebooted.command_id) == (5, 7)
    for replay in (plan, superseded):  # neither the plan it flew nor an older one
        assert rebooted.accept_plan(replay) is None
    assert rebooted.accept_command(cmd) is None  # a captured land within its life
    assert rebooted.rejected["replayed"] == 3
    assert rebooted.accept_plan(sign(make_plan(version=6), keys[0])).version == 6


@pytest.mark.parametrize("content, words", [("{not json", "not a readable gate memory"),
                                            ('{"plan_version": -1, "command_id": 0}', "not a gate memory"),
                                            ('[1, 2]', "not a gate memory")])
def test_a_damaged_gate_memory_is_an_error_not_a_fresh_start(keys, tmp_path, content, words):
    memory = tmp_path / "gate.json"
    memory.write_text(content)
    with pytest.raises(ValueError, match=words):
        Gate("alpha", "d1", keys[1], memory=memory)


def test_keys_are_not_overwritten(tmp_path):
    generate_keys(tmp_path)
    with pytest.raises(FileExistsError):
        generate_keys(tmp_path)
    assert (tmp_path / "groundstation.key").stat().st_mode & 0o777 == 0o600


@settings(max_examples=10_000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.binary(max_size=512))
def test_fuzz_random_bytes_never_get_through(keys, data):
    g = gate(keys)
    assert g.accept_plan(data) is None and g.accept_command(data) is None
    message, reason = decode(data)
    assert message is None and reason


@settings(max_examples=2000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(position=st.integers(0, 10_000), value=st.integers(0, 255))
def test_fuzz_flipped_bytes_of_a_signed_plan_never_get_through(keys, position, value):
    good = bytearray(sign(make_plan(S=20), keys[0]))
    position %= len(good)
    if good[position] == value:
        return
    good[position] = value
    g = gate(keys)
    assert g.accept_plan(bytes(good)) is None
    assert sum(g.rejected.values()) == 1


def test_structured_garbage_is_rejected():
    doc = msgpack.unpackb(encode(make_plan()), raw=False)
    for body in (None, [], {"fleet": 1}, copy.deepcopy(doc["body"]) | {"extra": 1}):
        raw = msgpack.packb({"schema": SCHEMA_VERSION, "type": "Plan", "body": body}, use_bin_type=True)
        assert decode(raw)[0] is None
    assert decode(msgpack.packb({"schema": SCHEMA_VERSION, "type": "Nope", "body": {}}))[1] == "unknown message type"
    assert decode(msgpack.packb({"schema": 1, "type": "Plan", "body": doc["body"]}))[1] == (
        "unsupported schema version 1")  # a peer of the schema before Plan.not_before


def test_lidar_scans_round_trip_and_forged_sizes_are_refused():
    from sitl.sensors.stream import scan_message
    from wire.messages import LidarScan

    points = np.random.default_rng(0).normal(size=(500, 3))
    back, error = decode(encode(scan_message("f", "d1", 3.5, 7, points)), LidarScan)
    assert error is None and back.count == 500 and back.t == 3.5
    assert np.allclose(back.array(), points, atol=1e-6)  # float32 on the wire
    doc = msgpack.unpackb(encode(scan_message("f", "d1", 0.0, 0, points)))
    doc["body"]["count"] = 501  # forged: one point more than the bytes hold
    back, error = decode(msgpack.packb(doc, use_bin_type=True), LidarScan)
    assert back is None and "field points: 501 points need 6012 bytes, got 6000" in error
    with pytest.raises(ValueError, match=r"expected \(N, 3\) points"):
        scan_message("f", "d1", 0.0, 0, np.zeros((5, 4)))
