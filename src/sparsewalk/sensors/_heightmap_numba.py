"""Fused numba kernel for the ground-truth heightmaps: one pass over every env's body and foot points,
parallel over envs. Same semantics as the torch path in :mod:`sparsewalk.sensors.heightmap` (nearest cell,
pit floor outside the tile, clipped h - z_base); a test holds the two equal."""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(inline="always")
def _lookup(grids, t, H, W, inv, half_width, fl, bz, lo, hi, x, y):
    j = int(math.floor(x * inv))
    i = int(math.floor((y + half_width) * inv))
    h = fl
    if 0 <= i < H and 0 <= j < W:
        h = grids[t, i, j]
    v = h - bz
    return lo if v < lo else (hi if v > hi else v)


@numba.njit(parallel=True, cache=True)
def sample_maps(grids, floor, tile, base, yaw, feet, body_pts, foot_pts, res, half_width, lo, hi, out):
    n_env = tile.shape[0]
    H, W = grids.shape[1], grids.shape[2]
    K, M = body_pts.shape[0], foot_pts.shape[0]
    inv = 1.0 / res
    for n in numba.prange(n_env):
        t = tile[n]
        c, s = math.cos(yaw[n]), math.sin(yaw[n])
        bx, by, bz = base[n, 0], base[n, 1], base[n, 2]
        fl = floor[t]
        for k in range(K):
            px, py = body_pts[k, 0], body_pts[k, 1]
            out[n, k] = _lookup(grids, t, H, W, inv, half_width, fl, bz, lo, hi, bx + c * px - s * py,
                                by + s * px + c * py)
        for f in range(4):
            fx, fy = feet[n, f, 0], feet[n, f, 1]
            for m in range(M):
                px, py = foot_pts[m, 0], foot_pts[m, 1]
                out[n, K + f * M + m] = _lookup(grids, t, H, W, inv, half_width, fl, bz, lo, hi,
                                                fx + c * px - s * py, fy + s * px + c * py)


def warm_up() -> None:
    """Compile (or load from the on-disk cache) once."""
    g = np.zeros((1, 2, 2), np.float32)
    out = np.zeros((1, 2), np.float32)
    sample_maps(g, np.zeros(1, np.float32), np.zeros(1, np.int64), np.zeros((1, 3), np.float32),
                np.zeros(1, np.float32), np.zeros((1, 4, 2), np.float32), np.zeros((1, 2), np.float32),
                np.zeros((0, 2), np.float32), 0.02, 1.0, -1.5, 1.0, out)
