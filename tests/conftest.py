"""Hypothesis profiles: the fast default for every run, ``long`` for a deep fuzzing session
(``HYPOTHESIS_PROFILE=long ./lf test tests/test_fuzz_inputs.py``)."""

import os

from hypothesis import HealthCheck, settings

settings.register_profile("default", max_examples=100, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("long", max_examples=10_000, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))
