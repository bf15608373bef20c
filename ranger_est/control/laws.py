"""The linear balance laws, written once for every controller and simulator (paper, Eq. 9).

``T = -K x`` with the sign of docs/model.md, optionally with the torque already in flight
(the delay-aware law ``c = -K [x, a]``), then limited to the motor's torque. They are
:func:`ranger_est.jit.inline` (compiled with the caller's options): the batch engine, the balance
truth and the closed loop compile them in; the controllers of :mod:`.designs` call their
``py_func`` on floats.
"""

from __future__ import annotations

from ..jit import inline


@inline
def state_feedback(k0, k1, k2, k3, theta, theta_dot, phi, phi_dot):
    """-K x for the gain K = [k0, k1, k2, k3] and the state x, N m (unlimited)."""
    return -(k0 * theta + k1 * theta_dot + k2 * phi + k3 * phi_dot)


@inline
def delayed_state_feedback(k0, k1, k2, k3, k4, theta, theta_dot, phi, phi_dot, applied_nm):
    """-K [x, a] for the delay-aware gain K (5,) and the torque ``applied_nm`` being applied."""
    return -(k0 * theta + k1 * theta_dot + k2 * phi + k3 * phi_dot + k4 * applied_nm)


@inline
def saturate(torque_nm, limit_nm):
    """``torque_nm`` limited to +-``limit_nm``."""
    return min(max(torque_nm, -limit_nm), limit_nm)
