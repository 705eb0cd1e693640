"""Roll a checkpoint out in one env and write a video."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import torch

from sparsewalk.config import TerrainConfig
from sparsewalk.eval.policy_io import deterministic_actor, load_policy
from sparsewalk.eval.render import Recorder, select_gl_backend


def play(checkpoint: str, out: str, *, seconds: float = 10.0, vx: float = 1.0, yaw: float = 0.8, fps: int = 25,
         width: int = 640, height: int = 360, seed: int = 0, terrain: str | None = None, level: int = 0) -> Path:
    select_gl_backend()
    import imageio

    from sparsewalk.env import LocomotionEnv

    policy, cfg, _ = load_policy(checkpoint)
    ec = cfg.env
    if terrain is not None:  # one tile of this type and level; the command stays forward
        ec = dataclasses.replace(ec, terrain=terrain, level=level,
                                 curriculum=dataclasses.replace(ec.curriculum, variants=1, level_curriculum=False,
                                                                spawn_on_track=0.0, spawn_y_jitter=0.0))
        yaw = 0.0
    cfg = dataclasses.replace(cfg, env=dataclasses.replace(
        ec, num_envs=1, randomization=dataclasses.replace(ec.randomization, enabled=False),
        commands=dataclasses.replace(ec.commands, resample_s=1e9),
        termination=dataclasses.replace(ec.termination, episode_s=max(seconds, 1.0) + 1.0)))
    env = LocomotionEnv(cfg, seed=seed)
    obs = env.reset()
    act = deterministic_actor(policy)
    rec = Recorder(env.backend.models[0], width=width, height=height)
    steps = int(round(seconds / env.dt))
    every = max(1, int(round(1.0 / (fps * env.dt))))
    frames = []
    for t in range(steps):
        turning = t >= steps // 2 and yaw != 0.0
        env.commands[:] = torch.tensor([0.0, 0.0, yaw]) if turning else torch.tensor([vx, 0.0, 0.0])
        res = env.step(act(obs))
        act.done(res.terminated | res.truncated)
        obs = res.obs
        if t % every == 0:
            frames.append(rec.frame(env.backend.qpos[0].numpy(), env.backend.qvel[0].numpy()))
    rec.close()
    env.close()
    out_path = Path(out)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    if out_path.suffix.lower() == ".gif":
        imageio.mimsave(out_path, frames, duration=1000 / fps * every / every, loop=0)
    else:
        imageio.mimsave(out_path, frames, fps=fps, macro_block_size=1)
    return out_path


def one_tile_config(cfg, terrain: str, level: int, *, episode_s: float | None = None, depth=None):
    """``cfg`` for one env on one tile of ``terrain`` at ``level``: the paper's tiles (the default
    TerrainConfig, as in the crossing eval), started on the start platform, no randomisation, commands never
    resampled, the ground-truth heightmaps on; ``episode_s`` and ``depth`` (a DepthConfig) replace the
    checkpoint's when given."""
    ec = cfg.env
    ec = dataclasses.replace(
        ec, num_envs=1, terrain=terrain, level=level, privileged_heightmaps=True, terrain_cfg=TerrainConfig(),
        depth=ec.depth if depth is None else depth,
        curriculum=dataclasses.replace(ec.curriculum, variants=1, level_curriculum=False, spawn_on_track=0.0,
                                       spawn_y_jitter=0.0),
        randomization=dataclasses.replace(ec.randomization, enabled=False),
        commands=dataclasses.replace(ec.commands, resample_s=1e9),
        termination=ec.termination if episode_s is None else dataclasses.replace(ec.termination,
                                                                                  episode_s=episode_s))
    return dataclasses.replace(cfg, env=ec)


def depth_strip(checkpoint: str, out: str, *, terrain: str | None, level: int = 0, vx: float = 0.8,
                frames: int = 8, start_s: float = 1.0, seed: int = 0) -> Path:
    """Roll a checkpoint out on one tile with the depth camera on and write a PNG: for ``frames``
    consecutive depth frames (10 Hz), the latest frame the policy sees, the ground-truth body heightmap H^b
    at that step and the robot's pose on the tile (top view)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sparsewalk.config import ConfigError, DepthConfig
    from sparsewalk.env import LocomotionEnv
    from sparsewalk.sensors.heightmap import BODY_SHAPE, BODY_X, BODY_Y

    policy, cfg, _ = load_policy(checkpoint)
    ec = cfg.env
    tile_type = terrain if terrain is not None else (ec.terrain if ec.terrain not in ("flat", "mixed") else None)
    if tile_type is None:
        raise ConfigError(f"play --show depth needs a tile: the checkpoint's terrain is {ec.terrain!r}; pass "
                          "--terrain TYPE (stepping_stones, stepping_stones_high, balance_beams, stepping_beams, "
                          "gaps, flat) and --level L")
    cfg = one_tile_config(cfg, tile_type, level, depth=ec.depth if ec.depth.enabled else DepthConfig(enabled=True))
    env = LocomotionEnv(cfg, seed=seed)
    obs = env.reset()
    act = deterministic_actor(policy)
    period = env.depth.period
    start = int(round(start_s / env.dt))
    shots = []
    last = obs["depth"][0, -1].clone()
    for t in range(start + period * (frames + 2) * 3):
        env.commands[:] = torch.tensor([vx, 0.0, 0.0])
        res = env.step(act(obs))
        act.done(res.terminated | res.truncated)
        obs = res.obs
        if bool(res.terminated[0] | res.truncated[0]):
            shots.clear()  # keep consecutive frames of one episode
            continue
        new = not torch.equal(obs["depth"][0, -1], last)
        last = obs["depth"][0, -1].clone()
        if t >= start and new:
            s = env.state
            hb = env.heightmaps[0, : BODY_SHAPE[0] * BODY_SHAPE[1]].view(BODY_SHAPE).numpy().copy()
            shots.append((t * env.dt, last.numpy().copy(), hb, s.base_pos[0].numpy().copy(), float(s.rpy[0, 2])))
            if len(shots) == frames:
                break
    layout = env.pool.layouts[int(env.tile[0])]
    env.close()
    if not shots:
        raise RuntimeError("play --show depth: the robot fell before the first frame; try another --seed or --level")
    fig, axes = plt.subplots(len(shots), 3, figsize=(11, 2.3 * len(shots)), squeeze=False,
                             gridspec_kw={"width_ratios": [1.5, 1.6, 2.2]})
    ext = (0, layout.heights.shape[1] * layout.resolution, -layout.width / 2, layout.width / 2)
    for row, (time_s, img, hb, pos, yaw) in zip(axes, shots):
        a, b, c = row
        a.imshow(img, cmap="magma", vmin=-0.5, vmax=0.5, interpolation="nearest")
        a.set_title(f"t={time_s:.2f} s: depth, -0.5 (near) to 0.5 (far)", fontsize=8)
        a.axis("off")
        b.imshow(hb.T, origin="lower", extent=(BODY_X[0], BODY_X[1], BODY_Y[0], BODY_Y[1]), cmap="viridis",
                 vmin=-0.9, vmax=0.0, interpolation="nearest")
        b.set_title("H^b ground truth (h - z_base)", fontsize=8)
        b.tick_params(labelsize=6)
        c.imshow(layout.heights, origin="lower", extent=ext, cmap="viridis", vmin=-layout.pit_depth, vmax=0.06,
                 interpolation="nearest")
        c.arrow(pos[0], pos[1], 0.3 * math.cos(yaw), 0.3 * math.sin(yaw), color="r", width=0.03)
        c.set_xlim(pos[0] - 1.0, pos[0] + 2.0)
        c.set_ylim(-1.0, 1.0)
        c.set_title(f"pose on {layout.type} L{layout.level}: x={pos[0]:.2f} y={pos[1]:.2f} yaw={yaw:.2f}",
                    fontsize=8)
        c.tick_params(labelsize=6)
    fig.tight_layout()
    out_path = Path(out)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_path, dpi=100)
    plt.close(fig)
    return out_path
