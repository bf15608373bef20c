"""Foot-contact sensors: load response, 10 Hz filter, 850 threshold, heel corner."""

from __future__ import annotations

import numpy as np
import scipy.signal

from ranger_est.records import empty_truth
from ranger_est.sensors import ContactImperfections, SensorSuite, SensorSuiteParameters

IMP = ContactImperfections()


def truth_with_loads(load_outer, load_inner=0.0, heel_outer=0, n=None):
    n = n or len(np.atleast_1d(load_outer))
    truth = empty_truth(n)
    truth["t_s"] = np.arange(n) * 1e-3
    truth["load_outer_n"] = load_outer
    truth["load_inner_n"] = load_inner
    truth["heel_contact_outer"] = heel_outer
    return truth


def test_raw_values_unloaded_and_loaded_from_the_hardware_facts():
    weight = IMP.reference_load_n
    frames = SensorSuite(SensorSuiteParameters.ideal()).frames(truth_with_loads(weight, 0.0, n=300), 0)
    np.testing.assert_array_equal(frames["contact_outer_raw"], 7000.0)
    np.testing.assert_array_equal(frames["contact_inner_raw"], 700.0)
    np.testing.assert_array_equal(frames["contact_outer"], 1.0)
    np.testing.assert_array_equal(frames["contact_inner"], 0.0)


def test_raw_is_proportional_to_load_and_halved_on_the_heel_corner():
    load = np.linspace(0.0, 60.0, 500)
    suite = SensorSuite(SensorSuiteParameters.ideal())
    arc = suite.frames(truth_with_loads(load), 0)["contact_outer_raw"]
    heel = suite.frames(truth_with_loads(load, heel_outer=1), 0)["contact_outer_raw"]
    per_newton = (7000.0 - 700.0) / IMP.reference_load_n
    np.testing.assert_array_equal(arc, np.floor(700.0 + per_newton * load + 0.5))
    np.testing.assert_array_equal(heel, np.floor(700.0 + per_newton * (0.5 * load) + 0.5))
    np.testing.assert_array_equal(np.minimum(arc, 8190.0), arc)


def test_contact_bit_switches_when_the_10hz_filtered_value_crosses_850():
    n = 500
    load = np.where(np.arange(n) >= 100, 5.0, 0.0)  # a light touch: raw 700 -> about 1280
    frames = SensorSuite(SensorSuiteParameters.ideal()).frames(truth_with_loads(load), 0)
    raw = frames["contact_outer_raw"]
    b, a = scipy.signal.butter(2, 10.0, fs=1000.0)
    filtered, _ = scipy.signal.lfilter(b, a, raw, zi=scipy.signal.lfilter_zi(b, a) * raw[0])
    expected = (filtered > 850.0).astype(float)
    np.testing.assert_array_equal(frames["contact_outer"], expected)
    first = int(np.argmax(frames["contact_outer"]))
    assert 100 < first < 140  # the filter delays detection by tens of milliseconds


def test_noise_is_applied_with_the_default_level():
    frames = SensorSuite().frames(truth_with_loads(np.zeros(20000)), np.random.default_rng(6))
    raw = frames["contact_outer_raw"]
    assert abs(raw.std() / np.hypot(IMP.noise_std_raw, 1 / np.sqrt(12)) - 1.0) < 6 / np.sqrt(2 * 20000)
    np.testing.assert_array_equal(frames["contact_outer"], 0.0)
