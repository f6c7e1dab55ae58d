"""One status line for a long operation (planning, a SITL flight): rewritten in place on a
terminal, at most every :data:`TERMINAL_EVERY_S`; elsewhere (a pipe, a file) a plain line
every :data:`PLAIN_EVERY_S`, so that logs stay short and line-based."""

from __future__ import annotations

import shutil
import sys
import time
from typing import Callable, TextIO

PLAIN_EVERY_S = 5.0
TERMINAL_EVERY_S = 0.5


def status_writer(stream: TextIO | None = None) -> Callable[[str], None]:
    """A callable that shows status lines on ``stream`` (default stdout): in place on a
    terminal, at most every :data:`TERMINAL_EVERY_S`; elsewhere one line every
    :data:`PLAIN_EVERY_S`. Call it with "" to end the line (before other output, and when the
    operation is over)."""
    stream = stream or sys.stdout
    terminal = stream.isatty()
    every = TERMINAL_EVERY_S if terminal else PLAIN_EVERY_S
    last = [-float("inf"), False]  # when the last line was shown, whether one is open on the terminal

    def show(line: str) -> None:
        if not line:
            if last[1]:
                stream.write("\n")
                stream.flush()
                last[1] = False
            return
        if time.monotonic() - last[0] < every:
            return
        last[0] = time.monotonic()
        if terminal:
            stream.write("\r\x1b[K" + line[:max(20, shutil.get_terminal_size().columns - 1)])
            last[1] = True
        else:
            stream.write(line + "\n")
        stream.flush()

    return show
