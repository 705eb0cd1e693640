"""Asymmetric actor-critic: the actor sees the proprioceptive history, the critic sees [o_t, s_t]."""

from __future__ import annotations

import torch
from torch import nn

from sparsewalk.algo.normalizer import RunningNorm


def mlp(in_dim: int, hidden: tuple[int, ...], out_dim: int) -> nn.Sequential:
    """Linear-ELU stack: in_dim -> hidden... -> out_dim (no activation on the output). The ELUs work in place on
    their Linear's fresh output: the same values, one allocation fewer per layer; torch then takes the gradient
    from the output, which can differ from the out-of-place one in the last bit."""
    layers: list[nn.Module] = []
    d = in_dim
    for h in hidden:
        layers += [nn.Linear(d, h), nn.ELU(inplace=True)]
        d = h
    layers.append(nn.Linear(d, out_dim))
    return nn.Sequential(*layers)


class MapEncodedMLP(nn.Module):
    """An MLP whose last ``map_dim`` inputs (the flattened heightmaps) pass through their own small MLP encoder
    first: [x_rest, encoder(x_map)] -> hidden... -> out_dim. legged_gym's parkour and Extreme Parkour encode
    their height scans this way; it shrinks the first, widest layer (docs/model.md)."""

    def __init__(self, in_dim: int, map_dim: int, encoder: tuple[int, ...], hidden: tuple[int, ...],
                 out_dim: int) -> None:
        super().__init__()
        if not 0 < map_dim < in_dim or not encoder:
            raise ValueError(f"a map encoder needs 0 < map_dim < in_dim and at least one size, got map_dim "
                             f"{map_dim}, in_dim {in_dim}, encoder {encoder}")
        self.map_dim = map_dim
        self.encoder = nn.Sequential(mlp(map_dim, encoder[:-1], encoder[-1]), nn.ELU(inplace=True))
        self.head = mlp(in_dim - map_dim + encoder[-1], hidden, out_dim)
        self.in_features = in_dim

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        rest, maps = x[..., : -self.map_dim], x[..., -self.map_dim:]
        z = self.encoder(maps)
        # head[0] applied to [rest, z] as two products: the same sum, but backward computes the input gradient
        # of the 64-wide encoding only, not of the whole concatenation (the inputs need none)
        first, r = self.head[0], rest.shape[-1]
        h = nn.functional.linear(rest, first.weight[:, :r], first.bias) + nn.functional.linear(z, first.weight[:, r:])
        for layer in self.head[1:]:
            h = layer(h)
        return h


def in_features(net: nn.Module) -> int:
    """Input size of an actor or critic network (a plain MLP or a :class:`MapEncodedMLP`)."""
    return net.in_features if isinstance(net, MapEncodedMLP) else net[0].in_features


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
        actor_map_dim: int = 0,
        critic_map_dim: int = 0,
        map_encoder: tuple[int, ...] = (),
    ) -> None:
        """``map_encoder`` (hidden sizes, the last one the encoding): encode the last ``actor_map_dim`` actor
        inputs and the last ``critic_map_dim`` critic inputs (the heightmaps) with their own MLP before the
        actor and critic MLPs; () or a zero map size feeds them in directly (the default, legged_gym's)."""
        super().__init__()
        self.actor_norm = RunningNorm(actor_dim) if normalize else nn.Identity()
        self.critic_norm = RunningNorm(critic_dim) if normalize else nn.Identity()

        def net(dim: int, map_dim: int, hidden: tuple[int, ...], out: int) -> nn.Module:
            if map_encoder and map_dim:
                return MapEncodedMLP(dim, map_dim, tuple(map_encoder), hidden, out)
            return mlp(dim, hidden, out)

        self.actor = net(actor_dim, actor_map_dim, actor_hidden, num_actions)
        self.critic = net(critic_dim, critic_map_dim, critic_hidden, 1)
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


def actor_critic_for(cfg, actor_dim: int, critic_dim: int, num_actions: int = 12) -> ActorCritic:
    """The MLP actor-critic of a config (``--model.kind mlp``), with its heightmap encoder if
    ``--ppo.map-encoder`` sets one."""
    from sparsewalk.env.observations import HEIGHTMAP_DIM

    p, e = cfg.ppo, cfg.env
    return ActorCritic(actor_dim, critic_dim, num_actions, p.actor_hidden, p.critic_hidden, p.init_noise_std,
                       p.normalize_obs, actor_map_dim=HEIGHTMAP_DIM if e.policy_heightmaps else 0,
                       critic_map_dim=HEIGHTMAP_DIM if e.privileged_heightmaps else 0,
                       map_encoder=tuple(p.map_encoder))
