"""The estimator config: defaults from the MIT Cheetah, TOML round trip, named errors."""

import pytest

from hound_deploy.estimation import EstimatorConfig, EstimatorConfigError
from hound_deploy.robot import FOOT_RADIUS


def test_defaults_are_the_cheetah_values():
    k = EstimatorConfig().kalman
    assert (k.process_position, k.process_velocity, k.process_foot) == (0.02, 0.02, 0.002)
    assert (k.sensor_position, k.sensor_velocity, k.sensor_foot_height) == (0.001, 0.1, 0.001)
    assert k.untrusted_scale == 100.0 and k.trust_ramp == 0.2
    assert k.process_accel_bias > 0 and k.initial_accel_bias_var > 0  # the bias state (not in the Cheetah)
    c = EstimatorConfig().contact
    assert (c.force_on, c.force_off) == (60.0, 20.0)  # REFERENCE §5's ~90 N lowered (measured: ContactConfig)
    assert EstimatorConfig().foot_radius == FOOT_RADIUS


def test_toml_round_trip(tmp_path):
    cfg = EstimatorConfig().replace(kalman={"sensor_velocity": 0.05, "inflate_position_noise": True},
                                    contact={"force_on": 100.0})
    path = tmp_path / "est.toml"
    path.write_text(cfg.to_toml())
    assert EstimatorConfig.from_toml(path) == cfg


def test_accel_bias_noise_from_toml(tmp_path):
    path = tmp_path / "est.toml"
    path.write_text("[kalman]\nprocess_accel_bias = 0.001\ninitial_accel_bias_var = 0.05\n")
    k = EstimatorConfig.from_toml(path).kalman
    assert (k.process_accel_bias, k.initial_accel_bias_var) == (0.001, 0.05)
    assert "process_accel_bias = " in EstimatorConfig().to_toml()


def test_partial_toml_and_estimator_table(tmp_path):
    path = tmp_path / "robot.toml"
    path.write_text("[estimator.kalman]\nsensor_velocity = 0.2\n[estimator.contact]\nforce_off = 10\n")
    cfg = EstimatorConfig.from_toml(path)
    assert cfg.kalman.sensor_velocity == 0.2 and cfg.contact.force_off == 10.0
    assert cfg.kalman.process_velocity == 0.02  # untouched entries keep their defaults


@pytest.mark.parametrize("text, match", [
    ("[kalman]\nsensor_velocty = 0.1\n", "sensor_velocty"),
    ("[kalmann]\n", "kalmann"),
    ("[kalman]\nsensor_velocity = -1.0\n", "sensor_velocity"),
    ("[kalman]\nsensor_velocity = 'a'\n", "sensor_velocity"),
    ("[kalman]\nprocess_accel_bias = -1e-4\n", "process_accel_bias"),
    ("[kalman]\ninitial_accel_bias_var = 0\n", "initial_accel_bias_var"),
    ("[contact]\nforce_on = 10.0\nforce_off = 20.0\n", "force_off"),
    ("[kalman]\ninflate_position_noise = 1\n", "inflate_position_noise"),
    ("[kalman\n", "not valid TOML"),
])
def test_bad_entries_are_named(tmp_path, text, match):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(EstimatorConfigError, match=match):
        EstimatorConfig.from_toml(path)
