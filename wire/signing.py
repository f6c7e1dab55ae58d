"""Ed25519 signing of Plans and Commands, and the gate a drone lets them through.

A signed message is ``msgpack({"key": <8-byte key id>, "msg": <encoded message>, "sig": <64 bytes>})``,
the signature over the encoded message. :class:`Gate` (one per drone) accepts a Plan or
Command only if it is signed by the configured ground-station key, addressed to this fleet
and vehicle, newer than what it already has (plan ``version``, ``command_id``: no replay)
and not expired; everything else is dropped with a counted reason. It never raises. With a
``memory`` file it starts from the plan version and command id it accepted before (a drone
restarted or rebooted accepts no superseded plan and no captured command again) and writes
them there, atomically, before it lets a message through.

Keys: :func:`generate_keys` writes ``<name>.key`` (private, PEM, mode 0600; encrypted
with a passphrase if one is given) and ``<name>.pub`` (public, PEM); ``logicflight keys DIR``
calls it. A key's id is the first 8 bytes of the SHA-256 of its raw public key (hex in
listings). Keyrings (:func:`load_trusted_keys`, :func:`load_keyring`): a folder of ``*.pub``
files and an optional ``revoked`` file of key ids (hex, one per line, ``#`` comments), never
trusted again even if their ``.pub`` is still there. Rotation: put the new key's ``.pub`` in
every keyring, switch the signer to the new key, then revoke the old one
(``logicflight keys DIR --revoke NAME``).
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


NOT_BEFORE_TOLERANCE_S = 5.0
"""How far a plan's ``not_before`` may lie ahead of the drone's clock (the two clocks' skew;
the service measures it and refuses to fly beyond its own, tighter limit)."""


def key_id(public: Ed25519PublicKey) -> bytes:
    raw = public.public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)
    return hashlib.sha256(raw).digest()[:8]


def key_id_hex(public: Ed25519PublicKey) -> str:
    return key_id(public).hex()


def _is_key_id_hex(text: str) -> bool:
    return len(text) == 16 and all(c in "0123456789abcdef" for c in text)


def read_passphrase(path: str | Path) -> bytes:
    """A private key's passphrase: the first line of ``path`` (ValueError if unreadable or empty)."""
    try:
        text = Path(path).read_text().splitlines()
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: cannot read the passphrase ({e})") from None
    if not text or not text[0].strip():
        raise ValueError(f"{path}: the passphrase file is empty")
    return text[0].strip().encode()


def generate_keys(folder: str | Path, name: str = "groundstation",
                  passphrase: bytes | None = None) -> tuple[Path, Path]:
    """Write a new key pair (the private key encrypted with ``passphrase`` if given);
    refuses to overwrite an existing private key."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    private_path, public_path = folder / f"{name}.key", folder / f"{name}.pub"
    if private_path.exists():
        raise FileExistsError(f"{private_path} exists: not overwriting a private key")
    key = Ed25519PrivateKey.generate()
    pem = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                            serialization.BestAvailableEncryption(passphrase) if passphrase
                            else serialization.NoEncryption())
    fd = os.open(private_path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as fh:
        fh.write(pem)
    public_path.write_bytes(key.public_key().public_bytes(serialization.Encoding.PEM,
                                                          serialization.PublicFormat.SubjectPublicKeyInfo))
    return private_path, public_path


def load_private_key(path: str | Path, passphrase: bytes | None = None) -> Ed25519PrivateKey:
    """An Ed25519 private key (``passphrase``: of an encrypted one); ValueError says what is wrong."""
    try:
        data = Path(path).read_bytes()
    except OSError as e:
        raise ValueError(f"{path}: not a readable PEM private key ({e})") from None
    try:
        key = serialization.load_pem_private_key(data, password=passphrase)
    except TypeError:
        if passphrase is None:
            raise ValueError(f"{path}: the private key is encrypted: give its passphrase file") from None
        raise ValueError(f"{path}: the private key is not encrypted, but a passphrase was given") from None
    except ValueError as e:
        if passphrase is not None and b"ENCRYPTED" in data:
            raise ValueError(f"{path}: wrong passphrase for the private key") from None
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


def read_revoked(folder: str | Path) -> set[str]:
    """The key ids (hex) in ``folder/revoked`` (none if it does not exist); ValueError names a bad line."""
    path = Path(folder) / "revoked"
    if not path.exists():
        return set()
    ids = set()
    for number, line in enumerate(path.read_text().splitlines(), 1):
        text = line.split("#", 1)[0].strip().lower()
        if not text:
            continue
        if not _is_key_id_hex(text):
            raise ValueError(f"{path}:{number}: not a key id (16 hex digits): {text[:40]!r}")
        ids.add(text)
    return ids


def revoke_key(folder: str | Path, name_or_id: str) -> str:
    """Add a key to ``folder/revoked``: ``name`` (its ``name.pub`` in the folder) or its hex id;
    returns the id."""
    folder = Path(folder)
    pub = folder / f"{name_or_id}.pub"
    kid = key_id_hex(load_public_key(pub)) if pub.exists() else name_or_id.lower()
    if not _is_key_id_hex(kid):
        raise ValueError(f"{name_or_id!r} is neither a key in {folder} nor a key id (16 hex digits)")
    if kid not in read_revoked(folder):
        with open(folder / "revoked", "a") as f:
            f.write(f"{kid}  # {name_or_id}, revoked {time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime())}\n")
    return kid


def load_keyring(folder: str | Path) -> dict[str, Ed25519PublicKey]:
    """Every ``<name>.pub`` in ``folder`` not revoked, as name → public key (the drones' keys,
    for the ground station); ValueError names a folder without keys or a key that does not load."""
    paths = sorted(Path(folder).glob("*.pub"))
    if not paths:
        raise ValueError(f"{folder}: no public keys (<drone id>.pub; logicflight keys DIR --name d1)")
    revoked = read_revoked(folder)
    keys = {p.stem: load_public_key(p) for p in paths}
    return {name: k for name, k in keys.items() if key_id_hex(k) not in revoked}


def load_trusted_keys(path: str | Path) -> dict[bytes, Ed25519PublicKey]:
    """The ground station's keys a drone trusts, key id → key: one ``.pub`` file, or a keyring
    folder (every ``*.pub`` not revoked). ValueError if nothing is left to trust."""
    path = Path(path)
    if path.is_dir():
        keys = list(load_keyring(path).values())
        if not keys:
            raise ValueError(f"{path}: every key in the keyring is revoked: nothing to trust")
    else:
        keys = [load_public_key(path)]
    return {key_id(k): k for k in keys}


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
    """What a drone lets in: signed, addressed to it, new, unexpired (and, for plans, already
    valid: ``not_before`` at most :data:`NOT_BEFORE_TOLERANCE_S` ahead) Plans and Commands.

    Args:
        fleet, vehicle: this drone's address.
        trusted: the ground station's public key, or its keys by id (:func:`load_trusted_keys`:
            a keyring during a rotation).
        clock: UNIX time source (tests pass their own).

        memory: a JSON file with the last accepted plan version and command id (read at
            start if it exists, rewritten on every acceptance, mode 0600); None: in memory only.

    ``rejected`` counts drops by reason (reported in Health); ``last_reason`` is the latest.
    """

    def __init__(self, fleet: str, vehicle: str, trusted: Ed25519PublicKey | dict[bytes, Ed25519PublicKey],
                 clock: Callable[[], float] = time.time, memory: str | Path | None = None):
        self.fleet, self.vehicle, self.clock = fleet, vehicle, clock
        self.trusted = dict(trusted) if isinstance(trusted, dict) else {key_id(trusted): trusted}
        self.memory = None if memory is None else Path(memory)
        self.plan_version, self.command_id = read_gate_memory(self.memory) if self.memory else (0, 0)
        self.rejected: Counter[str] = Counter()
        self.last_reason: str | None = None

    def _drop(self, reason: str) -> None:
        self.rejected[reason.split(":")[0]] += 1
        self.last_reason = reason
        return None

    def _open(self, data: object, expect: type) -> Message | None:
        message, _, reason = open_signed(data, expect, self.trusted)
        if message is None:
            return self._drop(reason)
        if message.fleet != self.fleet:
            return self._drop("other fleet")
        if message.vehicle != self.vehicle:
            return self._drop("other vehicle")
        now = self.clock()
        if message.expires <= now:
            return self._drop("expired")
        if getattr(message, "not_before", 0.0) > now + NOT_BEFORE_TOLERANCE_S:
            return self._drop("not yet valid")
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
