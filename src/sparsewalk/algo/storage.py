"""Rollout storage of one PPO iteration."""

from __future__ import annotations

import torch


class StepBuffers:
    """(T, N, ...) tensors filled one step at a time: ``add(name=value, ...)`` writes row ``step``."""

    step: int = 0

    def add(self, **items: torch.Tensor) -> None:
        for k, v in items.items():
            getattr(self, k)[self.step] = v
        self.step += 1

    def clear(self) -> None:
        self.step = 0


class RolloutStorage(StepBuffers):
    """Fixed-size (T, N, ...) buffers filled step by step."""

    def __init__(self, num_steps: int, num_envs: int, actor_dim: int, critic_dim: int, num_actions: int) -> None:
        T, N = num_steps, num_envs
        self.actor_obs = torch.zeros(T, N, actor_dim)
        self.critic_obs = torch.zeros(T, N, critic_dim)
        self.actions = torch.zeros(T, N, num_actions)
        self.log_probs = torch.zeros(T, N)
        self.mu = torch.zeros(T, N, num_actions)
        self.sigma = torch.zeros(T, N, num_actions)
        self.values = torch.zeros(T, N)
        self.rewards = torch.zeros(T, N)
        self.dones = torch.zeros(T, N)
        self.advantages = torch.zeros(T, N)
        self.returns = torch.zeros(T, N)
        self.step = 0
        self.num_steps = T

    def minibatches(self, num_minibatches: int, epochs: int, gen: torch.Generator, share: float = 1.0):
        """Yield flat (B, ...) minibatch dicts, a fresh permutation per epoch; ``share`` < 1 uses only that share
        of the samples in each epoch (the permutation's first ones)."""
        total = self.num_steps * self.actor_obs.shape[1]
        size = max(1, subset_size(total, share) // num_minibatches)
        flat = {
            k: getattr(self, k).reshape(total, *getattr(self, k).shape[2:])
            for k in ("actor_obs", "critic_obs", "actions", "log_probs", "mu", "sigma", "values", "advantages",
                      "returns")
        }
        for _ in range(epochs):
            perm = torch.randperm(total, generator=gen)
            for i in range(num_minibatches):
                idx = perm[i * size : (i + 1) * size]
                yield {k: v[idx] for k, v in flat.items()}


def subset_size(n: int, share: float) -> int:
    """How many of ``n`` samples (or envs) an epoch with ``PPOConfig.sample_share`` = ``share`` uses: all for 1."""
    return n if share >= 1 else max(1, round(n * share))
