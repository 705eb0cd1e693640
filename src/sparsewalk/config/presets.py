"""Named presets: factory functions that return a full :class:`Config`."""

from __future__ import annotations

import dataclasses
from typing import Callable

from sparsewalk.config.schema import Config, ConfigError, TrainConfig


def flat_blind() -> Config:
    """Blind Lite3 on flat ground: proprioceptive history only (the foundation milestone)."""
    return Config(preset="flat_blind", train=TrainConfig(run_dir="runs/flat_blind"))


def hmap_gt() -> Config:
    """HMap GT (the paper's upper bound): blind proprioception plus the ground-truth body and feet
    heightmaps, no depth, on every terrain type with the level and progressive curricula."""
    base = flat_blind()
    return dataclasses.replace(
        base, preset="hmap_gt",
        env=dataclasses.replace(base.env, terrain="mixed", privileged_heightmaps=True, policy_heightmaps=True),
        train=dataclasses.replace(base.train, run_dir="runs/hmap_gt"),
    )


PRESETS: dict[str, Callable[[], Config]] = {
    "flat_blind": flat_blind,
    "hmap_gt": hmap_gt,
}


def get_preset(name: str) -> Config:
    """Return the named preset, or raise :class:`ConfigError` listing the allowed names."""
    try:
        return PRESETS[name]()
    except KeyError:
        raise ConfigError(f"unknown preset {name!r}: allowed {sorted(PRESETS)}") from None
