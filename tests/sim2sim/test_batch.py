"""The batched robots and loop against their references, the lockstep robot and the deploy Controller."""

import dataclasses

import numpy as np
import pytest

from hound_deploy import robot
from hound_deploy.clock import SimClock
from hound_deploy.errors import HoundInputError
from hound_deploy.interface import JointCommand
from hound_deploy.stand import DEFAULT_KD, DEFAULT_KP
from hw.config import load_config
from hw.protocol import RangeTable
from sim2sim.batch_robot import RobotBatch
from sim2sim.lockstep import FAITHFUL, IDEAL, LockstepRobot
from sim2sim.models import ImuNoise, MotorRegion, Quantiser, ReplyFaults
from sim2sim.sweep import Runner
from sim2sim.terrain import Scene, parse_terrain
from sim2sim.track import Condition, TrackConfig, battery, run_batch, run_episode

DETERMINISTIC_FAITHFUL = dataclasses.replace(FAITHFUL, obs_jitter=0, action_jitter=0, drop=0.0, imu_noise=None,
                                             encoder_noise=0.0, motor_region=MotorRegion(tau_peak=(40.0, 40.0, 60.0)))
"""Every model of the faithful robot that draws nothing, with motors weak enough that the region bounds them."""


@pytest.mark.parametrize("fidelity", [IDEAL, DETERMINISTIC_FAITHFUL], ids=["ideal", "faithful-deterministic"])
def test_batched_robots_read_what_the_lockstep_robot_reads(fidelity):
    rng = np.random.default_rng(0)
    targets = [robot.NOMINAL_POSE + rng.normal(0, 0.3, 12) for _ in range(40)]
    gains = np.full(12, DEFAULT_KP, float), np.full(12, DEFAULT_KD, float)
    single = LockstepRobot(SimClock(), fidelity=fidelity)
    single.start()
    n = 3
    batch = RobotBatch(n, 0.01, fidelity)
    for q in targets:
        a, b = single.read(), batch.read()
        for name in ("q", "dq", "tau", "gyro", "accel"):
            np.testing.assert_allclose(getattr(b, name), np.tile(getattr(a, name), (n, 1)), rtol=0, atol=1e-9, err_msg=name)
        np.testing.assert_allclose(b.quat_wxyz[1], a.quat_wxyz, atol=1e-12)
        single.write(JointCommand(q=q, kp=gains[0], kd=gains[1]))
        tile = lambda x: np.tile(x, (n, 1))
        batch.write(tile(q), np.zeros((n, 12)), tile(gains[0]), tile(gains[1]), np.zeros((n, 12)))
    np.testing.assert_allclose(batch.qpos[2], single.physics.data.qpos, atol=1e-9)
    np.testing.assert_allclose(batch.velocity_body()[0], single.truth()["velocity_body"], atol=1e-9)
    if fidelity.motor_region is not None:
        assert batch.reruns > 0  # the region bounded some periods: the per-step law ran, and agreed


def _assert_same_episode(a: dict, b: dict, tol: float) -> None:
    assert (a["survived"], a["fall"], a["command"], a["seed"]) == (b["survived"], b["fall"], b["command"], b["seed"])
    assert a["measured_s"] == pytest.approx(b["measured_s"], abs=1e-9)
    if a["fall_s"] is not None:
        assert a["fall_s"] == pytest.approx(b["fall_s"], abs=1e-9)
    for measure in ("error", "rmse"):
        if a[measure] is not None:
            for axis in a[measure]:
                assert b[measure][axis] == pytest.approx(a[measure][axis], abs=tol), (measure, axis)
    if a["cost_of_transport"] is not None:
        assert b["cost_of_transport"] == pytest.approx(a["cost_of_transport"], rel=tol)


def test_the_batched_battery_equals_the_lockstep_episodes_on_the_ideal_robot():
    """Ideal (nothing drawn): the same episodes to rounding, a fall among them (a 30 cm step at 1.2 m/s)."""
    commands = [(0.8, 0.0, 0.0), (0.3, 0.2, -0.3), (-0.4, 0.0, 0.5)]
    seeds = [0, 4, 8]
    ref = [run_episode("policies/trot.pt", c, IDEAL, s, 3.0) for c, s in zip(commands, seeds)]
    fast = run_batch("policies/trot.pt", commands, IDEAL, seeds, 3.0)
    for a, b in zip(ref, fast):
        assert a["survived"]
        _assert_same_episode(a, b, 1e-9)
    step = Scene(parse_terrain("steps:0.3"))
    a = run_episode("policies/trot.pt", (1.2, 0.0, 0.0), IDEAL, 0, 3.0, scene=step)
    (b,) = run_batch("policies/trot.pt", [(1.2, 0.0, 0.0)], IDEAL, [0], 3.0, scene=step)
    assert not a["survived"] and a["fall"].startswith("fault: tilt")
    _assert_same_episode(a, b, 1e-9)


def test_the_batched_battery_agrees_with_the_lockstep_episodes_on_the_faithful_robot():
    """Faithful: the noise, jitter and drops are drawn by other generators, so the episodes agree
    within what those draws change: the same survival, tracking errors within 0.02 m/s and rad/s
    (a few % of the 0.03–0.1 errors), the cost of transport within 5 %."""
    commands = [(0.8, 0.0, 0.0), (0.3, 0.2, -0.3), (1.1, -0.1, 0.2)]
    seeds = [0, 4, 8]
    ref = [run_episode("policies/trot.pt", c, FAITHFUL, s, 4.0) for c, s in zip(commands, seeds)]
    fast = run_batch("policies/trot.pt", commands, FAITHFUL, seeds, 4.0)
    for a, b in zip(ref, fast):
        assert a["survived"] and b["survived"]
        for axis in ("vx", "vy", "wz"):
            assert b["error"][axis] == pytest.approx(a["error"][axis], abs=0.02)
        assert b["cost_of_transport"] == pytest.approx(a["cost_of_transport"], rel=0.05)


def test_a_battery_runs_what_the_batch_does_not_model_on_the_lockstep_and_says_so():
    config = TrackConfig(episodes=2, duration=1.5)
    rows = battery([Condition("policies/stand.pt", "ideal"), Condition("policies/stand.pt", "ideal-reference")],
                   config, Runner(workers=1, batch=8))
    assert [r["engine"] for r in rows] == ["batched (8 robots a run)", "lockstep"]
    for a, b in zip(rows[0]["runs"], rows[1]["runs"]):  # the drivers inside MuJoCo and their reference agree
        assert a["error"]["vx"] == pytest.approx(b["error"]["vx"], abs=0.01)
    with pytest.raises(HoundInputError, match="without the state estimator"):
        battery([Condition("policies/stand.pt")], dataclasses.replace(config, estimator=True), Runner(workers=1, batch=8))
    with pytest.raises(HoundInputError, match="reply faults"):
        RobotBatch(2, 0.01, dataclasses.replace(FAITHFUL, replies=ReplyFaults()))


def test_quantiser_and_imu_noise_take_many_robots_at_once():
    ranges = RangeTable(load_config().ranges)
    quantiser = Quantiser(ranges)
    rng = np.random.default_rng(1)
    fields = [rng.normal(0, 2, (5, 12)) for _ in range(5)]
    together = quantiser.command(*fields)
    for i in range(5):
        for a, b in zip(together, quantiser.command(*(f[i] for f in fields))):
            np.testing.assert_array_equal(a[i], b)
    together = quantiser.reply(*fields[:3])
    for i in range(5):
        for a, b in zip(together, quantiser.reply(*(f[i] for f in fields[:3]))):
            np.testing.assert_array_equal(a[i], b)
    noise = ImuNoise(gyro_bias_walk=1.0, seed=2)
    for _ in range(100):
        noise.apply(np.zeros((4, 3)), np.zeros((4, 3)), 0.01)
    assert noise.gyro_bias.shape == (4, 3)
    assert len({tuple(np.round(b, 12)) for b in noise.gyro_bias}) == 4  # each IMU its own bias


def test_batched_push_cells_equal_the_lockstep_cells_on_the_ideal_robot():
    """Pushes at other times (gait phases), one recovered and two that tip the robot over."""
    from sim2sim.push import run_cell, run_cells

    cells = [(20.0, 0.0, 0.0), (60.0, 90.0, 0.0), (200.0, 270.0, 0.25)]
    ref = [run_cell("policies/trot.pt", *cell) for cell in cells]
    fast = run_cells("policies/trot.pt", cells)
    assert [r["survived"] for r in ref] == [True, False, False]
    for a, b in zip(ref, fast):
        assert (a["survived"], a["faults"]) == (b["survived"], b["faults"])
        assert b["peak_speed"] == pytest.approx(a["peak_speed"], abs=1e-9)
        assert (a["recovery_s"] is None) == (b["recovery_s"] is None)
        if a["recovery_s"] is not None:
            assert b["recovery_s"] == pytest.approx(a["recovery_s"], abs=1e-9)


def test_batched_step_trials_equal_the_lockstep_trials_on_the_ideal_robot():
    """Each robot its own course (its rise, its seed's start), the blocks moved there in the batch:
    the same trials, climbed and fallen, together and each alone."""
    from sim2sim.episode import FIDELITIES
    from sim2sim.steps import StepsConfig, run_trial, run_trials

    rises, speeds, seeds = [0.05, 0.15, 0.05, 0.15], [0.5, 1.0, 0.5, 1.0], [0, 4, 8, 12]
    limits = [StepsConfig().time_limit(v) for v in speeds]
    ref = [run_trial("policies/trot.pt", h, v, FIDELITIES["ideal"], s, t) for h, v, s, t in zip(rises, speeds, seeds, limits)]
    assert [r["success"] for r in ref] == [True, False, True, False]
    for fast in (run_trials("policies/trot.pt", rises, speeds, FIDELITIES["ideal"], seeds, limits),
                 [run_trials("policies/trot.pt", [h], [v], FIDELITIES["ideal"], [s], [t])[0]
                  for h, v, s, t in zip(rises, speeds, seeds, limits)]):
        for a, b in zip(ref, fast):
            assert {k: a[k] for k in a if k != "time_s"} == {k: b[k] for k in b if k != "time_s"}
            assert b["time_s"] == pytest.approx(a["time_s"], abs=1e-9)


def test_scenarios_batch_what_the_batch_models_and_say_which_engine_ran(tmp_path):
    """A fidelity file with a gyro lag (sysid's usually has one): its faithful trials and cells run on
    the lockstep, the ideal ones still batched; each run says so."""
    from sim2sim import push, steps
    from sim2sim.actuator_params import ActuatorParams

    lagging = dataclasses.replace(ActuatorParams.defaults(), gyro_lag=0.004)
    runner = Runner(workers=1, batch=8)
    report = steps.evaluate("policies/stand.pt", steps.StepsConfig(heights=(0.03,), speeds=(0.5,), trials=1),
                            tmp_path, runner=runner, params=lagging)
    assert {k: r["engine"] for k, r in report["runs"].items()} == {"ideal": "batched (8 robots a run)",
                                                                   "faithful": "lockstep"}
    report = push.evaluate("policies/stand.pt", (10.0,), (0.0,), (0.0,), tmp_path, runner, lagging)
    assert {k: r["engine"] for k, r in report["runs"].items()} == {"ideal": "batched (8 robots a run)",
                                                                   "faithful": "lockstep"}


def test_ideal_and_faithful_robots_in_one_batch_are_the_episodes_of_batches_of_one_fidelity():
    """One batch of both fidelities (each robot its models: latency, jitter and drops, quantisation,
    noise, the motor region's reruns) gives each episode its batch of one fidelity gives."""
    a, b = (0.6, 0.0, 0.0), (0.2, 0.1, 0.3)
    ideal = run_batch("policies/trot.pt", [a, b], IDEAL, [11, 12], 1.0, nthread=1)
    faithful = run_batch("policies/trot.pt", [a, b], FAITHFUL, [11, 12], 1.0, nthread=1)
    mixed = run_batch("policies/trot.pt", [a, a, b, b], [FAITHFUL, IDEAL, IDEAL, FAITHFUL], [11, 11, 12, 12], 1.0,
                      nthread=1)
    for alone, together in zip([faithful[0], ideal[0], ideal[1], faithful[1]], mixed):
        _assert_same_episode(alone, together, 1e-12)
    assert mixed[0]["error"]["vx"] != mixed[1]["error"]["vx"]  # the fidelities differ


def test_a_batch_refuses_robots_whose_fidelities_need_other_models():
    other = dataclasses.replace(FAITHFUL, motor_region=MotorRegion(tau_peak=(40.0, 40.0, 60.0)))
    with pytest.raises(HoundInputError, match="motor operating region"):
        RobotBatch(2, 0.01, [FAITHFUL, other])
    with pytest.raises(HoundInputError, match="share one MuJoCo model"):
        RobotBatch(2, 0.01, [IDEAL, dataclasses.replace(IDEAL, transmission=False)])
    with pytest.raises(HoundInputError, match="a fidelity per robot"):
        RobotBatch(3, 0.01, [IDEAL, FAITHFUL])


def test_a_faithful_batched_episode_is_its_seeds_whatever_runs_beside_it():
    """Every model that draws (latency jitter, drops, IMU and encoder noise) draws from the robot's
    own stream: an episode alone, first of two or second of three is the same episode."""
    a, b, c = (0.6, 0.0, 0.0), (0.2, 0.1, 0.3), (-0.3, 0.0, -0.4)
    alone = run_batch("policies/trot.pt", [a], FAITHFUL, [11], 1.0, nthread=1)[0]
    first = run_batch("policies/trot.pt", [a, b], FAITHFUL, [11, 12], 1.0, nthread=1)[0]
    second = run_batch("policies/trot.pt", [c, a, b], FAITHFUL, [13, 11, 12], 1.0, nthread=1)[1]
    other = run_batch("policies/trot.pt", [a], FAITHFUL, [12], 1.0, nthread=1)[0]
    for ep in (first, second):
        _assert_same_episode(alone, ep, 1e-12)
    assert other["error"]["vx"] != alone["error"]["vx"]  # another seed, other draws
