"""PPO update: clipped surrogate, (clipped) value loss, entropy, adaptive learning rate on KL."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from sparsewalk.algo.storage import RolloutStorage
from sparsewalk.config import PPOConfig
from sparsewalk.train.distributed import average_gradients, mean_scalar


@dataclass
class PPOLoss:
    total: torch.Tensor
    surrogate: torch.Tensor
    value: torch.Tensor
    entropy: torch.Tensor


def ppo_loss(
    log_probs: torch.Tensor,
    old_log_probs: torch.Tensor,
    advantages: torch.Tensor,
    values: torch.Tensor,
    old_values: torch.Tensor,
    returns: torch.Tensor,
    entropy: torch.Tensor,
    cfg: PPOConfig,
) -> PPOLoss:
    """The PPO objective on (B,) tensors; ``total`` is minimised."""
    ratio = torch.exp(log_probs - old_log_probs)
    surr = -torch.min(advantages * ratio, advantages * ratio.clamp(1 - cfg.clip, 1 + cfg.clip)).mean()
    if cfg.value_clip:
        clipped = old_values + (values - old_values).clamp(-cfg.clip, cfg.clip)
        value_loss = torch.max((values - returns).square(), (clipped - returns).square()).mean()
    else:
        value_loss = (values - returns).square().mean()
    ent = entropy.mean()
    total = surr + cfg.value_coef * value_loss - cfg.entropy_coef * ent
    return PPOLoss(total, surr, value_loss, ent)


class PPO:
    """Owns the optimiser and runs the update over a filled :class:`RolloutStorage`."""

    def __init__(self, policy: torch.nn.Module, cfg: PPOConfig) -> None:
        self.policy = policy
        self.cfg = cfg
        self.learning_rate = cfg.learning_rate
        self.optimizer = torch.optim.Adam(policy.parameters(), lr=self.learning_rate)

    def _step(self, total: torch.Tensor) -> None:
        """One Adam step on ``total`` (gradients averaged across ranks, clipped); parameters without a gradient
        are left alone. The step runs with the CPU as torch's default device: Adam keeps its step counts on
        the host (unless fused or capturable) but torch < 2.13 makes them on the default device, which is the
        GPU inside the trainer's device scope, and then every parameter's bias correction reads one back
        (``item()``), a GPU sync per parameter and step."""
        self.optimizer.zero_grad(set_to_none=True)
        total.backward()
        average_gradients(self.policy)
        torch.nn.utils.clip_grad_norm_(self.policy.parameters(), self.cfg.max_grad_norm)
        with torch.device("cpu"):
            self.optimizer.step()

    def update(self, storage: RolloutStorage, gen: torch.Generator) -> dict[str, float]:
        cfg = self.cfg
        stats = {"loss/surrogate": 0.0, "loss/value": 0.0, "loss/entropy": 0.0, "ppo/kl": 0.0}
        n = 0
        for mb in storage.minibatches(cfg.minibatches, cfg.epochs, gen, cfg.sample_share):
            adv = mb["advantages"]
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
            dist = self.policy.distribution(mb["actor_obs"])
            log_probs = dist.log_prob(mb["actions"]).sum(-1)
            values = self.policy.value(mb["critic_obs"])
            loss = ppo_loss(log_probs, mb["log_probs"], adv, values, mb["values"], mb["returns"],
                            dist.entropy().sum(-1), cfg)

            with torch.no_grad():
                sigma, mu = dist.stddev, dist.mean
                kl = (torch.log(sigma / mb["sigma"]) + (mb["sigma"].square() + (mb["mu"] - mu).square())
                      / (2 * sigma.square()) - 0.5).sum(-1).mean()
            self.adapt_learning_rate(kl)

            self._step(loss.total)
            stats["loss/surrogate"] += loss.surrogate.item()
            stats["loss/value"] += loss.value.item()
            stats["loss/entropy"] += loss.entropy.item()
            stats["ppo/kl"] += kl.item()
            n += 1
        out = {k: v / max(n, 1) for k, v in stats.items()}
        out["ppo/learning_rate"] = self.learning_rate
        out["ppo/action_std"] = self.policy.log_std.exp().mean().item()
        return out

    def adapt_learning_rate(self, kl: torch.Tensor) -> None:
        """rsl_rl's adaptive schedule: divide by 1.5 above twice the desired KL, multiply below half of it."""
        cfg = self.cfg
        if cfg.schedule != "adaptive":
            return
        kl = mean_scalar(kl)  # every rank takes the same learning rate
        if kl > 2 * cfg.desired_kl:
            self.learning_rate = max(1e-5, self.learning_rate / 1.5)
        elif 0 < kl < cfg.desired_kl / 2:
            self.learning_rate = min(1e-2, self.learning_rate * 1.5)
        for group in self.optimizer.param_groups:
            group["lr"] = self.learning_rate

    def state_dict(self) -> dict:
        return {"optimizer": self.optimizer.state_dict(), "learning_rate": self.learning_rate}

    def load_state_dict(self, st: dict) -> None:
        self.optimizer.load_state_dict(st["optimizer"])
        self.learning_rate = st["learning_rate"]
