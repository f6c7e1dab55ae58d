r"""Block-coordinate ascent of a fleet's exact robustness, a few drones at a time.

A fleet's spec is a conjunction of top-level conjuncts, each mentioning some drones (a
drone's own task; a pair's separation). The *block* of a group G of drones is the
conjunction of the conjuncts that mention a drone of G, as a function of G's variables
with every other drone's samples held fixed: a small linear model that
:func:`groundstation.sequential_lp.maximize` solves in a few milliseconds per LP, where
the whole fleet's LP takes hundreds.

Maximising one block never lowers the fleet's robustness ρ = min over conjuncts: the
conjuncts outside the block do not change, and those inside end at least at the block's
new value, which is at least its old one, which is at least the old ρ. So ascent is
monotone, like the joint SLP, and every plan it returns is scored exactly.

:func:`ascend` first optimises every drone once (hard LPs only, lowest value first,
against the drones before it only: prioritised planning, kept if it beats the start; mode B
skips the drones already above the margin), then works on the bottleneck — the
drone whose block attains ρ — with escape steps: alone; with the drones of the conjuncts
that decide its value (two drones too close to each other move together); from its own
new candidate paths (restarts cost one drone's LPs, not the fleet's); then with the
deciders of those drones, up to MAX_GROUP drones; until none of these gains.

A block holds only the conjuncts within NEAR_M of its least one or of violation (a pair of
drones far apart costs nothing); if a solution takes a left-out conjunct below the block's value, that
conjunct joins the block and it is solved again, so the result is judged on all of them.
Conjuncts of one shape ``G[a,b] ψ`` (a drone's separations from its neighbours) are strung
together into one (:class:`~groundstation.sequential_lp.Stacked`): one formula to bound
and score instead of one per neighbour.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from scipy import sparse

from groundstation import sequential_lp
from groundstation.sequential_lp import LinearModel, SLPResult, Stacked
from groundstation.stl import Always, And, Spec
from groundstation.stl.exact import robustness_at_start
from groundstation.stl.spec import steps
from groundstation.stl.syntax import Formula, is_temporal, rename_signals, signal_template, signals_of, top_conjuncts

Bounds = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # z_lb, z_ub, g_lo, g_hi
NEAR_M = 1.0  # m: a block holds the conjuncts within this of its least one, or of 0
MAX_GROUP = 4  # drones: the largest group the bottleneck is grown to


@dataclass
class Block:
    """The sub-problem of one group of drones.

    Attributes:
        group: indices of the drones that move.
        model: the linear model over [the group's variables, the neighbours' samples];
            the neighbours' samples are tied to constants by identity rows.
        own_cols: (n_own,) full-z indices of the group's variables (samples included).
        own_rows: full-J rows of the group's constraints (defining rows included).
        fixed_cols: full-z indices of the neighbours' samples.
    """

    group: tuple[int, ...]
    model: LinearModel
    own_cols: np.ndarray
    own_rows: np.ndarray
    fixed_cols: np.ndarray

    def local(self, z: np.ndarray) -> np.ndarray:
        return np.concatenate([z[self.own_cols], z[self.fixed_cols]])

    def bounds(self, z: np.ndarray, full: Bounds) -> Bounds:
        """The block's bounds at the fleet point z: the group's own, the neighbours' fixed."""
        z_lb, z_ub, g_lo, g_hi = full
        fixed = z[self.fixed_cols]
        free = np.full(fixed.size, np.inf)
        return (np.concatenate([z_lb[self.own_cols], -free]), np.concatenate([z_ub[self.own_cols], free]),
                np.concatenate([g_lo[self.own_rows], fixed]), np.concatenate([g_hi[self.own_rows], fixed]))

    def value(self, z: np.ndarray) -> float:
        """Exact sampled robustness of the block's conjuncts at the fleet point z."""
        return self.model.robustness(self.local(z))


class FleetBlocks:
    """Builds (once each) the blocks of a fleet's linear model.

    Args:
        fleet: the whole fleet's linear model (its samples keyed by drone id).
        ids: drone ids in drone order.
        columns: per drone, its full-z indices (waypoints, velocities, samples).
        rows: per drone, its full-J rows (recursion, limits, defining rows of its samples).
        sets, period: of the spec, to build the blocks' specs.
    """

    def __init__(self, fleet: LinearModel, ids: Sequence[str], columns: Sequence[np.ndarray],
                 rows: Sequence[np.ndarray], sets, period: float):
        self.fleet, self.ids = fleet, list(ids)
        self.columns, self.rows = list(columns), list(rows)
        self.sets, self.period = sets, period
        self.conjuncts: list[tuple[Formula, frozenset[str]]] = [
            (c, frozenset(signals_of(c))) for c in top_conjuncts(fleet.spec.formula)]
        self._blocks: dict[tuple[int, ...], tuple[tuple[int, ...], Block | None]] = {}
        # conjuncts alike but for their drones share a template, evaluated as one batch
        self._templates = [signal_template(c) for c, _ in self.conjuncts]
        self._template_specs: dict[tuple, Spec] = {}
        offsets = np.cumsum([0] + [fleet.samples[i].size for i in self.ids])
        self._defining = {i: fleet.defining_rows[a:b] for i, a, b in zip(self.ids, offsets[:-1], offsets[1:])}

    def block(self, group: tuple[int, ...], conjuncts: Sequence[int] | None = None) -> Block | None:
        """The block of the drones ``group`` over the conjuncts ``conjuncts`` (default: all
        that mention a drone of the group); None if there are none."""
        group = tuple(sorted(group))
        ks = tuple(sorted(int(k) for k in (self.touching(group) if conjuncts is None else conjuncts)))
        if self._blocks.get(group, (None,))[0] != ks:  # keep the last block of each group
            self._blocks[group] = (ks, self._build(group, ks) if ks else None)
        return self._blocks[group][1]

    def _build(self, group: tuple[int, ...], ks: tuple[int, ...]) -> Block:
        names = [self.ids[j] for j in group]
        neighbours = sorted(set().union(*(self.conjuncts[k][1] for k in ks)) - set(names), key=self.ids.index)
        own_cols = np.concatenate([self.columns[j] for j in group])
        own_rows = np.concatenate([self.rows[j] for j in group])
        fixed_cols = (np.concatenate([self.fleet.samples[e].ravel() for e in neighbours])
                      if neighbours else np.zeros(0, dtype=int))
        local_col = np.full(self.fleet.J.shape[1], -1)
        local_col[np.r_[own_cols, fixed_cols]] = np.arange(own_cols.size + fixed_cols.size)
        local_row = np.full(self.fleet.J.shape[0], -1)
        local_row[own_rows] = np.arange(own_rows.size)
        J = sparse.block_diag([self.fleet.J[own_rows][:, own_cols], sparse.identity(fixed_cols.size)],
                              format="csr")
        samples = {name: local_col[self.fleet.samples[name]] for name in names + neighbours}
        defining = np.concatenate([local_row[self._defining[name]] for name in names]
                                  + [own_rows.size + np.arange(fixed_cols.size)])
        trust = np.concatenate([self.fleet.trust[own_cols], np.ones(fixed_cols.size)])
        rest, stacked = self._stack(ks, local_col)
        spec = None if not rest else Spec.build(
            And(tuple(rest)) if len(rest) > 1 else rest[0],
            signals={name: self.fleet.spec.signals[name] for name in names + neighbours},
            sets=self.sets, period=self.period)
        domain = None if self.fleet.domain is None else {
            name: self.fleet.domain[name] for name in names + neighbours if name in self.fleet.domain}
        return Block(group, LinearModel(spec, samples, J, defining, trust, domain, tuple(stacked)), own_cols,
                     own_rows, fixed_cols)

    def _stack(self, ks: Sequence[int], local_col: np.ndarray) -> tuple[list[Formula], list[Stacked]]:
        """The conjuncts ``ks`` as (those left as they are, the others strung together by
        template: every ``G[a,b] ψ`` without temporal operators in ψ that shares its
        template with another, e.g. the separations of one drone from its neighbours)."""
        alike: dict[tuple, list[int]] = {}
        rest = []
        for k in ks:
            template = self._templates[k][0]
            if isinstance(template, Always) and not is_temporal(template.arg):
                alike.setdefault(self._template_key(k), []).append(k)
            else:
                rest.append(self.conjuncts[k][0])
        stacked = []
        for key, members in alike.items():
            if len(members) == 1:
                rest.append(self.conjuncts[members[0]][0])
                continue
            template, first = self._templates[members[0]]
            a, b = steps(template.lo, self.period), steps(template.hi, self.period)
            tag = {f"#{i}": f"stack{len(stacked)}#{i}" for i in range(len(first))}
            who = [self._templates[k][1] for k in members]  # per member, the drone of each placeholder
            views = {tag[f"#{i}"]: np.concatenate([local_col[self.fleet.samples[w[i]]][a : b + 1] for w in who])
                     for i in range(len(first))}
            strung = Always(0.0, (len(members) * (b - a + 1) - 1) * self.period, rename_signals(template.arg, tag))
            spec = Spec.build(strung, signals={tag[f"#{i}"]: comps for i, comps in enumerate(key[1])},
                              sets=self.sets, period=self.period)
            domain = None
            if self.fleet.domain is not None and all(n in self.fleet.domain for w in who for n in w):
                domain = {tag[f"#{i}"]: (np.min([self.fleet.domain[w[i]][0] for w in who], axis=0),
                                         np.max([self.fleet.domain[w[i]][1] for w in who], axis=0))
                          for i in range(len(first))}
            stacked.append(Stacked(spec, views, domain))
        return rest, stacked

    def _template_key(self, k: int) -> tuple:
        """Conjunct k's template and its signals' components: equal keys, one formula."""
        template, names = self._templates[k]
        return template, tuple(tuple(self.fleet.spec.signals[n]) for n in names)

    def touching(self, group: Sequence[int]) -> np.ndarray:
        """Indices of the conjuncts that mention a drone of ``group``."""
        names = {self.ids[j] for j in group}
        return np.array([k for k, (_, drones) in enumerate(self.conjuncts) if drones & names], dtype=int)

    def conjunct_drones(self, k: int) -> list[int]:
        """Indices of the drones that conjunct k mentions."""
        return [j for j, name in enumerate(self.ids) if name in self.conjuncts[k][1]]

    def conjunct_values(self, z: np.ndarray, which: Sequence[int]) -> np.ndarray:
        """Exact sampled robustness of the conjuncts ``which`` at the fleet point z (m);
        the conjuncts of one template in one batch."""
        signals = self.fleet.signals(z)
        out = np.empty(len(which))
        alike: dict[tuple, list[int]] = {}
        for n, k in enumerate(which):
            alike.setdefault(self._template_key(k), []).append(n)
        for key, ns in alike.items():
            if key not in self._template_specs:
                self._template_specs[key] = Spec.build(
                    key[0], signals={f"#{i}": comps for i, comps in enumerate(key[1])}, sets=self.sets,
                    period=self.period)
            who = [self._templates[which[n]][1] for n in ns]
            batch = {f"#{i}": np.stack([signals[w[i]] for w in who]) for i in range(len(key[1]))}
            out[ns] = robustness_at_start(self._template_specs[key], batch)
        return out


class _Values:
    """The exact robustness of every conjunct at the current fleet point, kept up to date
    as blocks move: a drone's block value is the least of its conjuncts', the fleet's the
    least of all (the spec is their conjunction)."""

    def __init__(self, blocks: FleetBlocks, z: np.ndarray):
        self.blocks = blocks
        self.touching = [blocks.touching((j,)) for j in range(len(blocks.ids))]
        self.v = blocks.conjunct_values(z, range(len(blocks.conjuncts)))

    def touching_group(self, group: Sequence[int]) -> np.ndarray:
        return np.unique(np.concatenate([self.touching[j] for j in group]))

    def drone(self, j: int) -> float:
        return float(self.v[self.touching[j]].min()) if self.touching[j].size else math.inf

    @property
    def fleet(self) -> float:
        return float(self.v.min()) if self.v.size else math.inf

    def deciding_group(self, j: int, tol: float) -> tuple[int, ...]:
        """Drone j and the drones that share with it a conjunct within ``tol`` of its lowest
        (those decide its block value)."""
        ks = self.touching[j]
        low = self.v[ks].min()
        group = {j}
        for k in ks[self.v[ks] <= low + tol]:
            group.update(self.blocks.conjunct_drones(int(k)))
        return tuple(sorted(group))


def ascend(blocks: FleetBlocks, z0: np.ndarray, full: Bounds, *, tol: float = 1e-4,
           max_iter: int = 60, time_limit_s: float | None = None, margin: float | None = None,
           accept: Callable[[np.ndarray], bool] | None = None,
           on_iterate: Callable[[int, np.ndarray, float], None] | None = None,
           feasible0: bool = True,
           restarts: Callable[[int, np.ndarray], np.ndarray] | None = None,
           n_restarts: int = 3) -> SLPResult:
    """Block-coordinate ascent from the fleet point z0 (see the module docstring).

    Args:
        full: the fleet's (z_lb, z_ub, g_lo, g_hi), as :func:`sequential_lp.maximize` takes them.
        tol: least gain of exact robustness (m) that counts as progress.
        max_iter: iteration limit of each block's SLP.
        margin: mode B: in the first pass a drone's block stops once its exact sampled value
            exceeds this (m); the ascent stops once ``accept`` takes the fleet point.
        accept: optional ``accept(z) -> bool`` for the whole fleet (mode B); asked only at
            points whose exact sampled robustness is > 0.
        on_iterate: optional ``on_iterate(block_solves, z, fleet ρ)`` after every block solve.
        feasible0: False if z0 breaks the constraints (see sequential_lp.maximize).
        restarts: optional ``restarts(j, z) -> (C, n_own)``: new values of drone j's variables
            (its block's own columns) within its limits (they may leave the workspace: each
            is solved as an infeasible start); when the bottleneck drone and its deciders
            gain nothing, those with the highest block value are optimised, up to
            ``n_restarts`` of them, until one gains.
    Returns:
        the fleet point, its exact sampled robustness, the LP iterations, the status, the
        fleet ρ after each block solve, and ``feasible`` False if a drone of an infeasible
        z0 was never solved (its LP failed, or time ran out first).
    """
    t_end = math.inf if time_limit_s is None else time.perf_counter() + time_limit_s
    z = np.asarray(z0, dtype=float).copy()
    M = len(blocks.ids)
    values = _Values(blocks, z)
    history = [values.fleet if feasible0 else -math.inf]
    iterations, solves, rows = 0, 0, 0
    fresh = set(range(M)) if not feasible0 else set()  # drones whose variables may break limits

    def report() -> None:
        if not fresh:
            history.append(values.fleet)
            if on_iterate is not None:
                on_iterate(solves, z, history[-1])

    def optimise(group: tuple[int, ...], escapes: bool, start: np.ndarray | None = None,
                 stop_above_margin: bool = False, among: np.ndarray | None = None) -> float:
        """Maximise one block from z (its own columns replaced by ``start`` if given; with
        ``stop_above_margin``, only until it exceeds ``margin``); keep the result if it
        raises the least of the group's conjuncts (or the group was fresh).
        The block holds the conjuncts within NEAR_M of that least value or of 0; one that the
        result takes below the block's value joins it and the block is solved again.
        ``among``: only these of the group's conjuncts count (the others may fall: not
        monotone, and not reported). Returns the gain (m)."""
        nonlocal iterations, solves, rows
        touch = values.touching_group(group)
        judge = touch if among is None else among
        if judge.size == 0:
            return 0.0
        judged = np.isin(touch, judge)
        was_fresh = bool(fresh & set(group))
        now = values.v[judge]
        before = -math.inf if was_fresh else float(now.min())
        near = set(judge[(now <= now.min() + NEAR_M) | (now <= NEAR_M)].tolist())
        while True:
            block = blocks.block(group, near)
            zb = block.local(z)
            if start is not None:
                zb[: block.own_cols.size] = start
            z_lb, z_ub, g_lo, g_hi = block.bounds(z, full)
            block_accept = None
            if stop_above_margin and margin is not None:
                block_accept = lambda x: block.model.robustness(x) > margin  # noqa: E731
            remaining = None if math.isinf(t_end) else max(t_end - time.perf_counter(), 0.05)
            result = sequential_lp.maximize(
                block.model, zb, z_lb=z_lb, z_ub=z_ub, g_lo=g_lo, g_hi=g_hi, tol=tol, max_iter=max_iter,
                time_limit_s=remaining, accept=block_accept, escapes=escapes, escape_solver="simplex",
                feasible0=not was_fresh and start is None)  # candidates may leave the workspace
            iterations += result.iterations
            solves += 1
            rows = max(rows, result.rows)
            trial = z.copy()
            trial[block.own_cols] = result.z[: block.own_cols.size]
            after = blocks.conjunct_values(trial, touch)
            broken = set(touch[judged & (after < result.rho - 1e-9)].tolist()) - near
            if not broken or time.perf_counter() > t_end:
                break
            near |= broken
        if not result.feasible or after[judged].min() <= before:
            return 0.0
        z[:] = trial
        fresh.difference_update(group)
        values.v[touch] = after
        if among is None:
            report()
        return float(after[judged].min()) - before

    def restart(j: int) -> float:
        """Optimise drone j from its best new candidates until one gains; the gain (m)."""
        block = blocks.block((j,))
        X = restarts(j, z)
        trials = np.repeat(block.local(z)[None], len(X), axis=0)
        trials[:, : block.own_cols.size] = X
        scores = block.model.robustness(trials)
        for k in np.argsort(-scores, kind="stable")[:n_restarts]:
            gain = optimise((j,), escapes=True, start=X[k])
            if gain >= tol:
                return gain
        return 0.0

    def done() -> bool:
        return not fresh and accept is not None and values.fleet > 0 and accept(z)

    # every drone once, the lowest first, against the drones before it only (prioritised
    # planning: the later ones give way); mode B: those not yet above the margin
    z_start, v_start, planned = z.copy(), values.v.copy(), set()
    for j in sorted(range(M), key=values.drone):
        if time.perf_counter() > t_end:
            break
        planned.add(blocks.ids[j])
        among = np.array([k for k in values.touching[j] if blocks.conjuncts[k][1] <= planned], dtype=int)
        if among.size and (margin is None or j in fresh or values.v[among].min() <= margin):
            optimise((j,), escapes=False, stop_above_margin=True, among=among)
    if feasible0 and values.fleet < v_start.min():  # the pass is not monotone: keep the better point
        z[:], values.v[:] = z_start, v_start
    report()
    if time.perf_counter() > t_end:
        return SLPResult(z, history[-1], iterations, "time limit", history, rows, feasible=not fresh)
    status = "converged"
    tried: set = set()  # what gained nothing since z last changed
    while not done():
        if time.perf_counter() > t_end:
            status = "time limit"
            break
        worst = min(range(M), key=values.drone)
        for kind, group in _attempts(worst, values, tol, restarts is not None):
            if (kind, group) in tried:
                continue
            gain = restart(worst) if kind == "restart" else optimise(group, escapes=True)
            if gain >= tol:
                tried.clear()
                break
            tried.add((kind, group))
        else:
            break
    else:
        status = "accepted"
    return SLPResult(z, history[-1], iterations, status, history, rows, feasible=not fresh)


def _attempts(worst: int, values: _Values, tol: float, restarts: bool):
    """What to try on the bottleneck drone, in order: alone; with its deciders; its own
    restarts; then the group grown by its members' deciders, hop by hop, while it has at
    most MAX_GROUP drones."""
    yield "block", (worst,)
    group = values.deciding_group(worst, tol)
    if group != (worst,):
        yield "block", group
    if restarts:
        yield "restart", (worst,)
    while True:
        grown = tuple(sorted(set().union(*(values.deciding_group(j, tol) for j in group))))
        if grown == group or len(grown) > MAX_GROUP:
            return
        group = grown
        yield "block", group

