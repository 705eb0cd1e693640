"""The terrain world: a pool of prebuilt MuJoCo models, one per tile.

The tiles form a grid, rows for levels and columns for types, ``variants`` random tiles per cell. Every env
owns a copy of one tile's model (the robot plus that tile's static boxes), so moving an env to another level
or type only swaps the model it is stepped with: no recompilation at reset. Every model is padded to the same
number of geoms (disabled boxes) so that all of them share one size signature and can be stepped together
by ``mujoco.rollout``. The dense height grids and drop edges of all tiles are stacked into torch tensors for
batched lookups.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import mujoco
import numpy as np
import torch

from sparsewalk.config import NUM_LEVELS, SimConfig, TerrainConfig
from sparsewalk.robots import lite3
from sparsewalk.terrain.edges import EdgeMaskError, EdgeTable, foothold_fractions, tile_edges
from sparsewalk.terrain.generators import generate
from sparsewalk.terrain.layout import TileLayout

STONE_RGBA = (0.55, 0.58, 0.52, 1.0)
PLATFORM_RGBA = (0.42, 0.45, 0.50, 1.0)


# The padding boxes' collision bit: one no geom has in its conaffinity (the robot's and the tiles' use 1 and 2), so
# they never collide, but not 0, which would leave them out of the static bounding-volume hierarchy: the tile
# models then differ in nbvh and so in their mjData layout, which one shared MjData per thread must not (MuJoCo
# 4.2's rollout refuses it; earlier versions ran it).
PADDING_CONTYPE = 4


def build_tile_model(layout: TileLayout, sim: SimConfig, num_boxes: int) -> mujoco.MjModel:
    """Compile the robot with this tile's boxes (padded to ``num_boxes``); the floor plane becomes the pit."""
    spec = mujoco.MjSpec.from_file(str(lite3.MJCF_PATH))
    spec.option.timestep = sim.dt
    spec.option.iterations = sim.solver_iterations
    spec.option.ls_iterations = sim.solver_iterations
    spec.geom("floor").pos = [0.0, 0.0, -layout.pit_depth]
    w = layout.width
    for k in range(num_boxes):
        if k < len(layout.boxes):
            cx, cy, top, sx, sy, bottom = layout.boxes[k]
            platform = sy >= w - 1e-9
            spec.worldbody.add_geom(
                name=f"tile_box_{k}", type=mujoco.mjtGeom.mjGEOM_BOX,
                size=[sx / 2, sy / 2, (top - bottom) / 2], pos=[cx, cy, (top + bottom) / 2],
                contype=1, conaffinity=2, condim=3, rgba=PLATFORM_RGBA if platform else STONE_RGBA,
            )
        else:  # padding: same geom count for every tile, never collides, not drawn
            spec.worldbody.add_geom(name=f"tile_box_{k}", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.01, 0.01, 0.01],
                                    pos=[0.0, 0.0, -50.0], contype=PADDING_CONTYPE, conaffinity=0,
                                    rgba=[0, 0, 0, 0])
    return spec.compile()


def layout_edges(layout: TileLayout, index: int | None = None):
    """The exact drop edges of a tile; a tile whose boxes are degenerate is refused with its name."""
    where = f"tile {index} " if index is not None else "tile "
    try:
        return tile_edges(layout.boxes, name=f"{where}({layout.type} level {layout.level})")
    except EdgeMaskError as e:
        raise EdgeMaskError(f"cannot compute the edge masks: {e}") from None


def sparse_footholds(layout: TileLayout) -> np.ndarray:
    """(B,) bool: the boxes of the sparse part (stones, beams, gap platforms); start and goal platforms out."""
    cx = np.asarray(layout.boxes).reshape(-1, 6)[:, 0]
    return (cx > layout.sparse_start) & (cx < layout.sparse_end)


def edge_fractions(layout: TileLayout, step: float = 0.001) -> tuple[float, float]:
    """(inner, ring): fractions of the sparse part's foothold top area in E_2.5 and in the E_5 ring."""
    return foothold_fractions(layout_edges(layout), sparse_footholds(layout), step)


@dataclass
class TileIndex:
    type: str
    level: int
    variant: int


class TerrainPool:
    """All tiles of a run: layouts, MuJoCo models and stacked torch grids.

    Attributes (P = number of tiles):
        heights: (P, H, W) float32 height grids, padded with each tile's pit floor.
        edges: the exact drop edges (:class:`EdgeTable`) for the feet-edge reward and MEV.
        floor: (P,) pit floor heights; sparse_start, sparse_end: (P,) x of the sparse part; spawn: (P, 2).
        cell[type][level]: list of tile indices of that grid cell.
    """

    def __init__(self, types: tuple[str, ...], cfg: TerrainConfig, sim: SimConfig, variants: int, seed: int,
                 levels: tuple[int, ...] = tuple(range(NUM_LEVELS)),
                 cells: list[tuple[str, int]] | None = None) -> None:
        """``variants`` tiles for every type in ``types`` at every level in ``levels``, from one generator seeded
        with ``seed``. With ``cells`` (a list of (type, level), types among ``types``), only those cells, and each
        drawn as a pool of that one cell would draw it (a generator of its own seeded with ``seed``): so a
        batched sweep plays the very tiles of the one-cell evals (:func:`sparsewalk.eval.crossing.evaluate_sweep`)."""
        self.types, self.cfg = types, cfg
        rng = np.random.default_rng(seed)
        self.layouts: list[TileLayout] = []
        self.index: list[TileIndex] = []
        self.cell: dict[str, dict[int, list[int]]] = {t: {} for t in types}
        plan = cells if cells is not None else [(t, lv) for t in types for lv in levels]
        for t, lv in plan:
            if cells is not None:
                rng = np.random.default_rng(seed)
            for v in range(variants):
                self.cell[t].setdefault(lv, []).append(len(self.layouts))
                self.layouts.append(generate(t, lv, cfg, rng))
                self.index.append(TileIndex(t, lv, v))
        self.num_boxes = max(len(layout.boxes) for layout in self.layouts)
        self.models = [build_tile_model(layout, sim, self.num_boxes) for layout in self.layouts]
        H = max(layout.heights.shape[0] for layout in self.layouts)
        W = max(layout.heights.shape[1] for layout in self.layouts)
        P = len(self.layouts)
        heights = np.empty((P, H, W), dtype=np.float32)
        for p, layout in enumerate(self.layouts):
            heights[p] = -layout.pit_depth
            h, w = layout.heights.shape
            heights[p, :h, :w] = layout.heights
        self.heights = torch.from_numpy(heights)
        self.edges = EdgeTable([layout_edges(layout, p) for p, layout in enumerate(self.layouts)],
                               W * cfg.resolution, cfg.tile_width, cfg.resolution)
        """Exact drop edges of every tile, for the feet-edge reward and MEV (:mod:`sparsewalk.terrain.edges`)."""
        self.floor = torch.tensor([-layout.pit_depth for layout in self.layouts], dtype=torch.float32)
        self.sparse_start = torch.tensor([layout.sparse_start for layout in self.layouts], dtype=torch.float32)
        self.sparse_end = torch.tensor([layout.sparse_end for layout in self.layouts], dtype=torch.float32)
        self.spawn = torch.tensor([layout.spawn for layout in self.layouts], dtype=torch.float32)
        # footholds of the sparse part (x, y, top) per tile, padded by repeating the first one
        holds = []
        for layout in self.layouts:
            b = np.asarray(layout.boxes).reshape(-1, 6)
            ok = ((b[:, 0] > layout.sparse_start) & (b[:, 0] < layout.sparse_end) & (b[:, 3] >= 0.15)
                  & (b[:, 4] >= 0.15) & (np.abs(b[:, 1]) < layout.sparse_width / 2))
            h = b[ok][:, :3] if ok.any() else np.array([[layout.spawn[0], layout.spawn[1], 0.0]])
            holds.append(h)
        K = max(len(h) for h in holds)
        self.footholds = torch.tensor(np.stack([np.concatenate([h, np.repeat(h[:1], K - len(h), 0)]) for h in holds]),
                                      dtype=torch.float32)
        """(P, K, 3) sparse-part footholds [x, y, top] of every tile (spawn points for ``spawn_on_track``)."""
        self.num_footholds = torch.tensor([len(h) for h in holds])
        self.type_id = torch.tensor([types.index(i.type) for i in self.index])
        self.level = torch.tensor([i.level for i in self.index])

    def soft_model(self, sim: SimConfig) -> mujoco.MjModel:
        """Soft terrain's physics: the robot on one flat box under the whole tile (every tile's extent), padded
        to the pool's geom count, so that it steps with the tile models."""
        length = max(layout.length for layout in self.layouts)
        width = self.cfg.tile_width
        flat = dataclasses.replace(self.layouts[0], type="soft", boxes=np.array([[length / 2, 0.0, 0.0, length, width,
                                                                                   -0.5]]), pit_depth=0.5)
        return build_tile_model(flat, sim, self.num_boxes)

    TENSORS = ("heights", "floor", "sparse_start", "sparse_end", "spawn", "footholds",
               "num_footholds", "type_id", "level")

    def to(self, device) -> "TerrainPool":
        """Move the per-tile tables (heights, edges, spawn points, ...) to ``device``, in place."""
        for name in self.TENSORS:
            setattr(self, name, getattr(self, name).to(device))
        self.edges.to(device)
        return self

    def __len__(self) -> int:
        return len(self.layouts)

    def tiles_of(self, type_: str, level: int) -> list[int]:
        return self.cell[type_][level]
