"""Throughput benchmarks (figures only; no pass/fail)."""

from __future__ import annotations

import dataclasses
import statistics
import time

import torch

from sparsewalk.config import Config
from sparsewalk.env import LocomotionEnv


def bench_env(cfg: Config, steps: int = 100, repeats: int = 5, seed: int = 0) -> dict[str, float]:
    """Median env control steps/s of the full env and of bare batched physics, measured alternately in the
    same process with the same model, threads and (random) actions."""
    env = LocomotionEnv(cfg, seed=seed)
    obs = env.reset()
    n = env.num_envs
    gen = torch.Generator().manual_seed(seed)
    actions = [0.5 * torch.randn(n, 12, generator=gen) for _ in range(steps)]
    from sparsewalk.robots import lite3

    targets = [env.default_pose + lite3.ACTION_SCALE * a for a in actions]
    for a in actions[:10]:  # warm-up
        env.step(a)
    full, bare = [], []
    for _ in range(repeats):
        t = time.perf_counter()
        for a in actions:
            env.step(a)
        full.append(n * steps / (time.perf_counter() - t))
        t = time.perf_counter()
        for tg in targets:
            env.backend.step(tg)
        bare.append(n * steps / (time.perf_counter() - t))
    env.close()
    f, b = statistics.median(full), statistics.median(bare)
    return {"env_steps_per_s": f, "physics_steps_per_s": b, "ratio": f / b, "runs_env": full, "runs_physics": bare}


def with_num_envs(cfg: Config, num_envs: int) -> Config:
    return dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, num_envs=num_envs))
