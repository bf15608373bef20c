"""A PI complementary filter on the raw frames: gyro integration held by absolute references.

The paper's estimator integrates the gyros with nothing but a reset at heel-strike to hold the
angles (Section 7, Appendix C-4). This filter integrates the same gyros (their offsets in rad/s,
C-4) and pulls the integral toward every absolute reference the sensors offer, each through a
second-order complementary loop whose integral term tracks the gyro bias:

* **hip encoder** (every tick): phi, and with it the inner gyro's bias relative to the outer one;
  the gearbox backlash is taken out by the side the commanded torque presses the gears to
  (C-2.2.1);
* **accelerometer** (every tick outside walk mode, outer legs): the direction of gravity in the sensor frame once
  the hip's acceleration and the mounting point's tangential and centripetal terms are removed
  with the gyro-derived rates (stance leg pinned at its foot, ``sensors.accelerometer``). With
  the optional X axis this is the tilt itself, at first order; with Z alone only
  ``g cos(theta)``, which near upright says nothing (weighted out, see ``use_accel_z``);
* **swing-leg pendulum** (balance mode, inner feet in the air): Eq. 2 of the model with the
  commanded hip torque is an algebraic relation for the swinging leg's absolute angle; with the X
  axis present it holds the X axis's tilt offset instead;
* **double stance** (both feet loaded): the general solver of
  :mod:`ranger_est.model.double_stance` (heel and toe corners included, C-4) gives the outer
  leg's absolute angle from the hip and ankle encoders; averaged over a window after the second
  foot loads and applied once per double stance.

Rates are the gyros minus the tracked biases, times tracked scale factors (C-3.3's automatic
gain calibration in a continuous form). Every reference but the hip encoder needs a foot on the
ground; with no foot loaded (a robot lifted or on a stand) the filter still integrates the gyros
(the paper's estimator stops, C-4, which freezes the angles at a value that no longer means
anything) and flags each such tick ``no_ground_reference``: theta is then the gyros' integral
from its last referenced value, held at rest by the rest detector's offsets. It zeroes the gyros
and sets the pose while the robot is held still (``robot_mode == cal_gyros``), and estimates no
covariance. Design, crossover reasoning and
measured figures: ``docs/fusion.md`` ("Complementary filter"). Per-tick logic:
:mod:`.complementary_kernel`, one compiled kernel behind both :meth:`ComplementaryFilter.step`
and :meth:`ComplementaryFilter.run`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..errors import ParameterError
from ..model.parameters import RobotParameters
from ..records import ROBOT_MODES
from ..sensors.filters import DigitalFilter
from . import complementary_kernel as ck
from . import complementary_layout as cl
from . import frontend as fe
from .base import ESTIMATE_DTYPE, CompiledStep, Estimate, Estimates, Estimator, EstimatorContext
from .complementary_parameters import ComplementaryParameters, omega, pack_parameters, used_mask
from .registry import register
from .rest import N_REST, rest_reset

__all__ = ["ComplementaryFilter", "ComplementaryParameters", "ErrorBudget", "error_budget", "pi_gains"]

pi_gains = cl.pi_gains

_CONTEXT_MODES = {"walking": ROBOT_MODES["walk"], "balance": ROBOT_MODES["balance"]}
_OUTPUT_BLOCK = 4096  # estimate records allocated at a time by step()


class ComplementaryFilter(Estimator):
    """The PI complementary filter behind the common interface (module docstring).

    Parameters
    ----------
    nominal : SensorSuiteParameters, NominalConstants or None
        Sensor constants the filter may know (only ``.nominal`` of a suite record is read).
    params : ComplementaryParameters, optional
    robot : RobotParameters, optional
        Nominal model for the swing-leg pendulum (default: Table 1).
    mode : str
        ``"walking"`` or ``"balance"``: the robot mode assumed for frames whose ``robot_mode`` is
        NaN.
    """

    name = "complementary"

    def __init__(self, nominal=None, params: ComplementaryParameters | None = None,
                 robot: RobotParameters | None = None, *, mode: str = "walking") -> None:
        if mode not in _CONTEXT_MODES:
            raise ParameterError(f"complementary filter mode must be 'walking' or 'balance', got {mode!r}")
        self.front = fe.FrontEnd(nominal)
        self.nominal = self.front.nominal
        self.params = params or ComplementaryParameters()
        self.robot = robot or RobotParameters()
        self.mode = mode
        self._P = pack_parameters(self.nominal, self.params, self.robot, _CONTEXT_MODES[mode],
                                  used_mask(self.params, self.front))
        design = DigitalFilter.butterworth(2, self.params.reference_filter_hz, self.nominal.loop_rate_hz)
        self._FC = np.zeros((3, design.order + 1))
        self._FC[cl.ROW_B], self._FC[cl.ROW_A] = design.b, design.a
        self._FC[cl.ROW_ZI, : design.order] = design.zi_unit
        self._C = self.front.constants
        self._frame = np.zeros(1, dtype=fe.FRAME_DTYPE)
        self._Z = np.empty(fe.N_MEASUREMENTS)
        self._block = np.empty(0, dtype=ESTIMATE_DTYPE)
        self._slot = 0
        self.reset()

    @classmethod
    def from_context(cls, context: EstimatorContext) -> ComplementaryFilter:
        """Registry factory: nominal sensors, robot and mode from the context, options as parameters."""
        robot = context.robot if isinstance(context.robot, RobotParameters) else None
        return cls(context.sensors, ComplementaryParameters.from_options(dict(context.options)), robot,
                   mode=context.mode)

    def input_fields(self) -> tuple[str, ...]:
        """Frame fields measured from (:mod:`.inputs`): gyros, hip, contacts, and per options the
        accelerometer, the ankles (double stance) and the filtered gyros."""
        p = self.params
        fields = ["gyro_outer_adc", "gyro_inner_adc", "hip_counts", "contact_outer", "contact_inner"]
        if p.use_accel_z or p.use_accel_x:
            fields.append("accel_z_adc")
            if self.nominal.accelerometer.x_axis_enabled:
                fields.append("accel_x_adc")
        if p.use_double_stance:
            fields += ["ankle_outer_counts", "ankle_inner_counts"]
        if p.rate_source == "filtered":
            fields += ["gyro_outer_filtered", "gyro_inner_filtered"]
        return tuple(fields)

    def reset(self) -> None:
        """Power-on state: no calibration, nothing integrated, nominal offsets."""
        self._U = np.zeros((3, 3))
        self._S = np.zeros(cl.N_STATE)
        self._S[cl.S_PREV_MODE] = -1.0
        self._S[cl.S_HELD_FZ] = self.nominal.accelerometer.gravity_m_s2
        self._S[cl.S_DS_LAST_ERROR] = np.nan
        self._S[cl.S_PREV_T_MS] = np.nan
        self._S[cl.S_GAIN_OUTER] = 1.0
        self._S[cl.S_GAIN_INNER] = 1.0
        rest_reset(self._S[cl.S_REST:cl.S_REST + N_REST])
        self._F = np.zeros((cl.N_CHANNELS, self._FC.shape[1] - 1))
        self._G = np.zeros(fe.N_CALIBRATION)

    def _output_slot(self) -> int:
        """A record no earlier estimate uses: the next slot of a preallocated block.

        Each returned :class:`Estimate` views its own slot, so it never changes afterwards.
        """
        if self._slot >= len(self._block):
            self._block = np.empty(_OUTPUT_BLOCK, dtype=ESTIMATE_DTYPE)
            self._slot = 0
        self._slot += 1
        return self._slot - 1

    def step(self, frame: np.void) -> Estimate:
        """One tick: a raw frame (record of FRAME_DTYPE) in, the model-convention estimate out."""
        self._frame[0] = frame
        slot = self._output_slot()
        ck.step_kernel(self._frame, self._block, slot, self._P, self._C, self._U, self._S, self._F,
                       self._FC, self._G, self._Z)
        return Estimate(self._block[slot])

    def kernel(self) -> CompiledStep:
        """The per-tick kernel with this object's state (:func:`.complementary_kernel.loop_step`)."""
        return CompiledStep(ck.loop_step, (self._P, self._C, self._U, self._S, self._F, self._FC, self._G,
                                           self._Z))

    def step_interpreted(self, frame: np.void) -> Estimate:
        """:meth:`step` through the same kernel run as plain Python (the reference; slow)."""
        self._frame[0] = frame
        slot = self._output_slot()
        ck.tick(self._frame, 0, self._block, slot, self._P, self._C, self._U, self._S, self._F,
                self._FC, self._G, self._Z)
        return Estimate(self._block[slot])

    def run(self, frames: np.ndarray) -> Estimates:
        """Reset, then every frame through the compiled kernel; equals the :meth:`step` loop."""
        frames = fe._as_frames(frames)
        self.reset()
        est = np.empty(len(frames), dtype=ESTIMATE_DTYPE)
        ck.run_kernel(frames, est, self._P, self._C, self._U, self._S, self._F, self._FC, self._G, self._Z)
        return Estimates(est)

    @property
    def gyro_gains(self) -> tuple[float, float]:
        """(outer, inner) scale corrections applied to the gyro rates (1: nominal)."""
        return float(self._S[cl.S_GAIN_OUTER]), float(self._S[cl.S_GAIN_INNER])

    @property
    def last_double_stance_error_rad(self) -> float:
        """Kinematic minus estimated outer leg angle at the last double stance, rad (NaN: none)."""
        return float(self._S[cl.S_DS_LAST_ERROR])

    @property
    def accelerometer_offsets_m_s2(self) -> tuple[float, float]:
        """(Z, X) accelerometer offsets taken at the calibration pose, m/s^2."""
        return float(self._S[cl.S_OFFSET_Z]), float(self._S[cl.S_OFFSET_X])


class ErrorBudget(NamedTuple):
    """Predicted steady-state standard deviation of the angle error by source, rad.

    Attributes
    ----------
    gyro_noise, bias_walk, reference_noise, derivative_noise, total : float
    """

    gyro_noise: float
    bias_walk: float
    reference_noise: float
    derivative_noise: float
    total: float


def error_budget(crossover_hz: float, *, gyro_noise_rad_s_rthz: float, bias_walk_rad_s_rts: float,
                 reference_noise_rad_rthz: float, derivative_gain_s2: float = 0.0,
                 derivative_noise_rad_s_rthz: float = 0.0, derivative_filter_hz: float = 5.0,
                 damping_ratio: float = 1.0 / math.sqrt(2.0)) -> ErrorBudget:
    """Steady-state angle error of a continuous PI complementary loop, by noise source.

    With ``k_p = 2 zeta omega``, ``k_i = omega^2`` the estimate is
    ``theta_hat = HP(s) (omega_gyro / s) + LP(s) theta_ref``, ``HP = s^2 / D``,
    ``LP = (k_p s + k_i) / D``, ``D = s^2 + k_p s + k_i``. For white inputs (one-sided densities
    ``N``, two-sided PSD ``N^2 / 2``) the standard integrals give the variances

    * gyro white noise through ``1 / (s D / s^2)``: ``N_g^2 / (4 k_p)``;
    * bias random walk (``E[b^2] = B^2 t``) through ``1 / D``: ``B^2 / (2 k_p k_i)``;
    * white reference noise through ``LP``: ``N_r^2 (k_p^2 + k_i) / (4 k_p)``;
    * a reference term ``c theta_ddot`` made from a differentiated gyro (the accelerometer's
      tangential term, the pendulum's inertia term): above the crossover ``LP s ~ k_p``, so it
      adds white noise ``k_p c B_f(s) omega_n`` to the estimate, ``B_f`` the second-order
      Butterworth prefilter of noise bandwidth ``1.11 f_f``: ``(k_p c)^2 N_d^2 1.11 f_f``.

    Parameters
    ----------
    crossover_hz : float
        Natural frequency of the loop, Hz.
    gyro_noise_rad_s_rthz, bias_walk_rad_s_rts : float
        Gyro white-noise density, (rad/s)/sqrt(Hz), and bias random walk, (rad/s)/sqrt(s).
    reference_noise_rad_rthz : float
        White-noise density of the reference angle, rad/sqrt(Hz).
    derivative_gain_s2 : float
        ``c`` of the differentiated-gyro term, s^2 (e.g. mount distance / g).
    derivative_noise_rad_s_rthz : float
        White-noise density of the differentiated gyro, (rad/s)/sqrt(Hz).
    derivative_filter_hz : float
        Cut-off of the prefilter before differentiation, Hz.
    damping_ratio : float

    Returns
    -------
    ErrorBudget
    """
    w = omega(crossover_hz)
    kp, ki = 2.0 * damping_ratio * w, w * w
    var_g = gyro_noise_rad_s_rthz**2 / (4.0 * kp)
    var_b = bias_walk_rad_s_rts**2 / (2.0 * kp * ki)
    var_r = reference_noise_rad_rthz**2 * (kp * kp + ki) / (4.0 * kp)
    bandwidth = math.pi / (2.0 * 2.0) / math.sin(math.pi / (2.0 * 2.0)) * derivative_filter_hz
    var_d = (kp * derivative_gain_s2) ** 2 * derivative_noise_rad_s_rthz**2 * bandwidth
    parts = [math.sqrt(v) for v in (var_g, var_b, var_r, var_d)]
    return ErrorBudget(*parts, math.sqrt(var_g + var_b + var_r + var_d))


register("complementary", ComplementaryFilter.from_context,
         "PI complementary filter: gyros held by encoder, accelerometer, pendulum and double stance")
