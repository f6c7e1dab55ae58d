"""Exact robustness against rtamt (a test oracle only) on 1000 random formulas × traces."""

import numpy as np
import pytest

from tests.groundstation.stl_random import random_formula, random_trace, spec_of, to_rtamt

rtamt = pytest.importorskip("rtamt")

N_FORMULAS = 1000
TRACES_PER_FORMULA = 3


def rtamt_robustness(formula_text: str, trace: np.ndarray) -> float:
    spec = rtamt.StlDiscreteTimeSpecification()
    spec.declare_var("a", "float")
    spec.declare_var("b", "float")
    spec.spec = formula_text
    spec.parse()
    t = list(range(trace.shape[0]))
    out = spec.evaluate({"time": t, "a": trace[:, 0].tolist(), "b": trace[:, 1].tolist()})
    return float(out[0][1])


def test_exact_robustness_equals_rtamt_on_random_formulas():
    rng = np.random.default_rng(20261214)
    until_count = nested_count = 0
    for i in range(N_FORMULAS):
        f = random_formula(rng, depth=int(rng.integers(1, 5)))
        spec = spec_of(f)
        text = to_rtamt(spec.formula)
        until_count += "until" in text
        nested_count += text.count("[") >= 2
        T = spec.horizon_steps + 2 + int(rng.integers(0, 4))  # rtamt fails on 1 sample
        traces = np.stack([random_trace(rng, T) for _ in range(TRACES_PER_FORMULA)])
        ours = np.atleast_1d(spec.robustness({"s": traces}))  # batched evaluation
        for trace, value in zip(traces, ours):
            expected = rtamt_robustness(text, trace)
            assert value == pytest.approx(expected, abs=1e-9), (i, str(f), text)
    assert until_count > 100 and nested_count > 100  # the sample really covers them
