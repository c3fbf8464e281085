"""Trainer throughput, end to end: whole PPO iterations of the real ``Runner`` (rollout of
steps_per_env x envs through physics, observations, rewards and policy sampling; the old policy
recomputed; one PPO update), at a few batch sizes, torch thread counts and update precisions side
by side, with the host's CPU named. Prints a table; nothing is asserted. Issue 16's target:
>= 15 k end-to-end env-steps/s on 2 cores.

    python benchmarks/bench_trainer.py [--envs 1024 2048] [--iterations 3] [--torch-threads 2]
                                       [--precision float32 bfloat16]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import torch  # noqa: E402

from trainer.config import UPDATE_PRECISIONS, get_task  # noqa: E402
from trainer.ppo import bfloat16_native  # noqa: E402
from trainer.runner import Runner  # noqa: E402


def bench(num_envs: int, iterations: int, precision: str) -> dict:
    """Medians over ``iterations`` after one warm-up iteration (the first pays for allocation)."""
    task = get_task("trot", num_envs=num_envs)
    task = dataclasses.replace(task, ppo=dataclasses.replace(task.ppo, update_precision=precision))
    runner = Runner(task, seed=0, log=False)
    hist = runner.train(1 + iterations, progress=False)[1:]
    med = {k: statistics.median(h[k] for h in hist) for k in ("perf/env_steps_per_s", "perf/update_s", "perf/total_steps_per_s")}
    return {"envs": num_envs, "precision": runner.ppo.precision, "batch": task.ppo.steps_per_env * num_envs, **med}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", type=int, nargs="+", default=[1024, 2048])
    ap.add_argument("--iterations", type=int, default=3)
    ap.add_argument("--torch-threads", type=int, nargs="+", default=[2])
    ap.add_argument("--precision", nargs="+", choices=UPDATE_PRECISIONS, default=list(UPDATE_PRECISIONS)[::-1])
    args = ap.parse_args()
    from host import describe

    print(f"{describe()}; native bfloat16 matrix multiply: "
          f"{'yes' if bfloat16_native() else 'no (bfloat16 runs as float32)'}")
    print(f"{'envs':>6} {'threads':>7} {'update in':>9} {'rollout steps/s':>16} {'batch':>7} {'update s':>9} "
          f"{'train steps/s':>14}")
    rows = {}
    for n in args.envs:
        for threads in args.torch_threads:
            torch.set_num_threads(threads)
            for prec in args.precision:
                r = bench(n, args.iterations, prec)
                rows[(n, threads, prec)] = r
                print(f"{n:>6} {threads:>7} {r['precision']:>9} {r['perf/env_steps_per_s']:>16.0f} {r['batch']:>7} "
                      f"{r['perf/update_s']:>9.2f} {r['perf/total_steps_per_s']:>14.0f}")
    for (n, threads, prec), r in rows.items():
        ref = rows.get((n, threads, "float32"))
        if prec != "float32" and ref is not None:
            print(f"{n} envs, {threads} threads: {prec} update {r['perf/total_steps_per_s'] / ref['perf/total_steps_per_s']:.2f}x "
                  f"float32's end-to-end")
    print("rollout steps/s: physics (5 ms, 2 substeps) + observations + rewards + policy sampling;\n"
          "update s: the old policy recomputed + GAE + the PPO update; train steps/s: whole iterations (medians).")


if __name__ == "__main__":
    main()
