"""sim2sim.sim_process: the simulated HOUND in a process of its own (``hound-deploy --hw sim``)."""

import dataclasses
import os
import signal
import time

import numpy as np
import pytest

from hound_deploy import robot
from hound_deploy.interface import JointCommand
from hw.can_robot import CanRobot
from hw.config import load_config
from sim2sim.sim_process import SimProcess, SimProcessError

KP = np.tile([300.0, 300.0, 400.0], 4)
KD = np.tile([6.0, 6.0, 8.0], 4)


PERIOD = 0.02
"""s between exchanges: inside the drivers' 25 ms watchdog, roomy for a slow or loaded host."""


def _config():
    return dataclasses.replace(load_config().with_channels(["hound-sim"], "socketpair"), reply_timeout=0.012)


def _run(r: CanRobot, command: JointCommand, ticks: int):
    t0 = time.monotonic()
    for k in range(ticks):
        r.write(command)
        time.sleep(max(0.0, t0 + (k + 1) * PERIOD - time.monotonic()))
    return r.read()


def _answers(m: dict) -> int:
    """Replies a motor sent that arrived: fresh, late, or in a later exchange's window."""
    return m["replies"] + m["late"] + m["out_of_step"]


@pytest.fixture
def rig():
    cfg = _config()
    sim = SimProcess(cfg.channels, fixed_base=True).start()
    r = CanRobot(cfg, buses=sim.buses)
    try:
        r.start()
        yield r, sim
    finally:
        r.stop()
        sim.stop()


def test_the_robot_answers_from_its_own_process(rig):
    r, sim = rig
    assert sim.pid != os.getpid() and os.path.exists(f"/proc/{sim.pid}")
    target = robot.NOMINAL_POSE + 0.1
    s = _run(r, JointCommand(q=target, kp=KP, kd=KD), 100)
    assert s.imu_fresh and np.abs(s.q - target).max() < 0.05  # every joint moved to its target (fixed base)
    motors = r.health()["motors"]
    # every driver answered each of the 100 commands (on a loaded machine some answers come late, or
    # in a later exchange's window, where a probe finds them out of step)
    assert all(_answers(m) >= 100 for m in motors.values()), motors
    truth = sim.truth()
    assert set(truth) == {"velocity_body", "height", "contact", "roll_heights"}
    assert truth["height"] == pytest.approx(1.0, abs=0.2) and truth["contact"].dtype == bool  # the test stand
    assert np.all(np.isfinite(truth["roll_heights"]))


def test_faults_reach_the_other_process(rig):
    r, sim = rig
    command = JointCommand(q=robot.NOMINAL_POSE.copy(), kp=KP, kd=KD)
    sim.apply_fault("silent=RH_knee")
    _run(r, command, 10)  # the fault is on by now
    before = r.health()["motors"]
    _run(r, command, 20)
    after = r.health()["motors"]
    gained = {j: _answers(after[j]) - _answers(before[j]) for j in after}
    # the silenced motor never answers; every other one answers each command, in time or not (counted
    # as answers whatever the host's load: the last exchanges' may still be on their way)
    assert gained.pop("RH_knee") == 0 and min(gained.values()) >= 15, gained


def test_a_dead_robot_process_is_a_bus_error_not_a_hang(rig):
    r, sim = rig
    os.kill(sim.pid, signal.SIGKILL)
    sim.proc.wait(timeout=10)
    s = _run(r, JointCommand(q=robot.NOMINAL_POSE.copy(), kp=KP, kd=KD), 3)
    assert not s.motor_fresh.any()
    assert any("gone" in f or "closed the link" in f for f in s.faults), s.faults


def test_stop_ends_the_process_and_a_lost_parent_ends_it_too():
    sim = SimProcess(["hound-sim"]).start()
    proc = sim.proc
    sim.stop()
    assert proc.poll() is not None and sim.proc is None and not sim.buses
    sim = SimProcess(["hound-sim"]).start()
    proc = sim.proc
    sim._control.close()  # what the parent's exit does: the child must not outlive it
    try:
        assert proc.wait(timeout=10) == 0
    finally:
        sim._control = None
        sim.stop()


def test_a_robot_that_cannot_start_says_why(tmp_path):
    bad = tmp_path / "hw.toml"
    bad.write_text("not = [valid")
    with pytest.raises(SimProcessError, match="did not start.*ConfigError"):
        SimProcess(["hound-sim"], bad).start()


def test_truth_keeps_its_last_whole_record():
    from sim2sim.sim_process import TruthBuffer

    buf = TruthBuffer(TruthBuffer.create())
    try:
        assert buf.read() is None
        truth = {"velocity_body": np.array([0.1, 0.2, 0.3]), "height": 0.55, "contact": np.array([1, 0, 1, 0]),
                 "roll_heights": np.full(4, 0.6)}
        buf.write(truth)
        assert buf.read()["height"] == 0.55
        buf.record.a[0] += 1  # a writer that died half-way through the next record
        buf.record.a[1] = 99.0
        got = buf.read()
        assert got["height"] == 0.55 and got["velocity_body"][0] == 0.1 and got["contact"].tolist() == [1, 0, 1, 0]
    finally:
        buf.close()
