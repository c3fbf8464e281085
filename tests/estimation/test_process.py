"""hound_deploy.estimation.process: the estimator in a process of its own, one reading behind."""

import os
import signal
import time

import numpy as np
import pytest

from hound_deploy.estimation import default_estimator
from hound_deploy.estimation.process import ProcessEstimator
from hound_deploy.kinematics import Kinematics
from tests.estimation.helpers import standing_reading

FIELDS = ("velocity_body", "velocity_world", "position", "contact_probability", "foot_force_z", "trust",
          "velocity_covariance")


@pytest.fixture(scope="module")
def readings():
    from sim2sim.estimator_eval import ScriptedTrot, evaluate

    return evaluate(ScriptedTrot(), duration=2.0, keep_readings=True, estimators={})["readings"]


@pytest.fixture
def est():
    e = ProcessEstimator().start()
    yield e
    e.close()


def _wait_for(e: ProcessEstimator, stamp: float, timeout: float = 10.0) -> None:
    """Until the child has made the estimate of the reading stamped ``stamp``."""
    deadline = time.monotonic() + timeout
    while e.latest(stamp).stamp != stamp and time.monotonic() < deadline:
        time.sleep(0.0002)


def _same(a, b) -> None:
    assert a.stamp == b.stamp and a.valid == b.valid and a.reason == b.reason and (a.contact == b.contact).all()
    np.testing.assert_allclose(a.height, b.height, rtol=0, atol=1e-9)
    for f in FIELDS:
        np.testing.assert_allclose(getattr(a, f), getattr(b, f), rtol=0, atol=1e-9, err_msg=f)


def test_each_estimate_is_the_in_loop_one_of_the_reading_before(est, readings):
    state, gait, dt = readings[0]
    first = est.update(state, dt, gait)
    assert not first.valid and "no estimate yet" in first.reason
    ref = default_estimator()
    prev = ref.update(state, dt, gait)
    _wait_for(est, state.stamp)
    for state, gait, dt in readings[1:]:
        got = est.update(state, dt, gait)
        _same(got, prev)
        prev = ref.update(state, dt, gait)
        _wait_for(est, state.stamp)
    assert prev.valid and est.dropped == 0


def test_a_reset_reaches_the_child_in_order(est, readings):
    ref = default_estimator()
    state0 = readings[50][0]
    for state, gait, dt in readings[:50]:
        est.update(state, dt, gait)  # whatever the child made of these, a reset forgets it
    est.reset(state0)
    ref.reset(state0)
    for state, gait, dt in readings[51:60]:
        est.update(state, dt, gait)
        expect = ref.update(state, dt, gait)
        _wait_for(est, state.stamp)
    _same(est.latest(expect.stamp), expect)


def test_a_child_behind_runs_the_newest_reading(est, readings):
    for state, gait, dt in readings[:80]:  # as fast as the loop can post: the child skips some
        est.update(state, dt, gait)
    last = readings[79][0]
    deadline = time.monotonic() + 10
    while est.latest(last.stamp).stamp != last.stamp and time.monotonic() < deadline:
        time.sleep(0.001)
    e = est.latest(last.stamp)
    assert e.stamp == last.stamp  # the newest reading in full, the skipped ones propagated (IMU only)
    # valid, or uncertain for the right reason: up to ~0.8 s of readings without a leg update (a
    # loaded host's child may skip most of them: the height, IMU alone, drifts until the filter says
    # it lost track and starts again from the legs)
    assert est.dropped == 0
    assert e.valid or any(r in e.reason for r in ("tick of", "horizontal velocity std", "lost track")), e.reason


def test_a_dead_child_ages_out_into_invalid_estimates():
    kin = Kinematics()
    e = ProcessEstimator(max_age=0.05).start()
    try:
        e.update(standing_reading(kin, stamp=0.0), 0.01)
        _wait_for(e, 0.0)
        assert e.update(standing_reading(kin, stamp=0.01), 0.01).valid
        os.kill(e.pid, signal.SIGKILL)
        e.proc.wait(timeout=10)
        late = e.update(standing_reading(kin, stamp=1.0), 0.01)  # no error: the reading is simply not taken
        assert not late.valid and "behind or gone" in late.reason
    finally:
        e.close()


def test_bad_estimators_are_named():
    with pytest.raises(ValueError, match="unknown estimator 'ukf'"):
        ProcessEstimator("ukf")
    with pytest.raises(RuntimeError, match="did not start.*No such file|did not start.*EstimatorConfigError"):
        ProcessEstimator(config="/nonexistent/est.toml").start()


def test_a_write_that_never_completes_is_not_read(readings):
    from hound_deploy.estimation.process import EstimateBuffer

    buf = EstimateBuffer(EstimateBuffer.create())
    try:
        assert buf.read("linear_kf") is None  # nothing written yet
        e = default_estimator()
        state, gait, dt = readings[0]
        buf.write(e.update(state, dt, gait))
        seq, got = buf.read("linear_kf")
        assert seq == 2 and got.stamp == state.stamp
        buf.record.a[0] += 1  # a writer that died half-way
        assert buf.read("linear_kf") is None
    finally:
        buf.close()


def test_the_loop_side_of_a_process_estimator_never_imports_the_filters():
    """The parent of an estimator process needs no filterpy (it imports scipy.stats: seconds on a
    slow computer, all of it start-up), and the estimator names match their classes."""
    import subprocess
    import sys

    code = ("import sys; from hound_deploy.estimation.process import ProcessEstimator; "
            "e = ProcessEstimator('linear_kf').start(); e.close(); print(sorted(m for m in sys.modules if m.split('.')[0] in ('filterpy', 'scipy')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
    from hound_deploy.estimation import ESTIMATORS

    assert {n: c.name for n, c in ESTIMATORS.items()} == {n: n for n in ESTIMATORS}
