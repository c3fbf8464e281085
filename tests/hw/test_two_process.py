"""Over a real SocketCAN vcan: ``hound-sim-robot`` in one process, ``hw.CanRobot`` in this one,
and a ``candump`` capture of the traffic that python-can reads back and the protocol decodes."""

import os
import shutil
import signal
import subprocess
import time

import can
import numpy as np
import pytest

from hound_deploy import robot
from hound_deploy.interface import JointCommand
from hw import protocol
from hw.can_robot import CanRobot
from hw.imu_frames import ImuDecoder
from tests.hw.conftest import EMULATED_MISS_SHARE, HAS_VCAN, TIMING, VCAN, make_config

pytestmark = [pytest.mark.socketcan, pytest.mark.skipif(not HAS_VCAN, reason="needs a SocketCAN vcan (CI VM)")]


def _wait_line(proc, text, timeout=120.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if text in line:
            return line
        if proc.poll() is not None:
            break
    raise AssertionError(f"process did not print {text!r}")


def test_sim_robot_process_and_candump_capture(tmp_path):
    exe = shutil.which("hound-sim-robot")
    assert exe, "hound-sim-robot is not installed (pip install -e .)"
    sim = subprocess.Popen([exe, "--can", VCAN, "--fixed-base", "--realtime-factor", str(TIMING["socketcan"]["sim_rt"])], stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True)
    log = tmp_path / "capture.log"
    dump = None
    try:
        _wait_line(sim, "serving")
        dump = subprocess.Popen(["stdbuf", "-oL", "candump", "-L", VCAN], stdout=open(log, "w"))
        time.sleep(1.0)
        cfg = make_config("socketcan", VCAN)
        r = CanRobot(cfg)
        r.start()
        target = robot.NOMINAL_POSE + np.tile([0.2, -0.3, 0.4], 4)
        cmd = JointCommand(q=target, kp=np.tile([300.0, 300, 400], 4), kd=np.tile([6.0, 6, 8], 4))
        period = TIMING["socketcan"]["period"]
        for _ in range(60):
            r.write(cmd)
            time.sleep(period)
        s = r.read()
        r.stop()
        np.testing.assert_allclose(s.q, target, atol=0.05)
        h = r.health()
        # the point here is two processes and the capture; under the VM's emulation a share of
        # replies misses even a roomy deadline (they are counted, as on a real bus): 30-36 % on a
        # slow host, so at most half
        assert sum(m["misses"] for m in h["motors"].values()) <= EMULATED_MISS_SHARE * 12 * 60 and h["bus"]["imu_samples"] > 10
        time.sleep(0.5)
    finally:
        if dump is not None:
            dump.send_signal(signal.SIGINT)
            dump.wait(timeout=10)
        sim.send_signal(signal.SIGINT)
        out, _ = sim.communicate(timeout=30)
    assert sim.returncode == 0, out

    msgs = list(can.LogReader(str(log)))
    ranges = dict(zip(map(int, cfg.motor_ids), cfg.ranges))
    commands = [m for m in msgs if m.arbitration_id in ranges and not protocol.is_special_frame(m.data)]
    replies = [protocol.decode_reply(bytes(m.data), ranges) for m in msgs if m.arbitration_id == cfg.master_id]
    specials = [bytes(m.data) for m in msgs if protocol.is_special_frame(m.data)]
    assert protocol.ENTER_MOTOR_MODE in specials and protocol.EXIT_MOTOR_MODE in specials
    assert len(commands) >= 12 * 60 and len(replies) >= 12 * 60
    # the last position command of every motor decodes to the transmission's motor target
    motor_target = r.transmission.to_motor_position(target)
    last_pos = {}
    for m in commands:
        p, v, kp, kd, t = protocol.decode_command(bytes(m.data), ranges[m.arbitration_id])
        if kp > 0:
            last_pos[m.arbitration_id] = p
    step = protocol.quantisation_step(cfg.ranges[0])["p"]
    np.testing.assert_allclose([last_pos[int(i)] for i in cfg.motor_ids], motor_target, atol=step)
    dec = ImuDecoder(cfg.imu.base_id)
    samples = []
    for m in msgs:
        if dec.accepts(m.arbitration_id):
            try:
                if (x := dec.feed(m.arbitration_id, bytes(m.data))) is not None:
                    samples.append(x)
            except protocol.ProtocolError:
                pass  # a capture may start mid-sample
    assert len(samples) > 10
    assert os.path.getsize(log) > 0
