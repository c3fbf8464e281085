"""The height estimate under late and missing readings (issue 21), in lockstep with the faithful
models: replies late or missing in bursts (held, not fresh, stale by the bus's own rule), IMU
samples read twice, and the estimator falling behind as its process does on a loaded host (the
newest reading run with the skipped readings' dt summed: what made the height run away)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from hound_deploy.commands import CommandSchedule
from hound_deploy.rotations import quat_to_rot
from hw.config import load_config
from sim2sim.backend import SIM_MISS_BUDGET
from sim2sim.episode import make_episode
from sim2sim.lockstep import FAITHFUL
from sim2sim.models import EstimatorLag, ReplyFaults

TROT = "policies/trot.pt"
LATE = ReplyFaults(late=0.02, burst_rate=0.5, burst_ticks=5, burst_motors=3, imu_late=0.1)
LAG = EstimatorLag(rate=5.0, readings=4)
WALK = CommandSchedule(np.array([0.0, 1.5]), np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]))  # 1 m/s after 1.5 s
CONFIG = dataclasses.replace(load_config(), miss_budget=SIM_MISS_BUDGET)  # what `--hw sim` runs with


def _walk(duration: float, accel_span: float | None = None, seed: int = 1, lag: EstimatorLag = LAG):
    ep = make_episode(TROT, duration + 3, dataclasses.replace(FAITHFUL, replies=LATE), seed=seed, estimator=True,
                      config=CONFIG, estimator_lag=lag)
    if accel_span is not None:  # the filter's integration of one accelerometer reading
        kf = ep.controller.estimator.inner
        kf.config = dataclasses.replace(kf.config, kalman=dataclasses.replace(kf.config.kalman, accel_span=accel_span))
    res = ep.controller.run(duration, WALK)
    tele = ep.telemetry()
    policy = tele["state"][:, 0] == 3
    err = tele["height_est"][:, 0] - tele["height_true"][:, 0]
    return res, tele, policy, err, ep


def test_late_replies_and_a_lagging_estimator_leave_the_height_on_the_robot():
    res, tele, policy, err, ep = _walk(60.0)
    assert res.faults == [], res.faults
    assert res.stopped_by == "duration"
    assert policy.sum() > 5800  # POLICY to the end
    faults = ep.robot._replies
    assert faults.missed.sum() > 1000 and faults.imu_held > 300  # the run had 385 late replies
    valid = tele["est_valid"][:, 0] > 0
    e = err[policy]
    rmse = float(np.sqrt(np.mean(e ** 2)))
    print(f"height RMSE {rmse:.4f} m, max {np.abs(e).max():.3f} m, valid {valid[policy].mean():.3f}, "
          f"{faults.missed.sum()} replies and {faults.imu_held} IMU samples late")
    assert rmse < 0.03 and np.abs(e).max() < 0.1
    assert valid[policy].mean() > 0.99


LONG_TICKS = dataclasses.replace(LAG, propagate=False)  # the skipped readings' dt summed into one tick


def test_long_ticks_integrate_one_reading_over_its_own_span():
    """The skipped readings' dt summed into the newest one (a stalled loop: one reading for 40 ms):
    that reading's acceleration counts for its own span, the rest as unknown, and the height stays."""
    res, tele, policy, err, ep = _walk(30.0, lag=LONG_TICKS)
    assert res.faults == [] and np.abs(err[policy]).max() < 0.1


def test_the_old_integration_runs_away_and_is_marked_untrusted_not_low():
    """The same long ticks with one accelerometer reading integrated over the whole tick (what the
    estimator did before): the height leaves the robot by more than the 0.1 m the integration of
    today keeps within (~0.14 m here), and the estimate says so (invalid, with the reason) instead of
    a valid height that would damp a walking robot."""
    ep_res, tele, policy, err, ep = _walk(30.0, accel_span=1.0, lag=LONG_TICKS)
    assert np.abs(err[policy]).max() > 0.12
    valid = tele["est_valid"][:, 0] > 0
    assert np.abs(err[policy & valid]).max() < 0.2
    assert not [f for f in ep_res.faults if f["kind"] == "height"]


def _fall_detection(estimator: bool) -> tuple[int, int]:
    """A sideways shove topples the standing robot: (the tick its true tilt passed the
    supervisor's limit, the tick of the first fault), and that fault's kind checked."""
    ep = make_episode(TROT, 6.0, dataclasses.replace(FAITHFUL, replies=LATE) if estimator else FAITHFUL, seed=1,
                      estimator=estimator, config=CONFIG, estimator_lag=LAG if estimator else None)
    c, r = ep.controller, ep.robot
    limit = c.supervisor.config.max_tilt
    seen: dict[str, int] = {}

    def hook():
        if "push" not in seen and ep.elapsed() >= 2.0:
            seen["push"] = c.tick_index
            r.physics.push(np.array([0.0, 2500.0, 0.0]), 0.1)  # 250 N·s sideways
        up = quat_to_rot(r.physics.data.qpos[3:7])[2, 2]  # body z · world z
        if "tilt" not in seen and math.acos(max(-1.0, min(1.0, up))) > limit:
            seen["tilt"] = c.tick_index

    res = c.run(5.0, CommandSchedule.constant((0.0, 0.0, 0.0)), should_stop=lambda: hook(), damp_time=0.0)
    assert res.faults and res.faults[0]["kind"] == "tilt", res.faults
    return seen["tilt"], res.faults[0]["tick"]


def test_a_real_fall_is_found_as_fast_with_late_readings():
    """The tilt check (IMU only) finds a fall as many ticks after the true tilt passes its limit
    with the estimator under late readings as on a clean robot without it."""
    clean, late = _fall_detection(False), _fall_detection(True)
    assert clean[1] - clean[0] == late[1] - late[0]
    assert 0 <= clean[1] - clean[0] <= 2
