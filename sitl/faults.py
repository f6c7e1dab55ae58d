"""Fault injection for SITL flights: what breaks, for which drone, when (seconds from t0).

Spec: comma-separated ``DRONE:KIND@START+DURATION[:VALUE]``, e.g.
``d1:camera-blackout@2+3,d2:gust@1+2:3.0``. Kinds and who injects them:

* ``link`` — the drone's Zenoh link to the ground station is cut (the harness's TCP proxy
  drops and refuses its connections);
* ``camera-blackout`` — the camera publishes nothing (vehicle process);
* ``garbage-frames`` — the camera publishes noise images (vehicle process);
* ``mavlink-loss`` — the vehicle drops that share (VALUE, default 0.3) of its MAVLink
  datagrams both ways (vehicle process);
* ``gust`` — a gust of VALUE m/s (default 3) from the west (vehicle process);
* ``stall`` — the onboard control loop stalls cooperatively (an ``await``; onboard service:
  the autopilot link's watchdog must act);
* ``stall-blocking`` — the onboard control loop blocks its event loop (as a C call or a
  blocking write would; the watchdog's own thread must act);
* ``loop-exception`` — the onboard control loop raises (a bug; the service must hold, then
  land; DURATION is ignored);
* ``stop`` — the onboard service is sent SIGTERM, as ``systemctl stop`` or a supervisor would
  (the harness; the service must hold, then land before it exits; DURATION is ignored).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

KINDS = ("link", "camera-blackout", "garbage-frames", "mavlink-loss", "gust", "stall", "stall-blocking",
         "loop-exception", "stop")
LOOP_FAULTS = ("stall", "stall-blocking", "loop-exception")  # injected by the onboard service
EMULATOR_FAULTS = ("mavlink-loss", "gust")  # injected by the emulated vehicle (not by PX4 SIH)
CAMERA_FAULTS = ("camera-blackout", "garbage-frames")  # injected into the camera's frames (VO flights)
_FLOWN = r"plan flown(.|\n)*landed"
# What the faulted drone's onboard log shows when the fault's configured action was taken (a
# regular expression); the faults a drone flies through must end in its plan flown and landed.
ACTIONS = {
    "link": _FLOWN, "mavlink-loss": _FLOWN, "gust": _FLOWN,
    "camera-blackout": r"estimator lost for [0-9.]+ s \(stale: frame \d+ ms old\): (hold|land)",
    "garbage-frames":  # the VO restarts from the autopilot's pose, and loses track again
        r"estimator lost for [0-9.]+ s \(((restarting after )?(invalid: .+|rejected by the gate|outside its contract))\): "
        r"(hold|land)",
    "stall": r"watchdog: deadline missed by \d+ ms: braking(.|\n)*the autopilot link's watchdog commanded",
    "stall-blocking":  # the event loop itself is held: the watchdog's thread acts during it
        r"blocking the event loop\)(.|\n)*watchdog: deadline missed by \d+ ms: braking(.|\n)*watchdog: \d+ periods "
        r"missed: hold(.|\n)*watchdog: \d+ periods missed: land(.|\n)*the autopilot link's watchdog commanded land",
    "loop-exception":
        r"fault: the control loop raises\n.*failure in flight \(RuntimeError: injected fault: the control loop "
        r"raised\): hold, then land\n(.|\n)*holding\n(.|\n)*landing\n(.|\n)*landed",
    "stop": r"stopped in flight \(SIGTERM or Ctrl-C\): hold, then land\n(.|\n)*holding\n(.|\n)*landing\n(.|\n)*landed",
}
_ITEM = re.compile(r"^(?P<drone>[A-Za-z_][A-Za-z0-9_]*):(?P<kind>[a-z-]+)@(?P<start>[0-9.]+)\+(?P<dur>[0-9.]+)"
                   r"(?::(?P<value>[0-9.]+))?$")


@dataclass(frozen=True)
class Fault:
    drone: str
    kind: str
    start_s: float
    duration_s: float
    value: float | None = None

    def active(self, t_since_t0: float) -> bool:
        return self.start_s <= t_since_t0 < self.start_s + self.duration_s


def parse_faults(spec: str | None, drones: list[str]) -> list[Fault]:
    """Parse a fault spec; errors name the item and what was expected."""
    faults: list[Fault] = []
    for item in filter(None, (s.strip() for s in (spec or "").split(","))):
        m = _ITEM.match(item)
        if not m:
            raise ValueError(f"fault {item!r}: expected DRONE:KIND@START+DURATION[:VALUE], e.g. d1:gust@2+1:3")
        if m["kind"] not in KINDS:
            raise ValueError(f"fault {item!r}: kind must be one of {', '.join(KINDS)}")
        if m["drone"] not in drones:
            raise ValueError(f"fault {item!r}: no drone {m['drone']!r} in the mission ({', '.join(drones)})")
        faults.append(Fault(m["drone"], m["kind"], float(m["start"]), float(m["dur"]),
                            None if m["value"] is None else float(m["value"])))
    return faults


def active_fault(faults, kind: str, now: float | None = None) -> float | None:
    """The value of an active fault of ``kind`` among a vehicle's ``faults`` ((kind, start UNIX s,
    end UNIX s, value), ...) at UNIX time ``now`` (default: now), else None."""
    import time

    now = time.time() if now is None else now
    for k, start, end, value in faults:
        if k == kind and start <= now < end:
            return value
    return None
