r"""Jerk-minimising polynomial segments between waypoints (Mueller, Hehn, D'Andrea 2015).

Each axis moves independently. A segment of duration T from waypoint p0 (velocity v0,
acceleration 0) to waypoint p1 is the quintic that minimises ∫ jerk² with:

* **stop-and-go**: v0 = v1 = 0 and a0 = a1 = 0 (rest at every waypoint)::

      p(s) = p0 + Δ (10 s³ - 15 s⁴ + 6 s⁵),   Δ = p1 - p0,  s = t / T

* **free end velocity**: a0 = a1 = 0, v1 free (its optimality condition: zero snap at T)::

      p(s) = p0 + v0 T s + Δ (5/2 s³ - 15/8 s⁴ + 3/8 s⁵),   Δ = p1 - p0 - v0 T
      v1 = v0 + (15/8) Δ / T

Speed and acceleration limits per axis are linear in (Δ, v0) (see :func:`limit_constants`):
stop-and-go |v| peaks at (15/8)|Δ|/T (s = 1/2) and |a| at (10/√3)|Δ|/T² (s = 1/2 - √3/6);
free-velocity v is monotone from v0 to v1 on a segment and |a| peaks at (5/√3)|Δ|/T²
(s = 1 - 1/√3). So ``|v_k| <= v_max`` at the waypoints and ``|Δ| <= a_max T² √3/5`` bound
the whole segment. Units: metres and seconds; positions (…, 3) in the mission's ENU frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

VARIANTS = ("stop-and-go", "free-velocity")

# Polynomials in s, coefficients highest power first (numpy.polyval order).
_STOP_POS = np.array([6.0, -15.0, 10.0, 0.0, 0.0, 0.0])  # times Δ
_FREE_POS = np.array([3 / 8, -15 / 8, 5 / 2, 0.0, 0.0, 0.0])  # times Δ (plus v0 T s)
FREE_END_GAIN = 15 / 8  # v1 = v0 + FREE_END_GAIN Δ / T


def _peak(poly: np.ndarray) -> tuple[float, float]:
    """(max |poly(s)|, argmax s) over s in [0, 1]."""
    crit = [r.real for r in np.roots(np.polyder(poly)) if abs(r.imag) < 1e-12 and 0 <= r.real <= 1]
    s = np.array([0.0, 1.0] + crit)
    vals = np.abs(np.polyval(poly, s))
    return float(vals.max()), float(s[np.argmax(vals)])


def limit_constants(variant: str) -> tuple[float, float]:
    """(K_v, K_a): peak |v| = K_v |Δ| / T and peak |a| = K_a |Δ| / T² on a segment.

    For free-velocity K_v is the end-velocity gain (v is monotone on the segment); derived
    here from the polynomials themselves, so they cannot drift from :func:`segment_basis`.
    """
    base = _STOP_POS if variant == "stop-and-go" else _FREE_POS
    return _peak(np.polyder(base))[0], _peak(np.polyder(base, 2))[0]


def check_variant(variant: str) -> None:
    if variant not in VARIANTS:
        raise ValueError(f"trajectory variant must be one of {VARIANTS}, got {variant!r}")


def segment_basis(variant: str, s: np.ndarray, T: float) -> dict[str, np.ndarray]:
    """Coefficients of position/velocity/acceleration at fractions s of a segment.

    Returns arrays (len(s),) ``p_p0, p_p1, p_v0`` (position = p_p0 p0 + p_p1 p1 + p_v0 v0),
    and the same for ``v_*`` (m/s) and ``a_*`` (m/s²). Stop-and-go has zero ``*_v0``.
    """
    check_variant(variant)
    s = np.asarray(s, dtype=float)
    base = _STOP_POS if variant == "stop-and-go" else _FREE_POS
    q = np.polyval(base, s)
    dq = np.polyval(np.polyder(base), s) / T
    ddq = np.polyval(np.polyder(base, 2), s) / T**2
    out = {"p_p0": 1 - q, "p_p1": q, "v_p0": -dq, "v_p1": dq, "a_p0": -ddq, "a_p1": ddq}
    if variant == "stop-and-go":
        out.update(p_v0=np.zeros_like(s), v_v0=np.zeros_like(s), a_v0=np.zeros_like(s))
    else:  # Δ = p1 - p0 - v0 T, plus the v0 T s drift term
        out.update(p_v0=T * s - T * q, v_v0=1 - T * dq, a_v0=-T * ddq)
    return out


def waypoint_velocities(variant: str, waypoints: np.ndarray, T: float,
                        v0: np.ndarray | None = None) -> np.ndarray:
    """Velocities at the waypoints (K+1, dim); zero for stop-and-go, the recursion otherwise."""
    check_variant(variant)
    v = np.zeros_like(waypoints, dtype=float)
    if variant == "stop-and-go":
        return v
    v[0] = 0.0 if v0 is None else v0
    for k in range(1, len(waypoints)):
        delta = waypoints[k] - waypoints[k - 1] - v[k - 1] * T
        v[k] = v[k - 1] + FREE_END_GAIN * delta / T
    return v


@dataclass(frozen=True)
class Trajectory:
    """A piecewise-quintic trajectory through waypoints every T seconds.

    Attributes:
        waypoints: (K+1, dim) positions at t = 0, T, ..., K T (metres, ENU).
        T: segment duration, s.
        variant: "stop-and-go" or "free-velocity".
        v0: velocity at the first waypoint (dim,), m/s (free-velocity only).
        given_velocities: velocities at every waypoint (K+1, dim), m/s, used as they are
            instead of the recursion (a replanned trajectory whose history has a jump).
    """

    waypoints: np.ndarray
    T: float
    variant: str
    v0: np.ndarray | None = None
    given_velocities: np.ndarray | None = None

    @property
    def duration(self) -> float:
        return self.T * (len(self.waypoints) - 1)

    @property
    def velocities(self) -> np.ndarray:
        """Velocities at the waypoints (K+1, dim), m/s."""
        if self.given_velocities is not None:
            return np.asarray(self.given_velocities, dtype=float)
        return waypoint_velocities(self.variant, self.waypoints, self.T, self.v0)

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity, acceleration at times t (n,) in [0, duration]: each (n, dim).

        Times outside are clamped: before 0 the first waypoint, after the end the last
        (at rest for stop-and-go; for free-velocity the position holds, v and a read 0).
        """
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        K = len(self.waypoints) - 1
        k = np.minimum((t // self.T).astype(int), K - 1)
        s = (t - k * self.T) / self.T
        b = segment_basis(self.variant, s, self.T)
        p0, p1, v0 = self.waypoints[k], self.waypoints[k + 1], self.velocities[k]
        out = []
        for name in ("p", "v", "a"):
            out.append(b[f"{name}_p0"][:, None] * p0 + b[f"{name}_p1"][:, None] * p1
                       + b[f"{name}_v0"][:, None] * v0)
        return out[0], out[1], out[2]

    def limits_used(self, rate_hz: float = 200.0, t_from: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Max |v| and |a| per axis from ``t_from`` on, by dense sampling (dim,) each."""
        span = self.duration - t_from
        t = np.linspace(t_from, self.duration, max(2, int(math.ceil(span * rate_hz)) + 1))
        _, v, a = self.sample(t)
        return np.abs(v).max(axis=0), np.abs(a).max(axis=0)
