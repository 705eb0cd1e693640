"""One pure function per terrain type: ``(difficulty, cfg, rng) -> TileLayout``.

``difficulty`` is level / 9 in [0, 1]; every (easy, hard) pair of :class:`TerrainConfig` is interpolated
linearly with it (paper, Appendix B). The same generator state gives the same tile.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from sparsewalk.config import NUM_LEVELS, TERRAIN_TYPES, ConfigError, TerrainConfig
from sparsewalk.terrain.layout import TileLayout, rasterize

Generator = Callable[[float, TerrainConfig, np.random.Generator], TileLayout]


def lerp(pair: tuple[float, float], d: float) -> float:
    return pair[0] + (pair[1] - pair[0]) * d


class _Builder:
    """Collects boxes: platforms and stones all reach down to the pit floor."""

    def __init__(self, cfg: TerrainConfig, rng: np.random.Generator, d: float) -> None:
        self.cfg, self.rng = cfg, rng
        self.height_variation = lerp(cfg.height_variation, d)
        self.pit = float(rng.uniform(*cfg.pit_depth))
        self.rows: list[tuple[float, float, float, float, float, float]] = []

    def box(self, x0: float, x1: float, y0: float, y1: float, top: float = 0.0) -> None:
        self.rows.append(((x0 + x1) / 2, (y0 + y1) / 2, top, x1 - x0, y1 - y0, -self.pit))

    def top(self) -> float:
        h = self.height_variation
        return float(self.rng.uniform(-h, h)) if h > 0 else 0.0

    def finish(self, type_: str, d: float, sparse_end: float, sparse_width: float, params: dict) -> TileLayout:
        c = self.cfg
        w = c.tile_width
        self.box(0.0, c.start_length, -w / 2, w / 2)
        self.box(sparse_end, sparse_end + c.goal_length, -w / 2, w / 2)
        boxes = np.array(self.rows, dtype=np.float64).reshape(-1, 6)
        length = sparse_end + c.goal_length
        # Round the tile length up to whole grid cells.
        length = math.ceil(length / c.resolution - 1e-9) * c.resolution
        heights = rasterize(boxes, length, w, c.resolution, -self.pit)
        params = {"pit_depth": self.pit, **params}
        return TileLayout(type=type_, level=int(round(d * (NUM_LEVELS - 1))), boxes=boxes, heights=heights,
                          resolution=c.resolution, length=length, width=w, pit_depth=self.pit,
                          sparse_start=c.start_length, sparse_end=sparse_end, sparse_width=sparse_width, spawn=(c.start_length / 2, 0.0),
                          params=params)


def _stones(d: float, cfg: TerrainConfig, rng: np.random.Generator, scale: float, name: str) -> TileLayout:
    b = _Builder(cfg, rng, d)
    s, gx, gy = lerp(cfg.stone_size, d), lerp(cfg.stone_gap_x, d), lerp(cfg.stone_gap_y, d)
    rs, rr = lerp(cfg.stone_jitter, d) * scale, lerp(cfg.row_jitter, d) * scale
    px, py = s + gx, s + gy
    nx = math.ceil(cfg.sparse_length / px - 1e-9)
    ny = max(1, math.floor(cfg.tile_width / py + 1e-9))
    x0, x1 = cfg.start_length, cfg.start_length + nx * px
    width = ny * py
    margin = 0.01  # boundary stones are kept this far from the platforms
    for row in range(ny):
        row_dx = rng.uniform(-rr * gx, rr * gx)
        cy_nom = -width / 2 + (row + 0.5) * py
        for col in range(nx):
            cx = x0 + (col + 0.5) * px + row_dx + rng.uniform(-rs * gx, rs * gx)
            cx = min(max(cx, x0 + margin + s / 2), x1 - margin - s / 2)
            cy = cy_nom + rng.uniform(-rs * gy, rs * gy)
            b.box(cx - s / 2, cx + s / 2, cy - s / 2, cy + s / 2, b.top())
    return b.finish(name, d, x1, width, {"stone_size": s, "gap_x": gx, "gap_y": gy, "stone_jitter": rs,
                                         "row_jitter": rr, "rows": ny, "columns": nx})


def stepping_stones_low(d: float, cfg: TerrainConfig, rng: np.random.Generator) -> TileLayout:
    """Stepping stones, lower-randomness set: jitters scaled by ``cfg.low_randomness_scale``."""
    return _stones(d, cfg, rng, cfg.low_randomness_scale, "stepping_stones_low")


def stepping_stones_high(d: float, cfg: TerrainConfig, rng: np.random.Generator) -> TileLayout:
    """Stepping stones, higher-randomness set: the full per-stone and per-row jitters."""
    return _stones(d, cfg, rng, 1.0, "stepping_stones_high")


def balance_beams(d: float, cfg: TerrainConfig, rng: np.random.Generator) -> TileLayout:
    """Two rows of offset stones, one under each side of the robot, that close in and narrow into a single
    beam (0.175 m at level 9).

    Appendix B: "the balance beams start from two rows of offset stones and progressively form a single row
    by reducing the spacing and width of stones". Row +y holds stones of ``beam_stone_length`` with
    ``beam_stone_gap`` between them; row -y is the same, offset by half a pitch. As the rows close in
    (``beam_row_offset`` 0.5 -> 0) and narrow (``beam_width`` 0.4 -> 0.175), the gap grows to the stone
    length, so that at level 9 the two rows' stones fill one line. While the rows overlap across the track,
    stones are half a pitch long, so the two rows' stones abut. Every stone has its own top (±5 cm); once the
    rows coincide they are one continuous beam, one box with one height variation (docs/terrain.md)."""
    d = d ** cfg.beam_level_power  # 1: Appendix B's linear ladder
    # training only: a share of the tiles are one continuous beam (no draw at 0, so Appendix B's tiles stay as they are)
    continuous = cfg.beam_continuous_share > 0 and rng.random() < cfg.beam_continuous_share
    b = _Builder(cfg, rng, d)
    w, off, L0 = lerp(cfg.beam_width, d), lerp(cfg.beam_row_offset, d), cfg.beam_stone_length
    pitch = L0 + lerp(cfg.beam_stone_gap, d)
    x0 = cfg.start_length
    x1 = x0 + math.ceil(cfg.sparse_length / pitch - 1e-9) * pitch
    if continuous:
        w, off = lerp(cfg.beam_continuous_width, d), 0.0
    if continuous or (off <= 1e-9 and pitch <= 2 * L0 + 1e-9):  # the rows have closed into one line
        b.box(x0, x1, -w / 2, w / 2, b.top())
        L = x1 - x0
    else:
        L = min(L0, pitch / 2) if off < w else L0  # rows that overlap across the track abut, never overlap
        for row, (cy, shift) in enumerate(((off / 2, 0.0), (-off / 2, pitch / 2))):
            x = x0 + shift
            while x < x1 - 1e-9:
                b.box(x, min(x + L, x1), cy - w / 2, cy + w / 2, b.top())
                x += pitch
            if shift > pitch - L:  # the offset row starts with the part of a stone that reaches past the platform
                b.box(x0, x0 + shift - (pitch - L), cy - w / 2, cy + w / 2, b.top())
    return b.finish("balance_beams", d, x1, off + w, {"stone_width": w, "row_offset": off, "stone_length": L,
                                                     "pitch": pitch, "continuous": off <= 1e-9})


def stepping_beams(d: float, cfg: TerrainConfig, rng: np.random.Generator) -> TileLayout:
    """Rows of stones that shorten along x and close in along y into beams across the track
    (0.15 m beams with 0.275 m gaps at level 9).

    Positional randomisation, as the stones' "maximum randomization" (Fig. 5): every beam (one line of
    stones across the track) is shifted along x by U(-r, r) x gap, r = ``row_jitter`` (0 -> 0.48), and every
    stone along y by U(-s, s) x row spacing, s = ``stone_jitter`` (0 -> 0.48; nothing once the rows merge).
    Neighbours never overlap (relative shifts stay below the gap and the spacing)."""
    b = _Builder(cfg, rng, d)
    L, g = lerp(cfg.stepping_beam_length, d), lerp(cfg.stepping_beam_gap, d)
    sy, sp, rows = cfg.stepping_beam_stone_width, lerp(cfg.stepping_beam_spacing_y, d), cfg.stepping_beam_rows
    rx, ry = lerp(cfg.row_jitter, d), lerp(cfg.stone_jitter, d)
    p = L + g
    n = math.ceil(cfg.sparse_length / p - 1e-9)
    x0 = cfg.start_length
    x1 = x0 + n * p
    width = rows * sy + (rows - 1) * sp
    margin = 0.01  # beams next to a platform are kept this far from it
    for k in range(n):
        cx = x0 + (k + 0.5) * p + rng.uniform(-rx * g, rx * g)
        cx = min(max(cx, x0 + margin + L / 2), x1 - margin - L / 2)
        top = b.top()  # one height per beam, so merged stones form one flat beam
        for r in range(rows):
            y0 = -width / 2 + r * (sy + sp) + (rng.uniform(-ry * sp, ry * sp) if sp > 0 else 0.0)
            b.box(cx - L / 2, cx + L / 2, y0, y0 + sy, top)
    return b.finish("stepping_beams", d, x1, width, {"beam_length": L, "gap": g, "row_spacing": sp,
                                                     "rows": rows, "beam_jitter": rx, "stone_jitter": ry})


def gaps(d: float, cfg: TerrainConfig, rng: np.random.Generator) -> TileLayout:
    """Platforms separated by gaps of [0.1 -> 0.7] m."""
    b = _Builder(cfg, rng, d)
    g, P, w = lerp(cfg.gap_width, d), cfg.gap_platform_length, cfg.tile_width
    n = math.ceil((cfg.sparse_length - g) / (g + P) - 1e-9)
    x = cfg.start_length
    for _ in range(n):
        x += g
        b.box(x, x + P, -w / 2, w / 2, b.top())
        x += P
    return b.finish("gaps", d, x + g, w, {"gap_width": g, "platform_length": P, "platforms": n})


def flat(d: float, cfg: TerrainConfig, rng: np.random.Generator) -> TileLayout:
    """Flat auxiliary terrain: one platform over the whole track."""
    b = _Builder(cfg, rng, d)
    x0, x1 = cfg.start_length, cfg.start_length + cfg.sparse_length
    b.box(x0, x1, -cfg.tile_width / 2, cfg.tile_width / 2)
    return b.finish("flat", d, x1, cfg.tile_width, {})


GENERATORS: dict[str, Generator] = {
    "stepping_stones_low": stepping_stones_low,
    "stepping_stones_high": stepping_stones_high,
    "balance_beams": balance_beams,
    "stepping_beams": stepping_beams,
    "gaps": gaps,
    "flat": flat,
}
assert tuple(GENERATORS) == TERRAIN_TYPES

ALIASES = {"stepping_stones": "stepping_stones_low"}
"""``stepping_stones`` names the lower-randomness set (the paper's level-3 milestone terrain)."""


def resolve_type(name: str) -> str:
    name = ALIASES.get(name, name)
    if name not in GENERATORS:
        raise ConfigError(f"unknown terrain type {name!r}: allowed {sorted(set(GENERATORS) | set(ALIASES))}")
    return name


def generate(type_: str, level: int, cfg: TerrainConfig, rng: np.random.Generator) -> TileLayout:
    """Generate a tile of ``type_`` at ``level`` (0-9)."""
    type_ = resolve_type(type_)
    if not (isinstance(level, (int, np.integer)) and 0 <= level < NUM_LEVELS):
        raise ConfigError(f"invalid terrain level {level!r}: allowed integers 0-{NUM_LEVELS - 1}")
    return GENERATORS[type_](level / (NUM_LEVELS - 1), cfg, rng)
