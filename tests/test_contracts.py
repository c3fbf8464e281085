"""One definition per contract, used by every layer: foot contact and the enforced gait windows."""

import mujoco
import numpy as np

from hound_deploy import robot
from hound_deploy.gait import PRESETS, GaitClock, effective_cycle, enforced_phases
from hw.config import load_config


def test_simulator_truth_and_trainer_target_use_one_contact_definition():
    """For the same states, ``HoundPhysics.foot_contacts`` (the evaluations' truth) equals the
    trainer's privileged target (``robot.in_contact`` on ``cfrc_ext``), a lifted foot included."""
    from sim2sim.physics import HoundPhysics
    from trainer.env import build_model

    ph = HoundPhysics(load_config())
    train = build_model()
    d = mujoco.MjData(train)
    feet = np.array([train.body(b).id for b in robot.FOOT_BODIES])
    seen = set()
    for k in range(400):  # unpowered, the robot sinks onto its feet; then RF's knee is bent up
        if k == 200:
            ph.data.qpos[robot.qpos_indices(ph.model)[robot.JOINT_NAMES.index("RF_knee")]] -= 0.6
            mujoco.mj_forward(ph.model, ph.data)
        ph.step()
        d.qpos[:] = 0.0
        d.qpos[:7] = ph.data.qpos[:7]
        d.qpos[robot.qpos_indices(train)] = ph.data.qpos[robot.qpos_indices(ph.model)]
        d.qvel[:6] = ph.data.qvel[:6]
        d.qvel[robot.dof_indices(train)] = ph.data.qvel[robot.dof_indices(ph.model)]
        mujoco.mj_forward(train, d)
        mujoco.mj_rnePostConstraint(train, d)
        mujoco.mj_forward(ph.model, ph.data)  # both evaluated at this state (mj_step's forces are the step's start)
        truth = ph.foot_contacts()
        np.testing.assert_array_equal(truth, robot.in_contact(d.cfrc_ext[feet]), err_msg=f"step {k}")
        seen.add(tuple(truth))
    assert len(seen) > 1  # both contact and no contact were compared


def test_enforced_windows_match_the_barriers_clock():
    """The dashboard's and the evaluation's stance window is where the clock's barrier enforces
    stance: f = g for a foot in contact, so g ≥ −d there is exactly f ≥ d."""
    clock = GaitClock(PRESETS["trot"], 64)
    clock.phase[:] = np.linspace(0, 1, 64, endpoint=False)
    state = clock.state(np.tile([1.0, 0.0, 0.0], (64, 1)))
    stance, swing = enforced_phases(effective_cycle(state.g, state.stand), PRESETS["trot"].gait_bound)
    f_contact, _ = clock.constraints(state, np.ones((64, 4), bool), np.zeros((64, 4)))
    f_air, l_air = clock.constraints(state, np.zeros((64, 4), bool), np.full((64, 4), 0.5))
    d = PRESETS["trot"].gait_bound
    np.testing.assert_array_equal(stance, f_air <= d)  # a foot in the air where stance is enforced: f ≤ d
    np.testing.assert_array_equal(swing, l_air != 0.0)  # the clearance applies exactly in enforced swing
    assert stance.any() and swing.any() and not (stance & swing).any()
    assert (f_contact[stance] >= -d).all()
    standing = clock.state(np.zeros((64, 3)))
    assert enforced_phases(effective_cycle(standing.g, standing.stand), d)[0].all()  # stand mode: all stance
