"""The robot file: names, mass, and standing under joint PD (real MuJoCo and Pinocchio)."""

import mujoco
import numpy as np
import pytest

from hound_deploy import robot
from hound_deploy.stand import DEFAULT_KD, DEFAULT_KP


def test_names_and_order():
    assert robot.JOINT_NAMES[:3] == ("RH_roll", "RH_hip", "RH_knee")
    assert robot.LEG_NAMES == ("RH", "LH", "RF", "LF")
    m = robot.load_mujoco()
    assert [m.actuator(i).name for i in range(m.nu)] == list(robot.JOINT_NAMES)
    pm = robot.load_pinocchio()
    assert [pm.names[i] for i in range(2, pm.njoints)] == list(robot.JOINT_NAMES)
    assert pm.nq == 19 and pm.nv == 18


def test_mass_is_45kg_in_both_libraries():
    assert robot.TOTAL_MASS == pytest.approx(45.0, abs=1.0)
    import pinocchio as pin

    pm = robot.load_pinocchio()
    assert pin.computeTotalMass(pm) == pytest.approx(robot.TOTAL_MASS, abs=1e-9)


def test_limits_and_nominal_pose():
    assert np.all(robot.JOINT_LOWER < robot.NOMINAL_POSE) and np.all(robot.NOMINAL_POSE < robot.JOINT_UPPER)
    knee = robot.JOINT_LOWER[2::3]
    assert np.allclose(knee, -np.radians(160)) and np.allclose(robot.JOINT_UPPER[2::3], 0.0)
    assert np.allclose(robot.JOINT_UPPER[0::3], np.radians(85))
    with pytest.raises(ValueError):
        robot.NOMINAL_POSE[0] = 1.0  # read-only contract


def test_imu_sensors_present():
    m = robot.load_mujoco()
    names = {m.sensor(i).name: m.sensor_type[i] for i in range(m.nsensor)}
    assert names["imu_quat"] == mujoco.mjtSensor.mjSENS_FRAMEQUAT
    assert names["imu_gyro"] == mujoco.mjtSensor.mjSENS_GYRO
    assert names["imu_acc"] == mujoco.mjtSensor.mjSENS_ACCELEROMETER


def test_stands_10s_under_joint_pd():
    """Joint PD at the nominal pose, 1 kHz: roll-joint heights stay in Table I's [0.52, 0.66] m."""
    m = robot.load_mujoco()
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("nominal").id)
    iq, iv, ia = robot.qpos_indices(m), robot.dof_indices(m), robot.actuator_indices(m)
    roll = [m.body(b).id for b in robot.ROLL_BODIES]
    heights = []
    for k in range(int(10.0 / m.opt.timestep)):
        d.ctrl[ia] = DEFAULT_KP * (robot.NOMINAL_POSE - d.qpos[iq]) - DEFAULT_KD * d.qvel[iv]
        mujoco.mj_step(m, d)
        if k >= 1000:  # after the 1 s drop from the key pose onto the floor
            heights.append(d.xpos[roll, 2].copy())
    heights = np.array(heights)
    assert heights.min() >= 0.52 and heights.max() <= 0.66, (heights.min(), heights.max())
    up = d.xquat[m.body(robot.TRUNK_BODY).id]
    assert abs(up[0]) > 0.99  # still upright


def test_roll_bodies_are_the_roll_joints():
    m = robot.load_mujoco()
    for leg, body in zip(robot.LEG_NAMES, robot.ROLL_BODIES):
        assert m.jnt_bodyid[m.joint(f"{leg}_roll").id] == m.body(body).id


def test_figures_read_without_mujoco_equal_mujocos():
    """The stdlib reading of the robot file (what the robot's computer uses) equals MuJoCo's."""
    import mujoco

    m = robot.load_mujoco(scene=False)
    jid = [m.joint(n).id for n in robot.JOINT_NAMES]
    key = m.key("nominal")
    np.testing.assert_array_equal(robot.NOMINAL_POSE, key.qpos[robot.qpos_indices(m)])
    np.testing.assert_array_equal(robot.NOMINAL_QPOS, key.qpos)
    np.testing.assert_array_equal(robot.JOINT_LOWER, m.jnt_range[jid, 0])
    np.testing.assert_array_equal(robot.JOINT_UPPER, m.jnt_range[jid, 1])
    np.testing.assert_array_equal(robot.EFFORT_LIMIT, m.actuator_ctrlrange[robot.actuator_indices(m), 1])
    assert robot.TOTAL_MASS == pytest.approx(float(np.sum(m.body_mass)), abs=1e-9)
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, robot.FOOT_BODIES[0]) >= 0


NO_MUJOCO = """
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in ('mujoco', 'sim2sim', 'trainer', 'dashboards', 'viser'):
            raise ImportError(f'blocked: {name}')
sys.meta_path.insert(0, Block())
"""


def test_core_and_hw_import_without_mujoco_or_the_layers_above():
    """The robot's computer runs ``hound-deploy --hw can0`` with the core and hw alone."""
    import subprocess
    import sys

    code = NO_MUJOCO + """
import hound_deploy, hw
from hw.config import load_config
from hw.can_robot import CanRobot
from hw.contract import mismatches
from hound_deploy import bundle, cli, controller, supervisor, observation, gait, estimation
from hound_deploy.estimation import default_estimator
load_config()
print('ok', hound_deploy.robot.NOMINAL_POSE[1])
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.startswith("ok 0.65"), r.stderr


def test_deploy_on_a_can_channel_imports_no_simulator():
    """``hound-deploy --hw CHANNEL`` gets as far as opening the bus with sim2sim, the trainer,
    the dashboards and MuJoCo unimportable (here the channel does not exist: exit 2, one line)."""
    import subprocess
    import sys

    code = NO_MUJOCO + """
from hound_deploy.cli import deploy_main
rc = deploy_main(['--hw', 'nonexistent-can0', '--no-dashboard', '--duration', '1'])
loaded = sorted(m for m in sys.modules if m.split('.')[0] in ('mujoco', 'sim2sim', 'trainer', 'dashboards'))
print(rc, loaded)
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.stdout.strip() == "2 []", r.stdout + r.stderr
    assert "cannot open CAN channel 'nonexistent-can0'" in r.stderr and "blocked" not in r.stderr


def test_the_live_dashboards_loop_half_imports_no_viewer():
    """The loop's half of the live dashboard (the bridge) loads neither viser nor MuJoCo: those are
    the dashboard process's (``dashboards.live_view``)."""
    import subprocess
    import sys

    code = """
import sys
from hound_deploy.backends import dashboard_starter
start = dashboard_starter()
print(start.__module__, sorted(m for m in sys.modules if m.split('.')[0] in ('mujoco', 'viser', 'sim2sim')))
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.stdout.strip() == "dashboards.live []", r.stdout + r.stderr
