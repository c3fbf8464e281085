"""The controller in lockstep with MuJoCo (sim2sim.LockstepRobot + SimClock): the same object
that runs on the robot, here deterministic and faster than real time."""

import numpy as np
import pytest

from hound_deploy import bundle
from hound_deploy.clock import SimClock
from hound_deploy.commands import CommandSchedule
from hound_deploy.controller import Controller
from hound_deploy.supervisor import Mode, SupervisorConfig
from sim2sim.lockstep import LockstepRobot


def _controller(policy="policies/stand.pt", **kw):
    clock = SimClock()
    b = bundle.load(policy)
    r = LockstepRobot(clock, b.manifest.control_period)
    c = Controller(r, b, clock, truth=r.truth, supervisor_config=SupervisorConfig(stand_up_time=1.0), **kw)
    return c, r, clock


def _at(clock, t, action):
    """A should_stop hook that performs ``action`` once at simulated time t (never stops)."""
    done = []

    def hook():
        if clock.now() >= t and not done:
            done.append(action())
        return None
    return hook


def _by_tick(c, script):
    """A should_stop hook that runs ``script[tick]()`` at those ticks (never stops)."""
    def hook():
        f = script.pop(c.tick_index, None)
        if f:
            f()
        return None
    return hook


def test_stands_up_and_holds_the_pose():
    c, r, clock = _controller()
    res = c.run(6.0)
    modes = [(x["src"], x["dst"]) for x in res.transitions]
    assert modes == [("DISABLED", "DAMPING"), ("DAMPING", "STAND_UP"), ("STAND_UP", "POLICY"),
                     ("POLICY", "DAMPING"), ("DAMPING", "DISABLED")]
    assert not res.faults and res.overruns == 0 and res.final_mode == "DISABLED"
    assert 0.52 <= c.truth_stats["roll_height_min_m"] and c.truth_stats["roll_height_max_m"] <= 0.66
    np.testing.assert_allclose(res.period_error, 0.0, atol=1e-9)  # absolute deadlines, simulated time
    assert res.ticks == 650  # 6 s at 100 Hz + 0.5 s of damping
    tele = c.telemetry.latest(10)
    assert np.all(tele["state"][:, 0] == int(Mode.DAMPING))


def test_a_stall_skips_the_missed_deadlines_instead_of_catching_up():
    c, r, clock = _controller()
    res = c.run(3.0, should_stop=_at(clock, 2.0, lambda: clock.advance(0.035)))  # 35 ms lost before a tick
    assert res.overruns == 1 and res.skipped == 4  # that tick ended 45 ms after its deadline
    assert not res.faults and res.final_mode == "DISABLED"  # one late tick is no overrun streak
    late = np.flatnonzero(res.period_error > 1e-9)
    assert len(late) == 1 and res.period_error[late[0]] == pytest.approx(0.035)
    assert res.ticks == 350 - 4  # the 4 missed deadlines never ran; the rest kept the 10 ms grid


def test_nan_policy_damps_on_its_first_policy_tick(nan_bundle):
    c, r, clock = _controller(nan_bundle)
    res = c.run(3.0)
    enter = next(x["tick"] for x in res.transitions if x["dst"] == "POLICY")
    fault = res.faults[0]
    assert fault["reason"] == "non-finite action from the policy" and fault["tick"] - enter <= 1
    assert res.transitions[-2]["dst"] == "DAMPING"


def test_forced_tilt_damps_within_three_ticks():
    c, r, clock = _controller()

    def tilt():
        r.physics.pending_tilt = np.radians(70)
        return c.tick_index

    hook = _at(clock, 2.0, tilt)
    res = c.run(3.0, should_stop=hook)
    fault = res.faults[0]
    assert fault["reason"].startswith("tilt") and 0 <= fault["tick"] - 200 <= 3


def test_stale_imu_and_estop():
    c, r, clock = _controller()
    res = c.run(3.0, should_stop=_at(clock, 2.0, lambda: setattr(r, "imu_stale", True)))
    assert res.faults[0]["reason"] == "stale IMU" and res.faults[0]["tick"] - 200 <= 1
    c, r, clock = _controller()
    res = c.run(3.0, should_stop=_at(clock, 2.0, lambda: c.request_stop("dashboard")))
    assert res.faults[0]["reason"] == "e-stop: dashboard"


def test_command_schedule_reaches_the_observation(tmp_path):
    f = tmp_path / "cmd.csv"
    f.write_text("t,vx,vy,wz\n0,0,0,0\n2.5,0.8,0,0.3\n")
    sched = CommandSchedule.from_file(f)
    np.testing.assert_array_equal(sched.at(1.0), [0, 0, 0])
    np.testing.assert_array_equal(sched.at(2.5), [0.8, 0, 0.3])
    c, r, clock = _controller()
    received = []  # (time, observations) as the policy got them
    act = c.bundle.act
    c.bundle.act = lambda obs: received.append((clock.now() - c.t0, np.array(obs))) or act(obs)
    c.run(3.0, commands=sched)
    tele = c.telemetry.latest(400)
    t = tele["t"][:, 0]
    np.testing.assert_array_equal(tele["command"][(t > 2.6) & (t < 2.99)][0], [0.8, 0, 0.3])
    term = next(x for x in c.manifest.observation_terms if x.name == "command")
    cols = c.obs.slices["command"]
    policy_saw = {round(tk, 2): o[0, cols] / term.scale for tk, o in received}
    np.testing.assert_allclose(policy_saw[2.7], [0.8, 0, 0.3], atol=1e-6)  # the policy's input, not a copy
    np.testing.assert_allclose(policy_saw[2.0], [0.0, 0.0, 0.0], atol=1e-6)


@pytest.mark.parametrize("text", ["0.5,0", "a,b,c", "nan,0,0", "1,2,3,4"])
def test_bad_command_strings(text):
    from hound_deploy.commands import CommandError, parse_command

    with pytest.raises(CommandError, match="VX,VY,WZ"):
        parse_command(text)


def test_operator_requests_go_through_the_supervisor():
    c, r, clock = _controller()
    script = {250: lambda: c.request("damping", "test"), 300: lambda: c.request("stand", "test"),
              600: lambda: c.set_command([0.5, 0, 0])}

    res = c.run(6.5, should_stop=_by_tick(c, script))
    reasons = [(x["dst"], x["reason"]) for x in res.transitions]
    assert ("DAMPING", "test: damping requested") in reasons
    i = reasons.index(("DAMPING", "test: damping requested"))
    assert reasons[i + 1][0] == "STAND_UP" and reasons[i + 2][0] == "POLICY"
    assert not res.faults
    np.testing.assert_array_equal(c.telemetry.latest(60)["command"][0], [0.5, 0, 0])
    with pytest.raises(ValueError, match="unknown request"):
        c.request("fly")


def test_a_stand_request_restarts_the_estimate_from_the_reading():
    """Damped after a fault, the robot may lie anywhere and the estimate drift: standing up again
    starts the estimate from the reading (else its height check faults the new stand-up)."""
    from hound_deploy.estimation import default_estimator

    c, r, clock = _controller(estimator=default_estimator())

    def drift():
        c.estimator.kf.x[2, 0] = 40.0  # an estimate that ran away while the robot lay damped
    script = {250: lambda: c.request("damping", "test"), 290: drift, 300: lambda: c.request("stand", "test")}

    res = c.run(6.0, should_stop=_by_tick(c, script))
    assert not res.faults, res.faults
    assert [x["dst"] for x in res.transitions][-3:] == ["POLICY", "DAMPING", "DISABLED"]
    rows = c.telemetry.latest(c.telemetry.written)
    after = (rows["tick"][:, 0] > 300) & (rows["state"][:, 0] == Mode.POLICY)
    h = rows["height_est"][after, 0]
    assert len(h) > 100 and np.all((0.3 < h) & (h < 0.8)), h
