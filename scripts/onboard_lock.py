"""Write ``requirements/onboard.lock``: the pins of ``requirements/runtime.lock`` that the
onboard service and the camera publisher need on a companion computer (no planner, no
plotting, no SITL, no tests).

    .venv/bin/python scripts/onboard_lock.py [--check]

What they need is measured, not listed by hand: a fresh interpreter imports every module of
``onboard`` and ``wire``, the camera publisher (``sitl.sensors.stream``), the command line,
and the libraries the service imports only in flight (MAVSDK, kiss-icp); the distributions
those modules come from, with everything they require, are the onboard install. ``--check``
exits 1 (and says what differs) when the file is not what this would write.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RUNTIME_LOCK = ROOT / "requirements" / "runtime.lock"
ONBOARD_LOCK = ROOT / "requirements" / "onboard.lock"
PACKAGES = ("onboard", "wire")
MODULES = ("sitl.sensors.stream", "logicflight.cli", "mavsdk", "kiss_icp")
HEADER = ("# Pinned dependencies of an onboard-only install (the onboard service and the camera\n"
          "# publisher on a companion computer): a subset of runtime.lock.\n"
          "# Regenerate: .venv/bin/python scripts/onboard_lock.py\n")

_PROBE = f"""
import importlib, importlib.metadata as md, json, pkgutil, sys
for name in {PACKAGES!r}:
    package = importlib.import_module(name)
    for m in pkgutil.walk_packages(package.__path__, name + "."):
        importlib.import_module(m.name)
for name in {MODULES!r}:
    importlib.import_module(name)
dist_of = md.packages_distributions()
print(json.dumps(sorted({{d for m in list(sys.modules) for d in dist_of.get(m.split(".")[0], [])}})))
"""


def normalise(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def imported_distributions(python: str = sys.executable) -> list[str]:
    """The distributions whose modules a fresh interpreter loads for the onboard install."""
    out = subprocess.run([python, "-c", _PROBE], capture_output=True, text=True, cwd=ROOT, check=True)
    return json.loads(out.stdout)


def with_requirements(names: list[str]) -> set[str]:
    """``names`` and everything they require (installed metadata, no extras), normalised."""
    import importlib.metadata as md

    from packaging.requirements import Requirement

    seen, todo = set(), [normalise(n) for n in names]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        try:
            requires = md.requires(name) or []
        except md.PackageNotFoundError:
            continue
        for text in requires:
            req = Requirement(text)
            if req.marker is None or req.marker.evaluate({"extra": ""}):
                todo.append(normalise(req.name))
    return seen


def onboard_lock_text() -> str:
    pins = {normalise(line.split("==")[0]): line.strip() for line in RUNTIME_LOCK.read_text().splitlines()
            if "==" in line and not line.startswith("#")}
    needed = with_requirements([d for d in imported_distributions() if normalise(d) != "logicflight"])
    return HEADER + "".join(pins[n] + "\n" for n in sorted(needed, key=str.lower) if n in pins)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--check", action="store_true", help="compare with the file instead of writing it")
    args = ap.parse_args()
    text = onboard_lock_text()
    if args.check:
        have = ONBOARD_LOCK.read_text() if ONBOARD_LOCK.exists() else ""
        if have != text:
            old, new = set(have.splitlines()), set(text.splitlines())
            print(f"{ONBOARD_LOCK.relative_to(ROOT)} is out of date: missing {sorted(new - old)}, "
                  f"extra {sorted(old - new)} (run scripts/onboard_lock.py)")
            return 1
        print(f"{ONBOARD_LOCK.relative_to(ROOT)} is up to date ({len(text.splitlines()) - 3} pins)")
        return 0
    ONBOARD_LOCK.write_text(text)
    print(f"wrote {ONBOARD_LOCK.relative_to(ROOT)} ({len(text.splitlines()) - 3} pins)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
