"""Wire formats shared by the ground station and the drones.

- :mod:`wire.messages`: typed, versioned Plan, State, Contract, Health and Command messages,
  their msgpack encoding, and a decoder that validates everything and never raises.
- :mod:`wire.signing`: Ed25519 keys, signing, and the Gate a drone lets Plans and Commands
  through (signed by the ground station, addressed to it, not replayed, not expired).

Zenoh key layout, session configuration and publishing are still to come (DESIGN.md).
"""
