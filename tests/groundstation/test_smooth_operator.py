"""The Smooth Operator solver on the dissertation's Examples 4 and 5."""

import casadi as ca
import numpy as np
import pytest

from groundstation.examples import example4, example4_initial_states, example5
from groundstation.smooth_operator import SmoothOperator
from groundstation.stl import Spec
from groundstation.systems import single_integrator


@pytest.fixture(scope="module")
def example4_r():
    spec, system = example4(20)
    return SmoothOperator(spec, system, 20, mode="R")


def test_example4_mode_r_reaches_near_optimum(example4_r):
    result = example4_r.solve(np.array([-2.0, -2.0]))
    assert result.satisfied and result.rho >= 0.2
    assert result.rho <= 0.25 + 1e-9  # ρ* = 0.25 is the optimum
    # the reported robustness is the exact robustness of the trajectory the inputs produce
    x = example4_r.rollout(np.array([-2.0, -2.0]), result.u)
    np.testing.assert_allclose(result.x, x)
    assert result.rho == pytest.approx(example4_r.exact_robustness(x))
    assert np.all(np.abs(result.u) <= 0.5 + 1e-12) and np.all(np.abs(result.x) <= 2.5 + 1e-9)
    assert result.build_s > 0 and result.solve_s > 0 and result.delta > 0


def test_example4_mode_b_satisfies_from_random_starts():
    spec, system = example4(20)
    solver = SmoothOperator(spec, system, 20, mode="B")
    results = [solver.solve(x0) for x0 in example4_initial_states(5, seed=3)]
    assert sum(r.satisfied for r in results) >= 4
    for r in results:
        assert r.satisfied == (r.rho > 0)


def test_unsatisfiable_is_reported_as_not_satisfying():
    system = single_integrator(dim=2)
    spec = Spec.build("F[0,3] (x.x >= 2.4)", signals={"x": ("x", "y")}, period=1.0)
    # from x = -2.5 at 0.5 m per step, 3 steps reach at most -1: the best robustness is -3.4
    result = SmoothOperator(spec, system, 3, mode="R").solve(np.array([-2.5, 0.0]))
    assert not result.satisfied
    assert result.rho == pytest.approx(-3.4, abs=1e-3)
    assert "NOT satisfied" in result.summary()


def test_warm_start_resolves_quickly(example4_r):
    first = example4_r.solve(np.array([-2.0, -2.0]))
    again = example4_r.solve(np.array([-2.0, -1.95]), warm=first)
    assert again.satisfied and again.iterations <= first.iterations


def test_control_cost_shortens_trajectory():
    spec, system = example4(20)
    plain = SmoothOperator(spec, system, 20).solve(np.array([-2.0, -2.0]))
    costly = SmoothOperator(spec, system, 20, gamma=0.1,
                            stage_cost=lambda x, u: ca.sumsqr(u)).solve(np.array([-2.0, -2.0]))
    assert costly.satisfied
    assert np.sum(costly.u ** 2) < np.sum(plain.u ** 2)


def test_rho_min_constraint():
    spec, system = example4(20)
    result = SmoothOperator(spec, system, 20, rho_min=0.2).solve(np.array([-2.0, 0.0]))
    assert result.rho >= 0.2 - 0.05  # the smooth value is >= 0.2; exact within the bound


def test_example5_unicycle():
    spec, system, x0 = example5(20)
    result = SmoothOperator(spec, system, 20, mode="R").solve(x0)
    assert result.satisfied and result.rho >= 0.2  # dissertation: 0.248 (optimum 0.25)


@pytest.mark.parametrize("kwargs, words", [
    ({"mode": "X"}, "mode must be"),
    ({"N": 5}, "shorter than the formula's horizon"),
])
def test_bad_arguments(kwargs, words):
    spec, system = example4(20)
    args = {"N": 20, **kwargs}
    with pytest.raises(ValueError, match=words):
        SmoothOperator(spec, system, args.pop("N"), **args)


def test_bad_x0():
    spec, system = example4(20)
    with pytest.raises(ValueError, match="x0 must be 2 finite numbers"):
        SmoothOperator(spec, system, 20).solve(np.array([np.nan, 0.0]))
