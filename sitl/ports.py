"""Free loopback ports for the processes a SITL run or a test starts (127.0.0.1 only)."""

from __future__ import annotations

import socket


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A port nobody holds on 127.0.0.1 right now (UDP by default; ``socket.SOCK_STREAM`` for TCP)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_tcp_endpoint() -> str:
    """A Zenoh endpoint ``tcp/127.0.0.1:PORT`` on a free port."""
    return f"tcp/127.0.0.1:{free_port(socket.SOCK_STREAM)}"
