"""Benchmark: one policy call per runtime (torchscript, onnx, numpy), side by side in one run.

For each shipped bundle (``policies/*.pt``) and each runtime that reproduces its TorchScript
outputs, the cost of ``Bundle.act`` on one observation, back to back and once per 10 ms (cold:
the loop's case, sleeping between calls, with and without ``Bundle.warm`` ``IDLE_LEAD_S``
before), p50 / p99 in µs and the ratio of TorchScript's p99 to each. SCHED_FIFO on the loop's own
CPU with idle CPUs held polling where permitted, as ``hound-deploy`` runs; the host's CPU model is
printed, since these figures move with it (see docs/ARCHITECTURE.md).

    python benchmarks/bench_policy.py [--calls 300]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from hound_deploy import bundle
from hound_deploy.controller import IDLE_LEAD_S
from hound_deploy.policy_runtime import RUNTIMES
from hound_deploy.realtime import CpuLatencyHold, LoopCpu, configure, cpu_model

ROOT = Path(__file__).resolve().parents[1]
PERIOD_S = 0.01


def timed(b: bundle.Bundle, obs: np.ndarray, calls: int, gap: float, warm: bool) -> np.ndarray:
    t = np.empty(calls)
    for k in range(calls):
        if gap:
            time.sleep(gap - (IDLE_LEAD_S if warm else 0.0))
            if warm:
                b.warm()
                time.sleep(IDLE_LEAD_S)
        t0 = time.perf_counter()
        b.act(obs)
        t[k] = time.perf_counter() - t0
    return t * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--calls", type=int, default=300, help="timed calls per case (default %(default)s)")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    for w in configure(80, True):
        print(f"warning: {w}")
    hold = CpuLatencyHold(0)
    if hold.warning:
        print(f"warning: {hold.warning}")
    print(f"host: {cpu_model()}")
    with hold, LoopCpu("auto") as cpu:
        print(f"loop CPU: {cpu.cpu}")
        for path in sorted((ROOT / "policies").glob("*.pt")):
            auto = bundle.load(path, runtime="auto")
            print(f"\n{path.name}: auto takes {auto.selection.describe()}")
            print(f"  {'runtime':12s} {'back to back p50/p99':>22s} {'per 10 ms p50/p99':>20s} "
                  f"{'warmed p50/p99':>17s}   torchscript p99 / this (per 10 ms)")
            rows = {}
            for name in RUNTIMES:
                try:
                    b = bundle.load(path, runtime=name)
                except bundle.BundleError as e:
                    print(f"  {name:12s} unavailable: {e}")
                    continue
                obs = np.zeros((1, b.manifest.observation_size), dtype=np.float32)
                timed(b, obs, 100, 0.0, False)
                rows[name] = [np.percentile(timed(b, obs, args.calls, gap, warm), [50, 99])
                              for gap, warm in ((0.0, False), (PERIOD_S, False), (PERIOD_S, True))]
            ref = rows.get("torchscript")
            for name, cases in rows.items():
                cells = "".join(f"{p50:10.1f} /{p99:7.1f}" for p50, p99 in cases)
                ratio = f"{ref[1][1] / cases[1][1]:8.1f}x" if ref is not None else ""
                print(f"  {name:12s}{cells}   {ratio}")


if __name__ == "__main__":
    main()
