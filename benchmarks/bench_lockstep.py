"""Benchmark: lockstep speed of the full evaluation stack, and batched evaluation throughput.

    python benchmarks/bench_lockstep.py                        # policies/trot.pt, 20 s + 16 episodes × 5 s
    python benchmarks/bench_lockstep.py --policy P --duration 20 --episodes 16 --episode-s 5 --json out.json

1. Lockstep speed (× real time) on one core (this process pinned to one CPU): the deploy
   ``Controller`` with the state estimator and the policy on a FAITHFUL ``LockstepRobot`` (motor
   region, CAN quantisation, latency with jitter and drops, IMU and encoder noise), walking at
   0.5 m/s; then the same with the IDEAL robot and without the estimator, to show what each costs.
   Per-tick stage medians (read, estimate, policy, supervise, write = 10 physics steps + models);
   each configuration runs ``--repeats`` times and the fastest (least disturbed) is shown.
2. Throughput: velocity-tracking batteries (``sim2sim.track``: faithful + estimator, faithful,
   ideal) of ``--episodes`` episodes × ``--episode-s`` s on the local process pool (2 workers), as
   episodes per minute and simulated seconds per wall second, with and without the pool's start-up
   (spawn, imports, bundle; measured on its own), and the time a 1000-episode × 20 s battery would
   take, EXTRAPOLATED from the measured steady rate plus one start-up (said so).

Targets (issue 6): lockstep ≥ 10× real time on one core with every model on; the 1000 × 20 s
battery in ≤ 15 min on 2 cores. Other processes show up in every figure: the load average is printed.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from hound_deploy.commands import CommandSchedule
from hound_deploy.controller import STAGES
from sim2sim import track
from sim2sim.episode import make_episode
from sim2sim.lockstep import FAITHFUL, IDEAL
from sim2sim.sweep import Runner, run_all

LOCKSTEP_TARGET = 10.0  # × real time, one core
BATTERY = (1000, 20.0)  # episodes, s each
BATTERY_TARGET_MIN = 15.0


def lockstep_speed(policy: str, duration: float, fidelity, estimator: bool) -> dict:
    """× real time of one episode (stand-up, then 0.5 m/s), and the per-tick stage medians [ms]."""
    ep = make_episode(policy, duration, fidelity, estimator=estimator)
    t0, c0 = time.perf_counter(), time.process_time()
    res = ep.controller.run(duration, CommandSchedule(np.array([0.0, 2.0]), np.array([[0, 0, 0], [0.5, 0, 0]])),
                            damp_time=0.0)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    sim = res.ticks * ep.bundle.manifest.control_period
    stages = {n: float(np.median(res.stage_times[:, i]) * 1e3) for i, n in enumerate(STAGES)}
    return {"sim_s": sim, "wall_s": wall, "cpu_s": cpu, "x_real_time": sim / wall, "x_real_time_cpu": sim / cpu,
            "faults": [f["reason"] for f in res.faults], "stage_median_ms": stages,
            "other_ms_per_tick": wall / res.ticks * 1e3 - stages["tick"]}


def _start(policy: str, estimator: bool) -> int:
    """What a fresh worker does before its first episode: imports, bundle load, one set-up."""
    make_episode(policy, 1.0, estimator=estimator)
    return os.getpid()


def pool_start_up(policy: str, workers: int, estimator: bool) -> float:
    """Wall seconds for a fresh process pool to be ready to run episodes (spawn, imports, bundle)."""
    t0 = time.perf_counter()
    run_all(_start, [{"policy": policy, "estimator": estimator}] * workers, Runner(workers=workers))
    return time.perf_counter() - t0


def throughput(policy: str, episodes: int, episode_s: float, workers: int, fidelity: str, estimator: bool) -> dict:
    """A tracking battery (one fidelity) on the process pool: rates with and without the pool's
    start-up, and the 1000-episode extrapolation (start-up once + episodes at the steady rate)."""
    start_up = pool_start_up(policy, workers, estimator)
    config = track.TrackConfig(episodes=episodes, duration=episode_s, estimator=estimator)
    t0 = time.perf_counter()
    rows = track.battery([track.Condition(policy, fidelity)], config, Runner(workers=workers))
    wall = time.perf_counter() - t0
    sim = episodes * (track.WARMUP + episode_s)
    steady = sim / max(wall - start_up, 1e-9)  # simulated s per wall s, all workers, pool running
    n, d = BATTERY
    return {"fidelity": fidelity, "estimator": estimator, "episodes": episodes, "episode_s": episode_s,
            "workers": workers, "wall_s": wall, "pool_start_up_s": start_up, "episodes_per_min": episodes / wall * 60,
            "sim_s_per_wall_s": sim / wall, "steady_sim_s_per_wall_s": steady,
            "battery_extrapolated_min": (start_up + n * (track.WARMUP + d) / steady) / 60,
            "survival": rows[0]["survival"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--policy", default="policies/trot.pt")
    ap.add_argument("--duration", type=float, default=20.0, help="simulated s of the lockstep runs")
    ap.add_argument("--repeats", type=int, default=2, help="lockstep runs per configuration (the best is shown)")
    ap.add_argument("--episodes", type=int, default=16, help="episodes of the throughput run")
    ap.add_argument("--episode-s", type=float, default=5.0, help="command seconds per throughput episode")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    print(f"load average before: {os.getloadavg()}, {os.cpu_count()} CPUs")
    cpu = sorted(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpu[-1]})  # one core for the lockstep runs
    out = {"policy": args.policy, "load_before": os.getloadavg(), "lockstep": {}}
    for name, fid, est in (("faithful+estimator", FAITHFUL, True), ("faithful", FAITHFUL, False),
                           ("ideal", IDEAL, False)):
        runs = [lockstep_speed(args.policy, args.duration, fid, est) for _ in range(args.repeats)]
        r = out["lockstep"][name] = max(runs, key=lambda x: x["x_real_time"])  # the least disturbed run
        r["x_real_time_all"] = [x["x_real_time"] for x in runs]
        st = r["stage_median_ms"]
        print(f"lockstep {name:18s}: {r['x_real_time']:5.1f}x real time (wall; best of {args.repeats}: "
              f"{', '.join(f'{x:.1f}' for x in r['x_real_time_all'])}), {r['x_real_time_cpu']:5.1f}x "
              f"(process CPU) over {r['sim_s']:.0f} s; per tick [ms] read {st['read']:.2f} estimate "
              f"{st['estimate']:.2f} policy {st['policy']:.2f} supervise {st['supervise']:.2f} write+physics "
              f"{st['write']:.2f}, outside the stages {r['other_ms_per_tick']:.2f}"
              + (f"; faults {r['faults']}" if r["faults"] else ""))
    full = out["lockstep"]["faithful+estimator"]["x_real_time"]
    print(f"  full stack vs target {LOCKSTEP_TARGET:g}x: {full / LOCKSTEP_TARGET:.2f} of target "
          f"({'met' if full >= LOCKSTEP_TARGET else 'NOT met'})")
    os.sched_setaffinity(0, set(cpu))
    out["throughput"] = []
    for fidelity, estimator in (("faithful", True), ("faithful", False), ("ideal", False)):
        r = throughput(args.policy, args.episodes, args.episode_s, args.workers, fidelity, estimator)
        out["throughput"].append(r)
        label = fidelity + ("+estimator" if estimator else "")
        print(f"throughput {label:18s}: {r['episodes']} episodes x ({track.WARMUP:g} + {r['episode_s']:g}) s on "
              f"{r['workers']} workers in {r['wall_s']:.1f} s: {r['episodes_per_min']:.1f} episodes/min at this "
              f"length, {r['sim_s_per_wall_s']:.1f} simulated s per wall s with the pool's start-up "
              f"({r['pool_start_up_s']:.1f} s), {r['steady_sim_s_per_wall_s']:.1f} without (survival {r['survival']:.0%})")
        n, d = BATTERY
        print(f"  {n} x {d:g} s battery EXTRAPOLATED (start-up + episodes at the steady rate): {r['battery_extrapolated_min']:.1f} min vs "
              f"target {BATTERY_TARGET_MIN:g} min ({BATTERY_TARGET_MIN / r['battery_extrapolated_min']:.2f} of the "
              f"needed rate: {'met' if r['battery_extrapolated_min'] <= BATTERY_TARGET_MIN else 'NOT met'}), "
              f"i.e. {n / r['battery_extrapolated_min']:.1f} episodes/min of {d:g} s")
    out["load_after"] = os.getloadavg()
    print(f"load average after: {out['load_after']}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
