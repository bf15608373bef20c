"""An estimator that publishes its own compiled step runs in the compiled closed loop unedited.

The estimator here is small but real: it integrates the outer gyro's filtered code (offset zeroed
during the calibration hold) and reads phi from the hip encoder, written once as a jittable tick
that ``step`` runs interpreted and ``kernel()`` hands to the loop. The compiled trial must equal
the Python-engine trial record for record.
"""

import math
from pathlib import Path

import numpy as np
import pytest
from numba.extending import register_jitable

from ranger_est import jit
from ranger_est.fusion import CompiledStep, Estimate, Estimator, empty_estimates, register
from ranger_est.fusion.registry import available
from ranger_est.loop.compiled import trial_loop
from ranger_est.loop.config import ClosedLoopConfig, HandlingProcedure
from ranger_est.loop.engines import run_trial
from ranger_est.records import ROBOT_MODES
from ranger_est.sensors.encoder import counts_to_rad
from ranger_est.sensors.gyro import gyro_codes_to_rate_rad_s

NAME = "test-gyro-integrator"
CAL = float(ROBOT_MODES["cal_gyros"])


@register_jitable
def integrator_tick(frame, out, constants, state):
    """constants: [gyro zero code, rad/s per code, dt, hip counts at phi = 0, rad per count];
    state: [code sum, samples, theta]."""
    code = frame["gyro_outer_filtered"]
    if frame["robot_mode"] == CAL and not math.isnan(code):
        state[0] += code
        state[1] += 1.0
        state[2] = 0.0
    offset = state[0] / state[1] if state[1] > 0.0 else constants[0]
    rate = (code - offset) * constants[1]
    if frame["robot_mode"] != CAL:
        state[2] += rate * constants[2]
    out["t_ms"] = frame["t_ms"]
    out["theta"] = state[2]
    out["theta_dot"] = rate
    out["phi"] = (frame["hip_counts"] - constants[3]) * constants[4]
    out["phi_dot"] = 0.0
    out["input_missing"] = np.uint8(1 if math.isnan(code) else 0)


@register_jitable
def integrator_step(frames, truth, k, estimates, state):
    constants, memory = state
    integrator_tick(frames[k], estimates[k], constants, memory)
    return True


class GyroIntegrator(Estimator):
    name = NAME

    def __init__(self, sensors) -> None:
        nominal = sensors.nominal
        g, hip = nominal.gyro, nominal.hip_encoder
        zero = g.zero_code
        self.constants = np.array([
            zero, float(gyro_codes_to_rate_rad_s(zero + 1.0, g, zero_code=zero)), nominal.dt_s,
            float(hip.initial_counts), float(counts_to_rad(hip.initial_counts + 1, hip)),
        ])
        self.reset()

    def reset(self) -> None:
        self.memory = np.zeros(3)

    def step(self, frame: np.void) -> Estimate:
        out = empty_estimates(1)
        integrator_tick(frame, out[0], self.constants, self.memory)  # interpreted
        return Estimate(out[0])

    def kernel(self) -> CompiledStep:
        return CompiledStep(integrator_step, (self.constants, self.memory))


if NAME not in available():
    register(NAME, lambda context: GyroIntegrator(context.sensors), "test: integrated outer gyro")

CONFIG = ClosedLoopConfig(balance_s=1.5, procedure=HandlingProcedure(calibration_s=0.4))


def _outcome(result) -> dict:
    """A trial's scalar outcome with NaN written as a string, so that equal means identical."""
    return {k: "nan" if isinstance(v, float) and math.isnan(v) else v for k, v in result.summary().items()}


@pytest.mark.parametrize("controller", ["lqr", "robust", "lqg"])
def test_a_registered_compiled_step_runs_in_the_compiled_loop_equal_to_its_step_loop(controller):
    fused = run_trial(CONFIG, NAME, controller, seed=3, trial=1, engine="fused", record=True)
    compiled = run_trial(CONFIG, NAME, controller, seed=3, trial=1, engine="compiled", record=True)
    assert fused.balance_ticks > 100  # the estimator drives the loop for a while
    assert _outcome(compiled) == _outcome(fused)
    for name in ("truth", "frames", "estimates"):
        a, b = getattr(compiled.series, name), getattr(fused.series, name)
        for field in a.dtype.names:
            assert np.array_equal(a[field], b[field], equal_nan=True), (name, field)
    np.testing.assert_array_equal(compiled.series.applied_nm, fused.series.applied_nm)


def test_the_generated_loop_is_cached_on_disk_under_the_step_name():
    run_trial(CONFIG, NAME, "lqr", seed=0, engine="compiled")
    loop = trial_loop(integrator_step)
    folder = jit.cache_location(loop)
    assert folder is not None
    assert list(Path(folder).glob("compiled.trial_loop.locals.loop-*.nbi"))  # an index per step
    assert trial_loop(integrator_step) is loop  # made once per process


def test_auto_engine_picks_the_compiled_loop_for_a_published_step():
    auto = run_trial(CONFIG, NAME, "lqr", seed=2)
    fused = run_trial(CONFIG, NAME, "lqr", seed=2, engine="fused")
    assert _outcome(auto) == _outcome(fused)
