"""Camera recordings of SITL flights, and replaying them into a new flight.

``logicflight sitl --record-camera`` writes, under ``OUT/camera/``, one EuRoC dataset per
drone (``<id>/mav0/...``: every frame the camera published, with the vehicle's true state and
the range to the ground, readable by ``logicflight profile``) and ``recording.json``: the
flight's t0 (UNIX s), the plan's horizon, its drones and mission. ``logicflight profile OUT``
profiles an estimator on each drone's frames over the span it flew (:func:`flown_datasets`:
contracts measured on the flights they are for). ``--camera replay:DIR`` (DIR: such a
``camera/`` folder, or the flight's OUT) plays each drone's frames into a new flight at the
same times relative to its t0: the estimator then sees the recorded images instead of new
renderings (the same input for every controller compared, or a real flight's logged frames
in this layout). The replay is only as good as the new flight's match of the recorded one:
its estimate follows the recorded flight's true path, so disturbances of its own (wind,
gusts) go uncorrected; record and replay calm. Where they part by more than the estimator
gate (0.5 m), the estimates are rejected and the estimator-loss failsafe acts.
"""

from __future__ import annotations

import json
from pathlib import Path

RECORDING_FILE = "recording.json"
RECORDING_FORMAT = "logicflight-camera-recording/1"


class RecordingError(ValueError):
    """A camera source or recording that cannot be used; the message names what is wrong."""


def parse_camera(spec: str) -> Path | None:
    """``render`` → None; ``replay:DIR`` → DIR (a recording's folder)."""
    if spec == "render":
        return None
    if spec.startswith("replay:") and spec[len("replay:"):]:
        return Path(spec[len("replay:"):])
    raise RecordingError(f"--camera {spec!r}: expected 'render' or 'replay:DIR' (a folder written by --record-camera)")


def write_recording_index(folder: str | Path, t0_unix_s: float, drones: list[str], mission: str,
                          horizon_s: float | None = None) -> Path:
    """``recording.json`` of a flight's camera recording under ``folder``; ``horizon_s``: the
    plan's length (s), so that :func:`flown_datasets` knows the span the estimator flew."""
    path = Path(folder) / RECORDING_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = {"format": RECORDING_FORMAT, "t0_unix_s": t0_unix_s, "drones": drones, "mission": mission}
    if horizon_s is not None:
        doc["horizon_s"] = float(horizon_s)
    path.write_text(json.dumps(doc, indent=2) + "\n")
    return path


def _recording_folder(folder: str | Path) -> Path:
    """``folder``, or its ``camera/`` where the index lies there (a flight's OUT)."""
    folder = Path(folder)
    if not (folder / RECORDING_FILE).is_file() and (folder / "camera" / RECORDING_FILE).is_file():
        return folder / "camera"
    return folder


def is_recording(folder: str | Path) -> bool:
    """Whether ``folder`` (or its ``camera/``) holds a recording's index."""
    return (_recording_folder(folder) / RECORDING_FILE).is_file()


def read_recording_index(folder: str | Path) -> tuple[Path, dict]:
    """The recording's folder (``folder`` or its ``camera/``) and its checked index.

    Raises:
        RecordingError: no recording.json, one that is not JSON or not a recording, or a t0
            that is not a number.
    """
    folder = _recording_folder(folder)
    index = folder / RECORDING_FILE
    try:
        doc = json.loads(index.read_text())
    except FileNotFoundError:
        raise RecordingError(f"{folder}: no {RECORDING_FILE} (record a flight with --record-camera)") from None
    except json.JSONDecodeError as exc:
        raise RecordingError(f"{index}: not JSON ({exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != RECORDING_FORMAT:
        raise RecordingError(f"{index}: format is {doc.get('format') if isinstance(doc, dict) else doc!r}, "
                             f"expected {RECORDING_FORMAT!r}")
    t0 = doc.get("t0_unix_s")
    if not isinstance(t0, (int, float)) or isinstance(t0, bool):
        raise RecordingError(f"{index}: t0_unix_s must be a number, got {t0!r}")
    return folder, doc


def flown_datasets(folder: str | Path):
    """Each recorded drone's frames over the span its estimator flew, the plan's [t0, t0 +
    horizon] (the onboard service starts the estimator at the autopilot's pose just before
    t0): the profiling input that is the flight itself (``logicflight profile OUT``). Datasets
    named ``<flight folder>/<drone>``.

    Raises:
        RecordingError: as :func:`read_recording_index`; an index without ``horizon_s`` (a
            recording of an older flight); a drone's dataset that does not read or has no
            frame in the span.
    """
    from profiling.datasets import open_dataset
    from profiling.datasets.base import DatasetError

    folder, doc = read_recording_index(folder)
    horizon = doc.get("horizon_s")
    if not isinstance(horizon, (int, float)) or isinstance(horizon, bool) or horizon <= 0:
        raise RecordingError(f"{folder / RECORDING_FILE}: no plan horizon_s (got {horizon!r}), so the span the "
                             "estimator flew is unknown: record the flight again")
    t0 = float(doc["t0_unix_s"])
    flight = folder.parent.name if folder.name == "camera" else folder.name
    out = []
    for d in doc.get("drones", []):
        try:
            out.append(open_dataset(folder / d).window(t0, t0 + float(horizon), name=f"{flight}/{d}"))
        except DatasetError as exc:
            raise RecordingError(f"recording of {d}: {exc}") from None
    if not out:
        raise RecordingError(f"{folder / RECORDING_FILE}: no drones recorded")
    return out


def replay_sources(folder: str | Path, drones: list[str], t0_unix_s: float) -> list[tuple[str, float]]:
    """Per drone (in order), its recorded dataset and the offset (s) that moves the recorded
    flight's t0 onto ``t0_unix_s``: the ``camera_replay`` of :class:`sitl.vehicle.fleet.Fleet`.

    Raises:
        RecordingError: as :func:`read_recording_index`, a drone that was not recorded, or a
            dataset that does not read.
    """
    from profiling.datasets import open_dataset
    from profiling.datasets.base import DatasetError

    folder, doc = read_recording_index(folder)
    t0 = doc["t0_unix_s"]
    missing = [d for d in drones if d not in doc.get("drones", [])]
    if missing:
        raise RecordingError(f"{folder / RECORDING_FILE}: drone(s) {', '.join(missing)} not in the recording "
                             f"(it has {', '.join(map(str, doc.get('drones', []))) or 'none'})")
    out = []
    for d in drones:
        try:
            open_dataset(folder / d)
        except DatasetError as exc:
            raise RecordingError(f"recording of {d}: {exc}") from None
        out.append((str(folder / d), float(t0_unix_s) - float(t0)))
    return out
