"""Free loopback ports for the processes a SITL run or a test starts (127.0.0.1 only)."""

from __future__ import annotations

import fcntl
import random
import socket
import tempfile
from pathlib import Path
from typing import IO


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A port nobody holds on 127.0.0.1 right now (UDP by default; ``socket.SOCK_STREAM`` for TCP)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_tcp_endpoint() -> str:
    """A Zenoh endpoint ``tcp/127.0.0.1:PORT`` on a free port."""
    return f"tcp/127.0.0.1:{free_port(socket.SOCK_STREAM)}"


def claim_udp_block(n: int, low: int = 20000, high: int = 40000) -> tuple[int, list[IO]]:
    """A base port with ``n`` consecutive UDP ports above it that are free and claimed on this
    machine: each port's lock file (``$TMPDIR/logicflight-ports/PORT.lock``, an flock) is held
    until the caller closes the returned files, so that flights started side by side (a
    campaign) never take the same ports between choosing and binding them.

    Ports are taken from ``low`` to ``high - 1``.

    Raises:
        RuntimeError: no such block after 200 tries.
    """
    folder = Path(tempfile.gettempdir()) / "logicflight-ports"
    folder.mkdir(exist_ok=True)
    for _ in range(200):
        base = random.randrange(low, high - n + 1)
        locks: list[IO] = []
        try:
            for port in range(base, base + n):
                f = open(folder / f"{port}.lock", "w")
                locks.append(f)
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
                with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                    s.bind(("127.0.0.1", port))
            return base, locks
        except OSError:
            for f in locks:
                f.close()
    raise RuntimeError(f"no block of {n} free UDP ports in {low}..{high}")
