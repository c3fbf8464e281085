"""Rollout storage and per-critic GAE.

Shapes: T = steps per env per iteration, N = envs; O, P, A as in actor_critic.
    obs (T, N, O), priv (T, N, P), actions (T, N, A), log_prob (T, N), mu/sigma (T, N, A),
    rewards[k], values[k], returns[k], advantages[k] (T, N) per critic k, dones (T, N).
"""

from __future__ import annotations

import torch


def compute_gae(rewards: torch.Tensor, values: torch.Tensor, dones: torch.Tensor, last_values: torch.Tensor,
                gamma: float, lam: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalised advantage estimation; (T, N) tensors, last_values (N,) -> (returns, advantages) (T, N).

    dones[t] = 1 when the episode ended at step t (the value of s_{t+1} is then not used; time-outs
    should have been bootstrapped into rewards beforehand).
    """
    T = rewards.shape[0]
    adv = torch.zeros_like(rewards)
    gae = torch.zeros_like(last_values)
    for t in reversed(range(T)):
        next_v = last_values if t == T - 1 else values[t + 1]
        nonterminal = 1.0 - dones[t]
        delta = rewards[t] + gamma * next_v * nonterminal - values[t]
        gae = delta + gamma * lam * nonterminal * gae
        adv[t] = gae
    return adv + values, adv


def normalize(x: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    return (x - x.mean()) / (x.std() + eps)


def combined_advantage(advantages: dict[str, torch.Tensor]) -> torch.Tensor:
    """Each critic's advantage standardised separately, then summed with equal weight (paper III-A)."""
    return sum(normalize(a) for a in advantages.values())


class RolloutStorage:
    def __init__(self, T: int, N: int, obs_size: int, priv_size: int, num_actions: int, critics: tuple[str, ...]) -> None:
        self.T, self.N, self.critics = T, N, critics
        z = lambda *s: torch.zeros(T, N, *s)
        self.obs, self.priv, self.actions = z(obs_size), z(priv_size), z(num_actions)
        self.log_prob, self.mu, self.sigma, self.dones = z(), z(num_actions), z(num_actions), z()
        self.rewards = {k: z() for k in critics}
        self.values = {k: z() for k in critics}
        self.returns = {k: z() for k in critics}
        self.advantages = {k: z() for k in critics}
        self.step = 0

    def add(self, obs, priv, actions, log_prob, mu, sigma, values: dict, rewards: dict, dones) -> None:
        t = self.step
        self.obs[t], self.priv[t], self.actions[t] = obs, priv, actions
        self.log_prob[t], self.mu[t], self.sigma[t], self.dones[t] = log_prob, mu, sigma, dones
        for k in self.critics:
            self.values[k][t] = values[k]
            self.rewards[k][t] = rewards[k]
        self.step += 1

    def compute_returns(self, last_values: dict, gamma: float, lam: float) -> None:
        for k in self.critics:
            self.returns[k], self.advantages[k] = compute_gae(self.rewards[k], self.values[k], self.dones,
                                                              last_values[k], gamma, lam)
        self.step = 0

    def minibatches(self, num_minibatches: int, epochs: int, generator: torch.Generator | None = None):
        """Yield dicts of flattened (B,) / (B, ·) tensors; 'advantage' is the combined normalised one."""
        n = self.T * self.N
        flat = lambda x: x.reshape(n, *x.shape[2:])
        adv = combined_advantage({k: flat(a) for k, a in self.advantages.items()})
        data = {"obs": flat(self.obs), "priv": flat(self.priv), "actions": flat(self.actions),
                "log_prob": flat(self.log_prob), "mu": flat(self.mu), "sigma": flat(self.sigma), "advantage": adv}
        for k in self.critics:
            data[f"return/{k}"] = flat(self.returns[k])
            data[f"value/{k}"] = flat(self.values[k])
        size = n // num_minibatches
        for _ in range(epochs):
            perm = torch.randperm(n, generator=generator)
            for i in range(num_minibatches):
                idx = perm[i * size:(i + 1) * size]
                yield {k: v[idx] for k, v in data.items()}
