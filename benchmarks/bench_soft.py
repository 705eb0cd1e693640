"""Env throughput on soft terrain (flat physics, observations from the sparse tiles) against the real tiles,
mixed terrain with the ground-truth heightmaps (preset hmap_gt), timed in the same rotation.

    python benchmarks/bench_soft.py [--num-envs 1024]

Last line: soft_env_steps_per_s=<s> tiles_env_steps_per_s=<t> soft_vs_tiles=<s/t>.
"""

import argparse
import dataclasses

from sparsewalk.bench import bench_env
from sparsewalk.config import get_preset
from sparsewalk.train.trainer import set_threads


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--num-envs", type=int, default=1024)
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    set_threads(0)
    cfg = get_preset("hmap_gt")
    cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, num_envs=a.num_envs))
    soft = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, soft_terrain_iterations=1))
    r = bench_env(cfg, steps=a.steps, repeats=a.repeats, flat_cfg=soft)  # "flat" here is the soft env
    s, t = r["flat_env_steps_per_s"], r["env_steps_per_s"]
    print(f"real tiles: {r['runs']['env']}\nsoft terrain: {r['runs']['flat']}")
    print(f"soft_env_steps_per_s={s:.0f} tiles_env_steps_per_s={t:.0f} soft_vs_tiles={s / t:.2f}")


if __name__ == "__main__":
    main()
