"""Warp kernel of the depth ray caster: the numba kernel's algorithm (:mod:`sparsewalk.sensors._depth_numba`)
with one thread per pixel, so the frames of thousands of envs are cast where the physics runs (CUDA), or on
Warp's CPU device, where the tests hold it to the numba kernel.

Terrain: the tile's axis-aligned boxes found through its 2D cell grid (a DDA walk along the ray) and the
pit-floor plane. Robot: boxes, spheres and cylinders, each tested only when the ray passes within its
bounding sphere (conservative, so the image is the same as without the test). Single precision.
"""

from __future__ import annotations

import warp as wp

from sparsewalk.sensors._depth_numba import GEOM_BOX, GEOM_CYLINDER, GEOM_SPHERE

BIG = 1.0e30
"""Stands for +inf in the kernel (an inverse direction component of 0, a miss)."""


@wp.func
def _inv(x: float) -> float:
    if x > 1.0e-20:
        return 1.0 / x
    if x < -1.0e-20:
        return 1.0 / x
    return BIG


@wp.func
def _slab(o: wp.vec3, inv: wp.vec3, lo: wp.vec3, hi: wp.vec3) -> float:
    """Entry t of the ray into an axis-aligned box, or BIG (origin inside counts as a miss)."""
    t0 = (lo[0] - o[0]) * inv[0]
    t1 = (hi[0] - o[0]) * inv[0]
    tn = wp.min(t0, t1)
    tf = wp.max(t0, t1)
    t0 = (lo[1] - o[1]) * inv[1]
    t1 = (hi[1] - o[1]) * inv[1]
    tn = wp.max(tn, wp.min(t0, t1))
    tf = wp.min(tf, wp.max(t0, t1))
    t0 = (lo[2] - o[2]) * inv[2]
    t1 = (hi[2] - o[2]) * inv[2]
    tn = wp.max(tn, wp.min(t0, t1))
    tf = wp.min(tf, wp.max(t0, t1))
    if tn <= tf and tn > 0.0:
        return tn
    return BIG


@wp.func
def _crossings(dc: float, oc: float, lo: float, cell: int, cs: float, inv: float) -> wp.vec2:
    """Along one axis: (t of the ray's first cell-boundary crossing, t between crossings); BIG if parallel."""
    if dc == 0.0:
        return wp.vec2(BIG, BIG)
    up = 0
    if dc > 0.0:
        up = 1
    return wp.vec2((lo + float(cell + up) * cs - oc) * inv, cs * wp.abs(inv))


@wp.func
def _trace_terrain(o: wp.vec3, d: wp.vec3, tmax: float, p: int, boxes: wp.array2d(dtype=float),
                   cell_start: wp.array(dtype=int), cell_boxes: wp.array(dtype=int),
                   tile_cell0: wp.array(dtype=int), tile_box0: wp.array(dtype=int),
                   tile_grid: wp.array2d(dtype=float), floor_z: wp.array(dtype=float)) -> float:
    best = tmax
    if d[2] < 0.0:
        tf = (floor_z[p] - o[2]) / d[2]
        if tf > 0.0 and tf < best:
            best = tf
    nx = int(tile_grid[p, 0])
    ny = int(tile_grid[p, 1])
    x0 = tile_grid[p, 2]
    y0 = tile_grid[p, 3]
    cs = tile_grid[p, 4]
    c0 = tile_cell0[p]
    b0 = tile_box0[p]
    inv = wp.vec3(_inv(d[0]), _inv(d[1]), _inv(d[2]))
    # clip [0, best] to the grid rectangle in xy
    ta = (x0 - o[0]) * inv[0]
    tb = (x0 + float(nx) * cs - o[0]) * inv[0]
    t_in = wp.max(0.0, wp.min(ta, tb))
    t_out = wp.min(best, wp.max(ta, tb))
    ta = (y0 - o[1]) * inv[1]
    tb = (y0 + float(ny) * cs - o[1]) * inv[1]
    t_in = wp.max(t_in, wp.min(ta, tb))
    t_out = wp.min(t_out, wp.max(ta, tb))
    if t_in >= t_out:
        return best
    cx = wp.clamp(int(wp.floor((o[0] + d[0] * t_in - x0) / cs)), 0, nx - 1)
    cy = wp.clamp(int(wp.floor((o[1] + d[1] * t_in - y0) / cs)), 0, ny - 1)
    sx = 1
    if d[0] <= 0.0:
        sx = -1
    sy = 1
    if d[1] <= 0.0:
        sy = -1
    cross_x = _crossings(d[0], o[0], x0, cx, cs, inv[0])
    cross_y = _crossings(d[1], o[1], y0, cy, cs, inv[1])
    nxt_x = cross_x[0]
    dtx = cross_x[1]
    nxt_y = cross_y[0]
    dty = cross_y[1]
    while True:
        c = c0 + cy * nx + cx
        for k in range(cell_start[c], cell_start[c + 1]):
            b = b0 + cell_boxes[k]
            t = _slab(o, inv, wp.vec3(boxes[b, 0], boxes[b, 1], boxes[b, 2]),
                      wp.vec3(boxes[b, 3], boxes[b, 4], boxes[b, 5]))
            best = wp.min(best, t)
        cell_exit = wp.min(nxt_x, nxt_y)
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
    return best


@wp.func
def _hit_geom(gtype: int, pos: wp.vec3, mat: wp.mat33, size: wp.vec3, o: wp.vec3, d: wp.vec3) -> float:
    lo = wp.transpose(mat) * (o - pos)  # the ray in the geom frame
    ld = wp.transpose(mat) * d
    if gtype == GEOM_BOX:
        return _slab(lo, wp.vec3(_inv(ld[0]), _inv(ld[1]), _inv(ld[2])), -size, size)
    if gtype == GEOM_SPHERE:
        a = wp.dot(ld, ld)
        b = wp.dot(lo, ld)
        c = wp.dot(lo, lo) - size[0] * size[0]
        disc = b * b - a * c
        if disc < 0.0:
            return BIG
        t = (-b - wp.sqrt(disc)) / a
        if t > 0.0:
            return t
        return BIG
    # cylinder: radius size[0], half-height size[1] along the local z axis
    r = size[0]
    h = size[1]
    best = float(BIG)
    a = ld[0] * ld[0] + ld[1] * ld[1]
    if a > 0.0:
        b = lo[0] * ld[0] + lo[1] * ld[1]
        c = lo[0] * lo[0] + lo[1] * lo[1] - r * r
        disc = b * b - a * c
        if disc >= 0.0:
            t = (-b - wp.sqrt(disc)) / a
            z = lo[2] + t * ld[2]
            if t > 0.0 and z >= -h and z <= h:
                best = t
    if ld[2] != 0.0:
        for side in range(2):
            zc = h
            if side == 0:
                zc = -h
            t = (zc - lo[2]) / ld[2]
            if t > 0.0 and t < best:
                x = lo[0] + t * ld[0]
                y = lo[1] + t * ld[1]
                if x * x + y * y <= r * r:
                    best = t
    return best


@wp.kernel
def render_kernel(out: wp.array2d(dtype=float), origins: wp.array(dtype=wp.vec3), rots: wp.array(dtype=wp.mat33),
                  tiles: wp.array(dtype=int), dirs: wp.array(dtype=wp.vec3), tmax: float,
                  boxes: wp.array2d(dtype=float), cell_start: wp.array(dtype=int), cell_boxes: wp.array(dtype=int),
                  tile_cell0: wp.array(dtype=int), tile_box0: wp.array(dtype=int),
                  tile_grid: wp.array2d(dtype=float), floor_z: wp.array(dtype=float),
                  gtypes: wp.array(dtype=int), gpos: wp.array2d(dtype=wp.vec3), gmat: wp.array2d(dtype=wp.mat33),
                  gsize: wp.array(dtype=wp.vec3), gradius: wp.array(dtype=float)):
    """out[n, i]: z-depth of pixel i of image n (tmax where nothing is hit); shapes as the numba kernel's."""
    n, i = wp.tid()
    o = origins[n]
    d = rots[n] * dirs[i]
    t = _trace_terrain(o, d, tmax, tiles[n], boxes, cell_start, cell_boxes, tile_cell0, tile_box0, tile_grid,
                       floor_z)
    inv_a = 1.0 / wp.dot(d, d)
    for g in range(gtypes.shape[0]):
        rel = gpos[n, g] - o
        along = wp.dot(rel, d)
        rad = gradius[g]
        # skip geoms whose bounding sphere the ray misses or that lie wholly behind the camera
        if wp.dot(rel, rel) - along * along * inv_a > rad * rad:
            continue
        if along < 0.0 and wp.dot(rel, rel) > rad * rad:
            continue
        t = wp.min(t, _hit_geom(gtypes[g], gpos[n, g], gmat[n, g], gsize[g], o, d))
    out[n, i] = t


class WarpCaster:
    """The terrain of a :class:`~sparsewalk.sensors.depth.TerrainRays` and the robot geoms' shapes as Warp
    arrays on one device; :meth:`render` casts from torch tensors on that device (zero-copy)."""

    def __init__(self, rays, dirs, gtypes, gsize, gradius, tmax: float, device: str) -> None:
        self.device, self.tmax = device, float(tmax)
        f32, i32 = wp.float32, wp.int32
        with wp.ScopedDevice(device):
            self.boxes = wp.array(rays.boxes, dtype=f32)
            self.cell_start = wp.array(rays.cell_start, dtype=i32)
            self.cell_boxes = wp.array(rays.cell_boxes if len(rays.cell_boxes) else [0], dtype=i32)
            self.tile_cell0 = wp.array(rays.tile_cell0, dtype=i32)
            self.tile_box0 = wp.array(rays.tile_box0, dtype=i32)
            self.tile_grid = wp.array(rays.tile_grid, dtype=f32)
            self.floor = wp.array(rays.floor, dtype=f32)
            self.dirs = wp.array(dirs, dtype=wp.vec3)
            self.gtypes = wp.array(gtypes, dtype=i32)
            self.gsize = wp.array(gsize.reshape(-1, 3), dtype=wp.vec3)
            self.gradius = wp.array(gradius, dtype=f32)

    def render(self, origins, rots, tiles, gpos, gmat):
        """(K, H*W) float32 torch z-depth from torch tensors on this device: origins (K, 3), world-from-camera
        rots (K, 3, 3), tiles (K,), robot geom positions (K, G, 3) and rotations (K, G, 3, 3)."""
        import torch

        K, npx = origins.shape[0], self.dirs.shape[0]
        out = torch.empty((K, npx), dtype=torch.float32, device=origins.device)
        if K == 0:
            return out
        f = torch.float32

        def arr(t, dtype):
            return wp.from_torch(t.to(f).contiguous(), dtype=dtype)

        G = self.gtypes.shape[0]
        gp = gpos.to(f).reshape(K, G, 3).contiguous()
        gm = gmat.to(f).reshape(K, G, 3, 3).contiguous()
        if out.is_cuda:  # torch and Warp use their own streams: the inputs must be written, the output read after
            torch.cuda.synchronize(out.device)
        with wp.ScopedDevice(self.device):
            wp.launch(render_kernel, dim=(K, npx), inputs=[
                wp.from_torch(out), arr(origins, wp.vec3), arr(rots, wp.mat33),
                wp.from_torch(tiles.to(torch.int32).contiguous()), self.dirs, self.tmax, self.boxes,
                self.cell_start, self.cell_boxes, self.tile_cell0, self.tile_box0, self.tile_grid, self.floor,
                self.gtypes, wp.from_torch(gp.view(K * G, 3), dtype=wp.vec3).reshape((K, G)),
                wp.from_torch(gm.view(K * G, 3, 3), dtype=wp.mat33).reshape((K, G)), self.gsize, self.gradius])
            wp.synchronize_device()
        return out
