"""Joint <-> motor transmission: exact round trips, power, coupling, and the config file."""

import numpy as np
import pytest

from hw.config import ConfigError, TransmissionConfig, load_config
from hw.transmission import Transmission


@pytest.fixture
def tr():
    return Transmission(load_config().transmission)


def test_round_trips_are_exact(tr):
    rng = np.random.default_rng(0)
    x = rng.normal(size=(100, 12))
    np.testing.assert_allclose(tr.to_joint_position(tr.to_motor_position(x)), x, atol=1e-12)
    np.testing.assert_allclose(tr.to_joint_velocity(tr.to_motor_velocity(x)), x, atol=1e-12)
    np.testing.assert_allclose(tr.to_joint_torque(tr.to_motor_torque(x)), x, atol=1e-12)
    k = rng.uniform(0, 400, 12)
    np.testing.assert_allclose(tr.gains_to_joint(tr.gains_to_motor(k)), k, atol=1e-12)


def test_power_is_conserved(tr):
    rng = np.random.default_rng(1)
    dq, tau = rng.normal(size=12), rng.normal(size=12)
    assert tau @ dq == pytest.approx(tr.to_motor_torque(tau) @ tr.to_motor_velocity(dq), rel=1e-12)


def test_knee_motor_turns_with_the_hip(tr):
    q = np.zeros(12)
    q[1] = 0.5  # RH_hip only
    m = tr.to_motor_position(q)
    assert m[1] == pytest.approx(0.5) and m[2] == pytest.approx(0.5)  # knee motor follows the hip
    q = np.zeros(12)
    q[2] = 0.4  # RH_knee only
    assert tr.to_motor_position(q)[2] == pytest.approx(1.5 * 0.4)  # G_K = 1.5 (assumed)
    assert tr.to_motor_position(np.eye(12)[3])[3] == -1  # LH roll is mirrored


def test_motor_space_pd_has_off_diagonal_joint_stiffness(tr):
    k = tr.joint_stiffness(tr.gains_to_motor(np.full(12, 100.0)))
    np.testing.assert_allclose(np.diag(k)[[0, 2]], [100.0, 100.0])
    assert k[1, 2] != 0 and k[1, 2] == pytest.approx(k[2, 1])  # hip-knee coupling term
    assert k[1, 1] > 100.0  # the hip also loads the knee motor


def test_offsets_and_signs():
    cfg = TransmissionConfig(sign=(-1,) + (1,) * 11, offset=(0.3,) + (0.0,) * 11)
    tr = Transmission(cfg)
    assert tr.to_motor_position(np.zeros(12))[0] == pytest.approx(0.3)
    assert tr.to_motor_position(np.eye(12)[0])[0] == pytest.approx(-0.7)


@pytest.mark.parametrize("text, message", [
    ("this is = not toml [", "not valid TOML"),
    ('interface = "socketcan"\n', "missing entry 'buses'"),
    ("bogus = 1\n", "unknown entries"),
])
def test_bad_config_files(tmp_path, text, message):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=message):
        load_config(p)


def _edit_default(tmp_path, old, new):
    from hw.config import DEFAULT_CONFIG_PATH

    text = DEFAULT_CONFIG_PATH.read_text()
    assert old in text
    p = tmp_path / "edited.toml"
    p.write_text(text.replace(old, new, 1))
    return p


@pytest.mark.parametrize("old, new, message", [
    ("motor_ids = [1, 2, 3]", "motor_ids = [1, 2, 4]", "motor ids repeat"),
    ('joints = ["RH_roll", "RH_hip", "RH_knee"]', 'joints = ["RH_roll", "RH_hip", "RH_knees"]', "each joint once"),
    ("coupling = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 1.0, 1.5]]",
     "coupling = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.0]]", "invertible"),
    ("RH_roll = 1", "RH_roll = 2", r"\+1 or -1"),
    ("p_min = -12.5", "p_min = 12.5", "p_min"),
    ('channel = "can0"\nbase_id', 'channel = "can9"\nbase_id', "imu channel"),
    ("p_min = -12.5", 'p_min = "low"', "motor_range.roll.p_min must be a finite number"),
    ("base_id = 0x700", "base_id = 0x7FF", "base_id \\+ 2 <= 0x7FF"),
    ("base_id = 0x700", "base_id = 11", "collide with motor or master ids"),
    ("base_id = 0x700", 'base_id = "0x700"', "imu.base_id must be an integer"),
    ("motor_ids = [1, 2, 3]", "motor_ids = [1.5, 2, 3]", "motor_ids must be an integer"),
    ("stale_after = 0.02", "stale_after = nan", "imu.stale_after must be a finite number"),
    ("stale_after = 0.02", "stale_after = -0.1", "imu.stale_after must be in"),
    ("reply_timeout = 0.002", "reply_timeout = 10.0", "reply_timeout must be in"),
    ("miss_budget = 3", "miss_budget = 2.5", "miss_budget must be an integer"),
    ("probe_every = 12", "probe_every = 3", "probe_every must be 0 .* or an integer > 4"),
    ("probe_every = 12", "probe_every = 1.5", "probe_every must be an integer"),
    ("[imu]", "[imu]\nrate = 5", "imu: unknown entries"),
])
def test_bad_config_entries(tmp_path, old, new, message):
    with pytest.raises(ConfigError, match=message):
        load_config(_edit_default(tmp_path, old, new))


def test_a_config_that_is_not_text(tmp_path):
    p = tmp_path / "bin.toml"
    p.write_bytes(b"interface = \xff\xfe\n")
    with pytest.raises(ConfigError, match="not a text"):
        load_config(p)


def test_missing_config_file(tmp_path):
    with pytest.raises(ConfigError, match="no such config file"):
        load_config(tmp_path / "nope.toml")
