"""Why and where a policy falls on one crossing-eval cell: for every robot that falls in its first episode, the
termination test that fired (roll, pitch, torso contact, base height), how far into the sparse part it got, and
the pose at the fall (roll, pitch, base height, the feet's lateral offsets, heights and progress). Prints a table of the
causes and of the fall positions, the median base height of the robots still walking the track (0.5 m past its
start to 0.5 m short of 6 m: how low the gait carries the torso), and with ``--out`` writes every fall as JSON.

    python scripts/fall_causes.py --checkpoint checkpoints/campaign/teacher/policy.pt --terrain balance_beams --level 6

``--tile FIELD=LO,HI`` changes a range of the tiles (a what-if, e.g. ``--tile height_variation=0,0`` for flat
tops), which tells a feature of the tiles that topples the policy from one it copes with. ``--seen-pit-depth D``
changes only what the policy sees: its maps show every pit D deep while the physics keeps the tile's pits, which
tells a fall the maps cause from one the terrain causes (``--tile pit_depth=0.3,0.34 --seen-pit-depth 0.68``).
``--maps-floor F`` evaluates with another ``env.obs.heightmap_floor`` than the checkpoint trained on, and
``--maps-pit-value V`` with every map value below that floor reading V (``env.obs.heightmap_pit_value``).
``--gt-map`` feeds a depth student's estimator the ground-truth H^b instead of its reconstruction (as `sparsewalk
eval --gt-map`), so that with ``--seen-pit-depth`` the student too can be shown other pits than the tiles have.
``--teacher-actor T`` drives with the ``hmap_gt`` teacher T's actor on the student's reconstruction (as `sparsewalk
eval --teacher-actor`).

A diagnostic for choosing the next recipe change (docs/terrain.md), not a metric: the eval's own figures come from
`sparsewalk eval`.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from collections import Counter

import torch


def fall_table(checkpoint: str, terrain: str, level: int, robots: int, tiles: int, seed: int,
               vx: float = 0.8, tile_changes: dict | None = None, seen_pit_depth: float | None = None,
               maps_floor: float | None = None, maps_pit_value: float | None = None,
               gt_map: bool = False, teacher_actor: str | None = None) -> tuple[list[dict], int]:
    from sparsewalk.env.env import LocomotionEnv
    from sparsewalk.eval.crossing import SUCCESS_DISTANCE, crossing_config
    from sparsewalk.eval.policy_io import deterministic_actor, graft_actor, load_policy

    policy, cfg, _ = load_policy(checkpoint)
    ecfg = crossing_config(cfg, terrain, level, robots, tiles, vx)
    if tile_changes:  # a what-if on other tiles than Appendix B's (the eval's own figures never do this)
        ecfg = dataclasses.replace(ecfg, env=dataclasses.replace(
            ecfg.env, terrain_cfg=dataclasses.replace(ecfg.env.terrain_cfg, **tile_changes)))
    if maps_floor is not None or maps_pit_value is not None:
        obs = ecfg.env.obs
        obs = dataclasses.replace(obs, heightmap_floor=obs.heightmap_floor if maps_floor is None else maps_floor,
                                  heightmap_pit_value=maps_pit_value)
        ecfg = dataclasses.replace(ecfg, env=dataclasses.replace(ecfg.env, obs=obs))
    env = LocomotionEnv(ecfg, seed=seed)
    if seen_pit_depth is not None:  # the maps' grids only: the MuJoCo models keep the tiles' pits
        sampler = env.sampler
        for p, grid in enumerate(sampler.grids):
            grid[grid <= float(sampler.floor[p]) + 1e-4] = -seen_pit_depth
        sampler.floor.fill_(-seen_pit_depth)
        if sampler.use_numba:
            sampler._floor_np = sampler.floor.numpy().astype("float32")
    seen: dict = {}
    inner = env._terminated

    def spy(s):  # the state that ended an episode is read here, before the env resets it
        seen["causes"] = env.termination_causes(s)
        seen["pose"] = torch.cat([s.base_pos, s.rpy[:, :2], s.foot_pos[..., 1] - s.base_pos[:, None, 1],
                                  s.foot_pos[..., 2], s.foot_pos[..., 0]], -1)
        return inner(s)

    env._terminated = spy
    if teacher_actor:
        act = graft_actor(policy, cfg, teacher_actor)
        act.bind(env)
    else:
        act = deterministic_actor(policy, gt_map=gt_map)
    obs = env.reset()
    start = env.pool.sparse_start[env.tile]
    live = torch.ones(env.num_envs, dtype=torch.bool)
    falls, heights = [], []  # base heights of the robots still walking, 0.5 m past the start to 0.5 m before 6 m
    with torch.no_grad():
        for step in range(env.max_episode_steps):
            res = env.step(act(obs))
            ended = res.terminated | res.truncated
            act.done(ended)
            for i in (live & res.terminated).nonzero().squeeze(-1).tolist():
                p = seen["pose"][i].tolist()
                falls.append({"robot": i, "tile": int(env.tile[i]), "step": step + 1,
                              "progress_m": round(p[0] - float(start[i]), 3),
                              "causes": [c for c, on in seen["causes"].items() if bool(on[i])],
                              "y": round(p[1], 3), "z": round(p[2], 3), "roll": round(p[3], 3),
                              "pitch": round(p[4], 3), "feet_dy": [round(v, 3) for v in p[5:9]],
                              "feet_z": [round(v, 3) for v in p[9:13]],
                              "feet_progress_m": [round(v - float(start[i]), 3) for v in p[13:17]]})
            along = env.state.base_pos[:, 0] - start
            walking = live & ~ended & (along > 0.5) & (along < SUCCESS_DISTANCE - 0.5)
            heights.append(env.state.base_pos[walking, 2].clone())
            crossed = live & ~ended & (env.state.base_pos[:, 0] >= start + SUCCESS_DISTANCE)
            live &= ~(ended | crossed)
            obs = res.obs
            if not live.any():
                break
    env.close()
    z = torch.cat(heights)
    if z.numel():
        q = z.quantile(torch.tensor([0.1, 0.5, 0.9])).tolist()
        print(f"base height of the robots on the track [m]: median {q[1]:.3f}  p10 {q[0]:.3f}  p90 {q[2]:.3f}")
    return falls, robots


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--terrain", default="balance_beams")
    p.add_argument("--level", type=int, default=6)
    p.add_argument("--robots", type=int, default=20)
    p.add_argument("--tiles", type=int, default=2)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--out", default=None, help="write every fall as JSON here")
    p.add_argument("--tile", action="append", default=[], metavar="FIELD=LO,HI",
                   help="what-if: set a TerrainConfig range, e.g. height_variation=0,0 (repeatable)")
    p.add_argument("--seen-pit-depth", type=float, default=None, metavar="D",
                   help="what-if: the policy's maps show every pit D m deep; the physics keeps the tiles' pits")
    p.add_argument("--maps-floor", type=float, default=None, metavar="F",
                   help="what-if: evaluate with env.obs.heightmap_floor F instead of the checkpoint's")
    p.add_argument("--maps-pit-value", type=float, default=None, metavar="V",
                   help="what-if: with --maps-floor, every map value below the floor reads V (env.obs.heightmap_pit_value)")
    p.add_argument("--gt-map", action="store_true",
                   help="what-if for a depth student: its estimator reads the ground-truth H^b (as `sparsewalk eval "
                        "--gt-map`), which --seen-pit-depth then changes")
    p.add_argument("--teacher-actor", default=None, metavar="T",
                   help="what-if for a depth student: the hmap_gt teacher T's actor acts on its reconstruction (as "
                        "`sparsewalk eval --teacher-actor`)")
    a = p.parse_args()
    changes = {}
    for item in a.tile:
        field, _, value = item.partition("=")
        changes[field] = tuple(float(v) for v in value.split(","))
    falls, n = fall_table(a.checkpoint, a.terrain, a.level, a.robots, a.tiles, a.seed, tile_changes=changes,
                          seen_pit_depth=a.seen_pit_depth, maps_floor=a.maps_floor,
                          maps_pit_value=a.maps_pit_value, gt_map=a.gt_map, teacher_actor=a.teacher_actor)
    print(f"{a.terrain} level {a.level}: {len(falls)} of {n} robots fell")
    causes = Counter("+".join(f["causes"]) or "?" for f in falls)
    for c, k in causes.most_common():
        print(f"  {c:30s} {k}")
    if falls:
        prog = sorted(f["progress_m"] for f in falls)
        print(f"  progress at the fall [m]: min {prog[0]:.2f}  median {prog[len(prog) // 2]:.2f}  max {prog[-1]:.2f}")
        per_tile = sorted(Counter(f["tile"] for f in falls).items())
        print("  falls per tile: " + ", ".join(f"tile {t}: {k}" for t, k in per_tile))
        print("  robot step progress  y      z     roll   pitch  feet_dy (FL FR RL RR)      feet_z      feet progress")
        for f in falls[:30]:
            print(f"  {f['robot']:5d} {f['step']:4d} {f['progress_m']:6.2f} {f['y']:6.3f} {f['z']:5.2f} "
                  f"{f['roll']:6.2f} {f['pitch']:6.2f}  {f['feet_dy']}  {f['feet_z']}  {f['feet_progress_m']}")
    if a.out:
        with open(a.out, "w") as fh:
            json.dump(falls, fh, indent=1)


if __name__ == "__main__":
    main()
