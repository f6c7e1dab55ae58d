"""The delayed exact discretisation and the lag identification."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from onboard.control.model import AxisModel


def _integrate(model: AxisModel, x0, u_prev, u, h, delay):
    """Fine numerical integration over one period with u_prev until δ, then u."""
    Ac, Bc = model.continuous()

    def rhs(t, x):
        return Ac @ x + Bc * (u_prev if t < delay else u)

    x = np.array(x0, float)
    for t0, t1, uu in ((0.0, delay, u_prev), (delay, h, u)):
        if t1 > t0:
            x = solve_ivp(lambda t, x: Ac @ x + Bc * uu, (t0, t1), x, rtol=1e-11, atol=1e-12).y[:, -1]
    return x


@pytest.mark.parametrize("lag, drag", [(0.0, 0.0), (0.08, 0.0), (0.0, 0.3), (0.11, 0.25)])
@pytest.mark.parametrize("delay", [0.0, 0.012, 0.038])
def test_discretisation_matches_fine_integration(lag, drag, delay):
    model = AxisModel(lag_s=lag, drag_per_s=drag)
    h = 0.05
    d = model.discretize(h, delay)
    rng = np.random.default_rng(1)
    for _ in range(5):
        x0 = rng.normal(size=model.n)
        u_prev, u = rng.normal(size=2)
        exact = _integrate(model, x0, u_prev, u, h, delay)
        step = d.A @ x0 + d.B1 * u_prev + d.B2 * u
        assert np.allclose(step, exact, atol=1e-9)


def test_double_integrator_closed_form():
    h, delay = 0.05, 0.02
    d = AxisModel().discretize(h, delay)
    assert np.allclose(d.A, [[1, h], [0, 1]])
    assert np.allclose(d.B1, [h * delay - delay ** 2 / 2, delay])
    assert np.allclose(d.B2, [(h - delay) ** 2 / 2, h - delay])
    assert np.allclose(d.B1 + d.B2, [h * h / 2, h])


def test_augmented_model_carries_the_held_input():
    d = AxisModel().discretize(0.05, 0.03)
    A_aug, B_aug = d.augmented()
    xi = np.array([0.3, -0.2, 0.7])  # p, v, u_{k-1}
    nxt = A_aug @ xi + B_aug * 1.5
    assert np.allclose(nxt[:2], d.A @ xi[:2] + d.B1 * 0.7 + d.B2 * 1.5)
    assert nxt[2] == 1.5


def test_dead_time_adds_to_the_actuation_delay():
    with_dead = AxisModel(lag_s=0.1, drag_per_s=0.2, dead_time_s=0.02).discretize(0.05, 0.01)
    plain = AxisModel(lag_s=0.1, drag_per_s=0.2).discretize(0.05, 0.03)
    assert with_dead.delay_s == pytest.approx(0.03)
    assert np.allclose(with_dead.B1, plain.B1) and np.allclose(with_dead.B2, plain.B2)


@pytest.mark.parametrize("dead, periods", [(0.047, 1), (0.082, 1), (0.121, 2)])
def test_a_delay_of_whole_periods_acts_on_the_predicted_state(dead, periods):
    """δ + θ = q h + r: x_{k+q} is predicted from x_k and the inputs sent, and the rest r
    alone steps it on (fine integration of the input switching at i h + δ + θ)."""
    model, h, delay = AxisModel(lag_s=0.11, drag_per_s=0.25, dead_time_s=dead), 0.05, 0.003
    d = model.discretize(h, delay)
    total = delay + dead
    assert d.periods == periods and d.delay_s == pytest.approx(total - periods * h)
    Ac, Bc = model.continuous()
    rng = np.random.default_rng(3)
    u = dict(zip(range(-periods - 2, 3), rng.normal(size=periods + 5)))  # u_i acts from i h + δ + θ

    def at(t1: float, x0: np.ndarray) -> np.ndarray:
        """x(t1) from x(0) = x0 (t1 a multiple of h)."""
        edges = sorted({0.0, t1, *[i * h + total for i in u if 0.0 < i * h + total < t1]})
        x = x0.copy()
        for a, b in zip(edges[:-1], edges[1:]):
            active = max(i for i in u if i * h + total <= a + 1e-12)
            x = solve_ivp(lambda t, x: Ac @ x + Bc * u[active], (a, b), x, rtol=1e-11, atol=1e-12).y[:, -1]
        return x

    x0 = rng.normal(size=model.n)
    sent = [u[i] for i in range(-periods - 1, 0)]  # u_{−q−1} .. u_{−1}
    ahead = d.predict(x0, sent)
    assert np.allclose(ahead, at(periods * h, x0), atol=1e-9)
    assert np.allclose(d.A @ ahead + d.B1 * u[-1] + d.B2 * u[0], at((periods + 1) * h, x0), atol=1e-9)
    with pytest.raises(ValueError, match=f"needs the last {periods + 1} inputs"):
        d.predict(x0, sent[1:])


def test_bad_model_arguments():
    with pytest.raises(ValueError, match="delay_s"):
        AxisModel().discretize(0.05, -0.01)
    with pytest.raises(ValueError, match="period_s"):
        AxisModel().discretize(0.0, 0.01)
    with pytest.raises(ValueError, match="lag_s"):
        AxisModel(lag_s=-1.0)
    with pytest.raises(ValueError, match="drag_per_s"):
        AxisModel(drag_per_s=float("nan"))
