"""Zenoh access control for a fleet: each drone may do on the wire only what its own role needs.

The ground station's session is the fleet's router; this is its ``access_control`` block.
Default: deny. Each drone authenticates as its own id — the username of its user/password
login, or the common name of its TLS client certificate (mutual TLS) — and is allowed, for
its own ``<fleet>/v/<id>/…`` keys only:

* to publish its ``state``, ``contract`` and ``health`` (put, delete);
* to subscribe to its ``plan`` and ``cmd``, and to query its ``plan`` (the late joiner's
  fetch) and the ground station's clock ``<fleet>/gcs/time``;
* to hold its liveliness token ``alive``, and to watch the ground station's
  (``<fleet>/gcs/alive``: liveliness subscriber and query);
* to receive (router egress) its ``plan`` and ``cmd``, the replies to its two queries and the
  ground station's liveliness token.

So one drone's account cannot read another's plans or commands, publish another's telemetry,
publish plans or commands at all, answer a plan or clock query (declare a queryable), or claim
the ground station's liveliness. Monitors (read-only users) may subscribe to the whole fleet
and receive its telemetry and liveliness, and do nothing else.

What our signing adds (wire.signing): even a message that gets past the network — a
misconfigured router, a peer-to-peer link around it — is not flown unless the ground
station's Ed25519 key signed it, for this fleet and vehicle, newer than the last one and
unexpired; and the ground station believes a drone's telemetry only when that drone's key
signed it. The ACL keeps accounts in their lanes; signatures decide.
"""

from __future__ import annotations

from typing import Iterable, Literal

from wire.keys import gcs_key, vehicle_key

TELEMETRY = ("state", "contract", "health")


def _rule(rule_id: str, flow: str, messages: list[str], keys: list[str]) -> dict:
    return {"id": rule_id, "permission": "allow", "flows": [flow], "messages": messages, "key_exprs": keys}


def _drone_rules(fleet: str, drone: str) -> list[dict]:
    def own(topic: str) -> str:
        return vehicle_key(fleet, drone, topic)

    gs_alive, clock = gcs_key(fleet, "alive"), gcs_key(fleet, "time")
    return [
        _rule(f"{drone}:telemetry", "ingress", ["put", "delete"], [own(t) for t in TELEMETRY]),
        _rule(f"{drone}:listen", "ingress", ["declare_subscriber"], [own("plan"), own("cmd")]),
        _rule(f"{drone}:ask", "ingress", ["query"], [own("plan"), clock]),
        _rule(f"{drone}:alive", "ingress", ["liveliness_token"], [own("alive")]),
        _rule(f"{drone}:watch", "ingress", ["declare_liveliness_subscriber", "liveliness_query"], [gs_alive]),
        _rule(f"{drone}:orders", "egress", ["put", "delete"], [own("plan"), own("cmd")]),
        _rule(f"{drone}:answers", "egress", ["reply"], [own("plan"), clock]),
        _rule(f"{drone}:ground-station", "egress", ["liveliness_token"], [gs_alive]),
    ]


def _monitor_rules(fleet: str) -> list[dict]:
    everything = [f"{fleet}/**"]
    telemetry = [vehicle_key(fleet, "*", t) for t in TELEMETRY]
    alive = [vehicle_key(fleet, "*", "alive"), gcs_key(fleet, "alive")]
    return [
        _rule("monitor:listen", "ingress", ["declare_subscriber", "declare_liveliness_subscriber",
                                            "liveliness_query"], everything),
        _rule("monitor:telemetry", "egress", ["put", "delete"], telemetry),
        _rule("monitor:alive", "egress", ["liveliness_token"], alive),
    ]


def fleet_acl(fleet: str, drones: Iterable[str], identity: Literal["user", "cert"] = "user",
              monitors: Iterable[str] = ()) -> dict:
    """The router's ``access_control`` block (see the module): one subject per drone, named by
    its id as ``identity`` — a username (user/password) or a certificate common name (mutual
    TLS) —, and ``monitors`` (usernames or common names likewise) read-only.

    Raises:
        ValueError: no drone, an unknown identity kind, or an id that is not a valid name.
    """
    drones, monitors = list(drones), list(monitors)
    if not drones:
        raise ValueError("name at least one drone")
    if identity not in ("user", "cert"):
        raise ValueError(f"identity must be user or cert, got {identity!r}")
    field = "usernames" if identity == "user" else "cert_common_names"
    rules, subjects, policies = [], [], []
    for d in drones:
        own = _drone_rules(fleet, d)
        rules += own
        subjects.append({"id": f"drone:{d}", field: [d]})
        policies.append({"rules": [r["id"] for r in own], "subjects": [f"drone:{d}"]})
    if monitors:
        watch = _monitor_rules(fleet)
        rules += watch
        subjects.append({"id": "monitors", field: monitors})
        policies.append({"rules": [r["id"] for r in watch], "subjects": ["monitors"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}
