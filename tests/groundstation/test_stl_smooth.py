"""Smooth robustness: Theorem 3.1's bound and the one-sided bounds hold on random traces."""

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from groundstation.stl import Ball, Box, Spec, smooth_robustness
from groundstation.stl.sets import FACE_SHARPNESS
from tests.groundstation.stl_random import random_formula, random_trace, spec_of


def smooth_value_of(spec: Spec, trace: np.ndarray, k: float, lifted: bool = False):
    S = ca.SX.sym("S", trace.shape[0], 2)
    value = smooth_robustness(spec, {"s": S})
    aux, exprs = [], []

    def lift(expr):
        aux.append(ca.SX.sym(f"y{len(aux)}"))
        exprs.append(expr)
        return aux[-1]

    expr = value.build(k, lift=lift if lifted else None, group=3)
    if lifted:  # substitute each auxiliary variable by its definition, the last made first
        for y, e in reversed(list(zip(aux, exprs))):
            expr = ca.substitute(expr, y, e)
    return float(ca.Function("f", [S], [expr])(trace)), value.bounds(k)


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), k=st.floats(1.0, 200.0))
def test_smooth_robustness_within_bounds(seed, k):
    rng = np.random.default_rng(seed)
    spec = spec_of(random_formula(rng, depth=int(rng.integers(1, 5))))
    trace = random_trace(rng, spec.horizon_steps + 1 + int(rng.integers(0, 3)))
    rho = spec.robustness({"s": trace})
    rho_smooth, (lo, hi, delta) = smooth_value_of(spec, trace, k)
    assert np.isfinite(rho_smooth)
    assert -lo - 1e-9 <= rho_smooth - rho <= hi + 1e-9
    assert abs(rho_smooth - rho) <= delta + 1e-9
    assert max(lo, hi) <= delta + 1e-12


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_lifted_build_has_the_same_value(seed):
    rng = np.random.default_rng(seed)
    spec = spec_of(random_formula(rng, depth=3))
    trace = random_trace(rng, spec.horizon_steps + 1)
    flat, _ = smooth_value_of(spec, trace, 50.0)
    lifted, _ = smooth_value_of(spec, trace, 50.0, lifted=True)
    assert lifted == np.float64(flat) or abs(lifted - flat) < 1e-9


def test_lifting_happens_and_keeps_the_value():
    """A 21-sample window with groups of 3 must be lifted (so the test above is not vacuous)."""
    spec = Spec.build("F[0,20] (s.a >= 0)", signals={"s": ("a", "b")})
    S = ca.SX.sym("S", 21, 2)
    value = smooth_robustness(spec, {"s": S})
    made = []  # (auxiliary symbol, its defining expression)

    def lift(expr):
        made.append((ca.SX.sym(f"y{len(made)}"), expr))
        return made[-1][0]

    expr = value.build(20.0, lift=lift, group=3)
    assert len(made) >= 7
    flat = ca.Function("f", [S], [value.build(20.0)])
    trace = np.random.default_rng(0).normal(size=(21, 2))
    for y, e in reversed(made):
        expr = ca.substitute(expr, y, e)
    assert float(ca.Function("g", [S], [expr])(trace)) == pytest.approx(float(flat(trace)), abs=1e-12)


def test_log_sum_exp_never_overflows():
    spec = Spec.build("F[0,3] (s.a >= 0) & G[0,3] (s.b <= 0)", signals={"s": ("a", "b")})
    trace = np.array([[1e3, -1e3], [2e3, 5e2], [-1e3, 0.0], [0.0, 1e3]])
    value, _ = smooth_value_of(spec, trace, 100.0)
    assert np.isfinite(value)


def test_ball_and_distance_atoms_smooth_within_bounds():
    spec = Spec.build(
        "G[0,4] !(p in Ball) & F[0,4] dist(p, q) <= 1 & G[0,4] dist(p, q) >= 0.1",
        signals={"p": ("x", "y"), "q": ("x", "y")}, sets={"Ball": Ball([0, 0], 0.5)},
    )
    rng = np.random.default_rng(3)
    P, Q = ca.SX.sym("P", 5, 2), ca.SX.sym("Q", 5, 2)
    value = smooth_robustness(spec, {"p": P, "q": Q})
    f = ca.Function("f", [P, Q], [value.build(30.0)])
    lo, hi, delta = value.bounds(30.0)
    for _ in range(200):
        p, q = rng.uniform(-2, 2, (5, 2)), rng.uniform(-2, 2, (5, 2))
        diff = float(f(p, q)) - spec.robustness({"p": p, "q": q})
        assert -lo - 1e-12 <= diff <= hi + 1e-12 and abs(diff) <= delta


def test_box_bound_value():
    """One box atom: a smooth min of 4 faces under-estimates by at most ln(4)/k_faces."""
    spec = Spec.build("x in A", signals={"x": ("x", "y")}, sets={"A": Box([0, 0], [1, 1])})
    X = ca.SX.sym("X", 1, 2)
    lo, hi, delta = smooth_robustness(spec, {"x": X}).bounds(10.0)
    assert (lo, hi) == (np.log(4) / (10 * FACE_SHARPNESS), 0.0) and delta == lo
