"""Both ends of the fleet link over Zenoh.

:class:`GroundLink` (ground station): signed plans and commands out; State, Contract and
Health in (latest per vehicle), liveliness of every drone, and which drones have not
confirmed the plan version they were sent; it answers the drones' clock queries
(:mod:`wire.clock`). :class:`VehicleLink` (drone): plan and commands
in through its :class:`~wire.signing.Gate`; State, Contract and Health out; its liveliness
token; and a fresh request for the plan whenever the ground station (re)appears, so a
drone that reconnects resumes with the current plan.

Zenoh callbacks only decode, verify and store; anything slow (a query) runs on the link's
own worker thread, and user callbacks (``on_plan``, ``on_command``) must not block.
"""

from __future__ import annotations

import queue
import threading
import time
from collections import Counter
from typing import Callable

import zenoh
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

from wire.clock import ClockOffset, ClockServer, measure_clock_offset
from wire.keys import gcs_key, vehicle_key, vehicle_of
from wire.messages import Command, Contract, Health, Message, Plan, State, decode, encode
from wire.plans import PlanClient, PlanServer
from wire.signing import Gate, TelemetryGate, sign

TELEMETRY = {"state": State, "contract": Contract, "health": Health}


class GroundLink:
    """Ground-station side of one fleet; with ``key=None`` a read-only monitor (no plans,
    no commands, no ground-station liveliness token)."""

    def __init__(self, session: zenoh.Session, fleet: str, key: Ed25519PrivateKey | None,
                 drone_keys: dict[str, Ed25519PublicKey] | None = None):
        """``drone_keys`` (drone id → its public key): take only telemetry signed by the drone
        it names (:class:`~wire.signing.TelemetryGate`), and table only those drones; None:
        unsigned telemetry, from anyone (not authenticated)."""
        self.session, self.fleet, self.key = session, fleet, key
        self.telemetry_gate = TelemetryGate(fleet, drone_keys) if drone_keys is not None else None
        self.unknown_alive: set[str] = set()  # liveliness of drones it has no key for
        self.plans = PlanServer(session, fleet, key) if key is not None else None
        self.clock = ClockServer(session, fleet, key) if key is not None else None
        self.latest: dict[tuple[str, str], Message] = {}  # (vehicle, topic) -> message
        self.alive: set[str] = set()
        self.rejected: Counter[str] = Counter()
        self.sent_versions: dict[str, int] = {}
        self._lock = threading.Lock()
        self._command_id = time.time_ns() // 1000  # increases across restarts too
        self._command_pubs: dict[str, zenoh.Publisher] = {}
        self._subscribers = [
            session.declare_subscriber(vehicle_key(fleet, "*", topic),
                                       lambda s, topic=topic: self._on_telemetry(topic, s))
            for topic in TELEMETRY
        ]
        self._alive_sub = session.liveliness().declare_subscriber(
            vehicle_key(fleet, "*", "alive"), self._on_alive, history=True)
        self._token = (session.liveliness().declare_token(gcs_key(fleet, "alive"))
                       if key is not None else None)

    def _on_telemetry(self, topic: str, sample: zenoh.Sample) -> None:
        data, vehicle = sample.payload.to_bytes(), vehicle_of(sample.key_expr)
        with self._lock:
            if self.telemetry_gate is not None:
                message = self.telemetry_gate.accept(data, TELEMETRY[topic], vehicle)
                if message is not None:
                    self.latest[(message.vehicle, topic)] = message
                return
            message, reason = decode(data, TELEMETRY[topic])
            if message is None:
                self.rejected[reason.split(":")[0]] += 1
            elif message.fleet != self.fleet or message.vehicle != vehicle:
                self.rejected["misaddressed"] += 1
            else:
                self.latest[(message.vehicle, topic)] = message

    @property
    def unknown_drones(self) -> int:
        """Drones heard of (telemetry or liveliness) that it has no key for: counted, not tabled."""
        if self.telemetry_gate is None:
            return 0
        return len(set(self.telemetry_gate.unknown) | self.unknown_alive)

    def _on_alive(self, sample: zenoh.Sample) -> None:
        vehicle = vehicle_of(sample.key_expr)
        with self._lock:
            if vehicle and self.telemetry_gate is not None and vehicle not in self.telemetry_gate.vehicles:
                if len(self.unknown_alive) < 100_000:
                    self.unknown_alive.add(vehicle)
            elif vehicle and sample.kind == zenoh.SampleKind.PUT:
                self.alive.add(vehicle)
            elif vehicle:
                self.alive.discard(vehicle)

    def _need_key(self) -> None:
        if self.key is None:
            raise PermissionError("a read-only monitor sends no plans or commands")

    def publish_plan(self, plan: Plan) -> None:
        self._need_key()
        self.plans.publish(plan)
        with self._lock:
            self.sent_versions[plan.vehicle] = plan.version

    def command(self, vehicle: str, kind: str, ttl_s: float = 5.0) -> Command:
        """Sign and send a command (hold, land, resume, replan) to one vehicle."""
        self._need_key()
        with self._lock:
            self._command_id += 1
            cmd = Command(fleet=self.fleet, vehicle=vehicle, command_id=self._command_id, kind=kind,
                          t=time.time(), expires=time.time() + ttl_s)
            pub = self._command_pubs.get(vehicle)
            if pub is None:
                pub = self.session.declare_publisher(vehicle_key(self.fleet, vehicle, "cmd"),
                                                     congestion_control=zenoh.CongestionControl.BLOCK,
                                                     express=True)
                self._command_pubs[vehicle] = pub
        pub.put(sign(cmd, self.key))
        return cmd

    def confirmed_version(self, vehicle: str) -> int:
        """The plan version the vehicle last reported flying (0: none)."""
        with self._lock:
            reports = [self.latest.get((vehicle, t)) for t in ("state", "health")]
        return max((m.plan_version for m in reports if m is not None), default=0)

    def unconfirmed(self) -> list[str]:
        """Vehicles that were sent a plan but have not reported flying it."""
        return sorted(v for v, n in self.sent_versions.items() if self.confirmed_version(v) < n)

    def close(self) -> None:
        for s in self._subscribers:
            s.undeclare()
        self._alive_sub.undeclare()
        if self._token is not None:
            self._token.undeclare()
        for p in self._command_pubs.values():
            p.undeclare()
        if self.plans is not None:
            self.plans.close()
        if self.clock is not None:
            self.clock.close()


class VehicleLink:
    """Drone side: one vehicle of one fleet."""

    def __init__(self, session: zenoh.Session, gate: Gate,
                 on_plan: Callable[[Plan], None] | None = None,
                 on_command: Callable[[Command], None] | None = None,
                 signing_key: Ed25519PrivateKey | None = None):
        """``signing_key``: the drone's own key; its telemetry is signed with it (the ground
        station then believes it only from this drone); None: unsigned."""
        self.session, self.gate, self.on_command = session, gate, on_command
        self.signing_key = signing_key
        self.fleet, self.vehicle = gate.fleet, gate.vehicle
        self.plans = PlanClient(session, gate, on_plan)
        self.ground_station_alive = False
        self._lock = threading.Lock()
        self._work: queue.Queue = queue.Queue()
        self._worker = threading.Thread(target=self._run, name=f"link-{self.vehicle}", daemon=True)
        self._worker.start()
        self._cmd_sub = session.declare_subscriber(vehicle_key(self.fleet, self.vehicle, "cmd"),
                                                   self._on_command)
        self._pubs = {topic: session.declare_publisher(vehicle_key(self.fleet, self.vehicle, topic),
                                                       express=True) for topic in TELEMETRY}
        self._token = session.liveliness().declare_token(vehicle_key(self.fleet, self.vehicle, "alive"))
        self._gs_sub = session.liveliness().declare_subscriber(gcs_key(self.fleet, "alive"),
                                                               self._on_ground_station, history=True)
        self._work.put("request")  # ask for the current plan at start

    def _run(self) -> None:
        while True:
            job = self._work.get()
            if job is None:
                return
            try:
                self.plans.request()
            except Exception:  # a session closing under the query: nothing to recover
                pass

    def _on_ground_station(self, sample: zenoh.Sample) -> None:
        up = sample.kind == zenoh.SampleKind.PUT
        self.ground_station_alive = up
        if up:
            self._work.put("request")  # (re)connected: fetch the current plan

    def _on_command(self, sample: zenoh.Sample) -> None:
        with self.plans.lock:
            cmd = self.gate.accept_command(sample.payload.to_bytes())
        if cmd is not None and self.on_command is not None:
            self.on_command(cmd)

    def clock_offset(self, samples: int = 5, timeout_s: float = 1.0) -> ClockOffset:
        """The ground station's clock minus this drone's (signed answers only); ClockUnmeasured
        if it does not answer. Blocks for up to ``samples`` × ``timeout_s``."""
        return measure_clock_offset(self.session, self.fleet, self.gate.trusted, samples, timeout_s)

    def publish(self, message: State | Contract | Health) -> None:
        """Send telemetry (never blocks the control loop: Zenoh drops under congestion)."""
        topic = {State: "state", Contract: "contract", Health: "health"}[type(message)]
        self._pubs[topic].put(encode(message) if self.signing_key is None else sign(message, self.signing_key))

    def close(self) -> None:
        self._work.put(None)
        self._worker.join(timeout=5)
        self._gs_sub.undeclare()
        self._token.undeclare()
        self._cmd_sub.undeclare()
        for p in self._pubs.values():
            p.undeclare()
        self.plans.close()
