"""Frozen, keyword-only configuration dataclasses and the named presets."""

from sparsewalk.config.schema import (
    CommandConfig,
    Config,
    ConfigError,
    EnvConfig,
    ObsConfig,
    PPOConfig,
    RandomizationConfig,
    RewardConfig,
    SimConfig,
    TerminationConfig,
    TrainConfig,
)
from sparsewalk.config.presets import PRESETS, get_preset

__all__ = [
    "CommandConfig",
    "Config",
    "ConfigError",
    "EnvConfig",
    "ObsConfig",
    "PPOConfig",
    "PRESETS",
    "RandomizationConfig",
    "RewardConfig",
    "SimConfig",
    "TerminationConfig",
    "TrainConfig",
    "get_preset",
]
