"""Benchmark: lockstep speed of the full evaluation stack against the bare script users write,
and batched evaluation throughput.

    python benchmarks/bench_lockstep.py                        # policies/trot.pt, 20 s + 16 episodes × 5 s
    python benchmarks/bench_lockstep.py --policy P --duration 20 --episodes 16 --episode-s 5 --json out.json

1. Lockstep speed (× real time) on one core (this process pinned to one CPU), side by side in this
   process: the **bare peer**, a deploy_mujoco-style loop (one ``mj_step`` at a time, joint PD in
   Python, the policy every control period on the bundle's observation of the true state, no
   viewer, no models: the public sim2sim pattern), then the deploy ``Controller`` with the state
   estimator and the policy on a FAITHFUL ``LockstepRobot`` (motor region, CAN quantisation,
   latency with jitter and drops, IMU and encoder noise), the same without the estimator, the
   IDEAL robot, and the faithful robot with the drivers' per-step reference law, walking at
   0.5 m/s; each with its ratio to the bare peer. Per-tick stage medians (read, estimate, policy,
   supervise, write = one control period of physics + models); each configuration runs
   ``--repeats`` times and the fastest (least disturbed) is shown.
2. Throughput: velocity-tracking batteries (``sim2sim.track``: faithful + estimator, faithful,
   ideal) of ``--episodes`` episodes × ``--episode-s`` s on the local process pool (2 workers), as
   episodes per minute and simulated seconds per wall second, with and without the pool's start-up
   (its processes started, imports, bundle; measured on its own), and the time a 1000-episode × 20 s battery would
   take, EXTRAPOLATED from the measured steady rate plus one start-up (said so).
3. Batched (``sim2sim.batch_loop``: many robots per MuJoCo call, one policy call per tick): one
   run of ``--batch`` faithful robots walking at 0.5 m/s on one core, as robot-seconds per wall
   second and its ratio to the bare peer (the same core, the same process); then the tracking
   battery of ``--battery-episodes`` episodes × 20 s, faithful, on the 2-worker pool with batched
   runs, MEASURED from start to end (start-up included), and the same battery's ideal
   half. ``--only batched`` runs the bare peer and this part; ``--only lockstep`` part 1 alone.

Targets (issue 18): faithful + estimator ≥ 1.0× the bare peer and ≥ 25× real time on one core;
ideal ≥ 2× the bare peer. Other processes show up in every figure: the load average and the CPU
model are printed.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import mujoco
import numpy as np

from hound_deploy import robot
from hound_deploy.commands import CommandSchedule
from hound_deploy.controller import STAGES
from hound_deploy.gait import GaitClock
from hound_deploy.kinematics import Kinematics
from hound_deploy.observation import ObservationBuilder, raw_inputs
from sim2sim import track
from sim2sim.episode import REFERENCE_FIDELITIES, load_bundle, make_episode
from sim2sim.lockstep import FAITHFUL, IDEAL
from sim2sim.sweep import BATCH_ROBOTS, Runner, run_all

from host import describe  # noqa: E402  (benchmarks/host.py, beside this script)
from hound_deploy.realtime import cpu_model  # noqa: E402

LOCKSTEP_TARGET = 25.0  # × real time, one core, faithful + estimator
PEER_TARGETS = {"faithful+estimator": 1.0, "ideal": 2.0}  # × the bare peer's speed
BATTERY = (1000, 20.0)  # episodes, s each
BATTERY_TARGET_MIN = 3.0
WALK = 0.5  # m/s


def bare_peer(policy: str, duration: float, time_physics: bool = False) -> dict:
    """× real time of the public sim2sim script's loop (module docstring), walking at ``WALK``;
    ``time_physics``: also the wall time inside ``mj_step`` (a separate run: the timer's own cost
    stays out of the peer's figure)."""
    b = load_bundle(policy)
    man = b.manifest
    m = robot.load_mujoco()
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("nominal").id)
    mujoco.mj_forward(m, d)
    iq, iv, ia = robot.qpos_indices(m), robot.dof_indices(m), robot.actuator_indices(m)
    gyro = m.sensor_adr[m.sensor("imu_gyro").id] + np.arange(3)
    kin, obs, gait = Kinematics(), ObservationBuilder(man.observation_terms), GaitClock(man.gait)
    command = np.array([[WALK, 0.0, 0.0]])
    prev_action, target = np.zeros((1, 12)), man.default_pose.copy()
    steps = int(round(man.control_period / m.opt.timestep))
    ticks = int(round(duration / man.control_period))
    physics = 0.0
    t0 = time.perf_counter()
    for _ in range(ticks):
        q, dq = d.qpos[iq], d.qvel[iv]
        g = gait.step(man.control_period, command)
        raw = raw_inputs(quat_wxyz=d.qpos[3:7][None], gyro=d.sensordata[gyro][None], q=q[None], dq=dq[None],
                         q_target_prev=target[None], foot_pos_body=kin.foot_positions_body(q)[None],
                         prev_action=prev_action, command=command, cyclic=g.cyclic, stand=g.stand,
                         nominal_pose=man.default_pose)
        prev_action = b.act(obs.build(raw))
        target = man.joint_targets(prev_action)[0]
        for _ in range(steps):
            d.ctrl[ia] = man.kp * (target - d.qpos[iq]) - man.kd * d.qvel[iv]
            if time_physics:
                ts = time.perf_counter()
                mujoco.mj_step(m, d)
                physics += time.perf_counter() - ts
            else:
                mujoco.mj_step(m, d)
    wall = time.perf_counter() - t0
    out = {"sim_s": ticks * man.control_period, "wall_s": wall, "x_real_time": ticks * man.control_period / wall,
           "ms_per_tick": wall / ticks * 1e3, "physics_dt_ms": m.opt.timestep * 1e3, "upright_at_end": bool(d.qpos[2] > 0.3)}
    return out | ({"physics_s": physics, "physics_ms_per_tick": physics / ticks * 1e3} if time_physics else {})


def lockstep_speed(policy: str, duration: float, fidelity, estimator: bool) -> dict:
    """× real time of one episode (stand-up, then 0.5 m/s), and the per-tick stage medians [ms]."""
    ep = make_episode(policy, duration, fidelity, estimator=estimator)
    t0, c0 = time.perf_counter(), time.process_time()
    res = ep.controller.run(duration, CommandSchedule(np.array([0.0, 2.0]), np.array([[0, 0, 0], [WALK, 0, 0]])),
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
    """Wall seconds for a fresh process pool to be ready to run episodes (processes, imports, bundle)."""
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


def batched_speed(policy: str, duration: float, robots: int) -> dict:
    """Robot-seconds per wall second of one batched faithful run on this process's core (nthread 1)."""
    commands = [(WALK, 0.0, 0.0)] * robots
    t0, c0 = time.perf_counter(), time.process_time()
    results = track.run_batch(policy, commands, FAITHFUL, list(range(0, 4 * robots, 4)), duration - track.WARMUP, nthread=1)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    sim = robots * duration
    return {"robots": robots, "sim_s": sim, "wall_s": wall, "x_real_time": sim / wall, "x_real_time_cpu": sim / cpu,
            "survival": float(np.mean([r["survived"] for r in results]))}


def battery_time(policy: str, episodes: int, fidelity: str, workers: int, robots: int) -> dict:
    """A measured tracking battery (20 s episodes) on the pool with batched runs."""
    config = track.TrackConfig(episodes=episodes, duration=BATTERY[1])
    t0 = time.perf_counter()
    rows = track.battery([track.Condition(policy, fidelity)], config, Runner(workers=workers, batch=robots))
    wall = time.perf_counter() - t0
    return {"fidelity": fidelity, "episodes": episodes, "episode_s": BATTERY[1], "robots_a_run": robots,
            "workers": workers, "wall_min": wall / 60, "survival": rows[0]["survival"],
            "vx_error": rows[0]["error"]["vx"]["mean"] if rows[0]["error"]["vx"] else None}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--policy", default="policies/trot.pt")
    ap.add_argument("--duration", type=float, default=20.0, help="simulated s of the lockstep runs")
    ap.add_argument("--repeats", type=int, default=2, help="lockstep runs per configuration (the best is shown)")
    ap.add_argument("--episodes", type=int, default=16, help="episodes of the throughput run")
    ap.add_argument("--episode-s", type=float, default=5.0, help="command seconds per throughput episode")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--batch", type=int, default=BATCH_ROBOTS, help="robots of the batched runs")
    ap.add_argument("--battery-episodes", type=int, default=BATTERY[0], help="episodes of the measured battery")
    ap.add_argument("--only", choices=("batched", "lockstep"), default=None,
                    help="the bare peer and the batched part (part 3) or the lockstep runs (part 1) only")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    print(host := describe())
    cpu = sorted(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpu[-1]})  # one core for the lockstep runs
    out = {"policy": args.policy, "cpu": cpu_model(), "host": host, "load_before": os.getloadavg(), "lockstep": {}}
    peers = [bare_peer(args.policy, args.duration) for _ in range(args.repeats)]
    peer = out["bare_peer"] = max(peers, key=lambda x: x["x_real_time"])
    print(f"bare peer (mj_step by step, joint PD in Python, policy every period): {peer['x_real_time']:5.1f}x real "
          f"time (best of {args.repeats}: {', '.join(f'{x:.1f}' for x in [p['x_real_time'] for p in peers])}) over "
          f"{peer['sim_s']:.0f} s{'' if peer['upright_at_end'] else ' (it fell: no stand-up, no supervisor)'}")
    floor = out["physics_floor"] = bare_peer(args.policy, args.duration, time_physics=True)
    ceiling = floor["sim_s"] / floor["physics_s"]
    floor["x_real_time_ceiling"], floor["x_bare_peer_ceiling"] = ceiling, ceiling / peer["x_real_time"]
    print(f"  of which MuJoCo's own mj_step (timed in a second run): {floor['physics_ms_per_tick']:.3f} ms of "
          f"{peer['ms_per_tick']:.3f} ms a tick: any loop on this model at its "
          f"{floor['physics_dt_ms']:g} ms step runs at most {ceiling:.1f}x real time = {floor['x_bare_peer_ceiling']:.2f}x the bare peer")
    configurations = (("faithful+estimator", FAITHFUL, True), ("faithful", FAITHFUL, False), ("ideal", IDEAL, False),
                      ("faithful-reference", REFERENCE_FIDELITIES["faithful-reference"], False))
    if args.only == "batched":
        configurations = ()
    for name, fid, est in configurations:
        runs = [lockstep_speed(args.policy, args.duration, fid, est) for _ in range(args.repeats)]
        r = out["lockstep"][name] = max(runs, key=lambda x: x["x_real_time"])  # the least disturbed run
        r["x_real_time_all"] = [x["x_real_time"] for x in runs]
        r["x_bare_peer"] = r["x_real_time"] / peer["x_real_time"]
        st = r["stage_median_ms"]
        print(f"lockstep {name:18s}: {r['x_real_time']:5.1f}x real time = {r['x_bare_peer']:.2f}x the bare peer "
              f"(wall; best of {args.repeats}: {', '.join(f'{x:.1f}' for x in r['x_real_time_all'])}), "
              f"{r['x_real_time_cpu']:5.1f}x (process CPU) over {r['sim_s']:.0f} s; per tick [ms] read {st['read']:.2f} "
              f"estimate {st['estimate']:.2f} policy {st['policy']:.2f} supervise {st['supervise']:.2f} write+physics "
              f"{st['write']:.2f}, outside the stages {r['other_ms_per_tick']:.2f}"
              + (f"; faults {r['faults']}" if r["faults"] else ""))
    if args.only != "lockstep":
        batched(args, out, peer)
    if args.only == "batched":
        return _finish(args, out)
    full = out["lockstep"]["faithful+estimator"]["x_real_time"]
    print(f"  faithful+estimator vs target {LOCKSTEP_TARGET:g}x real time: {full / LOCKSTEP_TARGET:.2f} of target "
          f"({'met' if full >= LOCKSTEP_TARGET else 'NOT met'})")
    for name, target in PEER_TARGETS.items():
        x = out["lockstep"][name]["x_bare_peer"]
        print(f"  {name} vs target {target:g}x the bare peer: {x:.2f}x ({'met' if x >= target else 'NOT met'})")
    os.sched_setaffinity(0, set(cpu))
    if args.only == "lockstep":
        return _finish(args, out)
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
    _finish(args, out)


def batched(args, out: dict, peer: dict) -> None:
    """Part 3 of the module docstring; the one-core run while this process is still pinned."""
    r = out["batched_one_core"] = batched_speed(args.policy, args.duration, args.batch)
    r["x_bare_peer"] = r["x_real_time"] / peer["x_real_time"]
    print(f"batched faithful, {r['robots']} robots on one core: {r['x_real_time']:5.1f}x real time per core "
          f"(robot-s per wall s) = {r['x_bare_peer']:.2f}x the bare peer over {r['sim_s'] / r['robots']:.0f} s each "
          f"(survival {r['survival']:.0%})")
    cpu = sorted(os.sched_getaffinity(0))
    os.sched_setaffinity(0, set(range(os.cpu_count() or 1)))
    out["battery_measured"] = []
    for fidelity in ("faithful", "ideal"):
        b = battery_time(args.policy, args.battery_episodes, fidelity, args.workers, args.batch)
        out["battery_measured"].append(b)
        print(f"battery {fidelity:8s} MEASURED: {b['episodes']} episodes x ({track.WARMUP:g} + {b['episode_s']:g}) s, "
              f"{b['robots_a_run']} robots a run on {b['workers']} workers: {b['wall_min']:.2f} min vs target "
              f"{BATTERY_TARGET_MIN:g} min ({'met' if b['wall_min'] <= BATTERY_TARGET_MIN else 'NOT met'}); survival "
              f"{b['survival']:.1%}, mean |e_vx| {b['vx_error']:.3f} m/s")
    os.sched_setaffinity(0, set(cpu))


def _finish(args, out: dict) -> None:
    out["load_after"] = os.getloadavg()
    print(f"load average after: {out['load_after']}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
