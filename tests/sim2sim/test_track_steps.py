"""Velocity tracking and step climbing: the measures on runs whose answer is known."""

import numpy as np
import pytest

from sim2sim.lockstep import IDEAL
from sim2sim.steps import max_height, run_trial
from sim2sim.track import CommandRanges, TrackConfig, episode_seed, run_episode


def test_a_standing_robot_misses_the_command_by_the_command():
    r = run_episode("policies/stand.pt", (0.5, -0.2, 0.3), IDEAL, seed=0, duration=2.0)
    assert r["survived"] and r["measured_s"] == pytest.approx(1.0, abs=0.02)
    assert r["error"]["vx"] == pytest.approx(0.5, abs=0.01)
    assert r["error"]["vy"] == pytest.approx(0.2, abs=0.01)
    assert r["error"]["wz"] == pytest.approx(0.3, abs=0.01)
    assert r["cost_of_transport"] is None  # it did not travel
    assert r["torque_limit_time"] == 0.0 and r["speed_limit_time"] == 0.0


def test_a_walking_robot_has_a_cost_of_transport():
    r = run_episode("policies/trot.pt", (0.5, 0.0, 0.0), IDEAL, seed=0, duration=3.0)
    assert r["survived"] and r["distance_m"] > 0.5
    assert 0.05 < r["cost_of_transport"] < 5.0
    assert r["error"]["vx"] < 0.4  # it walks, unlike the stand policy (0.5)


def test_commands_come_from_the_seed_and_stay_in_range():
    ranges = CommandRanges(vx=(0.0, 1.0), vy=(-0.1, 0.1), wz=(0.2, 0.3))
    a = [ranges.sample(np.random.default_rng(episode_seed(0, i))) for i in range(50)]
    b = [ranges.sample(np.random.default_rng(episode_seed(0, i))) for i in range(50)]
    assert a == b and len(set(a)) == 50
    c = np.array(a)
    assert c[:, 0].min() >= 0 and c[:, 0].max() <= 1 and np.abs(c[:, 1]).max() <= 0.1 and c[:, 2].min() >= 0.2
    with pytest.raises(ValueError):
        CommandRanges(vx=(1.0, 0.0))
    with pytest.raises(ValueError):
        TrackConfig(episodes=0)


def test_max_height_is_the_highest_rise_above_half_success():
    def trials(rates):
        return [{"speed": 0.5, "rise": h, "success": k < round(4 * r)} for h, r in rates.items() for k in range(4)]

    assert max_height(trials({0.05: 1.0, 0.1: 0.75, 0.15: 0.5, 0.2: 0.25}))[0.5]["max_height"] == 0.1  # 50 % is not > 50 %
    assert max_height(trials({0.05: 1.0, 0.1: 0.25, 0.2: 0.75}))[0.5]["max_height"] == 0.2  # highest, not first failure
    assert max_height(trials({0.05: 0.5}))[0.5]["max_height"] is None


def test_a_standing_robot_climbs_no_step():
    r = run_trial("policies/stand.pt", 0.1, 0.5, IDEAL, seed=1, time_limit=3.0)
    assert not r["success"] and r["outcome"] == "time limit" and r["steps_climbed"] == 0


def test_a_walking_robot_crosses_a_flat_course():
    r = run_trial("policies/trot.pt", 0.0, 0.6, IDEAL, seed=1, time_limit=16.0)
    assert r["success"] and r["outcome"] == "climbed" and r["steps_climbed"] == 3 and r["time_s"] < 14.0
