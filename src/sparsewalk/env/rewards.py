"""Reward terms of the paper's Table 1 as small pure functions, and the name -> (function, weight) table.

Each function maps a :class:`RobotState` (and the reward config) to an (N,) tensor *before* weighting.
"""

from __future__ import annotations

from typing import Callable

import torch

from sparsewalk.config import RewardConfig
from sparsewalk.env.state import RobotState

RewardFn = Callable[[RobotState, RewardConfig], torch.Tensor]


def lin_vel_tracking(s: RobotState, cfg: RewardConfig) -> torch.Tensor:
    """exp(-||min(v, v_cmd) - v_cmd||^2 / sigma).

    The min is applied on the forward axis only: walking faster than commanded is not penalised, as in
    the paper. Applied literally to the lateral axis (command 0) it would reward drifting to +y, so the
    lateral error is the plain difference.
    """
    ex = torch.minimum(s.lin_vel[:, 0], s.commands[:, 0]) - s.commands[:, 0]
    ey = s.lin_vel[:, 1] - s.commands[:, 1]
    return torch.exp(-(ex.square() + ey.square()) / cfg.tracking_sigma)


def ang_vel_tracking(s: RobotState, cfg: RewardConfig) -> torch.Tensor:
    return torch.exp(-(s.ang_vel[:, 2] - s.commands[:, 2]).square() / cfg.tracking_sigma)


def lin_vel_z(s: RobotState, cfg: RewardConfig) -> torch.Tensor:
    return s.lin_vel[:, 2].square()


def ang_vel_xy(s: RobotState, cfg: RewardConfig) -> torch.Tensor:
    return s.ang_vel[:, :2].square().sum(-1)


def orientation(s: RobotState, cfg: RewardConfig) -> torch.Tensor:
    return s.gravity[:, :2].square().sum(-1)


def torques(s: RobotState, cfg: RewardConfig) -> torch.Tensor:
    return s.torques.square().sum(-1)


def action_rate(s: RobotState, cfg: RewardConfig) -> torch.Tensor:
    return (s.actions - s.last_actions).square().sum(-1)


def smoothness(s: RobotState, cfg: RewardConfig) -> torch.Tensor:
    return (s.actions - 2 * s.last_actions + s.last_last_actions).square().sum(-1)


def joint_power(s: RobotState, cfg: RewardConfig) -> torch.Tensor:
    return (s.torques.abs() * s.dof_vel.abs()).sum(-1)


def joint_acc(s: RobotState, cfg: RewardConfig) -> torch.Tensor:
    return s.dof_acc.square().sum(-1)


def joint_error(s: RobotState, cfg: RewardConfig) -> torch.Tensor:
    return (s.dof_pos - s.default_pose).square().sum(-1)


def collision(s: RobotState, cfg: RewardConfig) -> torch.Tensor:
    return (s.leg_force.norm(dim=-1) > 0.1).float().sum(-1)


def stumble(s: RobotState, cfg: RewardConfig) -> torch.Tensor:
    fxy = s.foot_force[..., :2].norm(dim=-1)
    fz = s.foot_force[..., 2].abs()
    return (fxy > 4.0 * fz).any(dim=-1).float()


def feet_edge(s: RobotState, cfg: RewardConfig) -> torch.Tensor:
    """sum_i c_i sum_d omega_d E_d[p_i] (paper eq. 3, before its negative weight)."""
    return (s.foot_contact.float() * s.feet_edge).sum(-1)


def foothold(s: RobotState, cfg: RewardConfig) -> torch.Tensor:
    """Soft terrain: touchdowns over a pit of the sparse tile this step (0 elsewhere)."""
    if s.foothold_miss is None:
        return torch.zeros(s.base_pos.shape[0])
    return s.foothold_miss.float().sum(-1)


def torso_clearance(s: RobotState, cfg: RewardConfig) -> torch.Tensor:
    """max(0, target - base height above the highest terrain under the torso) [m]; 0 without heightmaps."""
    if s.torso_clearance is None:
        return torch.zeros(s.base_pos.shape[0])
    return (cfg.torso_clearance_target - s.torso_clearance).clamp(min=0.0)


REWARD_FUNCTIONS: dict[str, RewardFn] = {
    "lin_vel_tracking": lin_vel_tracking,
    "ang_vel_tracking": ang_vel_tracking,
    "lin_vel_z": lin_vel_z,
    "ang_vel_xy": ang_vel_xy,
    "orientation": orientation,
    "torques": torques,
    "action_rate": action_rate,
    "smoothness": smoothness,
    "joint_power": joint_power,
    "joint_acc": joint_acc,
    "joint_error": joint_error,
    "collision": collision,
    "stumble": stumble,
    "feet_edge": feet_edge,
    "foothold": foothold,
    "torso_clearance": torso_clearance,
}


def reward_table(cfg: RewardConfig) -> dict[str, tuple[RewardFn, float]]:
    """Name -> (function, weight) for every term with a non-zero weight."""
    table = {}
    for name, weight in cfg.weights().items():
        if name not in REWARD_FUNCTIONS:
            raise KeyError(f"reward {name!r} has a weight but no function; known: {sorted(REWARD_FUNCTIONS)}")
        if weight != 0.0:
            table[name] = (REWARD_FUNCTIONS[name], weight)
    return table


def compute_rewards(
    s: RobotState, cfg: RewardConfig, table: dict[str, tuple[RewardFn, float]], dt: float
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Total reward (N,) and each weighted term (N,), weights scaled by the control period ``dt``."""
    terms = {name: fn(s, cfg) * (weight * dt) for name, (fn, weight) in table.items()}
    total = torch.stack(list(terms.values())).sum(0)
    if cfg.only_positive:
        total = total.clamp(min=0.0)
    return total, terms
