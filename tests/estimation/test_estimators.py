"""The estimators: interface, filter shapes, the pure-rotation case (ω × r), standing still in
MuJoCo, and bad input (NaN, missing, stale) with recovery."""

import subprocess
import sys

import numpy as np
import pytest

from hound_deploy import robot
from hound_deploy.estimation import (ESTIMATORS, STATE_LAYOUT, Estimate, Estimator, EstimatorConfig,
                                     LegOdometry, LinearKalmanEstimator)
from hound_deploy.kinematics import Kinematics
from tests.estimation.helpers import G, WEIGHT_PER_LEG, expm_so3, reading, skew, stance_torques, standing_reading

DT = 0.01


@pytest.fixture(scope="module")
def kin():
    return Kinematics()


@pytest.fixture(params=sorted(ESTIMATORS))
def est(request, kin):
    return ESTIMATORS[request.param](kinematics=kin)


def test_interface(est, kin):
    assert isinstance(est, Estimator)
    e = est.update(standing_reading(kin, stamp=1.5), DT, None)
    assert isinstance(e, Estimate) and e.valid, e.reason
    assert e.stamp == 1.5 and e.source == est.name
    for name, shape in (("velocity_body", (3,)), ("velocity_world", (3,)), ("position", (3,)),
                        ("contact_probability", (4,)), ("contact", (4,)), ("velocity_covariance", (3, 3)),
                        ("foot_force_z", (4,)), ("trust", (4,))):
        assert np.shape(getattr(e, name)) == shape, name
    assert e.contact.dtype == bool and isinstance(e.height, float)
    nominal = robot.FOOT_RADIUS - Kinematics().foot_positions_body(robot.NOMINAL_POSE)[:, 2].mean()
    assert e.height == pytest.approx(nominal, abs=1e-3)
    np.testing.assert_allclose(e.foot_force_z, WEIGHT_PER_LEG, rtol=1e-3)


def test_filter_state_stays_a_column(kin):
    est = LinearKalmanEstimator(kinematics=kin)
    rng = np.random.default_rng(0)
    for k in range(200):
        s = standing_reading(kin, stamp=k * DT)
        s.accel = s.accel + rng.normal(0, 0.3, 3)
        s.gyro = rng.normal(0, 0.02, 3)
        if k % 37 == 5:
            s.q = s.q * np.nan
        if k % 53 == 7:
            s.imu_fresh = False
        est.update(s, DT, None)
        assert est.kf.x.shape == (21, 1) and est.kf.P.shape == (21, 21)
        assert est.kf.x_prior.shape == (21, 1) and est.kf.x_post.shape == (21, 1)
        assert np.isfinite(est.kf.x).all()
    np.testing.assert_allclose(est.kf.P, est.kf.P.T, atol=1e-12)
    assert np.linalg.eigvalsh(est.kf.P).min() > 0


# --- accelerometer bias ----------------------------------------------------------------------
def _biased_standing(kin, bias_body, yaw, stamp):
    """Standing still at the nominal pose, heading ``yaw``, the accelerometer reading
    R^T (0, 0, g) + bias (a constant bias in the body frame)."""
    rot = expm_so3(np.array([0.0, 0.0, yaw]))
    q = robot.NOMINAL_POSE.copy()
    f = np.tile([0.0, 0.0, WEIGHT_PER_LEG], (4, 1))
    accel = rot.T @ np.array([0.0, 0.0, G]) + bias_body
    return reading(q, np.zeros(12), stance_torques(kin, q, rot, f), rot, accel=accel, stamp=stamp)


@pytest.mark.parametrize("yaw", [0.0, 0.7])
def test_constant_accel_bias_is_estimated_standing_still(kin, yaw):
    """A constant accelerometer bias (body frame) on a robot standing still: the bias state
    takes it up and the velocity stays ≈ 0. Without the bias state the filter integrates it
    (steady-state error ≈ b·dt/K, ≈ 0.04 m/s here in x / y) and this fails."""
    bias = np.array([0.3, -0.25, 0.2])
    est = LinearKalmanEstimator(kinematics=kin)
    assert est.kf.x.shape == (21, 1) and STATE_LAYOUT["accel_bias"] == slice(18, 21)
    worst_late = 0.0
    for k in range(800):  # 8 s at 100 Hz
        e = est.update(_biased_standing(kin, bias, yaw, k * DT), DT, None)
        assert e.valid, e.reason
        if k >= 300:
            worst_late = max(worst_late, float(np.abs(e.velocity_world).max()))
    assert worst_late < 0.005, worst_late
    np.testing.assert_allclose(est.accel_bias, bias, atol=0.02)  # body frame: the same at any heading
    assert e.covariance.shape == (21, 21)
    b = STATE_LAYOUT["accel_bias"]
    assert np.sqrt(np.diag(e.covariance[b, b])).max() < 0.05  # and it knows


def test_imu_outage_leaves_the_bias_alone(kin):
    """Without an IMU the filter predicts at constant velocity: the bias estimate must not move."""
    bias = np.array([0.2, 0.1, -0.1])
    est = LinearKalmanEstimator(kinematics=kin)
    for k in range(600):
        est.update(_biased_standing(kin, bias, 0.0, k * DT), DT, None)
    b0 = est.accel_bias
    for k in range(100):
        s = _biased_standing(kin, bias, 0.0, (600 + k) * DT)
        s.imu_fresh = False
        est.update(s, DT, None)
    np.testing.assert_allclose(est.accel_bias, b0, atol=0.02)
    for k in range(50):
        e = est.update(_biased_standing(kin, bias, 0.0, (700 + k) * DT), DT, None)
    assert e.valid and np.abs(e.velocity_world).max() < 0.01


# --- stance motions: all four feet on the ground, rolling without slipping ------------------
def _contact_rates(kin, q, rot, omega_body, v_world):
    """Joint rates (12,) that keep each foot's contact point still while the base moves at
    v_world (world) and ω (body): per leg (J − S(c) J_ω) q̇ = −Rᵀ v − ω × (r + c), c = −ρ Rᵀ e_z."""
    p, jac = kin.foot_frame_kinematics_body(q)
    c = -robot.FOOT_RADIUS * rot[2]
    rhs = -rot.T @ v_world - np.cross(omega_body, p + c)
    dq = np.zeros(12)
    for i in range(4):
        s = slice(3 * i, 3 * i + 3)
        dq[s] = np.linalg.solve(jac[i, :3, s] - skew(c) @ jac[i, 3:, s], rhs[i])
    return dq


def _stance_motion(kin, omega_body, accel_world=(0.0, 0.0, 0.0), seconds=0.3, sub=10):
    """Readings of a base starting at rest, turning at ω (body) about its origin and accelerating
    at accel_world, all four feet rolling on flat ground (contact points still), integrated at
    dt/sub. The accelerometer reads Rᵀ(a + g); the gyro ω."""
    omega_body, accel_world = np.asarray(omega_body, float), np.asarray(accel_world, float)
    q = robot.NOMINAL_POSE.copy()
    rot = np.eye(3)
    v = np.zeros(3)
    out = []
    force = np.tile([0.0, 0.0, WEIGHT_PER_LEG], (4, 1))
    h = DT / sub
    for k in range(int(round(seconds / DT))):
        dq = _contact_rates(kin, q, rot, omega_body, v)
        out.append((reading(q, dq, stance_torques(kin, q, rot, force), rot, gyro=omega_body,
                            accel=rot.T @ (accel_world + [0.0, 0.0, G]), stamp=k * DT), v.copy()))
        for _ in range(sub):  # midpoint steps
            rot_m = rot @ expm_so3(omega_body * h / 2)
            qm = q + 0.5 * h * _contact_rates(kin, q, rot, omega_body, v)
            q = q + h * _contact_rates(kin, qm, rot_m, omega_body, v + 0.5 * h * accel_world)
            rot = rot @ expm_so3(omega_body * h)
            v = v + h * accel_world
    return out


def _no_gyro_delay(est_cls, kin):
    """The synthetic gyro has no lag: the estimator without the gyro extrapolation."""
    return est_cls(EstimatorConfig().replace(input={"gyro_delay": 0.0}), kinematics=kin)


@pytest.mark.parametrize("omega", [(0.0, 0.8, 0.0), (0.6, 0.0, 0.5), (0.4, -0.6, 0.8)])
def test_pure_rotation_needs_omega_cross_r(est, kin, omega):
    """Feet on the ground, base rotating in place: each stance leg's velocity is 0; without
    ω × r it would read R(ω × r), whose mean over the legs is ω × r̄ (r̄ ≈ 0.54 m below the
    trunk): ≥ 0.25 m/s here, so the bound below fails if the term is missing. (Pure yaw would
    not catch it: the feet's ω × r cancel in the mean.)"""
    omega = np.asarray(omega)
    states = [s for s, _ in _stance_motion(kin, omega)]
    for s in states:
        m = LegOdometry(kin, robot.FOOT_RADIUS).measure(s)
        missing = (m.foot_body @ skew(omega).T) @ m.rot.T  # what each leg would add without ω × r
        assert np.linalg.norm(missing.mean(axis=0)) > 0.25
    est = _no_gyro_delay(type(est), kin)
    est.reset(states[0])
    worst = 0.0
    for s in states:
        e = est.update(s, DT, None)
        assert e.valid, e.reason
        worst = max(worst, np.abs(e.velocity_world).max())
    assert worst < 0.02, worst


def test_rolling_feet_contact_point_not_centre(est, kin):
    """Base accelerating forward (2 m/s², to 0.8 m/s) over four rolling feet: a leg's velocity
    measurement is the base velocity to < 5 mm/s. The feet's centres move in stance (the shank
    turns, the sphere rolls): taking the centre as the still point would be off by ω_f × ρ,
    > 0.02 m/s here (checked; the estimate is then off by ≥ 0.05 m/s). The KF also moves its
    foot states with the rolling centre: held still they pull the velocity off by ≈ 5 mm/s,
    which the 2 mm/s bound catches (exact: ≈ 1e-4)."""
    motion = _stance_motion(kin, np.zeros(3), accel_world=(2.0, 0.0, 0.0), seconds=0.4)
    odo = LegOdometry(kin, robot.FOOT_RADIUS)
    est = _no_gyro_delay(type(est), kin)
    est.reset(motion[0][0])
    worst = 0.0
    for k, (s, v_true) in enumerate(motion[1:], start=1):
        m = odo.measure(s)
        np.testing.assert_allclose(m.velocity_world, np.tile(v_true, (4, 1)), atol=5e-3)
        _, jac = kin.foot_frame_kinematics_body(s.q)
        centre = -(jac[:, :3] @ s.dq) @ m.rot.T  # base velocity if the foot centre were the still point
        if k > 20:
            assert np.abs(centre - v_true).max(axis=1).min() > 0.02
        e = est.update(s, DT, None)
        assert e.valid, e.reason
        worst = max(worst, float(np.abs(e.velocity_world - v_true).max()))
    assert worst < 0.002, worst


def test_foot_frame_jacobians_match_mujoco(kin):
    """The Jacobians the leg odometry uses (foot-centre linear rows, shank angular rows, body
    frame) against MuJoCo's site Jacobians at random poses (the rolling test's motion is built
    with the same Jacobians, so it cannot catch a wrong angular part by itself)."""
    import mujoco

    m = robot.load_mujoco(scene=False)
    d = mujoco.MjData(m)
    iq, iv = robot.qpos_indices(m), robot.dof_indices(m)
    rng = np.random.default_rng(2)
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    for _ in range(20):
        q = rng.uniform(robot.JOINT_LOWER, robot.JOINT_UPPER)
        quat = rng.normal(size=4)
        d.qpos[3:7], d.qpos[iq] = quat / np.linalg.norm(quat), q
        mujoco.mj_forward(m, d)
        rot = d.xmat[m.body(robot.TRUNK_BODY).id].reshape(3, 3)
        p, jac = kin.foot_frame_kinematics_body(q)
        for leg, site in enumerate(robot.FOOT_SITES):
            sid = m.site(site).id
            mujoco.mj_jacSite(m, d, jacp, jacr, sid)
            np.testing.assert_allclose(p[leg], rot.T @ (d.site_xpos[sid] - d.qpos[0:3]), atol=1e-9)
            np.testing.assert_allclose(jac[leg, :3], rot.T @ jacp[:, iv], atol=1e-9)
            np.testing.assert_allclose(jac[leg, 3:], rot.T @ jacr[:, iv], atol=1e-9)


@pytest.mark.parametrize("gate", [0.1, 0.0])
def test_slip_gate_weights_a_sliding_foot_down(kin, gate):
    """Standing still, then the RH foot slides at 0.5 m/s (its joints move, the others hold) while
    its contact cues still say stance: the slip gate (default 0.1 m/s) weights that leg down and
    the velocity stays < 5 mm/s; without the gate (0) the slide pulls it off by > 0.05 m/s."""
    est = LinearKalmanEstimator(EstimatorConfig().replace(kalman={"slip_gate": gate}), kinematics=kin)
    for k in range(100):
        est.update(standing_reading(kin, stamp=k * DT), DT, None)
    _, jac = kin.foot_frame_kinematics_body(robot.NOMINAL_POSE)
    dq = np.zeros(12)
    dq[0:3] = np.linalg.solve(jac[0, :3, 0:3], [0.5, 0.0, 0.0])  # the foot moves at +0.5 m/s (body x)
    worst = 0.0
    for k in range(20):
        e = est.update(standing_reading(kin, stamp=(100 + k) * DT, dq=dq), DT, None)
        assert e.valid, e.reason
        worst = max(worst, float(np.abs(e.velocity_world).max()))
    if gate:
        assert worst < 0.005 and e.trust[0] < 0.2 and (e.trust[1:] > 0.9).all(), (worst, e.trust)
    else:
        assert worst > 0.05, worst


def test_gyro_delay_extrapolates_the_gyro(kin):
    """An IMU whose gyro is the mean over the last period lags by dt/2: with gyro_delay = dt/2
    a ramp ω(t) = α t, read as α (t − dt/2), comes back as α t; the first reading is taken as is."""
    odo = LegOdometry(kin, robot.FOOT_RADIUS, gyro_delay=DT / 2)
    alpha = np.array([3.0, -2.0, 1.0])
    assert np.array_equal(odo.aligned_gyro(alpha * (0.0 - DT / 2), DT), alpha * -DT / 2)
    for t in (DT, 2 * DT, 3 * DT):
        np.testing.assert_allclose(odo.aligned_gyro(alpha * (t - DT / 2), DT), alpha * t, atol=1e-12)
    odo.reset()
    np.testing.assert_allclose(odo.aligned_gyro(alpha, DT), alpha)


# --- standing still in MuJoCo ----------------------------------------------------------------
def test_standing_still_in_mujoco():
    """Stand pose under joint PD (1 kHz), estimators at 100 Hz with IMU noise and bias:
    after 1.5 s of settling, |v| ≈ 0 and height ≈ truth ≈ nominal (bounds below)."""
    from sim2sim.estimator_eval import ScriptedTrot, evaluate
    from hound_deploy.gait import PRESETS

    hold = ScriptedTrot(gait=PRESETS["trot"], lift=0.0, sweep=0.0, name="hold_nominal")
    r = evaluate(hold, duration=4.0, command=(0.0, 0.0, 0.0), seed=3, settle=1.5)
    tr = r["trace"]
    keep = tr["time"] >= 1.5
    nominal = robot.FOOT_RADIUS - Kinematics().foot_positions_body(robot.NOMINAL_POSE)[:, 2].mean()
    assert abs(tr["t_height"][keep].mean() - nominal) < 0.03  # the robot itself sags ~2 cm under PD
    for name, e in r["estimators"].items():
        v = tr[f"{name}/vel_body"][keep]
        h = tr[f"{name}/height"][keep]
        assert e["invalid_fraction"] == 0.0, name
        assert e["velocity_rmse"] < 0.03 and np.abs(v).max() < 0.06, (name, e["velocity_rmse"], np.abs(v).max())
        assert e["height_rmse"] < 0.006, (name, e["height_rmse"])  # foot-sphere penetration ~3 mm
        assert np.abs(h - nominal).max() < 0.03, name
        assert e["contact"]["f1"] == 1.0


# --- bad input -------------------------------------------------------------------------------
def _faults(kin, stamp):
    s = lambda **kw: standing_reading(kin, stamp=stamp, **kw)  # noqa: E731
    nan12 = np.full(12, np.nan)
    return {
        "nan q": (s(q=nan12), "motors"),
        "nan dq": (s(dq=nan12), "motors"),
        "inf tau": (s(tau=np.full(12, np.inf)), "motors"),
        "missing q": (s(q=None), "motors"),
        "short dq": (s(dq=np.zeros(5)), "motors"),
        "stale motor": (s(motor_stale=np.eye(12, dtype=bool)[4]), "stale"),
        "nan quat": (s(quat_wxyz=np.full(4, np.nan)), "imu"),
        "zero quat": (s(quat_wxyz=np.zeros(4)), "imu"),
        "nan gyro": (s(gyro=np.array([0.0, np.nan, 0.0])), "imu"),
        "missing accel": (s(accel=None), "imu"),
        "huge accel": (s(accel=np.array([0, 0, 1e4])), "imu"),
        "imu not fresh": (s(imu_fresh=False), "imu"),
    }


@pytest.mark.parametrize("fault", list(_faults(Kinematics(), 0.0)))
def test_bad_input_marks_invalid_and_recovers(est, kin, fault):
    t = 0.0
    for _ in range(30):
        e = est.update(standing_reading(kin, stamp=t), DT, None)
        t += DT
    assert e.valid
    for _ in range(20):  # 0.2 s of bad readings
        bad, word = _faults(kin, t)[fault]
        e = est.update(bad, DT, None)
        t += DT
        assert not e.valid and word in e.reason, (fault, e.reason)
        for a in (e.velocity_world, e.velocity_body, e.position):
            assert np.isfinite(a).all(), fault
        if isinstance(est, LinearKalmanEstimator):
            assert est.kf.x.shape == (21, 1) and np.isfinite(est.kf.x).all() and np.isfinite(est.kf.P).all()
    for k in range(10):
        e = est.update(standing_reading(kin, stamp=t), DT, None)
        t += DT
    assert e.valid, e.reason
    assert np.abs(e.velocity_world).max() < 0.02 and e.height == pytest.approx(
        robot.FOOT_RADIUS - kin.foot_positions_body(robot.NOMINAL_POSE)[:, 2].mean(), abs=0.01)


def test_long_imu_outage_grows_uncertainty_then_recovers(kin):
    est = LinearKalmanEstimator(kinematics=kin)
    for k in range(100):  # 1 s standing: the velocity std settles
        std0 = est.update(standing_reading(kin), DT, None).velocity_std.max()
    for k in range(200):  # 2 s without an IMU
        e = est.update(standing_reading(kin, imu_fresh=False), DT, None)
    assert not e.valid and e.velocity_std.max() > 5 * std0 and "velocity std" in e.reason
    for k in range(30):
        e = est.update(standing_reading(kin), DT, None)
    assert e.valid and np.abs(e.velocity_world).max() < 0.01


def test_bad_dt_and_uninitialised(kin):
    est = LinearKalmanEstimator(kinematics=kin)
    e = est.update(standing_reading(kin, q=np.full(12, np.nan)), DT, None)
    assert not e.valid and "not initialised" in e.reason
    assert est.update(standing_reading(kin), DT, None).valid
    x = est.kf.x.copy()
    for dt in (0.0, -0.01, float("nan"), None):
        e = est.update(standing_reading(kin), dt, None)
        assert not e.valid and "dt" in e.reason
    np.testing.assert_array_equal(est.kf.x, x)  # nothing done
    e = est.update(standing_reading(kin), 0.2, None)
    assert not e.valid and "exceeds" in e.reason
    # the 0.19 s beyond one accelerometer reading's span count as unknown acceleration (the
    # velocity std grew), and the stance legs pull the horizontal velocity back at the next tick
    assert np.sqrt(np.diag(e.velocity_covariance)).max() > 0.3
    assert est.update(standing_reading(kin), DT, None).valid


def test_missed_reply_distrusts_only_that_leg(kin):
    est = LinearKalmanEstimator(kinematics=kin)
    for _ in range(10):
        est.update(standing_reading(kin), DT, None)
    fresh = np.ones(12, bool)
    fresh[7] = False  # RF_hip missed one reply
    e = est.update(standing_reading(kin, motor_fresh=fresh), DT, None)
    assert e.valid and e.trust[2] == 0.0 and (e.trust[[0, 1, 3]] > 0.9).all()


def test_no_torch_in_the_estimator():
    code = "import sys, hound_deploy.estimation; sys.exit('torch' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_a_skipped_reading_propagates_its_acceleration(kin):
    """``propagate`` (a reading an estimator process that fell behind has no time for) integrates
    the reading's acceleration: a robot accelerating at 2 m/s² for five skipped readings reads the
    velocity it reached, where summing their dt into the next update would lose four of them."""
    est = LinearKalmanEstimator(kinematics=kin)
    for _ in range(100):
        est.update(standing_reading(kin), DT, None)
    push = standing_reading(kin)
    push.accel = push.accel + np.array([2.0, 0.0, 0.0])  # specific force: +2 m/s² forward, legs not yet telling
    v0 = est.kf.x[3, 0]
    assert [est.propagate(push, DT) for _ in range(5)] == [0.0] * 5
    assert est.kf.x[3, 0] - v0 == pytest.approx(5 * DT * 2.0, rel=0.05)
    fresh = LinearKalmanEstimator(kinematics=kin)
    assert fresh.propagate(push, DT) == DT  # not started: the dt is left to the next update
