"""What a benchmark's figures stand on: the host's CPU model and how much of its CPUs it gets now.

A VM's vCPUs may share physical cores, or the hypervisor may throttle them: one benchmark has
differed 4x between two hosts of this kind, and on a contended host two processes can run no faster
together than one alone. ``describe()`` names the CPU and measures that: the same pure-Python spin
in one process, then in one process per CPU started together, throughput relative to one alone.

    python benchmarks/host.py
"""

from __future__ import annotations

import multiprocessing
import os
import time

from hound_deploy.realtime import cpu_model

SPIN = 4_000_000
"""Loop iterations of the probe (~0.3 s alone on a 2026 server core)."""


def _spin(n: int) -> float:
    """Seconds for ``n`` iterations of a pure-Python loop (one core's worth of interpreter work)."""
    t0 = time.perf_counter()
    x = 0
    for i in range(n):
        x += i
    return time.perf_counter() - t0


def _worker(start, out, n: int) -> None:
    start.wait()
    out.put(_spin(n))


def parallel_throughput(n: int = SPIN) -> float:
    """Throughput of one spinning process per CPU, started together, in units of one alone
    (ideal: the CPU count; ~1 on a host that gives this machine one core's worth)."""
    alone = min(_spin(n) for _ in range(2))
    k = os.cpu_count() or 1
    ctx = multiprocessing.get_context("spawn")
    start, out = ctx.Event(), ctx.Queue()
    procs = [ctx.Process(target=_worker, args=(start, out, n)) for _ in range(k)]
    for p in procs:
        p.start()
    time.sleep(0.5)  # the interpreters up, waiting on the event
    start.set()
    times = [out.get(timeout=120) for _ in procs]
    for p in procs:
        p.join()
    return k * alone / max(times)


def describe() -> str:
    """One line: CPU model, CPU count, load, and what running on all of them at once gives now."""
    k = os.cpu_count() or 1
    return (f"host: {cpu_model()}, {k} CPUs, load {os.getloadavg()[0]:.2f}; {k} processes at once run "
            f"{parallel_throughput():.2f}x one alone (ideal {k})")


if __name__ == "__main__":
    print(describe())
