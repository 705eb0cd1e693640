"""Ground-truth heightmaps sampled from the tiles' dense height grids (torch, batched).

H^b (body map): a 33 x 17 grid in the robot's yaw-aligned frame, x from -0.5 m (behind) to +1.1 m (ahead),
y from -0.4 m to +0.4 m, 5 cm apart (both ends included), stored x-major: H^b[n, i, j] is at
x = -0.5 + 0.05 i, y = -0.4 + 0.05 j.
H^f (foot patches): for each foot, a 5 x 5 grid from -0.1 m to +0.1 m around the foot, yaw-aligned, 5 cm apart.

Height reference: every value is the terrain height minus the base height, h(p) - z_base [m], clipped to
[floor, 1.0] (floor: ``env.obs.heightmap_floor``, -1.5 by default); on flat ground at the nominal stance this is
about -0.28. With ``env.obs.heightmap_pit_value`` v, every value below the floor reads v instead.
"""

from __future__ import annotations

import numpy as np
import torch

try:
    from sparsewalk.sensors import _heightmap_numba as _numba
except ImportError:  # numba is optional: the torch path gives the same values, slower
    _numba = None

BODY_X = (-0.5, 1.1)
BODY_Y = (-0.4, 0.4)
BODY_RES = 0.05
BODY_SHAPE = (33, 17)
FOOT_HALF = 0.1
FOOT_SHAPE = (5, 5)
HEIGHT_CLIP = (-1.5, 1.0)
"""The default clip; ``HeightSampler(clip=...)`` sets another lower bound."""


def body_points() -> torch.Tensor:
    """(561, 2) body-frame sample offsets, x-major."""
    xs = torch.linspace(BODY_X[0], BODY_X[1], BODY_SHAPE[0])
    ys = torch.linspace(BODY_Y[0], BODY_Y[1], BODY_SHAPE[1])
    gx, gy = torch.meshgrid(xs, ys, indexing="ij")
    return torch.stack([gx.reshape(-1), gy.reshape(-1)], -1)


def foot_points() -> torch.Tensor:
    """(25, 2) offsets around a foot, x-major."""
    r = torch.linspace(-FOOT_HALF, FOOT_HALF, FOOT_SHAPE[0])
    gx, gy = torch.meshgrid(r, r, indexing="ij")
    return torch.stack([gx.reshape(-1), gy.reshape(-1)], -1)


def coarser_view(maps: torch.Tensor, floor: float, pit_value: float | None) -> torch.Tensor:
    """Maps ``h(p) - z_base`` read with a higher floor: every value below ``floor`` reads ``pit_value`` (None: the
    floor itself), as a sampler with that view gives them. Exact for maps whose own floor is lower than ``floor``
    (see :func:`view_derivable`): a distillation then feeds a teacher trained on that view the student's maps."""
    return torch.where(maps < floor, torch.full_like(maps, floor if pit_value is None else pit_value), maps)


def shift_maps(maps: torch.Tensor, direction: torch.Tensor) -> torch.Tensor:
    """(N, 561 + 100) [H^b, H^f] with each env's maps moved by one cell: ``direction`` (N,) 0 / 1 the rows (x) by
    +1 / -1 (the map shows what lies a cell further ahead / behind), 2 / 3 the columns (y) by +1 / -1; the cells
    that move in repeat the border. H^b (33 x 17) and each foot's H^f (5 x 5) move alike."""
    n, k = maps.shape[0], BODY_SHAPE[0] * BODY_SHAPE[1]
    b, f = maps[:, :k].view(n, *BODY_SHAPE), maps[:, k:].view(n, 4, 5, 5)

    def moved(t: torch.Tensor) -> torch.Tensor:  # (4, N, ..., R, C): the four shifts
        return torch.stack([torch.cat([t[..., 1:, :], t[..., -1:, :]], -2),
                            torch.cat([t[..., :1, :], t[..., :-1, :]], -2),
                            torch.cat([t[..., 1:], t[..., -1:]], -1), torch.cat([t[..., :1], t[..., :-1]], -1)])

    rows = torch.arange(n)
    return torch.cat([moved(b)[direction, rows].reshape(n, -1), moved(f)[direction, rows].reshape(n, -1)], -1)


def view_derivable(floor: float, pit_value: float | None, to_floor: float, to_pit_value: float | None) -> bool:
    """Whether maps read with (``floor``, ``pit_value``) give the maps of (``to_floor``, ``to_pit_value``) by
    :func:`coarser_view`: the same view, or a lower floor (every value it alters is below ``to_floor`` in both)."""
    return (floor, pit_value) == (to_floor, to_pit_value) or floor < to_floor


class HeightSampler:
    """Nearest-cell lookups into a stack of tile grids.

    grids: (P, H, W) float32 tile height grids (padded with each tile's pit floor); cell (i, j) has its
    centre at x = (j + 0.5) res, y = -width/2 + (i + 0.5) res in the tile frame, which is the world frame of
    each env's model. ``floor``: (P,) height outside a tile.
    """

    def __init__(self, grids: torch.Tensor, floor: torch.Tensor, res: float, width: float,
                 clip: tuple[float, float] = HEIGHT_CLIP, pit_value: float | None = None) -> None:
        self.clip = (float(clip[0]), float(clip[1]))
        """(low, high) bounds of every map value h(p) - z_base [m]."""
        self.pit_value = None if pit_value is None else float(pit_value)
        """What every value below ``clip[0]`` reads instead of ``clip[0]``; None: a plain clip."""
        self.grids = grids.contiguous()
        self.flat = self.grids.view(-1)
        self.floor = floor
        self.P, self.H, self.W = grids.shape
        self.res, self.width = res, width
        self.body = body_points().to(grids.device)
        self.foot = foot_points().to(grids.device)
        self.use_numba = _numba is not None and grids.device.type == "cpu"
        """The fused numba pass on the host; the torch path (same values) on any other device."""
        if self.use_numba:
            self._grids_np = self.grids.numpy()
            self._floor_np = self.floor.numpy().astype(np.float32)
            self._body_np = self.body.numpy()
            self._foot_np = self.foot.numpy()

    def cells(self, tile: torch.Tensor, xy: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Flat cell indices (N, K) into the grid stack for world points xy (N, K, 2), and an in-tile mask."""
        j = torch.floor(xy[..., 0] / self.res).long()
        i = torch.floor((xy[..., 1] + self.width / 2) / self.res).long()
        ok = (i >= 0) & (i < self.H) & (j >= 0) & (j < self.W)
        idx = tile[:, None] * (self.H * self.W) + i.clamp(0, self.H - 1) * self.W + j.clamp(0, self.W - 1)
        return idx, ok

    def heights(self, tile: torch.Tensor, xy: torch.Tensor) -> torch.Tensor:
        """(N, K) terrain heights at world points xy (N, K, 2) of envs on tiles ``tile`` (N,)."""
        idx, ok = self.cells(tile, xy)
        h = self.flat[idx]
        return torch.where(ok, h, self.floor[tile][:, None])

    def maps(self, tile: torch.Tensor, base_pos: torch.Tensor, yaw: torch.Tensor, feet_xy: torch.Tensor) -> torch.Tensor:
        """(N, 561 + 100) [H^b flattened, H^f flattened] in one fused pass (numba on the host when available)."""
        if not self.use_numba:
            n = tile.shape[0]
            return torch.cat([self.body_map(tile, base_pos, yaw).reshape(n, -1),
                              self.foot_maps(tile, base_pos, yaw, feet_xy).reshape(n, -1)], -1)
        n = tile.shape[0]
        out = np.empty((n, self.body.shape[0] + 4 * self.foot.shape[0]), dtype=np.float32)
        _numba.sample_maps(self._grids_np, self._floor_np, tile.numpy(), _f32(base_pos), _f32(yaw), _f32(feet_xy),
                           self._body_np, self._foot_np, self.res, self.width / 2, self._low, self.clip[1],
                           out)
        return self._below_floor(torch.from_numpy(out))

    @property
    def _low(self) -> float:
        """The clip's lower bound before :meth:`_below_floor`: the pit value sits below the floor."""
        return self.clip[0] if self.pit_value is None else min(self.pit_value, self.clip[0])

    def _below_floor(self, h: torch.Tensor) -> torch.Tensor:
        return h if self.pit_value is None else coarser_view(h, self.clip[0], self.pit_value)

    def body_map(self, tile: torch.Tensor, base_pos: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
        """(N, 33, 17) H^b."""
        xy = _yaw_transform(self.body, base_pos[:, :2], yaw)
        h = self.heights(tile, xy) - base_pos[:, 2:3]
        return self._below_floor(h.clamp(self._low, self.clip[1])).view(-1, *BODY_SHAPE)

    def foot_maps(self, tile: torch.Tensor, base_pos: torch.Tensor, yaw: torch.Tensor,
                  feet_xy: torch.Tensor) -> torch.Tensor:
        """(N, 4, 5, 5) H^f around the four feet (feet_xy: (N, 4, 2) world)."""
        n = tile.shape[0]
        c, s = torch.cos(yaw)[:, None, None], torch.sin(yaw)[:, None, None]
        ox, oy = self.foot[:, 0], self.foot[:, 1]
        px = feet_xy[..., 0:1] + c * ox - s * oy  # (N, 4, 25)
        py = feet_xy[..., 1:2] + s * ox + c * oy
        xy = torch.stack([px, py], -1).view(n, -1, 2)
        h = self.heights(tile, xy) - base_pos[:, 2:3]
        return self._below_floor(h.clamp(self._low, self.clip[1])).view(n, 4, *FOOT_SHAPE)


def _f32(t: torch.Tensor) -> np.ndarray:
    return np.ascontiguousarray(t.detach().numpy(), dtype=np.float32)


def _yaw_transform(points: torch.Tensor, origin: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    c, s = torch.cos(yaw)[:, None], torch.sin(yaw)[:, None]
    x = origin[:, 0:1] + c * points[:, 0] - s * points[:, 1]
    y = origin[:, 1:2] + s * points[:, 0] + c * points[:, 1]
    return torch.stack([x, y], -1)
