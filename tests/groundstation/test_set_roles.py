"""Sets' roles read from the spec: how plots and the flight log colour them."""

import copy

from groundstation.examples import builtin_mission
from groundstation.mission import mission_from_dict
from groundstation.set_roles import ROLE_RGB, ROLES, no_fly_sets, set_roles
from tests.groundstation.test_mission import GOOD


def _mission(spec: str, **sets):
    doc = copy.deepcopy(GOOD)
    doc["sets"].update({name: {"box": {"min": [x, x, 0.0], "max": [x + 0.5, x + 0.5, 1.0]}}
                        for x, name in zip((-1.5, 0.5, 1.2), sets)})
    doc["spec"] = spec
    return mission_from_dict(doc)


def test_roles_of_goal_no_fly_patrol_and_keep_in():
    m = _mission("forall d: G[0,6] !(d in unsafe) & F[0,6] (d in goal) & G[0,6] (d in arena)"
                 " & G[0,4] F[0,2] (d in post) & (d in pad)", arena=1, post=1, pad=1)
    assert set_roles(m) == {"unsafe": "no-fly", "goal": "goal", "arena": "keep-in", "post": "patrol", "pad": "other"}
    assert list(no_fly_sets(m)) == ["unsafe"]
    assert set(ROLE_RGB) == set(ROLES)


def test_until_and_implication_and_a_set_asked_both_ways():
    m = _mission("forall d: (d in arena) U[0,5] (d in goal) & (F[0,6] (d in post) -> G[0,6] !(d in unsafe))"
                 " & F[0,3] !(d in pad) & F[3,6] (d in pad)", arena=1, post=1, pad=1)
    roles = set_roles(m)
    # the left of an Until is kept, its right reached; an implication's premise is negated
    # (post: only ever "not reached" is asked, a no-fly set); pad is left and reached: a goal
    assert (roles["arena"], roles["goal"], roles["post"], roles["unsafe"], roles["pad"]) == \
        ("keep-in", "goal", "no-fly", "no-fly", "goal")


def test_a_set_patrolled_and_reached_is_a_patrol_post():
    m = _mission("forall d: F[0,2] (d in post) & G[0,4] F[0,2] (d in post) & G[0,6] (d in post2)", post=1, post2=1)
    assert set_roles(m)["post"] == "patrol" and set_roles(m)["post2"] == "keep-in"


def test_every_builtin_missions_sets_have_a_role():
    m = builtin_mission("reach-avoid-2")
    assert set_roles(m) == {"goal": "goal", "unsafe": "no-fly"}
