"""The Zenoh key layout (no '@' in our keys; fleet and vehicle ids are names)::

    <fleet>/v/<id>/plan       signed Plan, ground station -> drone (also answered by query)
    <fleet>/v/<id>/cmd        signed Command, ground station -> drone
    <fleet>/v/<id>/state      State, drone -> all
    <fleet>/v/<id>/contract   Contract, drone -> all
    <fleet>/v/<id>/health     Health, drone -> all
    <fleet>/v/<id>/alive      liveliness token of the drone's onboard service
    <fleet>/v/<id>/camera     CameraFrame, the camera (driver or simulator) -> the onboard service
    <fleet>/v/<id>/lidar      LidarScan, the LiDAR (driver or simulator) -> the onboard service
    <fleet>/gcs/<topic>       the ground station's own topics
"""

from __future__ import annotations

from wire.messages import NAME

VEHICLE_TOPICS = ("plan", "cmd", "state", "contract", "health", "alive", "camera", "lidar")


def checked_name(kind: str, name: str) -> str:
    """``name`` if it is a valid fleet, vehicle or topic name (ValueError naming ``kind`` otherwise)."""
    if not isinstance(name, str) or not NAME.match(name):
        raise ValueError(f"{kind} {name!r} must be letters, digits and '_' (at most 64)")
    return name


def vehicle_key(fleet: str, vehicle: str, topic: str) -> str:
    """``<fleet>/v/<vehicle>/<topic>``; ``vehicle`` may be ``*`` for every vehicle."""
    if topic not in VEHICLE_TOPICS:
        raise ValueError(f"topic must be one of {VEHICLE_TOPICS}, got {topic!r}")
    v = vehicle if vehicle == "*" else checked_name("vehicle id", vehicle)
    return f"{checked_name('fleet id', fleet)}/v/{v}/{topic}"


def gcs_key(fleet: str, topic: str) -> str:
    """``<fleet>/gcs/<topic>``; ``topic`` may be ``**`` for all of them."""
    t = topic if topic == "**" else checked_name("topic", topic)
    return f"{checked_name('fleet id', fleet)}/gcs/{t}"


def vehicle_of(key: str) -> str | None:
    """The vehicle id in a ``<fleet>/v/<id>/<topic>`` key, else None."""
    parts = str(key).split("/")
    return parts[2] if len(parts) == 4 and parts[1] == "v" else None
