"""Pinocchio kinematics (through the adapter) against MuJoCo at random configurations."""

import mujoco
import numpy as np

from hound_deploy import robot
from hound_deploy.kinematics import Kinematics


def _random_state(rng):
    q = rng.uniform(robot.JOINT_LOWER, robot.JOINT_UPPER)
    quat = rng.normal(size=4)
    quat /= np.linalg.norm(quat)
    return q, rng.uniform(-2, 2, 3), quat


def test_world_positions_and_jacobians_match_mujoco():
    m = robot.load_mujoco(scene=False)
    d = mujoco.MjData(m)
    kin = Kinematics()
    iq, iv = robot.qpos_indices(m), robot.dof_indices(m)
    sites = [m.site(s).id for s in robot.FOOT_SITES]
    rng = np.random.default_rng(0)
    jacp = np.zeros((3, m.nv))
    for _ in range(100):
        q, pos, quat = _random_state(rng)
        d.qpos[0:3], d.qpos[3:7], d.qpos[iq] = pos, quat, q
        mujoco.mj_forward(m, d)
        p_pin = kin.foot_positions_world(q, pos, quat)
        j_pin = kin.foot_jacobians_world(q, pos, quat)
        for leg, sid in enumerate(sites):
            np.testing.assert_allclose(p_pin[leg], d.site_xpos[sid], atol=1e-9)
            mujoco.mj_jacSite(m, d, jacp, None, sid)
            # MuJoCo's columns: base (0:6) then joints at their dof addresses: map by name.
            j_mj = np.concatenate([jacp[:, :6], jacp[:, iv]], axis=1)
            np.testing.assert_allclose(j_pin[leg], j_mj, atol=1e-9)


def test_body_frame_quantities_are_base_independent():
    m = robot.load_mujoco(scene=False)
    d = mujoco.MjData(m)
    kin = Kinematics()
    iq, iv = robot.qpos_indices(m), robot.dof_indices(m)
    sites = [m.site(s).id for s in robot.FOOT_SITES]
    rng = np.random.default_rng(1)
    jacp = np.zeros((3, m.nv))
    for _ in range(100):
        q, pos, quat = _random_state(rng)
        dq = rng.normal(size=12)
        d.qpos[0:3], d.qpos[3:7], d.qpos[iq] = pos, quat, q
        mujoco.mj_forward(m, d)
        rot = d.xmat[m.body(robot.TRUNK_BODY).id].reshape(3, 3)
        p, v, jac = kin.foot_kinematics_body(q, dq)
        for leg, sid in enumerate(sites):
            np.testing.assert_allclose(p[leg], rot.T @ (d.site_xpos[sid] - pos), atol=1e-9)
            mujoco.mj_jacSite(m, d, jacp, None, sid)
            np.testing.assert_allclose(jac[leg], rot.T @ jacp[:, iv], atol=1e-9)
            np.testing.assert_allclose(v[leg], rot.T @ jacp[:, iv] @ dq, atol=1e-9)
        np.testing.assert_allclose(kin.foot_positions_body(q), p, atol=1e-12)
        np.testing.assert_allclose(kin.foot_jacobians_body(q), jac, atol=1e-12)


def test_nominal_feet_under_the_hips():
    p = Kinematics().foot_positions_body(robot.NOMINAL_POSE)
    assert np.all(p[:, 2] < -0.5)  # well below the trunk
    assert np.all(np.sign(p[:, 0]) == [-1, -1, 1, 1]) and np.all(np.sign(p[:, 1]) == [-1, 1, -1, 1])
