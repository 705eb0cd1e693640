"""Named presets: factory functions that return a full :class:`Config`."""

from __future__ import annotations

from typing import Callable

from sparsewalk.config.schema import Config, ConfigError, TrainConfig


def flat_blind() -> Config:
    """Blind Lite3 on flat ground: proprioceptive history only (the foundation milestone)."""
    return Config(preset="flat_blind", train=TrainConfig(run_dir="runs/flat_blind"))


PRESETS: dict[str, Callable[[], Config]] = {
    "flat_blind": flat_blind,
}


def get_preset(name: str) -> Config:
    """Return the named preset, or raise :class:`ConfigError` listing the allowed names."""
    try:
        return PRESETS[name]()
    except KeyError:
        raise ConfigError(f"unknown preset {name!r}: allowed {sorted(PRESETS)}") from None
