"""A short real training run raises the return; bad input gives clear errors."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from trainer.cli import main
from trainer.config import TaskConfigError, TASKS, get_task
from trainer.actor_critic import ActorCritic
from trainer.ppo import PPO, bfloat16_native
from trainer.storage import RolloutStorage
from trainer.runner import CheckpointError, Runner


needs_bf16 = pytest.mark.skipif(not bfloat16_native(), reason="this CPU has no native bfloat16 matrix multiply")


@pytest.mark.parametrize("precision", ["float32", pytest.param("bfloat16", marks=needs_bf16)])
def test_short_training_raises_mean_return(precision):
    """PPO (storage, GAE per critic, normalised advantage sum, estimator) on a small batch of a toy task:
    reach joint targets given in the observation, two reward streams like the env's."""
    torch.manual_seed(0)
    cfg = get_task("trot").ppo
    cfg = replace(cfg, steps_per_env=8, learning_epochs=4, num_minibatches=2, learning_rate=3e-3,
                  update_precision=precision)
    N, O, P, A = 64, 16, 11, 12
    ac = ActorCritic(O, P, A, ("barrier", "standard"), init_noise_std=0.5)
    ppo = PPO(ac, cfg)

    def rollout():
        st = RolloutStorage(cfg.steps_per_env, N, O, P, A, ("barrier", "standard"))
        total = 0.0
        for _ in range(cfg.steps_per_env):
            obs = torch.randn(N, O)
            priv = obs[:, :P] * 0.5
            with torch.no_grad():
                dist = ac.distribution(obs)
                a = dist.sample()
                v = ac.values(obs, priv)
            err = ((a - obs[:, :A]) ** 2).sum(-1)
            rew = {"standard": torch.exp(-0.2 * err), "barrier": -0.1 * err}
            total += float(rew["standard"].mean() + rew["barrier"].mean())
            st.add(obs, priv, a, dist.log_prob(a).sum(-1), dist.mean, dist.stddev, v, rew, torch.ones(N))
        st.compute_returns({k: torch.zeros(N) for k in st.critics}, cfg.gamma, cfg.lam)
        return st, total / cfg.steps_per_env

    returns = []
    for _ in range(30):
        st, r = rollout()
        ac.update_normalizers(st.obs.reshape(-1, O), st.priv.reshape(-1, P))
        ppo.update(st)
        returns.append(r)
    assert np.mean(returns[-5:]) > np.mean(returns[:5]) + 0.3, returns


@needs_bf16
def test_bfloat16_update_follows_float32():
    """The bfloat16 update's outputs are float32 and near float32's, and its gradient points the same
    way; under one precision the recomputed old policy gives a ratio of 1 (first epoch)."""
    torch.manual_seed(0)
    cfg = get_task("trot").ppo
    O, P, B = 132, 11, 2048
    ac = ActorCritic(O, P, 12, ("barrier", "standard"), init_noise_std=0.5)
    obs, priv = 3 * torch.randn(B, O), torch.randn(B, P)
    ac.update_normalizers(obs, priv)
    fast, exact = PPO(ac, cfg), PPO(ac, replace(cfg, update_precision="float32"))
    assert (fast.precision, exact.precision) == ("bfloat16", "float32")
    grads = {}
    for ppo in (fast, exact):
        ac.zero_grad()
        with ppo.autocast():
            dist, est = ac.act_and_estimate(obs)
            values = ac.values(obs, priv)
        assert dist.mean.dtype == est.dtype == values["barrier"].dtype == torch.float32
        loss = dist.mean.square().mean() + est.square().mean() + sum(v.square().mean() for v in values.values())
        loss.backward()
        grads[ppo.precision] = (dist.mean.detach(), torch.cat([p.grad.flatten() for p in ac.actor.parameters()]))
        with torch.no_grad(), ppo.autocast():
            again = ac.distribution(obs)
        assert torch.equal(again.mean, dist.mean.detach())
    (mu_b, g_b), (mu_f, g_f) = grads["bfloat16"], grads["float32"]
    assert float((mu_b - mu_f).abs().max()) < 0.02 * float(mu_f.abs().max())
    assert float(torch.nn.functional.cosine_similarity(g_b, g_f, dim=0)) > 0.99


def test_short_env_training_runs_and_logs():
    runner = Runner(get_task("trot", num_envs=16), seed=0, log=False)
    hist = runner.train(3, progress=False)
    for key in ("barrier/gait", "violation/gait", "loss/value_barrier", "loss/value_standard", "value/barrier",
                "tracking/vx_abs_err", "perf/env_steps_per_s", "loss/estimator"):
        assert np.isfinite(hist[-1][key]), key


@pytest.mark.parametrize("name", sorted(TASKS))
def test_every_task_starts_training(name):
    runner = Runner(get_task(name, num_envs=2), seed=0, log=False)
    hist = runner.train(1, progress=False)
    assert np.isfinite(hist[0]["loss/surrogate"])
    # the rewards respond to the state: env 1 made a fallen robot (trunk low, joints far from the
    # nominal pose, spinning, sliding) scores below env 0 as reset, on every critic's reward
    env = runner.env
    env.reset_all()
    env.command[:] = 0.0
    env.height_front[1] = env.height_hind[1] = 0.15
    env.q[1] = env.nominal + 1.0
    env.ang_vel[1] = (2.0, 2.0, 2.0)
    env.lin_vel[1] = (1.5, 1.5, 1.0)
    rewards, _, _ = env._rewards(env.gait.state(env.command))
    for critic, r in rewards.items():
        assert r[1] < r[0], (critic, r)


def test_unknown_task(capsys):
    with pytest.raises(TaskConfigError, match="unknown task 'walk'"):
        get_task("walk")
    assert main(["--task", "walk"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown task 'walk'" in err[0]


@pytest.mark.parametrize("overrides, match", [
    ({"num_envs": 0}, "num_envs"), ({"physics_dt": 0.003, "decimation": 2}, "control period"),
    ({"friction": (1.0, 0.5)}, "friction"), ({"terrain": "lava"}, "terrain"),
    ({"reading_age_ticks": (0, 2)}, "reading_age_ticks"), ({"reading_age_ticks": (0.5, 1)}, "reading_age_ticks"),
])
def test_bad_config_values(overrides, match):
    with pytest.raises(TaskConfigError, match=match):
        get_task("trot", **overrides)


def test_cli_bad_num_envs(capsys):
    assert main(["--task", "trot", "--num-envs", "0", "--iterations", "1"]) == 2
    assert "num_envs" in capsys.readouterr().err


def test_resume_from_other_task(tmp_path, capsys):
    r = Runner(get_task("trot", num_envs=2), seed=0, log=False)
    ck = r.save(tmp_path / "trot.pt")
    other = Runner(get_task("tripod", num_envs=2), seed=0, log=False)
    with pytest.raises(CheckpointError, match="checkpoint is for task 'trot', not 'tripod'"):
        other.resume(ck)
    assert main(["--task", "tripod", "--num-envs", "2", "--iterations", "1", "--resume", str(ck),
                 "--out", str(tmp_path / "run")]) == 2
    assert "not 'tripod'" in capsys.readouterr().err
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    assert main(["export", str(tmp_path / "junk.pt"), "-o", str(tmp_path / "p.pt")]) == 2


def _same_weights(a, b, prefixes=("actor.", "estimator.", "obs_norm.", "log_std")) -> bool:
    sa, sb = a.state_dict(), b.state_dict()
    return all(torch.equal(sa[k], sb[k]) for k in sa if k.startswith(prefixes))


def test_resume_restores_weights_optimiser_and_curriculum(tmp_path):
    r = Runner(get_task("gallop", num_envs=4), seed=0, log=False)
    r.train(1, progress=False)
    r.env.vx_max = 3.25  # as a curriculum that has risen
    ck = r.save(tmp_path / "model_1.pt")
    again = Runner(get_task("gallop", num_envs=4), seed=1, log=False)
    assert not _same_weights(r.ac, again.ac)
    again.resume(ck)
    assert _same_weights(r.ac, again.ac, prefixes=("",))  # every tensor, critics included
    assert again.iteration == 1 and again.total_steps == r.total_steps and again.env.vx_max == 3.25
    assert again.ppo.optimizer.state_dict()["state"].keys() == r.ppo.optimizer.state_dict()["state"].keys()


def test_warm_start_from_a_checkpoint_of_another_task(tmp_path):
    trot = Runner(get_task("trot", num_envs=4), seed=0, log=False)
    trot.train(1, progress=False)
    ck = trot.save(tmp_path / "trot.pt")
    gallop = Runner(get_task("gallop", num_envs=4), seed=1, log=False)
    said = gallop.init_from(ck)
    assert "'trot' iteration 1" in said
    assert _same_weights(trot.ac, gallop.ac, prefixes=("",))  # same critics: those too
    assert gallop.iteration == 0 and gallop.env.vx_max == get_task("gallop").env.commands.curriculum.start


def test_warm_start_from_the_shipped_trot_bundle_reproduces_its_actions():
    from hound_deploy.bundle import load

    runner = Runner(get_task("gallop", num_envs=2), seed=0, log=False)
    assert "critics fresh" in runner.init_from("policies/trot.pt")
    bundle = load("policies/trot.pt")
    obs = np.random.default_rng(0).normal(size=(8, runner.env.obs_size)).astype(np.float32)
    with torch.no_grad():
        ours = runner.ac.actor_mean(torch.from_numpy(obs)).clamp(-4, 4).numpy()
    theirs = np.stack([bundle.act(o[None])[0] for o in obs])
    np.testing.assert_allclose(ours, theirs, atol=1e-5)


def test_warm_start_refuses_another_contract(tmp_path, capsys):
    from hound_deploy.observation import DEFAULT_TERMS

    short = replace(get_task("trot", num_envs=2), observation_terms=DEFAULT_TERMS[:-1])
    ck = Runner(short, seed=0, log=False).save(tmp_path / "short.pt")
    with pytest.raises(CheckpointError, match="observation size"):
        Runner(get_task("gallop", num_envs=2), seed=0, log=False).init_from(ck)
    assert main(["--task", "gallop", "--num-envs", "2", "--iterations", "1", "--init-from", "README.md",
                 "--out", str(tmp_path / "run")]) == 2
    assert "README.md" in capsys.readouterr().err


def test_the_tripods_lifted_leg_is_a_task_parameter(capsys):
    assert get_task("tripod").gait.lifted_leg == "LF"  # the paper's experiment
    assert get_task("tripod", lifted_leg="RF").gait.lifted_leg == "RF"
    with pytest.raises(TaskConfigError, match="holds no leg up"):
        get_task("trot", lifted_leg="RF")
    with pytest.raises(ValueError, match="unknown leg 'XX'"):
        get_task("tripod", lifted_leg="XX")
    assert main(["--task", "trot", "--lifted-leg", "RF", "--iterations", "1"]) == 2
    assert "holds no leg up" in capsys.readouterr().err


def test_the_biped_frame_reads_an_upright_robot_walking_forward_as_forward():
    """Paper, biped setting: the body frame turned by the −90° pitch of the upright stance. An
    upright trunk moving at +1 m/s along the world x axis reads v_x = +1 and gravity (0, 0, −1) in
    it (in the plain body frame forward would read as v_z); the quadruped's frame is the body's."""
    from hound_deploy.training_contract import NOMINAL_ORIENTATION
    from trainer.env import HoundEnv

    env = HoundEnv(get_task("biped", num_envs=2), seed=0)
    env.qpos[:, 3:7] = NOMINAL_ORIENTATION["biped"]
    env.qvel[:, :6] = 0.0
    env.qvel[:, 0] = 1.0  # world +x
    env.qvel[:, 4] = 0.5  # world y: pitching up/down about the lateral axis
    env._update_state()
    np.testing.assert_allclose(env.lin_vel[0], [1.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(env.gravity[0], [0.0, 0.0, -1.0], atol=1e-9)
    assert abs(env.ang_vel[0, 1]) == pytest.approx(0.5)  # the lateral axis stays the lateral axis
    obs_gravity = env._observe(env.gait.state(env.command))  # the observation's gravity is this frame's too
    assert obs_gravity.shape == (2, env.obs_size)
    quad = HoundEnv(get_task("trot", num_envs=2), seed=0)
    assert quad.frame is None


def test_biped_episodes_start_upright_in_the_biped_posture():
    from hound_deploy import robot

    env = HoundEnv_of("biped")
    np.testing.assert_allclose(env.gravity, np.tile([0.0, 0.0, -1.0], (len(env.gravity), 1)), atol=0.2)  # init noise
    table = {b.name: b for b in get_task("biped").barrier_table}
    for name, h in (("body_height_front", env.height_front), ("body_height_hind", env.height_hind)):
        assert np.all((table[name].lower < h) & (h < table[name].upper)), (name, h)
    np.testing.assert_allclose(env.nominal, robot.BIPED_POSE)
    assert not env.bad_contact.any()  # on its hind feet only


def HoundEnv_of(task: str):
    from trainer.env import HoundEnv

    return HoundEnv(get_task(task, num_envs=4), seed=0)


def test_a_curriculum_bundle_records_the_speeds_it_reached(tmp_path):
    from hound_deploy.bundle import load
    from trainer.runner import export

    r = Runner(get_task("gallop", num_envs=2), seed=0, log=False)
    r.env.vx_max = 2.75
    m = load(export(r.save(tmp_path / "ck.pt"), tmp_path / "gallop.pt")).manifest
    assert m.training.command_ranges["vx"] == (0.0, 2.75)  # not the task's 5 m/s: deploy clamps to it


def test_an_episode_ends_where_the_deployed_supervisor_faults_a_joint_limit_approach():
    """Training ends an episode on the supervisor's joint-limit approach (``near_joint_limit``), so
    a policy learns to keep clear of what faults it on the robot (the biped's hips at their stop)."""
    from hound_deploy import robot
    from hound_deploy.supervisor import SupervisorConfig

    env = HoundEnv_of("biped")
    env.episode_step[:] = 5
    env.q[1, robot.JOINT_NAMES.index("LF_hip")] = robot.JOINT_UPPER[1] - SupervisorConfig().joint_limit_margin / 2
    _, terminated, _ = env._rewards(env.gait.state(env.command))
    assert terminated.tolist() == [False, True, False, False]


def test_training_runs_on_a_fidelity_files_figures(tmp_path, capsys):
    """``hound-train --fidelity FILE``: the env's model has the file's joint figures, the drivers'
    effective gains (randomised around them) and torque limits; the bundle says what it trained on."""
    from trainer.env import HoundEnv
    from trainer.runner import Runner, export
    from hound_deploy import bundle as bundle_mod
    from hound_deploy import robot

    (tmp_path / "f.toml").write_text("[kind.knee]\narmature = 0.2\nkp_scale = 0.5\n[joint.LF_hip]\ntorque_limit = 40\n")
    plain = HoundEnv(get_task("trot", num_envs=2), seed=0)
    from hound_deploy.userfiles import read_toml

    task = get_task("trot", num_envs=2, actuator_figures=read_toml(tmp_path / "f.toml"))
    env = HoundEnv(task, seed=0)
    dof, act, knee = robot.dof_indices(env.model), robot.actuator_indices(env.model), robot.KIND_MASKS["knee"]
    np.testing.assert_allclose(env.model.dof_armature[dof][knee], 0.2)
    np.testing.assert_allclose(env.model.dof_armature[dof][~knee], plain.model.dof_armature[dof][~knee])
    np.testing.assert_allclose(env.kp0[knee], 0.5 * plain.kp0[knee])
    np.testing.assert_allclose(env.kp0[~knee], plain.kp0[~knee])
    lf_hip = robot.JOINT_NAMES.index("LF_hip")
    assert env.model.actuator_forcerange[act[lf_hip], 1] == 40.0
    assert env.model.actuator_forcerange[act[0], 1] == plain.model.actuator_forcerange[act[0], 1]
    r = Runner(task, seed=0, out=tmp_path / "run", log=False)
    r.train(1, progress=False)
    m = bundle_mod.load(export(r.save(tmp_path / "ck.pt"), tmp_path / "p.pt")).manifest
    assert m.provenance["actuator_figures"] == {"kind": {"knee": {"armature": 0.2, "kp_scale": 0.5}},
                                                "joint": {"LF_hip": {"torque_limit": 40}}}
    (tmp_path / "bad.toml").write_text("[kind.knee]\nkp_scale = -1\n")
    assert main(["--task", "trot", "--fidelity", str(tmp_path / "bad.toml"), "--iterations", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.toml" in err[0] and "kp_scale" in err[0]


def test_the_steps_task_climbs_the_evaluations_course_with_a_height_curriculum():
    """'steps' terrain: each env its own three consecutive steps (``sim2sim.terrain.steps``, the
    Max-Height course), the rise drawn up to the curriculum's level; the terrain height the
    rewards see is the course's; a pool of crossings raises the level, which a resume restores."""
    from sim2sim.terrain import COURSE_PAST
    from trainer.env import STEP_COURSE, HoundEnv

    env = HoundEnv(get_task("steps", num_envs=8), seed=0)
    k = env.cfg.step_curriculum
    assert env.step_level == k.start and (env.step_rise <= k.start).all() and (env.step_rise > 0).any()
    i = int(np.argmax(env.step_rise))
    x0, rise = env.step_x0[i], env.step_rise[i]
    # the blocks in env i's model: tops at 1, 2, 3 rises, leading edges a tread apart
    gpos, gsize = env.batch.expand("geom_pos")[i, env.step_boxes], env.batch.expand("geom_size")[i, env.step_boxes]
    np.testing.assert_allclose(gpos[:, 2] + gsize[:, 2], rise * np.arange(1, 4), atol=1e-9)
    np.testing.assert_allclose(gpos[:, 0] - gsize[:, 0], x0 + STEP_COURSE.tread * np.arange(3), atol=1e-9)
    xs = np.array([[x0 - 0.1, x0 + 0.1, x0 + STEP_COURSE.tread + 0.1, x0 + 2 * STEP_COURSE.tread + 0.1]])
    h = env.terrain_height(np.stack([np.repeat(xs, 8, 0), np.zeros((8, 4))], -1))[i]
    np.testing.assert_allclose(h, rise * np.array([0, 1, 2, 3]), atol=1e-12)
    # the blocks' bounding volumes are those of where they are (set_const after the geometry): else
    # MuJoCo culls contacts with them by the volumes of where they were
    bounds = env.batch.expanded("bvh_aabb").copy()
    env.batch.set_const()
    np.testing.assert_array_equal(env.batch.expanded("bvh_aabb"), bounds)
    # crossed as the Max-Height scenario's success: every roll joint COURSE_PAST past the last edge
    ids = np.arange(8)
    env.step_rise[:] = env.step_level
    goal = env.step_x0 + 2 * STEP_COURSE.tread + COURSE_PAST

    env.xpos = env.xpos.copy()  # the batch's view is read-only: body positions set by hand

    def place(roll_x):  # the robot with its roll joints at roll_x, the trunk 0.35 m ahead of them
        env.xpos[:, env.roll_bodies, 0] = roll_x[:, None] + np.array([0.7, 0.7, 0.0, 0.0])
        env.base_pos[:, 0] = roll_x + 0.35
        env._commanded_x[:] = env.base_pos[:, 0]

    place(goal - 0.05)  # the trunk over the last edge, the hind roll joints short of the goal: failed
    env._commanded_x[:] = goal + 1.0  # (commanded far enough to be judged)
    for _ in range(k.pool // 8):
        env._judge_steps(ids, np.zeros(8, bool))
    assert env.step_level == k.start and env.step_success == 0.0
    place(goal + 0.05)  # crossings in the top band raise the level
    env._commanded_x[:4] = 0.5  # commanded too slowly to cross the course: not judged (judged, they would fail half)
    env.base_pos[:4, 0] = 0.35
    env.xpos[:4, env.roll_bodies, 0] = 0.0
    for _ in range(k.pool // 4):
        env._judge_steps(ids, np.zeros(8, bool))
    assert env.step_level == pytest.approx(k.start + k.step)
    again = HoundEnv(get_task("steps", num_envs=2), seed=1)
    again.load_curriculum_state(env.curriculum_state())
    assert again.step_level == env.step_level


def test_a_signal_stops_training_with_a_whole_checkpoint_and_one_line(tmp_path):
    """Ctrl-C (or SIGTERM) in ``hound-train``: the iteration in progress finishes, is saved, and the
    run says where it stands and how to go on, in one line, exit 130. No traceback."""
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "trainer.cli", "--task", "trot", "--num-envs", "16",
                             "--iterations", "100000", "--save-interval", "1", "--no-progress", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 240
        while not (out / "model_1.pt").exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.2)
        assert (out / "model_1.pt").exists(), proc.communicate(timeout=5)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and len([x for x in stderr.splitlines() if x.strip()]) == 1, stderr
    saved = torch.load(out / "model_latest.pt", map_location="cpu", weights_only=True)["iteration"]
    assert f"stopped by SIGINT at iteration {saved}; go on with --resume {out / 'model_latest.pt'}" in stderr, stderr
    assert f"trained {saved} iterations" in stdout


def test_a_second_signal_stops_at_once_with_its_exit_code(monkeypatch, capsys, tmp_path):
    """The first signal is a request (training finishes its iteration); a second raises at once,
    and ``hound-train`` says so in one line with that signal's exit code. Handlers are restored."""
    import os
    import signal

    from trainer import runner as runner_mod

    before = signal.getsignal(signal.SIGTERM)
    with runner_mod._stop_requests() as stop:
        os.kill(os.getpid(), signal.SIGTERM)
        assert stop == ["SIGTERM"]
        with pytest.raises(runner_mod.TrainingInterrupted) as e:
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(1000):  # the handler runs at the next bytecode
                pass
        assert e.value.signal == "SIGTERM"
    assert signal.getsignal(signal.SIGTERM) is before

    def interrupted(self, *a, **k):
        raise runner_mod.TrainingInterrupted("SIGTERM")

    monkeypatch.setattr(runner_mod.Runner, "train", interrupted)
    assert main(["--task", "trot", "--num-envs", "2", "--iterations", "1", "--out", str(tmp_path / "run")]) == 143
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "interrupted; the last saved checkpoint stands" in err


def test_an_episode_ends_at_the_supervisors_tilt_not_past_it():
    """Training ends an episode where the deployed supervisor faults (``SupervisorConfig.max_tilt``,
    50°): a robot rolled 55° is terminated, one rolled 40° is not."""
    import math

    from hound_deploy.supervisor import SupervisorConfig
    from trainer.env import HoundEnv

    env = HoundEnv(get_task("trot", num_envs=2), seed=0)
    assert env.cos_max_tilt == pytest.approx(math.cos(SupervisorConfig().max_tilt))
    env.episode_step[:] = 5
    for i, deg in enumerate((55.0, 40.0)):
        a = math.radians(deg) / 2
        env.qpos[i, 3:7] = [math.cos(a), math.sin(a), 0.0, 0.0]
        env.qpos[i, 2] += 0.1
    env.batch.forward()
    _, info = env.step(np.zeros((2, 12)))
    assert info.done.tolist() == [True, False] and not info.timeout.any()


def test_the_speed_curriculum_judges_a_segment_once_it_has_settled():
    """A segment that accelerates from a standstill for 1.5 s, then tracks, counts as tracked (its
    start is not judged, as the treadmill's ``SETTLE``); one that settles 0.5 m/s short does not."""
    from dataclasses import replace

    from trainer.env import HoundEnv

    task = get_task("gallop", num_envs=2)
    k = replace(task.env.commands.curriculum, pool=2, success=0.5)
    task = replace(task, env=replace(task.env, commands=replace(task.env.commands, curriculum=k)))
    env = HoundEnv(task, seed=0)
    env.vx_max = 3.0  # judged from the start, the 1.5 s ramp alone would be a 0.45 m/s mean error
    env.command[:, 0] = env.vx_max
    env._segment_error[:], env._segment_steps[:] = 0.0, 0
    segment = round(task.env.commands.resample_s / env.dt)
    for i in range(segment):
        v = min(1.0, i * env.dt / 1.5) * env.vx_max
        env._track_segments(np.array([v, v - 0.5 * (i * env.dt >= 1.5)]))
    level = env.vx_max
    env._judge_segments(np.array([0, 1]), np.zeros(2, dtype=bool))
    assert env.vx_success == 0.5 and env.vx_max == level + k.step
