"""Trainer throughput: env-steps/s end to end (physics + observations + rewards + policy), PPO update
time and whole iterations (rollout + update), at a few batch sizes and torch thread counts side by
side, with the host's CPU named. Prints a table; nothing is asserted. Issue 16's target: >= 15 k
end-to-end env-steps/s on 2 cores.

    python benchmarks/bench_trainer.py [--envs 512 1024] [--steps 24] [--torch-threads 1 2]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import torch  # noqa: E402

from trainer.config import get_task  # noqa: E402
from trainer.runner import make_actor_critic  # noqa: E402
from trainer.env import HoundEnv  # noqa: E402
from trainer.ppo import PPO  # noqa: E402
from trainer.storage import RolloutStorage  # noqa: E402


def bench(num_envs: int, steps: int) -> dict:
    task = get_task("trot", num_envs=num_envs)
    env = HoundEnv(task, seed=0)
    ac = make_actor_critic(task, env.obs_size, env.priv_size)
    obs = torch.from_numpy(env.reset_all().copy())
    t_phys = t_pol = 0.0
    t0 = time.perf_counter()
    for _ in range(steps):
        a = time.perf_counter()
        with torch.no_grad():
            act = ac.distribution(obs).sample()
        b = time.perf_counter()
        o, _ = env.step(act.numpy())
        obs = torch.from_numpy(o.copy())
        t_pol += b - a
        t_phys += time.perf_counter() - b
    total = time.perf_counter() - t0
    # one PPO update on a full rollout of steps_per_env x num_envs
    p = task.ppo
    st = RolloutStorage(p.steps_per_env, num_envs, env.obs_size, env.priv_size, 12, task.critics)
    st.obs.normal_(); st.priv.normal_(); st.actions.normal_(); st.sigma.fill_(0.5)
    for k in task.critics:
        st.rewards[k].normal_()
    st.compute_returns({k: torch.zeros(num_envs) for k in task.critics}, p.gamma, p.lam)
    ppo = PPO(ac, p)
    u0 = time.perf_counter()
    ppo.update(st)
    upd = time.perf_counter() - u0
    n = steps * num_envs
    return {"envs": num_envs, "env_steps_s": n / total, "env_only_s": n / t_phys, "policy_ms": 1e3 * t_pol / steps,
            "batch": p.steps_per_env * num_envs, "update_s": upd,
            "iter_steps_s": p.steps_per_env * num_envs / (p.steps_per_env * total / steps + upd)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", type=int, nargs="+", default=[512, 1024])
    ap.add_argument("--steps", type=int, default=24)
    ap.add_argument("--torch-threads", type=int, nargs="+", default=[1, 2])
    args = ap.parse_args()
    from hound_deploy.realtime import cpu_model

    print(f"host: {cpu_model()}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}")
    print(f"{'envs':>6} {'threads':>7} {'env-steps/s':>12} {'env only':>10} {'policy ms':>10} {'batch':>7} "
          f"{'PPO update s':>13} {'train steps/s':>14}")
    for n in args.envs:
        for threads in args.torch_threads:
            torch.set_num_threads(threads)
            r = bench(n, args.steps)
            print(f"{r['envs']:>6} {threads:>7} {r['env_steps_s']:>12.0f} {r['env_only_s']:>10.0f} {r['policy_ms']:>10.2f} "
                  f"{r['batch']:>7} {r['update_s']:>13.2f} {r['iter_steps_s']:>14.0f}")
    print("env-steps/s: physics (5 ms, 2 substeps) + observations + rewards + policy sampling, end to end;\n"
          "train steps/s: one iteration (rollout of steps_per_env x envs + one PPO update).")


if __name__ == "__main__":
    main()
