"""FBL-RMPC: the bounds it relies on hold, and in closed loop on the true nonlinear systems
constraints are kept and every period stays feasible while the certainty-equivalent MPC
(the same controller without the robust margins) leaves the constraints."""

import dataclasses

import numpy as np
import pytest

from onboard.control.fbl import FblContract, FblRmpc, design
from onboard.control.fbl.design import certainty_equivalent, error_in_z, linearisation_error
from onboard.control.fbl.examples import EXAMPLES, FlexibleJointManipulator, RunningExample
from onboard.control.fbl.interval import Interval, asin, cos, sin, sqrt
from onboard.control.fbl.simulate import common_starts, run_closed_loop


def _inside(value, box: Interval) -> bool:
    return bool(np.all(value >= box.lo - 1e-12) and np.all(value <= box.hi + 1e-12))


def test_interval_enclosures_contain_every_sampled_value():
    rng = np.random.default_rng(0)
    for _ in range(300):
        a, b = np.sort(rng.uniform(-7, 7, 2))
        c, d = np.sort(rng.uniform(-3, 3, 2))
        x, y = Interval(a, b), Interval(c, d)
        xs, ys = rng.uniform(a, b, 50), rng.uniform(c, d, 50)
        assert _inside(np.sin(xs), sin(x)) and _inside(np.cos(xs), cos(x))
        assert _inside(xs * ys, x * y) and _inside(xs - ys, x - y) and _inside(xs ** 2, x ** 2)
        p, q = np.sort(rng.uniform(0, 5, 2))
        assert _inside(np.sqrt(rng.uniform(p, q, 20)), sqrt(Interval(p, q)))
        if c > 0:
            assert _inside(xs / ys, x / y)
        s, t = np.sort(rng.uniform(-1, 1, 2))
        assert _inside(np.arcsin(rng.uniform(s, t, 20)), asin(Interval(s, t)))
    with pytest.raises(ZeroDivisionError):
        Interval(1.0, 2.0) / Interval(-1.0, 1.0)


@pytest.mark.parametrize("system", [RunningExample(), FlexibleJointManipulator()], ids=lambda s: s.name)
def test_the_transform_linearises_the_system(system):
    """d/dt T(x) is the chain (z₂, …, zₙ, φ(z) + γ(z) u); T⁻¹ inverts T; the Jacobians and
    gradients the bounds use match finite differences."""
    rng = np.random.default_rng(1)
    for _ in range(20):
        z = rng.uniform(0.8 * system.z_lo, 0.8 * system.z_hi)
        x = np.array(system.T_inv(z), float)
        assert np.allclose(system.T(x), z, atol=1e-10)
        u = rng.uniform(system.u_lo, system.u_hi)
        xdot = np.array(system.xdot(x, u), float)
        J = np.array([[float(np.asarray(e)) for e in row] for row in system.jac_T(x)])
        zdot = J @ xdot
        assert np.allclose(zdot[:-1], z[1:], rtol=1e-9, atol=1e-9)
        assert np.isclose(zdot[-1], system.phi(z) + system.gamma(z) * u, rtol=1e-9, atol=1e-8)
        h = 1e-6
        for i in range(system.n):
            dx = np.zeros(system.n)
            dx[i] = h
            fd = (np.array(system.T(x + dx)) - np.array(system.T(x - dx))) / (2 * h)
            assert np.allclose(fd, J[:, i], atol=1e-5)
            dz = dx
            assert np.isclose((system.phi(z + dz) - system.phi(z - dz)) / (2 * h), system.grad_phi(z)[i], atol=1e-4)
            assert np.isclose((system.gamma(z + dz) - system.gamma(z - dz)) / (2 * h), system.grad_gamma(z)[i], atol=1e-4)


@pytest.mark.parametrize("name", list(EXAMPLES))
def test_the_error_bounds_hold_for_sampled_states(name):
    """|T(x̂) − T(x)| ≤ E_z and the linearisation error |δ| ≤ δ_max, sampled over the region."""
    system, cfg = EXAMPLES[name]()
    d = design(system, cfg)
    rng = np.random.default_rng(2)
    wide_lo = np.array([b.lo for b in d.z_wide], float)
    wide_hi = np.array([b.hi for b in d.z_wide], float)
    for c, contract in enumerate(cfg.contracts):
        eps = np.array(contract.error)
        z = rng.uniform(wide_lo, wide_hi, (2000, system.n)).T
        x = np.array(system.T_inv(z), float)
        x_hat = x + rng.choice([-1.0, 1.0], x.shape) * eps[:, None] * rng.uniform(0.5, 1.0, x.shape)
        z_hat = np.array(system.T(x_hat), float)
        assert np.all(np.abs(z_hat - z) <= d.error_z[c][:, None] + 1e-12)
        u = rng.uniform(system.u_lo, system.u_hi, z.shape[1])
        delta = (system.phi(z) + system.gamma(z) * u) - (system.phi(z_hat) + system.gamma(z_hat) * u)
        assert np.all(np.abs(delta) <= d.delta_max[c])
    assert np.all(error_in_z(system, d.z_wide, np.zeros(system.n)) == 0)
    assert linearisation_error(system, d.z_wide, np.zeros(system.n), 1.0, 0.0) == 0


@pytest.mark.parametrize("name", list(EXAMPLES))
def test_the_terminal_set_is_invariant_and_inside_the_tightened_constraints(name):
    system, cfg = EXAMPLES[name]()
    d = design(system, cfg)
    rng = np.random.default_rng(3)
    corners = rng.choice([-1.0, 1.0], (500, system.n)) * d.beta  # modal coordinates of Ω's corners
    offsets = corners @ d.V.T
    assert np.all(np.abs(offsets @ d.Phi.T @ d.V_inv.T) <= d.beta * (1 + 1e-9))  # Φ Ω ⊆ Ω
    z = d.setpoint + offsets
    assert np.all(z >= system.z_lo + d.deviation_sup[:system.n] - 1e-9)
    assert np.all(z <= system.z_hi - d.deviation_sup[:system.n] + 1e-9)
    v = offsets @ d.K
    room = np.abs(d.K) @ d.error_z.max(axis=0) + d.deviation_sup[system.n]
    assert np.all(v >= d.v_global.lo + room - 1e-9) and np.all(v <= d.v_global.hi - room + 1e-9)


@pytest.mark.parametrize("name", list(EXAMPLES))
def test_closed_loop_keeps_constraints_and_feasibility_where_certainty_equivalence_does_not(name):
    """Seeded runs with errors and disturbances within their bounds (30 % at the bound):
    the robust controller never leaves Z or U and is feasible every period, and it really
    chooses (more than one setting is used); the same MPC told of no errors leaves Z."""
    system, cfg = EXAMPLES[name]()
    robust = FblRmpc(design(system, cfg))
    naive = FblRmpc(design(system, certainty_equivalent(cfg)))
    starts = common_starts([(robust, None), (naive, None)], 40, seed=11)
    got = run_closed_loop(robust, starts, 1.0, seed=11)
    assert got.constraint_violations == 0 and got.infeasible_steps == 0
    assert got.max_state_use > 0.9  # the runs do come near the constraints
    assert np.count_nonzero(got.contract_share > 0) >= 2
    baseline = run_closed_loop(naive, starts, 1.0, seed=11, truth=cfg)
    assert baseline.state_violations > 0


def test_bad_configurations_are_refused_with_the_reason():
    system, cfg = EXAMPLES["running-example"]()
    with pytest.raises(ValueError, match="poles_rad_s"):
        dataclasses.replace(cfg, poles_rad_s=(2.0, 2.0))
    with pytest.raises(ValueError, match="inner_period_s"):
        dataclasses.replace(cfg, inner_period_s=0.05)
    with pytest.raises(ValueError, match="at least one contract"):
        dataclasses.replace(cfg, contracts=[])
    with pytest.raises(ValueError, match="contract bad: error needs 2"):
        design(system, dataclasses.replace(cfg, contracts=[FblContract("bad", (0.01,), 1.0)]))
    with pytest.raises(ValueError, match="leaves no room for a terminal set"):
        design(system, dataclasses.replace(cfg, contracts=[FblContract("blurred", (0.2, 0.2), 1.0)]))
    with pytest.raises(ValueError, match="setpoint"):
        design(system, dataclasses.replace(cfg, setpoint_z1=2.0))
    with pytest.raises(ValueError, match="linearising transform is valid"):
        design(system, dataclasses.replace(cfg, period_s=0.1))


@pytest.mark.parametrize("name", list(EXAMPLES))
def test_the_online_reach_sets_contain_the_states_that_followed(name):
    """Every reach box R_j computed at period k contains the true z at period k + j."""
    system, cfg = EXAMPLES[name]()
    ctl = FblRmpc(design(system, cfg))
    trace: list = []
    run_closed_loop(ctl, common_starts([(ctl, None)], 8, seed=5), 0.8, seed=5, trace=trace)
    checked = 0
    for k, _, reaches in trace:
        for r, reach in enumerate(reaches):
            for j in range(min(len(reach), len(trace) - k)):
                z = trace[k + j][1][:, r]
                assert np.all(z >= reach[j, 0] - 1e-9) and np.all(z <= reach[j, 1] + 1e-9), (k, r, j)
                checked += 1
    assert checked > 1000


def test_a_garbage_estimate_is_refused_by_name():
    system, cfg = EXAMPLES["running-example"]()
    ctl = FblRmpc(design(system, cfg))
    z = np.array([cfg.setpoint_z1, 0.0])
    mem = ctl.start(z, 0)
    for bad in (np.array([np.nan, 0.0]), np.array([0.0, np.inf]), np.zeros(3)):
        with pytest.raises(ValueError, match="the estimate ẑ must be 2 finite numbers"):
            ctl.decide(bad, mem)
    dec, _ = ctl.decide(z, mem)
    assert dec.feasible and abs(dec.v) < 1e-6  # at the setpoint, nothing to do
