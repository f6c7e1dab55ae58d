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
    params, z0, full = start(planner)
    assert not feasible(planner, z0, full)  # this start set's initial guess leaves the workspace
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
