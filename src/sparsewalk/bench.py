"""Throughput benchmarks (figures only; no pass/fail)."""

from __future__ import annotations

import dataclasses
import statistics
import time

import torch

from sparsewalk.config import Config
from sparsewalk.env import LocomotionEnv
from sparsewalk.robots import lite3


def _timed(fn, steps: int, n: int) -> float:
    t = time.perf_counter()
    for k in range(steps):
        fn(k)
    return n * steps / (time.perf_counter() - t)


def bench_env(cfg: Config, steps: int = 100, repeats: int = 5, seed: int = 0,
              flat_cfg: Config | None = None) -> dict:
    """Median env control steps/s of the full env and of bare batched physics of the same model and threads,
    with the same random actions; timed runs alternate so that host noise hits both alike. With ``flat_cfg``
    the flat env is timed in the same rotation, for the terrain / flat ratio."""
    envs = {"env": LocomotionEnv(cfg, seed=seed)}
    if flat_cfg is not None:
        envs["flat"] = LocomotionEnv(flat_cfg, seed=seed)
    n = cfg.env.num_envs
    gen = torch.Generator().manual_seed(seed)
    actions = [0.5 * torch.randn(n, 12, generator=gen) for _ in range(steps)]
    targets = [lite3.DEFAULT_POSE_TENSOR + lite3.ACTION_SCALE * a for a in actions]
    for e in envs.values():
        e.reset()
        for a in actions[:10]:  # warm-up
            e.step(a)
    runs: dict[str, list[float]] = {k: [] for k in [*envs, "physics"]}
    for _ in range(repeats):
        for name, e in envs.items():
            runs[name].append(_timed(lambda k, e=e: e.step(actions[k]), steps, n))
        backend = envs["env"].backend
        runs["physics"].append(_timed(lambda k: backend.step(targets[k]), steps, n))
    for e in envs.values():
        e.close()
    med = {k: statistics.median(v) for k, v in runs.items()}
    out = {"env_steps_per_s": med["env"], "physics_steps_per_s": med["physics"],
           "ratio": med["env"] / med["physics"], "runs": runs}
    if flat_cfg is not None:
        out["flat_env_steps_per_s"] = med["flat"]
        out["terrain_vs_flat"] = med["env"] / med["flat"]
    return out


def bench_heightmaps(cfg: Config, repeats: int = 20, seed: int = 0) -> dict:
    """Median ms to sample H^b and H^f for every env once (one control step)."""
    env = LocomotionEnv(cfg, seed=seed)
    env.reset()
    s = env.state
    yaw = s.rpy[:, 2]
    times = []
    for _ in range(repeats + 2):
        t = time.perf_counter()
        env.sampler.maps(env.tile, s.base_pos, yaw, s.foot_pos[..., :2])
        times.append((time.perf_counter() - t) * 1e3)
    env.close()
    return {"ms_per_step": statistics.median(times[2:]), "points_per_env": 33 * 17 + 4 * 25}


def with_num_envs(cfg: Config, num_envs: int) -> Config:
    return dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, num_envs=num_envs))
