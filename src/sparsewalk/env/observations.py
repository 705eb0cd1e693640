"""Observation o_t (paper eq. 1) and privileged state s_t (eq. 2, without heightmaps for now)."""

from __future__ import annotations

import torch

from sparsewalk.config import ObsConfig
from sparsewalk.env.state import RobotState

PROPRIO_DIM = 45
"""o_t = [omega (3), g (3), cmd (3), q - q_default (12), qd (12), a_{t-1} (12)]."""
PRIVILEGED_DIM = 3 + 4
"""s_t = [v (3), foot contacts (4)]."""


HEIGHTMAP_DIM = 33 * 17 + 4 * 25
"""H^b (33 x 17) and H^f (4 feet x 5 x 5), flattened."""


def obs_dims(env_cfg) -> tuple[int, int]:
    """(actor, critic) input sizes for an :class:`EnvConfig`."""
    actor = env_cfg.obs.history * PROPRIO_DIM + (HEIGHTMAP_DIM if env_cfg.policy_heightmaps else 0)
    critic = PROPRIO_DIM + PRIVILEGED_DIM + (HEIGHTMAP_DIM if env_cfg.privileged_heightmaps else 0)
    return actor, critic


def proprio_scales(cfg: ObsConfig) -> torch.Tensor:
    """(45,) multiplicative scales of o_t."""
    return torch.cat([
        torch.full((3,), cfg.scale_ang_vel),
        torch.ones(3),
        torch.tensor([cfg.scale_lin_vel, cfg.scale_lin_vel, cfg.scale_yaw_cmd]),
        torch.full((12,), cfg.scale_dof_pos),
        torch.full((12,), cfg.scale_dof_vel),
        torch.ones(12),
    ])


def proprio_noise(cfg: ObsConfig) -> torch.Tensor:
    """(45,) uniform noise amplitudes of o_t, in scaled units (legged_gym's noise vector)."""
    if not cfg.noise:
        return torch.zeros(PROPRIO_DIM)
    lvl = cfg.noise_level
    return torch.cat([
        torch.full((3,), cfg.noise_ang_vel * lvl * cfg.scale_ang_vel),
        torch.full((3,), cfg.noise_gravity * lvl),
        torch.zeros(3),
        torch.full((12,), cfg.noise_dof_pos * lvl * cfg.scale_dof_pos),
        torch.full((12,), cfg.noise_dof_vel * lvl * cfg.scale_dof_vel),
        torch.zeros(12),
    ])


def proprio(s: RobotState, scales: torch.Tensor, clip: float) -> torch.Tensor:
    """(N, 45) noise-free scaled o_t. Its previous action is the one just applied (``s.actions``)."""
    raw = torch.cat([s.ang_vel, s.gravity, s.commands, s.dof_pos - s.default_pose, s.dof_vel, s.actions], -1)
    return (raw * scales).clamp(-clip, clip)


def privileged(s: RobotState, cfg: ObsConfig) -> torch.Tensor:
    """(N, 7) s_t = [v * scale_lin_vel, foot contacts]."""
    return torch.cat([s.lin_vel * cfg.scale_lin_vel, s.foot_contact.float()], -1)
