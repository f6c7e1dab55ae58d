"""Ed25519 signing of Plans and Commands, and the gate a drone lets them through.

A signed message is ``msgpack({"key": <8-byte key id>, "msg": <encoded message>, "sig": <64 bytes>})``,
the signature over the encoded message. :class:`Gate` (one per drone) accepts a Plan or
Command only if it is signed by the configured ground-station key, addressed to this fleet
and vehicle, newer than what it already has (plan ``version``, ``command_id``: no replay)
and not expired; everything else is dropped with a counted reason. It never raises. With a
``memory`` file it starts from the plan version and command id it accepted before (a drone
restarted or rebooted accepts no superseded plan and no captured command again) and writes
them there, atomically, before it lets a message through.

Keys: :func:`generate_keys` writes ``<name>.key`` (private, PEM, mode 0600) and
``<name>.pub`` (public, PEM); ``logicflight keys DIR`` calls it.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from collections import Counter
from pathlib import Path
from typing import Callable

import msgpack
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

from wire.messages import MAX_MESSAGE_BYTES, Command, Message, Plan, decode, encode


def key_id(public: Ed25519PublicKey) -> bytes:
    raw = public.public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)
    return hashlib.sha256(raw).digest()[:8]


def generate_keys(folder: str | Path, name: str = "groundstation") -> tuple[Path, Path]:
    """Write a new key pair; refuses to overwrite an existing private key."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    private_path, public_path = folder / f"{name}.key", folder / f"{name}.pub"
    if private_path.exists():
        raise FileExistsError(f"{private_path} exists: not overwriting a private key")
    key = Ed25519PrivateKey.generate()
    pem = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                            serialization.NoEncryption())
    fd = os.open(private_path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as fh:
        fh.write(pem)
    public_path.write_bytes(key.public_key().public_bytes(serialization.Encoding.PEM,
                                                          serialization.PublicFormat.SubjectPublicKeyInfo))
    return private_path, public_path


def load_private_key(path: str | Path) -> Ed25519PrivateKey:
    try:
        key = serialization.load_pem_private_key(Path(path).read_bytes(), password=None)
    except (OSError, ValueError) as e:
        raise ValueError(f"{path}: not a readable PEM private key ({e})") from None
    if not isinstance(key, Ed25519PrivateKey):
        raise ValueError(f"{path}: not an Ed25519 key")
    return key


def load_public_key(path: str | Path) -> Ed25519PublicKey:
    try:
        key = serialization.load_pem_public_key(Path(path).read_bytes())
    except (OSError, ValueError) as e:
        raise ValueError(f"{path}: not a readable PEM public key ({e})") from None
    if not isinstance(key, Ed25519PublicKey):
        raise ValueError(f"{path}: not an Ed25519 key")
    return key


def load_keyring(folder: str | Path) -> dict[str, Ed25519PublicKey]:
    """Every ``<name>.pub`` in ``folder`` as name → public key (the drones' keys, for the
    ground station); ValueError names a folder without keys or a key that does not load."""
    paths = sorted(Path(folder).glob("*.pub"))
    if not paths:
        raise ValueError(f"{folder}: no public keys (<drone id>.pub; logicflight keys DIR --name d1)")
    return {p.stem: load_public_key(p) for p in paths}


def sign(message: Message, key: Ed25519PrivateKey) -> bytes:
    """Encode and sign a message (a Plan or Command with the ground station's key; State,
    Contract or Health with the drone's own)."""
    data = encode(message)
    return msgpack.packb({"key": key_id(key.public_key()), "msg": data, "sig": key.sign(data)},
                         use_bin_type=True)


def open_signed(data: object, expect: type, trusted: dict[bytes, Ed25519PublicKey]
                ) -> tuple[Message | None, bytes | None, str]:
    """(message, the id of the key that signed it, "") of a signed envelope whose key is one
    of ``trusted`` (key id → public key), or (None, None, the reason). Never raises."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        return None, None, "malformed: not bytes"
    if len(data) > MAX_MESSAGE_BYTES + 256:
        return None, None, "too large"
    try:
        env = msgpack.unpackb(bytes(data), raw=False, max_bin_len=MAX_MESSAGE_BYTES + 256)
    except Exception:  # garbage in many shapes
        return None, None, "malformed: not msgpack"
    if not isinstance(env, dict) or set(env) != {"key", "msg", "sig"} or not all(
            isinstance(env[k], bytes) for k in env):
        return None, None, "unsigned"
    public = trusted.get(env["key"])
    if public is None:
        return None, None, "unknown key"
    try:
        public.verify(env["sig"], env["msg"])
    except InvalidSignature:
        return None, None, "bad signature"
    message, reason = decode(env["msg"], expect)
    if message is None:
        return None, None, f"invalid: {reason}"
    return message, env["key"], ""


class TelemetryGate:
    """What the ground station lets in of the drones' State, Contract and Health: signed by
    the key of the drone the message names (each drone has its own key pair), of this fleet,
    on that drone's own key, and newer than the last one of its kind (no replay). Drops are
    counted by reason (``rejected``); messages on the keys of drones it has no key for are
    counted per drone (``unknown``), not let in. Never raises.

    Args:
        fleet: the fleet id.
        drone_keys: drone id → its public key (``logicflight keys DIR --name d1`` writes d1.pub).
    """

    def __init__(self, fleet: str, drone_keys: dict[str, Ed25519PublicKey]) -> None:
        self.fleet = fleet
        self._by_id = {key_id(k): k for k in drone_keys.values()}
        self._owner = {key_id(k): v for v, k in drone_keys.items()}
        self.vehicles = set(drone_keys)
        self.rejected: Counter[str] = Counter()
        self.unknown: Counter[str] = Counter()
        self._last_t: dict[tuple[str, type], float] = {}

    def accept(self, data: object, expect: type, vehicle: str | None) -> Message | None:
        """The message if it may be believed, else None; ``vehicle``: the drone whose key it came on."""
        if vehicle not in self.vehicles:
            self.unknown[str(vehicle)[:64]] += 1
            return None
        message, signer, reason = open_signed(data, expect, self._by_id)
        if message is None:
            self.rejected[reason.split(":")[0]] += 1
            return None
        if message.fleet != self.fleet or message.vehicle != vehicle or self._owner[signer] != vehicle:
            self.rejected["not its own drone's"] += 1
            return None
        last = self._last_t.get((vehicle, expect), -math.inf)
        if not message.t > last:
            self.rejected["replayed"] += 1
            return None
        self._last_t[(vehicle, expect)] = message.t
        return message


class Gate:
    """What a drone lets in: signed, addressed to it, new, unexpired Plans and Commands.

    Args:
        fleet, vehicle: this drone's address.
        trusted: the ground station's public key.
        clock: UNIX time source (tests pass their own).

        memory: a JSON file with the last accepted plan version and command id (read at
            start if it exists, rewritten on every acceptance, mode 0600); None: in memory only.

    ``rejected`` counts drops by reason (reported in Health); ``last_reason`` is the latest.
    """

    def __init__(self, fleet: str, vehicle: str, trusted: Ed25519PublicKey,
                 clock: Callable[[], float] = time.time, memory: str | Path | None = None):
        self.fleet, self.vehicle, self.trusted, self.clock = fleet, vehicle, trusted, clock
        self._key_id = key_id(trusted)
        self.memory = None if memory is None else Path(memory)
        self.plan_version, self.command_id = read_gate_memory(self.memory) if self.memory else (0, 0)
        self.rejected: Counter[str] = Counter()
        self.last_reason: str | None = None

    def _drop(self, reason: str) -> None:
        self.rejected[reason.split(":")[0]] += 1
        self.last_reason = reason
        return None

    def _open(self, data: object, expect: type) -> Message | None:
        message, _, reason = open_signed(data, expect, {self._key_id: self.trusted})
        if message is None:
            return self._drop(reason)
        if message.fleet != self.fleet:
            return self._drop("other fleet")
        if message.vehicle != self.vehicle:
            return self._drop("other vehicle")
        if message.expires <= self.clock():
            return self._drop("expired")
        return message

    def accept_plan(self, data: object) -> Plan | None:
        """The plan if it may be flown (and remember its version), else None."""
        return self._accept_newer(data, Plan, "version", "plan_version")

    def accept_command(self, data: object) -> Command | None:
        """The command if it is to be executed (and remember its id), else None."""
        return self._accept_newer(data, Command, "command_id", "command_id")

    def _accept_newer(self, data: object, cls: type, number: str, latest: str):
        message = self._open(data, cls)
        if message is None:
            return None
        n, seen = getattr(message, number), getattr(self, latest)
        if n <= seen:
            return self._drop(f"replayed: {number} {n} <= {seen}")
        setattr(self, latest, n)
        if self.memory is not None:
            write_gate_memory(self.memory, self.plan_version, self.command_id)
        return message


def read_gate_memory(path: Path) -> tuple[int, int]:
    """(plan version, command id) a gate accepted last, from its memory file; (0, 0) if the file
    does not exist. ValueError names a file that is not a gate memory (never guessed past)."""
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        return 0, 0
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: not a readable gate memory ({exc}); remove it only if no plan was "
                         "ever accepted with it") from None
    if not (isinstance(data, dict) and all(isinstance(data.get(k), int) and data[k] >= 0
                                           for k in ("plan_version", "command_id"))):
        raise ValueError(f"{path}: not a gate memory (expected plan_version and command_id, integers ≥ 0)")
    return data["plan_version"], data["command_id"]


def write_gate_memory(path: Path, plan_version: int, command_id: int) -> None:
    """Write the gate memory atomically (a temporary file, fsync, rename), mode 0600."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        json.dump({"plan_version": plan_version, "command_id": command_id}, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
