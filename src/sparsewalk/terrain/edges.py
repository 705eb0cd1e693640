"""Edge masks E_d (paper, eq. 3 and Appendix A), computed exactly from the tile's boxes.

The paper marks foot positions within d of a terrain edge, dist = [2.5, 5.0] cm with weights [1.0, 0.5], the
outer mask excluding the inner one. It finds vertical edges by a slope test on the terrain mesh and dilates
them. We have the boxes themselves, so the distance is computed analytically instead of on a grid:

- **Drop edges.** A side of a box is an edge where the surface just beyond it is more than
  :data:`DROP_THRESHOLD` (2 cm, the old grid test's step at its 2 cm cells) below the box top: the pit, or
  a neighbouring box that much lower. Where an abutting box is at most 2 cm lower, or higher, the side is not
  an edge (one beam made of several boxes has no edges inside it). Each side keeps the intervals along it
  that drop.
- **E_d[p]**: the Euclidean distance from the foot's (x, y) to the nearest drop edge of the box it stands on
  is at most d. A foot stands on the box whose footprint contains it; one on no box (centred just beyond an
  edge, over the pit) rests on the boxes whose footprint grown by the foot radius (:data:`FOOT_MARGIN`, the
  Lite3 foot sphere) contains it. A foot on a lower box beside a higher one is not on the higher one's edge. Inside a box this is the exact distance to that box's drop edges; on a 0.2 m stone the inner mask
  covers 1 - 0.15^2/0.2^2 = 43.75 % of the top and the ring 31.25 %.

At run time a foot's candidate boxes come from a coarse index grid (:data:`INDEX_CELLS` terrain cells per
index cell), so the cost per foot is a few box tests, not a search over the tile.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from sparsewalk.config import ConfigError

try:
    import numba
except ImportError:  # numba is optional: the torch path gives the same codes
    numba = None

EDGE_DISTANCES = (0.025, 0.05)
"""dist = [2.5, 5.0] cm."""
EDGE_WEIGHTS = (1.0, 0.5)
"""omega_d = [1.0, 0.5]."""
DROP_THRESHOLD = 0.02
"""A box side is an edge where the surface beyond it is more than this below the top [m]."""
FOOT_MARGIN = 0.022
"""Foot sphere radius of ``lite3.xml`` [m]: a foot this close outside a box footprint still rests on it."""
INDEX_CELLS = 2
"""Index cell = this many terrain grid cells per side."""
_TOUCH = 1e-6  # boxes whose sides are this close share that side


class EdgeMaskError(ConfigError):
    """A tile whose edge masks cannot be computed (a degenerate box); a ConfigError, so the command line
    reports it as a bad terrain setting rather than a traceback."""


@dataclass(frozen=True)
class TileEdges:
    """Drop edges of one tile.

    rects: (B, 5) [x0, x1, y0, y1, top] per box.
    drops: (B, 4, M, 2) intervals [lo, hi] along each side that drop; sides 0: x = x0, 1: x = x1 (intervals
        in y), 2: y = y0, 3: y = y1 (intervals in x); unused slots are empty (lo > hi).
    """

    rects: np.ndarray
    drops: np.ndarray


def _subtract(lo: float, hi: float, covers: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """[lo, hi] minus the union of ``covers`` as a list of intervals longer than 1 um."""
    out, x = [], lo
    for a, b in sorted(covers):
        if a > x + _TOUCH:
            out.append((x, min(a, hi)))
        x = max(x, b)
        if x >= hi:
            break
    if hi > x + _TOUCH:
        out.append((x, hi))
    return [(a, b) for a, b in out if b - a > _TOUCH]


def tile_edges(boxes: np.ndarray, threshold: float = DROP_THRESHOLD, name: str = "tile") -> TileEdges:
    """Drop-edge intervals of every box side. ``boxes``: (B, 6) rows [cx, cy, top, sx, sy, bottom]."""
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 6)
    bad = ~np.isfinite(b).all(1) | (b[:, 3] <= 1e-3) | (b[:, 4] <= 1e-3)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise EdgeMaskError(f"{name}: box {k} {b[k].round(4).tolist()} is degenerate; edge masks need finite "
                            "boxes at least 1 mm wide along x and y")
    x0, x1 = b[:, 0] - b[:, 3] / 2, b[:, 0] + b[:, 3] / 2
    y0, y1 = b[:, 1] - b[:, 4] / 2, b[:, 1] + b[:, 4] / 2
    top = b[:, 2]
    rects = np.stack([x0, x1, y0, y1, top], 1)
    n = len(b)
    keep = top[None, :] >= top[:, None] - threshold  # [i, j]: box j beside box i is not a drop from i
    np.fill_diagonal(keep, False)
    sides = []
    # (coordinate of side i, lines that other boxes j must span there, interval along the side)
    for s in range(4):
        if s < 2:
            line = x0 if s == 0 else x1
            # j covers the strip just beyond the side: it reaches across the line on the far side
            span = (x0[None, :] < line[:, None] + _TOUCH) & (x1[None, :] > line[:, None] - _TOUCH)
            span &= (x1[None, :] > line[:, None] + _TOUCH) if s == 1 else (x0[None, :] < line[:, None] - _TOUCH)
            lo_i, hi_i, lo_j, hi_j = y0, y1, y0, y1
        else:
            line = y0 if s == 2 else y1
            span = (y0[None, :] < line[:, None] + _TOUCH) & (y1[None, :] > line[:, None] - _TOUCH)
            span &= (y1[None, :] > line[:, None] + _TOUCH) if s == 3 else (y0[None, :] < line[:, None] - _TOUCH)
            lo_i, hi_i, lo_j, hi_j = x0, x1, x0, x1
        over = span & keep & (lo_j[None, :] < hi_i[:, None] - _TOUCH) & (hi_j[None, :] > lo_i[:, None] + _TOUCH)
        ivs = []
        for i in range(n):
            js = np.flatnonzero(over[i])
            covers = [(max(lo_i[i], lo_j[j]), min(hi_i[i], hi_j[j])) for j in js]
            ivs.append(_subtract(lo_i[i], hi_i[i], covers) if covers else [(lo_i[i], hi_i[i])])
        sides.append(ivs)
    m = max(1, max(len(iv) for side in sides for iv in side))
    drops = np.empty((n, 4, m, 2))
    drops[..., 0], drops[..., 1] = 1.0, 0.0  # empty
    for s, ivs in enumerate(sides):
        for i, iv in enumerate(ivs):
            if iv:
                drops[i, s, : len(iv)] = iv
    return TileEdges(rects, drops)


def distance_to_edges(edges: TileEdges, x: np.ndarray, y: np.ndarray, margin: float = FOOT_MARGIN) -> np.ndarray:
    """Distance [m] from points (x, y) to the nearest drop edge of a box they stand on (inf where none)."""
    x, y = np.asarray(x, np.float64)[..., None], np.asarray(y, np.float64)[..., None]
    r, d = edges.rects, edges.drops
    near = (x >= r[:, 0] - margin) & (x <= r[:, 1] + margin) & (y >= r[:, 2] - margin) & (y <= r[:, 3] + margin)
    inside = (x >= r[:, 0]) & (x <= r[:, 1]) & (y >= r[:, 2]) & (y <= r[:, 3])
    # the boxes a point is on; a point on none (a foot centred just beyond an edge) rests on those within reach
    on = np.where(inside.any(-1, keepdims=True), inside, near)
    best = np.full(np.broadcast(x, y).shape[:-1], np.inf)
    for s in range(4):
        perp = (x - r[:, s]) if s < 2 else (y - r[:, s])
        along = y if s < 2 else x
        for k in range(d.shape[2]):
            lo, hi = d[:, s, k, 0], d[:, s, k, 1]
            e = np.maximum(np.maximum(lo - along, along - hi), 0.0)
            dist = np.where(on & (lo <= hi), np.hypot(perp, e), np.inf)
            best = np.minimum(best, dist.min(-1))
    return best


def codes_from_distance(dist: np.ndarray, distances: tuple[float, float] = EDGE_DISTANCES) -> np.ndarray:
    """Mask codes: 1 inside E_2.5, 2 in the E_5 ring, 0 elsewhere."""
    return np.where(dist <= distances[0], 1, np.where(dist <= distances[1], 2, 0)).astype(np.uint8)


def edge_penalty_table(weights: tuple[float, float] = EDGE_WEIGHTS) -> np.ndarray:
    """Mask code -> sum_d omega_d E_d: code 0 -> 0, 1 -> omega_inner, 2 -> omega_outer."""
    return np.array([0.0, weights[0], weights[1]], dtype=np.float32)


def foothold_fractions(edges: TileEdges, boxes_mask: np.ndarray, step: float = 0.001,
                       distances: tuple[float, float] = EDGE_DISTANCES) -> tuple[float, float]:
    """(inner, ring): the fractions of the top area of the selected boxes in E_2.5 and in the E_5 ring,
    integrated on a ``step`` lattice of cell centres over each top."""
    inner = ring = area = 0.0
    r = edges.rects
    for k in np.flatnonzero(boxes_mask):
        x0, x1, y0, y1, _ = r[k]
        # only boxes whose grown footprint meets this top can own an edge a point on it stands on
        near = ((r[:, 0] - FOOT_MARGIN <= x1) & (r[:, 1] + FOOT_MARGIN >= x0)
                & (r[:, 2] - FOOT_MARGIN <= y1) & (r[:, 3] + FOOT_MARGIN >= y0))
        sub = TileEdges(r[near], edges.drops[near])
        nx, ny = max(1, round((x1 - x0) / step)), max(1, round((y1 - y0) / step))
        xs = x0 + (np.arange(nx) + 0.5) * (x1 - x0) / nx
        ys = y0 + (np.arange(ny) + 0.5) * (y1 - y0) / ny
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        code = codes_from_distance(distance_to_edges(sub, gx.ravel(), gy.ravel()), distances)
        a = (x1 - x0) * (y1 - y0)
        inner += a * float((code == 1).mean())
        ring += a * float((code == 2).mean())
        area += a
    return (inner / area, ring / area) if area > 0 else (0.0, 0.0)


class EdgeTable:
    """The drop edges of every tile of a pool, stacked for batched per-foot lookups.

    rects: (P, B, 5), drops: (P, B, 4, M, 2) (padding boxes never contain a point), index: (P, Hi, Wi, K)
    int32 box ids per index cell (-1 padded) of the boxes whose grown footprint meets the cell.
    """

    def __init__(self, tiles: list[TileEdges], length: float, width: float, res: float,
                 margin: float = FOOT_MARGIN) -> None:
        P = len(tiles)
        B = max(len(t.rects) for t in tiles)
        M = max(t.drops.shape[2] for t in tiles)
        self.ires = res * INDEX_CELLS
        self.half_width, self.margin = width / 2, margin
        Hi, Wi = math.ceil(width / self.ires - 1e-9), math.ceil(length / self.ires - 1e-9)
        rects = np.zeros((P, B, 5), np.float32)
        rects[..., 0], rects[..., 1] = 1e9, -1e9  # padding: an empty footprint
        drops = np.zeros((P, B, 4, M, 2), np.float32)
        drops[..., 0], drops[..., 1] = 1.0, 0.0
        cap = 8
        index = np.full((P, Hi, Wi, cap), -1, np.int32)
        count = np.zeros((P, Hi, Wi), np.int32)
        for p, t in enumerate(tiles):
            nb, m = len(t.rects), t.drops.shape[2]
            rects[p, :nb] = t.rects
            drops[p, :nb, :, :m] = t.drops
            for k, (x0, x1, y0, y1, _) in enumerate(t.rects):
                j0, j1 = int(np.floor((x0 - margin) / self.ires)), int(np.floor((x1 + margin) / self.ires))
                i0 = int(np.floor((y0 - margin + self.half_width) / self.ires))
                i1 = int(np.floor((y1 + margin + self.half_width) / self.ires))
                j0, j1, i0, i1 = max(j0, 0), min(j1, Wi - 1), max(i0, 0), min(i1, Hi - 1)
                if j1 < j0 or i1 < i0:
                    continue
                c = count[p, i0:i1 + 1, j0:j1 + 1]
                if c.max() >= cap:
                    grow = np.full((P, Hi, Wi, cap), -1, np.int32)
                    index, cap = np.concatenate([index, grow], -1), 2 * cap
                ii, jj = np.meshgrid(np.arange(i0, i1 + 1), np.arange(j0, j1 + 1), indexing="ij")
                index[p, ii, jj, c] = k
                count[p, i0:i1 + 1, j0:j1 + 1] += 1
        K = max(1, int(count.max()))
        self.rects = torch.from_numpy(rects)
        self.drops = torch.from_numpy(drops)
        self.index = torch.from_numpy(np.ascontiguousarray(index[..., :K]))
        self.penalty = torch.from_numpy(edge_penalty_table())

    TENSORS = ("rects", "drops", "index", "penalty")

    def to(self, device) -> "EdgeTable":
        for name in self.TENSORS:
            setattr(self, name, getattr(self, name).to(device))
        return self

    def codes(self, tile: torch.Tensor, xy: torch.Tensor) -> torch.Tensor:
        """(N, F) mask codes (0 none, 1 E_2.5, 2 E_5 ring) at world points xy (N, F, 2) of envs on ``tile``."""
        if _kernel is not None and xy.device.type == "cpu":
            out = np.empty(xy.shape[:2], np.int64)
            _kernel(self.rects.numpy(), self.drops.numpy(), self.index.numpy(), tile.numpy().astype(np.int64),
                    np.ascontiguousarray(xy.detach().numpy(), dtype=np.float32), self.ires, self.half_width,
                    self.margin, EDGE_DISTANCES[0], EDGE_DISTANCES[1], out)
            return torch.from_numpy(out)
        return self.codes_torch(tile, xy)

    def codes_torch(self, tile: torch.Tensor, xy: torch.Tensor) -> torch.Tensor:
        """The same codes with torch ops (any device)."""
        P, Hi, Wi, K = self.index.shape
        x, y = xy[..., 0], xy[..., 1]
        j = torch.floor(x / self.ires).long()
        i = torch.floor((y + self.half_width) / self.ires).long()
        inside = (i >= 0) & (i < Hi) & (j >= 0) & (j < Wi)
        cell = (tile[:, None] * Hi + i.clamp(0, Hi - 1)) * Wi + j.clamp(0, Wi - 1)
        ids = self.index.view(-1, K)[cell]  # (N, F, K)
        valid = (ids >= 0) & inside[..., None]
        flat = tile[:, None, None] * self.rects.shape[1] + ids.clamp(min=0).long()
        r = self.rects.view(-1, 5)[flat]  # (N, F, K, 5)
        d = self.drops.view(-1, *self.drops.shape[2:])[flat]  # (N, F, K, 4, M, 2)
        m = self.margin
        xe, ye = x[..., None], y[..., None]
        near = valid & (xe >= r[..., 0] - m) & (xe <= r[..., 1] + m) & (ye >= r[..., 2] - m) & (ye <= r[..., 3] + m)
        inside = valid & (xe >= r[..., 0]) & (xe <= r[..., 1]) & (ye >= r[..., 2]) & (ye <= r[..., 3])
        on = torch.where(inside.any(-1, keepdim=True), inside, near)
        perp = torch.stack([xe - r[..., 0], xe - r[..., 1], ye - r[..., 2], ye - r[..., 3]], -1)  # (N, F, K, 4)
        along = torch.stack([ye, ye, xe, xe], -1)
        lo, hi = d[..., 0], d[..., 1]  # (N, F, K, 4, M)
        e = torch.clamp(torch.maximum(lo - along[..., None], along[..., None] - hi), min=0.0)
        d2 = perp[..., None] ** 2 + e ** 2
        d2 = torch.where(on[..., None, None] & (lo <= hi), d2, torch.full_like(d2, float("inf")))
        best = d2.flatten(2).amin(-1)
        inner, outer = EDGE_DISTANCES
        return torch.where(best <= inner ** 2, 1, torch.where(best <= outer ** 2, 2, 0))

    def penalty_at(self, tile: torch.Tensor, xy: torch.Tensor) -> torch.Tensor:
        """(N, F) sum_d omega_d E_d[p] at world points xy (N, F, 2)."""
        return self.penalty[self.codes(tile, xy)]


if numba is not None:
    @numba.njit(parallel=True, cache=True)
    def _kernel(rects, drops, index, tile, xy, ires, half_width, margin, d_in, d_out, out):  # pragma: no cover
        N, F = xy.shape[0], xy.shape[1]
        Hi, Wi, K = index.shape[1], index.shape[2], index.shape[3]
        M = drops.shape[3]
        in2, out2 = d_in * d_in, d_out * d_out
        for n in numba.prange(N):
            t = tile[n]
            for f in range(F):
                x, y = xy[n, f, 0], xy[n, f, 1]
                j = int(math.floor(x / ires))
                i = int(math.floor((y + half_width) / ires))
                best, best_in, any_in = 1e30, 1e30, False
                if 0 <= i < Hi and 0 <= j < Wi:
                    for k in range(K):
                        b = index[t, i, j, k]
                        if b < 0:
                            break
                        x0, x1, y0, y1 = rects[t, b, 0], rects[t, b, 1], rects[t, b, 2], rects[t, b, 3]
                        if x < x0 - margin or x > x1 + margin or y < y0 - margin or y > y1 + margin:
                            continue
                        inside = x0 <= x <= x1 and y0 <= y <= y1
                        any_in = any_in or inside
                        for s in range(4):
                            if s < 2:
                                perp = x - (x0 if s == 0 else x1)
                                along = y
                            else:
                                perp = y - (y0 if s == 2 else y1)
                                along = x
                            for mm in range(M):
                                lo, hi = drops[t, b, s, mm, 0], drops[t, b, s, mm, 1]
                                if lo > hi:
                                    continue
                                e = lo - along if along < lo else (along - hi if along > hi else 0.0)
                                d2 = perp * perp + e * e
                                if d2 < best:
                                    best = d2
                                if inside and d2 < best_in:
                                    best_in = d2
                if any_in:
                    best = best_in
                out[n, f] = 1 if best <= in2 else (2 if best <= out2 else 0)
else:
    _kernel = None
