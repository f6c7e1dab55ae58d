"""Jerk-minimising segments: constants, continuity, and limits checked by dense sampling."""

import numpy as np
import pytest

from groundstation.trajectory import Trajectory, limit_constants, segment_basis, waypoint_velocities


def test_published_constants():
    k_v, k_a = limit_constants("free-velocity")
    assert k_v == pytest.approx(1.875) and k_a == pytest.approx(5 / np.sqrt(3))  # 2.887
    k_v, k_a = limit_constants("stop-and-go")
    assert k_v == pytest.approx(1.875) and k_a == pytest.approx(10 / np.sqrt(3))


@pytest.mark.parametrize("variant", ["free-velocity", "stop-and-go"])
def test_segments_interpolate_and_join_smoothly(variant):
    rng = np.random.default_rng(0)
    W = np.cumsum(rng.normal(0, 0.3, size=(6, 3)), axis=0)
    tr = Trajectory(W, 1.0, variant)
    p, v, a = tr.sample(np.arange(6.0))
    np.testing.assert_allclose(p, W, atol=1e-12)
    np.testing.assert_allclose(v, tr.velocities, atol=1e-12)
    np.testing.assert_allclose(a, 0.0, atol=1e-12)  # zero acceleration at every waypoint
    eps = 1e-7  # continuity of p, v, a across waypoints
    for t in (1.0, 2.0, 3.0):
        before, after = tr.sample(np.array([t - eps])), tr.sample(np.array([t + eps]))
        for x, y in zip(before, after):
            np.testing.assert_allclose(x, y, atol=1e-5)
    # derivatives match finite differences of position
    t = np.linspace(0.1, 4.9, 50)
    p1, v1, a1 = tr.sample(t)
    p2, v2, _ = tr.sample(t + 1e-6)
    np.testing.assert_allclose((p2 - p1) / 1e-6, v1, atol=1e-4)
    np.testing.assert_allclose((v2 - v1) / 1e-6, a1, atol=1e-3)


def _random_feasible(variant, rng, K, T, v_max, a_max):
    """Random waypoints that satisfy the linear limit constraints (tight ones included)."""
    k_v, k_a = limit_constants(variant)
    W, v = [np.zeros(3)], np.zeros(3)
    for _ in range(K):
        if variant == "stop-and-go":
            step = min(v_max * T / k_v, a_max * T**2 / k_a)
            d = rng.choice([-1.0, 1.0, rng.uniform(-1, 1)], size=3) * step
            W.append(W[-1] + d)
        else:
            lo = np.maximum(-a_max * T**2 / k_a, (-v_max - v) * T / k_v)
            hi = np.minimum(a_max * T**2 / k_a, (v_max - v) * T / k_v)
            pick = rng.random(3)
            delta = np.where(pick < 0.3, lo, np.where(pick < 0.6, hi, rng.uniform(lo, hi)))
            W.append(W[-1] + v * T + delta)
            v = v + k_v * delta / T
    return np.array(W)


@pytest.mark.parametrize("variant", ["free-velocity", "stop-and-go"])
def test_limits_hold_between_waypoints_by_dense_sampling(variant):
    rng = np.random.default_rng(1)
    for _ in range(200):
        T, v_max, a_max = rng.uniform(0.5, 2), rng.uniform(0.3, 3), rng.uniform(0.3, 4)
        W = _random_feasible(variant, rng, 8, T, v_max, a_max)
        v_used, a_used = Trajectory(W, T, variant).limits_used(rate_hz=2000 / T)
        assert np.all(v_used <= v_max * (1 + 1e-9)) and np.all(a_used <= a_max * (1 + 1e-6))
        # the waypoints push the limits (a bound is reached), so the check is not vacuous
        assert max(v_used.max() / v_max, a_used.max() / a_max) > 0.98


def test_free_velocity_recursion_matches_basis():
    W = np.array([[0, 0, 0], [0.5, 0.1, 0], [1.2, 0.0, 0.2]], float)
    v = waypoint_velocities("free-velocity", W, 1.0)
    b = segment_basis("free-velocity", np.array([1.0]), 1.0)
    end_v = b["v_p0"] * W[1] + b["v_p1"] * W[2] + b["v_v0"] * v[1]
    np.testing.assert_allclose(end_v[0] if end_v.ndim > 1 else end_v, v[2])
