"""The actuator params file: what it sets, over what, and each way it can be wrong."""

import numpy as np
import pytest

from hound_deploy import robot
from sim2sim.actuator_params import ActuatorParams, ActuatorParamsError, load_params
from sim2sim.physics import HoundPhysics
from hw.config import load_config


def _write(tmp_path, text):
    p = tmp_path / "params.toml"
    p.write_text(text)
    return p


def test_kinds_then_joints_over_the_robot_file(tmp_path):
    base = ActuatorParams.defaults()
    p = load_params(_write(tmp_path, "[kind.knee]\narmature = 0.09\nfriction = 0.8\n"
                                     "[joint.LF_knee]\nfriction = 1.2\n[drivers]\nreply_latency = 0.0015\n"))
    knee = np.array([j.endswith("_knee") for j in robot.JOINT_NAMES])
    lf = robot.JOINT_NAMES.index("LF_knee")
    assert np.allclose(p.armature[knee], 0.09) and np.allclose(p.armature[~knee], base.armature[~knee])
    assert p.friction[lf] == 1.2 and np.allclose(p.friction[knee & (np.arange(12) != lf)], 0.8)
    assert np.allclose(p.damping, base.damping) and p.reply_latency == 0.0015


def test_the_written_file_reads_back_the_same(tmp_path):
    p = ActuatorParams.defaults().replace(damping=np.linspace(0.1, 1.2, 12), reply_latency=0.002)
    back = load_params(_write(tmp_path, p.to_toml("a header\nof two lines")))
    assert all(np.allclose(getattr(back, f), getattr(p, f)) for f in ("armature", "damping", "friction"))
    assert back.reply_latency == p.reply_latency


def test_the_simulated_robot_plays_them():
    p = ActuatorParams.defaults().replace(friction=np.full(12, 0.7), damping=np.full(12, 0.4))
    ph = HoundPhysics(load_config(), fixed_base=True, drivers="mujoco", params=p)
    dof = robot.dof_indices(ph.model)
    assert np.allclose(ph.model.dof_frictionloss[dof], 0.7) and np.allclose(ph.model.dof_damping[dof], 0.4)
    assert np.allclose(ph.model.dof_armature[dof], ActuatorParams.defaults().armature)


@pytest.mark.parametrize("text, message", [
    ("[kind.tail]\narmature = 1\n", "not a joint kind"),
    ("[joint.LF_toe]\narmature = 1\n", "not a joint name"),
    ("[kind.knee]\nstiffness = 1\n", "unknown figure 'stiffness'"),
    ("[kind.knee]\nfriction = -1\n", "must be >= 0"),
    ("[kind.knee]\nfriction = nan\n", "must be a finite number"),
    ("[kind.knee]\nfriction = true\n", "must be a finite number"),
    ("[drivers]\nreply_latency = 5\n", "is over"),
    ("[motor]\nx = 1\n", "unknown tables"),
    ("kind = 3\n", "must hold tables"),
    ("[kind\n", "not valid TOML"),
])
def test_each_bad_file_is_one_clear_error(tmp_path, text, message):
    with pytest.raises(ActuatorParamsError, match=message) as e:
        load_params(_write(tmp_path, text))
    assert "params.toml" in str(e.value) and "\n" not in str(e.value)


def test_a_missing_file_or_a_folder(tmp_path):
    with pytest.raises(ActuatorParamsError, match="no such actuator params file"):
        load_params(tmp_path / "none.toml")
    with pytest.raises(ActuatorParamsError, match="a folder"):
        load_params(tmp_path)


def test_a_lockstep_fidelity_carries_them():
    """``hound-eval treadmill --fidelity FILE``: the faithful robot's physics has the file's figures."""
    import dataclasses

    from hound_deploy.clock import SimClock
    from sim2sim.episode import fidelity_name
    from sim2sim.lockstep import FAITHFUL, LockstepRobot

    p = ActuatorParams.defaults().replace(friction=np.full(12, 0.9))
    fid = dataclasses.replace(FAITHFUL, params=p)
    r = LockstepRobot(SimClock(), fidelity=fid)
    assert np.allclose(r.physics.model.dof_frictionloss[robot.dof_indices(r.physics.model)], 0.9)
    assert fidelity_name(fid) == "faithful"
