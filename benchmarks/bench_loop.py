"""Benchmark: the 100 Hz loop against the simulated HOUND on its CAN link (``--hw sim``).

For each bundle (the stand bundle, and trot.pt when shipped), runs the real controller for
``--duration`` seconds with the absolute-deadline scheduler, then the same with a naive loop that
sleeps a full period after compute (what many public deploy scripts do), and prints per-stage
compute p50 / p99 / max, period error p50 / p99 and overruns. Targets (issue 4, 2-core machine):
tick compute p99 <= 1.0 ms (stand) / 1.5 ms (trained + estimator), period error p99 <= 0.5 ms,
zero overruns.

As ``hound-deploy``, the loop runs SCHED_FIFO with its memory locked where permitted (``--no-rt``:
the default scheduler), on a CPU of its own (``--cpu``), with the state estimator (the stand
bundle also without it: ``--estimator``) in a process of its own (``--no-estimator-process``:
inside the tick), the simulated robot in another (``--sim thread``: on threads of the loop's
process), and idle CPUs are held polling (``/dev/cpu_dma_latency`` = 0) unless
``--cpu-latency-off``. A summary table ends the run.
``benchmarks/bench_wakeup.py`` measures the machine's own wake-up latency, the floor under the
period error and overruns printed here.

    python benchmarks/bench_loop.py --duration 60 [--no-rt] [--cpu off] [--estimator on|off] [--cpu-latency-off]
        [--no-estimator-process] [--sim thread] [--policy-runtime auto,torchscript]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from hound_deploy import bundle
from hound_deploy.clock import WallClock
from hound_deploy.controller import IDLE_LEAD_S, STAGES, Controller
from hound_deploy.policy_runtime import RUNTIMES
from hound_deploy.realtime import CpuLatencyHold, LoopCpu, configure, cpu_model, normal_priority, parse_cpu
from hound_deploy.backends import RobotOptions
from hound_deploy.estimation import loop_estimator
from hw.can_robot import CanRobot
from hw.config import load_config
from sim2sim.backend import SimBackend, simulated_config
from sim2sim.bus_robot import SimulatedHound

ROOT = Path(__file__).resolve().parents[1]


class SleepAfterComputeClock(WallClock):
    """The naive scheduler: after each tick, sleep one full period (drifts by the compute time)."""

    def __init__(self, period: float) -> None:
        super().__init__()
        self.period = period
        self._first = True

    def sleep_until(self, deadline: float) -> None:
        if self._first:  # tick 0 starts on time, as for the real scheduler
            self._first = False
            return super().sleep_until(deadline)
        time.sleep(self.period)


def run(policy: Path, duration: float, naive: bool, estimator: bool, rt: bool = False,
        cpu: int | str | None = "auto", sim: str = "process", estimator_process: bool = True,
        runtime: str = "auto") -> dict:
    b = bundle.load(policy, runtime=runtime)
    warnings = configure(80, True) if rt else []  # as hound-deploy: before any thread starts
    thread_robot = est = opened = None
    try:
        if sim == "process":  # hound-deploy --hw sim's own set-up (config, timeouts, budgets)
            backend = SimBackend()
            backend.prepare(RobotOptions(None))
            opened = backend.open()
            robot_if, others = opened.robot, opened.processes
        else:  # the same config, the simulated robot on threads of this process
            cfg = simulated_config(load_config()).with_channels(["hound-sim-bench"], "virtual")
            thread_robot = SimulatedHound(cfg).start()
            robot_if, others = CanRobot(cfg), ()
        clock = SleepAfterComputeClock(b.manifest.control_period) if naive else WallClock()
        est = loop_estimator(estimator_process).ready() if estimator else None
        c = Controller(robot_if, b, clock, estimator=est,
                       idle_lead=None if naive else IDLE_LEAD_S)  # the naive loop sleeps once per tick
        # as hound-deploy: the loop's own CPU, once every thread and process runs
        others = others + ((est.pid,) if getattr(est, "pid", None) else ())
        with LoopCpu(cpu, processes=others):
            res = c.run(duration)
    finally:
        if est is not None:
            est.close()
        if opened is not None:
            opened.close()
        if thread_robot is not None:
            thread_robot.stop()
        if rt:
            normal_priority()
    pe = np.abs(res.period_error) * 1e3
    st = res.stage_times * 1e3
    return {"stages": {s: (np.percentile(st[:, i], 50), np.percentile(st[:, i], 99), st[:, i].max())
                       for i, s in enumerate(STAGES)},
            "period_error": (np.percentile(pe, 50), np.percentile(pe, 99), pe.max()),
            "warnings": warnings, "overruns": res.overruns, "skipped": res.skipped, "ticks": res.ticks,
            "faults": [f"tick {f['tick']}: {f['reason']}" for f in res.faults],
            "drift_s": float(res.period_error[-1]), "runtime": b.selection.describe()}


def dominant(stages: dict) -> str:
    """The stage (of the tick's parts: not the compute and tick totals) with the largest p99."""
    parts = {s: v for s, v in stages.items() if s not in ("compute", "tick")}
    name = max(parts, key=lambda s: parts[s][1])
    return f"{name} (p99 {parts[name][1]:.3f} of {stages['compute'][1]:.3f} ms)"


def target_ms(policy: Path, estimator: bool) -> float | None:
    """Issue 4's compute p99 target: 1.0 ms for the stand bundle, 1.5 ms for a trained bundle with
    the estimator (none stated for the stand bundle with the estimator)."""
    if policy.name == "stand.pt":
        return None if estimator else 1.0
    return 1.5 if estimator else None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--policies", nargs="*", default=[str(p) for p in (ROOT / "policies/stand.pt",
                                                                      ROOT / "policies/trot.pt") if p.exists()])
    ap.add_argument("--rt", action=argparse.BooleanOptionalAction, default=True,
                    help="SCHED_FIFO 80 + mlockall where permitted, as hound-deploy (default on)")
    ap.add_argument("--cpu-latency-off", action="store_true",
                    help="let idle CPUs sleep (hound-deploy --cpu-latency off); by default they poll, as hound-deploy")
    ap.add_argument("--cpu", default="auto", metavar="N|auto|off",
                    help="the loop's own CPU, as hound-deploy --cpu (default auto: the last of two or more, "
                         "for a SCHED_FIFO loop)")
    ap.add_argument("--estimator", choices=("auto", "on", "off"), default="auto",
                    help="the state estimator in the loop: auto (default) runs the stand bundle without and "
                         "with it, trained bundles with it")
    ap.add_argument("--estimator-process", action=argparse.BooleanOptionalAction, default=True,
                    help="the estimator in a process of its own, as hound-deploy (default), or inside the tick")
    ap.add_argument("--sim", choices=("process", "thread"), default="process",
                    help="the simulated robot in a process of its own, as hound-deploy --hw sim (default), or in "
                         "the loop's process on threads (sharing its interpreter lock)")
    ap.add_argument("--policy-runtime", default="auto", metavar="NAME[,NAME...]",
                    help="how the policy is evaluated, as hound-deploy --policy-runtime (default auto); several, "
                         "comma-separated, run each case once per runtime, side by side")
    args = ap.parse_args()
    for name in args.policy_runtime.split(","):
        if name not in ("auto", *RUNTIMES):
            ap.error(f"unknown policy runtime {name!r}; known: auto, {', '.join(RUNTIMES)}")
    print(f"host: {cpu_model()}")
    cpu = parse_cpu(args.cpu)
    hold = None if args.cpu_latency_off else CpuLatencyHold(0)
    if hold is not None and hold.warning:
        print(f"warning: {hold.warning}")
    summary = []
    runtimes = args.policy_runtime.split(",")
    for p in map(Path, args.policies):
        modes = {"on": (True,), "off": (False,)}.get(args.estimator, (False, True) if p.name == "stand.pt" else (True,))
        for estimator, runtime in ((e, rt) for e in modes for rt in runtimes):
            case = f"{p.name}{' + estimator' if estimator else ''}" + (f" [{runtime}]" if len(runtimes) > 1 else "")
            results = {}
            for naive in (False, True):
                r = results[naive] = run(p, args.duration, naive, estimator=estimator, rt=args.rt, cpu=cpu,
                                         sim=args.sim, estimator_process=args.estimator_process,
                                         runtime=runtime)
                for w in r["warnings"]:
                    print(f"warning: {w}")
                print(f"\n{case}, {'sleep-after-compute' if naive else 'absolute deadlines'}: {r['ticks']} ticks, "
                      f"{r['overruns']} overruns, {r['skipped']} skipped, "
                      f"{len(r['faults'])} faults{''.join(f' ({x})' for x in r['faults'])}, "
                      f"final drift {r['drift_s'] * 1e3:.1f} ms; policy runtime {r['runtime']}")
                print("  stage        p50 ms    p99 ms    max ms")
                for s, (a, b, c) in r["stages"].items():
                    print(f"  {s:10s} {a:8.3f}  {b:8.3f}  {c:8.3f}")
                a, b, c = r["period_error"]
                print(f"  period err {a:8.3f}  {b:8.3f}  {c:8.3f}")
                print(f"  dominant stage: {dominant(r['stages'])}")
            summary.append((case, target_ms(p, estimator), results[False], results[True]))
    print("\nsummary (absolute deadlines; targets: compute p99 as issue 4, period error p99 <= 0.5 ms, 0 overruns)")
    print(f"  {'case':24s} {'compute p50/p99 ms':>19s} {'target':>7s} {'period err p50/p99':>19s} {'overruns':>8s}"
          f" {'naive period err p99':>21s}")
    for case, target, r, naive in summary:
        c, pe = r["stages"]["compute"], r["period_error"]
        met = "" if target is None else (" met" if c[1] <= target else " NOT met")
        print(f"  {case:24s} {c[0]:8.3f} / {c[1]:6.3f}   {'-' if target is None else f'{target:.1f}':>5s}{met:8s}"
              f" {pe[0]:7.3f} / {pe[1]:6.3f} {r['overruns']:8d}   {naive['period_error'][1]:10.3f} "
              f"({naive['overruns']} overruns)   dominant: {dominant(r['stages'])}")


if __name__ == "__main__":
    main()
