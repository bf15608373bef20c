"""Second-order Taylor arithmetic in time: values with exact first and second derivatives.

A :class:`Jet` carries ``(value, d/dt, d2/dt2)`` through ``+ - * /`` and the numpy ufuncs the
walk's geometry uses, so rates and accelerations of the walking truth are the exact
derivatives of its angles and positions, to rounding. :func:`smoothstep` and :func:`quintic`
are the curves the walk is built from.
"""

from __future__ import annotations

import numpy as np


class Jet:
    """Second-order Taylor jet ``(value, first derivative, second derivative)`` in time.

    Arrays of any broadcastable shape. Supports ``+ - * /``, negation and the
    numpy ufuncs ``sin``, ``cos``, ``sqrt``, ``arctan2``, ``arccos``, so geometry written with
    numpy calls (e.g. :mod:`ranger_est.model.feet`) yields exact derivatives by the chain rule.
    """

    __slots__ = ("v", "d", "dd")
    __array_priority__ = 1000

    def __init__(self, v, d=0.0, dd=0.0):
        self.v = np.asarray(v, dtype=float)
        self.d = np.asarray(d, dtype=float)
        self.dd = np.asarray(dd, dtype=float)

    @staticmethod
    def _lift(x) -> Jet:
        return x if isinstance(x, Jet) else Jet(x)

    def __add__(self, other):
        o = Jet._lift(other)
        return Jet(self.v + o.v, self.d + o.d, self.dd + o.dd)

    __radd__ = __add__

    def __neg__(self):
        return Jet(-self.v, -self.d, -self.dd)

    def __sub__(self, other):
        return self + (-Jet._lift(other))

    def __rsub__(self, other):
        return Jet._lift(other) + (-self)

    def __mul__(self, other):
        o = Jet._lift(other)
        return Jet(
            self.v * o.v,
            self.d * o.v + self.v * o.d,
            self.dd * o.v + 2.0 * self.d * o.d + self.v * o.dd,
        )

    __rmul__ = __mul__

    def __truediv__(self, other):
        o = Jet._lift(other)
        q = self.v / o.v
        qd = (self.d - q * o.d) / o.v
        qdd = (self.dd - 2.0 * qd * o.d - q * o.dd) / o.v
        return Jet(q, qd, qdd)

    def __rtruediv__(self, other):
        return Jet._lift(other) / self

    def __array_ufunc__(self, ufunc, method, *inputs, **kwargs):
        if method != "__call__" or kwargs:
            return NotImplemented
        ops = {
            np.add: lambda a, b: Jet._lift(a) + b,
            np.subtract: lambda a, b: Jet._lift(a) - b,
            np.multiply: lambda a, b: Jet._lift(a) * b,
            np.true_divide: lambda a, b: Jet._lift(a) / b,
            np.negative: lambda a: -a,
            np.sin: Jet._sin,
            np.cos: Jet._cos,
            np.sqrt: Jet._sqrt,
            np.arccos: Jet._arccos,
            np.arctan2: lambda y, x: Jet._arctan2(Jet._lift(y), Jet._lift(x)),
        }
        if ufunc not in ops:
            return NotImplemented
        return ops[ufunc](*inputs)

    def _sin(self):
        s, c = np.sin(self.v), np.cos(self.v)
        return Jet(s, c * self.d, c * self.dd - s * self.d**2)

    def _cos(self):
        s, c = np.sin(self.v), np.cos(self.v)
        return Jet(c, -s * self.d, -s * self.dd - c * self.d**2)

    def _sqrt(self):
        r = np.sqrt(self.v)
        rd = self.d / (2.0 * r)
        return Jet(r, rd, (self.dd - 2.0 * rd**2) / (2.0 * r))

    def _arccos(self):
        s = np.sqrt(1.0 - self.v**2)
        return Jet(np.arccos(self.v), -self.d / s, -self.dd / s - self.v * self.d**2 / s**3)

    @staticmethod
    def _arctan2(y: Jet, x: Jet):
        r2 = x.v**2 + y.v**2
        n = x.v * y.d - y.v * x.d
        nd = x.v * y.dd - y.v * x.dd
        r2d = 2.0 * (x.v * x.d + y.v * y.d)
        return Jet(np.arctan2(y.v, x.v), n / r2, (nd * r2 - n * r2d) / r2**2)


def time_jet(t: np.ndarray) -> Jet:
    """The jet of time itself at the instants ``t`` (rate 1, no curvature)."""
    return Jet(t, np.ones_like(t), np.zeros_like(t))


def instant_jet(t: float) -> Jet:
    """The time jet of a single instant."""
    return time_jet(np.array([t]))


def _polynomial(coefficients, s):
    """Horner evaluation of ``sum c_i s^i`` (coefficients lowest first)."""
    out = coefficients[-1] + 0.0 * s
    for c in coefficients[-2::-1]:
        out = out * s + c
    return out


def smoothstep(s):
    """C2 step 10 s^3 - 15 s^4 + 6 s^5 from 0 at s=0 to 1 at s=1 (zero slope and curvature)."""
    return _polynomial((0.0, 0.0, 0.0, 10.0, -15.0, 6.0), s)


def quintic(start: Jet, end: Jet, a: float, b: float, t: Jet):
    """Quintic Hermite on ``[a, b]`` with the value, rate and acceleration of ``start``/``end``."""
    T = b - a
    p0, v0, a0 = start.v.item(), start.d.item() * T, start.dd.item() * T**2
    p1, v1, a1 = end.v.item(), end.d.item() * T, end.dd.item() * T**2
    c = (
        p0,
        v0,
        0.5 * a0,
        -10 * p0 - 6 * v0 - 1.5 * a0 + 10 * p1 - 4 * v1 + 0.5 * a1,
        15 * p0 + 8 * v0 + 1.5 * a0 - 15 * p1 + 7 * v1 - a1,
        -6 * p0 - 3 * v0 - 0.5 * a0 + 6 * p1 - 3 * v1 + 0.5 * a1,
    )
    return _polynomial(c, (t - a) / T)
