"""Fidelity models: each does what it claims."""

import dataclasses

import numpy as np
import pytest

from hound_deploy import robot
from hound_deploy.clock import SimClock
from hound_deploy.interface import JointCommand
from hw import protocol
from hw.config import load_config
from sim2sim.lockstep import FAITHFUL, IDEAL, Fidelity, LockstepRobot
from sim2sim.models import Delay, ImuNoise, MotorRegion, Quantiser, RobotStreams


def test_motor_region_is_a_speed_dependent_trapezoid():
    m = MotorRegion()
    omega = np.linspace(-120, 120, 241)
    for w in omega:
        lo, hi = m.bounds(np.full(12, w))
        tau = m.limit(np.full(12, 1e4), np.full(12, w))
        assert np.all(tau <= hi + 1e-12) and np.all(tau <= np.tile(m.tau_peak, 4))
        # the voltage bound (R/K_t) τ + ω/K_v <= V, wherever it can hold (below the no-load speed)
        r, kt, kv = np.tile(m.resistance, 4), np.tile(m.k_t, 4), np.tile(m.k_v, 4)
        ok = np.abs(w / kv) <= m.v_bus
        assert np.all((r / kt * tau + w / kv)[ok] <= m.v_bus + 1e-9)
    lo0, hi0 = m.bounds(np.zeros(12))
    lo_fast, hi_fast = m.bounds(np.full(12, 60.0))
    assert np.all(hi_fast < hi0)  # less torque available at speed, in the direction of motion


def test_motor_region_in_physics_caps_the_torque():
    clock = SimClock()
    r = LockstepRobot(clock, fixed_base=True, fidelity=Fidelity(motor_region=MotorRegion(tau_peak=(5.0, 5.0, 5.0))))
    r.start()
    r.write(JointCommand(q=robot.NOMINAL_POSE + 1.0, kp=np.full(12, 400.0), kd=np.zeros(12)))
    assert np.abs(r.physics.motor_tau).max() <= 5.0 + 1e-9


def test_delayed_observation_equals_the_true_one_d_steps_before():
    d = Delay(steps=3)
    out = []
    for k in range(10):
        d.push(k)
        out.append(d.get())
    assert out == [0, 0, 0, 0, 1, 2, 3, 4, 5, 6]
    clock = SimClock()
    ideal = LockstepRobot(clock, fixed_base=True)
    late = LockstepRobot(SimClock(), fixed_base=True, fidelity=dataclasses.replace(IDEAL, obs_delay=10))  # one tick of 1 ms steps
    cmd = JointCommand(q=robot.NOMINAL_POSE + 0.3, kp=np.full(12, 100.0), kd=np.full(12, 2.0))
    history = []
    for rb in (ideal, late):
        rb.start()
    for _ in range(5):
        history.append(ideal.read().q)
        ideal.write(cmd)
        late.write(cmd)
    np.testing.assert_allclose(late.read().q, history[-1], atol=1e-12)  # = ideal one control tick earlier


def test_quantisation_is_the_codec_round_trip():
    ranges = protocol.RangeTable(load_config().ranges)
    rng = np.random.default_rng(0)
    p, v, kp, kd, t = (rng.uniform(-1, 1, 12) * s for s in (3, 10, 0, 0, 50))
    kp, kd = np.abs(rng.normal(100, 10, 12)), np.abs(rng.normal(2, 0.5, 12))
    quantiser = Quantiser(ranges)
    q = quantiser.command(p, v, kp, kd, t)
    frames = protocol.encode_commands(p, v, kp, kd, t, ranges, clamps=protocol.ClampCounter(12))
    for a, b in zip(q, protocol.decode_commands(frames, ranges)):
        np.testing.assert_array_equal(a, b)
    ids = load_config().motor_ids
    qp, qv, qt = quantiser.reply(p, v, t)
    for k in range(12):
        rep = protocol.decode_reply(protocol.encode_reply(int(ids[k]), p[k], v[k], t[k], ranges[k]),
                                    {int(ids[k]): ranges[k]})
        assert (qp[k], qv[k], qt[k]) == pytest.approx((rep.position, rep.velocity, rep.torque), abs=1e-12)


def test_imu_noise_and_bias():
    n = ImuNoise(gyro_std=0.02, accel_std=0.1, gyro_bias_walk=0.0, accel_bias_walk=0.0, seed=1)
    g = np.array([n.apply(np.zeros(3), np.zeros(3), 0.01)[0] for _ in range(5000)])
    assert g.std() == pytest.approx(0.02, rel=0.05) and abs(g.mean()) < 0.002
    walk = ImuNoise(gyro_std=0.0, gyro_bias_walk=0.1, seed=2)
    for _ in range(1000):
        walk.apply(np.zeros(3), np.zeros(3), 0.01)
    assert np.abs(walk.gyro_bias).max() > 0.01  # a bias grew


def test_faithful_robot_still_stands():
    from hound_deploy import bundle
    from hound_deploy.controller import Controller

    clock = SimClock()
    b = bundle.load("policies/stand.pt")
    r = LockstepRobot(clock, fidelity=FAITHFUL)
    c = Controller(r, b, clock, truth=r.truth)
    res = c.run(4.0)
    assert not res.faults
    assert 0.50 <= c.truth_stats["roll_height_min_m"] and c.truth_stats["roll_height_max_m"] <= 0.66


def test_motor_region_tells_current_from_voltage_saturation():
    m = MotorRegion()
    zero, fast = np.zeros(12), np.full(12, 60.0)
    current, voltage = m.saturation(np.tile(m.tau_peak, 4), zero)  # peak torque at standstill
    assert current.all() and not voltage.any()
    _, hi = m.bounds(fast)
    current, voltage = m.saturation(hi, fast)  # the back-EMF edge at speed, below the peak
    assert voltage.all() and not current.any()
    current, voltage = m.saturation(0.5 * hi, fast)
    assert not current.any() and not voltage.any()


def test_the_gyro_lag_is_its_time_constant_at_any_sample_rate():
    """``GyroLag``: a 1.5 Hz rotation comes out ``tau`` late at the lockstep's 1 kHz and the
    simulated IMU's 500 Hz alike (exact for readings that ramp between samples)."""
    from sim2sim.models import GyroLag

    for dt in (0.001, 0.002):
        t = np.arange(0.0, 4.0, dt)
        x = np.sin(2 * np.pi * 1.5 * t)[:, None] * np.ones(3)
        half = len(t) // 2
        lag = GyroLag(0.004)  # in two calls: the state carries over
        y = np.concatenate([lag(x[:half], dt), lag(x[half:], dt)])
        shifts = np.arange(0.0, 0.008, 0.0001)
        err = [np.mean((y[half:, 0] - np.sin(2 * np.pi * 1.5 * (t[half:] - s))) ** 2) for s in shifts]
        assert shifts[int(np.argmin(err))] == pytest.approx(0.004, abs=2e-4)
    assert GyroLag(0.0)(x, 0.001) is x  # none: the readings as they are


def test_a_robots_stream_is_its_seeds_across_blocks_and_draw_kinds():
    """Row i of every draw is robot i's own stream: the same as a batch of that robot alone, past
    the draw-ahead blocks' refills, whatever the other kinds drawn between; the values keep their
    distributions."""
    def draws(streams: RobotStreams, n: int) -> list[np.ndarray]:
        out = []
        for _ in range(700):  # 700 × 13 uniforms and normals: past two 4096-value blocks
            out += [streams.normal(0.0, 2.0, (n, 12)), streams.integers(3, 6, (n,)), streams.random((n,))]
        return out

    both, alone = draws(RobotStreams([11, 22]), 2), draws(RobotStreams([22]), 1)
    assert all(np.array_equal(a[1], b[0]) for a, b in zip(both, alone))
    assert not np.array_equal(both[0][0], both[0][1])  # two seeds, two streams
    normal, ints, unif = (np.concatenate([x.ravel() for x in both[k::3]]) for k in range(3))
    assert abs(normal.mean()) < 0.05 and abs(normal.std() - 2.0) < 0.05
    assert set(ints.tolist()) == {3, 4, 5}
    assert unif.min() >= 0.0 and unif.max() < 1.0 and abs(unif.mean() - 0.5) < 0.03
    with pytest.raises(ValueError):
        RobotStreams([1, 2]).normal(0.0, 1.0, (3, 2))
