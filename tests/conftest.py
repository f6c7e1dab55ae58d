"""Shared test set-up.

Hypothesis profiles: the fast default for every run, ``long`` for a deep fuzzing session
(``HYPOTHESIS_PROFILE=long ./lf test tests/test_fuzz_inputs.py``).

The machine's real-time slot: a test marked ``realtime`` flies vehicles against the wall
clock (emulated or PX4 SITL vehicles, onboard services, MAVSDK links, whole SITL flights),
and its assertions (the tube kept, a hold within centimetres, a failsafe within its
deadline) hold only while its processes get the CPU they would have on their own hardware.
So it has the machine to itself among the test runs on it: while it runs (its fixtures'
set-up and tear-down included) it holds :data:`REALTIME_LOCK` exclusively, and every other
test holds it shared. Two copies of the suite on one machine (two checkouts' CI) run their
other tests side by side and their real-time tests one at a time. A real-time test waiting
for the slot holds :data:`TURNSTILE` meanwhile, so that other tests cannot starve it. The
locks are ``flock``s: the kernel releases them when the holder ends, however it ends.
"""

import contextlib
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
"""Exclusive for a running ``realtime`` test on this machine, shared for any other test."""
TURNSTILE = Path(tempfile.gettempdir()) / "logicflight-realtime.turnstile"
"""Passed by every test on its way to :data:`REALTIME_LOCK`; held by a real-time test until it has it."""


@contextlib.contextmanager
def machine_slot(exclusive: bool):
    """Hold :data:`REALTIME_LOCK` (exclusively for a real-time test) for the ``with`` block."""
    # read-only: a lock file another user created (0644) locks as well
    turnstile, lock = (os.open(path, os.O_RDONLY | os.O_CREAT, 0o644) for path in (TURNSTILE, REALTIME_LOCK))
    try:
        fcntl.flock(turnstile, fcntl.LOCK_EX)
        try:
            fcntl.flock(lock, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
        finally:
            fcntl.flock(turnstile, fcntl.LOCK_UN)
        yield
    finally:
        os.close(lock)
        os.close(turnstile)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """Every test in its slot (see the module): set-up, call and tear-down."""
    with machine_slot(exclusive=item.get_closest_marker("realtime") is not None):
        yield
