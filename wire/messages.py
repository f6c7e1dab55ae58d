"""Wire messages: typed, versioned schemas and their compact binary encoding (msgpack).

Every message travels as ``msgpack({"schema": SCHEMA_VERSION, "type": <name>, "body": {...}})``.
Arrays are ``{"shape": [...], "f8": <little-endian float64 bytes>}``: compact and exact.
:func:`decode` never raises: it returns ``(message, None)`` or ``(None, reason)``, where the
reason names what was wrong (``"malformed"``, ``"field p_m: expected shape (n, 3)"``, ...),
so a receiver can drop, count and log it.

Units are in the field names (``_s`` seconds, ``_m`` metres, ``_mps`` m/s); positions are
ENU metres in the mission frame; times ``t0``/``t``/``expires`` are UNIX seconds.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar

import msgpack
import numpy as np

SCHEMA_VERSION = 2  # 2: Plan.not_before
MAX_MESSAGE_BYTES = 4 * 1024 * 1024
MAX_SAMPLES = 200_000  # a plan of 2.7 h at 20 Hz
NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]{0,63}$")
COMMANDS = ("hold", "land", "resume", "replan")


class WireError(ValueError):
    """A message that cannot be encoded (raised on the sending side only)."""


# --- field kinds ---------------------------------------------------------------------------


def _name(v: Any) -> str:
    if not isinstance(v, str) or not NAME.match(v):
        raise ValueError("expected a name (letters, digits, '_', at most 64)")
    return v


def _text(v: Any) -> str:
    if not isinstance(v, str) or len(v) > 256:
        raise ValueError("expected a string of at most 256 characters")
    return v


def _real(v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError("expected a finite number")
    return float(v)


def _count(v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < 2**63:
        raise ValueError("expected a non-negative integer")
    return v


def _flag(v: Any) -> bool:
    if not isinstance(v, bool):
        raise ValueError("expected true or false")
    return v


def _counters(v: Any) -> dict[str, int]:
    if not isinstance(v, dict) or len(v) > 64:
        raise ValueError("expected a map of at most 64 counters")
    return {_text(k): _count(n) for k, n in v.items()}


def _array(cols: int | None):
    """An array of shape (n,) (cols None) or (n, cols), n <= MAX_SAMPLES, finite."""

    def check(v: Any) -> np.ndarray:
        a = v if isinstance(v, np.ndarray) else None
        if a is None:
            if not isinstance(v, dict) or set(v) != {"shape", "f8"} or not isinstance(v["f8"], bytes):
                raise ValueError("expected an array")
            shape = v["shape"]
            if not isinstance(shape, list) or not all(isinstance(s, int) and s >= 0 for s in shape):
                raise ValueError("expected an array shape")
            if len(v["f8"]) != 8 * int(np.prod(shape)):
                raise ValueError("array data does not match its shape")
            a = np.frombuffer(v["f8"], dtype="<f8").reshape(shape)
        want = (cols,) if cols else ()
        if a.ndim != 1 + len(want) or a.shape[1:] != want or a.shape[0] > MAX_SAMPLES:
            raise ValueError(f"expected shape (n{', ' + str(cols) if cols else ''})")
        a = np.asarray(a, dtype=float)
        if not np.all(np.isfinite(a)):
            raise ValueError("array contains NaN or infinite values")
        return a

    return check


def _fixed(n: int):
    def check(v: Any) -> np.ndarray:
        a = _array(None)(v)
        if a.shape != (n,):
            raise ValueError(f"expected {n} numbers")
        return a

    return check


def _blob(limit: int):
    def check(v: Any) -> bytes:
        if not isinstance(v, (bytes, bytearray)) or not 0 < len(v) <= limit:
            raise ValueError(f"expected 1 to {limit} bytes")
        return bytes(v)

    return check


def _choice(options: tuple[str, ...]):
    def check(v: Any) -> str:
        if v not in options:
            raise ValueError(f"expected one of {', '.join(options)}")
        return v

    return check


# --- messages ------------------------------------------------------------------------------


class Message:
    """Base of the wire messages. ``KINDS`` maps each field to its checker."""

    KINDS: ClassVar[dict]
    TYPES: ClassVar[dict[str, type]] = {}
    SIGNED: ClassVar[bool] = False

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        Message.TYPES[cls.__name__] = cls

    def validate(self) -> None:
        """Check every field (raises ValueError naming the field)."""
        for f in fields(self):
            try:
                object.__setattr__(self, f.name, self.KINDS[f.name](getattr(self, f.name)))
            except ValueError as e:
                raise ValueError(f"field {f.name}: {e}") from None
        self.check()

    def check(self) -> None:
        """Cross-field checks of a subclass."""


@dataclass
class Plan(Message):
    """One vehicle's plan: the dense reference with its tube (see groundstation.plan_file)."""

    fleet: str
    vehicle: str
    plan_id: str
    version: int  # increases with every new plan for this vehicle (replay protection)
    t0: float  # UNIX s: the plan's time zero
    sample_period_s: float
    t_s: np.ndarray  # (S,) s since t0
    p_m: np.ndarray  # (S, 3)
    v_mps: np.ndarray  # (S, 3)
    a_mps2: np.ndarray  # (S, 3)
    tube_m: np.ndarray  # (S,)
    waypoints_t_s: np.ndarray  # (K+1,)
    waypoints_p_m: np.ndarray  # (K+1, 3)
    rho: float  # exact (continuous-time lower bound) robustness of the fleet plan
    expires: float  # UNIX s: not to be accepted after this (the plan's end and a margin)
    not_before: float = 0.0  # UNIX s: not to be accepted before this (when it was signed)
    SIGNED: ClassVar[bool] = True
    KINDS: ClassVar[dict] = {
        "fleet": _name, "vehicle": _name, "plan_id": _text, "version": _count, "t0": _real,
        "sample_period_s": _real, "t_s": _array(None), "p_m": _array(3), "v_mps": _array(3),
        "a_mps2": _array(3), "tube_m": _array(None), "waypoints_t_s": _array(None),
        "waypoints_p_m": _array(3), "rho": _real, "expires": _real, "not_before": _real,
    }

    def check(self) -> None:
        n = self.t_s.shape[0]
        if n == 0 or any(a.shape[0] != n for a in (self.p_m, self.v_mps, self.a_mps2, self.tube_m)):
            raise ValueError("field t_s: reference arrays must be non-empty and equally long")
        if self.waypoints_p_m.shape[0] != self.waypoints_t_s.shape[0]:
            raise ValueError("field waypoints_p_m: one position per waypoint time")
        if self.sample_period_s <= 0:
            raise ValueError("field sample_period_s: expected a positive period")
        if np.any(np.diff(self.t_s) <= 0):
            raise ValueError("field t_s: times must increase")


@dataclass
class State(Message):
    """A vehicle's state: estimated and autopilot position/velocity, attitude, mode."""

    fleet: str
    vehicle: str
    t: float
    p_est_m: np.ndarray  # (3,) ENU
    v_est_mps: np.ndarray
    p_ap_m: np.ndarray  # (3,) ENU, from the autopilot
    v_ap_mps: np.ndarray
    attitude_q: np.ndarray  # (4,) w, x, y, z (ENU body FLU)
    mode: str
    armed: bool
    plan_version: int  # the plan it flies (0: none): the ground station's receipt
    KINDS: ClassVar[dict] = {
        "fleet": _name, "vehicle": _name, "t": _real, "p_est_m": _fixed(3), "v_est_mps": _fixed(3),
        "p_ap_m": _fixed(3), "v_ap_mps": _fixed(3), "attitude_q": _fixed(4), "mode": _text,
        "armed": _flag, "plan_version": _count,
    }


@dataclass
class Contract(Message):
    """The estimator setting the controller chose this period, and what it costs."""

    fleet: str
    vehicle: str
    t: float
    setting: str
    delay_s: float
    error_m: float
    solve_s: float
    tube_margin_m: float
    KINDS: ClassVar[dict] = {
        "fleet": _name, "vehicle": _name, "t": _real, "setting": _text, "delay_s": _real,
        "error_m": _real, "solve_s": _real, "tube_margin_m": _real,
    }


@dataclass
class Health(Message):
    """Link, estimator, controller and failsafe health, with counts of rejected messages."""

    fleet: str
    vehicle: str
    t: float
    link_ok: bool
    estimator_ok: bool
    deadline_misses: int
    battery_frac: float
    failsafe: str
    plan_version: int
    rejected: dict = field(default_factory=dict)  # reason -> count
    clock_offset_s: float = 0.0  # the ground station's clock minus the drone's, as measured before flight
    KINDS: ClassVar[dict] = {
        "fleet": _name, "vehicle": _name, "t": _real, "link_ok": _flag, "estimator_ok": _flag,
        "deadline_misses": _count, "battery_frac": _real, "failsafe": _text,
        "plan_version": _count, "rejected": _counters, "clock_offset_s": _real,
    }

    def check(self) -> None:
        if not 0.0 <= self.battery_frac <= 1.0:
            raise ValueError("field battery_frac: expected a fraction in [0, 1]")


@dataclass
class CameraFrame(Message):
    """One camera image as a camera driver would publish it, with its intrinsics.

    ``image`` is the picture, 8-bit grey: ``mono8`` raw rows (width × height bytes, as a
    camera driver puts on the drone's own bus), or encoded ``png`` / ``jpeg``; ``t`` the
    exposure time (UNIX s, or the logged time for a replay); ``intrinsics`` (fx, fy, cx, cy)
    in pixels and ``distortion`` (k1, k2, p1, p2[, k3]) or empty; ``range_m`` holds the
    rangefinder reading along the optical axis (one number) or nothing.
    """

    fleet: str
    vehicle: str
    t: float
    seq: int
    encoding: str
    width: int
    height: int
    intrinsics: np.ndarray
    distortion: np.ndarray
    range_m: np.ndarray
    image: bytes
    KINDS: ClassVar[dict] = {
        "fleet": _name, "vehicle": _name, "t": _real, "seq": _count, "encoding": _choice(("png", "jpeg", "mono8")),
        "width": _count, "height": _count, "intrinsics": _fixed(4), "distortion": _array(None),
        "range_m": _array(None), "image": _blob(MAX_MESSAGE_BYTES - 4096),
    }

    def check(self) -> None:
        if not (0 < self.width <= 8192 and 0 < self.height <= 8192):
            raise ValueError("field width: expected an image size of 1 to 8192 pixels")
        if len(self.distortion) not in (0, 4, 5) or len(self.range_m) > 1:
            raise ValueError("field distortion: expected 0, 4 or 5 coefficients; range_m at most one")
        if self.encoding == "mono8" and len(self.image) != self.width * self.height:
            raise ValueError(f"field image: mono8 of {self.width}×{self.height} needs {self.width * self.height} "
                             f"bytes, got {len(self.image)}")


@dataclass
class LidarScan(Message):
    """One LiDAR sweep as a driver would publish it: ``points`` are float32 little-endian
    (x, y, z) triples, metres in the sensor frame (x forward, y left, z up), ``count`` of them;
    ``t`` the sweep's time (UNIX s, or the logged time for a replay)."""

    fleet: str
    vehicle: str
    t: float
    seq: int
    count: int
    points: bytes
    KINDS: ClassVar[dict] = {
        "fleet": _name, "vehicle": _name, "t": _real, "seq": _count, "count": _count,
        "points": _blob(MAX_MESSAGE_BYTES - 4096),
    }

    def check(self) -> None:
        if len(self.points) != 12 * self.count:
            raise ValueError(f"field points: {self.count} points need {12 * self.count} bytes, got {len(self.points)}")

    def array(self) -> np.ndarray:
        """The points, (count, 3) float64."""
        return np.frombuffer(self.points, "<f4").reshape(self.count, 3).astype(np.float64)


@dataclass
class Command(Message):
    """An operator command to one vehicle; ``command_id`` increases (replay protection)."""

    fleet: str
    vehicle: str
    command_id: int
    kind: str
    t: float
    expires: float
    SIGNED: ClassVar[bool] = True
    KINDS: ClassVar[dict] = {
        "fleet": _name, "vehicle": _name, "command_id": _count, "kind": _choice(COMMANDS),
        "t": _real, "expires": _real,
    }


# --- encoding ------------------------------------------------------------------------------


def _pack_value(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return {"shape": list(v.shape), "f8": np.ascontiguousarray(v, dtype="<f8").tobytes()}
    return v


def encode(message: Message) -> bytes:
    """Validate and encode a message; raises WireError if it is not valid."""
    try:
        message.validate()
    except ValueError as e:
        raise WireError(f"{type(message).__name__}: {e}") from None
    body = {f.name: _pack_value(getattr(message, f.name)) for f in fields(message)}
    data = msgpack.packb({"schema": SCHEMA_VERSION, "type": type(message).__name__, "body": body},
                         use_bin_type=True)
    if len(data) > MAX_MESSAGE_BYTES:
        raise WireError(f"{type(message).__name__}: {len(data)} bytes exceeds {MAX_MESSAGE_BYTES}")
    return data


def decode(data: bytes, expect: type | None = None) -> tuple[Message | None, str | None]:
    """Decode and validate; ``(message, None)`` or ``(None, reason)``. Never raises."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        return None, "malformed: not bytes"
    if len(data) > MAX_MESSAGE_BYTES:
        return None, "too large"
    try:
        doc = msgpack.unpackb(bytes(data), raw=False, strict_map_key=True, max_bin_len=MAX_MESSAGE_BYTES)
    except Exception:  # msgpack raises several exception types on garbage
        return None, "malformed: not msgpack"
    if not isinstance(doc, dict) or set(doc) != {"schema", "type", "body"}:
        return None, "malformed: not a message envelope"
    if doc["schema"] != SCHEMA_VERSION:
        return None, f"unsupported schema version {doc['schema']!r}"
    cls = Message.TYPES.get(doc["type"]) if isinstance(doc["type"], str) else None
    if cls is None:
        return None, "unknown message type"
    if expect is not None and cls is not expect:
        return None, f"expected {expect.__name__}, got {cls.__name__}"
    body = doc["body"]
    names = [f.name for f in fields(cls)]
    if not isinstance(body, dict) or set(body) != set(names):
        return None, f"{cls.__name__}: fields do not match the schema"
    try:
        message = cls(**body)
        message.validate()
    except (ValueError, TypeError) as e:
        return None, f"{cls.__name__}: {e}"
    return message, None
