r"""A linear lower bound of the exact robustness around a trace (for sequential LP).

The exact robustness (Def. 2.2) is a tree of minima and maxima over atoms. Around a trace
X₀ it has a lower bound made of *linear rows* in the signal samples,

.. math::  \rho(X) \;\ge\; \min_r\; c_r + a_r \cdot X, \qquad
           \text{with equality at } X_0 \text{ when every atom is affine or convex},

found by keeping every child of a minimum and, at every maximum, only the child that
attains it at X₀ (a max is at least any one of its arguments). What is left is a minimum
of atoms at sample times:

* affine atoms (box and polytope faces, ``x.z >= 1``) are rows as they are;
* convex atoms (the margin outside a ball, ``dist(a, b) >= d``) are bounded below by their
  tangent at X₀ (a norm is at least its linearisation), valid everywhere;
* concave atoms (inside a ball, ``dist(a, b) <= d``) get their tangent minus the largest gap
  a norm can open over the trust region (``step`` per axis around X₀), valid there only.

This is the convex–concave procedure for STL (cf. Takayama et al., STLCCP, 2023) on the
exact robustness rather than a smoothed one: maximising the bound is a linear program, its
optimum is a lower bound of the exact robustness of its solution, and X₀ itself stays
feasible, so iterating never lowers the robustness.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from groundstation.stl.exact import _Evaluator, _position_dim, check_trace
from groundstation.stl.sets import Ball, Box, Complement, Polytope
from groundstation.stl.spec import Spec
from groundstation.stl.syntax import (
    Always,
    And,
    Compare,
    Constant,
    Distance,
    Eventually,
    Formula,
    Implies,
    InSet,
    Not,
    Or,
    Until,
)


@dataclass
class Rows:
    """n linear rows ``const + Σ_terms Σ_c coef[:, c] · X[signal][t, c]`` (metres), each a
    lower bound of one variable: ``target`` -1 is the robustness bound itself, k >= 0 the
    k-th auxiliary variable of a soft maximum (see :class:`Minorant`).

    Attributes:
        const: (n,) constants.
        terms: one or two ``(signal, t, coef)``: sample indices t (n,) and coefficients
            (n, k) on the signal's first k components.
        target: (n,) which variable each row bounds.
        concave: the rows stand for a concave norm atom (inside a ball, ``dist <= d``):
            tangents minus the trust region's gap, valid only there.
    """

    const: np.ndarray
    terms: list[tuple[str, np.ndarray, np.ndarray]]
    target: np.ndarray
    concave: bool = False

    def __len__(self) -> int:
        return self.const.size

    def value(self, trace: Mapping[str, np.ndarray]) -> np.ndarray:
        """The rows at a trace (signal -> (T, n)), shape (n,)."""
        out = self.const.copy()
        for signal, t, coef in self.terms:
            out += np.einsum("rc,rc->r", coef, np.asarray(trace[signal])[t, : coef.shape[1]])
        return out

    def lipschitz(self) -> np.ndarray:
        """Per row, the largest change per metre of per-axis movement of every sample, (n,)."""
        return sum(np.abs(coef).sum(axis=1) for _, _, coef in self.terms)

    def atom_lipschitz(self) -> np.ndarray:
        """Per row, the largest change of the *atom* it stands for per metre of per-axis
        movement of every sample, (n,): the row's own for affine and convex atoms (the row is
        the atom or below it everywhere), √k per term for a concave norm atom (|·|₂ <= √k |·|∞)."""
        if not self.concave:
            return self.lipschitz()
        return np.full(len(self), sum(np.sqrt(coef.shape[1]) for _, _, coef in self.terms))


@dataclass
class Minorant:
    """A lower bound of the robustness: the largest s with ``s <= row`` for the rows of
    target -1 and, through auxiliary variables y, ``y_k <= row`` for the rows of target k
    and ``y_target <= Σ weight · y_source`` for the mixes (target -1 meaning s).

    Attributes:
        rows: the linear rows.
        n_aux: number of auxiliary variables (0 without soft maxima: then the bound is
            the minimum of the rows).
        mixes: (target (m,), sources (m, q), weights (m, q)); weights of a mix sum to 1
            (zero weights pad the shorter ones).
        concave: whether concave atoms were bounded (their rows loosen with the step).
    """

    rows: list[Rows]
    n_aux: int
    mixes: tuple[np.ndarray, np.ndarray, np.ndarray]
    concave: bool = False

    def bound(self, trace: Mapping[str, np.ndarray]) -> float:
        """The bound's value at a trace (hard minorants only: the minimum of the rows)."""
        if self.n_aux:
            raise ValueError("the value of a soft minorant needs its LP")
        return min(float(r.value(trace).min()) for r in self.rows)


def conjunction(parts: Sequence[Minorant]) -> Minorant:
    """The bound of a conjunction from its conjuncts' bounds (each conjunct's own s rows
    bound the common s; auxiliaries renumbered part by part)."""
    rows, mixes, offset = [], [], 0
    for part in parts:
        shift = lambda target: np.where(target < 0, target, target + offset)  # noqa: E731
        rows += [Rows(r.const, r.terms, shift(r.target), r.concave) for r in part.rows]
        target, sources, weights = part.mixes
        if target.size:
            mixes.append((shift(target), sources + offset, weights))
        offset += part.n_aux
    return Minorant(rows, offset, _stack_mixes(mixes), any(p.concave for p in parts))


def _stack_mixes(mixes: list[tuple[np.ndarray, np.ndarray, np.ndarray]]):
    """Mixes (target, sources, weights) as one, the shorter rows padded with zero weights."""
    if not mixes:
        return np.zeros(0, int), np.zeros((0, 1), int), np.zeros((0, 1))
    q = max(m[1].shape[1] for m in mixes)
    pad = lambda a: np.pad(a, ((0, 0), (0, q - a.shape[1])))  # noqa: E731
    return (np.concatenate([m[0] for m in mixes]), np.concatenate([pad(m[1]) for m in mixes]),
            np.concatenate([pad(m[2]) for m in mixes]))


def minorant(spec: Spec, trace: Mapping[str, np.ndarray], step: float = 0.0,
             domain: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None,
             soft: float = 0.0) -> Minorant:
    """A lower bound of ``spec``'s robustness at t = 0 near ``trace``.

    The bound holds for every trace whose samples are within ``step`` metres per axis of
    ``trace`` (for specs with only affine and convex atoms: for every trace). With
    ``soft`` = 0 it is the minimum of linear rows and equals the robustness at ``trace``
    when no concave atom is selected.

    Args:
        spec: a grounded spec.
        trace: signal name -> samples (T, n components), one trace (no batch).
        step: trust region, metres per axis per sample.
        domain: optional signal -> (lo, hi) box its samples cannot leave (the workspace):
            outside a box or polytope, a face whose far side lies outside the domain is
            never chosen over one that can still gain.
        soft: temperature in metres. 0 keeps, at every maximum, the argument that attains
            it. > 0 bounds the maxima (of temporal operators, disjunctions, faces outside a
            box) by a weighted mean of their arguments instead (a maximum is at least any mean), weights
            ∝ exp((value − max) / soft): not tight, but it lets a step trade the argument
            that attains the maximum now for one that can do better (a later time to be in
            the goal, say), which the exact bound cannot see.
    """
    arrays, T = check_trace(spec, trace)
    if any(a.ndim != 2 for a in arrays.values()):
        raise ValueError("minorant takes one trace, not a batch")
    ev = _Evaluator(spec, arrays, T, ())
    if not np.isfinite(ev.signal(spec.formula)[0]):
        raise ValueError(f"the spec is constant ({spec.formula}); there is nothing to optimise")
    builder = _Builder(spec, arrays, ev, float(step), dict(domain or {}), float(soft))
    builder.select(spec.formula, np.array([0]), np.array([-1]), +1)
    return builder.result()


SOFT_OPTIONS = 4  # a soft maximum mixes at most this many of its heaviest arguments
SOFT_CUTOFF = 0.05  # soft-maximum weights below this (relative to the largest) are dropped


class _Builder:
    def __init__(self, spec: Spec, arrays: dict[str, np.ndarray], ev: _Evaluator, step: float,
                 domain: dict[str, tuple[np.ndarray, np.ndarray]], soft: float):
        self.spec, self.arrays, self.ev, self.step, self.domain = spec, arrays, ev, step, domain
        self.soft = soft
        self.rows: list[Rows] = []
        self.n_aux = 0
        self.concave = False
        self.mixes: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def result(self) -> Minorant:
        return Minorant([r for r in self.rows if len(r)], self.n_aux, _stack_mixes(self.mixes), self.concave)

    def value(self, f: Formula, sign: int) -> np.ndarray:
        return sign * self.ev.signal(f)

    def steps(self, seconds: float, f: Formula) -> int:
        return self.ev.steps(seconds, f)

    def choose(self, values: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A maximum over options per column: values (n_options, n), targets (n,).

        Returns (columns, options, targets): the options kept for each column and the
        variable their bound goes to — the column's own target for a hard choice, new
        auxiliary variables mixed into it for a soft one.
        """
        n = values.shape[1]
        best = np.argmax(values, axis=0)
        if self.soft <= 0 or values.shape[0] == 1:
            return np.arange(n), best, target
        with np.errstate(invalid="ignore", over="ignore"):
            w = np.exp((values - values[best, np.arange(n)]) / self.soft)
        w = np.where(np.isfinite(w) & (w >= SOFT_CUTOFF), w, 0.0)
        single = (w > 0).sum(axis=0) <= 1
        cols, opts, tgts = [np.arange(n)[single]], [best[single]], [target[single]]
        mixed = np.flatnonzero(~single)
        if mixed.size:
            wm = w[:, mixed]
            q = min(int((wm > 0).sum(axis=0).max()), SOFT_OPTIONS)
            order = np.argsort(-wm, axis=0)[:q]  # (q, m) options by weight
            weights = np.take_along_axis(wm, order, axis=0)
            keep = weights > 0
            ids = self.n_aux + np.arange(keep.sum())
            self.n_aux += ids.size
            aux = np.zeros(order.shape, dtype=int)
            aux[keep] = ids
            self.mixes.append((target[mixed], aux.T, (weights / weights.sum(axis=0)).T))
            cols.append(np.broadcast_to(mixed, order.shape)[keep])
            opts.append(order[keep])
            tgts.append(ids)
        return np.concatenate(cols), np.concatenate(opts), np.concatenate(tgts)

    # --- the tree -----------------------------------------------------------------------
    def select(self, f: Formula, t: np.ndarray, target: np.ndarray, sign: int) -> None:
        """Add rows bounding ``sign · ρ_f`` at the sample times t from below, each into the
        variable ``target`` (same length as t)."""
        if t.size == 0:
            return
        width = int(target.max()) + 2  # the distinct (t, target) pairs, by t then target
        key = t.astype(np.int64) * width + (target + 1)
        if np.any(key[1:] <= key[:-1]):
            key = np.unique(key)
            t, target = key // width, key % width - 1
        if isinstance(f, (InSet, Compare, Distance)):
            self.atom(f, t, target, sign)
        elif isinstance(f, Constant):
            if sign * (1 if f.value else -1) < 0:
                raise ValueError(f"the spec requires {f} somewhere: it cannot be satisfied")
        elif isinstance(f, Not):
            self.select(f.arg, t, target, -sign)
        elif isinstance(f, (And, Or, Implies)):
            children = ([(f.left, -1), (f.right, +1)] if isinstance(f, Implies)
                        else [(a, +1) for a in f.args])
            if isinstance(f, And) == (sign > 0):  # a minimum: every child
                for child, s in children:
                    self.select(child, t, target, s * sign)
            else:  # a maximum
                values = np.stack([self.value(c, s * sign)[t] for c, s in children])
                cols, opts, tgts = self.choose(values, target)
                for i, (child, s) in enumerate(children):
                    mine = opts == i
                    self.select(child, t[cols[mine]], tgts[mine], s * sign)
        elif isinstance(f, (Always, Eventually)):
            a, b = self.steps(f.lo, f), self.steps(f.hi, f)
            window = t[:, None] + np.arange(a, b + 1)
            if isinstance(f, Always) == (sign > 0):
                self.select(f.arg, window.ravel(), np.repeat(target, window.shape[1]), sign)
            else:
                child = self.value(f.arg, sign)
                cols, opts, tgts = self.choose(child[window].T, target)
                self.select(f.arg, t[cols] + a + opts, tgts, sign)
        elif isinstance(f, Until):
            self.until(f, t, target, sign)
        else:
            raise TypeError(f"cannot bound {f!r}: ground it with Spec.build first")

    def until(self, f: Until, t: np.ndarray, target: np.ndarray, sign: int) -> None:
        """ρ(t) = max_j min(ρ_r(t+j), min_{i<j} ρ_l(t+i)) (see groundstation.stl.exact)."""
        a, b = self.steps(f.lo, f), self.steps(f.hi, f)
        left, right = self.ev.signal(f.left), self.ev.signal(f.right)
        if sign > 0:  # pick j per t, then the right side at t+j and the left side before it
            options = []
            for j in range(a, b + 1):
                before = (np.min(left[t[:, None] + np.arange(j)], axis=1) if j else np.full(t.size, np.inf))
                options.append(np.minimum(right[t + j], before))
            cols, opts, tgts = self.choose(np.stack(options), target)
            j = a + opts
            self.select(f.right, t[cols] + j, tgts, +1)
            lefts = [(t[c] + np.arange(jj), np.full(jj, g)) for c, jj, g in zip(cols, j, tgts)]
            if lefts:
                self.select(f.left, np.concatenate([x for x, _ in lefts]).astype(int),
                            np.concatenate([g for _, g in lefts]).astype(int), +1)
        else:  # -ρ = min_j max(-ρ_r(t+j), max_{i<j} -ρ_l(t+i)): per j, the larger one
            rights, r_tg, lefts, l_tg = [], [], [], []
            for j in range(a, b + 1):
                if j == 0:
                    rights.append(t + j)
                    r_tg.append(target)
                    continue
                window = t[:, None] + np.arange(j)
                i_best = window[np.arange(t.size), np.argmin(left[window], axis=1)]
                use_right = -right[t + j] >= -left[i_best]
                rights.append((t + j)[use_right])
                r_tg.append(target[use_right])
                lefts.append(i_best[~use_right])
                l_tg.append(target[~use_right])
            self.select(f.right, np.concatenate(rights).astype(int), np.concatenate(r_tg).astype(int), -1)
            if lefts:
                self.select(f.left, np.concatenate(lefts).astype(int), np.concatenate(l_tg).astype(int), -1)

    # --- atoms --------------------------------------------------------------------------
    def add(self, const: np.ndarray, target: np.ndarray, *terms: tuple[str, np.ndarray, np.ndarray],
            concave: bool = False) -> None:
        self.rows.append(Rows(np.asarray(const, dtype=float), list(terms), target, concave))
        self.concave |= concave

    def atom(self, f: InSet | Compare | Distance, t: np.ndarray, target: np.ndarray, sign: int) -> None:
        if isinstance(f, Compare):
            comps = self.spec.signals[f.signal]
            c = comps.index(f.component)
            s = sign * (1 if f.op in (">=", ">") else -1)  # margin = s (x_c - value)
            coef = np.zeros((t.size, c + 1))
            coef[:, c] = s
            self.add(np.full(t.size, -s * f.value), target, (f.signal, t, coef))
        elif isinstance(f, InSet):
            self.in_set(f.signal, self.spec.sets[f.set_name], t, target, sign)
        else:
            dim = _position_dim(self.spec, f.a, f.b)
            s = sign * (1 if f.op in (">=", ">") else -1)  # margin = s (|a - b| - value)
            v0 = self.arrays[f.a][t, :dim] - self.arrays[f.b][t, :dim]
            const, coef = self.norm_bound(v0, s, 2 * self.step)
            self.add(const - s * f.value, target, (f.a, t, coef), (f.b, t, -coef), concave=s < 0)

    def in_set(self, signal: str, s, t: np.ndarray, target: np.ndarray, sign: int) -> None:
        if isinstance(s, Complement):
            return self.in_set(signal, s.inner, t, target, -sign)
        x = self.arrays[signal][t, : s.dim]
        if isinstance(s, (Box, Polytope)):
            A, b = s.halfspaces()  # faces b - A x >= 0
            if sign > 0:  # inside: every face
                for i in range(len(b)):
                    self.add(np.full(t.size, b[i]), target,
                             (signal, t, np.broadcast_to(-A[i], (t.size, s.dim)).copy()))
            else:  # outside: the face it is furthest beyond, A_i x - b_i, among the faces
                # whose far side reaches into the domain (if any does)
                beyond = x @ A.T - b
                if signal in self.domain:
                    lo, hi = (np.asarray(v, dtype=float)[: s.dim] for v in self.domain[signal])
                    reachable = np.maximum(A * lo, A * hi).sum(axis=1) - b > 0
                    if reachable.any():
                        beyond = np.where(reachable, beyond, -np.inf)
                cols, i, tgts = self.choose(beyond.T, target)
                self.add(-b[i], tgts, (signal, t[cols], A[i]))
        elif isinstance(s, Ball):  # margin = r - |x - c|
            const, coef = self.norm_bound(x - s.center, -sign, self.step)
            self.add(sign * s.radius + const - np.einsum("rc,c->r", coef, s.center), target, (signal, t, coef),
                     concave=sign > 0)
        else:
            raise TypeError(f"no linear bound for set {s!r}")

    @staticmethod
    def norm_bound(v0: np.ndarray, s: int, step: float) -> tuple[np.ndarray, np.ndarray]:
        """Rows (const (n,), coef (n, k)) with ``s |v| >= const + coef · v`` near v0 (n, k).

        s = +1 (convex): the tangent u·v, u = v0/|v0|, everywhere. s = -1 (concave): the
        tangent minus the largest gap over |v - v0|_∞ <= step (|δ|₂ <= ε = step √k):
        ε²/(2(|v0| - ε)) from the curvature 1/|v| when |v0| > 2ε, else 2ε.
        """
        n, k = v0.shape
        norm = np.linalg.norm(v0, axis=1)
        u = np.zeros_like(v0)
        u[:, -1] = 1.0  # any unit vector will do at v0 = 0
        far = norm > 1e-12
        u[far] = v0[far] / norm[far, None]
        if s > 0:
            return np.zeros(n), u
        eps = step * np.sqrt(k)
        gap = np.where(norm > 2 * eps, eps**2 / (2 * np.maximum(norm - eps, 1e-12)), 2 * eps)
        return -gap, -u
