"""The fleet planner on small missions: satisfying, verified, within limits, replannable."""

import copy
import json
from pathlib import Path

import numpy as np
from scipy import sparse
import pytest
import yaml

from groundstation.examples import builtin_mission, reach_avoid_mission, varied_mission
from groundstation.mission import load_mission, mission_from_dict
from groundstation.plan_file import PlanFileError, read_plan, trajectories, write_plan, write_reference_csv
from groundstation.planner import DENSE_FACTOR, FleetPlanner, plan_with_fallback
from groundstation.stl import Spec
from groundstation.stl.trace import read_csv
from tests.groundstation.test_mission import GOOD


@pytest.fixture(scope="module")
def mission():
    return mission_from_dict(GOOD)  # d2 has its own v_max of 0.7 m/s


@pytest.fixture(scope="module")
def plan_r(mission):
    return FleetPlanner(mission, mode="R").plan()


def test_plan_satisfies_and_is_verified_in_continuous_time(mission, plan_r):
    assert plan_r.satisfied and plan_r.rho > 0.05
    assert plan_r.rho <= plan_r.rho_dense  # the reported value is the strictified lower bound
    # recompute the dense robustness independently from the trajectories
    t = np.linspace(0, mission.horizon, int(mission.horizon / mission.sample_period) * DENSE_FACTOR + 1)
    dense = {d.id: d.trajectory.sample(t)[0] for d in plan_r.drones}
    spec = Spec.build(mission.formula, signals={d.id: ("x", "y", "z") for d in mission.drones},
                      sets=mission.sets, period=mission.sample_period / DENSE_FACTOR)
    assert spec.robustness(dense) == pytest.approx(plan_r.rho_dense, abs=1e-9)
    for d, cfg in zip(plan_r.drones, mission.drones):
        assert np.all(d.v_used <= cfg.v_max + 1e-6) and np.all(d.a_used <= cfg.a_max + 1e-6)
        assert d.min_separation >= 0.2 + plan_r.rho - 1e-6
        assert mission.workspace.margin(dense[d.id]).min() >= 0
        assert np.all(d.tube > 0) and d.tube.shape == d.t.shape
        np.testing.assert_allclose(d.p[0], cfg.start)
    assert plan_r.drones[1].v_used.max() <= 0.7 + 1e-6  # per-drone override


def test_mode_b_stops_at_a_verified_plan(mission):
    plan = FleetPlanner(mission, mode="B").plan()
    assert plan.satisfied


def test_stop_and_go_rests_at_waypoints():
    doc = copy.deepcopy(GOOD)
    # At rest at every waypoint a 1 s segment moves at most a_max T² √3/10 = 0.35 m at
    # a_max = 2 m/s², so this drone starts within reach of the goal.
    doc.update(trajectory="stop-and-go", separation=0.1, limits={"v_max": 0.751, "a_max": 2.0},
               drones=[{"id": "d1", "start": [1.2, 1.2, 1.75]}])
    plan = FleetPlanner(mission_from_dict(doc)).plan()
    assert plan.satisfied
    np.testing.assert_allclose(plan.drones[0].trajectory.velocities, 0.0)


def test_infeasible_mission_is_reported_not_satisfying():
    doc = copy.deepcopy(GOOD)
    doc.update(horizon=2.0, spec="forall d: F[0,2] (d in goal)")  # 3 m away at 0.75 m/s
    plan = FleetPlanner(mission_from_dict(doc)).plan()
    assert not plan.satisfied and plan.rho < 0
    assert "goal" in plan.decided_by[-1][0]


def test_an_unsatisfied_plan_is_tried_with_the_other_solver_and_the_better_kept(mission):
    doc = copy.deepcopy(GOOD)
    doc.update(horizon=2.0, spec="forall d: F[0,2] (d in goal)")  # unsatisfiable: both solvers fail
    heard = []
    planner, plan = plan_with_fallback(mission_from_dict(doc), say=heard.append)
    assert heard[0].startswith("slp-joint did not satisfy the spec (robustness -") and heard[0].endswith("trying slp-blocks")
    assert heard[1].startswith("slp-blocks: robustness -") and "(NOT satisfied); keeping the plan of slp-" in heard[1]
    kept = heard[1].rsplit(" ", 1)[1]
    assert planner.solver == kept and not plan.satisfied
    other = FleetPlanner(mission_from_dict(doc), solver="slp-joint" if kept == "slp-blocks" else "slp-blocks").plan()
    assert plan.score >= other.score
    heard.clear()  # a satisfying first plan is kept without a second solve
    planner, plan = plan_with_fallback(mission, mode="B", say=heard.append)
    assert plan.satisfied and heard == [] and planner.solver == "slp-joint"


@pytest.mark.parametrize("solver", ["slp-joint", "slp-blocks"])
def test_replan_keeps_the_past_and_reaches_the_goal(mission, plan_r, solver):
    planner = FleetPlanner(mission, mode="R", solver=solver)
    now = np.array([d.trajectory.sample(np.array([2.0]))[0][0] for d in plan_r.drones])
    now += [[0.03, -0.02, 0.0], [0.0, 0.02, -0.02]]  # the drones drifted a little
    vel = np.array([d.trajectory.velocities[2] for d in plan_r.drones])
    again = planner.replan(plan_r, 2.0, now, vel)
    assert again.satisfied
    for old, new in zip(plan_r.drones, again.drones):
        np.testing.assert_allclose(new.trajectory.waypoints[:2], old.trajectory.waypoints[:2])
    np.testing.assert_allclose([d.trajectory.waypoints[2] for d in again.drones], now)
    with pytest.raises(ValueError, match="waypoint time"):
        planner.replan(plan_r, 2.5, now)


def test_plan_file_round_trip(tmp_path, plan_r):
    write_plan(plan_r, tmp_path / "plan.json")
    doc = read_plan(tmp_path / "plan.json")
    assert doc["robustness"]["rho"] == plan_r.rho and doc["robustness"]["satisfied"]
    for d, tr in zip(plan_r.drones, trajectories(doc).values()):
        t = np.linspace(0, 6, 37)
        np.testing.assert_allclose(tr.sample(t)[0], d.trajectory.sample(t)[0], atol=1e-12)
    write_reference_csv(plan_r, tmp_path / "ref.csv")
    trace = read_csv(tmp_path / "ref.csv")
    assert trace.components["d1"] == ("x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az")
    np.testing.assert_allclose(trace.signals["d2"][:, :3], plan_r.drones[1].p, atol=1e-6)


@pytest.mark.parametrize("corrupt, words", [
    (lambda d: d.update(version=99), "version"),
    (lambda d: d.update(schema="other"), "schema"),
    (lambda d: d["drones"][0]["reference"].update(p_m=[[0, 0]]), "drones.0.reference.p_m"),
    (lambda d: d["drones"][0]["reference"]["t_s"].__setitem__(3, float("nan")), "NaN"),
    (lambda d: d["drones"][0].pop("tube_m"), "missing key 'tube_m'"),
])
def test_corrupt_plan_files_are_rejected(tmp_path, plan_r, corrupt, words):
    write_plan(plan_r, tmp_path / "plan.json")
    doc = json.loads((tmp_path / "plan.json").read_text())
    corrupt(doc)
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    with pytest.raises(PlanFileError, match=words):
        read_plan(tmp_path / "bad.json")


def test_builtin_mission_plans():
    assert FleetPlanner(builtin_mission("reach-avoid-2"), mode="B").plan().satisfied


@pytest.mark.parametrize("solver", ["slp-joint", "slp-blocks", "ipopt"])
def test_every_solver_satisfies_the_mission(mission, solver, tmp_path):
    plan = FleetPlanner(mission, mode="R", solver=solver).plan()
    assert plan.satisfied and plan.rho > 0.05, plan.status
    assert plan.status.startswith(solver) or solver == "ipopt", plan.status
    write_plan(plan, tmp_path / "plan.json")
    doc = json.loads((tmp_path / "plan.json").read_text())
    # the sequential LP works on the exact robustness: no smooth value to report
    assert (doc["robustness"]["rho_smooth"] is None) == (solver != "ipopt")
    read_plan(tmp_path / "plan.json")


def test_sequential_lp_never_lowers_the_robustness(mission):
    from groundstation import sequential_lp

    planner = FleetPlanner(mission, mode="R")
    params = planner.params()
    z0 = planner.pack(planner.initial_paths(params, np.random.default_rng(0)))
    offset = np.asarray(planner._g_offset(params)).ravel()
    result = sequential_lp.maximize(planner._linear, z0, z_lb=planner._z_lb, z_ub=planner._z_ub,
                                    g_lo=planner._g_lb - offset, g_hi=planner._g_ub - offset)
    assert np.all(np.diff(result.history[1:]) >= 0) and result.iterations > 1
    assert result.rho == pytest.approx(planner._linear.robustness(result.z))
    assert planner._feasible(planner.unpack(result.z, params))  # limits and recursion hold


def test_unknown_solver_and_mode_are_named(mission):
    with pytest.raises(ValueError, match="solver"):
        FleetPlanner(mission, solver="snopt")
    with pytest.raises(ValueError, match="mode"):
        FleetPlanner(mission, mode="X")


BALL_GOAL = {  # a concave atom (inside a ball): its bound holds only in a trust region
    "name": "ball", "period": 1.0, "sample_rate": 20, "horizon": 6.0,
    "workspace": {"min": [-2, -2, 0], "max": [2, 2, 2]}, "limits": {"v_max": 0.75, "a_max": 1.0},
    "sets": {"goal": {"ball": {"center": [1.2, 1.2, 1.0], "radius": 0.4}},
             "unsafe": {"box": {"min": [-0.5, -0.5, 0], "max": [0.5, 0.5, 1.5]}}},
    "drones": [{"id": "d1", "start": [-1.5, -1.0, 1.0]}],
    "spec": "G[0,6] !(d1 in unsafe) & F[2,6] (d1 in goal)",
}


@pytest.mark.parametrize("which", ["fixture", "builtin", "ball"])
def test_deviations_within_the_tubes_keep_the_spec(plan_r, which):
    """Every drone pushed to the corners of its tube (random signs per axis, the tube of the
    reference rule: the smaller neighbour between samples) at every dense instant: the exact
    robustness there stays positive."""
    plan = {"fixture": lambda: plan_r, "builtin": lambda: FleetPlanner(builtin_mission("reach-avoid-2")).plan(),
            "ball": lambda: FleetPlanner(mission_from_dict(BALL_GOAL)).plan()}[which]()
    assert plan.satisfied
    m = plan.mission
    t = np.linspace(0, m.horizon, int(round(m.horizon / m.sample_period)) * DENSE_FACTOR + 1)
    spec = Spec.build(m.formula, signals={d.id: ("x", "y", "z") for d in m.drones}, sets=m.sets,
                      period=m.sample_period / DENSE_FACTOR)
    k = np.minimum(np.arange(t.size) // DENSE_FACTOR, len(plan.drones[0].t) - 2)
    rng = np.random.default_rng(0)
    widths = {d.id: np.minimum(d.tube[k], d.tube[k + 1]) for d in plan.drones}
    assert min(float(np.median(w)) for w in widths.values()) > plan.rho / (2 * np.sqrt(3))  # wider than uniform
    for _ in range(30):
        flown = {d.id: d.trajectory.sample(t)[0] + widths[d.id][:, None] * rng.choice([-1.0, 1.0], (t.size, 3))
                 for d in plan.drones}
        assert spec.robustness(flown) > 0


def test_target_rho_tries_further_starts_for_a_wider_margin():
    # map0, 2 drones, start set 7 as the SITL benchmark writes it (YAML: sets sorted by name,
    # which orders the initial guesses): the first start ends in a local optimum at ρ = 0.0375
    m = mission_from_dict(yaml.safe_load(yaml.safe_dump(reach_avoid_mission(2, seed=7))))
    first = FleetPlanner(m).plan()
    assert first.satisfied and first.rho < 0.1 and first.starts == 1
    wider = FleetPlanner(m, target_rho=0.1).plan()
    assert wider.rho >= 0.1 and wider.starts > 1


def test_a_spent_time_budget_starts_nothing_more_and_says_so(mission):
    # an unreachable target keeps the planner starting again, until its budget is spent
    unbounded = FleetPlanner(mission, target_rho=10.0, max_starts=3).plan()
    assert unbounded.starts == 3 and "time budget" not in unbounded.status
    budgeted = FleetPlanner(mission, target_rho=10.0, max_starts=3, time_budget_s=1e-3).plan()
    assert budgeted.starts == 1 and "time budget of 0.001 s spent after 1 start(s)" in budgeted.status
    assert np.isfinite(budgeted.rho)  # the best plan so far, verified like any other
    ipopt = FleetPlanner(mission, solver="ipopt", target_rho=10.0, max_starts=3, time_budget_s=1e-3).plan()
    assert ipopt.starts == 1 and ipopt.status.startswith("User_Requested_Stop; time budget")


@pytest.mark.parametrize("name", ["time_limit_s", "time_budget_s"])
@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_bad_time_limits_are_named(mission, name, bad):
    with pytest.raises(ValueError, match=name):
        FleetPlanner(mission, **{name: bad})


def test_the_planning_problem_grows_linearly_with_the_horizon():
    # the sample maps are sparse (two waypoints per sample): a dense map made the build
    # quadratic in the horizon (2 GB for 10 minutes at 20 Hz)
    doc = copy.deepcopy(GOOD)
    sizes = {}
    for horizon in (20.0, 80.0):
        doc["horizon"] = horizon
        planner = FleetPlanner(mission_from_dict(doc))
        assert sparse.issparse(planner._A_p) and planner._A_p.nnz <= 2 * planner._A_p.shape[0]
        sizes[horizon] = (planner._A_p.nnz, planner._D_p.nnz, planner._linear.J.nnz)
    assert all(big <= 4.2 * small for small, big in zip(sizes[20.0], sizes[80.0])), sizes


@pytest.mark.parametrize("bad", [-0.1, float("nan"), float("inf")])
def test_bad_target_rho_is_named(mission, bad):
    with pytest.raises(ValueError, match="target_rho"):
        FleetPlanner(mission, target_rho=bad)


@pytest.mark.parametrize("trajectory", ["free-velocity", "stop-and-go"])
def test_a_drone_may_start_on_the_workspace_floor(trajectory):
    doc = reach_avoid_mission(2, seed=0, trajectory=trajectory)
    doc["drones"][0]["start"] = [1.75, 1.75, 0.0]  # on the floor, under the goal
    doc["horizon"], doc["spec"] = 6.0, "forall d: F[0,6] (d in goal)"
    planner = FleetPlanner(mission_from_dict(doc), mode="R")
    plan = planner.plan()
    assert "LP failed" not in plan.status and "violated" not in plan.status, plan.status
    assert plan.drones[0].rho_own > 0
    t = np.linspace(0, 6, 6001)
    for d in plan.drones:  # inside the workspace all along, not only at the samples
        p, _, _ = d.trajectory.sample(t)
        assert np.all(p >= planner.mission.workspace.lo - 1e-9) and np.all(p <= planner.mission.workspace.hi + 1e-9)


def test_no_trajectory_within_the_planners_constraints_leaves_the_workspace_between_samples():
    """The per-sample workspace margins: over every trajectory the LPs may pick (limits and
    the margined sample bounds), the furthest a drone gets towards a wall at any instant
    between samples (10 × the rate; LPs by HiGHS) is still inside."""
    from scipy.optimize import linprog

    planner = FleetPlanner(mission_from_dict(reach_avoid_mission(1, seed=0)), mode="R")
    ws, K = planner.mission.workspace, planner.K
    g0 = np.asarray(planner._g_offset(planner.params())).ravel()
    J = planner._linear.J
    eq = planner._g_lb == planner._g_ub
    A_eq, b_eq = J[eq], planner._g_lb[eq] - g0[eq]
    A_ub = sparse.vstack([J[~eq], -J[~eq]])
    b_ub = np.concatenate([planner._g_ub[~eq] - g0[~eq], -(planner._g_lb[~eq] - g0[~eq])])
    bounds = list(zip(planner._z_lb, planner._z_ub))
    p0 = np.asarray(planner.mission.drones[0].start)
    D_p, D_v = planner._D_p.toarray(), planner._D_v.toarray()  # dense positions = D_p [p0; P] + D_v [0; V]
    for axis, sign in ((0, 1.0), (2, -1.0)):  # towards the east wall, and the floor
        for i in range(3, D_p.shape[0], 7):
            c = np.zeros(J.shape[1])
            c[axis * K : (axis + 1) * K] = D_p[i, 1:]  # waypoints 1..K of this axis
            c[3 * K + axis * K : 3 * K + (axis + 1) * K] = D_v[i, 1:]  # their velocities
            res = linprog(-sign * c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq, bounds=bounds, method="highs")
            assert res.status == 0
            furthest = D_p[i, 0] * p0[axis] + c @ res.x
            assert ws.lo[axis] - 1e-9 <= furthest <= ws.hi[axis] + 1e-9, (axis, i, furthest)


def test_progress_tells_the_iteration_the_best_robustness_and_the_start(mission):
    seen = []
    plan = FleetPlanner(mission, mode="B", max_starts=3, progress=lambda *a: seen.append(a)).plan()
    assert plan.satisfied and seen
    assert all(len(a) == 5 and 1 <= a[3] <= a[4] == 3 for a in seen)
    assert [a[0] for a in seen if a[3] == 1][0] >= 0 and seen[-1][2] == max(a[2] for a in seen)


def test_initial_guesses_stay_inside_the_workspace_and_a_patrol_is_flown():
    """A candidate that leaves the workspace never wins the initial guess (the first LP from it
    may be infeasible), and patrols (G[0,90] F[0,20] of two boxes 17 m apart, at 2.5 m/s) get
    a satisfying plan from the candidates that tour between them."""
    doc = varied_mission(17)
    assert doc["spec"].count("G[0,9") == 4 and len(doc["drones"]) == 2  # two drones, two patrols each
    planner = FleetPlanner(mission_from_dict(doc), mode="B", time_limit_s=60)
    params = planner.params()
    z0 = planner.pack(planner.initial_paths(params, np.random.default_rng(0)))
    assert np.all(z0 >= planner._z_lb - 1e-9) and np.all(z0 <= planner._z_ub + 1e-9)
    plan = planner.plan()
    assert plan.satisfied, plan.status


def test_a_mission_whose_candidates_overshoot_the_walls_starts_inside_the_workspace():
    """Four drones, 60 s, 100 m, buildings, rooftop deliveries and patrols (urban-4.yaml):
    candidates that overshoot the workspace once outscored those inside (whose robustness
    was lower still), and the joint LP's first step from such a guess was infeasible."""
    planner = FleetPlanner(load_mission(Path(__file__).with_name("urban-4.yaml")), mode="R",
                           solver="slp-joint", max_starts=1, max_iter=3)
    params = planner.params()
    z0 = planner.pack(planner.initial_paths(params, np.random.default_rng(0)))
    assert np.all(z0 >= planner._z_lb - 1e-9) and np.all(z0 <= planner._z_ub + 1e-9)
    plan = planner.plan()
    assert "LP failed" not in plan.status and "violated" not in plan.status, plan.status


def test_a_wall_across_the_workspace_is_flown_over():
    """A 100 × 10 × 45 m no-fly block across a 100 m workspace (the dissertation's rural case,
    3 drones, 2 minutes, 2 m apart): candidates through it end in local optima inside it;
    those that cruise over it give a satisfying plan."""
    def box(lo, hi):
        return {"box": {"min": lo, "max": hi}}

    doc = {
        "name": "rural-3", "frame": "enu", "period": 1.0, "sample_rate": 10, "horizon": 120.0,
        "workspace": {"min": [0, 0, 0], "max": [100, 100, 100]}, "limits": {"v_max": 5.0, "a_max": 2.0},
        "separation": 2.0, "trajectory": "free-velocity",
        "sets": {"block": box([0, 45, 0], [100, 55, 45]), "field_a": box([10, 80, 5], [20, 90, 15]),
                 "field_b": box([45, 85, 5], [55, 95, 15]), "field_c": box([80, 80, 5], [90, 90, 15]),
                 "base": box([40, 2, 0], [60, 12, 10])},
        "drones": [{"id": f"d{i + 1}", "start": [45.0 + 5 * i, 5.0, 2.0]} for i in range(3)],
        "spec": "(forall d: G[0,120] !(d in block)) & F[0,60] G[0,5] (d1 in field_a) & "
                "F[0,60] G[0,5] (d2 in field_b) & F[0,60] G[0,5] (d3 in field_c) & (forall d: F[80,120] (d in base))",
    }
    planner = FleetPlanner(mission_from_dict(doc), mode="B", time_limit_s=60)
    assert planner._cruise_altitude(planner.own_specs["d1"]) == pytest.approx(50.0)
    assert planner.plan().satisfied
    map0 = FleetPlanner(mission_from_dict(reach_avoid_mission(2, seed=0)))
    assert map0._cruise_altitude(map0.own_specs["d1"]) is None  # map0's box can be flown round
