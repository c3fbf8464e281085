"""The drivers' law inside MuJoCo (``HoundPhysics(drivers="mujoco")``) against the per-step
Python reference (``drivers="python"``): the same robot, commands and latency draws."""

import numpy as np
import pytest

from hound_deploy import robot
from hound_deploy.commands import CommandSchedule
from hw.config import load_config
from sim2sim.episode import NAMED_FIDELITIES, make_episode
from sim2sim.models import MotorRegion
from sim2sim.physics import HoundPhysics
from sim2sim.push import run_cell

WALK = CommandSchedule(np.array([0.0, 1.5]), np.array([[0.0, 0.0, 0.0], [0.8, 0.0, 0.0]]))


def _period(ph: HoundPhysics, target: np.ndarray, kp=150.0, kd=4.0, t_ff=0.0, n=10) -> np.ndarray:
    sp = np.zeros((n, 12, 5))
    sp[..., 0], sp[..., 2], sp[..., 3], sp[..., 4] = target, kp, kd, t_ff
    return sp


def test_the_actuators_exert_the_drivers_law():
    """What MuJoCo's three actuators per motor tendon exert, summed, is kp (p* − θ) + kd (v* − ω)
    + t_ff in motor space, with the transmission's offsets and signs, clamped to the torque range."""
    cfg = load_config()
    ph = HoundPhysics(cfg, fixed_base=True, drivers="mujoco")
    ph.enabled[:] = True
    target = ph.motor_pos + np.linspace(-0.3, 0.3, 12)
    rec = ph.run(_period(ph, target, t_ff=np.linspace(-2, 2, 12)))
    m, d = ph.model, ph.data
    per_tendon = np.zeros(12)
    for i, j in enumerate(robot.JOINT_NAMES):
        per_tendon[i] = sum(d.actuator_force[m.actuator(a).id] for a in (j, f"{j}_kp", f"{j}_kd"))
    np.testing.assert_allclose(per_tendon, rec.motor_tau[-1], atol=1e-9)
    np.testing.assert_allclose(d.qfrc_actuator[robot.dof_indices(m)], ph.transmission.to_joint_torque(rec.motor_tau[-1]),
                               atol=1e-9)
    big = ph.run(_period(ph, target + 5.0, kp=500.0))  # far beyond the drivers' torque range
    assert np.all(np.abs(big.motor_tau) <= ph._t_hi + 1e-9) and np.abs(big.motor_tau).max() == pytest.approx(ph._t_hi.max())


def test_a_period_that_leaves_the_motor_region_runs_on_the_per_step_law():
    """A hard step on a test stand saturates the motors: the period is run again step by step,
    its torques stay in the region, and they equal the reference's from the same state."""
    cfg = load_config()
    region = MotorRegion()
    fast, ref = (HoundPhysics(cfg, fixed_base=True, motor_region=region, drivers=x) for x in ("mujoco", "python"))
    for ph in (fast, ref):
        ph.enabled[:] = True
    sp = _period(fast, fast.motor_pos + 2.0, kp=500.0, kd=0.0)
    a, b = fast.run(sp), ref.run(sp)
    assert a.rerun and not b.rerun
    assert region.contains(a.motor_tau, np.vstack([np.zeros(12), a.motor_vel[:-1]]))
    np.testing.assert_allclose(a.motor_tau, b.motor_tau, atol=1e-6)
    np.testing.assert_allclose(a.motor_pos, b.motor_pos, atol=1e-9)
    calm = fast.run(_period(fast, fast.motor_pos, kp=50.0, kd=2.0))
    assert not calm.rerun


@pytest.mark.parametrize("fidelity", ["ideal", "faithful"])
def test_a_walk_follows_the_reference(fidelity):
    """trot.pt walking at 0.8 m/s for 6 s (stand-up, then the walk) with every model of the
    fidelity on, the same latency and noise draws: the joint angles stay within 0.03 rad of the
    reference's (RMS within 0.006; measured 0.011 and 0.002 on 2026-12-17, the difference being
    MuJoCo's implicit damping against an explicit 1 ms step) and the walking speeds agree."""
    runs = {}
    for name in (fidelity, f"{fidelity}-reference"):
        ep = make_episode("policies/trot.pt", 6.0, NAMED_FIDELITIES[name], seed=3)
        res = ep.controller.run(6.0, WALK, damp_time=0.0)
        assert res.stopped_by == "duration" and not res.faults, (name, res.faults)
        runs[name] = ep.telemetry()
    a, b = runs[fidelity], runs[f"{fidelity}-reference"]
    n = min(len(a["q"]), len(b["q"]))
    diff = a["q"][:n] - b["q"][:n]
    assert np.abs(diff).max() < 0.03 and np.sqrt((diff ** 2).mean()) < 0.006
    walking = slice(250, n)
    assert abs(a["vel_true"][walking, 0].mean() - b["vel_true"][walking, 0].mean()) < 0.03


def test_push_verdicts_agree_with_the_reference():
    """A small grid of lateral pushes on the standing trot policy, from harmless to a fall: the
    same survive/fall verdict cell by cell."""
    impulses = (40.0, 120.0, 240.0)
    verdicts = {name: [run_cell("policies/trot.pt", i, 90.0, 0.0, fidelity=name, after=2.0)["survived"]
                       for i in impulses] for name in ("ideal", "ideal-reference")}
    assert verdicts["ideal"] == verdicts["ideal-reference"]
    assert verdicts["ideal"][0] and not verdicts["ideal"][-1], verdicts


def test_a_wake_up_of_the_simulated_robot_follows_the_reference_and_its_watchdog():
    """``advance`` (the simulated robot's wake-up: the commands the drivers last parsed, the
    watchdog judged per step) inside MuJoCo against the per-step law: the same motion, and a
    driver whose watchdog expires in the middle of a wake-up goes limp at that step."""
    cfg = load_config()
    fast, ref = (HoundPhysics(cfg, fixed_base=True, drivers=x) for x in ("mujoco", "python"))
    for ph in (fast, ref):
        ph.enabled[:] = True
        ph.set_setpoints(slice(None), np.stack([ph.motor_pos + 0.2, np.zeros(12), np.full(12, 150.0),
                                                np.full(12, 4.0), np.zeros(12)], axis=1))
        ph.advance(20)  # 20 ms: within the watchdog, mid-way through the step response
    np.testing.assert_allclose(fast.motor_pos, ref.motor_pos, atol=6e-3)  # implicit vs explicit damping
    assert np.abs(fast.motor_tau).max() > 1.0
    limp = {}
    for name, ph in (("fast", fast), ("ref", ref)):
        ph.advance(5)  # up to 25 ms after the command: still driven
        assert np.abs(ph.motor_tau).max() > 0.1
        ph.advance(2)  # the watchdog expires within this wake-up
        limp[name] = ph.motor_tau.copy()
        ph.advance(3)
    np.testing.assert_array_equal(limp["fast"], 0.0)
    np.testing.assert_array_equal(limp["ref"], 0.0)
    np.testing.assert_allclose(fast.motor_pos, ref.motor_pos, atol=1e-2)


def test_a_held_wake_up_is_the_rollouts_steps():
    """A wake-up in which no command, watchdog, push or tilt changes (``HoundPhysics._hold``, MuJoCo's
    own n-step loop) leaves the robot exactly where the period's rollout does, torques included."""
    cfg = load_config()
    held, rolled = HoundPhysics(cfg, drivers="mujoco"), HoundPhysics(cfg, drivers="mujoco")
    for ph in (held, rolled):
        ph.enabled[:] = True
        ph.set_setpoints(slice(None), np.stack([ph.motor_pos + 0.1, np.zeros(12), np.full(12, 150.0),
                                                np.full(12, 4.0), np.full(12, 0.5)], axis=1))
    for _ in range(10):
        held.advance(2)
        with rolled.lock:  # the same wake-up through the period's rollout
            rolled._run_inside(np.broadcast_to(rolled.setpoint, (2, 12, 5)), np.ones((2, 12), bool), None)
    np.testing.assert_allclose(held.data.qpos, rolled.data.qpos, rtol=0, atol=1e-12)
    np.testing.assert_allclose(held.motor_tau, rolled.motor_tau, rtol=0, atol=1e-9)
    assert held.sim_time == rolled.sim_time and np.abs(held.motor_tau).max() > 1.0
