"""Load a trained policy from a checkpoint for eval, play and export."""

from __future__ import annotations

from pathlib import Path

import torch

from sparsewalk.algo.actor_critic import ActorCritic
from sparsewalk.config import Config, get_preset
from sparsewalk.train import checkpoint as ckpt


def load_policy(path: str | Path, preset: str | None = None) -> tuple[ActorCritic, Config, dict]:
    """Return (policy in eval mode, the checkpoint's config, the raw payload).

    If ``preset`` is given, the checkpoint must have been trained with it (architecture fields included).
    """
    payload = ckpt.load(path)
    cfg: Config = payload["config_obj"]
    if preset is not None:
        get_preset(preset)  # unknown names fail here, listing the allowed ones
        if preset != cfg.preset:
            raise ckpt.CheckpointError(
                f"checkpoint {path} was trained with preset {cfg.preset!r}, not the requested {preset!r}: "
                f"pass --preset {cfg.preset} or a checkpoint of {preset!r}"
            )
    from sparsewalk.env.observations import obs_dims

    p = cfg.ppo
    actor_dim, critic_dim = obs_dims(cfg.env)
    policy = ActorCritic(actor_dim, critic_dim, 12, p.actor_hidden,
                         p.critic_hidden, p.init_noise_std, p.normalize_obs)
    try:
        policy.load_state_dict(payload["policy"])
    except (RuntimeError, KeyError) as e:
        raise ckpt.CheckpointError(f"checkpoint {path} does not match the {cfg.preset!r} architecture: {e}") from None
    policy.eval()
    return policy, cfg, payload


def deterministic_actor(policy: ActorCritic):
    """obs (N, D) -> mean action (N, 12), without gradients."""

    @torch.no_grad()
    def act(obs: torch.Tensor) -> torch.Tensor:
        return policy.action_mean(obs)

    return act
