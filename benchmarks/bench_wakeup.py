"""Benchmark: how late this machine wakes a sleeping thread (the floor under any control loop).

A small ``cyclictest``: one thread sleeps to absolute deadlines every ``--period`` and records how
late it woke, with nothing else running — no simulator, no GIL contention. Run it beside
``bench_loop.py``: a loop that sleeps between ticks cannot start a tick more punctually than
this, and a wake-up later than (period − tick time) is an overrun whatever the loop does. With
``--rt`` the thread is SCHED_FIFO 80 (as ``hound-deploy``); ``--qos`` also holds
``/dev/cpu_dma_latency`` at 0 (idle CPUs poll instead of halting), as cyclictest does and as
``hound-deploy`` does by default (``--cpu-latency``).

    python benchmarks/bench_wakeup.py --duration 30 [--period 0.01] [--rt] [--qos]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from hound_deploy.realtime import CpuLatencyHold, configure


def measure(duration: float, period: float) -> np.ndarray:
    """Lateness [s] of each wake-up at absolute deadlines t0 + k·period."""
    n = int(duration / period)
    late = np.empty(n)
    t0 = time.monotonic() + period
    for k in range(n):
        deadline = t0 + k * period
        remaining = deadline - time.monotonic()
        if remaining > 0:
            time.sleep(remaining)
        late[k] = time.monotonic() - deadline
    return late


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=30.0, help="seconds (default %(default)s)")
    ap.add_argument("--period", type=float, default=0.01, help="seconds between wake-ups (default %(default)s)")
    ap.add_argument("--rt", action="store_true", help="SCHED_FIFO 80 + mlockall, as hound-deploy")
    ap.add_argument("--qos", action="store_true", help="hold /dev/cpu_dma_latency at 0 while measuring")
    args = ap.parse_args()
    for w in configure(80 if args.rt else None, args.rt):
        print(f"warning: {w}")
    qos = CpuLatencyHold(0) if args.qos else None
    if qos is not None and qos.warning:
        print(f"warning: {qos.warning}")
    try:
        late = measure(args.duration, args.period) * 1e3
    finally:
        if qos is not None:
            qos.close()
    minutes = args.duration / 60
    print(f"{len(late)} wake-ups every {args.period * 1e3:g} ms{', SCHED_FIFO' if args.rt else ''}"
          f"{', cpu_dma_latency 0' if qos is not None and qos.held else ''}: lateness p50 {np.percentile(late, 50):.3f}, "
          f"p99 {np.percentile(late, 99):.3f}, max {late.max():.2f} ms")
    for limit in (1, 2, 5, 8):
        n = int((late > limit).sum())
        print(f"  later than {limit} ms: {n:4d}  ({n / minutes:.1f} per minute)")


if __name__ == "__main__":
    main()
