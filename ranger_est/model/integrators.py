"""The classical fourth-order Runge-Kutta step, written once for every integrator of the package.

For a mechanical coordinate q with q_ddot = a(q, q_dot), one step of length h evaluates the
accelerations at four stage points

    a1 = a(q, q_dot)
    a2 = a(q + h/2 q_dot,               q_dot + h/2 a1)            (:func:`rk4_stage2`)
    a3 = a(q + h/2 (q_dot + h/2 a1),     q_dot + h/2 a2)            (:func:`rk4_stage3`)
    a4 = a(q + h (q_dot + h/2 a2),       q_dot + h a3)              (:func:`rk4_stage4`)

(the rates at the stage points are the q-derivatives of the first-order form x' = f(x), so this is
exactly classical RK4 on x = [q, q_dot]) and advances

    q_dot += h (a1 + 2 a2 + 2 a3 + a4) / 6                          (:func:`rk4_increment`)
    q     += h (q_dot + h (a1 + a2 + a3) / 6)                       (:func:`rk4_position_increment`)

the second line being the textbook ``q += h (k1 + 2 k2 + 2 k3 + k4) / 6`` with the stage rates
substituted (for a coordinate whose derivative is not its own rate, apply :func:`rk4_increment` to
the stage derivatives instead). The callers hold the derivative functions (the plant with its
actuator, the closed-loop batch law, the EKF's process model), which numba cannot take as
arguments of a cached kernel; they call these functions between their evaluations.

Rounding: ``reciprocal=True`` multiplies the weighted sums by 1/6, ``False`` divides them by 6.
The closed-loop plant and the batch lanes multiply; the balance truth and the EKF divide. The two
differ in the last bit, and each caller keeps the one it has always had (so outputs are unchanged
to the byte). The functions are :func:`ranger_est.jit.inline` (compiled with the caller's options,
the constant ``reciprocal`` folded away); their ``py_func`` also accepts numpy arrays.
"""

from __future__ import annotations

from ..jit import inline


@inline
def rk4_stage2(q, q_dot, half_h, a1):
    """Second stage point (q + h/2 q_dot, q_dot + h/2 a1); ``half_h`` is h / 2."""
    return q + half_h * q_dot, q_dot + half_h * a1


@inline
def rk4_stage3(q, q_dot, half_h, a1, a2):
    """Third stage point (q + h/2 (q_dot + h/2 a1), q_dot + h/2 a2)."""
    return q + half_h * (q_dot + half_h * a1), q_dot + half_h * a2


@inline
def rk4_stage4(q, q_dot, h, half_h, a2, a3):
    """Fourth stage point (q + h (q_dot + h/2 a2), q_dot + h a3)."""
    return q + h * (q_dot + half_h * a2), q_dot + h * a3


@inline
def _sixth(x, reciprocal):
    return x * (1.0 / 6.0) if reciprocal else x / 6.0


@inline
def rk4_increment(y, h, k1, k2, k3, k4, reciprocal):
    """y + h (k1 + 2 k2 + 2 k3 + k4) / 6: the RK4 update of y from its four stage derivatives."""
    return y + _sixth(h * (k1 + 2.0 * k2 + 2.0 * k3 + k4), reciprocal)


@inline
def rk4_position_increment(q, q_dot, h, a1, a2, a3, reciprocal):
    """q + h (q_dot + h (a1 + a2 + a3) / 6): the RK4 update of a position from its stage
    accelerations (module docstring)."""
    return q + h * (q_dot + _sixth(h * (a1 + a2 + a3), reciprocal))
