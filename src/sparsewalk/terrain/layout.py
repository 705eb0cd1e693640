"""Tile layouts: the boxes of one terrain tile and its dense height grid.

Tile frame: x runs along the track from 0 (back of the start platform) to ``length``; y is centred on the
track, from -width/2 to width/2; z = 0 is the nominal top of platforms and stones. The pit floor lies at
``-pit_depth``. Robots spawn on the start platform facing +x.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class TileLayout:
    """One generated tile.

    boxes: (K, 6) float64 rows [cx, cy, top_z, sx, sy, bottom_z]: full x/y sizes, box from bottom_z to top_z.
    heights: (H, W) float32 dense height grid; cell (i, j) has its centre at
        x = (j + 0.5) * resolution, y = -width/2 + (i + 0.5) * resolution.
    """

    type: str
    level: int
    boxes: np.ndarray
    heights: np.ndarray
    resolution: float
    length: float
    width: float
    pit_depth: float
    sparse_start: float
    sparse_end: float
    sparse_width: float
    """Width of the sparse region, centred on y = 0 [m]."""
    spawn: tuple[float, float]
    params: dict = field(default_factory=dict)

    @property
    def sparse_length(self) -> float:
        return self.sparse_end - self.sparse_start

    def sparsity(self) -> float:
        """1 - foothold area / area of the sparse region (box tops clipped to the region)."""
        x0, x1 = self.sparse_start, self.sparse_end
        y0, y1 = -self.sparse_width / 2, self.sparse_width / 2
        b = self.boxes
        ix = np.clip(np.minimum(b[:, 0] + b[:, 3] / 2, x1) - np.maximum(b[:, 0] - b[:, 3] / 2, x0), 0, None)
        iy = np.clip(np.minimum(b[:, 1] + b[:, 4] / 2, y1) - np.maximum(b[:, 1] - b[:, 4] / 2, y0), 0, None)
        foothold = float((ix * iy).sum())
        return 1.0 - foothold / ((x1 - x0) * (y1 - y0))

    def height_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Nearest-cell terrain height at tile-frame points; outside the tile: the pit floor."""
        return sample_grid(self.heights, self.resolution, self.width, x, y, -self.pit_depth)


def sample_grid(heights: np.ndarray, res: float, width: float, x, y, outside: float) -> np.ndarray:
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    j = np.floor(x / res).astype(np.int64)
    i = np.floor((y + width / 2) / res).astype(np.int64)
    h, w = heights.shape
    ok = (i >= 0) & (i < h) & (j >= 0) & (j < w)
    out = np.full(x.shape, outside, dtype=np.float32)
    out[ok] = heights[i[ok], j[ok]]
    return out


def rasterize(boxes: np.ndarray, length: float, width: float, res: float, floor: float) -> np.ndarray:
    """Dense (H, W) grid of the highest box top over each cell centre (``floor`` where there is none)."""
    nx, ny = int(round(length / res)), int(round(width / res))
    grid = np.full((ny, nx), floor, dtype=np.float32)
    xc = (np.arange(nx) + 0.5) * res
    yc = -width / 2 + (np.arange(ny) + 0.5) * res
    for cx, cy, top, sx, sy, _ in boxes:
        j0, j1 = np.searchsorted(xc, cx - sx / 2, "left"), np.searchsorted(xc, cx + sx / 2, "right")
        i0, i1 = np.searchsorted(yc, cy - sy / 2, "left"), np.searchsorted(yc, cy + sy / 2, "right")
        if j1 > j0 and i1 > i0:
            np.maximum(grid[i0:i1, j0:j1], top, out=grid[i0:i1, j0:j1])
    return grid
