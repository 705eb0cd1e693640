"""Edge masks E_d (paper, Appendix A).

Vertical edges are cells whose height differs from a 4-neighbour by more than ``slope * resolution``
(slope = rise / run). The higher cell of each such pair is the edge of a foothold. The edge cells are dilated
with a disk of radius d; the outer mask (5 cm) excludes the inner one (2.5 cm).
"""

from __future__ import annotations

import numpy as np

EDGE_DISTANCES = (0.025, 0.05)
"""dist = [2.5, 5.0] cm."""
EDGE_WEIGHTS = (1.0, 0.5)
"""omega_d = [1.0, 0.5]."""


def edge_cells(heights: np.ndarray, res: float, slope: float = 1.0) -> np.ndarray:
    """(H, W) bool: upper cells of vertical edges."""
    step = slope * res
    edge = np.zeros(heights.shape, dtype=bool)
    dx = heights[:, 1:] - heights[:, :-1]
    edge[:, :-1] |= dx < -step  # the cell is higher than its +x neighbour
    edge[:, 1:] |= dx > step
    dy = heights[1:, :] - heights[:-1, :]
    edge[:-1, :] |= dy < -step
    edge[1:, :] |= dy > step
    return edge


def dilate(mask: np.ndarray, radius_cells: float) -> np.ndarray:
    """Binary dilation with a disk: cells within ``radius_cells`` (centre to centre) of a set cell."""
    r = int(np.floor(radius_cells + 1e-9))
    out = mask.copy()
    h, w = mask.shape
    for di in range(-r, r + 1):
        for dj in range(-r, r + 1):
            if di * di + dj * dj > radius_cells * radius_cells + 1e-9 or (di == 0 and dj == 0):
                continue
            src = mask[max(0, -di): h - max(0, di), max(0, -dj): w - max(0, dj)]
            out[max(0, di): h - max(0, -di), max(0, dj): w - max(0, -dj)] |= src
    return out


def edge_masks(heights: np.ndarray, res: float, slope: float = 1.0,
               distances: tuple[float, float] = EDGE_DISTANCES) -> np.ndarray:
    """(H, W) uint8: 1 inside E_2.5 (within distances[0] of an edge), 2 in the E_5 ring, 0 elsewhere."""
    edge = edge_cells(heights, res, slope)
    inner = dilate(edge, distances[0] / res)
    outer = dilate(edge, distances[1] / res) & ~inner
    return inner.astype(np.uint8) + 2 * outer.astype(np.uint8)


def edge_penalty_table(weights: tuple[float, float] = EDGE_WEIGHTS) -> np.ndarray:
    """Mask code -> sum_d omega_d E_d: code 0 -> 0, 1 -> omega_inner, 2 -> omega_outer."""
    return np.array([0.0, weights[0], weights[1]], dtype=np.float32)
