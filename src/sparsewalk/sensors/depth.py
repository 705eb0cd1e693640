"""Egocentric depth camera: batched ray casting of the terrain boxes and the robot's own geoms.

Camera model (:class:`~sparsewalk.config.DepthConfig`): a pinhole with ``hfov_deg`` x ``vfov_deg`` (the
D435i's 87 x 58 degrees) at ``height`` x ``width`` pixels, so pixels need not be square:
fx = (W / 2) / tan(hfov / 2), fy = (H / 2) / tan(vfov / 2), principal point at the image centre. Pixel
(i, j) (row 0 at the top) looks along (u, v, -1) in MuJoCo's camera frame (x right, y up, looking down -z)
with u = (j + 0.5 - W / 2) / fx and v = -(i + 0.5 - H / 2) / fy. The value is the z-depth along the optical
axis [m], as MuJoCo's renderer and the RealSense report it.

The camera sits at ``mount_pos`` in the torso frame, looking along the torso's +x axis pitched down by
``mount_pitch_deg``. The image shows the tile's boxes, the pit floor and the robot's own geoms (the legs,
when they swing into view). :class:`RendererDepth` renders the same scene with ``mujoco.Renderer``; the
tests hold the ray caster to it.

Preprocessing, shared with deployment (:func:`preprocess`): invalid pixels (0, NaN, inf) become ``far``,
values are clipped to [near, far] and mapped to ``(d - near) / (far - near) - 0.5``.
"""

from __future__ import annotations

import copy
import math
import os
import time

import mujoco
import numpy as np
import torch

from sparsewalk.config import DepthConfig
from sparsewalk.robots import lite3
from sparsewalk.sensors import _depth_numba as kern

CELL = 0.25
"""Cell size [m] of the 2D grid that lists the boxes a ray may hit."""


def intrinsics(cfg: DepthConfig) -> tuple[float, float, float, float]:
    """(fx, fy, cx, cy) in pixels."""
    fx = (cfg.width / 2) / math.tan(math.radians(cfg.hfov_deg) / 2)
    fy = (cfg.height / 2) / math.tan(math.radians(cfg.vfov_deg) / 2)
    return fx, fy, cfg.width / 2, cfg.height / 2


def pixel_directions(cfg: DepthConfig) -> np.ndarray:
    """(H*W, 3) camera-frame ray directions (u, v, -1), row-major from the top-left pixel."""
    fx, fy, cx, cy = intrinsics(cfg)
    j, i = np.meshgrid(np.arange(cfg.width) + 0.5, np.arange(cfg.height) + 0.5)
    u, v = (j - cx) / fx, -(i - cy) / fy
    return np.stack([u, v, -np.ones_like(u)], -1).reshape(-1, 3).astype(np.float64)


def mount_rotation(pitch_rad):
    """(..., 3, 3) torso-from-camera rotation: camera -z along the torso's +x, pitched down by ``pitch_rad``
    (numpy, float64; or a torch tensor, in its own dtype and device)."""
    xp = torch if torch.is_tensor(pitch_rad) else np
    p = pitch_rad if xp is torch else np.asarray(pitch_rad, dtype=np.float64)
    s, c = xp.sin(p), xp.cos(p)
    z, o = xp.zeros_like(p), xp.ones_like(p)
    # columns: camera x (right) = -y_body; camera y (up); camera z (backwards)
    return xp.stack([xp.stack([z, s, -c], -1), xp.stack([-o, z, z], -1), xp.stack([z, c, s], -1)], -2)


def quat_to_mat(q):
    """(..., 4) wxyz -> (..., 3, 3), numpy or torch."""
    if torch.is_tensor(q):
        xp, q = torch, q / q.norm(dim=-1, keepdim=True)
    else:
        xp, q = np, q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return xp.stack([
        xp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        xp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        xp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def preprocess(depth: torch.Tensor | np.ndarray, near: float, far: float):
    """Metric z-depth [m] -> policy input in [-0.5, 0.5]: invalid -> far, clip to [near, far], normalise."""
    if isinstance(depth, np.ndarray):
        d = np.where(np.isfinite(depth) & (depth > 0), depth, far)
        return (np.clip(d, near, far) - near) / (far - near) - 0.5
    d = torch.where(torch.isfinite(depth) & (depth > 0), depth, torch.full_like(depth, far))
    return (d.clamp(near, far) - near) / (far - near) - 0.5


class TerrainRays:
    """The boxes of every tile of a pool, packed with their per-tile cell lists for the kernel."""

    def __init__(self, layouts, cell: float = CELL) -> None:
        boxes, cell_start, cell_boxes = [], [], []
        tile_cell0, tile_box0, grid, floor = [], [], [], []
        nb = 0
        for lay in layouts:
            b = np.asarray(lay.boxes, dtype=np.float64).reshape(-1, 6)
            lo = np.stack([b[:, 0] - b[:, 3] / 2, b[:, 1] - b[:, 4] / 2, b[:, 5]], -1)
            hi = np.stack([b[:, 0] + b[:, 3] / 2, b[:, 1] + b[:, 4] / 2, b[:, 2]], -1)
            x0, y0 = 0.0, -lay.width / 2
            nx, ny = max(1, math.ceil(lay.length / cell - 1e-9)), max(1, math.ceil(lay.width / cell - 1e-9))
            lists: list[list[int]] = [[] for _ in range(nx * ny)]
            for k in range(len(b)):
                i0, i1 = (min(max(int(math.floor((v - x0) / cell)), 0), nx - 1) for v in (lo[k, 0], hi[k, 0]))
                j0, j1 = (min(max(int(math.floor((v - y0) / cell)), 0), ny - 1) for v in (lo[k, 1], hi[k, 1]))
                for j in range(j0, j1 + 1):
                    for i in range(i0, i1 + 1):
                        lists[j * nx + i].append(k)
            # this tile's nx*ny+1 CSR offsets (absolute in cell_boxes) start at tile_cell0
            tile_cell0.append(len(cell_start))
            cell_start.append(len(cell_boxes))
            for cl in lists:
                cell_boxes.extend(cl)
                cell_start.append(len(cell_boxes))
            tile_box0.append(nb)
            nb += len(b)
            boxes.append(np.concatenate([lo, hi], -1))
            grid.append((nx, ny, x0, y0, cell))
            floor.append(-lay.pit_depth)
        self.boxes = np.concatenate(boxes, 0)
        self.cell_start = np.asarray(cell_start, dtype=np.int64)
        self.cell_boxes = np.asarray(cell_boxes, dtype=np.int64)
        self.tile_cell0 = np.asarray(tile_cell0, dtype=np.int64)
        self.tile_box0 = np.asarray(tile_box0, dtype=np.int64)
        self.tile_grid = np.asarray(grid, dtype=np.float64)
        self.floor = np.asarray(floor, dtype=np.float64)


_GEOM_KIND = {int(mujoco.mjtGeom.mjGEOM_BOX): kern.GEOM_BOX, int(mujoco.mjtGeom.mjGEOM_SPHERE): kern.GEOM_SPHERE,
              int(mujoco.mjtGeom.mjGEOM_CYLINDER): kern.GEOM_CYLINDER}


def robot_geoms(model: mujoco.MjModel) -> np.ndarray:
    """Ids of the geoms the renderer draws on the robot (visible groups 0-2, not transparent)."""
    ids = []
    for g in range(model.ngeom):
        if model.geom_bodyid[g] == 0 or model.geom_group[g] > 2 or model.geom_rgba[g, 3] == 0:
            continue
        if int(model.geom_type[g]) not in _GEOM_KIND:
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g)
            raise ValueError(f"depth ray caster: robot geom {name!r} has type {int(model.geom_type[g])}; "
                             "allowed box, sphere, cylinder")
        ids.append(g)
    return np.asarray(ids, dtype=np.int64)


class DepthCamera:
    """Batched ray-cast depth images of envs standing on the tiles of a :class:`TerrainPool`."""

    def __init__(self, cfg: DepthConfig, layouts, robot_model: mujoco.MjModel, include_robot: bool = True) -> None:
        """``include_robot=False`` leaves the robot's own geoms out (to measure what they cost)."""
        self.cfg = cfg
        self.dirs = pixel_directions(cfg)
        self.rays = TerrainRays(layouts)
        self.model = robot_model
        self.data = mujoco.MjData(robot_model)
        ids = robot_geoms(robot_model)
        self.geom_ids = ids if include_robot else ids[:0]
        m = robot_model
        self.gtypes = np.asarray([_GEOM_KIND[int(m.geom_type[g])] for g in self.geom_ids], dtype=np.int64)
        self.gsize = m.geom_size[self.geom_ids].astype(np.float64).copy()
        self.gradius = np.asarray([self._bounding_radius(t, s) for t, s in zip(self.gtypes, self.gsize)])
        th, tv = math.tan(math.radians(cfg.hfov_deg) / 2), math.tan(math.radians(cfg.vfov_deg) / 2)
        planes = np.array([[1.0, 0.0, -th], [-1.0, 0.0, -th], [0.0, 1.0, -tv], [0.0, -1.0, -tv]])
        self.planes = planes / np.linalg.norm(planes, axis=1, keepdims=True)
        self.mount = np.asarray(cfg.mount_pos, dtype=np.float64)
        self.tmax = cfg.far * 1.01
        self._casters: dict = {}

    @staticmethod
    def _bounding_radius(kind: int, size: np.ndarray) -> float:
        if kind == kern.GEOM_BOX:
            return float(np.linalg.norm(size))
        if kind == kern.GEOM_SPHERE:
            return float(size[0])
        return float(math.hypot(size[0], size[1]))

    def camera_poses(self, qpos: np.ndarray, jitter: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """World camera origins (K, 3) and world-from-camera rotations (K, 3, 3) from base poses in ``qpos``;
        ``jitter`` (K, 4) adds a torso-frame position offset [m] (3) and a pitch offset [rad] (1)."""
        R_t = quat_to_mat(qpos[:, 3:7])
        mount = np.broadcast_to(self.mount, (len(qpos), 3)).copy()
        pitch = np.full(len(qpos), math.radians(self.cfg.mount_pitch_deg))
        if jitter is not None:
            mount += jitter[:, :3]
            pitch += jitter[:, 3]
        origins = qpos[:, :3] + np.einsum("kij,kj->ki", R_t, mount)
        return origins, R_t @ mount_rotation(pitch)

    def robot_poses(self, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World positions (K, G, 3) and rotation matrices (K, G, 3, 3) of the robot geoms (forward kinematics)."""
        K, G = len(qpos), len(self.geom_ids)
        pos, mat = np.empty((K, G, 3)), np.empty((K, G, 3, 3))
        m, d, ids = self.model, self.data, self.geom_ids
        for k in range(K):
            d.qpos[:] = qpos[k]
            mujoco.mj_kinematics(m, d)
            pos[k] = d.geom_xpos[ids]
            mat[k] = d.geom_xmat[ids].reshape(G, 3, 3)
        return pos, mat

    def camera_poses_torch(self, qpos: torch.Tensor, jitter: torch.Tensor | None = None):
        """:meth:`camera_poses` in torch on ``qpos``'s device (float32)."""
        q = qpos.float()
        R_t = quat_to_mat(q[:, 3:7])
        mount = torch.as_tensor(self.mount, dtype=torch.float32, device=q.device).expand(len(q), 3)
        pitch = torch.full((len(q),), math.radians(self.cfg.mount_pitch_deg), device=q.device)
        if jitter is not None:
            mount = mount + jitter[:, :3].float()
            pitch = pitch + jitter[:, 3].float()
        return q[:, :3] + (R_t @ mount[..., None])[..., 0], R_t @ mount_rotation(pitch)

    def render_torch(self, tiles: torch.Tensor, qpos: torch.Tensor, jitter: torch.Tensor | None = None,
                     geom_poses=None) -> torch.Tensor:
        """:meth:`render` with the Warp kernel on ``qpos``'s device (CUDA, or Warp's CPU device): (K, H, W)
        float32 torch. ``geom_poses``: the robot geoms' world positions (K, G, 3) and rotations (K, G, 3, 3)
        when the caller has them (the Warp backend's kinematics); else forward kinematics on the host."""
        from sparsewalk.sim.mujoco_warp import _import_warp

        dev = qpos.device
        key = str(dev)
        if key not in self._casters:
            wp, _ = _import_warp("--env.depth.caster warp")  # a clear error without the gpu extra
            from sparsewalk.sensors._depth_warp import WarpCaster

            wp.init()
            self._casters[key] = WarpCaster(self.rays, self.dirs, self.gtypes, self.gsize, self.gradius, self.tmax,
                                            wp.device_from_torch(dev))
        K = len(qpos)
        if geom_poses is None:
            gpos, gmat = self.robot_poses(qpos.detach().cpu().double().numpy())
            geom_poses = (torch.from_numpy(gpos).to(dev), torch.from_numpy(gmat).to(dev))
        origins, rots = self.camera_poses_torch(qpos, jitter)
        out = self._casters[key].render(origins, rots, tiles, *geom_poses)
        return out.view(K, self.cfg.height, self.cfg.width)

    def render(self, tiles, qpos, jitter=None) -> np.ndarray:
        """(K, H, W) float32 z-depth [m] of K envs; ``far * 1.01`` where nothing is hit within range.

        tiles: (K,) pool indices; qpos: (K, nq) robot configurations (float64)."""
        qpos = np.ascontiguousarray(np.asarray(qpos, dtype=np.float64))
        tiles = np.ascontiguousarray(np.asarray(tiles, dtype=np.int64))
        K = len(qpos)
        out = np.empty((K, self.dirs.shape[0]), dtype=np.float32)
        if K == 0:
            return out.reshape(0, self.cfg.height, self.cfg.width)
        origins, rots = self.camera_poses(qpos, None if jitter is None else np.asarray(jitter, dtype=np.float64))
        gpos, gmat = self.robot_poses(qpos)
        r = self.rays
        kern.render_batch(out, origins, np.ascontiguousarray(rots), tiles, self.dirs, self.tmax, r.boxes,
                          r.cell_start, r.cell_boxes, r.tile_cell0, r.tile_box0, r.tile_grid, r.floor, self.gtypes,
                          gpos, gmat, self.gsize, self.gradius, self.planes)
        return out.reshape(K, self.cfg.height, self.cfg.width)


class RendererDepth:
    """The oracle: ``mujoco.Renderer`` depth of the same camera in a tile's model (no noise, no jitter)."""

    def __init__(self, cfg: DepthConfig) -> None:
        self.cfg = cfg
        self._renderers: dict[int, tuple] = {}

    def _setup(self, model: mujoco.MjModel):
        key = id(model)
        if key not in self._renderers:
            cfg = self.cfg
            m = copy.copy(model)  # camera and visual settings change: keep the physics model untouched
            cid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, lite3.DEPTH_CAMERA)
            fx, fy, _, _ = intrinsics(cfg)
            m.cam_sensorsize[cid] = [cfg.width, cfg.height]  # pixel units: focal lengths are in pixels
            m.cam_intrinsic[cid] = [fx, fy, 0.0, 0.0]
            m.cam_resolution[cid] = [cfg.width, cfg.height]
            m.cam_pos[cid] = cfg.mount_pos
            quat = np.empty(4)
            mujoco.mju_mat2Quat(quat, mount_rotation(math.radians(cfg.mount_pitch_deg)).reshape(-1))
            m.cam_quat[cid] = quat
            m.vis.map.znear = 0.01 / max(m.stat.extent, 1e-6)
            m.vis.map.zfar = 50.0 / max(m.stat.extent, 1e-6)
            try:
                r = mujoco.Renderer(m, height=cfg.height, width=cfg.width)
            except Exception as e:
                raise RuntimeError(
                    f"mujoco.Renderer failed with MUJOCO_GL={os.environ.get('MUJOCO_GL')!r} ({e}). Install the "
                    "EGL/OSMesa libraries with `bash scripts/setup.sh`, and set MUJOCO_GL=egl (or osmesa) or "
                    "import sparsewalk before mujoco") from None
            r.enable_depth_rendering()
            self._renderers[key] = (m, mujoco.MjData(m), r, cid)
        return self._renderers[key]

    def render(self, model: mujoco.MjModel, qpos: np.ndarray) -> np.ndarray:
        """(H, W) float32 z-depth [m] of one configuration ``qpos`` in ``model`` (a tile model)."""
        m, d, r, cid = self._setup(model)
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        mujoco.mj_camlight(m, d)
        r.update_scene(d, camera=cid)
        return r.render().astype(np.float32)

    def close(self) -> None:
        for _, _, r, _ in self._renderers.values():
            r.close()
        self._renderers = {}


def add_noise(depth: torch.Tensor, cfg: DepthConfig, gen: torch.Generator,
              scale: torch.Tensor | None = None) -> torch.Tensor:
    """A RealSense-like corruption of metric depth (K, H, W) [m]; 0 marks a missing pixel.

    In order: flying pixels and dropouts at depth discontinuities (a pixel whose 4-neighbour differs by more
    than ``edge_threshold``: with ``edge_noise_prob`` it becomes missing or takes its farthest neighbour's
    depth, evenly), Gaussian noise with std ``noise_std_base + noise_std_per_m2 * d^2``, random missing pixels
    (``dropout_prob``) and a Poisson number of elliptical holes per frame. ``scale`` (K,) multiplies each
    frame's probabilities, std and hole rate (``DepthConfig.noise_scale``); None is 1 for all.
    """
    K, H, W = depth.shape
    d = depth.clone()
    s = torch.ones(()) if scale is None else scale.float().view(K, 1, 1)
    if cfg.edge_noise_prob > 0 and cfg.edge_threshold > 0:
        pad = torch.nn.functional.pad(depth[:, None], (1, 1, 1, 1), mode="replicate")[:, 0]
        nbs = torch.stack([pad[:, :-2, 1:-1], pad[:, 2:, 1:-1], pad[:, 1:-1, :-2], pad[:, 1:-1, 2:]])
        edge = ((nbs - depth).abs() > cfg.edge_threshold).any(0)
        hit = edge & (torch.rand(d.shape, generator=gen) < cfg.edge_noise_prob * s)
        missing = torch.rand(d.shape, generator=gen) < 0.5
        d = torch.where(hit & missing, torch.zeros(()), torch.where(hit, nbs.amax(0), d))
    std = (cfg.noise_std_base + cfg.noise_std_per_m2 * d * d) * s
    d = torch.where(d > 0, d + std * torch.randn(d.shape, generator=gen), d)
    if cfg.dropout_prob > 0:
        d = torch.where(torch.rand(d.shape, generator=gen) < cfg.dropout_prob * s, torch.zeros(()), d)
    if cfg.holes_per_frame > 0:
        counts = torch.poisson(torch.full((K,), cfg.holes_per_frame) * s.reshape(-1), generator=gen).clamp(max=8).long()
        M = int(counts.max()) if K else 0
        if M > 0:
            lo, hi = cfg.hole_radius_px
            cy = torch.rand(K, M, 1, 1, generator=gen) * H
            cx = torch.rand(K, M, 1, 1, generator=gen) * W
            ry = lo + (hi - lo) * torch.rand(K, M, 1, 1, generator=gen)
            rx = lo + (hi - lo) * torch.rand(K, M, 1, 1, generator=gen)
            yy = torch.arange(H, dtype=torch.float32).view(1, 1, H, 1) + 0.5
            xx = torch.arange(W, dtype=torch.float32).view(1, 1, 1, W) + 0.5
            inside = ((yy - cy) / ry.clamp(min=1e-3)) ** 2 + ((xx - cx) / rx.clamp(min=1e-3)) ** 2 <= 1.0
            active = torch.arange(M).view(1, M, 1, 1) < counts.view(K, 1, 1, 1)
            d = torch.where((inside & active).any(1), torch.zeros(()), d)
    return d


class DepthStream:
    """The frames an env's policy sees: captured at ``rate_hz`` from a per-env phase, delivered after a
    per-episode latency, with a per-episode camera jitter; the latest ``frames`` preprocessed images.

    frames: (N, F, H, W) float32 in [-0.5, 0.5], oldest first. A frame captured at control step k (after the
    physics of that step) becomes visible at step k + latency, latency in whole control steps and below one
    frame period. At a reset the env's frames are all filled with one fresh, undelayed frame.
    """

    def __init__(self, cfg: DepthConfig, camera: DepthCamera, num_envs: int, control_dt: float,
                 gen: torch.Generator, caster: str = "numba", geom_poses=None) -> None:
        """``caster``: 'numba' (host) or 'warp' (:meth:`DepthCamera.render_torch` on the env's device, with
        ``geom_poses(ids)`` giving the robot geoms' poses when the physics has them). The buffers are made on
        the current default device (the env's)."""
        self.cfg, self.camera, self.gen = cfg, camera, gen
        self.caster, self.geom_poses = caster, geom_poses
        self.control_dt = control_dt
        self.period = int(round(1.0 / (cfg.rate_hz * control_dt)))
        n, H, W = num_envs, cfg.height, cfg.width
        self.frames = torch.zeros(n, cfg.frames, H, W)
        self.pending = torch.zeros(n, H, W)
        self.release = torch.full((n,), -1, dtype=torch.long)
        self.phase = torch.zeros(n, dtype=torch.long)
        self.latency = torch.zeros(n, dtype=torch.long)
        self.jitter = torch.zeros(n, 4)
        self.noise_scale = torch.ones(n)
        self.scaled = cfg.noise and tuple(cfg.noise_scale) != (1.0, 1.0)
        """Per-episode noise factors are drawn (only then: other runs keep their random stream)."""
        self.seconds = 0.0
        """Wall time spent rendering, noising and preprocessing frames (for the benchmarks)."""
        self.version = torch.zeros(n, dtype=torch.long)
        """Counts the changes of each env's frames (new deliveries and resets): consumers cache per version."""

    def _capture(self, ids: torch.Tensor, tiles: torch.Tensor, qpos: torch.Tensor) -> torch.Tensor:
        t0 = time.perf_counter()
        try:
            return self._render(ids, tiles, qpos)
        finally:
            self.seconds += time.perf_counter() - t0

    def _render(self, ids: torch.Tensor, tiles: torch.Tensor, qpos: torch.Tensor) -> torch.Tensor:
        cfg = self.cfg
        if self.caster == "warp":
            poses = self.geom_poses(ids) if self.geom_poses is not None else None
            metric = self.camera.render_torch(tiles[ids], qpos[ids], self.jitter[ids], poses)
        else:
            metric = torch.from_numpy(self.camera.render(tiles[ids].numpy(), qpos[ids].numpy(),
                                                         self.jitter[ids].double().numpy()))
        if cfg.noise:
            metric = add_noise(metric, cfg, self.gen, self.noise_scale[ids] if self.scaled else None)
        return preprocess(metric, cfg.near, cfg.far).float()

    def reset(self, ids: torch.Tensor, tiles: torch.Tensor, qpos: torch.Tensor) -> None:
        """New episode for ``ids``: sample phase, latency and jitter, and fill the frames."""
        cfg, g, k = self.cfg, self.gen, len(ids)
        if k == 0:
            return
        self.phase[ids] = torch.randint(0, self.period, (k,), generator=g)
        lo, hi = cfg.latency_s
        lat = lo + (hi - lo) * torch.rand(k, generator=g) if cfg.noise else torch.full((k,), lo)
        self.latency[ids] = torch.round(lat / self.control_dt).long()
        if cfg.noise:
            u = torch.rand(k, 4, generator=g) * 2 - 1
            self.jitter[ids] = u * torch.tensor([cfg.pos_jitter] * 3 + [math.radians(cfg.pitch_jitter_deg)])
        else:
            self.jitter[ids] = 0.0
        if self.scaled:
            lo, hi = cfg.noise_scale
            self.noise_scale[ids] = lo + (hi - lo) * torch.rand(k, generator=g)
        self.release[ids] = -1
        self.frames[ids] = self._capture(ids, tiles, qpos)[:, None].expand(-1, cfg.frames, -1, -1)
        self.version[ids] += 1

    def step(self, step_count: torch.Tensor, tiles: torch.Tensor, qpos: torch.Tensor, skip: torch.Tensor) -> None:
        """After a control step: capture where due, then deliver frames whose latency has passed.

        step_count: (N,) control steps since each env's reset; skip: (N,) bool, envs reset at this step."""
        due = ((step_count + self.phase) % self.period == 0) & ~skip
        if due.any():
            ids = due.nonzero().squeeze(-1)
            self.pending[ids] = self._capture(ids, tiles, qpos)
            self.release[ids] = step_count[ids] + self.latency[ids]
        ready = (self.release >= 0) & (step_count >= self.release) & ~skip
        if ready.any():
            ids = ready.nonzero().squeeze(-1)
            self.frames[ids] = torch.cat([self.frames[ids, 1:], self.pending[ids, None]], 1)
            self.release[ids] = -1
            self.version[ids] += 1

    def state_dict(self) -> dict:
        return {k: getattr(self, k).clone()
                for k in ("frames", "pending", "release", "phase", "latency", "jitter", "noise_scale", "version")}

    def load_state_dict(self, st: dict) -> None:
        for k, v in st.items():
            setattr(self, k, v.clone())


def sample_poses(layouts, tiles: np.ndarray, rng: np.random.Generator, nq: int,
                 joint_range: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """(K, nq) robot configurations over the given tiles, for the accuracy tests and the benchmark: the base
    anywhere along the track within 0.6 m of its centre line, 0.15-0.45 m above the platform level, yaw
    within +-0.5 rad, roll and pitch within +-0.2 rad; joints uniform in ``joint_range`` (lower, upper) or at
    the default pose."""
    K = len(tiles)
    q = np.zeros((K, nq))
    length = np.array([layouts[t].length for t in tiles])
    q[:, 0] = 0.4 + rng.uniform(0.0, 1.0, K) * (length - 0.8)
    q[:, 1] = rng.uniform(-0.6, 0.6, K)
    q[:, 2] = rng.uniform(0.15, 0.45, K)
    roll, pitch, yaw = rng.uniform(-0.2, 0.2, K), rng.uniform(-0.2, 0.2, K), rng.uniform(-0.5, 0.5, K)
    cr, sr, cp, sp, cy, sy = (np.cos(roll / 2), np.sin(roll / 2), np.cos(pitch / 2), np.sin(pitch / 2),
                              np.cos(yaw / 2), np.sin(yaw / 2))
    q[:, 3] = cr * cp * cy + sr * sp * sy
    q[:, 4] = sr * cp * cy - cr * sp * sy
    q[:, 5] = cr * sp * cy + sr * cp * sy
    q[:, 6] = cr * cp * sy - sr * sp * cy
    if joint_range is None:
        q[:, 7:] = np.asarray(lite3.DEFAULT_POSE)
    else:
        q[:, 7:] = rng.uniform(joint_range[0], joint_range[1], (K, 12))
    return q
