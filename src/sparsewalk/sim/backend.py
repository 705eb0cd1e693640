"""The physics boundary.

The env is torch code over batched tensors and knows nothing of the engine. A backend only loads the
model, writes the state of chosen envs, applies PD targets for one control step (``decimation``
physics steps) and exposes the state as tensors. Randomised physical parameters are set per env.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import torch

from sparsewalk.config import ConfigError, SimConfig


@dataclass(frozen=True)
class SensorLayout:
    """Column slices of the backend's sensor tensor (N, nsensordata)."""

    foot_force: slice
    """4 feet x 3: world-frame net contact force on each foot [N] (sign: force of the foot on the world)."""
    leg_force: slice
    """8 x 3: thighs and shanks, in leg order (FL thigh, FL shank, FR thigh, ...)."""
    torso_contact: slice
    """1: number of torso contacts found."""
    joint_torque: slice
    """12: actuator torques [N m]."""
    foot_pos: slice
    """4 x 3: world positions of the foot centres [m]."""


class PhysicsBackend(Protocol):
    """What the env needs from an engine. Tensors are (num_envs, ...), float64 on the backend's device."""

    num_envs: int
    nq: int
    nv: int
    sensors: SensorLayout

    @property
    def qpos(self) -> torch.Tensor:
        """(N, nq): base position (3), base quaternion wxyz (4), joint positions (12)."""

    @property
    def qvel(self) -> torch.Tensor:
        """(N, nv): base linear velocity, world frame (3); base angular velocity, body frame (3); joints (12)."""

    @property
    def sensordata(self) -> torch.Tensor:
        """(N, nsensordata) after the last physics step; see :attr:`sensors`."""

    def set_state(self, env_ids: torch.Tensor, qpos: torch.Tensor, qvel: torch.Tensor) -> None:
        """Overwrite the state of ``env_ids``."""

    def step(self, targets: torch.Tensor) -> None:
        """Hold joint-position targets (N, 12) for one control step, or give them per physics step
        (N, decimation, 12): an actuator delay keeps the previous targets for the first few."""

    def set_params(self, env_ids: torch.Tensor, params: dict[str, torch.Tensor]) -> None:
        """Set randomised parameters (keys: friction, added_mass, com_offset, kp, kd) of ``env_ids``."""

    def set_models(self, env_ids: torch.Tensor, models: list) -> None:
        """Step ``env_ids`` with these models (a terrain tile each); randomised parameters are kept."""

    def state_dict(self) -> dict:
        """Everything needed to continue exactly (physics state, per-env parameters)."""

    def load_state_dict(self, state: dict) -> None:
        """Inverse of :meth:`state_dict`."""

    def close(self) -> None:
        """Release threads and buffers."""


def make_backend(cfg: SimConfig, num_envs: int, template=None) -> PhysicsBackend:
    """Build the backend named by ``cfg.backend``; ``template`` is the model every env starts with
    (default: the robot on a flat floor)."""
    if cfg.backend == "mujoco":
        from sparsewalk.sim.mujoco_cpu import MujocoCpuBackend

        return MujocoCpuBackend(cfg, num_envs, template)
    if cfg.backend == "warp":
        from sparsewalk.sim.mujoco_warp import MujocoWarpBackend

        return MujocoWarpBackend(cfg, num_envs, template)
    raise ConfigError(f"unknown sim backend {cfg.backend!r}: allowed ['mujoco', 'warp']")
