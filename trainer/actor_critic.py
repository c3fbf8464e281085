"""Asymmetric multi-critic actor-critic with a concurrently trained estimator (rsl_rl-like).

Shapes: B = batch, O = observation size, P = privileged size (11), A = 12 actions.

    o (B, O) --normalise--> ô (B, O)
    estimator  ô -> x̃ (B, P)                        MLP [256, 128]
    actor      [ô, x̃.detach()] -> μ (B, A)          MLP [256, 128, 64], σ a learned (A,) parameter
    critic_k   [ô, x̂] -> V_k (B,)                   MLP [256, 128, 64] per critic k ∈ {barrier, standard}
                                                    x̂ = normalised true privileged state
"""

from __future__ import annotations

import torch
from torch import nn


class MLP(nn.Sequential):
    """ELU hidden layers and a linear output layer. Under a reduced-precision autocast (the PPO
    update's bfloat16) the output layer still runs in float32 on float32 inputs: its outputs are
    the Gaussian's mean, the estimate and the values that the PPO ratio and losses compare."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for i in range(len(self) - 1):
            x = self[i](x)
        with torch.autocast("cpu", enabled=False):
            return self[-1](x.float())


def mlp(inp: int, hidden: tuple[int, ...], out: int) -> MLP:
    layers: list[nn.Module] = []
    for h in hidden:
        layers += [nn.Linear(inp, h), nn.ELU()]
        inp = h
    layers.append(nn.Linear(inp, out))
    return MLP(*layers)


class Normalizer(nn.Module):
    """Running mean / variance (Welford over batches); ``forward`` standardises and clips to ±clip."""

    def __init__(self, size: int, eps: float = 1e-2, clip: float = 10.0) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(size))
        self.register_buffer("var", torch.ones(size))
        self.register_buffer("count", torch.zeros(()))
        self.eps, self.clip = eps, clip

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        n = x.shape[0]
        m, v = x.mean(0), x.var(0, unbiased=False)
        tot = self.count + n
        delta = m - self.mean
        self.mean += delta * n / tot
        self.var = (self.var * self.count + v * n + delta ** 2 * self.count * n / tot) / tot
        self.count = tot

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.clamp((x - self.mean) / torch.sqrt(self.var + self.eps), -self.clip, self.clip)


class ActorCritic(nn.Module):
    def __init__(self, obs_size: int, priv_size: int, num_actions: int, critics: tuple[str, ...],
                 actor_hidden=(256, 128, 64), critic_hidden=(256, 128, 64), estimator_hidden=(256, 128),
                 init_noise_std: float = 1.0) -> None:
        super().__init__()
        self.obs_norm = Normalizer(obs_size)
        self.priv_norm = Normalizer(priv_size)
        self.estimator = mlp(obs_size, estimator_hidden, priv_size)
        self.actor = mlp(obs_size + priv_size, actor_hidden, num_actions)
        self.critics = nn.ModuleDict({k: mlp(obs_size + priv_size, critic_hidden, 1) for k in critics})
        self.log_std = nn.Parameter(torch.full((num_actions,), float(torch.log(torch.tensor(init_noise_std)))))
        with torch.no_grad():  # small initial actions: start near the nominal pose
            self.actor[-1].weight.mul_(0.1)
            self.actor[-1].bias.zero_()

    def update_normalizers(self, obs: torch.Tensor, priv: torch.Tensor) -> None:
        self.obs_norm.update(obs)
        self.priv_norm.update(priv)

    def estimate(self, obs: torch.Tensor) -> torch.Tensor:
        """x̃ (B, P) from raw observations (B, O)."""
        return self.estimator(self.obs_norm(obs))

    def actor_mean(self, obs: torch.Tensor) -> torch.Tensor:
        return self.act_and_estimate(obs)[0].mean

    def distribution(self, obs: torch.Tensor) -> torch.distributions.Normal:
        return self.act_and_estimate(obs)[0]

    def act_and_estimate(self, obs: torch.Tensor) -> tuple[torch.distributions.Normal, torch.Tensor]:
        """The action distribution (B, A) and the estimate x̃ (B, P) from one estimator pass (the
        actor sees x̃ detached: only the regression loss trains the estimator)."""
        o = self.obs_norm(obs)
        est = self.estimator(o)
        mu = self.actor(torch.cat([o, est.detach()], dim=-1))
        return torch.distributions.Normal(mu, self.log_std.exp().expand_as(mu)), est

    def values(self, obs: torch.Tensor, priv: torch.Tensor) -> dict[str, torch.Tensor]:
        """{critic: (B,)} values from raw observations and true privileged state."""
        x = torch.cat([self.obs_norm(obs), self.priv_norm(priv)], dim=-1)
        return {k: c(x).squeeze(-1) for k, c in self.critics.items()}


class ExportedPolicy(nn.Module):
    """Deployment module: observations (B, O) float32 -> actions (B, A), clipped to ±action_clip.

    Normaliser, estimator and actor mean baked in (no sampling).
    """

    def __init__(self, ac: ActorCritic, action_clip: float) -> None:
        super().__init__()
        self.register_buffer("mean", ac.obs_norm.mean.detach().clone())
        self.register_buffer("std", torch.sqrt(ac.obs_norm.var.detach() + ac.obs_norm.eps).clone())
        self.clip_obs = float(ac.obs_norm.clip)
        self.obs_size = int(ac.obs_norm.mean.numel())
        self.action_clip = float(action_clip)
        self.estimator = _copy(ac.estimator)
        self.actor = _copy(ac.actor)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        if obs.dim() != 2 or obs.size(1) != self.obs_size:
            raise RuntimeError(f"expected observations (B, {self.obs_size}), got {list(obs.shape)}")
        o = torch.clamp((obs - self.mean) / self.std, -self.clip_obs, self.clip_obs)
        a = self.actor(torch.cat([o, self.estimator(o)], dim=-1))
        return torch.clamp(a, -self.action_clip, self.action_clip)

    @torch.jit.export
    def estimate(self, obs: torch.Tensor) -> torch.Tensor:
        """The estimator's outputs (B, 11): base_lin_vel (3), foot_contact (4), foot_clearance (4)."""
        o = torch.clamp((obs - self.mean) / self.std, -self.clip_obs, self.clip_obs)
        return self.estimator(o)


def _copy(m: MLP) -> nn.Sequential:
    """A frozen float32 copy as a plain ``nn.Sequential`` (what TorchScript and ONNX export take)."""
    import copy

    c = nn.Sequential(*copy.deepcopy(list(m)))
    for p in c.parameters():
        p.requires_grad_(False)
    return c
