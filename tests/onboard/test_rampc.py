"""RAMPC / SAMPC / fixed baseline: the robust guarantee, fallbacks, the α trade-off, bad input."""

import numpy as np
import pytest

from onboard.control.config import ControllerConfig
from onboard.control.qp import QPResult
from onboard.control.rampc import ContractMPC
from sitl.closed_loop import DiscretePlant, EstimatorModel, simulate
from sitl.references import hourglass, spiral, window_pass
from wire.contracts import published_svo_table
from wire.messages import Health, decode, encode


@pytest.fixture(scope="module")
def table():
    return published_svo_table()


def test_ten_thousand_steps_never_leave_the_tube(table):
    """Disturbances in W (30 % at the box's corners), estimation errors within ε, the setting
    switching as α jumps every 500 steps: every QP stays feasible and the true position
    never leaves the tube (recursive feasibility and robust constraint satisfaction)."""
    ref = hourglass(laps=36)
    ctl = ContractMPC(table, ControllerConfig())
    rng = np.random.default_rng(7)
    plant = DiscretePlant(ctl, rng)
    alphas = rng.choice([0.0, 0.05, 1.0], size=25)

    steps = 10_080
    p0, _, _, _ = ref.at(np.array([0.0]))
    plant.reset(p0[0], np.zeros(3))
    ctl.start(ref, p0[0], np.zeros(3))
    worst, used, events = -np.inf, set(), []
    a_max = np.array(ctl.cfg.a_max_mps2)
    for k in range(steps):
        ctl.cfg.alpha = float(alphas[k // 500])
        c = ctl.ings[ctl.sigma].contract
        e = rng.uniform(-1, 1, (2, 3)) * np.array([[c.error_m], [ctl.cfg.velocity_error_mps]])
        d = ctl.step(k * 0.05, plant.position + e[0], plant.velocity + e[1])
        events += d.events
        assert not d.fallback, (k, d.events)
        assert np.all(np.abs(d.u_mps2) <= a_max + 1e-6)
        used.add(d.setting)
        plant.advance(d.u_mps2, d.delay_s)
        r, _, _, tube = ref.at(np.array([(k + 1) * 0.05]))
        worst = max(worst, float(np.abs(plant.position - r[0]).max() - tube[0]))
    assert events == []
    assert worst <= 0.0, f"left the tube by {worst:.4f} m"
    assert len(used) >= 2, used  # the guarantee held across setting switches


def test_a_push_outside_W_triggers_the_fallback_and_recovers(table):
    ref = hourglass()
    ctl = ContractMPC(table, ControllerConfig())
    rng = np.random.default_rng(2)
    push = np.zeros((3, 2))
    push[0] = [0.12, 0.8]  # 12 cm and 0.8 m/s at once: far outside W
    res = simulate(ctl, ref, DiscretePlant(ctl, rng), rng, pushes={100: push})
    after = res.decisions[101]
    assert any("outside the deviation bound" in e for e in after.events)
    assert after.fallback in ("", "soft")
    flagged = [i for i, d in enumerate(res.decisions) if d.fallback]
    assert all(101 <= i < 140 for i in flagged)  # only right after the push
    assert flagged and all(not d.fallback and not d.events for d in res.decisions[140:])
    # The controller reports it: Health's failsafe carries the fallback.
    d = res.decisions[flagged[0]]
    h = Health(fleet="f", vehicle="d1", t=1.0, link_ok=True, estimator_ok=True, deadline_misses=0,
               battery_frac=1.0, failsafe=d.failsafe, plan_version=1)
    back, error = decode(encode(h), Health)
    assert error is None and back.failsafe == "mpc:soft"


def test_infeasible_everywhere_falls_back_to_soft_then_brakes(table):
    ref = hourglass()
    ctl = ContractMPC(table, ControllerConfig())
    p0, _, _, _ = ref.at(np.array([0.0]))
    ctl.start(ref, p0[0], np.zeros(3))
    d = ctl.step(0.0, p0[0] + np.array([1.0, 0, 0]), np.zeros(3))  # 1 m off a 0.25 m tube
    assert d.fallback == "soft"
    assert d.failsafe == "mpc:soft"
    assert any("soft-constrained" in e for e in d.events)
    assert np.all(np.isfinite(d.u_mps2))
    # The soft problem failing too (forced here): it brakes, never raises.
    for i in range(len(ctl.ings)):
        ctl.soft_qp(i).solve = lambda *a, **k: QPResult(False, "primal infeasible", np.inf, None, None, np.inf, 0, 0.0)
    d = ctl.step(0.05, p0[0] + np.array([1.0, 0, 0]), np.array([0.5, 0.0, 0.0]))
    assert d.fallback == "brake"
    assert d.u_mps2[0] < 0  # decelerates the 0.5 m/s


def test_alpha_trades_accuracy_for_energy(table):
    ref = spiral()
    shares = {}
    for alpha in (0.0, 10.0):
        ctl = ContractMPC(table, ControllerConfig(alpha=alpha))
        rng = np.random.default_rng(5)
        res = simulate(ctl, ref, DiscretePlant(ctl, rng), rng)
        shares[alpha] = (res.setting_share, res.cpu_s)
    accurate, cheap = table.settings[-1].setting, table.settings[0].setting
    assert shares[0.0][0].get(accurate, 0) > 0.9
    assert shares[10.0][0].get(cheap, 0) > 0.9
    assert shares[10.0][1] < shares[0.0][1]


def test_fixed_baseline_uses_only_its_setting(table):
    ctl = ContractMPC(table, ControllerConfig(), only="100")
    rng = np.random.default_rng(1)
    res = simulate(ctl, spiral(), DiscretePlant(ctl, rng), rng, steps=60)
    assert set(res.settings) == {"100"} and ctl.name == "fixed:100"
    assert res.tube_violation_m <= 0
    with pytest.raises(ValueError, match="'75' is not an admissible setting"):
        ContractMPC(table, ControllerConfig(), only="75")


def test_sampc_tightens_less_than_rampc(table):
    margins = {}
    for policy in ("robust", "chance"):
        ctl = ContractMPC(table, ControllerConfig(policy=policy))
        rng = np.random.default_rng(4)
        res = simulate(ctl, spiral(), DiscretePlant(ctl, rng), rng, steps=120)
        margins[policy] = np.mean([d.tube_margin_m for d in res.decisions[5:]])
        assert ctl.name == ("sampc" if policy == "chance" else "rampc")
        assert res.fallbacks == 0
    assert margins["chance"] > margins["robust"]


def test_deadline_misses_and_garbage_estimates_are_handled(table):
    ctl = ContractMPC(table, ControllerConfig())
    rng = np.random.default_rng(9)
    res = simulate(ctl, spiral(), DiscretePlant(ctl, rng), rng,
                   estimator=EstimatorModel(miss_rate=0.05), steps=200)
    assert res.events["deadline miss"] == ctl.misses > 0
    assert all(np.all(np.isfinite(d.u_mps2)) for d in res.decisions)
    d = ctl.step(10.0, np.array([np.nan, 0, 1]), np.zeros(3))
    assert "estimate not finite: ignored" in d.events and np.all(np.isfinite(d.u_mps2))


def test_inadmissible_settings_are_named(table):
    ctl = ContractMPC(table, ControllerConfig())
    ref = hourglass(tube_m=0.09, waist_m=0.09)
    notes = ctl.start(ref, np.array([-0.75, -1, 1.0]), np.zeros(3))
    assert len(notes) == 4 and "setting 50: needs a tube of 0.1" in notes[0]
    assert "narrower for 100 % of its samples" in notes[0]
    # Right after the start the deviation is only the estimate's error; as it grows towards
    # the stationary bound no setting fits the tube any more, and the fallback flies the
    # least-violating setting (the most accurate one here), reported.
    rng = np.random.default_rng(1)
    res = simulate(ctl, ref, DiscretePlant(ctl, rng), rng, steps=80)
    late = [d for d in res.decisions if d.fallback]
    assert late, "the tube is narrower than every setting's bound: the fallback must act"
    d = late[0]
    assert d.fallback == "soft"
    # which need breaks: here the position's (the tube is narrower than every bound)
    why = next(e for e in d.events if e.startswith("no setting admissible for the tube ahead"))
    assert float(why.split("position need over the tube by ")[1].split(" m")[0]) > 0, why
    assert d.admissible == [] and d.setting == "200"
    assert any("soft-constrained QP of setting 200" in e for e in d.events)


def test_config_errors_name_the_field():
    with pytest.raises(ValueError, match="workspace_min_m"):
        ControllerConfig(workspace_min_m=(0, 0, 0), workspace_max_m=(1, -1, 1))
    with pytest.raises(ValueError, match="poles_rad_s"):
        ControllerConfig(poles_rad_s=(2.0, 2.0))
    with pytest.raises(ValueError, match="no setting"):
        ContractMPC(published_svo_table(), ControllerConfig(period_s=0.02))
    with pytest.raises(ValueError, match="lag_s must be positive on every axis or zero on every axis"):
        ControllerConfig(lag_s=(0.1, 0.1, 0.0))
    with pytest.raises(ValueError, match="dead_time_s must be below the period"):
        ControllerConfig(dead_time_s=0.05)
    assert ControllerConfig(lag_s=0.1).lag_s == (0.1, 0.1, 0.1)  # one number for all three axes
    from sitl.harness import SITL_MODEL
    from wire.vehicle_model import read_vehicle_model

    with pytest.raises(ValueError, match="identified at a 0.05 s period, the controller runs at 0.1 s"):
        ControllerConfig(period_s=0.1).with_vehicle_model(read_vehicle_model(SITL_MODEL))
    with pytest.raises(ValueError, match="when actuation is after_estimate"):  # its dead time spans a period
        ControllerConfig().with_vehicle_model(read_vehicle_model(SITL_MODEL))
    with pytest.raises(ValueError, match=r"delay \(plus the model's 0.03 s dead time\)"):
        ContractMPC(published_svo_table(), ControllerConfig(dead_time_s=0.03))  # 24–38 ms + 30 ms > h
    at_tick = ControllerConfig(actuation="at_tick", dead_time_s=0.03)  # no setting's delay acts
    assert len(ContractMPC(published_svo_table(), at_tick).ings) == 4


def test_the_choice_follows_the_tube_ahead(table):
    """Through a window the tube narrows below what the cheap settings need: each period
    the controller drops them there and takes them back where the tube widens; no
    fallback, and the true position stays inside the tube."""
    ref = window_pass()
    ctl = ContractMPC(table, ControllerConfig(alpha=1.0))
    rng = np.random.default_rng(11)
    res = simulate(ctl, ref, DiscretePlant(ctl, rng), rng)
    assert res.fallbacks == 0 and res.tube_violation_m <= 0
    cheap = ctl.ings[0].name
    ahead = np.array([ref.at(t + 0.05 * np.arange(1, 21))[3].min() for t in res.t_s])  # tube ahead
    dropped = np.array([cheap not in d.admissible for d in res.decisions])
    assert dropped.any() and (~dropped).any()
    assert ahead[dropped].max() < 0.35 - 1e-9  # dropped only where the tube ahead narrows
    assert np.mean([s == cheap for s in res.settings]) > 0.5  # and flown where it is wide
    assert len(set(res.settings)) >= 2


def test_lqr_with_complex_poles_keeps_the_guarantee(table):
    """The LQR gain's complex poles: modal coordinates with rotation blocks, the terminal box
    invariant, and a flight with disturbances in W that stays inside the tube."""
    cfg = ControllerConfig(gain="lqr", lqr_q=(100.0, 1.0, 0.0))
    ctl = ContractMPC(table, cfg)
    g = ctl.ings[-1]
    assert np.abs(np.linalg.eigvals(g.Phi[0]).imag).max() > 1e-3  # complex poles indeed
    block = g.T[0] @ g.Phi[0] @ np.linalg.inv(g.T[0])
    assert np.abs(block).sum(axis=1).max() < 1  # the box in modal coordinates contracts
    rng = np.random.default_rng(3)
    res = simulate(ctl, hourglass(), DiscretePlant(ctl, rng), rng)
    assert res.fallbacks == 0 and res.tube_violation_m <= 0


def test_the_nominal_reference_satisfies_the_model_exactly(table):
    """The model-consistent reference: zero mismatch to the nominal model, a small offset from
    the plan's reference (what the terminal set no longer has to bound)."""
    from onboard.control.ingredients import consistent_reference

    cfg = ControllerConfig(lag_s=(0.1, 0.1, 0.03), drag_per_s=0.25)
    ctl = ContractMPC(table, cfg)
    ref = spiral()
    t = 0.05 * np.arange(300)
    xi, u = consistent_reference(ctl.ings, ref, t, np.array(cfg.drag_per_s), np.array(cfg.lag_s))
    for s, g in enumerate(ctl.ings):
        nxt = np.einsum("aik,jak->jai", g.A_aug, xi[s, :-1]) + g.B_aug * u[s, :-1][..., None]
        assert np.abs(nxt - xi[s, 1:]).max() < 1e-12
        p_ref = ref.at(t)[0]
        assert np.abs(xi[s, :, :, 0] - p_ref).max() < 0.005  # the lag's lead keeps it on the plan


def test_minimal_rpi_bound_is_reported(table):
    ctl = ContractMPC(table, ControllerConfig())
    for g in ctl.ings:
        assert np.all(g.minimal_rpi_pos > 0)
        assert np.allclose(g.stationary_pos, g.minimal_rpi_pos)  # the robust policy's stationary sum


def test_pruning_by_the_unconstrained_bound_changes_no_decision(table):
    """A setting is left unsolved only when its unconstrained optimum (a lower bound of its
    J*) plus its constant term cannot beat the best total: the same run with and without
    pruning chooses the same settings and inputs, and solves fewer QPs; the bound is below
    every solved QP's cost."""
    from onboard.control import rampc as rampc_module

    ref = hourglass()
    runs = {}
    for prune in (True, False):
        cfg = ControllerConfig(alpha=0.0, prune=prune)  # α = 0: the settings' totals are close
        ctl = ContractMPC(table, cfg)
        solved, gaps = [], []
        original = rampc_module.ContractMPC._solve_candidate

        def counted(self, win, cand, tight, now, u_fb, original=original, solved=solved, gaps=gaps):
            res = original(self, win, cand, tight, now, u_fb)
            solved.append(cand.index)
            if res.ok:
                gaps.append(res.cost - self._cost_bound(win, cand, now))
            return res

        rampc_module.ContractMPC._solve_candidate = counted
        try:
            result = simulate(ctl, ref, DiscretePlant(ctl, np.random.default_rng(4)), np.random.default_rng(5), steps=200)
        finally:
            rampc_module.ContractMPC._solve_candidate = original
        runs[prune] = (result, len(solved))
        assert min(gaps) > -1e-6 * max(1.0, max(gaps)), min(gaps)
    (pruned, n_pruned), (full, n_full) = runs[True], runs[False]
    assert pruned.settings == full.settings
    assert np.allclose([d.u_mps2 for d in pruned.decisions], [d.u_mps2 for d in full.decisions], atol=1e-3)
    assert n_pruned < 0.8 * n_full, (n_pruned, n_full)


@pytest.mark.parametrize("dead_time_s", [0.085, 0.13])
def test_a_dead_time_of_whole_periods_keeps_the_guarantee(table, dead_time_s):
    """Deciding at the tick with a dead time of one or two periods and more (x/y; z none): the
    controller predicts the state over the whole periods with the inputs it sent, the error
    box covers the prediction's error, and the references are read that far on; disturbances
    in W and errors within ε leave the true position inside the tube, with no fallback,
    and the choice still moves between settings."""
    cfg = ControllerConfig(actuation="at_tick", dead_time_s=(dead_time_s, dead_time_s, 0.0), alpha=1.0)
    ctl = ContractMPC(table, cfg)
    periods = int(dead_time_s / cfg.period_s)
    assert list(ctl.periods) == [periods, periods, 0]
    g = ctl.ings[0]
    assert np.all(g.e_half[:2, 0] > g.contract.error_m)  # the prediction's error on top of ε
    assert g.e_half[2, 0] == pytest.approx(g.contract.error_m)
    rng = np.random.default_rng(5)
    res = simulate(ctl, spiral(), DiscretePlant(ctl, rng), rng)
    assert res.fallbacks == 0 and res.tube_violation_m <= 0
    assert not res.events  # every estimate (predicted) within the deviation bound: the model holds
    assert len(set(res.settings)) >= 2
    with pytest.raises(ValueError, match="after_estimate"):
        ControllerConfig(dead_time_s=dead_time_s)


@pytest.mark.parametrize("dead_time_s", [0.085, 0.13])
def test_the_state_predicted_over_whole_periods_is_the_state_then(table, dead_time_s):
    """With no disturbance and exact estimates, the state the controller works on at frame k
    (the estimate predicted over the delay's whole periods with the inputs sent, the lag
    state filtered from them) is the plant's state q periods later, to rounding."""
    cfg = ControllerConfig(actuation="at_tick", lag_s=(0.1, 0.1, 0.03), drag_per_s=0.25,
                           dead_time_s=(dead_time_s, dead_time_s, 0.0), disturbance_accel_mps2=0.0)
    ctl = ContractMPC(table, cfg)
    plant = DiscretePlant(ctl, np.random.default_rng(1))
    ref = spiral()
    p0 = ref.at(np.array([0.0]))[0][0]
    plant.reset(p0, np.zeros(3))
    ctl.start(ref, p0, np.zeros(3))
    predicted, true = [], []
    for k in range(80):
        predicted.append(ctl._estimated_state(plant.position, plant.velocity, None))
        true.append(plant.x.copy())
        d = ctl.step(k * cfg.period_s, plant.position, plant.velocity)
        plant.advance(d.u_mps2, cfg.actuation_delay_s(d.delay_s))
    q = int(dead_time_s / cfg.period_s)
    for k in range(len(true) - q):
        assert np.allclose(predicted[k][:2], true[k + q][:2], atol=1e-9), k  # x, y: q periods on
        assert np.allclose(predicted[k][2], true[k][2], atol=1e-9), k  # z: no dead time
