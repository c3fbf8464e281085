"""Sweeps: the same episodes give the same numbers in-process, on the process pool and on Ray."""

from pathlib import Path

import pytest

from sim2sim.lockstep import FAITHFUL
from sim2sim.sweep import Runner, group_runs, run_all
from sim2sim.track import run_episode

POLICY = str(Path("policies/stand.pt").resolve())  # Ray workers need not share our working directory
TASKS = [{"policy": POLICY, "command": (0.3, 0.0, 0.2), "fidelity": FAITHFUL, "seed": s, "duration": 1.5}
         for s in (0, 4)]


@pytest.fixture(scope="module")
def serial():
    out = run_all(run_episode, TASKS, Runner(workers=1))
    assert out[0]["error"] != out[1]["error"]  # the seed matters (noise, jitter, drops): the check below can fail
    return out


def test_process_pool_equals_serial(serial):
    assert run_all(run_episode, TASKS, Runner(workers=2)) == serial


def test_ray_equals_process_pool(serial):
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        assert run_all(run_episode, TASKS, Runner(ray_address="local")) == serial
    finally:
        ray.shutdown()


def test_runner_needs_a_worker():
    with pytest.raises(ValueError):
        Runner(workers=0)


def test_runs_group_like_tasks_spread_over_the_workers_and_put_like_lengths_together():
    tasks = [{"kind": k, "t": t} for k, t in [("a", 1.0), ("a", 3.0), ("b", 2.0), ("a", 2.0), ("a", 4.0)]]
    assert group_runs(tasks, ["kind"], size=8) == [[0, 1, 3, 4], [2]]  # one run per kind, in task order
    assert group_runs(tasks, ["kind"], size=3) == [[0, 1], [3, 4], [2]]  # none over 3, near equal
    assert group_runs(tasks, ["kind"], size=8, runs=2) == [[0, 1], [3, 4], [2]]  # a run per worker where it can
    assert group_runs(tasks, ["kind"], size=8, runs=2, longest="t") == [[4, 1], [3, 0], [2]]  # the long ones together
