"""The delayed exact discretisation and the lag identification."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from onboard.control.model import AxisModel, identify_lag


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


@pytest.mark.parametrize("lag", [0.0, 0.08])
@pytest.mark.parametrize("delay", [0.0, 0.012, 0.038])
def test_discretisation_matches_fine_integration(lag, delay):
    model = AxisModel(lag_s=lag)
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


def test_bad_model_arguments():
    with pytest.raises(ValueError, match="delay_s"):
        AxisModel().discretize(0.05, 0.05)
    with pytest.raises(ValueError, match="lag_s"):
        AxisModel(lag_s=-1.0)


def test_identify_lag_from_a_log():
    """A log of the lag model (what a SITL log's setpoints and velocities give) returns τ."""
    tau, dt = 0.07, 0.01
    rng = np.random.default_rng(3)
    t = np.arange(0, 6, dt)
    u = np.repeat(rng.uniform(-2, 2, len(t) // 50 + 1), 50)[:len(t)]
    vel, acc, v = 0.0, u[0], [0.0]
    for k in range(len(t) - 1):
        decay = np.exp(-dt / tau)
        vel += u[k] * dt + (acc - u[k]) * tau * (1 - decay)
        acc = u[k] + (acc - u[k]) * decay
        v.append(vel)
    v = np.array(v) + rng.normal(0, 1e-3, len(t))
    assert abs(identify_lag(t, u, v) - tau) < 0.005


def test_identify_lag_rejects_bad_logs():
    with pytest.raises(ValueError, match="increase"):
        identify_lag(np.array([0.0, 0.0, 1.0]), np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="equally long"):
        identify_lag(np.arange(3.0), np.zeros(2), np.zeros(3))
