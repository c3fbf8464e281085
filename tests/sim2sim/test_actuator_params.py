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
    limit = np.full(12, np.inf)
    limit[4] = 55.0  # one motor limited below the CAN range, the others not
    p = ActuatorParams.defaults().replace(damping=np.linspace(0.1, 1.2, 12), reply_latency=0.002,
                                          kp_scale=np.linspace(0.8, 1.1, 12), kd_scale=np.full(12, 1.3), torque_limit=limit)
    back = load_params(_write(tmp_path, p.to_toml("a header\nof two lines")))
    assert all(np.allclose(getattr(back, f), getattr(p, f))
               for f in ("armature", "damping", "friction", "kp_scale", "kd_scale", "torque_limit"))
    assert back.reply_latency == p.reply_latency


def test_the_simulated_robot_plays_them():
    p = ActuatorParams.defaults().replace(friction=np.full(12, 0.7), damping=np.full(12, 0.4))
    ph = HoundPhysics(load_config(), fixed_base=True, drivers="mujoco", params=p)
    dof = robot.dof_indices(ph.model)
    assert np.allclose(ph.model.dof_frictionloss[dof], 0.7) and np.allclose(ph.model.dof_damping[dof], 0.4)
    assert np.allclose(ph.model.dof_armature[dof], ActuatorParams.defaults().armature)


@pytest.mark.parametrize("drivers", ["mujoco", "python"])
def test_the_drivers_run_their_effective_gains_and_torque_limit(drivers):
    """Both driver implementations exert s_kp·kp (p* − θ) + s_kd·kd (v* − ω) + t_ff, clamped to the
    motor's torque limit; a reply carries that law at the reply's own state."""
    limit = np.full(12, np.inf)
    limit[2] = 5.0
    p = ActuatorParams.defaults().replace(kp_scale=np.full(12, 0.5), kd_scale=np.full(12, 2.0), torque_limit=limit)
    ph = HoundPhysics(load_config(), fixed_base=True, drivers=drivers, params=p)
    ph.enabled[:] = True
    sp = np.zeros((12, 5))
    sp[:, 0], sp[:, 2], sp[:, 3] = ph.motor_pos + 0.05, 100.0, 2.0  # 0.05 rad off: kp term 0.5·100·0.05 = 2.5
    ph.setpoint[:] = sp
    ph.last_command[:] = ph.sim_time
    expected = np.clip(0.5 * 100.0 * 0.05 + 2.0 * 2.0 * (0.0 - ph.motor_vel), -limit, limit)
    assert ph.sampled_torque(0) == pytest.approx(expected[0], abs=1e-9)
    assert ph.sampled_torque(2) == pytest.approx(min(expected[2], 5.0), abs=1e-9)
    ph.step() if drivers == "python" else ph.run(sp[None])
    assert ph.motor_tau[0] == pytest.approx(2.5, abs=1e-6) and ph.motor_tau[2] == pytest.approx(2.5, abs=1e-6)
    sp[:, 0] = ph.motor_pos + 1.0  # 50 N·m asked: motor 2 gives its 5
    ph.setpoint[:] = sp
    ph.step() if drivers == "python" else ph.run(sp[None])
    assert ph.motor_tau[2] == pytest.approx(5.0, abs=1e-9) and ph.motor_tau[0] > 40.0


def test_a_replys_one_motor_torque_is_the_drivers_law_of_all_twelve():
    """``sampled_torque`` (one motor in floats: a driver thread's reply, under the physics lock) is
    ``_driver_torque``'s 12-motor law, motor by motor, over random commands, gains and states of a
    robot whose drivers differ (scaled gains, a torque limit)."""
    limit = np.full(12, np.inf)
    limit[8] = 90.0
    p = ActuatorParams.defaults().replace(kp_scale=np.tile([1.0, 0.8, 1.0], 4), kd_scale=np.tile([1.0, 1.0, 1.3], 4),
                                          torque_limit=limit)
    ph = HoundPhysics(load_config(), fixed_base=True, params=p)
    ph.enabled[:] = True
    rng = np.random.default_rng(0)
    for _ in range(50):
        ph.setpoint[:] = np.column_stack([rng.normal(0, 0.5, 12), rng.normal(0, 2, 12), rng.uniform(0, 500, 12),
                                          rng.uniform(0, 10, 12), rng.normal(0, 20, 12)])
        ph.last_command[:] = ph.sim_time
        ph.step()
        law = ph._driver_torque(*ph.setpoint.T, ph.motor_pos, ph.motor_vel)
        assert [ph.sampled_torque(i) for i in range(12)] == pytest.approx(law.tolist(), rel=1e-12, abs=1e-12)


@pytest.mark.parametrize("text, message", [
    ("[kind.tail]\narmature = 1\n", "not a joint kind"),
    ("[joint.LF_toe]\narmature = 1\n", "not a joint name"),
    ("[kind.knee]\nstiffness = 1\n", "unknown figure 'stiffness'"),
    ("[kind.knee]\nfriction = -1\n", "must be >= 0"),
    ("[kind.knee]\nfriction = nan\n", "must be a finite number"),
    ("[kind.knee]\nfriction = true\n", "must be a finite number"),
    ("[drivers]\nreply_latency = 5\n", "is over"),
    ("[kind.knee]\nkp_scale = 0\n", "must be > 0"),
    ("[kind.knee]\nkd_scale = 40\n", "not this config's drivers"),
    ("[joint.LF_knee]\ntorque_limit = 0\n", "must be > 0"),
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


def test_the_simulated_robot_takes_a_fidelity_file_by_either_name(tmp_path, capsys):
    """``hound-sim-robot --params FILE`` or ``--fidelity FILE`` (the name the evaluations use): a
    bad file is one line and exit 2 before any bus is opened."""
    from sim2sim.cli import sim_robot_main

    for flag in ("--params", "--fidelity"):
        assert sim_robot_main(["--can", "vcan9", "--interface", "virtual", flag, str(tmp_path / "none.toml")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "no such actuator params file" in err[0]
