"""The true values of a scenario log's calibration parameters (for tests and benchmarks only).

A scenario's metadata records the seed, the true robot and the true sensor parameters; the
sensor suite's realization (turn-on offsets, gain errors) and its hidden bias series follow
from the seed exactly as the scenario drew them (:func:`ranger_est.datasets.scenarios.generate`
spawns the sensor stream from the seed). Each value is the quantity
:mod:`ranger_est.fusion.calibration_record` defines, at the same tick.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ParameterError
from ..fusion.calibration_fits import balance_reference
from ..fusion.calibration_record import PARAMETERS
from ..sensors import SensorSuite
from ..sensors.accelerometer import misaligned, specific_force
from .dataset import Dataset

#: Scenarios whose sensor stream :func:`true_calibration` can redraw (sensors fed the truth's
#: own torques; the closed loop's sensors are driven tick by tick by its controller).
SUPPORTED_SCENARIOS = ("walking", "balance", "rest", "encoder-calibration")


def true_calibration(dataset: Dataset, release_tick: int | None) -> dict[str, float]:
    """Name -> true value (``PARAMETERS`` order) of a scenario dataset, gyro offsets and
    accelerometer offsets at ``release_tick`` (NaN for those when it is None).

    Raises
    ------
    ParameterError
        The dataset is not a scenario of :data:`SUPPORTED_SCENARIOS` with truth.
    """
    meta = dataset.metadata
    if meta.scenario not in SUPPORTED_SCENARIOS or dataset.truth is None or meta.seed is None:
        raise ParameterError(f"true calibration needs a generated {', '.join(SUPPORTED_SCENARIOS)} "
                             f"dataset with truth; got scenario {meta.scenario!r}")
    from .scenarios import _streams  # the scenario's own split of the seed

    sensors = meta.sensors
    hw = sensors.hardware
    truth = dataset.truth
    commands = None
    if meta.scenario == "encoder-calibration":
        from ..sensors.suite import COMMAND_DTYPE
        commands = np.empty(len(truth), dtype=COMMAND_DTYPE)
        for name in COMMAND_DTYPE.names:
            commands[name] = dataset.frames[name]
    run = SensorSuite(sensors).simulate(truth, _streams(meta.seed)[1], commands)
    if not np.array_equal(run.frames["gyro_outer_adc"], dataset.frames["gyro_outer_adc"], equal_nan=True):
        raise ParameterError("the redrawn sensor stream does not reproduce the log's frames")
    r = run.realization
    out = dict.fromkeys(PARAMETERS, math.nan)
    out["gyro_scale_error_outer"] = r.gyro_outer_gain_error
    out["gyro_scale_error_inner"] = r.gyro_inner_gain_error
    out["hip_backlash_rad"] = hw.hip_encoder.backlash_rad
    out["ankle_compliance_outer_rad_per_nm"] = hw.ankle_outer_encoder.compliance_rad_per_nm
    out["ankle_compliance_inner_rad_per_nm"] = hw.ankle_inner_encoder.compliance_rad_per_nm
    robot, nominal = meta.robot, meta.nominal_robot or meta.robot
    out["com_offset_outer_m"] = robot.a - nominal.a
    out["com_offset_inner_m"] = robot.b - nominal.b
    if release_tick is None:
        return out
    k = release_tick
    out["gyro_offset_outer_rad_s"] = float(run.hidden["gyro_bias_outer_rad_s"][k])
    out["gyro_offset_inner_rad_s"] = float(run.hidden["gyro_bias_inner_rad_s"][k])
    t = truth[k]
    acc = sensors.nominal.accelerometer
    g = acc.gravity_m_s2
    below_hip = acc.leg_length_m - acc.distance_from_foot_m
    f_z, f_x = specific_force(float(t["theta_outer"]), float(t["theta_outer_dot"]), float(t["theta_outer_ddot"]),
                              float(t["hip_x_ddot"]), float(t["hip_y_ddot"]), below_hip, g)
    delta = hw.accelerometer.misalignment_rad
    s_z, s_x = misaligned(f_z, f_x, math.cos(delta), math.sin(delta))
    theta = float(t["theta_outer"])
    out["accel_offset_z_m_s2"] = ((1.0 + r.accel_z_gain_error) * s_z + float(run.hidden["accel_z_bias_m_s2"][k])
                                  - g * math.cos(theta))
    out["accel_offset_x_m_s2"] = ((1.0 + r.accel_x_gain_error) * s_x + float(run.hidden["accel_x_bias_m_s2"][k])
                                  - g * math.sin(theta))
    out["balance_reference_theta_rad"] = balance_reference(robot, float(t["theta_inner"] - t["theta_outer"]))
    return out
