"""Batched locomotion environment (torch over (num_envs, ...) tensors)."""

from sparsewalk.env.env import LocomotionEnv

__all__ = ["LocomotionEnv"]
