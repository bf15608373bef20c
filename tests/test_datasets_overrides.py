"""Robot and sensor parameter overrides of generated scenarios (``dataset generate --set``)."""

import json

import numpy as np
import pytest

from ranger_est.cli.main import main
from ranger_est.datasets.dataset import read_dataset, write_dataset
from ranger_est.datasets.overrides import parse_assignments, resolve
from ranger_est.datasets.scenarios import generate
from ranger_est.errors import ParameterError
from ranger_est.model.parameters import RobotParameters
from ranger_est.reports.standard_datasets import generate_dataset

NOISE = "sensors.hardware.gyro_outer.noise_density_rad_s_rthz"


def test_no_override_is_the_default_scenario():
    a = generate("balance", seed=2, seconds=1.5)
    b = generate("balance", seed=2, seconds=1.5, overrides={})
    assert a.frames.tobytes() == b.frames.tobytes() and a.truth.tobytes() == b.truth.tobytes()
    assert "parameter_overrides" not in b.metadata.notes


def test_robot_mass_reaches_the_truth_and_the_metadata(tmp_path):
    data = generate("rest", seed=1, seconds=0.5, overrides={"robot.m_b": "2.6"})
    p = RobotParameters()
    # Standing still, the feet carry the weight (statics): (m_a + m_b) g with the new m_b.
    load = data.truth["load_outer_n"] + data.truth["load_inner_n"]
    np.testing.assert_allclose(load, (p.m_a + 2.6) * p.g, rtol=1e-12)
    write_dataset(tmp_path / "x.mcap", data)
    meta = read_dataset(tmp_path / "x.mcap").metadata
    assert meta.robot.m_b == 2.6 and meta.nominal_robot.m_b == 2.6  # estimators are told it
    assert meta.notes["parameter_overrides"] == {"robot.m_b": 2.6}


def test_nominal_robot_can_differ_from_the_simulated_one():
    params = resolve({"robot.m_b": 2.6, "nominal_robot.m_a": 3.0})
    assert params.robot.m_b == 2.6 and params.robot.m_a == RobotParameters().m_a
    assert params.nominal_robot.m_b == 2.6 and params.nominal_robot.m_a == 3.0


def test_gyro_noise_override_scales_that_gyro_only():
    base = generate("rest", seed=4, seconds=4.0)
    noisy = generate("rest", seed=4, seconds=4.0, overrides={NOISE: 10 * 0.000712})
    for field in ("gyro_inner_adc", "accel_z_adc", "hip_counts", "contact_outer_raw"):
        assert noisy.frames[field].tobytes() == base.frames[field].tobytes(), field
    # Same draws, scaled by 10: the outer gyro's tick-to-tick noise grows 10 times (ADC rounding
    # of 1/sqrt(12) code on a noise of about 9 codes changes the ratio by < 0.1 %).
    ratio = np.diff(noisy.frames["gyro_outer_adc"]).std() / np.diff(base.frames["gyro_outer_adc"]).std()
    assert ratio == pytest.approx(10.0, rel=0.01)
    assert noisy.metadata.sensors.hardware.gyro_outer.noise_density_rad_s_rthz == pytest.approx(0.00712)


def test_derived_dataset_and_closed_loop_take_overrides():
    data = generate_dataset("rest-standby", seed=1, seconds=0.5, overrides={"robot.m_a": 3.0})
    assert data.metadata.robot.m_a == 3.0 and data.metadata.notes["parameter_overrides"] == {"robot.m_a": 3.0}
    loop = generate("balance-closed-loop", seed=1, seconds=1.0,
                    overrides={"sensors.hardware.hip_encoder.backlash_rad": 0.002})
    # The actuator's gearbox is the sensor's: one backlash (the loop would refuse two).
    config = loop.metadata.scenario_parameters["config"]
    assert config.actuator.backlash_rad == 0.002 == config.sensors.hardware.hip_encoder.backlash_rad


@pytest.mark.parametrize(("overrides", "message"), [
    ({"robot.mb": 1}, r"robot\.mb: robot \(RobotParameters\) has no field 'mb'; its fields: m_a, m_b"),
    ({"sensors.gyro_outer.noise_density_rad_s_rthz": 1},
     r"sensors\.gyro_outer\.noise_density_rad_s_rthz: sensors \(SensorSuiteParameters\) has no field "
     r"'gyro_outer'; its fields: nominal, hardware"),
    ({"sensors.hardware.gyro_outer.noise": 1}, r"sensors\.hardware\.gyro_outer \(GyroImperfections\) has no field 'noise'"),
    ({"robot.m_b": "abc"}, r"robot\.m_b: expected a number, got 'abc'"),
    ({"robot.m_b": "true"}, r"robot\.m_b: expected a number, got True"),
    ({"robot.m_b": "inf"}, r"robot\.m_b: expected a finite number"),
    ({"robot.m_b": -1}, r"robot\.m_b=-1: RobotParameters\.m_b must be a positive"),
    ({"sensors.nominal.gyro.adc.bits": 12.5}, r"sensors\.nominal\.gyro\.adc\.bits: expected an integer"),
    ({"sensors.hardware": 1}, r"sensors\.hardware is a HardwareImperfections; set one of its fields"),
    ({"robot.m_b.x": 1}, r"robot\.m_b\.x: m_b is a float, not a record"),
    ({"motor.gain": 1}, r"motor\.gain: unknown parameter record 'motor'; use one of robot, nominal_robot, sensors"),
    ({"robot": 1}, r"robot: name a field"),
])
def test_bad_overrides_are_one_line_naming_the_path(overrides, message):
    with pytest.raises(ParameterError, match=message):
        resolve(overrides)


def test_assignment_parsing():
    assert parse_assignments(["robot.m_b=2.6", " sensors.nominal.loop_rate_hz = 500 "]) == {
        "robot.m_b": "2.6", "sensors.nominal.loop_rate_hz": "500"}
    with pytest.raises(ParameterError, match="expected PATH=VALUE"):
        parse_assignments(["robot.m_b"])
    with pytest.raises(ParameterError, match="robot.m_b is given twice"):
        parse_assignments(["robot.m_b=1", "robot.m_b=2"])


def test_cli_set(capsys, tmp_path):
    out = tmp_path / "rest.mcap"
    argv = ["dataset", "generate", "rest", "--seed", "1", "--seconds", "0.5", "--out", str(out),
            "--set", "robot.m_b=2.6", "--set", f"{NOISE}=0.001", "--json"]
    assert main(argv) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["parameter_overrides"] == {"robot.m_b": 2.6, NOISE: 0.001}
    meta = read_dataset(out).metadata
    assert meta.robot.m_b == 2.6 and meta.sensors.hardware.gyro_outer.noise_density_rad_s_rthz == 0.001
    assert main(argv[:-5] + ["--set", "robot.mb=2", "--force"]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "robot.mb: robot (RobotParameters) has no field 'mb'" in err
