"""Sets that STL atoms ``x in S`` refer to, with signed distance-like margins in metres.

Every set has ``margin(p)``: positive inside, negative outside, zero on the boundary, and
1-Lipschitz in the ∞-norm (boxes) or the 2-norm (polytopes, balls), so robustness is in
metres. Positions are arrays of shape ``(..., dim)`` in the mission's ENU frame.

``smooth_margin(p, k)`` gives the same function as a smooth CasADi expression tree (see
:mod:`groundstation.stl.smooth`): minima over faces are smoothed with log-sum-exp and
carry their error bounds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from groundstation.stl.smooth_value import SmoothValue


class Set:
    """A region of position space. Subclasses define ``dim``, ``margin`` and ``smooth_margin``."""

    dim: int

    def margin(self, p: np.ndarray) -> np.ndarray:
        """Signed margin of positions ``p`` (..., dim) -> (...), metres."""
        raise NotImplementedError

    def smooth_margin(self, p, key: object) -> SmoothValue:
        """The margin of one position ``p`` (a CasADi column of length dim) as a SmoothValue."""
        raise NotImplementedError

    def complement(self) -> Set:
        return Complement(self)


def _check_vector(name: str, v, dim: int | None = None) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a non-empty list of finite numbers, got {str(v)[:80]}") from None
    if a.ndim != 1 or a.size == 0 or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be a non-empty list of finite numbers, got {str(v)[:80]}")
    if dim is not None and a.size != dim:
        raise ValueError(f"{name} must have {dim} entries, got {a.size}")
    return a


@dataclass(frozen=True, eq=False)
class Box(Set):
    """Axis-aligned box ``lo <= p <= hi``; margin ``min_i min(p_i - lo_i, hi_i - p_i)``."""

    lo: np.ndarray
    hi: np.ndarray

    def __init__(self, lo, hi):
        lo = _check_vector("box min", lo)
        hi = _check_vector("box max", hi, lo.size)
        if np.any(hi <= lo):
            raise ValueError(f"box max {hi.tolist()} must exceed box min {lo.tolist()} on every axis")
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    @property
    def dim(self) -> int:
        return self.lo.size

    @property
    def center(self) -> np.ndarray:
        return (self.lo + self.hi) / 2

    def margin(self, p: np.ndarray) -> np.ndarray:
        return np.minimum(p - self.lo, self.hi - p).min(axis=-1)

    def smooth_margin(self, p, key: object) -> SmoothValue:
        faces = [p[i] - self.lo[i] for i in range(self.dim)] + [
            self.hi[i] - p[i] for i in range(self.dim)
        ]
        return SmoothValue.minimum(
            [SmoothValue.atom(f, (key, j)) for j, f in enumerate(faces)], key=key,
            sharpness=FACE_SHARPNESS,
        )

    def halfspaces(self) -> tuple[np.ndarray, np.ndarray]:
        """(A (2 dim, dim), b (2 dim,)): the box is A p <= b, faces -p <= -lo then p <= hi."""
        return np.vstack([-np.eye(self.dim), np.eye(self.dim)]), np.concatenate([-self.lo, self.hi])

    def __repr__(self) -> str:
        return f"Box(lo={self.lo.tolist()}, hi={self.hi.tolist()})"


@dataclass(frozen=True, eq=False)
class Polytope(Set):
    """Convex polytope ``A p <= b``; margin ``min_i (b_i - a_i·p) / |a_i|`` (metres)."""

    A: np.ndarray
    b: np.ndarray

    def __init__(self, A, b):
        b = _check_vector("polytope b", b)
        try:
            A = np.asarray(A, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"polytope A must be a finite {b.size}×dim matrix of numbers, got {str(A)[:80]}") from None
        if A.ndim != 2 or A.shape[0] != b.size or A.shape[1] == 0 or not np.all(np.isfinite(A)):
            raise ValueError(f"polytope A must be a finite {b.size}×dim matrix, got shape {A.shape}")
        norms = np.linalg.norm(A, axis=1)
        if np.any(norms == 0):
            raise ValueError("polytope A has an all-zero row")
        object.__setattr__(self, "A", A / norms[:, None])
        object.__setattr__(self, "b", b / norms)

    @property
    def dim(self) -> int:
        return self.A.shape[1]

    def halfspaces(self) -> tuple[np.ndarray, np.ndarray]:
        """(A, b): the polytope is A p <= b (unit-norm rows)."""
        return self.A, self.b

    def margin(self, p: np.ndarray) -> np.ndarray:
        return (self.b - p @ self.A.T).min(axis=-1)

    def smooth_margin(self, p, key: object) -> SmoothValue:
        rows = [
            self.b[i] - sum(self.A[i, j] * p[j] for j in range(self.dim)) for i in range(self.b.size)
        ]
        return SmoothValue.minimum(
            [SmoothValue.atom(r, (key, i)) for i, r in enumerate(rows)], key=key,
            sharpness=FACE_SHARPNESS,
        )

    def __repr__(self) -> str:
        return f"Polytope(A={self.A.tolist()}, b={self.b.tolist()})"


# The min over a set's faces is smoothed with k * FACE_SHARPNESS: face margins are exact
# affine functions, and a sharper min keeps the margin's corner error (ln 2 / k') small.
FACE_SHARPNESS = 4.0

# Smoothing of the Euclidean norm: sqrt(|d|^2 + eps^2) is within eps of |d| and smooth at 0.
NORM_EPS_M = 1e-3


@dataclass(frozen=True, eq=False)
class Ball(Set):
    """Ball ``|p - center| <= radius``; margin ``radius - |p - center|`` (metres)."""

    center: np.ndarray
    radius: float

    def __init__(self, center, radius: float):
        center = _check_vector("ball center", center)
        if isinstance(radius, bool) or not isinstance(radius, (int, float)) or not np.isfinite(radius) or radius <= 0:
            raise ValueError(f"ball radius must be a positive number, got {radius!r}")
        object.__setattr__(self, "center", center)
        object.__setattr__(self, "radius", float(radius))

    @property
    def dim(self) -> int:
        return self.center.size

    def margin(self, p: np.ndarray) -> np.ndarray:
        return self.radius - np.linalg.norm(p - self.center, axis=-1)

    def smooth_margin(self, p, key: object) -> SmoothValue:
        import casadi as ca

        d = p - self.center
        expr = self.radius - ca.sqrt(ca.sumsqr(d) + NORM_EPS_M**2)
        # smooth norm >= norm by at most eps: the smooth margin under-estimates by <= eps.
        return SmoothValue.atom(expr, key, lo=NORM_EPS_M)

    def __repr__(self) -> str:
        return f"Ball(center={self.center.tolist()}, radius={self.radius})"


@dataclass(frozen=True, eq=False)
class Complement(Set):
    """Everything outside ``inner``; margin ``-inner.margin``."""

    inner: Set

    @property
    def dim(self) -> int:
        return self.inner.dim

    def margin(self, p: np.ndarray) -> np.ndarray:
        return -self.inner.margin(p)

    def smooth_margin(self, p, key: object) -> SmoothValue:
        return self.inner.smooth_margin(p, key).negate()

    def complement(self) -> Set:
        return self.inner


def set_from_dict(spec: dict) -> Set:
    """Build a set from its mission-file form.

    ``{box: {min: [...], max: [...]}}``, ``{polytope: {A: [[...]], b: [...]}}``,
    ``{ball: {center: [...], radius: r}}``; any of them with ``complement: true``.
    """
    if not isinstance(spec, dict):
        raise ValueError(f"a set must be a mapping with one of box/polytope/ball, got {spec!r}")
    kinds = [k for k in ("box", "polytope", "ball") if k in spec]
    unknown = sorted(set(spec) - {"box", "polytope", "ball", "complement"})
    if unknown:
        raise ValueError(f"unknown key(s) {unknown} in set; expected box, polytope or ball")
    if len(kinds) != 1:
        raise ValueError("a set needs exactly one of box, polytope, ball")
    body = spec[kinds[0]]
    if not isinstance(body, dict):
        raise ValueError(f"{kinds[0]} must be a mapping, got {body!r}")
    try:
        if kinds[0] == "box":
            s: Set = Box(body["min"], body["max"])
        elif kinds[0] == "polytope":
            s = Polytope(body["A"], body["b"])
        else:
            s = Ball(body["center"], body["radius"])
    except KeyError as e:
        raise ValueError(f"{kinds[0]} is missing the key {e.args[0]!r}") from None
    return s.complement() if spec.get("complement", False) else s
