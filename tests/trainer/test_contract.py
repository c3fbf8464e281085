"""Training env ↔ runtime contract: logged training observations replayed through the runtime's
observation builder and the exported bundle match term by term."""

import numpy as np
import pytest
import torch

from hound_deploy import bundle as bundle_mod
from hound_deploy.observation import ObservationBuilder, raw_inputs
from hound_deploy.rotations import nominal_frame
from trainer.config import get_task
from trainer.runner import Runner, export


@pytest.fixture(scope="module", params=["trot", "biped"])
def trained(tmp_path_factory, request):
    """A one-iteration run and its bundle: the quadruped's body frame and the biped's turned one."""
    tmp = tmp_path_factory.mktemp("contract")
    runner = Runner(get_task(request.param, num_envs=4), seed=3, out=tmp / "run", log=False)
    runner.train(1, progress=False)
    ck = runner.save(tmp / "ck.pt")
    path = export(ck, tmp / "policy.pt")
    return runner, bundle_mod.load(path)


def test_manifest_fields(trained):
    runner, b = trained
    m = b.manifest
    assert m.normalizer == "baked"
    assert m.gait == runner.task.gait and m.observation_terms == runner.task.observation_terms
    assert [o["name"] for o in m.estimator_outputs] == ["base_lin_vel", "foot_contact", "foot_clearance"]
    assert m.provenance["config_hash"] == runner.task.config_hash() and m.provenance["seed"] == 3
    assert "git_commit" in m.provenance
    assert m.action_scale == runner.task.env.action_scale
    # what training assumed travels in the bundle (schema 2)
    t, env = m.training, runner.task.env
    assert m.schema_version == 2 and not m.notes
    reached = (env.commands.vx[0], min(env.commands.vx[1], runner.env.vx_max))  # a curriculum's level
    assert t.command_ranges == {"vx": reached, "vy": env.commands.vy, "wz": env.commands.wz}
    lo, hi = env.latency_substeps
    assert t.action_latency_s == pytest.approx((lo * env.physics_dt, hi * env.physics_dt))
    age = env.reading_age_ticks  # the deploy loop's readings are one period old: training covers it
    assert t.joint_reading_age_s == pytest.approx((age[0] * m.control_period, age[1] * m.control_period))
    assert t.joint_reading_age_s[1] == pytest.approx(m.control_period)
    from hound_deploy.training_contract import NOMINAL_ORIENTATION

    mode = runner.task.mode
    from hound_deploy import robot

    np.testing.assert_allclose(m.default_pose, robot.NOMINAL_POSES[mode])  # the posture the policy acts around
    assert t.mode == mode and t.nominal_orientation == NOMINAL_ORIENTATION[mode] and t.actuation == "motor_pd"
    from hw.config import load_config

    tr = load_config().transmission
    assert t.coupling == tuple(tuple(float(x) for x in r) for r in tr.coupling) and t.sign == tuple(map(float, tr.sign))
    # the constraint bounds training kept, the gait's own lower bounds filled in
    table = {b.name: b for b in runner.task.barrier_table}
    assert [b.name for b in t.barriers] == list(table)
    for b in t.barriers:
        assert b.lower == tuple(np.atleast_1d(table[b.name].lower).astype(float))
        assert b.upper == tuple(np.atleast_1d(table[b.name].upper).astype(float))
    assert dict((b.name, b.lower) for b in t.barriers)["gait"] == (m.gait.gait_bound,)


def test_logged_observations_replay_term_by_term(trained):
    runner, b = trained
    env, ac = runner.env, runner.ac
    env.record = []
    obs = env.reset_all()
    for t in range(40):
        if t == 20:
            env.episode_step[0] = env.max_steps - 1  # force a reset of env 0 mid-log
        with torch.no_grad():
            act = ac.actor_mean(torch.from_numpy(obs.copy())).clamp(-4, 4).numpy()
        obs, _ = env.step(act)
    log, env.record = env.record, None
    assert any(r["reset"] for r in log[1:])
    builder = ObservationBuilder(b.manifest.observation_terms, 1)
    for rec in log:
        if rec["reset"]:
            builder.reset()
        frame = nominal_frame(b.manifest.training.nominal_orientation)  # what the deploy side reads
        replay = builder.build(raw_inputs(**rec["inputs"], frame=frame)).copy()
        got, want = builder.split(replay), builder.split(rec["obs"])
        for name in want:
            np.testing.assert_allclose(got[name], want[name], atol=1e-5, err_msg=name)
        with torch.no_grad():
            train_action = ac.actor_mean(torch.from_numpy(rec["obs"])).clamp(-4, 4).numpy()
        np.testing.assert_allclose(b.act(replay), train_action, atol=1e-5)


def test_deploy_side_terms_equal_the_trainers_for_the_same_states(trained):
    """For the MuJoCo states training visits, the deploy side's own computations give the same
    observation inputs: the feet from Pinocchio (the robot's kinematics), gravity from the IMU's
    quaternion, and the previous target as the supervisor shapes it (``shape_targets``)."""
    from hound_deploy.kinematics import Kinematics
    from hound_deploy.rotations import gravity_in_body
    from hound_deploy.supervisor import SupervisorConfig, shape_targets, target_limits

    runner, _ = trained
    env, ac = runner.env, runner.ac
    kin = Kinematics()
    lo, hi = target_limits(SupervisorConfig())
    obs = env.reset_all()
    for t in range(30):
        with torch.no_grad():
            act = ac.actor_mean(torch.from_numpy(obs.copy())).clamp(-4, 4).numpy()
        last = env.target.copy()
        obs, _ = env.step(act)
        for i in range(env.num_envs):
            if env.episode_step[i] == 0:
                continue  # just reset: the step's target belongs to the ended episode
            np.testing.assert_allclose(kin.foot_positions_body(env.q[i]), env.feet_body[i], atol=1e-5)
            np.testing.assert_allclose(gravity_in_body(env.quat[i]), -env.rot[i, 2], atol=1e-9)
            raw = env.nominal + env.cfg.action_scale * np.clip(act[i], -env.cfg.action_clip, env.cfg.action_clip)
            shaped = shape_targets(raw[None], last[i][None], lo, hi, SupervisorConfig().max_target_rate * env.dt)[0][0]
            np.testing.assert_allclose(env.target[i], shaped, atol=1e-12)


@pytest.mark.parametrize("age", [0, 1])
def test_the_policy_reads_joints_as_old_as_its_reading_age(age):
    """``env.reading_age_ticks``: an env whose readings are one period old observes the previous
    tick's q and dq (the deploy loop reads the replies to the previous command), the IMU's now."""
    import dataclasses

    from trainer.env import HoundEnv

    task = get_task("trot", num_envs=3)
    task = dataclasses.replace(task, env=dataclasses.replace(task.env, reading_age_ticks=(age, age), obs_noise=0.0))
    env = HoundEnv(task, seed=1)
    env.record = []
    q0, dq0, quat0 = env.q[0].copy(), env.dq[0].copy(), env.quat[0].copy()
    env.step(np.random.default_rng(0).normal(0, 1, (3, 12)))
    seen = env.record[-1]["inputs"]
    assert not np.allclose(env.q[0], q0)  # the joints moved in the tick
    np.testing.assert_allclose(seen["q"][0], q0 if age else env.q[0], atol=1e-12)
    np.testing.assert_allclose(seen["dq"][0], dq0 if age else env.dq[0], atol=1e-12)
    np.testing.assert_allclose(seen["quat_wxyz"][0], env.quat[0], atol=1e-12)  # the IMU's reading is fresh
    assert not np.allclose(env.quat[0], quat0)
