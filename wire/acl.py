"""Zenoh access control for a fleet: only the ground station may publish plans and commands.

What Zenoh's ACL does: the router (the ground station's session in router mode) drops, at
ingress, ``put``/``delete`` messages on ``<fleet>/v/*/plan``, ``<fleet>/v/*/cmd`` and
``<fleet>/gcs/**`` from the drones' authenticated users (user/password or TLS certificate
names); with ``credentials_file`` set, a peer that cannot authenticate cannot connect at all.

What our signing adds (wire.signing): even a message that gets past the network — a
misconfigured router, a peer-to-peer link around it, a compromised drone account — is not
flown unless the ground station's Ed25519 key signed it, for this fleet and vehicle, newer
than the last one and unexpired. The ACL keeps strangers off the wire; signatures decide.
"""

from __future__ import annotations

from wire.keys import gcs_key, vehicle_key


def fleet_acl(fleet: str, drone_users: list[str], drone_cert_names: list[str] | None = None) -> dict:
    """The ``access_control`` block for the fleet's router (default: allow everything else)."""
    if not drone_users and not drone_cert_names:
        raise ValueError("name at least one drone user or certificate common name")
    subject = {"id": "drones"}
    if drone_users:
        subject["usernames"] = list(drone_users)
    if drone_cert_names:
        subject["cert_common_names"] = list(drone_cert_names)
    return {
        "enabled": True,
        "default_permission": "allow",
        "rules": [{
            "id": "only_the_ground_station_commands",
            "permission": "deny",
            "flows": ["ingress"],
            "messages": ["put", "delete"],
            "key_exprs": [vehicle_key(fleet, "*", "plan"), vehicle_key(fleet, "*", "cmd"),
                          gcs_key(fleet, "**")],
        }],
        "subjects": [subject],
        "policies": [{"rules": ["only_the_ground_station_commands"], "subjects": ["drones"]}],
    }
