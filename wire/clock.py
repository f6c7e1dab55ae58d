"""Clock offset between a drone and its ground station, measured over Zenoh.

Plans carry UNIX times (t0, expiry), so a drone whose wall clock is off flies the plan
early or late: 0.27 s of skew uses up a 0.2 m separation at 0.75 m/s. The ground station's
:class:`ClockServer` answers queries on ``<fleet>/gcs/time`` with its UNIX time, signed
(Ed25519, the plans' key) over the query's nonce, so that no other peer can answer for it
and no answer can be replayed. :func:`measure_clock_offset` asks a few times and keeps the
answer with the shortest round trip (as NTP does): offset = ground time − the drone's time
at the middle of the round trip, with an error of at most half that round trip.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass

import msgpack
import zenoh
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

from wire.keys import gcs_key

NONCE_BYTES = 16


@dataclass(frozen=True)
class ClockOffset:
    """The ground station's clock minus this one's (s), and the round trip it was measured
    in (s; the offset is within ± rtt_s / 2). ``samples``: answers that verified."""

    offset_s: float
    rtt_s: float
    samples: int


class ClockUnmeasured(RuntimeError):
    """No verified answer; the message says what came back instead."""


class ClockServer:
    """Ground-station side: answers ``<fleet>/gcs/time`` queries with its signed UNIX time."""

    def __init__(self, session: zenoh.Session, fleet: str, key: Ed25519PrivateKey) -> None:
        self.key, self.key_expr = key, gcs_key(fleet, "time")
        self._queryable = session.declare_queryable(self.key_expr, self._on_query)

    def _on_query(self, query: zenoh.Query) -> None:
        nonce = b"" if query.payload is None else query.payload.to_bytes()
        if len(nonce) != NONCE_BYTES:
            return  # not a clock query of ours: no answer
        body = msgpack.packb({"nonce": nonce, "t": time.time()}, use_bin_type=True)
        query.reply(self.key_expr, msgpack.packb({"body": body, "sig": self.key.sign(body)}, use_bin_type=True))

    def close(self) -> None:
        self._queryable.undeclare()


def _verified_time(data: bytes, nonce: bytes, trusted: list[Ed25519PublicKey]) -> float | None:
    """The ground station's time in an answer to ``nonce`` signed by one of ``trusted``, or None."""
    try:
        env = msgpack.unpackb(data, raw=False)
        if not any(_verifies(k, env["sig"], env["body"]) for k in trusted):
            return None
        body = msgpack.unpackb(env["body"], raw=False)
        t = float(body["t"])
    except (InvalidSignature, KeyError, TypeError, ValueError, msgpack.UnpackException):
        return None
    return t if body.get("nonce") == nonce and math.isfinite(t) else None


def _verifies(key: Ed25519PublicKey, signature: bytes, body: bytes) -> bool:
    try:
        key.verify(signature, body)
    except InvalidSignature:
        return False
    return True


def measure_clock_offset(session: zenoh.Session, fleet: str,
                         trusted: Ed25519PublicKey | dict[bytes, Ed25519PublicKey], samples: int = 5,
                         timeout_s: float = 1.0) -> ClockOffset:
    """Ask the ground station ``samples`` times; the offset of the shortest round trip (each
    query waits at most ``timeout_s``); ``trusted``: its key, or its keys by id (a keyring).
    Raises :class:`ClockUnmeasured` when no answer verified."""
    trusted = list(trusted.values()) if isinstance(trusted, dict) else [trusted]
    best: tuple[float, float] | None = None
    verified, other, errors = 0, 0, []
    for _ in range(samples):
        nonce = os.urandom(NONCE_BYTES)
        sent_wall, sent = time.time(), time.monotonic()
        for reply in session.get(gcs_key(fleet, "time"), payload=nonce, timeout=timeout_s):
            rtt = time.monotonic() - sent
            if reply.ok is None:
                errors.append(str(reply.err.payload.to_string() if reply.err is not None else "?")[:80])
                continue
            t = _verified_time(reply.ok.payload.to_bytes(), nonce, trusted)
            if t is None:
                other += 1
                continue
            verified += 1
            offset = t - (sent_wall + rtt / 2)
            if best is None or rtt < best[1]:
                best = (offset, rtt)
    if best is None:
        raise ClockUnmeasured(f"no signed answer to {samples} queries of {gcs_key(fleet, 'time')} "
                              f"({other} answers that did not verify, errors: {errors[:2] or 'none'})")
    return ClockOffset(best[0], best[1], verified)
