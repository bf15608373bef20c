"""Sensor parameters: validation, the nominal/true split, and the loop rate as a parameter."""

from __future__ import annotations

import math
from dataclasses import fields, replace

import numpy as np
import pytest

from ranger_est.errors import ParameterError
from ranger_est.records import empty_truth
from ranger_est.sensors import (
    EncoderImperfections,
    EncoderNominal,
    FirmwareFilterNominal,
    GyroImperfections,
    GyroNominal,
    HardwareImperfections,
    NominalConstants,
    SensorSuite,
    SensorSuiteParameters,
    gyro_codes_to_rate_rad_s,
)


def test_invalid_values_raise_parameter_errors_naming_the_field():
    with pytest.raises(ParameterError, match="GyroImperfections.noise_density_rad_s_rthz"):
        GyroImperfections(noise_density_rad_s_rthz=-1.0)
    with pytest.raises(ParameterError, match="GyroNominal.mounting_sign"):
        GyroNominal(mounting_sign=0)
    with pytest.raises(ParameterError, match="EncoderNominal.initial_counts"):
        EncoderNominal(initial_counts=40000)
    with pytest.raises(ParameterError, match="edge_error_std_counts"):
        EncoderImperfections(edge_error_std_counts=0.3)
    with pytest.raises(ParameterError, match="Nyquist"):
        NominalConstants(loop_rate_hz=30.0)
    with pytest.raises(ParameterError, match="timer_resolution_s"):
        NominalConstants(loop_rate_hz=700.0)


def test_nominal_constants_hold_no_imperfection():
    """The record estimators may read carries only datasheet/firmware constants."""
    imperfection_words = ("noise", "bias", "offset", "gain_error", "misalignment", "backlash",
                          "compliance", "edge_error")

    def names(record):
        for f in fields(record):
            value = getattr(record, f.name)
            yield f.name
            if hasattr(value, "__dataclass_fields__"):
                yield from names(value)

    assert not [n for n in names(NominalConstants()) if any(w in n for w in imperfection_words)]
    assert SensorSuiteParameters.ideal().hardware == HardwareImperfections.ideal()


def test_x_axis_switch_and_defaults():
    p = SensorSuiteParameters()
    assert not p.nominal.accelerometer.x_axis_enabled
    assert p.with_x_axis().nominal.accelerometer.x_axis_enabled
    assert p.nominal.loop_rate_hz == 1000.0
    assert p.nominal.filters == FirmwareFilterNominal(2, 20.0, 20.0, 10.0)
    assert p.nominal.ankle_encoder.initial_counts == -25000 and p.nominal.hip_encoder.initial_counts == 0


def test_loop_rate_is_a_parameter_and_noise_density_keeps_the_filtered_level():
    levels = {}
    for rate in (1000.0, 500.0):
        params = SensorSuiteParameters(nominal=NominalConstants(loop_rate_hz=rate))
        hw = replace(HardwareImperfections.ideal(),
                     gyro_outer=GyroImperfections(noise_density_rad_s_rthz=2e-3, bias_random_walk_rad_s_rts=0.0,
                                                  turn_on_offset_std_rad_s=0.0, gain_error_std=0.0))
        params = replace(params, hardware=hw)
        n = int(40 * rate)
        truth = empty_truth(n)
        truth["t_s"] = np.arange(n) / rate
        frames = SensorSuite(params).frames(truth, np.random.default_rng(1))
        assert np.all(np.diff(frames["t_ms"]) == round(1000.0 / rate))
        levels[rate] = np.std(gyro_codes_to_rate_rad_s(frames["gyro_outer_filtered"], params.nominal.gyro))
    # the 20 Hz filter passes ~22 Hz of a white density at either rate (sampling error ~5 %)
    assert math.isclose(levels[1000.0], levels[500.0], rel_tol=0.12)
    # one-sided density x noise bandwidth: 2nd-order Butterworth ENBW = fc (pi/4) / sin(pi/4)
    assert math.isclose(levels[1000.0], 2e-3 * math.sqrt(20.0 * math.pi / 4 / math.sin(math.pi / 4)), rel_tol=0.12)
