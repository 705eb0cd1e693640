"""Reconstruction views (like the paper's Fig. 1-B) and per-terrain videos with depth and map insets.

Both roll a policy with a terrain reconstructor (``model.kind == "paper"`` with ``map_source ==
"reconstruction"``) out in one env on one tile, with the depth camera on, a forward command and no domain
randomisation, and record, at each moment, the ground-truth body heightmap H^b next to the reconstructor's
rough and refined maps (same 33 x 17 grid, h - z_base).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from sparsewalk.config import ConfigError

MAP_RANGE = (-0.9, 0.0)
"""Colour range of the maps [m, h - z_base]: the pit is dark, the footholds (about -0.28) bright."""


@dataclass
class Moment:
    time_s: float
    gt: np.ndarray
    """(33, 17) H^b."""
    rough: np.ndarray
    refined: np.ndarray
    depth: np.ndarray
    """(H, W) latest preprocessed depth frame the policy saw, -0.5 near to 0.5 far."""
    qpos: np.ndarray
    qvel: np.ndarray


def _check_reconstructor(cfg, checkpoint) -> None:
    if cfg.model.kind != "paper" or cfg.model.map_source != "reconstruction":
        raise ConfigError(f"{checkpoint} (preset {cfg.preset!r}) has no terrain reconstructor: reconstruction "
                          "views and videos need a policy whose map comes from T-RCr (proposed, no_adasmpl, "
                          "no_ftedge, no_terprog, no_prop, no_gru, no_refine, no_hf)")


def rollout(policy, cfg, terrain: str, level: int, seconds: float, every_s: float, vx: float = 0.8,
            seed: int = 0) -> tuple[list[Moment], object]:
    """Roll out for ``seconds`` (or until the episode ends) and keep a :class:`Moment` every ``every_s``
    seconds; returns the moments and the env's backend model of env 0 (for rendering)."""
    from sparsewalk.algo.paper_ppo import targets_from_critic
    from sparsewalk.env import LocomotionEnv
    from sparsewalk.eval.play import one_tile_config
    from sparsewalk.sensors.heightmap import BODY_SHAPE

    env = LocomotionEnv(one_tile_config(cfg, terrain, level, episode_s=max(seconds, 1.0) + 1.0), seed=seed)
    try:
        obs = env.reset()
        state = policy.initial_state(1)
        every = max(1, int(round(every_s / env.dt)))
        moments: list[Moment] = []
        with torch.no_grad():
            for t in range(int(round(seconds / env.dt))):
                env.commands[:] = torch.tensor([vx, 0.0, 0.0])
                out = policy.step(obs["policy"], obs.get("depth"), state)
                state = out["state"]
                if t % every == every - 1:
                    gt = targets_from_critic(obs["critic"])["hb"][0].view(BODY_SHAPE)
                    rough = out["rough"][0].view(BODY_SHAPE)
                    refined = out["refined"][0].view(BODY_SHAPE) if out["refined"] is not None else rough
                    moments.append(Moment((t + 1) * env.dt, gt.numpy().copy(),
                                          rough.numpy().copy(), refined.numpy().copy(),
                                          obs["depth"][0, -1].numpy().copy(), env.backend.qpos[0].numpy().copy(),
                                          env.backend.qvel[0].numpy().copy()))
                res = env.step(out["mean"])
                obs = res.obs
                if bool(res.terminated[0] | res.truncated[0]):
                    break
        return moments, env.backend.models[0]
    finally:
        env.close()


def reconstruction_views(checkpoint: str | Path, out: str | Path, terrains: tuple[str, ...], level: int = 5,
                         moments: int = 3, every_s: float = 1.0, vx: float = 0.8, seed: int = 0,
                         note: str = "") -> Path:
    """A PNG with one row per terrain type and, for each of ``moments`` moments ``every_s`` apart, the
    ground-truth H^b, the rough and the refined reconstruction side by side (robot at the left edge of
    each map, facing right). ``note`` is printed on the figure (e.g. its provenance)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sparsewalk.eval.policy_io import load_policy
    from sparsewalk.sensors.heightmap import BODY_X, BODY_Y

    policy, cfg, _ = load_policy(checkpoint)
    _check_reconstructor(cfg, checkpoint)
    rows = []
    for t in terrains:
        ms, _ = rollout(policy, cfg, t, level, moments * every_s + 0.01, every_s, vx, seed)
        rows.append((t, ms))
    fig, axes = plt.subplots(len(rows), 3 * moments, figsize=(1.9 * 3 * moments + 1.2, 1.35 * len(rows) + 0.4),
                             squeeze=False, layout="constrained")
    ext = (BODY_X[0], BODY_X[1], BODY_Y[0], BODY_Y[1])
    im = None
    for r, (t, ms) in enumerate(rows):
        for k in range(moments):
            for c, name in enumerate(("ground truth", "rough", "refined")):
                ax = axes[r][3 * k + c]
                ax.set_xticks([])
                ax.set_yticks([])
                if k >= len(ms):  # the episode ended (a fall) before this moment
                    ax.text(0.5, 0.5, "fell", ha="center", va="center", transform=ax.transAxes, fontsize=8)
                    continue
                m = ms[k]
                img = (m.gt, m.rough, m.refined)[c]
                im = ax.imshow(img.T, origin="lower", extent=ext, cmap="viridis", vmin=MAP_RANGE[0],
                               vmax=MAP_RANGE[1], interpolation="nearest")
                mae = "" if c == 0 else f"\nMAE {100 * np.abs(img - m.gt).mean():.1f} cm"
                ax.set_title(f"t={m.time_s:.1f} s {name}{mae}", fontsize=7)
                if c == 0 and k == 0:
                    ax.set_ylabel(f"{t} L{level}", fontsize=8)
    if im is not None:
        fig.colorbar(im, ax=axes, shrink=0.8, label="h - z_base [m]")
    if note:
        fig.suptitle(note, fontsize=8, color="crimson")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out


def _colour(img: np.ndarray, lo: float, hi: float, cmap: str, scale: int) -> np.ndarray:
    import matplotlib

    rgb = matplotlib.colormaps[cmap](np.clip((img - lo) / (hi - lo), 0.0, 1.0))[..., :3]
    rgb = (rgb * 255).astype(np.uint8)
    return np.repeat(np.repeat(rgb, scale, 0), scale, 1)


def terrain_video(checkpoint: str | Path, out: str | Path, terrain: str, level: int = 5, seconds: float = 4.0,
                  fps: int = 10, width: int = 480, height: int = 270, vx: float = 0.8, seed: int = 0) -> Path:
    """A clip of the robot on one tile (GIF or MP4 by the suffix of ``out``) with two insets at the top
    left: the latest depth frame the policy saw and its refined reconstruction (forward is up)."""
    import imageio

    from sparsewalk.eval.policy_io import load_policy
    from sparsewalk.eval.render import Recorder

    policy, cfg, _ = load_policy(checkpoint)
    _check_reconstructor(cfg, checkpoint)
    ms, model = rollout(policy, cfg, terrain, level, seconds, 1.0 / fps, vx, seed)
    rec = Recorder(model, width=width, height=height)
    frames = []
    try:
        for m in ms:
            f = rec.frame(m.qpos, m.qvel)
            depth = _colour(m.depth, -0.5, 0.5, "magma", 1)
            # the map with forward up and left on the left: rows = x (flipped), columns = y (flipped)
            hmap = _colour(m.refined[::-1, ::-1], *MAP_RANGE, "viridis", 3)
            y = 4
            for inset in (depth, hmap):
                h, w = inset.shape[:2]
                if y + h <= f.shape[0] and 4 + w <= f.shape[1]:
                    f[y:y + h, 4:4 + w] = inset
                y += h + 4
            frames.append(f)
    finally:
        rec.close()
    if not frames:
        raise RuntimeError(f"video on {terrain} L{level}: the episode ended before the first frame")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix.lower() == ".gif":
        imageio.mimsave(out, frames, duration=1000 / fps, loop=0)
    else:
        imageio.mimsave(out, frames, fps=fps, macro_block_size=1)
    return out
