r"""A floor under the plan's robustness tubes: room for the onboard controller.

The planner's tube (:meth:`groundstation.planner.FleetPlanner.tubes`) lets drone d deviate
by τ_d = v_r / L_r − step from its reference at each atom instance of margin v_r, where L_r
is the atom's change per metre of per-axis deviation of the drones it sees. A tube of at
least r_d for every drone therefore needs every atom instance the robustness depends on to
have a margin v_r ≥ Σ_d L_r,d (r_d + step). That is the same as the spec being satisfied
with every *literal* (an atom or a negated atom) tightened by that constant:

* ``d in S`` by Σ L (r_d + step) (a box shrunk, a ball's radius and a polytope's faces moved
  in; negated: the set grown), ``d.z >= v`` by r_d + step, ``dist(d, e) >= s`` by
  √3 (r_d + r_e + 2 step);

so the planner maximises the robustness of the *floored* spec (:func:`floored_mission`): a
positive value certifies the floor, and where it cannot be met the deciding chain names
the drone, the time and the atom that binds. Per-atom constants L: 1 for box faces and
comparisons, the face's |a|₁ for polytope faces, √3 per drone for balls and distances (the
tube's own constants). Frame ENU, metres.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from groundstation.mission import Mission
from groundstation.stl.sets import Ball, Box, Complement, Polytope, Set
from groundstation.stl.spec import Spec
from groundstation.stl.syntax import (
    Always, And, Compare, Constant, Distance, Eventually, Formula, Implies, InSet, Not, Or, Until,
)

POSITION = ("x", "y", "z")


class TubeFloorError(ValueError):
    """The floor cannot be expressed (a set narrower than the floor); the message names it."""


def offset_set(s: Set, by_m: float, name: str) -> Set:
    """The set whose margin is ``s``'s minus ``by_m`` (by_m < 0: plus), per metre of ∞-norm
    deviation scaled as the tube does (box faces 1, polytope faces |a|₁, balls √dim)."""
    if isinstance(s, Complement):
        return Complement(offset_set(s.inner, -by_m, name))
    if isinstance(s, Box):
        lo, hi = s.lo + by_m, s.hi - by_m
        if np.any(hi <= lo):
            raise TubeFloorError(f"set {name!r} is narrower than the tube floor asks "
                                 f"({2 * by_m:.3f} m across): lower the floor or widen the set")
        return Box(lo, hi)
    if isinstance(s, Polytope):
        return Polytope(s.A, s.b - by_m * np.abs(s.A).sum(axis=1))
    if isinstance(s, Ball):
        radius = s.radius - by_m * math.sqrt(s.dim)
        if radius <= 0:
            raise TubeFloorError(f"set {name!r} (a ball of radius {s.radius:g} m) is smaller than the "
                                 f"tube floor asks: lower the floor or widen the set")
        return Ball(s.center, radius)
    raise TubeFloorError(f"set {name!r}: no tube floor for a {type(s).__name__}")


class _Floor:
    """Rewrites a grounded formula with its literals tightened; new sets are collected."""

    def __init__(self, sets: dict[str, Set], floors: dict[str, float], step_m: float) -> None:
        self.sets, self.floors, self.step = dict(sets), floors, step_m

    def _room(self, signal: str) -> float:
        return self.floors.get(signal, 0.0) + self.step

    def tighten(self, f: Formula, positive: bool = True) -> Formula:
        t = self.tighten
        sign = 1.0 if positive else -1.0
        if isinstance(f, Constant):
            return f
        if isinstance(f, InSet):
            by = sign * self._room(f.signal)
            name = f"{f.set_name}@{'-' if by > 0 else '+'}{abs(by):.6f}"
            if name not in self.sets:
                self.sets[name] = offset_set(self.sets[f.set_name], by, f.set_name)
            return replace(f, set_name=name)
        if isinstance(f, Compare):
            by = sign * self._room(f.signal)
            return replace(f, value=f.value + (by if f.op in (">=", ">") else -by))
        if isinstance(f, Distance):
            by = sign * math.sqrt(3) * (self._room(f.a) + self._room(f.b))
            return replace(f, value=max(0.0, f.value + (by if f.op in (">=", ">") else -by)))
        if isinstance(f, Not):
            return replace(f, arg=t(f.arg, not positive))
        if isinstance(f, (And, Or)):
            return replace(f, args=tuple(t(a, positive) for a in f.args))
        if isinstance(f, Implies):
            return replace(f, left=t(f.left, not positive), right=t(f.right, positive))
        if isinstance(f, (Always, Eventually)):
            return replace(f, arg=t(f.arg, positive))
        if isinstance(f, Until):
            return replace(f, left=t(f.left, positive), right=t(f.right, positive))
        raise TubeFloorError(f"no tube floor for a {type(f).__name__} node (ground the formula first)")


def floored_mission(mission: Mission, floors_m: dict[str, float], step_m: float = 0.0) -> Mission:
    """The mission whose spec asks for tubes of at least ``floors_m[d]`` (metres) per drone.

    ``step_m``: the most a drone moves per axis between the planner's dense samples (its
    tubes subtract it too). The drones' ids, limits and workspace stay; only the formula,
    the sets (offset copies named ``<set>@-r`` / ``@+r``) and the spec change.
    """
    unknown = sorted(set(floors_m) - {d.id for d in mission.drones})
    if unknown:
        raise TubeFloorError(f"tube floor for unknown drones {unknown}")
    for vid, r in floors_m.items():
        if not (math.isfinite(r) and r >= 0):
            raise TubeFloorError(f"tube floor of {vid} must be a finite number >= 0 m, got {r!r}")
    rewrite = _Floor(mission.sets, floors_m, step_m)
    formula = rewrite.tighten(mission.spec.formula)
    spec = Spec.build(formula, signals={d.id: POSITION for d in mission.drones}, sets=rewrite.sets,
                      period=mission.sample_period)
    return mission.model_copy(update={"formula": formula, "sets": rewrite.sets, "spec": spec})
