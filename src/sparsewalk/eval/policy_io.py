"""Load a trained policy from a checkpoint for eval, play and export."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import torch

from sparsewalk.algo.actor_critic import ActorCritic, actor_critic_for
from sparsewalk.config import Config, get_preset
from sparsewalk.train import checkpoint as ckpt


def load_policy(path: str | Path, preset: str | None = None) -> tuple[ActorCritic, Config, dict]:
    """Return (policy in eval mode, the checkpoint's config, the raw payload).

    If ``preset`` is given, the checkpoint must have been trained with it (architecture fields included).
    """
    payload = ckpt.load(path)
    cfg: Config = payload["config_obj"]
    # evals, play and export run the policy on the host: so do their envs, whatever device it trained on
    # evals, play and export run on the host and on the real tiles (no soft-terrain stage)
    cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, device="cpu"),
                              env=dataclasses.replace(cfg.env, soft_terrain_iterations=0))
    if preset is not None:
        get_preset(preset)  # unknown names fail here, listing the allowed ones
        if preset != cfg.preset:
            raise ckpt.CheckpointError(
                f"checkpoint {path} was trained with preset {cfg.preset!r}, not the requested {preset!r}: "
                f"pass --preset {cfg.preset} or a checkpoint of {preset!r}"
            )
    from sparsewalk.env.observations import obs_dims

    actor_dim, critic_dim = obs_dims(cfg.env)
    if cfg.model.kind == "paper":
        from sparsewalk.models.paper import PaperPolicy

        policy = PaperPolicy.from_config(cfg)
    else:
        policy = actor_critic_for(cfg, actor_dim, critic_dim)
    try:
        policy.load_state_dict(payload["policy"])
    except (RuntimeError, KeyError) as e:
        raise ckpt.CheckpointError(f"checkpoint {path} does not match the {cfg.preset!r} architecture: {e}") from None
    policy.eval()
    return policy, cfg, payload


class Actor:
    """obs dict -> deterministic actions (N, 12) without gradients. For the paper's model it carries the
    recurrent state: call :meth:`done` with the envs whose episode ended after every env step.
    ``last_map`` is the reconstruction (N, 33, 17) of the last call, or None."""

    def __init__(self, policy, gt_map: bool = False) -> None:
        self.policy = policy
        self.recurrent = not isinstance(policy, ActorCritic)
        self.gt_map = gt_map
        self.state: dict[str, torch.Tensor] | None = None
        self.last_map: torch.Tensor | None = None

    @torch.no_grad()
    def __call__(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        if not self.recurrent:
            return self.policy.action_mean(obs["policy"])
        from sparsewalk.algo.paper_ppo import targets_from_critic

        n = obs["policy"].shape[0]
        if self.state is None:
            self.state = self.policy.initial_state(n)
        gt = targets_from_critic(obs["critic"])["hb"] if self.policy.source == "ground_truth" or self.gt_map else None
        use_gt = torch.ones(n, dtype=torch.bool) if self.gt_map else None
        out = self.policy.step(obs["policy"], obs.get("depth"), self.state, gt_map=gt, use_gt=use_gt)
        self.state = out["state"]
        self.last_map = out["refined"]
        return out["mean"]

    def reset(self) -> None:
        """Forget the recurrent state (a new env, possibly of another size)."""
        self.state = None
        self.last_map = None

    def done(self, ended: torch.Tensor) -> None:
        """Zero the recurrent state of envs whose episode ended (bool (N,) or indices)."""
        if self.state is not None:
            for v in self.state.values():
                v[ended] = 0.0


def deterministic_actor(policy, gt_map: bool = False) -> Actor:
    """The :class:`Actor` of a loaded policy (either model kind). ``gt_map`` (a diagnostic for a policy with a
    reconstructor) feeds its estimator the ground-truth H^b instead of the reconstruction, as AdaSmpl does in
    training; the reconstruction still runs, so its error is still measured."""
    if gt_map and (isinstance(policy, ActorCritic) or policy.trcr is None):
        raise ValueError("the ground-truth-map diagnostic needs a policy with a terrain reconstructor (a paper "
                         "model with --model.map-source reconstruction)")
    return Actor(policy, gt_map=gt_map)
