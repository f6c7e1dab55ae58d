"""Operator commands for SITL flights: what the ground station's operator types, and when.

Spec: comma-separated ``SECONDS:COMMAND``, seconds from t0, a command as typed on
``logicflight groundstation``'s standard input: ``hold ID|all``, ``land ID|all``,
``resume ID|all`` or ``replan``; e.g. ``2:hold d1,4:resume d1,5:replan``. The harness
writes each line to the ground station's stdin at its time (:class:`OperatorScript`).
"""

from __future__ import annotations

import re
import threading
import time
from typing import IO

_ITEM = re.compile(r"^(?P<at>[0-9]+(?:\.[0-9]*)?):(?P<line>(?:hold|land|resume) [A-Za-z0-9_]+|replan)$")


def parse_commands(spec: str | None, drones: list[str]) -> list[tuple[float, str]]:
    """(seconds from t0, stdin line) in time order; errors name the item and what was expected."""
    out = []
    for item in filter(None, (s.strip() for s in (spec or "").split(","))):
        m = _ITEM.match(item)
        if not m:
            raise ValueError(f"command {item!r}: expected SECONDS:COMMAND with COMMAND 'hold|land|resume ID|all' "
                             "or 'replan', e.g. 2:hold d1")
        target = m["line"].split()[1:]
        if target and target[0] not in drones + ["all"]:
            raise ValueError(f"command {item!r}: no drone {target[0]!r} in the mission ({', '.join(drones)})")
        out.append((float(m["at"]), m["line"]))
    return sorted(out)


class OperatorScript:
    """Writes each command to ``stdin`` at UNIX time t0 + its seconds, from its own thread;
    ends after the last one or at ``stop()``."""

    def __init__(self, stdin: IO[str], t0: float, commands: list[tuple[float, str]]) -> None:
        self._stdin, self._t0, self._commands = stdin, t0, commands
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="operator", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        for at, line in self._commands:
            if self._stop.wait(max(0.0, self._t0 + at - time.time())):
                return
            try:
                self._stdin.write(line + "\n")
                self._stdin.flush()
            except (OSError, ValueError):  # the ground station has gone
                return

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
