"""The safety supervisor on hand-made readings: every fault goes to DAMPING, latched, with a reason."""

import math

import numpy as np
import pytest

from hound_deploy import robot
from hound_deploy.faults import Fault
from hound_deploy.interface import RobotState
from hound_deploy.supervisor import Mode, SafetySupervisor, SupervisorConfig
from hound_deploy.stand import DEFAULT_KD, DEFAULT_KP


def _state(**kw):
    s = dict(stamp=0.0, q=robot.NOMINAL_POSE.copy(), dq=np.zeros(12), tau=np.zeros(12),
             quat_wxyz=np.array([1.0, 0, 0, 0]), gyro=np.zeros(3), accel=np.array([0, 0, 9.81]),
             motor_fresh=np.ones(12, bool), motor_stale=np.zeros(12, bool), motor_error=np.zeros(12, int),
             motor_temperature=np.full(12, 30.0), imu_fresh=True)
    s.update(kw)
    return RobotState(**s)


def _in_policy(cfg=None):
    sup = SafetySupervisor(DEFAULT_KP, DEFAULT_KD, robot.NOMINAL_POSE.copy(), cfg or SupervisorConfig(stand_up_time=0.1))
    sup.enable(0, 0.0)
    assert sup.stand_up(1, 0.0, robot.NOMINAL_POSE + 0.2)
    sup.command(1, 0.0, _state(), None, None, 0.01)
    sup.command(2, 0.2, _state(), None, None, 0.01)
    assert sup.enter_policy(2, 0.2) and sup.mode == Mode.POLICY
    return sup


def test_stand_up_interpolates_smoothly_to_the_default_pose():
    sup = SafetySupervisor(DEFAULT_KP, DEFAULT_KD, robot.NOMINAL_POSE.copy(), SupervisorConfig(stand_up_time=1.0))
    sup.enable(0, 0.0)
    start = robot.NOMINAL_POSE + 0.5
    sup.stand_up(0, 0.0, start)
    targets = [sup.command(k, k * 0.01, _state(), None, None, 0.01).q for k in range(101)]
    np.testing.assert_allclose(targets[0], start)
    np.testing.assert_allclose(targets[-1], robot.NOMINAL_POSE, atol=1e-12)
    steps = np.abs(np.diff(targets, axis=0)).max(axis=1)
    assert steps.max() < 0.5 * 1.5 / 100 + 1e-9  # smoothstep: peak rate 1.5x the mean
    assert not sup.enter_policy(50, 0.5) and sup.enter_policy(101, 1.01)


@pytest.mark.parametrize("reading, reason", [
    (dict(motor_stale=np.eye(12, dtype=bool)[2]), "missing motor replies past budget: RH_knee"),
    (dict(motor_error=np.eye(12, dtype=int)[5] * 7), "motor error code: LH_knee=7"),
    (dict(imu_fresh=False), "stale IMU"),
    (dict(quat_wxyz=np.array([math.cos(0.5), math.sin(0.5), 0, 0])), "tilt beyond 50 deg: 57 deg"),
    (dict(q=np.full(12, np.nan)), "non-finite joint reading"),
    (dict(bus_error=True), "bus error"),
    (dict(q=np.where(np.arange(12) == 0, robot.JOINT_UPPER[0], robot.NOMINAL_POSE)), "joint limit approach: RH_roll"),
])
def test_each_fault_damps_and_latches(reading, reason):
    sup = _in_policy()
    sup.check(10, 1.0, _state(**reading), overrun=False)
    assert sup.mode == Mode.DAMPING and sup.latched
    assert sup.faults[0]["reason"].startswith(reason) and sup.transitions[-1].tick == 10
    cmd = sup.command(10, 1.0, _state(), None, None, 0.01)
    np.testing.assert_array_equal(cmd.kp, 0.0)
    assert np.all(cmd.kd > 0)  # damped, not limp
    assert not sup.stand_up(11, 1.1, robot.NOMINAL_POSE)  # latched until cleared
    sup.clear()
    assert sup.stand_up(12, 1.2, robot.NOMINAL_POSE)


def test_policy_actions_checked_clamped_rate_limited():
    sup = _in_policy()
    a = np.zeros(12)
    a[3] = np.nan
    sup.command(3, 0.3, _state(), a, robot.NOMINAL_POSE.copy(), 0.01)
    assert sup.mode == Mode.DAMPING and "non-finite action" in sup.faults[0]["reason"]
    sup = _in_policy()
    sup.command(3, 0.3, _state(), np.full(12, 500.0), robot.NOMINAL_POSE.copy(), 0.01)
    assert "out of range" in sup.faults[0]["reason"]
    sup = _in_policy()
    far = robot.NOMINAL_POSE + 3.0
    cmd = sup.command(3, 0.3, _state(), np.zeros(12), far, 0.01)
    step = SupervisorConfig().max_target_rate * 0.01
    assert np.all(cmd.q <= robot.NOMINAL_POSE + step + 1e-12)  # rate limited from the last target
    for k in range(400):
        cmd = sup.command(4 + k, 0.3, _state(), np.zeros(12), far, 0.01)
    assert np.all(cmd.q <= robot.JOINT_UPPER - SupervisorConfig().target_margin + 1e-12)  # clamped to limits
    assert sup.clamped_targets > 0 and sup.rate_limited > 0 and sup.mode == Mode.POLICY


def test_overrun_streak_and_estop():
    sup = _in_policy(SupervisorConfig(stand_up_time=0.1, overrun_streak=3))
    for k in range(2):
        sup.check(k, 0.0, _state(), overrun=True)
    assert sup.mode == Mode.POLICY
    sup.check(3, 0.0, _state(), overrun=True)
    assert sup.mode == Mode.DAMPING and "overrun streak" in sup.faults[0]["reason"]
    sup = _in_policy()
    sup.fault(5, 0.5, Fault("estop", "dashboard"))
    assert sup.mode == Mode.DAMPING and sup.transitions[-1].reason == "fault: e-stop: dashboard"


def test_an_estimate_invalid_too_long_is_its_own_fault():
    """A dead estimator (estimates invalid, with their reason) is a fault of its own after
    estimate_invalid_s; a low robot with a valid estimate is the height fault."""
    from types import SimpleNamespace

    lost = SimpleNamespace(valid=False, height=0.0, reason="estimate 0.31 s old: its process is behind or gone")
    sup = _in_policy(SupervisorConfig(stand_up_time=0.1, estimate_invalid_s=0.5))
    for k in range(40):  # 0.4 s: within the budget
        sup.check(3 + k, 0.2 + 0.01 * (k + 1), _state(), overrun=False, estimate=lost)
    assert sup.mode == Mode.POLICY
    for k in range(40, 70):
        sup.check(3 + k, 0.2 + 0.01 * (k + 1), _state(), overrun=False, estimate=lost)
    assert sup.mode == Mode.DAMPING
    f = sup.faults[0]
    assert f["kind"] == "estimate_lost" and "behind or gone" in f["reason"] and f["tick"] == 3 + 50
    low = _in_policy()
    low.check(3, 0.21, _state(), overrun=False, estimate=SimpleNamespace(valid=True, height=0.1, reason=""))
    assert low.faults[0]["kind"] == "height"


def test_tilt_and_height_are_judged_from_the_policys_mode():
    """A biped bundle's robot stands pitched 90° nose up (its manifest's nominal orientation): that
    is no tilt for its supervisor, and its trunk stands higher; a quadruped's is the reverse."""
    from types import SimpleNamespace

    from hound_deploy.training_contract import NOMINAL_ORIENTATION

    upright = _state(quat_wxyz=np.array(NOMINAL_ORIENTATION["biped"]))
    tall = SimpleNamespace(valid=True, height=1.0, reason="")

    def supervised(mode):
        sup = SafetySupervisor(DEFAULT_KP, DEFAULT_KD, robot.NOMINAL_POSE.copy(), SupervisorConfig(stand_up_time=0.1),
                               locomotion=mode)
        sup.enable(0, 0.0)
        sup.stand_up(1, 0.0, robot.NOMINAL_POSE)
        sup.command(2, 0.2, _state(), None, None, 0.01)
        assert sup.enter_policy(2, 0.2)
        sup.check(3, 0.21, upright, overrun=False, estimate=tall)
        return sup

    assert supervised("biped").mode == Mode.POLICY
    quad = supervised("quadruped")
    assert quad.mode == Mode.DAMPING and [f["kind"] for f in quad.faults] == ["tilt", "height"]
    with pytest.raises(ValueError, match="unknown locomotion mode"):
        SafetySupervisor(DEFAULT_KP, DEFAULT_KD, robot.NOMINAL_POSE.copy(), locomotion="hexapod")


def test_a_robot_put_down_on_request_may_tilt_and_one_standing_may_not():
    """A stop's or the operator's damping puts the robot down (a biped damped falls over): its tilt
    is then no fault; from the next stand-up on it is again, and a fault's damping still checks it."""
    from hound_deploy.training_contract import NOMINAL_ORIENTATION

    fallen = _state(quat_wxyz=np.array([math.cos(0.7), math.sin(0.7), 0, 0]))  # 80° of roll
    sup = SafetySupervisor(DEFAULT_KP, DEFAULT_KD, robot.BIPED_POSE.copy(), SupervisorConfig(stand_up_time=0.05),
                           locomotion="biped")
    sup.enable(0, 0.0)
    sup.stand_up(1, 0.0, robot.BIPED_POSE)
    sup.check(2, 0.01, _state(quat_wxyz=np.array(NOMINAL_ORIENTATION["biped"])), overrun=False)
    sup.damp(3, 0.02, "stop: duration")
    sup.check(4, 0.03, fallen, overrun=False)
    assert not sup.faults and sup.mode == Mode.DAMPING
    sup.stand_up(5, 0.04, robot.BIPED_POSE)  # standing again: a tilt is a fault
    sup.check(6, 0.05, fallen, overrun=False)
    assert [f["kind"] for f in sup.faults] == ["tilt"] and sup.latched
