"""Interval arithmetic on numpy arrays: sound enclosures of a function's range over a box.

An :class:`Interval` holds elementwise lower and upper bounds (arrays of one shape, or
floats). Every operation returns an interval that contains every value the operation can
take when its operands range over theirs (outward rounding is not done: the enclosures are
exact up to floating point, about 1e-16 relative). Expressions are written once, with
:func:`sin`, :func:`cos`, :func:`asin` and :func:`sqrt` from this module, and evaluate on plain floats and
arrays as well as on intervals, so one formula serves the simulation and its bounds.

Naive interval evaluation over-approximates where a variable occurs more than once (the
dependency problem): the bounds are sound, not tight.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TWO_PI = 2.0 * np.pi


@dataclass(frozen=True)
class Interval:
    """[lo, hi], elementwise; lo ≤ hi."""

    lo: np.ndarray | float
    hi: np.ndarray | float

    @property
    def mag(self):
        """max |x| over the interval."""
        return np.maximum(np.abs(self.lo), np.abs(self.hi))

    def __add__(self, o):
        if isinstance(o, Interval):
            return Interval(self.lo + o.lo, self.hi + o.hi)
        return Interval(self.lo + o, self.hi + o)

    __radd__ = __add__

    def __neg__(self):
        return Interval(-np.asarray(self.hi), -np.asarray(self.lo))

    def __sub__(self, o):
        return self + (-o)

    def __rsub__(self, o):
        return (-self) + o

    def __mul__(self, o):
        if not isinstance(o, Interval):
            o = np.asarray(o, float)
            a, b = self.lo * o, self.hi * o
            return Interval(np.minimum(a, b), np.maximum(a, b))
        p = np.stack(np.broadcast_arrays(self.lo * o.lo, self.lo * o.hi, self.hi * o.lo, self.hi * o.hi))
        return Interval(p.min(axis=0), p.max(axis=0))

    __rmul__ = __mul__

    def __truediv__(self, o):
        if isinstance(o, Interval):
            if np.any((np.asarray(o.lo) <= 0) & (np.asarray(o.hi) >= 0)):
                raise ZeroDivisionError("interval division by an interval that contains 0")
            return self * Interval(1.0 / np.asarray(o.hi), 1.0 / np.asarray(o.lo))
        return self * (1.0 / np.asarray(o, float))

    def __pow__(self, k: int):
        if k != 2:
            raise ValueError("only squares are supported")
        lo, hi = np.asarray(self.lo), np.asarray(self.hi)
        sq_lo, sq_hi = lo * lo, hi * hi
        straddles = (lo <= 0) & (hi >= 0)
        return Interval(np.where(straddles, 0.0, np.minimum(sq_lo, sq_hi)), np.maximum(sq_lo, sq_hi))


def _contains_angle(lo, hi, angle: float):
    """Whether [lo, hi] contains angle + 2πk for some integer k (elementwise)."""
    k = np.ceil((lo - angle) / TWO_PI)
    return angle + TWO_PI * k <= hi


def sin(x):
    """sin of a float, an array or an :class:`Interval`."""
    if not isinstance(x, Interval):
        return np.sin(x)
    lo, hi = np.asarray(x.lo, float), np.asarray(x.hi, float)
    s_lo, s_hi = np.sin(lo), np.sin(hi)
    low = np.where(_contains_angle(lo, hi, -np.pi / 2), -1.0, np.minimum(s_lo, s_hi))
    high = np.where(_contains_angle(lo, hi, np.pi / 2), 1.0, np.maximum(s_lo, s_hi))
    return Interval(low, high)


def cos(x):
    """cos of a float, an array or an :class:`Interval`."""
    if not isinstance(x, Interval):
        return np.cos(x)
    return sin(x + np.pi / 2)


def asin(x):
    """arcsin of a float, an array or an :class:`Interval` (within [−1, 1])."""
    if not isinstance(x, Interval):
        return np.arcsin(x)
    if np.any(np.asarray(x.lo) < -1) or np.any(np.asarray(x.hi) > 1):
        raise ValueError("asin of an interval reaching beyond [−1, 1]")
    return Interval(np.arcsin(x.lo), np.arcsin(x.hi))


def sqrt(x):
    """√ of a float, an array or an :class:`Interval` (of non-negative values)."""
    if not isinstance(x, Interval):
        return np.sqrt(x)
    if np.any(np.asarray(x.lo) < 0):
        raise ValueError("sqrt of an interval reaching below 0")
    return Interval(np.sqrt(x.lo), np.sqrt(x.hi))


def as_interval(value) -> Interval:
    """A float or an Interval as an Interval (constants in formulas stay floats)."""
    return value if isinstance(value, Interval) else Interval(value, value)
