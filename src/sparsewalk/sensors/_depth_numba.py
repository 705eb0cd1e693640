"""Numba kernels of the depth ray caster (see :mod:`sparsewalk.sensors.depth`).

Terrain: the axis-aligned boxes of each tile, found through a uniform 2D grid of cells (each cell lists the
boxes that overlap it) walked by a 2D DDA along the ray, plus the infinite pit-floor plane. Robot: boxes,
spheres and cylinders in world poses, tested only when their bounding sphere touches the view frustum.
Rays are r(t) = o + t * R @ (u, v, -1), so the hit parameter t is the z-depth along the optical axis.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

GEOM_BOX, GEOM_SPHERE, GEOM_CYLINDER = 0, 1, 2


@njit(cache=True, inline="always", error_model="numpy")
def _slab(ox, oy, oz, ix, iy, iz, lo0, lo1, lo2, hi0, hi1, hi2):
    """Entry t of the ray into an axis-aligned box, or inf (origin inside counts as a miss)."""
    t0 = (lo0 - ox) * ix
    t1 = (hi0 - ox) * ix
    tn = min(t0, t1)
    tf = max(t0, t1)
    t0 = (lo1 - oy) * iy
    t1 = (hi1 - oy) * iy
    tn = max(tn, min(t0, t1))
    tf = min(tf, max(t0, t1))
    t0 = (lo2 - oz) * iz
    t1 = (hi2 - oz) * iz
    tn = max(tn, min(t0, t1))
    tf = min(tf, max(t0, t1))
    if tn <= tf and tn > 0.0:
        return tn
    return np.inf


@njit(cache=True, error_model="numpy")
def _trace_terrain(ox, oy, oz, dx, dy, dz, tmax, boxes, cell_start, cell_boxes, nx, ny, x0, y0, cs, floor_z):
    best = tmax
    if dz < 0.0:
        tf = (floor_z - oz) / dz
        if 0.0 < tf < best:
            best = tf
    ix, iy, iz = 1.0 / dx, 1.0 / dy, 1.0 / dz
    # clip [0, best] to the grid rectangle in xy
    gx1, gy1 = x0 + nx * cs, y0 + ny * cs
    ta = (x0 - ox) * ix
    tb = (gx1 - ox) * ix
    t_in = max(0.0, min(ta, tb))
    t_out = min(best, max(ta, tb))
    ta = (y0 - oy) * iy
    tb = (gy1 - oy) * iy
    t_in = max(t_in, min(ta, tb))
    t_out = min(t_out, max(ta, tb))
    if t_in >= t_out:
        return best
    px = ox + dx * t_in
    py = oy + dy * t_in
    cx = min(max(int(math.floor((px - x0) / cs)), 0), nx - 1)
    cy = min(max(int(math.floor((py - y0) / cs)), 0), ny - 1)
    sx = 1 if dx > 0.0 else -1
    sy = 1 if dy > 0.0 else -1
    if dx != 0.0:
        nxt_x = (x0 + (cx + (1 if dx > 0.0 else 0)) * cs - ox) * ix
        dtx = cs * abs(ix)
    else:
        nxt_x = np.inf
        dtx = np.inf
    if dy != 0.0:
        nxt_y = (y0 + (cy + (1 if dy > 0.0 else 0)) * cs - oy) * iy
        dty = cs * abs(iy)
    else:
        nxt_y = np.inf
        dty = np.inf
    while True:
        c = cy * nx + cx
        for k in range(cell_start[c], cell_start[c + 1]):
            b = cell_boxes[k]
            t = _slab(ox, oy, oz, ix, iy, iz, boxes[b, 0], boxes[b, 1], boxes[b, 2], boxes[b, 3], boxes[b, 4],
                      boxes[b, 5])
            if t < best:
                best = t
        cell_exit = min(nxt_x, nxt_y)
        if best <= cell_exit or cell_exit >= t_out:
            return best
        if nxt_x < nxt_y:
            cx += sx
            nxt_x += dtx
            if cx < 0 or cx >= nx:
                return best
        else:
            cy += sy
            nxt_y += dty
            if cy < 0 or cy >= ny:
                return best


@njit(cache=True, inline="always", error_model="numpy")
def _hit_geom(gtype, pos, mat, size, ox, oy, oz, dx, dy, dz):
    # ray in the geom frame: local = mat^T (p - pos)
    rx, ry, rz = ox - pos[0], oy - pos[1], oz - pos[2]
    lox = mat[0, 0] * rx + mat[1, 0] * ry + mat[2, 0] * rz
    loy = mat[0, 1] * rx + mat[1, 1] * ry + mat[2, 1] * rz
    loz = mat[0, 2] * rx + mat[1, 2] * ry + mat[2, 2] * rz
    ldx = mat[0, 0] * dx + mat[1, 0] * dy + mat[2, 0] * dz
    ldy = mat[0, 1] * dx + mat[1, 1] * dy + mat[2, 1] * dz
    ldz = mat[0, 2] * dx + mat[1, 2] * dy + mat[2, 2] * dz
    if gtype == GEOM_BOX:
        return _slab(lox, loy, loz, 1.0 / ldx, 1.0 / ldy, 1.0 / ldz, -size[0], -size[1], -size[2], size[0], size[1],
                     size[2])
    if gtype == GEOM_SPHERE:
        a = ldx * ldx + ldy * ldy + ldz * ldz
        b = lox * ldx + loy * ldy + loz * ldz
        c = lox * lox + loy * loy + loz * loz - size[0] * size[0]
        disc = b * b - a * c
        if disc < 0.0:
            return np.inf
        t = (-b - math.sqrt(disc)) / a
        return t if t > 0.0 else np.inf
    # cylinder: radius size[0], half-height size[1] along the local z axis
    r, h = size[0], size[1]
    best = np.inf
    a = ldx * ldx + ldy * ldy
    if a > 0.0:
        b = lox * ldx + loy * ldy
        c = lox * lox + loy * loy - r * r
        disc = b * b - a * c
        if disc >= 0.0:
            t = (-b - math.sqrt(disc)) / a
            z = loz + t * ldz
            if t > 0.0 and -h <= z <= h:
                best = t
    if ldz != 0.0:
        for zc in (-h, h):
            t = (zc - loz) / ldz
            if 0.0 < t < best:
                x = lox + t * ldx
                y = loy + t * ldy
                if x * x + y * y <= r * r:
                    best = t
    return best


@njit(cache=True, parallel=True, error_model="numpy")
def render_batch(out, origins, rots, tiles, dirs, tmax, boxes, cell_start, cell_boxes, tile_cell0, tile_box0,
                 tile_grid, floor_z, gtypes, gpos, gmat, gsize, gradius, planes):
    """Ray cast K images.

    out: (K, H*W) float32 z-depth, tmax where nothing is hit within tmax.
    origins (K, 3), rots (K, 3, 3) world-from-camera; tiles (K,); dirs (H*W, 3) camera-frame (u, v, -1).
    boxes (B, 6) [xmin, ymin, zmin, xmax, ymax, zmax] of every tile; per tile p: its cells start at
    tile_cell0[p] in cell_start (CSR over cell_boxes, box ids local to the tile, offset tile_box0[p]);
    tile_grid[p] = (nx, ny, x0, y0, cell); floor_z (P,).
    Robot geoms, per image: gtypes (G,), gpos (K, G, 3), gmat (K, G, 3, 3), gsize (G, 3), gradius (G,);
    planes (4, 3): inward normals of the frustum's side planes in the camera frame.
    """
    K = out.shape[0]
    npx = dirs.shape[0]
    G = gtypes.shape[0]
    for n in prange(K):
        o = origins[n]
        R = rots[n]
        p = tiles[n]
        nx, ny = int(tile_grid[p, 0]), int(tile_grid[p, 1])
        x0, y0, cs = tile_grid[p, 2], tile_grid[p, 3], tile_grid[p, 4]
        cstart = cell_start[tile_cell0[p]: tile_cell0[p] + nx * ny + 1]
        tb = boxes[tile_box0[p]:]
        # robot geoms whose bounding sphere may be in view
        vis = np.empty(G, dtype=np.int64)
        nvis = 0
        for g in range(G):
            rx = gpos[n, g, 0] - o[0]
            ry = gpos[n, g, 1] - o[1]
            rz = gpos[n, g, 2] - o[2]
            cx = R[0, 0] * rx + R[1, 0] * ry + R[2, 0] * rz
            cy = R[0, 1] * rx + R[1, 1] * ry + R[2, 1] * rz
            cz = R[0, 2] * rx + R[1, 2] * ry + R[2, 2] * rz
            rad = gradius[g]
            ok = -cz + rad > 0.0
            for q in range(4):
                if planes[q, 0] * cx + planes[q, 1] * cy + planes[q, 2] * cz < -rad:
                    ok = False
            if ok:
                vis[nvis] = g
                nvis += 1
        for i in range(npx):
            ux, uy, uz = dirs[i, 0], dirs[i, 1], dirs[i, 2]
            dx = R[0, 0] * ux + R[0, 1] * uy + R[0, 2] * uz
            dy = R[1, 0] * ux + R[1, 1] * uy + R[1, 2] * uz
            dz = R[2, 0] * ux + R[2, 1] * uy + R[2, 2] * uz
            t = _trace_terrain(o[0], o[1], o[2], dx, dy, dz, tmax, tb, cstart, cell_boxes, nx, ny, x0, y0, cs,
                               floor_z[p])
            for j in range(nvis):
                g = vis[j]
                tg = _hit_geom(gtypes[g], gpos[n, g], gmat[n, g], gsize[g], o[0], o[1], o[2], dx, dy, dz)
                if tg < t:
                    t = tg
            out[n, i] = t
