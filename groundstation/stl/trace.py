"""Logged traces: CSV files with a ``t`` column (s) and ``<signal>.<component>`` columns.

The layout is the one the planner (``--csv``) and the SITL harness write, e.g.
``t,d1.x,d1.y,d1.z,d1.vx,...``. Samples must be uniformly spaced.
"""

from __future__ import annotations

import csv
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np


class TraceError(ValueError):
    """A trace file that cannot be used: names the file and what is wrong."""


@dataclass(frozen=True)
class Trace:
    """Signals sampled every ``period`` seconds from ``t0``.

    Attributes:
        signals: signal name -> (T, n) array, columns in ``components[name]`` order.
        components: signal name -> component names.
        period: sample period, s.
        t0: time of the first sample, s.
    """

    signals: dict[str, np.ndarray]
    components: dict[str, tuple[str, ...]]
    period: float
    t0: float


MAX_TRACE_BYTES = 512_000_000  # a trace file larger than this is refused before it is read


def read_csv(path: str | Path) -> Trace:
    """Read a trace CSV; raises TraceError naming the file, row and column on bad input."""
    path = Path(path)
    try:
        if path.stat().st_size > MAX_TRACE_BYTES:
            raise TraceError(f"{path}: larger than {MAX_TRACE_BYTES} bytes "
                             "(groundstation.stl.trace.MAX_TRACE_BYTES)")
        with path.open(newline="") as fh:
            rows = list(csv.reader(fh))
    except OSError as e:
        raise TraceError(f"{path}: cannot read ({e.strerror})") from None
    except UnicodeDecodeError:
        raise TraceError(f"{path}: not a text file (UTF-8)") from None
    except csv.Error as e:  # a field beyond csv's limit, a NUL byte, ...
        raise TraceError(f"{path}: not a CSV file ({e})") from None
    if not rows:
        raise TraceError(f"{path}: empty file, expected a header line with a 't' column")
    header = [h.strip() for h in rows[0]]
    if "t" not in header:
        raise TraceError(f"{path}: header has no 't' column (found {', '.join(header)[:200]})")
    duplicated = sorted(h for h, n in Counter(header).items() if n > 1)
    if duplicated:
        raise TraceError(f"{path}: duplicate column(s) {', '.join(duplicated)[:200]} in the header")
    columns: dict[str, list[tuple[str, int]]] = {}
    for j, name in enumerate(header):
        if name == "t":
            continue
        signal, dot, component = name.partition(".")
        if not dot or not signal or not component:
            raise TraceError(f"{path}: column {j + 1} '{name[:60]}' is not of the form signal.component")
        columns.setdefault(signal, []).append((component, j))
    if not columns:
        raise TraceError(f"{path}: no signal columns besides 't'")
    for i, row in enumerate(rows[1:], start=2):
        if row and len(row) != len(header):
            raise TraceError(f"{path}: line {i} has {len(row)} values, the header {len(header)}")
    try:
        data = np.array([[float(v) for v in row] for row in rows[1:] if row], dtype=float)
    except ValueError:
        for i, row in enumerate(rows[1:], start=2):
            for j, v in enumerate(row):
                try:
                    float(v)
                except ValueError:
                    raise TraceError(
                        f"{path}: line {i}, column {j + 1} ('{header[j] if j < len(header) else '?'}'): "
                        f"{v!r} is not a number"
                    ) from None
        raise
    if data.ndim != 2 or data.shape[1] != len(header):
        raise TraceError(f"{path}: every line must have {len(header)} values")
    if data.shape[0] < 1:
        raise TraceError(f"{path}: no samples")
    if not np.all(np.isfinite(data)):
        i, j = np.argwhere(~np.isfinite(data))[0]
        raise TraceError(f"{path}: line {i + 2}, column '{header[j]}' is NaN or infinite")
    t = data[:, header.index("t")]
    period = float(np.median(np.diff(t))) if t.size > 1 else 1.0
    if t.size > 1 and (period <= 0 or np.max(np.abs(np.diff(t) - period)) > 1e-6 * max(1, period) + 1e-9):
        raise TraceError(f"{path}: samples of 't' are not uniformly spaced (median step {period:g} s)")
    signals = {s: data[:, [j for _, j in cols]] for s, cols in columns.items()}
    components = {s: tuple(c for c, _ in cols) for s, cols in columns.items()}
    return Trace(signals, components, period, float(t[0]))


def write_csv(path: str | Path, t: np.ndarray, signals: dict[str, np.ndarray],
              components: dict[str, tuple[str, ...]]) -> None:
    """Write signals (T, n) sampled at times t (T,) in the layout :func:`read_csv` reads."""
    header = ["t"] + [f"{s}.{c}" for s in signals for c in components[s]]
    table = np.column_stack([t] + [signals[s] for s in signals])
    with Path(path).open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows([[f"{v:.9g}" for v in row] for row in table])
