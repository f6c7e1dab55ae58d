"""The online bound of the true deviation d = ξ − ζ between the vehicle and the nominal.

Robust policy: a zonotope per axis, kept as its last ``history_blocks`` steps of
generators (exact) plus a box that outer-bounds everything older (interval hull). Chance
policy: the covariance of d. Both are propagated with the matrices of the settings that
were really used, so switching settings never invalidates the bound.
"""

from __future__ import annotations

import numpy as np

AXES = 3


class DeviationBound:
    """Outer bound of d for 3 axes with m-dimensional augmented states.

    The robust bound is a zonotope: the generators of the last ``history_blocks`` steps,
    exact, plus a box in the coordinates ``T`` (the eigen-coordinates of the ancillary
    loop) that outer-bounds everything older. In those coordinates the closed loop
    contracts (|T Φ T⁻¹| has spectral radius < 1, checked at construction), so taking
    the interval hull there does not blow up the way it would in (p, v, u).

    Args:
        m: augmented state dimension.
        history_blocks: steps of generators kept exactly.
        T: (3, m, m) coordinates for the old part, per axis.
        chance_z: None for the robust policy, else the Gaussian quantile of the chance policy.
    """

    def __init__(self, m: int, history_blocks: int, T: np.ndarray, chance_z: float | None = None) -> None:
        self.m = m
        self.history_blocks = history_blocks
        self.T = np.asarray(T, dtype=float)
        self.T_inv = np.linalg.inv(self.T)  # (3, m, m)
        self.chance_z = chance_z
        self.reset(np.zeros((AXES, m)), np.zeros((AXES, m)))

    def contraction(self, M: np.ndarray) -> float:
        """Largest spectral radius over the axes of |T M T⁻¹| (M: (3, m, m)): how the old
        part's box grows per step under M."""
        return float(np.abs(np.linalg.eigvals(np.abs(self.T @ M @ self.T_inv))).max())

    def reset(self, half_widths: np.ndarray, sigmas: np.ndarray) -> None:
        """d lies in the box ±half_widths (3, m) (robust) / has std ``sigmas`` (3, m) (chance)."""
        self.width = 2 * self.m  # every history block is padded to this many generators
        self.hist = self._block(np.stack([np.diag(b) for b in np.asarray(half_widths, float)]))
        self.old_T = np.zeros((AXES, self.m))  # half-widths of the old part's box in T coordinates
        self.cov = np.stack([np.diag(s ** 2) for s in np.asarray(sigmas, dtype=float)])
        self._generators: np.ndarray | None = None

    def _block(self, generators: np.ndarray) -> np.ndarray:
        g = np.asarray(generators, dtype=float)
        if g.shape[2] < self.width:
            g = np.concatenate([g, np.zeros((AXES, self.m, self.width - g.shape[2]))], axis=2)
        return g

    @property
    def blocks(self) -> int:
        return self.hist.shape[2] // self.width

    def generators(self) -> np.ndarray:
        """(3, m, g) all generators of the zonotope (the old part included); cached until changed."""
        if self._generators is None:
            old = np.einsum("aij,aj->aij", self.T_inv, self.old_T)
            self._generators = np.concatenate([old, self.hist], axis=2)
        return self._generators

    def propagate(self, M: np.ndarray, new_generators: np.ndarray, new_cov: np.ndarray) -> None:
        """d ← M d ⊕ new: M (3, m, m); new_generators (3, m, ≤ 2m); new_cov (3, m, m)."""
        self.old_T = np.einsum("aij,aj->ai", np.abs(self.T @ M @ self.T_inv), self.old_T)
        hist = np.concatenate([np.einsum("aij,ajg->aig", M, self.hist), self._block(new_generators)], axis=2)
        excess = hist.shape[2] // self.width - self.history_blocks
        if excess > 0:  # the oldest blocks join the box in T coordinates
            oldest, hist = hist[:, :, :excess * self.width], hist[:, :, excess * self.width:]
            self.old_T += np.abs(np.einsum("aij,ajg->aig", self.T, oldest)).sum(axis=2)
        self.hist = hist
        self.cov = np.einsum("aij,ajk,alk->ail", M, self.cov, M) + new_cov
        self._generators = None

    def support(self, rows: np.ndarray) -> np.ndarray:
        """Bound of |rows · d| per axis: rows (3, r, m) → (3, r) (support or chance quantile)."""
        if self.chance_z is None:
            images = np.einsum("arj,ajg->arg", rows, self.generators())
            return np.abs(images, out=images).sum(axis=2)  # in place: the (3, r, g) array is the cost
        return self.chance_z * np.sqrt(np.maximum(np.einsum("arj,ajk,ark->ar", rows, self.cov, rows), 0.0))

    def half_widths(self) -> np.ndarray:
        """(3, m) the interval hull of d (robust) or its quantile box (chance)."""
        return self.support(np.broadcast_to(np.eye(self.m), (AXES, self.m, self.m)))
