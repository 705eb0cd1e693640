"""Velocity-command sampling (paper, Sec. II-C)."""

from __future__ import annotations

import torch

from sparsewalk.config import CommandConfig


def sample_commands(n: int, cfg: CommandConfig, gen: torch.Generator) -> torch.Tensor:
    """(n, 3) commands [vx, vy, yaw rate]: vx ~ U(range), vx < min_forward -> 0, vy = 0, and the yaw rate is
    drawn from its range only where vx = 0."""
    lo, hi = cfg.lin_vel_x
    vx = lo + (hi - lo) * torch.rand(n, generator=gen)
    vx = torch.where(vx < cfg.min_forward, torch.zeros_like(vx), vx)
    ylo, yhi = cfg.ang_vel_yaw
    yaw = ylo + (yhi - ylo) * torch.rand(n, generator=gen)
    yaw = torch.where(vx == 0, yaw, torch.zeros_like(yaw))
    return torch.stack([vx, torch.zeros_like(vx), yaw], dim=-1)
