"""Multi-critic PPO: clipped surrogate on the summed normalised advantages, a value loss per critic,
the estimator's regression loss, entropy bonus, adaptive learning rate from the KL (rsl_rl-like)."""

from __future__ import annotations

import torch

from trainer.actor_critic import ActorCritic
from trainer.storage import RolloutStorage


def bfloat16_native() -> bool:
    """Whether this CPU multiplies bfloat16 matrices natively (oneDNN: AVX512-BF16 or AMX)."""
    return bool(torch.backends.mkldnn.is_available() and torch.ops.mkldnn._is_mkldnn_bf16_supported())


class PPO:
    def __init__(self, ac: ActorCritic, cfg) -> None:
        self.ac, self.cfg = ac, cfg
        self.precision = "bfloat16" if cfg.update_precision == "bfloat16" and bfloat16_native() else "float32"
        """The precision the update's hidden layers run in here (config's, or float32 without native bfloat16)."""
        self.lr = cfg.learning_rate
        self.optimizer = torch.optim.Adam(ac.parameters(), lr=self.lr)
        policy = [*ac.actor.parameters(), ac.log_std]
        self.clip_groups = [policy, list(ac.estimator.parameters())] + [list(c.parameters()) for c in ac.critics.values()]

    def autocast(self) -> torch.autocast:
        """The update's precision as a context: the old policy's outputs and values are recomputed
        under it too, so the first epoch's ratio is 1 up to summation order."""
        return torch.autocast("cpu", dtype=torch.bfloat16, enabled=self.precision == "bfloat16")

    def update(self, storage: RolloutStorage) -> dict[str, float]:
        """One PPO update over the storage; returns mean losses {name: float}."""
        cfg, ac = self.cfg, self.ac
        sums: dict[str, float] = {}
        count = 0
        for mb in storage.minibatches(cfg.num_minibatches, cfg.learning_epochs):
            with self.autocast():
                dist, estimate = ac.act_and_estimate(mb["obs"])
                values = ac.values(mb["obs"], mb["priv"])
            log_prob = dist.log_prob(mb["actions"]).sum(-1)
            entropy = dist.entropy().sum(-1).mean()
            # adaptive learning rate (KL between old and new Gaussian policies)
            with torch.no_grad():
                mu, sigma = dist.mean, dist.stddev
                kl = (torch.log(sigma / mb["sigma"]) + (mb["sigma"] ** 2 + (mb["mu"] - mu) ** 2) / (2 * sigma ** 2) - 0.5).sum(-1).mean()
                if cfg.desired_kl:
                    if kl > 2 * cfg.desired_kl:
                        self.lr = max(1e-5, self.lr / 1.5)
                    elif kl < cfg.desired_kl / 2:
                        self.lr = min(1e-2, self.lr * 1.5)
                    for g in self.optimizer.param_groups:
                        g["lr"] = self.lr
            ratio = torch.exp(log_prob - mb["log_prob"])
            adv = mb["advantage"]
            surrogate = -torch.min(ratio * adv, torch.clamp(ratio, 1 - cfg.clip, 1 + cfg.clip) * adv).mean()
            value_losses = {}
            for k, v in values.items():
                ret, old = mb[f"return/{k}"], mb[f"value/{k}"]
                v_clip = old + (v - old).clamp(-cfg.clip, cfg.clip)
                value_losses[k] = torch.max((v - ret) ** 2, (v_clip - ret) ** 2).mean()
            est_loss = ((estimate - mb["priv"]) ** 2).mean()
            loss = (surrogate + cfg.value_loss_coef * sum(value_losses.values()) - cfg.entropy_coef * entropy
                    + cfg.estimator_loss_coef * est_loss)
            self.optimizer.zero_grad()
            loss.backward()
            # clip per module: a critic's large value gradients must not shrink the actor's step
            for group in self.clip_groups:
                torch.nn.utils.clip_grad_norm_(group, cfg.max_grad_norm)
            self.optimizer.step()
            stats = {"loss/surrogate": surrogate.item(), "loss/entropy": entropy.item(), "loss/estimator": est_loss.item(),
                     "loss/kl": kl.item(), **{f"loss/value_{k}": l.item() for k, l in value_losses.items()}}
            for k, v in stats.items():
                sums[k] = sums.get(k, 0.0) + v
            count += 1
        out = {k: v / count for k, v in sums.items()}
        out["lr"] = self.lr
        out["action_std"] = ac.log_std.exp().mean().item()
        return out
