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


def test_previous_target_means_what_the_robot_was_sent():
    """Training's q_target_prev is the supervisor's shaped target (rate limit, then joint-limit
    clamp), not the raw nominal + scale·a: the same action sequence gives the same targets."""
    from hound_deploy.supervisor import Mode, SafetySupervisor
    from trainer.config import get_task
    from trainer.env import HoundEnv

    task = get_task("trot", num_envs=1)
    env = HoundEnv(task, seed=0, num_envs=1)
    sup = SafetySupervisor(DEFAULT_KP, DEFAULT_KD, env.nominal)
    sup.mode = Mode.POLICY
    sup._last_target = env.target[0].copy()  # both start from the reset pose
    rng = np.random.default_rng(1)
    limited = 0
    for k in range(6):
        a = rng.uniform(-4.0, 4.0, (1, 12))  # large: 0.25 * 4 = 1 rad against a 0.2 rad step
        env.step(a)
        raw = env.nominal + task.env.action_scale * np.clip(a[0], -task.env.action_clip, task.env.action_clip)
        cmd = sup.command(k, 0.0, None, a[0], raw, env.dt)  # the state is read only when damping
        np.testing.assert_allclose(env.target[0], cmd.q, atol=1e-12)
        limited += not np.allclose(env.target[0], raw)
    assert limited == 6 and sup.rate_limited == 6  # the old raw target would have differed every tick


def test_servo_torques_equal_the_simulated_drivers():
    """For the same state and joint command, the trainer's tendon servos give the joint torques
    that ``HoundPhysics.step`` (the drivers' motor-space law, signs and offsets included) does."""
    from hound_deploy.interface import JointCommand
    from sim2sim.physics import HoundPhysics

    rng = np.random.default_rng(2)
    q = robot.NOMINAL_POSE + rng.uniform(-0.05, 0.05, 12)
    dq = rng.uniform(-1.0, 1.0, 12)
    target = robot.NOMINAL_POSE + rng.uniform(-0.05, 0.05, 12)
    ph = HoundPhysics(load_config(), fixed_base=True)
    ph.data.qpos[robot.qpos_indices(ph.model)] = q
    ph.data.qvel[robot.dof_indices(ph.model)] = dq
    ph._update_motor_state()
    cmd = JointCommand(q=target, kp=DEFAULT_KP, kd=DEFAULT_KD)
    ph.enabled[:] = True
    ph.set_setpoints(slice(None), np.stack(ph.transmission.command_to_motor(cmd.q, cmd.dq, cmd.kp, cmd.kd, cmd.tau),
                                           axis=1))
    ph.step()
    drivers = ph.data.ctrl[robot.actuator_indices(ph.model)]
    np.testing.assert_allclose(_joint_torques(build_model(), q, dq, target), drivers, rtol=1e-9, atol=1e-9)
