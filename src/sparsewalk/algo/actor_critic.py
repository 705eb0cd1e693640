"""Asymmetric actor-critic: the actor sees the proprioceptive history, the critic sees [o_t, s_t]."""

from __future__ import annotations

import torch
from torch import nn

from sparsewalk.algo.normalizer import RunningNorm


def mlp(in_dim: int, hidden: tuple[int, ...], out_dim: int) -> nn.Sequential:
    """Linear-ELU stack: in_dim -> hidden... -> out_dim (no activation on the output)."""
    layers: list[nn.Module] = []
    d = in_dim
    for h in hidden:
        layers += [nn.Linear(d, h), nn.ELU()]
        d = h
    layers.append(nn.Linear(d, out_dim))
    return nn.Sequential(*layers)


class ActorCritic(nn.Module):
    """Gaussian MLP policy with a state-independent log std, and an MLP value function.

    Shapes: actor input (B, actor_dim) -> action mean (B, num_actions); critic input (B, critic_dim) -> (B,).
    """

    def __init__(
        self,
        actor_dim: int,
        critic_dim: int,
        num_actions: int,
        actor_hidden: tuple[int, ...] = (512, 256, 128),
        critic_hidden: tuple[int, ...] = (512, 256, 128),
        init_noise_std: float = 1.0,
        normalize: bool = True,
    ) -> None:
        super().__init__()
        self.actor_norm = RunningNorm(actor_dim) if normalize else nn.Identity()
        self.critic_norm = RunningNorm(critic_dim) if normalize else nn.Identity()
        self.actor = mlp(actor_dim, actor_hidden, num_actions)
        self.critic = mlp(critic_dim, critic_hidden, 1)
        self.log_std = nn.Parameter(torch.full((num_actions,), float(torch.log(torch.tensor(init_noise_std)))))

    def update_normalizers(self, actor_obs: torch.Tensor, critic_obs: torch.Tensor) -> None:
        if isinstance(self.actor_norm, RunningNorm):
            self.actor_norm.update(actor_obs)
            self.critic_norm.update(critic_obs)

    def action_mean(self, actor_obs: torch.Tensor) -> torch.Tensor:
        return self.actor(self.actor_norm(actor_obs))

    def value(self, critic_obs: torch.Tensor) -> torch.Tensor:
        return self.critic(self.critic_norm(critic_obs)).squeeze(-1)

    def distribution(self, actor_obs: torch.Tensor) -> torch.distributions.Normal:
        mean = self.action_mean(actor_obs)
        return torch.distributions.Normal(mean, self.log_std.exp().expand_as(mean))

    @torch.no_grad()
    def act(self, actor_obs: torch.Tensor, gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Sample actions; returns (actions, log_prob, mean, std), each (B, A) or (B,)."""
        mean = self.action_mean(actor_obs)
        std = self.log_std.exp().expand_as(mean)
        actions = mean + std * torch.randn(mean.shape, generator=gen)
        logp = torch.distributions.Normal(mean, std).log_prob(actions).sum(-1)
        return actions, logp, mean, std
