"""Block-coordinate ascent: blocks match the fleet's model, every step keeps the constraints
and never lowers the exact robustness."""

import numpy as np
import pytest

from groundstation import block_ascent
from groundstation.examples import reach_avoid_mission
from groundstation.mission import mission_from_dict
from groundstation.planner import JOINT_MAX_DRONES, FleetPlanner


@pytest.fixture(scope="module")
def planner():
    return FleetPlanner(mission_from_dict(reach_avoid_mission(6, seed=3)), mode="R", solver="slp-blocks")


def start(planner, seed=0):
    params = planner.params()
    z0 = planner.pack(planner.initial_paths(params, np.random.default_rng(seed)))
    offset = np.asarray(planner._g_offset(params)).ravel()
    full = (planner._z_lb, planner._z_ub, planner._g_lb - offset, planner._g_ub - offset)
    return params, z0, full


def test_a_block_is_the_fleet_model_restricted_to_its_drones(planner):
    _, z, _ = start(planner)
    blocks = planner._blocks
    fleet_signals = planner._linear.signals(z)
    for j in range(len(blocks.ids)):
        block = blocks.block((j,))
        local = block.model.signals(block.local(z))
        assert set(local) == set(blocks.ids)  # separation: every other drone is a neighbour
        for name, x in local.items():
            np.testing.assert_array_equal(x, fleet_signals[name])
        touching = blocks.touching((j,))
        assert block.value(z) == pytest.approx(blocks.conjunct_values(z, touching).min())
    # the fleet's robustness is the least of its conjuncts'
    all_values = blocks.conjunct_values(z, range(len(blocks.conjuncts)))
    assert all_values.min() == pytest.approx(planner._linear.robustness(z))
    # a block over some of the conjuncts holds only the drones those mention
    own = [k for k in blocks.touching((0,)) if blocks.conjunct_drones(k) == [0]]
    assert list(blocks.block((0,), own).model.samples) == [blocks.ids[0]]


def feasible(planner, z, full, tol=1e-6) -> bool:
    z_lb, z_ub, g_lo, g_hi = full
    g = planner._linear.J @ z
    return bool(np.all(g >= g_lo - tol) and np.all(g <= g_hi + tol)  # limits, recursion, samples
                and np.all(z >= z_lb - tol) and np.all(z <= z_ub + tol))  # workspace


def test_ascent_makes_a_start_feasible(planner):
    params, _, full = start(planner)
    paths = planner.initial_paths(params, np.random.default_rng(0))
    P, V = planner.candidates(0, params[:3], params[3:6], np.random.default_rng(0))
    ws = planner.mission.workspace
    X = planner.samples_of(P, V)
    leaving = np.flatnonzero(((X < ws.lo) | (X > ws.hi)).any(axis=(1, 2)))
    paths[0] = (P[leaving[0]], V[leaving[0]])  # the first drone on a candidate that leaves the workspace
    z0 = planner.pack(paths)
    assert not feasible(planner, z0, full)
    result = block_ascent.ascend(planner._blocks, z0, full, feasible0=False,
                                 restarts=planner._drone_restarts(params))
    assert result.feasible and feasible(planner, result.z, full) and result.rho > 0


def test_ascent_keeps_every_constraint_and_never_lowers_the_robustness(planner):
    from groundstation import sequential_lp

    params, z0, full = start(planner, seed=1)
    z_lb, z_ub, g_lo, g_hi = full
    # a feasible start, far from optimal: one joint LP from the initial guess
    z1 = sequential_lp.maximize(planner._linear, z0, z_lb=z_lb, z_ub=z_ub, g_lo=g_lo, g_hi=g_hi,
                                max_iter=1, feasible0=False).z
    assert feasible(planner, z1, full)
    rho1 = planner._linear.robustness(z1)
    result = block_ascent.ascend(planner._blocks, z1, full, restarts=planner._drone_restarts(params))
    assert result.rho > rho1 and result.history[0] == pytest.approx(rho1)
    assert np.all(np.diff(result.history) >= 0)
    assert result.rho == pytest.approx(planner._linear.robustness(result.z))
    assert feasible(planner, result.z, full)


def test_blocks_plan_in_mode_B_and_are_verified():
    mission = mission_from_dict(reach_avoid_mission(8, seed=0))
    planner = FleetPlanner(mission, mode="B")
    assert planner.slp_variant == "blocks"  # above JOINT_MAX_DRONES
    plan = planner.plan()
    assert plan.satisfied and plan.status.startswith("slp-blocks: accepted"), plan.status
    for d in plan.drones:
        assert np.all(d.v_used <= 0.751 + 1e-6) and np.all(d.a_used <= 1.0 + 1e-6)
        assert d.min_separation >= 0.2


def test_slp_runs_the_joint_lp_on_small_fleets():
    small = FleetPlanner(mission_from_dict(reach_avoid_mission(JOINT_MAX_DRONES, seed=0)))
    assert small.slp_variant == "joint"
    forced = FleetPlanner(mission_from_dict(reach_avoid_mission(2, seed=0)), solver="slp-blocks")
    assert forced.slp_variant == "blocks"
    with pytest.raises(ValueError, match="solver must be one of"):
        FleetPlanner(mission_from_dict(reach_avoid_mission(2, seed=0)), solver="blocks")


def test_stacked_conjuncts_score_and_bound_like_the_conjuncts_one_by_one(planner):
    """A block strings its separations together in time (one formula instead of one per
    neighbour); its exact robustness and its linear bound are those of the conjuncts kept apart."""
    from groundstation.sequential_lp import LinearModel
    from groundstation.stl import And, Spec

    _, z, _ = start(planner)
    blocks = planner._blocks
    for group in [(2,), (0, 4)]:
        block = blocks.block(group)
        model = block.model
        assert any("dist" in str(part.spec.formula) for part in model.stacked)  # (and two drones' avoidance)
        conjuncts = [blocks.conjuncts[k][0] for k in blocks.touching(group)]
        apart = LinearModel(Spec.build(And(tuple(conjuncts)), signals=planner._linear.spec.signals,
                                       sets=blocks.sets, period=blocks.period),
                            model.samples, model.J, model.defining_rows, model.trust, model.domain)
        rng = np.random.default_rng(len(group))
        zb = block.local(z)
        points = zb + rng.normal(0, 0.3, (6, zb.size))
        np.testing.assert_allclose(model.robustness(points), apart.robustness(points), atol=1e-12)
        for step in (0.0, 0.2):
            bound, bound_apart = model.minorant(model.trace(zb), step), apart.minorant(apart.trace(zb), step)
            assert bound.bound(model.trace(zb)) == pytest.approx(model.robustness(zb))
            for p in points:
                assert bound.bound(model.trace(p)) == pytest.approx(bound_apart.bound(apart.trace(p)))


def test_a_linear_model_refuses_clashing_or_missing_parts(planner):
    from groundstation.sequential_lp import LinearModel

    model = planner._blocks.block((1,)).model
    part = model.stacked[0]
    clash = type(part)(part.spec, {planner._blocks.ids[0]: next(iter(part.views.values()))})
    with pytest.raises(ValueError, match="taken"):
        LinearModel(model.spec, model.samples, model.J, model.defining_rows, model.trust, stacked=(clash,))
    with pytest.raises(ValueError, match="needs a spec"):
        LinearModel(None, model.samples, model.J, model.defining_rows, model.trust)


def test_the_lp_solver_writes_nothing_to_stdout():
    import subprocess
    import sys

    code = ("import numpy as np; from scipy import sparse; from groundstation.sequential_lp import _LP; "
            "lp = _LP(np.array([-1.0]), np.zeros(1), np.full(1, 2.0), sparse.csr_matrix(np.ones((1, 1))), "
            "np.full(1, -np.inf), np.ones(1), time_limit=None); print(lp.solve()[0])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[1.]"
    # and a process without a stdout (a daemon's closed fd 1) still gets its LPs solved
    closed = "import os, sys; os.close(1); sys.stdout = sys.stderr; " + code
    err = subprocess.run([sys.executable, "-c", closed], capture_output=True, text=True, check=True).stderr
    assert err.strip() == "[1.]"


def test_the_lp_time_limit_counts_from_the_lp_not_from_the_first_one():
    from scipy import sparse

    from groundstation.sequential_lp import _LP

    rng = np.random.default_rng(0)
    n, m = 100, 1000
    args = (-np.ones(n), -np.ones(n), np.ones(n), sparse.csr_matrix(rng.normal(size=(m, n))),
            np.full(m, -np.inf), np.ones(m))
    for _ in range(10_000):  # until HiGHS's clock of this thread's instance is past 0.5 s
        lp = _LP(*args)
        assert lp.solve()[1] == "Optimal"
        if lp.h.getRunTime() > 0.5:
            break
    assert lp.h.getRunTime() > 0.5
    assert _LP(*args, time_limit=0.4).solve()[1] == "Optimal"
