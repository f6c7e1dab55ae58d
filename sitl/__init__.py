"""Software-in-the-loop harness: emulated PX4 vehicles over MAVLink, camera and LiDAR
sources, fault injection and flight scoring (to come; see DESIGN.md)."""
