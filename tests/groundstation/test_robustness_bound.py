"""The MILP upper bound on robustness: exact at its optimum, above every feasible point,
valid in continuous time for a drone's own task, and clear about what it cannot encode."""

import numpy as np
import pytest
from scipy import sparse

from groundstation.examples import reach_avoid_mission
from groundstation.mission import mission_from_dict
from groundstation.planner import FleetPlanner
from groundstation.robustness_bound import robustness_bound
from groundstation.stl import Ball, Spec, Until
from groundstation.stl.exact import robustness_signal
from tests.groundstation.stl_random import SETS, SIGNALS, random_formula, random_trace, spec_of

T = 8  # samples of the random signal


def free_samples(T: int, step: float | None = None):
    """Columns x = the (T, 2) samples of signal s, in [-1.5, 1.5]²; with ``step``, each
    sample within ``step`` of the one before it per component (rows)."""
    samples = np.arange(2 * T).reshape(T, 2)
    if step is None:
        A = sparse.csr_matrix((0, 2 * T))
        lo = hi = np.zeros(0)
    else:
        D = sparse.diags([-np.ones(2 * T - 2), np.ones(2 * T - 2)], [0, 2], shape=(2 * T - 2, 2 * T))
        A, lo, hi = D.tocsr(), np.full(2 * T - 2, -step), np.full(2 * T - 2, step)
    return samples, A, lo, hi, np.full(2 * T, -1.5), np.full(2 * T, 1.5)


def formulas(rng, n):
    out = []
    while len(out) < n:
        f = random_formula(rng, depth=3)
        if not any(isinstance(g, Until) for g in f.walk()) and spec_of(f).horizon_steps < T:
            out.append(f)
    return out


@pytest.mark.parametrize("step", [None, 0.3])
def test_the_bound_is_the_exact_maximum_of_random_formulas(step):
    rng = np.random.default_rng(7)
    samples, A, lo, hi, col_lo, col_hi = free_samples(T, step)
    for f in formulas(rng, 25):
        spec = spec_of(f)
        result = robustness_bound(spec, {"s": samples}, A, lo, hi, col_lo, col_hi, time_limit_s=30)
        assert result.solved, (str(f), result.status)
        exact = robustness_signal(spec, {"s": result.point[samples]})[0]
        assert exact == pytest.approx(result.best, abs=1e-6), str(f)  # r is exact at the optimum
        assert result.bound == pytest.approx(result.best, abs=1e-6)
        if step is None:
            traces = np.stack([random_trace(rng, T) for _ in range(200)])
        else:  # random walks that keep the rows
            moves = rng.uniform(-step, step, (400, T, 2))
            moves[:, 0] = rng.uniform(-1.5, 1.5, (400, 2))
            traces = np.cumsum(moves, axis=1)
            traces = traces[np.all(np.abs(traces) <= 1.5, axis=(1, 2))]
        assert len(traces) > 50
        assert np.all(robustness_signal(spec, {"s": traces})[:, 0] <= result.bound + 1e-9), str(f)


def test_an_eventually_gains_the_reach_slack_and_an_always_does_not():
    samples, A, lo, hi, col_lo, col_hi = free_samples(T)
    inside = Spec.build("F[0,3] (s in B1)", signals=SIGNALS, sets=SETS)
    always = Spec.build("G[0,3] (s in B1)", signals=SIGNALS, sets=SETS)
    for spec, gain in ((inside, 0.05), (always, 0.0)):
        plain = robustness_bound(spec, {"s": samples}, A, lo, hi, col_lo, col_hi)
        slack = robustness_bound(spec, {"s": samples}, A, lo, hi, col_lo, col_hi, reach_slack=0.05)
        assert plain.bound == pytest.approx(0.5)  # the centre of B1, half its width
        assert slack.bound == pytest.approx(0.5 + gain)


def test_what_the_bound_cannot_encode_is_named():
    samples, A, lo, hi, col_lo, col_hi = free_samples(T)
    ball = Spec.build("F[0,3] (s in R)", signals=SIGNALS, sets={"R": Ball([0, 0], 1.0)})
    with pytest.raises(ValueError, match="Ball"):
        robustness_bound(ball, {"s": samples}, A, lo, hi, col_lo, col_hi)
    until = Spec.build("(s in B1) U[0,2] (s in B2)", signals=SIGNALS, sets=SETS)
    with pytest.raises(ValueError, match="not '.*U"):
        robustness_bound(until, {"s": samples}, A, lo, hi, col_lo, col_hi)
    with pytest.raises(ValueError, match="finite bounds"):
        robustness_bound(spec_of(random_formula(np.random.default_rng(0), 1)), {"s": samples}, A, lo, hi,
                         np.full(2 * T, -np.inf), col_hi)


@pytest.fixture(scope="module")
def four():
    """Four drones of map0 at 10 Hz (61 samples: small MILPs)."""
    doc = reach_avoid_mission(4, seed=1)
    doc["sample_rate"] = 10
    return FleetPlanner(mission_from_dict(doc), mode="R")


def test_no_plan_beats_a_drones_own_task_bound(four):
    plan = four.plan()
    params, ids = four.params(), [d.id for d in four.mission.drones]
    for dp in plan.drones:
        bound = four.own_task_bound(dp.id, time_limit_s=60)
        assert bound.solved and bound.binaries > 0
        assert plan.rho <= dp.rho_own <= bound.bound + 1e-9  # continuous-time lower bound <= upper bound
        # its best point is a trajectory of the class within the limits, whose samples score
        # at least the bound less the slack of its one Eventually
        _, offset, n_pv, n_q = four._layout[ids.index(dp.id)]
        z = plan.z.copy()
        z[offset : offset + n_pv + n_q] = bound.point
        paths = four.unpack(z, params)
        assert four._feasible(paths, tol=1e-6)  # HiGHS feasibility tolerances
        x = four.sampled_signals(paths)[dp.id]
        np.testing.assert_allclose(x, z[four._linear.samples[dp.id]], atol=1e-6)
        own = robustness_signal(four.own_specs[dp.id], {dp.id: x})[0]
        assert bound.best - bound.reach_slack - 1e-6 <= own <= bound.bound + 1e-9


def test_every_trajectory_within_the_limits_stays_in_the_reachable_bounds(four):
    rng = np.random.default_rng(3)
    params = four.params()
    for j, d in enumerate(four.mission.drones):
        P, V = four.candidates(j, params[6 * j : 6 * j + 3], params[6 * j + 3 : 6 * j + 6], rng)
        columns = four.pack_drone(P, V)  # (C, n_own): full-speed paths in every direction
        ws = four.mission.workspace
        X = four.samples_of(P, V)  # (C, S, 3)
        inside = np.all((ws.lo <= X) & (X <= ws.hi), axis=(1, 2))
        lo, hi = four._reachable(j)
        assert inside.sum() > 20
        assert np.all(columns[inside] >= lo - 1e-9) and np.all(columns[inside] <= hi + 1e-9)


def test_own_task_bound_refuses_an_unknown_drone(four):
    with pytest.raises(ValueError, match="no drone 'd9'"):
        four.own_task_bound("d9")


def test_a_bound_asked_to_stop_at_a_value_stops_at_a_point_that_reaches_it(four):
    drone = four.mission.drones[0].id
    full = four.own_task_bound(drone, time_limit_s=60)
    early = four.own_task_bound(drone, time_limit_s=60, stop_at=full.bound / 4)
    assert full.solved and early.status in ("Target for objective reached", "Optimal")
    assert full.bound / 4 <= early.best <= full.bound + 1e-9  # a point that reaches the target
    assert early.bound >= full.bound - 1e-9  # and a dual bound that is still an upper bound
