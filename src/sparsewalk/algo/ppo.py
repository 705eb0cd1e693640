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
        self._groups = self.param_groups()
        self.optimizer = torch.optim.Adam([dict(g) for g in self._groups], lr=self.learning_rate)
        self.set_learning_rate(self.learning_rate)

    def param_groups(self) -> list[dict]:
        """The optimiser's parameter groups: one, the whole policy at PPO's rate (a group with ``fixed_lr`` keeps
        that rate: :meth:`set_learning_rate`)."""
        return [{"params": list(self.policy.parameters())}]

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
        self.set_learning_rate(self.learning_rate)

    def set_learning_rate(self, lr: float) -> None:
        """PPO's rate on every parameter group but those with a fixed rate of their own (``fixed_lr``)."""
        self.learning_rate = float(lr)
        for group in self.optimizer.param_groups:
            group["lr"] = group.get("fixed_lr") or self.learning_rate

    def _param_names(self) -> list[str]:
        """The policy's parameter names in the optimiser's order (the ids of its state dict)."""
        names = {id(p): n for n, p in self.policy.named_parameters()}
        return [names[id(p)] for g in self.optimizer.param_groups for p in g["params"]]

    def state_dict(self) -> dict:
        return {"optimizer": self.optimizer.state_dict(), "learning_rate": self.learning_rate,
                "param_names": self._param_names()}

    def load_state_dict(self, st: dict) -> None:
        opt = st["optimizer"]
        # checkpoints before session 35 have one group in the policy's own parameter order
        saved = st.get("param_names") or [n for n, _ in self.policy.named_parameters()]
        now = self._param_names()
        sizes = [len(g["params"]) for g in self.optimizer.param_groups]
        if saved != now or [len(g["params"]) for g in opt["param_groups"]] != sizes:
            # other parameter groups (--model.trcr-lr changed on resume): map the state onto them by name
            missing = sorted(set(now) ^ set(saved))
            if missing:
                raise ValueError(f"the saved optimiser state does not fit this model: parameters {missing[:5]} are "
                                 "in one and not the other (a checkpoint of another model config)")
            index = {n: i for i, n in enumerate(now)}
            current = self.optimizer.state_dict()
            opt = {"state": {index[saved[i]]: v for i, v in opt["state"].items()},
                   "param_groups": current["param_groups"]}
        self.optimizer.load_state_dict(opt)
        for group, mine in zip(self.optimizer.param_groups, self._groups):
            group["fixed_lr"] = mine.get("fixed_lr")  # the config's fixed rates, not the saved ones
        self.set_learning_rate(st["learning_rate"])
