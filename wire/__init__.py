"""Wire formats shared by the ground station and the drones: message schemas, Zenoh key
layout, session configuration and plan signing (to come; see DESIGN.md)."""
