"""Relaxed log barrier (eq. 1), R_barrier (eq. 2) over Table I, the gait term."""

import math

import numpy as np
import pytest

from hound_deploy.gait import PRESETS, GaitClock
from trainer.config import BIPED_BARRIERS, GAIT_BOUNDS, QUADRUPED_BARRIERS, BarrierTerm, bind_gait_bounds, get_task

QUADRUPED = bind_gait_bounds(QUADRUPED_BARRIERS, PRESETS["trot"])
BIPED = bind_gait_bounds(BIPED_BARRIERS, PRESETS["biped"])
from trainer.rewards import barrier_reward, relaxed_log_barrier, standard_reward
from trainer.config import StandardRewardConfig


@pytest.mark.parametrize("delta", [0.01, 0.1, 2.0])
def test_barrier_continuous_with_continuous_slope_at_delta(delta):
    eps = 1e-7 * delta
    below, at, above = relaxed_log_barrier(np.array([delta - eps, delta, delta + eps]), delta)
    assert abs(above - below) < 1e-5
    assert at == pytest.approx(math.log(delta))
    h = 1e-6 * delta
    slope_below = (relaxed_log_barrier(delta - h, delta) - relaxed_log_barrier(delta - 2 * h, delta)) / h
    slope_above = (relaxed_log_barrier(delta + 2 * h, delta) - relaxed_log_barrier(delta + h, delta)) / h
    assert slope_below == pytest.approx(1 / delta, rel=1e-3)
    assert slope_above == pytest.approx(1 / delta, rel=1e-3)


def test_barrier_is_log_above_delta_and_finite_below_zero():
    z = np.array([0.2, 0.5, 1.0, 3.0])
    np.testing.assert_allclose(relaxed_log_barrier(z, 0.1), np.log(z))
    neg = relaxed_log_barrier(np.array([0.0, -0.1, -10.0, -1e3]), 0.1)
    assert np.all(np.isfinite(neg))
    assert np.all(np.diff(neg) < 0)  # steeper penalty further into violation
    # the quadratic branch exactly as eq. (1)
    d, zq = 0.1, -0.3
    assert relaxed_log_barrier(zq, d) == pytest.approx(math.log(d) - 0.5 * (((zq - 2 * d) / d) ** 2 - 1))


def _value(term, where):
    lo = np.atleast_1d(term.lower).astype(float)
    hi = np.atleast_1d(term.upper).astype(float)
    width = {"gait": 4, "foot_clearance": 4, "joint_pos": 12, "joint_vel": 12}.get(term.name, 1)
    lo, hi = np.tile(lo, width // len(lo)), np.tile(hi, width // len(hi))
    return {"mid": (lo + hi) / 2, "lower": lo, "upper": hi}[where][None, :]


@pytest.mark.parametrize("table", [QUADRUPED, BIPED], ids=["quadruped", "biped"])
def test_barrier_reward_middle_beats_bounds(table):
    for term in table:
        r = {w: barrier_reward({term.name: _value(term, w)}, [term])[0][0] for w in ("mid", "lower", "upper")}
        assert r["mid"] > r["lower"] and r["mid"] > r["upper"], term.name
    mid_all = barrier_reward({t.name: _value(t, "mid") for t in table}, table)[0][0]
    low_all = barrier_reward({t.name: _value(t, "lower") for t in table}, table)[0][0]
    assert mid_all > low_all


def test_barrier_reward_alpha_weighted_sum_and_violation_rate():
    term = BarrierTerm("lin_vel_z", -0.3, 0.3, 0.2)
    c = np.array([[0.0], [0.5]])
    total, per, viol = barrier_reward({"lin_vel_z": c}, [term])
    expect = 0.1 * (relaxed_log_barrier(c[:, 0] + 0.3, 0.2) + relaxed_log_barrier(0.3 - c[:, 0], 0.2))
    np.testing.assert_allclose(total, expect)
    np.testing.assert_allclose(viol["lin_vel_z"], [0.0, 1.0])


def test_gait_term_penalises_contact_where_swing_is_enforced():
    clock = GaitClock(PRESETS["trot"], 1)
    clock.phase[:] = 0.75  # g(RH) = sin(1.5π) = -1: swing enforced for RH and RF
    state = clock.state(np.array([[1.0, 0.0, 0.0]]))
    table = [t for t in QUADRUPED if t.name == "gait"]
    contact_ok = np.array([[False, True, False, True]])
    contact_bad = np.array([[True, True, False, True]])  # RH on the ground during its enforced swing
    f_ok, _ = clock.constraints(state, contact_ok, np.full((1, 4), 0.2))
    f_bad, _ = clock.constraints(state, contact_bad, np.full((1, 4), 0.2))
    r_ok, _, v_ok = barrier_reward({"gait": f_ok}, table)
    r_bad, _, v_bad = barrier_reward({"gait": f_bad}, table)
    assert r_bad[0] < r_ok[0] - 1.0
    assert v_bad["gait"][0] > v_ok["gait"][0]


def test_standard_reward_product_form():
    cfg = StandardRewardConfig()
    z = np.zeros(2)
    r, pos, neg = standard_reward(cfg, vel_err_xy_sq=np.array([0.0, 1.0]), yaw_err_sq=z, foot_slip=z, torque_sq=z,
                                  action_smooth_sq=z, orientation_sq=z, height_diff_sq=z, foot_pos_sq=np.array([0.0, 1.0]))
    assert r[0] == pytest.approx(cfg.lin_vel_tracking + cfg.ang_vel_tracking)
    np.testing.assert_allclose(r, pos * np.exp(0.2 * neg))
    assert r[1] < r[0]


@pytest.mark.parametrize("task", ["trot", "tripod", "gallop", "biped", "steps"])
def test_gait_bounds_have_one_source(task):
    """The barrier's gait and clearance rows are the GaitSpec's bounds, whatever the task."""
    from dataclasses import replace

    t = get_task(task)
    rows = {b.name: b.lower for b in t.barrier_table}
    assert rows["gait"] == t.gait.gait_bound and rows["foot_clearance"] == t.gait.clearance_bound
    moved = replace(t, gait=replace(t.gait, gait_bound=-0.45, clearance_bound=-0.05))
    rows = {b.name: b.lower for b in moved.barrier_table}
    assert rows == {**rows, "gait": -0.45, "foot_clearance": -0.05}
    assert set(GAIT_BOUNDS) <= set(rows)


def test_a_gait_bound_written_in_the_table_is_refused():
    from dataclasses import replace

    from trainer.config import TaskConfigError

    t = get_task("trot")
    table = tuple(replace(b, lower=-0.3) if b.name == "gait" else b for b in t.barriers)
    with pytest.raises(TaskConfigError, match="set it on the GaitSpec"):
        replace(t, barriers=table).validate()


def test_no_task_trains_a_joint_into_the_supervisors_limit_approach():
    """Every task's joint_pos bounds (q - q_nom) end, relaxation included, inside the window where the
    deployed supervisor does not fault (limits less joint_limit_margin): the biped's hips are narrowed."""
    from hound_deploy import robot
    from hound_deploy.constraints import element_bounds
    from hound_deploy.supervisor import SupervisorConfig
    from trainer.config import TASKS

    margin = SupervisorConfig().joint_limit_margin
    for name in TASKS:
        task = get_task(name)
        row = next(b for b in task.barriers if b.name == "joint_pos")
        lo, hi = element_bounds(row.lower, row.upper, None, 12)
        nominal = robot.NOMINAL_POSES[task.mode]
        assert np.all(nominal + hi + row.delta <= robot.JOINT_UPPER - margin + 1e-6), name
        assert np.all(nominal + lo - row.delta >= robot.JOINT_LOWER + margin - 1e-6), name
    biped = next(b for b in BIPED_BARRIERS if b.name == "joint_pos")
    assert len(biped.upper) == 12 and biped.upper[1] < 0.3  # the hips' upper bound, per joint
