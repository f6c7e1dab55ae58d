"""Shared test set-up.

Hypothesis profiles: the fast default for every run, ``long`` for a deep fuzzing session
(``HYPOTHESIS_PROFILE=long ./lf test tests/test_fuzz_inputs.py``).

The machine's real-time slot: a test marked ``realtime`` flies vehicles against the wall
clock (emulated or PX4 SITL vehicles, onboard services, MAVSDK links, whole SITL flights),
and its assertions (the tube kept, a failsafe within its deadline) hold only while its
processes get the CPU they need. Such a test holds an exclusive lock on
:data:`REALTIME_LOCK` while it runs, so that two copies of the suite on one machine (or
two checkouts' CI) never fly at the same time; everything else runs beside them. The lock
is an ``flock``: the kernel releases it when the holder ends, however it ends.
"""

import fcntl
import os
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile("default", max_examples=100, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("long", max_examples=10_000, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))

REALTIME_LOCK = Path(tempfile.gettempdir()) / "logicflight-realtime.lock"
"""Held by every running ``realtime`` test on this machine, whichever checkout it is in."""


@pytest.fixture(autouse=True)
def _realtime_slot(request):
    """Hold the machine's real-time slot for the length of a ``realtime`` test (see the module)."""
    if request.node.get_closest_marker("realtime") is None:
        yield
        return
    with open(REALTIME_LOCK, "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        yield
