"""Sparse-foothold terrains: generators, edge masks, the MuJoCo tile pool and curricula."""

from sparsewalk.terrain.generators import GENERATORS, generate, resolve_type
from sparsewalk.terrain.layout import TileLayout

__all__ = ["GENERATORS", "TileLayout", "generate", "resolve_type"]
