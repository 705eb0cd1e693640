"""The per-step robot state that observations, rewards and terminations are computed from."""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass
class RobotState:
    """Derived quantities of one control step, all (N, ...) float32.

    Forces are the contact forces exerted *on* the robot's geoms, in the world frame [N].
    """

    base_pos: torch.Tensor  # (N, 3) world
    base_quat: torch.Tensor  # (N, 4) wxyz
    lin_vel: torch.Tensor  # (N, 3) body frame [m/s]
    ang_vel: torch.Tensor  # (N, 3) body frame [rad/s]
    gravity: torch.Tensor  # (N, 3) unit gravity in the body frame
    rpy: torch.Tensor  # (N, 3) roll, pitch, yaw [rad]
    dof_pos: torch.Tensor  # (N, 12) [rad]
    dof_vel: torch.Tensor  # (N, 12) [rad/s]
    dof_acc: torch.Tensor  # (N, 12) finite difference over one control step [rad/s^2]
    torques: torch.Tensor  # (N, 12) [N m]
    foot_force: torch.Tensor  # (N, 4, 3)
    leg_force: torch.Tensor  # (N, 8, 3) thighs and shanks
    torso_contact: torch.Tensor  # (N,) bool
    commands: torch.Tensor  # (N, 3) vx [m/s], vy [m/s], yaw rate [rad/s]
    actions: torch.Tensor  # (N, 12) a_t
    last_actions: torch.Tensor  # (N, 12) a_{t-1}
    last_last_actions: torch.Tensor  # (N, 12) a_{t-2}
    default_pose: torch.Tensor  # (12,)
    foot_contact: torch.Tensor  # (N, 4) bool
    foot_pos: torch.Tensor  # (N, 4, 3) world positions of the foot centres
    feet_edge: torch.Tensor  # (N, 4) sum_d omega_d E_d[p_i] at each foot (0 on flat ground)
    foothold_miss: torch.Tensor | None = None  # (N, 4) bool: soft terrain, a touchdown over a pit of the tile
    torso_clearance: torch.Tensor | None = None  # (N,) base height above the highest terrain under the torso [m]
