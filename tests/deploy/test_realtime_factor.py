"""Slow motion for a simulated robot on a slow machine (``hound_deploy.timebase``): one robot time
line for the loop, its bus and the simulated robot; refused on a real adapter; the run says what
factor fits when the loop could not keep its deadlines."""

import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from hound_deploy import robot, timebase
from hound_deploy.cli import slow_machine_hint
from hound_deploy.controller import STAGES, RunResult
from hound_deploy.errors import HoundInputError
from hw.backend import is_virtual_channel

DEPLOY = [sys.executable, "-c", "import sys; from hound_deploy.cli import deploy_main; sys.exit(deploy_main())"]


@pytest.fixture
def restore_factor():
    before = os.environ.get(timebase.ENV_VAR)
    yield
    timebase.set_factor(1.0)
    if before is not None:
        os.environ[timebase.ENV_VAR] = before


@pytest.mark.parametrize("bad", ["0", "-0.5", "1.5", "nan", "fast", ""])
def test_a_factor_outside_0_1_is_refused(bad):
    with pytest.raises(HoundInputError, match=r"in \(0, 1\]"):
        timebase.parse_factor(bad)


def test_robot_time_runs_at_the_factor_and_helpers_inherit_it(restore_factor):
    timebase.set_factor(0.25)
    assert os.environ[timebase.ENV_VAR] == "0.25" and timebase.from_environment() == 0.25
    r0, w0 = timebase.now(), time.monotonic()
    timebase.sleep(0.01)  # 10 ms of robot time: 40 ms on the wall
    assert time.monotonic() - w0 >= 0.04 and timebase.now() - r0 >= 0.01
    assert timebase.wall(0.01) == pytest.approx(0.04)
    assert timebase.from_epoch(time.time()) == pytest.approx(timebase.now(), abs=1e-3)
    timebase.set_factor(1.0)
    assert timebase.ENV_VAR not in os.environ and timebase.now() == pytest.approx(time.monotonic(), abs=1e-3)


def test_only_a_channel_without_an_adapter_counts_as_virtual():
    assert is_virtual_channel("virtual", "anything") and is_virtual_channel("socketpair", "leg0")
    assert not is_virtual_channel("pcan", "PCAN_USBBUS1")
    assert not is_virtual_channel("socketcan", "no_such_can9")  # not listed by the kernel: not virtual
    assert not is_virtual_channel("socketcan", "lo/../../..")  # a path, not an interface


def _result(overruns: int, ticks: int = 1000, compute_s: float = 0.029) -> RunResult:
    stage = np.zeros((ticks, len(STAGES)))
    stage[:, STAGES.index("compute")] = compute_s
    return RunResult(ticks, overruns, "DISABLED", stage, np.zeros(ticks))


def test_the_hint_names_the_factor_that_fits(restore_factor):
    assert slow_machine_hint(_result(overruns=10), 0.01, simulated=True) is None  # 1 %: a machine that keeps up
    hint = slow_machine_hint(_result(overruns=900), 0.01, simulated=True)
    # 29 ms of compute fits 60 % of a 50 ms stretched period: factor 0.2
    assert "HOUND_REALTIME_FACTOR=0.2 " in hint and "900 of 1000 ticks overran" in hint, hint
    real = slow_machine_hint(_result(overruns=900), 0.01, simulated=False)
    assert "HOUND_REALTIME_FACTOR" not in real and "cannot keep the loop's deadlines" in real
    timebase.set_factor(0.2)  # already at the factor its compute suggests, and still overrunning: slower
    assert "HOUND_REALTIME_FACTOR=0.1 " in slow_machine_hint(_result(overruns=900, compute_s=0.005), 0.01, True)


def test_late_drivers_at_start_up_and_a_timing_fault_name_the_factor_their_round_trip_fits(restore_factor):
    timebase.set_factor(0.05)
    startup = {"reply_deadline_ms": 2.0, "reply_ms": {"RH_roll": 4.0, "LF_knee": 3.0}}  # 80 ms on the wall
    late = _result(overruns=0, compute_s=0.001)
    assert slow_machine_hint(late, 0.01, True, startup) is None  # slow, and yet no fault: nothing to change
    late.faults = [{"kind": "missing_replies", "reason": "missing motor replies past budget: RH_knee"}]
    hint = slow_machine_hint(late, 0.01, True, startup)
    # 80 ms of round trip fits 60 % of a 2 ms deadline stretched to 0.0012 / 0.08: factor 0.01
    assert "missing_replies" in hint and "4.0 ms against the config's 2.0 ms" in hint and "=0.01 " in hint, hint
    on_time = startup | {"reply_ms": {"RH_roll": 1.0}}
    assert slow_machine_hint(late, 0.01, True, on_time) is None  # the replies were on time: not the machine
    late.faults = [{"kind": "tilt", "reason": "tilt"}]
    assert slow_machine_hint(late, 0.01, True, startup) is None  # not a timing fault
    both = _result(overruns=900, compute_s=0.4)  # compute fits 0.01 at most: the slower of the two
    both.faults = [{"kind": "overrun_streak", "reason": "loop overrun streak"}]
    assert "=0.01 " in slow_machine_hint(both, 0.01, True, startup)
    stall = _result(overruns=7, compute_s=0.001)  # replies on time at start-up, 1 % overruns: no figure
    stall.faults = [{"kind": "missing_replies", "motors": list(robot.JOINT_NAMES[3:]), "reason": "missing motor ..."}]
    assert "fell silent" in slow_machine_hint(stall, 0.01, True, on_time) and "=0.02 " in \
        slow_machine_hint(stall, 0.01, True, on_time)  # half the present 0.05
    stall.faults = [{"kind": "missing_replies", "motors": ["RH_hip"], "reason": "missing motor replies: RH_hip"}]
    assert slow_machine_hint(stall, 0.01, True, on_time) is None  # one motor: that motor, not the machine
    assert "raise reply_timeout" in slow_machine_hint(late.__class__(**{**late.__dict__, "faults": both.faults}),
                                                      0.01, False, startup)


def test_a_real_adapter_is_never_slowed_down():
    env = os.environ | {timebase.ENV_VAR: "0.5"}
    r = subprocess.run([*DEPLOY, "--hw", "can0", "--no-dashboard", "--duration", "1"], capture_output=True,
                       text=True, timeout=120, env=env)
    assert r.returncode == 2 and "slow motion is for a simulated robot" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    r = subprocess.run([*DEPLOY, "--hw", "sim", "--no-dashboard", "--duration", "1"], capture_output=True,
                       text=True, timeout=120, env=os.environ | {timebase.ENV_VAR: "fast"})
    assert r.returncode == 2 and r.stderr.strip() == (
        "hound-deploy: HOUND_REALTIME_FACTOR must be a number in (0, 1] (robot seconds per wall second), got 'fast'")


def test_the_simulated_robot_walks_in_slow_motion(tmp_path):
    """The trot at half speed: the same robot-time run (ticks, stand-up, policy), twice the wall time."""
    rep = tmp_path / "r.json"
    t0 = time.monotonic()
    r = subprocess.run([*DEPLOY, "--hw", "sim", "--policy", "policies/trot.pt", "--command", "0.5,0,0",
                        "--duration", "4", "--no-dashboard", "--realtime-factor", "0.5", "--report", str(rep)],
                       capture_output=True, text=True, timeout=300)
    wall = time.monotonic() - t0
    report = json.loads(rep.read_text())
    assert "slow motion at 0.5x real time" in r.stdout, r.stdout
    assert report["realtime_factor"] == 0.5 and report["stopped_by"] == "duration" and wall >= 8.0
    assert [t["dst"] for t in report["transitions"]][:3] == ["DAMPING", "STAND_UP", "POLICY"], report["faults"]
    stand_up_s = report["transitions"][2]["t"] - report["transitions"][1]["t"]
    assert stand_up_s == pytest.approx(2.0, abs=0.1)  # the 2 s stand-up in robot time, 4 s on the wall
