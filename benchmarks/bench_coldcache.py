"""Benchmark: what a tick's code costs when it runs once per period instead of in a tight loop.

A control loop runs its code once every 10 ms; between ticks the CPU's caches and branch
predictors hold whatever ran in the meantime (on a shared cloud host: other tenants). This
prints the cost of one policy call (``Bundle.act``, the stand and trot bundles) back to back, and
after gaps of 0.1, 1 and 10 ms spent sleeping or spinning, and after 10 ms with ``Bundle.warm``
``IDLE_LEAD_S`` before (as the loop does), SCHED_FIFO on the loop's own CPU with idle CPUs held
polling, as ``hound-deploy`` runs. The ratio to the back-to-back figure is
what every stage of the tick pays in the loop (``benchmarks/bench_loop.py``), and why the loop's
stages cost several times their cost in a micro-benchmark.

    python benchmarks/bench_coldcache.py [--calls 300]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from hound_deploy import bundle
from hound_deploy.controller import IDLE_LEAD_S
from hound_deploy.realtime import CpuLatencyHold, LoopCpu, configure

ROOT = Path(__file__).resolve().parents[1]


def spin(seconds: float) -> None:
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--calls", type=int, default=300, help="timed calls per gap (default %(default)s)")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    for w in configure(80, True):  # as hound-deploy, where permitted
        print(f"warning: {w}")
    hold = CpuLatencyHold(0)
    if hold.warning:
        print(f"warning: {hold.warning}")
    with hold, LoopCpu("auto") as cpu:
        print(f"loop CPU: {cpu.cpu}")
        for name in ("stand.pt", "trot.pt"):
            path = ROOT / "policies" / name
            if not path.exists():
                continue
            b = bundle.load(path)
            obs = np.zeros((1, b.manifest.observation_size), dtype=np.float32)
            for _ in range(100):
                b.act(obs)
            print(f"\n{name + ': Bundle.act [µs]':38s}      p50       p99   x back-to-back")
            base = None
            for wait, gap in [("back to back", 0.0)] + [(w, g) for g in (1e-4, 1e-3, 1e-2)
                                                        for w in ("sleep", "spin")] + [("warmed", 1e-2)]:
                times = np.empty(args.calls)
                for k in range(args.calls):
                    if wait == "warmed":  # as the loop: Bundle.warm IDLE_LEAD_S before the call
                        time.sleep(gap - IDLE_LEAD_S)
                        b.warm()
                        time.sleep(IDLE_LEAD_S)
                    elif gap:
                        (time.sleep if wait == "sleep" else spin)(gap)
                    t = time.perf_counter()
                    b.act(obs)
                    times[k] = time.perf_counter() - t
                p50, p99 = np.percentile(times, [50, 99]) * 1e6
                base = base or p50
                label = wait if not gap else f"{wait} {gap * 1e3:g} ms" if wait != "warmed" else \
                    f"sleep {gap * 1e3:g} ms, warm {IDLE_LEAD_S * 1e3:g} ms before"
                print(f"  {label:36s} {p50:8.1f}  {p99:8.1f}   {p50 / base:6.1f}")


if __name__ == "__main__":
    main()
