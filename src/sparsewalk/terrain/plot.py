"""Pictures of tiles: top view with edge masks, and the body heightmap at the spawn pose."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from sparsewalk.robots import lite3
from sparsewalk.sensors.heightmap import BODY_SHAPE, BODY_X, BODY_Y, HeightSampler
from sparsewalk.terrain.edges import EdgeTable
from sparsewalk.terrain.layout import TileLayout


def spawn_body_map(layout: TileLayout) -> np.ndarray:
    """(33, 17) H^b with the robot at the spawn point, facing +x, base at the default height."""
    sampler = HeightSampler(torch.from_numpy(layout.heights)[None], torch.tensor([-layout.pit_depth]),
                            layout.resolution, layout.width)
    base = torch.tensor([[layout.spawn[0], layout.spawn[1], lite3.default_base_height()]])
    return sampler.body_map(torch.zeros(1, dtype=torch.long), base, torch.zeros(1))[0].numpy()


def mask_image(layout: TileLayout, step: float = 0.005) -> tuple[np.ndarray, tuple[float, float, float, float]]:
    """Edge-mask codes of the tile on a ``step`` lattice (rows y, columns x) and its extent, for pictures."""
    from sparsewalk.terrain.world import layout_edges

    table = EdgeTable([layout_edges(layout)], layout.length, layout.width, layout.resolution)
    nx, ny = int(round(layout.length / step)), int(round(layout.width / step))
    xs = (np.arange(nx) + 0.5) * step
    ys = -layout.width / 2 + (np.arange(ny) + 0.5) * step
    gy, gx = np.meshgrid(ys, xs, indexing="ij")
    xy = torch.from_numpy(np.stack([gx.ravel(), gy.ravel()], -1).astype(np.float32))[None]
    codes = table.codes(torch.zeros(1, dtype=torch.long), xy)[0].numpy().reshape(ny, nx)
    return codes, (0.0, nx * step, -layout.width / 2, layout.width / 2)


def plot_tile(layout: TileLayout, out: str | Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap

    masks, mext = mask_image(layout)
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(13, 3.6), gridspec_kw={"width_ratios": [3.2, 1]})
    ext = (0, layout.heights.shape[1] * layout.resolution, -layout.width / 2, layout.width / 2)
    im = ax.imshow(layout.heights, origin="lower", extent=ext, cmap="viridis", vmin=-layout.pit_depth, vmax=0.06,
                   interpolation="nearest")
    overlay = np.ma.masked_equal(masks, 0)
    ax.imshow(overlay, origin="lower", extent=mext, cmap=ListedColormap(["#ff2020", "#ffb000"]), vmin=1, vmax=2,
              alpha=0.9, interpolation="nearest")
    ax.axvline(layout.sparse_start, color="w", lw=0.8, ls="--")
    ax.axvline(layout.sparse_end, color="w", lw=0.8, ls="--")
    sx, sy = layout.spawn
    ax.plot([sx], [sy], marker=">", color="w", ms=9)
    ax.add_patch(plt.Rectangle((sx + BODY_X[0], sy + BODY_Y[0]), BODY_X[1] - BODY_X[0], BODY_Y[1] - BODY_Y[0],
                               fill=False, ec="w", lw=1))
    ax.set_title(f"{layout.type} level {layout.level}: sparsity {layout.sparsity():.3f}, "
                 f"pit {layout.pit_depth:.2f} m (red: E 2.5 cm, amber: E 5 cm ring)", fontsize=9)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    fig.colorbar(im, ax=ax, fraction=0.025, label="height [m]")
    hb = spawn_body_map(layout)
    im2 = bx.imshow(hb.T, origin="lower", extent=(BODY_X[0], BODY_X[1], BODY_Y[0], BODY_Y[1]), cmap="viridis",
                    interpolation="nearest")
    bx.set_title(f"H^b at spawn {BODY_SHAPE[0]}x{BODY_SHAPE[1]} (h - z_base)", fontsize=9)
    bx.set_xlabel("x body [m]")
    fig.colorbar(im2, ax=bx, fraction=0.05)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
