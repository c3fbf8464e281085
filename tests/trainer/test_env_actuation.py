"""The training env's servos are the drivers' motor-space PD through the coupled transmission."""

import mujoco
import numpy as np

from hound_deploy import robot
from hound_deploy.stand import DEFAULT_KD, DEFAULT_KP
from hw.config import load_config
from hw.protocol import RangeTable
from hw.transmission import Transmission
from trainer.env import build_model, motor_coupling


def _joint_torques(model, q, dq, target) -> np.ndarray:
    data = mujoco.MjData(model)
    data.qpos[robot.qpos_indices(model)] = q
    data.qvel[robot.dof_indices(model)] = dq
    data.ctrl[robot.actuator_indices(model)] = target @ motor_coupling().T
    mujoco.mj_forward(model, data)
    return data.qfrc_actuator[robot.dof_indices(model)].copy()


def test_servo_torques_equal_coupled_motor_pd():
    """τ = Mᵀ K_m M (q* − q) − Mᵀ D_m M q̇: the knee error also moves the hip (off-diagonal term)."""
    model = build_model()
    rng = np.random.default_rng(0)
    q = robot.NOMINAL_POSE + rng.uniform(-0.05, 0.05, 12)
    dq = rng.uniform(-1.0, 1.0, 12)
    target = robot.NOMINAL_POSE + rng.uniform(-0.05, 0.05, 12)
    tr = Transmission(load_config().transmission)
    c = motor_coupling()
    stiffness = c.T @ np.diag(tr.gains_to_motor(DEFAULT_KP)) @ c
    damping = c.T @ np.diag(tr.gains_to_motor(DEFAULT_KD)) @ c
    expected = stiffness @ (target - q) - damping @ dq
    np.testing.assert_allclose(_joint_torques(model, q, dq, target), expected, rtol=1e-9, atol=1e-9)
    knee_only = robot.NOMINAL_POSE.copy()
    knee_only[robot.JOINT_NAMES.index("RH_knee")] += 0.1
    tau = _joint_torques(model, robot.NOMINAL_POSE, np.zeros(12), knee_only)
    assert abs(tau[robot.JOINT_NAMES.index("RH_hip")]) > 1.0  # coupling: not joint-space PD


def test_servo_torque_clamped_to_driver_range():
    model = build_model()
    target = robot.NOMINAL_POSE + 2.0
    data = mujoco.MjData(model)
    data.qpos[robot.qpos_indices(model)] = robot.NOMINAL_POSE
    data.ctrl[robot.actuator_indices(model)] = target @ motor_coupling().T
    mujoco.mj_forward(model, data)
    t_max = RangeTable(load_config().ranges).t_max
    np.testing.assert_allclose(np.abs(data.actuator_force[robot.actuator_indices(model)]), t_max)
