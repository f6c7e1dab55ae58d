"""Plan distribution over Zenoh: the ground station's :class:`PlanServer` publishes signed
plans (blocking congestion control, so they are never dropped silently) and answers
late joiners' queries with the current plan; a drone's :class:`PlanClient` takes its plan
from the subscription or by asking (at start and after every reconnection), lets it through
its :class:`~wire.signing.Gate` and keeps the latest. Zenoh callbacks only verify and hand
over; ``on_plan`` must not block.
"""

from __future__ import annotations

import threading
from typing import Callable

import zenoh
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from wire.keys import vehicle_key, vehicle_of
from wire.messages import Plan
from wire.signing import Gate, sign


class PlanServer:
    """Ground-station side for one fleet."""

    def __init__(self, session: zenoh.Session, fleet: str, key: Ed25519PrivateKey):
        self.session, self.fleet, self.key = session, fleet, key
        self._current: dict[str, bytes] = {}
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._lock = threading.Lock()
        self._queryable = session.declare_queryable(vehicle_key(fleet, "*", "plan"), self._on_query)

    def publish(self, plan: Plan) -> None:
        """Sign, remember as current (for late joiners) and publish a vehicle's plan."""
        if plan.fleet != self.fleet:
            raise ValueError(f"plan for fleet {plan.fleet!r} given to the server of {self.fleet!r}")
        signed = sign(plan, self.key)
        with self._lock:
            self._current[plan.vehicle] = signed
            pub = self._publishers.get(plan.vehicle)
            if pub is None:
                pub = self.session.declare_publisher(
                    vehicle_key(self.fleet, plan.vehicle, "plan"),
                    congestion_control=zenoh.CongestionControl.BLOCK, express=True)
                self._publishers[plan.vehicle] = pub
        pub.put(signed)

    def _on_query(self, query: zenoh.Query) -> None:
        vehicle = vehicle_of(query.key_expr)
        with self._lock:
            signed = self._current.get(vehicle) if vehicle else None
        if signed is not None:
            query.reply(vehicle_key(self.fleet, vehicle, "plan"), signed)

    def close(self) -> None:
        self._queryable.undeclare()
        for pub in self._publishers.values():
            pub.undeclare()


class PlanClient:
    """Drone side: the latest verified plan for this drone."""

    def __init__(self, session: zenoh.Session, gate: Gate,
                 on_plan: Callable[[Plan], None] | None = None):
        self.session, self.gate, self.on_plan = session, gate, on_plan
        self.key = vehicle_key(gate.fleet, gate.vehicle, "plan")
        self.latest: Plan | None = None
        self.lock = threading.Lock()  # guards the gate (shared with command handling)
        self._subscriber = session.declare_subscriber(self.key, lambda s: self._take(s.payload.to_bytes()))

    def _take(self, data: bytes) -> None:
        with self.lock:
            plan = self.gate.accept_plan(data)
            if plan is not None:
                self.latest = plan
        if plan is not None and self.on_plan is not None:
            self.on_plan(plan)

    def request(self, timeout_s: float = 2.0) -> Plan | None:
        """Ask the ground station for the current plan (at start, after a reconnection)."""
        for reply in self.session.get(self.key, timeout=timeout_s):
            if reply.ok is not None:
                self._take(reply.ok.payload.to_bytes())
        return self.latest

    def close(self) -> None:
        self._subscriber.undeclare()
