"""Software-in-the-loop harness: the rendered downward camera and recorder (``sensors``), a
closed-loop simulation of the controller and its reference shapes; the emulated PX4 vehicle,
fault injection and flight scoring are still to come (see DESIGN.md)."""
