"""What each of a mission's sets is for, read from its spec: no-fly, goal, patrol or keep-in.

A set only ever asked to be left (under an odd number of negations) is a **no-fly** set.
Otherwise its positive occurrences decide, the first that applies:

* **patrol**: under an Eventually that is itself under an Always (``G F (d in S)``: visited
  again and again), or the right side of an Until under an Always;
* **goal**: under an Eventually (``F (d in S)``), or the right side of an Until;
* **keep-in**: under an Always only (``G (d in S)``), or the left side of an Until;
* **other**: outside every temporal operator (a condition at t = 0).

The roles only choose how sets are drawn (plots, the flight log's 3-D scene, QGC fences use
the no-fly sets); the planner reads the spec itself.
"""

from __future__ import annotations

from groundstation.mission import Mission
from groundstation.stl.syntax import Always, Eventually, Formula, Implies, InSet, Not, Until

ROLES = ("no-fly", "goal", "patrol", "keep-in", "other")
POSITIVE_PRECEDENCE = ("patrol", "goal", "keep-in", "other")  # a set asked for in several ways
ROLE_RGB = {  # matplotlib's tab:red, tab:green, tab:blue, tab:gray, tab:purple
    "no-fly": (0.839, 0.153, 0.157), "goal": (0.173, 0.627, 0.173), "patrol": (0.122, 0.467, 0.706),
    "keep-in": (0.498, 0.498, 0.498), "other": (0.580, 0.404, 0.741)}


def set_polarities(f: Formula, negated: bool = False, out: dict | None = None) -> dict[str, set[bool]]:
    """Set name -> the polarities (True = under an odd number of negations) it appears with."""
    out = {} if out is None else out
    if isinstance(f, InSet):
        out.setdefault(f.set_name, set()).add(negated)
    elif isinstance(f, Not):
        set_polarities(f.arg, not negated, out)
    elif isinstance(f, Implies):
        set_polarities(f.left, not negated, out)
        set_polarities(f.right, negated, out)
    else:
        for c in f.children():
            set_polarities(c, negated, out)
    return out


def no_fly_sets(mission: Mission) -> dict:
    """Sets that the spec only ever asks drones to stay out of."""
    pol = set_polarities(mission.spec.formula)
    return {name: mission.sets[name] for name, p in pol.items() if p == {True}}


def _positive_roles(f: Formula, negated: bool, ops: str, out: dict[str, set[str]]) -> None:
    """Collect, per set, the roles of its positive occurrences; ``ops``: the temporal
    operators above ``f``, outermost first ("G", "F")."""
    if isinstance(f, InSet):
        if not negated:
            eventually_under_always = "G" in ops and "F" in ops[ops.index("G"):]
            out.setdefault(f.set_name, set()).add(
                "patrol" if eventually_under_always else
                "goal" if "F" in ops else "keep-in" if "G" in ops else "other")
    elif isinstance(f, Not):
        _positive_roles(f.arg, not negated, ops, out)
    elif isinstance(f, Implies):
        _positive_roles(f.left, not negated, ops, out)
        _positive_roles(f.right, negated, ops, out)
    elif isinstance(f, Until):
        _positive_roles(f.left, negated, ops + "G", out)
        _positive_roles(f.right, negated, ops + "F", out)
    elif isinstance(f, (Always, Eventually)):
        _positive_roles(f.arg, negated, ops + ("G" if isinstance(f, Always) else "F"), out)
    else:
        for c in f.children():
            _positive_roles(c, negated, ops, out)


def set_roles(mission: Mission) -> dict[str, str]:
    """Set name -> its role (one of :data:`ROLES`), for every set of the mission (a set the
    spec never mentions is "other")."""
    positive: dict[str, set[str]] = {}
    _positive_roles(mission.spec.formula, False, "", positive)
    no_fly = no_fly_sets(mission)
    roles = {}
    for name in mission.sets:
        found = positive.get(name, set())
        roles[name] = "no-fly" if name in no_fly else next((r for r in POSITIVE_PRECEDENCE if r in found), "other")
    return roles
