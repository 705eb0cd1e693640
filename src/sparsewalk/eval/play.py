"""Roll a checkpoint out in one env and write a video."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import torch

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
                                 curriculum=dataclasses.replace(ec.curriculum, variants=1, level_curriculum=False))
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
        obs = env.step(act(obs["policy"])).obs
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
