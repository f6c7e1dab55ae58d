"""The linear lower bound of the exact robustness (groundstation.stl.minorant)."""

import numpy as np
import pytest

from groundstation.stl import Ball, Box, Spec
from groundstation.stl.minorant import minorant
from tests.groundstation.stl_random import random_formula, random_trace, spec_of


def _soft_value(bound, trace) -> float:
    """The soft bound's value at a trace: the auxiliaries solved bottom-up (mixes only point to
    auxiliaries made after their target, so a fixed point is reached in a few sweeps)."""
    y = np.full(bound.n_aux, np.inf)
    s = np.inf
    rows = [(g.target, g.value(trace)) for g in bound.rows]
    target, sources, weights = bound.mixes
    for _ in range(50):
        y_new = np.full(bound.n_aux, np.inf)
        s_new = np.inf
        for tg, v in rows:
            np.minimum.at(y_new, tg[tg >= 0], v[tg >= 0])
            s_new = min(s_new, v[tg < 0].min(initial=np.inf))
        mixed = (weights * np.where(weights > 0, y[sources], 0.0)).sum(axis=1)
        np.minimum.at(y_new, target[target >= 0], mixed[target >= 0])
        s_new = min(s_new, mixed[target < 0].min(initial=np.inf))
        if np.array_equal(y_new, y) and s_new == s:
            break
        y, s = y_new, s_new
    return s


def test_hard_bound_is_tight_and_below_the_robustness_everywhere():
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(300):
        spec = spec_of(random_formula(rng, 4))
        X = random_trace(rng, spec.horizon_steps + 4)
        rho = spec.robustness({"s": X})
        if not np.isfinite(rho):
            continue
        bound = minorant(spec, {"s": X})
        assert bound.n_aux == 0
        assert bound.bound({"s": X}) == pytest.approx(rho, abs=1e-9)  # tight at the trace
        for _ in range(4):  # affine atoms only: a lower bound anywhere
            Y = X + rng.normal(0, 1, X.shape)
            assert bound.bound({"s": Y}) <= spec.robustness({"s": Y}) + 1e-9
        checked += 1
    assert checked > 200


@pytest.mark.parametrize("text", [
    "G[0,5] (x in A)", "F[0,5] !(x in A)", "G[0,5] dist(x, y) >= 0.3", "F[0,5] dist(x, y) <= 0.5",
    "G[0,3] (x in A) | F[0,5] (y in B)", "(x in A) U[0,4] !(y in B)",
])
def test_bounds_with_convex_and_concave_atoms_hold_in_the_trust_region(text):
    sets = {"A": Ball([0, 0, 1], 0.5), "B": Box([-1, -1, 0], [1, 1, 1])}
    spec = Spec.build(text, signals=["x", "y"], sets=sets, period=1.0)
    rng = np.random.default_rng(1)
    for _ in range(200):
        X = {k: rng.normal(0, 0.6, (7, 3)) + [0, 0, 1] for k in ("x", "y")}
        step = rng.uniform(0, 0.3)
        bound = minorant(spec, X, step)
        for _ in range(4):
            Y = {k: v + rng.uniform(-step, step, v.shape) for k, v in X.items()}
            assert bound.bound(Y) <= spec.robustness(Y) + 1e-9


def test_soft_bound_is_below_the_robustness():
    rng = np.random.default_rng(2)
    for _ in range(150):
        spec = spec_of(random_formula(rng, 3))
        X = random_trace(rng, spec.horizon_steps + 4)
        if not np.isfinite(spec.robustness({"s": X})):
            continue
        bound = minorant(spec, {"s": X}, soft=0.3)
        if bound.n_aux:
            with pytest.raises(ValueError, match="soft"):
                bound.bound({"s": X})  # its value needs the LP
        for Y in (X, X + rng.normal(0, 0.5, X.shape)):
            assert _soft_value(bound, {"s": Y}) <= spec.robustness({"s": Y}) + 1e-9


def test_faces_beyond_the_domain_are_not_chosen():
    # a point under a box that sits on the floor: below it is outside the domain z >= 0
    spec = Spec.build("!(x in B)", signals=["x"], sets={"B": Box([-1, -1, 0], [1, 1, 1])}, period=1.0)
    X = {"x": np.array([[-0.95, 0.0, 0.02]])}
    free = minorant(spec, X)
    kept = minorant(spec, X, domain={"x": (np.array([-2, -2, 0]), np.array([2, 2, 2]))})
    assert free.rows[0].terms[0][2][0].tolist() == [0, 0, -1]  # the floor face
    assert kept.rows[0].terms[0][2][0].tolist() == [-1, 0, 0]  # the x face instead


def test_constant_spec_is_refused():
    spec = Spec.build("G[0,2] true", signals=["x"], period=1.0)
    with pytest.raises(ValueError, match="constant"):
        minorant(spec, {"x": np.zeros((3, 3))})


def test_the_bound_of_a_conjunction_joins_its_conjuncts_bounds():
    from groundstation.stl.minorant import conjunction

    sets = {"A": Box([-1, -1, 0], [1, 1, 1]), "B": Ball([1.5, 0, 1], 0.5)}
    texts = ["F[0,3] (x in A) & G[0,4] !(y in B)", "G[0,2] F[0,2] (y in A | x in B)"]
    specs = [Spec.build(t, signals=["x", "y"], sets=sets, period=1.0) for t in texts]
    both = Spec.build(f"({texts[0]}) & ({texts[1]})", signals=["x", "y"], sets=sets, period=1.0)
    rng = np.random.default_rng(5)
    for _ in range(50):
        X = {k: rng.normal(0, 1.0, (6, 3)) + [0, 0, 1] for k in ("x", "y")}
        hard = conjunction([minorant(s, X, 0.2) for s in specs])
        assert hard.bound(X) == pytest.approx(minorant(both, X, 0.2).bound(X))
        soft_parts = [minorant(s, X, soft=0.3) for s in specs]
        soft = conjunction(soft_parts)
        assert soft.n_aux == sum(p.n_aux for p in soft_parts)
        for Y in (X, {k: v + rng.normal(0, 0.3, v.shape) for k, v in X.items()}):
            assert _soft_value(soft, Y) == pytest.approx(min(_soft_value(p, Y) for p in soft_parts))
