"""The controller interface and the linear state-feedback controllers (paper, Eq. 9).

Every controller maps, once per control tick, the state estimate x_hat = [theta, theta_dot, phi,
phi_dot] (model convention) and the torque being applied during this tick to the hip torque
command for the next tick (the loop has one tick of computation delay: the command computed at
tick k acts from tick k + 1). The arithmetic is :mod:`.laws`', the same as compiled.

Compiled loops run a controller through the :class:`ControllerKernel` it publishes
(:meth:`Controller.kernel`): a law code, its gain, and its state arrays, which
:func:`ranger_est.control.compiled.command` interprets each tick.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import NamedTuple

import numpy as np

from . import laws

# The laws of .laws, interpreted (on floats: the same rounding as compiled).
_state_feedback = laws.state_feedback.py_func
_delayed_state_feedback = laws.delayed_state_feedback.py_func
_saturate = laws.saturate.py_func

#: Law codes of :class:`ControllerKernel`: no torque, c = -K[:4] x_hat, c = -K [x_hat, a] (K of
#: length 5), and the LQG controller (its own Kalman filter, then the delay-aware LQR).
LAW_STANDBY, LAW_STATIC, LAW_DELAYED, LAW_LQG = range(4)

#: Measurements of the controllers that filter measurements themselves (LQG), in order.
LQG_MEASUREMENTS = ("gyro_outer_rad_s", "gyro_inner_rad_s", "hip_encoder_rad")

#: Length of the LQG controller's statistics array: samples, three sums, started flag.
LQG_STATS = 5


class ControllerKernel(NamedTuple):
    """A controller as compiled loops run it (:func:`ranger_est.control.compiled.command`).

    Attributes
    ----------
    law : int
        :data:`LAW_STANDBY`, :data:`LAW_STATIC`, :data:`LAW_DELAYED` or :data:`LAW_LQG`.
    gain : (5,) float array
        The law's gain (the last entry multiplies the applied torque; 0 for the static law).
    state : tuple
        ``(half_backlash, rows, IKH, L, F, G, saturation, prior, posterior, stats)``: the LQG
        filter's constants and state arrays (shared with the object), or placeholders of the same
        types for the other laws (:func:`idle_state`), so one compiled loop runs every law.
    """

    law: int
    gain: np.ndarray
    state: tuple


def idle_state(saturation_nm: float, n_filter: int = 5) -> tuple:
    """The :attr:`ControllerKernel.state` of a controller without a filter: the torque limit and
    empty LQG-shaped arrays."""
    n = n_filter
    return (0.0, np.zeros(2, dtype=np.int64), np.zeros((n, n)), np.zeros((n, 2)), np.zeros((n, n)),
            np.zeros(n), float(saturation_nm), np.zeros(n), np.zeros(n), np.zeros(LQG_STATS))


class Controller(ABC):
    """A balance controller run once per tick.

    Attributes
    ----------
    name : str
        Registry name.
    saturation_nm : float
        The command is limited to +-this (the firmware's torque limit).
    uses_measurements : bool
        True for controllers that filter measurements themselves (LQG): the loop then passes the
        measurement vector of :data:`LQG_MEASUREMENTS` to :meth:`step`.
    """

    name: str = ""
    saturation_nm: float = 5.0
    uses_measurements: bool = False

    def reset(self) -> None:  # noqa: B027 - a stateless law has nothing to forget
        """Forget all state (a new trial)."""

    @abstractmethod
    def step(self, x_hat: np.ndarray, applied_nm: float, measurement: np.ndarray | None = None,
             balancing: bool = True) -> float:
        """The command for the next tick, N m.

        Parameters
        ----------
        x_hat : (4,) array
            State estimate [theta, theta_dot, phi, phi_dot] at this tick.
        applied_nm : float
            Torque commanded for (and applied during) this tick.
        measurement : (3,) array, optional
            Measurements of :data:`LQG_MEASUREMENTS` (only for ``uses_measurements``).
        balancing : bool
            False during the gyro-calibration hold (the command is then ignored by the loop).
        """

    def _limit(self, u: float) -> float:
        return _saturate(u, self.saturation_nm)

    def kernel(self) -> ControllerKernel | None:
        """The controller in the form compiled loops run (:class:`ControllerKernel`), on this
        object's state (called after :meth:`reset`), or None when it has none (default)."""
        return None


class StateFeedback(Controller):
    """T = clip(-K x_hat): the paper's law (Eq. 9 with the sign of docs/model.md)."""

    def __init__(self, name: str, gain: np.ndarray, saturation_nm: float) -> None:
        self.name = name
        self.gain = np.asarray(gain, dtype=float).copy()
        self.saturation_nm = saturation_nm
        self._k = tuple(float(v) for v in self.gain)

    def step(self, x_hat, applied_nm, measurement=None, balancing=True) -> float:
        return self._limit(_state_feedback(*self._k, x_hat[0], x_hat[1], x_hat[2], x_hat[3]))

    def kernel(self) -> ControllerKernel:
        return ControllerKernel(LAW_STATIC, np.append(self.gain, 0.0), idle_state(self.saturation_nm))


class Standby(Controller):
    """No torque at all (the paper's balance standby, Section 6)."""

    name = "standby"

    def step(self, x_hat, applied_nm, measurement=None, balancing=True) -> float:
        return 0.0

    def kernel(self) -> ControllerKernel:
        return ControllerKernel(LAW_STANDBY, np.zeros(5), idle_state(self.saturation_nm))


class DelayedFeedback(StateFeedback):
    """c_k = clip(-K [x_hat_k, a_k]): a discrete law that knows the torque already in flight
    (the gain has five entries, the last for the applied torque)."""

    def step(self, x_hat, applied_nm, measurement=None, balancing=True) -> float:
        return self._limit(_delayed_state_feedback(*self._k, x_hat[0], x_hat[1], x_hat[2], x_hat[3],
                                                   applied_nm))

    def kernel(self) -> ControllerKernel:
        return ControllerKernel(LAW_DELAYED, self.gain.copy(), idle_state(self.saturation_nm))
