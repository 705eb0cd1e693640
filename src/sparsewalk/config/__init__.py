"""Frozen, keyword-only configuration dataclasses and the named presets."""

from sparsewalk.config.schema import (
    CommandConfig,
    CurriculumConfig,
    DepthConfig,
    Config,
    ConfigError,
    EnvConfig,
    ModelConfig,
    ObsConfig,
    PPOConfig,
    RandomizationConfig,
    RewardConfig,
    SimConfig,
    TERRAIN_TYPES,
    NUM_LEVELS,
    TerrainConfig,
    TerminationConfig,
    TrainConfig,
)
from sparsewalk.config.presets import PRESETS, get_preset

__all__ = [
    "CommandConfig",
    "CurriculumConfig",
    "DepthConfig",
    "Config",
    "ConfigError",
    "EnvConfig",
    "ModelConfig",
    "ObsConfig",
    "PPOConfig",
    "PRESETS",
    "RandomizationConfig",
    "RewardConfig",
    "SimConfig",
    "TERRAIN_TYPES",
    "NUM_LEVELS",
    "TerrainConfig",
    "TerminationConfig",
    "TrainConfig",
    "get_preset",
]
