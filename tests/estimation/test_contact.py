"""Contact estimation: force from joint torques, hysteresis, gait prior, and a scripted trot in
MuJoCo scored against the simulator's foot contacts."""

import numpy as np
import pytest

from hound_deploy import robot
from hound_deploy.estimation import ContactEstimator, LegOdometry
from hound_deploy.estimation.contact import gait_prior
from hound_deploy.gait import PRESETS, GaitClock
from hound_deploy.kinematics import Kinematics
from tests.estimation.helpers import WEIGHT_PER_LEG, reading, stance_torques, expm_so3


@pytest.fixture(scope="module")
def kin():
    return Kinematics()


def test_force_from_torques_round_trip(kin):
    """τ = −Jᵀ f for known forces at random poses and orientations: f's vertical component comes
    back (world z)."""
    rng = np.random.default_rng(0)
    c = ContactEstimator()
    for _ in range(20):
        q = robot.NOMINAL_POSE + rng.uniform(-0.3, 0.3, 12)
        rot = expm_so3(rng.normal(0, 0.2, 3))
        f = rng.uniform([-30, -30, 0], [30, 30, 250], (4, 3))
        tau = stance_torques(kin, q, rot, f)
        m = LegOdometry(kin, robot.FOOT_RADIUS).measure(reading(q, np.zeros(12), tau, rot))
        e = c.update(m.jacobians, tau, m.rot, m.foot_height, None, 0.01)
        np.testing.assert_allclose(e.force_z, f[:, 2], rtol=1e-4, atol=0.02)  # the damping λ = 1 mm costs < 0.01 %


def _step(c, kin, fz, height=None, gait=None):
    q = robot.NOMINAL_POSE.copy()
    f = np.zeros((4, 3))
    f[:, 2] = fz
    s = reading(q, np.zeros(12), stance_torques(kin, q, np.eye(3), f))
    m = LegOdometry(kin, robot.FOOT_RADIUS).measure(s)
    h = np.zeros(4) if height is None else np.asarray(height, float)
    return c.update(m.jacobians, s.tau, m.rot, h, gait, 0.01)


def test_force_hysteresis(kin):
    """Out of contact a foot needs ≈ force_on (60 N); in contact it stays down to ≈ force_off
    (20 N) (no other cue)."""
    c = ContactEstimator()
    c.reset(False)
    on, off = c.config.force_on, c.config.force_off
    mid = 0.5 * (c.config.height_stance + c.config.height_swing)  # height evidence neutral
    seq = [0, on - 20, on - 5, on + 10, 0.5 * (on + off), off + 5, off, off - 10, on - 5]
    out = [bool(_step(c, kin, np.full(4, f), np.full(4, mid)).contact[0]) for f in seq]
    assert out == [False, False, False, True, True, True, True, False, False]


def test_stand_mode_prior_and_force_dominates_a_wrong_prior(kin):
    clock = GaitClock(PRESETS["trot"])
    c = ContactEstimator()
    stand = clock.state(np.zeros((1, 3)))
    e = _step(c, kin, np.full(4, WEIGHT_PER_LEG), gait=stand)
    assert e.contact.all() and (e.probability > 0.95).all()
    # a walking command while the robot stands loaded: the clock says two feet swing, force wins
    walk = clock.state(np.array([[1.0, 0, 0]]))
    clock.phase[:] = 0.75
    walk = clock.state(np.array([[1.0, 0, 0]]))
    assert (walk.g[0] < 0).any()
    for _ in range(5):
        e = _step(c, kin, np.full(4, WEIGHT_PER_LEG), gait=walk)
    assert e.contact.all()
    # unloaded, lifted feet with the prior agreeing: swing
    e = _step(c, kin, np.zeros(4), height=np.full(4, 0.1), gait=walk)
    assert not e.contact.any() and (e.probability < 0.05).all()


def test_vectorised_per_leg(kin):
    c = ContactEstimator()
    c.reset(False)
    e = _step(c, kin, np.array([150.0, 0.0, 150.0, 0.0]), height=[0.0, 0.1, 0.0, 0.1])
    assert e.contact.tolist() == [True, False, True, False]
    assert e.touchdown.tolist() == [True, False, True, False]


def test_scripted_trot_matches_true_contacts():
    """MuJoCo, free base, an open-loop diagonal trot (feet lifted by the script): F1 ≥ 0.95."""
    from sim2sim.estimator_eval import ScriptedTrot, evaluate

    r = evaluate(ScriptedTrot(sweep=0.2), duration=4.0, command=(0.5, 0.0, 0.0), seed=0)
    assert not r["fell"]
    duty = np.array(r["truth"]["duty_factor"])
    assert (duty > 0.3).all() and (duty < 0.8).all()  # the feet really lift
    for name, e in r["estimators"].items():
        assert e["contact"]["f1"] >= 0.95, (name, e["contact"])
        assert min(e["contact"]["per_leg_f1"]) >= 0.93, (name, e["contact"])
        td = e["touchdown_latency_ms"]
        assert td["count"] >= 15 and td["median"] <= 20.0, td


@pytest.mark.parametrize("gait, held_up", [("biped", ["RF", "LF"]), ("tripod", ["LF"])])
def test_a_leg_the_gait_keeps_up_is_expected_in_the_air(kin, gait, held_up):
    """The biped's front legs and the tripod's lifted leg read g = −1 at every phase, so on evidence
    that leaves the decision to the prior (force at its threshold, height between its bounds) they
    stay out of contact, while the cyclic legs follow their clock (the biped's KF took swinging front
    feet for stance legs over CAN and read 0.0 m/s for a true 0.6)."""
    clock = GaitClock(PRESETS[gait])
    up = np.isin(robot.LEG_NAMES, held_up)
    assert clock.held_up.tolist() == up.tolist()
    cfg = ContactEstimator().config
    mid = 0.5 * (cfg.height_stance + cfg.height_swing)
    for phase in np.linspace(0.0, 1.0, 24, endpoint=False):
        clock.phase[:] = phase
        state = clock.state(np.array([[0.5, 0.0, 0.0]]))
        assert (state.g[0, up] == -1.0).all()
        _, remaining, _ = gait_prior(state)
        assert not np.array(remaining)[up].any()  # never a stance leg the KF's odometry trusts
        c = ContactEstimator()
        c.reset(False)
        e = _step(c, kin, np.full(4, cfg.force_on), np.full(4, mid), gait=state)
        assert not e.contact[up].any()
        clear = ~up & (np.abs(state.g[0]) > cfg.prior_saturation)
        assert (e.contact[clear] == (state.g[0, clear] > 0)).all()
