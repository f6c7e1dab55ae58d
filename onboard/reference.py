"""The plan's reference at any time: position, velocity, acceleration and tube half-width.

A plan carries its dense reference at the sample rate (``wire.Plan``: t_s, p_m, v_mps,
a_mps2, tube_m). Between samples the position is the quintic Hermite polynomial through
(p, v, a) at both ends, exact for the planner's quintic segments; the tube is the smaller
of its two neighbours (never wider than the plan allows). Before the first sample the
reference holds the first sample at rest; after the last it holds the last at rest, or,
with ``beyond="coast"``, goes on at the last velocity (what a controller's horizon sees past
the plan's end: no jump to rest that no vehicle could follow; the service holds at the end).
The quintic's monomial coefficients per interval are computed once and cached.
Frame: ENU, metres; time: seconds since the plan's t0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Reference:
    """A sampled reference; arrays t_s (S,), p_m/v_mps/a_mps2 (S, 3), tube_m (S,)."""

    t_s: np.ndarray
    p_m: np.ndarray
    v_mps: np.ndarray
    a_mps2: np.ndarray
    tube_m: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.t_s)
        if n < 2 or np.any(np.diff(self.t_s) <= 0):
            raise ValueError("a reference needs at least two samples at increasing times")
        for name in ("p_m", "v_mps", "a_mps2"):
            if getattr(self, name).shape != (n, 3):
                raise ValueError(f"{name} must have shape ({n}, 3)")
        if self.tube_m.shape != (n,) or np.any(self.tube_m < 0):
            raise ValueError(f"tube_m must be {n} non-negative half-widths")
        arrays = (self.t_s, self.p_m, self.v_mps, self.a_mps2, self.tube_m)
        if not all(np.all(np.isfinite(a)) for a in arrays):
            raise ValueError("a reference must be finite")

    @classmethod
    def from_plan(cls, plan) -> "Reference":
        """From a ``wire.Plan``."""
        return cls(np.asarray(plan.t_s, float), np.asarray(plan.p_m, float),
                   np.asarray(plan.v_mps, float), np.asarray(plan.a_mps2, float),
                   np.asarray(plan.tube_m, float))

    @classmethod
    def from_plan_entry(cls, drone: dict) -> "Reference":
        """From one drone's entry of a plan file's document (``"reference"`` and ``"tube_m"``)."""
        ref = drone["reference"]
        return cls(*(np.asarray(ref[k], float) for k in ("t_s", "p_m", "v_mps", "a_mps2")),
                   np.asarray(drone["tube_m"], float))

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1])

    def _coefficients(self) -> np.ndarray:
        """(S−1, 6, 3) monomial coefficients c_0..c_5 of each interval in s = (t − t_k)/T."""
        cached = self.__dict__.get("_coef")
        if cached is not None:
            return cached
        T = np.diff(self.t_s)[:, None]
        p0, v0, a0 = self.p_m[:-1], self.v_mps[:-1] * T, self.a_mps2[:-1] * T * T
        p1, v1, a1 = self.p_m[1:], self.v_mps[1:] * T, self.a_mps2[1:] * T * T
        c3 = 10 * (p1 - p0) - 6 * v0 - 4 * v1 - 1.5 * a0 + 0.5 * a1
        c4 = -15 * (p1 - p0) + 8 * v0 + 7 * v1 + 1.5 * a0 - a1
        c5 = 6 * (p1 - p0) - 3 * v0 - 3 * v1 - 0.5 * a0 + 0.5 * a1
        coef = np.stack([p0, v0, 0.5 * a0, c3, c4, c5], axis=1)
        object.__setattr__(self, "_coef", coef)  # frozen dataclass: a private cache
        return coef

    def at(self, t: np.ndarray, beyond: str = "rest") -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(p (M, 3), v (M, 3), a (M, 3), tube (M,)) at times t (M,), s since t0; past the
        end at rest (``beyond="rest"``) or at the last velocity (``"coast"``)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        inside = (t >= self.t_s[0]) & (t <= self.t_s[-1])
        tc = np.clip(t, self.t_s[0], self.t_s[-1])
        k = np.clip(np.searchsorted(self.t_s, tc, side="right") - 1, 0, len(self.t_s) - 2)
        T = (self.t_s[k + 1] - self.t_s[k])[:, None]
        s = (tc - self.t_s[k])[:, None] / T
        c = self._coefficients()[k]  # (M, 6, 3)
        p = c[:, 0] + s * (c[:, 1] + s * (c[:, 2] + s * (c[:, 3] + s * (c[:, 4] + s * c[:, 5]))))
        v = c[:, 1] + s * (2 * c[:, 2] + s * (3 * c[:, 3] + s * (4 * c[:, 4] + s * 5 * c[:, 5])))
        a = 2 * c[:, 2] + s * (6 * c[:, 3] + s * (12 * c[:, 4] + s * 20 * c[:, 5]))
        v = np.where(inside[:, None], v / T, 0.0)
        a = np.where(inside[:, None], a / (T * T), 0.0)
        tube = np.minimum(self.tube_m[k], self.tube_m[k + 1])
        if beyond == "coast":
            late = t > self.t_s[-1]
            if np.any(late):
                v_end = self.v_mps[-1]
                p[late] = self.p_m[-1] + np.outer(t[late] - self.t_s[-1], v_end)
                v[late] = v_end
        return p, v, a, tube
