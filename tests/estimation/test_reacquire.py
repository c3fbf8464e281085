"""A filter that lost track starts again from the legs (``LinearKalmanEstimator._reacquire``).

What a starved host did in the 60 s browser walk: the velocity off by metres per second after a
stall, the slip gate rejecting every leg, the ground held while base and feet drifted together, and
the height 0.23 m under the legs' kinematics for more than the supervisor's 0.5 s: a walking robot
damped for its estimator. Here the same state is made by hand, mid-walk in lockstep."""

from __future__ import annotations

import numpy as np
import pytest

from hound_deploy.commands import CommandSchedule
from hound_deploy.estimation.linear_kf import LinearKalmanEstimator
from sim2sim.episode import make_episode
from sim2sim.lockstep import FAITHFUL

WALK = CommandSchedule(np.array([0.0, 1.5]), np.array([[0.0, 0.0, 0.0], [0.8, 0.0, 0.0]]))
LOST_AT = 400  # estimator updates (4 s: walking)


def _walk_and_lose_track(reacquire: bool = True):
    ep = make_episode("policies/trot.pt", 9.0, FAITHFUL, seed=3, estimator=True)
    est = ep.controller.estimator
    assert isinstance(est, LinearKalmanEstimator)
    if not reacquire:
        est._reacquire = lambda m, reasons: None
    update, reasons = est.update, []

    def lose_track_once(state, dt, gait=None):
        if len(reasons) == LOST_AT:  # base and feet 0.25 m down together, the velocity 2 m/s off
            x = est.kf.x.copy()
            x[2, 0] -= 0.25
            x[8:18:3, 0] -= 0.25
            x[3, 0] += 2.0
            est.kf.x = x
        e = update(state, dt, gait)
        reasons.append(e.reason)
        return e

    est.update = lose_track_once
    res = ep.controller.run(8.0, WALK)
    tele = ep.telemetry()
    return res, tele, reasons


def test_a_filter_that_lost_track_reacquires_from_the_legs():
    res, tele, reasons = _walk_and_lose_track()
    said = [i for i, r in enumerate(reasons) if "re-acquired from the legs" in r]
    assert said and LOST_AT <= said[0] <= LOST_AT + 2, said[:5]
    assert res.faults == [], res.faults  # no estimate_lost, no height fault: the robot walks on
    k = LOST_AT + 10  # the telemetry's rows and the estimator's calls are the loop's ticks
    after = slice(k, len(tele["t"]))
    err = tele["height_est"][after, 0] - tele["height_true"][after, 0]
    assert np.abs(err).max() < 0.05, np.abs(err).max()
    assert tele["est_valid"][after, 0].mean() > 0.95
    v_err = tele["vel_est"][after, 0] - tele["vel_true"][after, 0]
    assert np.sqrt(np.mean(v_err ** 2)) < 0.2


def test_without_it_the_supervisor_damps_the_walking_robot():
    """The same lost track left to the filter's own measurements: invalid for over 0.5 s, so the
    supervisor's estimate check damps a robot that walks well (the failure this guards against)."""
    res, _, _ = _walk_and_lose_track(reacquire=False)
    assert [f["kind"] for f in res.faults][:1] == ["estimate_lost"], res.faults


def test_a_robot_off_the_ground_is_not_reanchored():
    """No legs in contact (lifted, falling): the kinematics do not say where the ground is, so
    the state is left alone and the estimate stays invalid."""
    est = LinearKalmanEstimator()
    est.contact.probability = np.zeros(4)
    x0, reasons = est.kf.x.copy(), []
    est._reacquire(None, reasons)
    assert reasons == [] and np.array_equal(est.kf.x, x0)


@pytest.mark.parametrize("total, anchored", [(1.4, False), (1.6, True)])
def test_reacquire_needs_the_robot_on_its_feet(total, anchored):
    est = LinearKalmanEstimator()
    est.contact.probability = np.full(4, total / 4)

    class M:  # the two fields of a LegMeasurement that _reacquire reads: feet 0.55 m under the trunk, the legs' velocity
        foot_rel_world = np.tile([0.0, 0.0, -0.55], (4, 1))
        velocity_world = np.tile([0.7, 0.0, 0.0], (4, 1))

    reasons: list[str] = []
    est._reacquire(M(), reasons)
    assert bool(reasons) == anchored
    if anchored:
        assert est.kf.x[2, 0] - est._ground == pytest.approx(0.55 + est.config.foot_radius)
        assert est.kf.x[3, 0] == pytest.approx(0.7)
