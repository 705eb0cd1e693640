"""How much of a reconstruction's MAE the pit depth alone explains (issue 24, milestone A's MAE <= 6 cm at level 5).

Appendix B draws each tile's pit depth from [0.3, 0.7] m, one depth for the whole tile, and its pits are mostly too
narrow for a camera 0.3 m up to see their floor. A map that is exact in every cell except that each pit reads the
middle of that range (the L1-best guess for a depth it cannot see) has an MAE of share_of_pit_cells x E|d - 0.5|,
about 0.1 m x the pit share. This script measures that "depth-blind" MAE on Appendix B's tiles, per type and level,
from the ground-truth H^b along each track (no policy; the eval's pit-cell rule, ``eval.crossing.pit_cells``):

    python scripts/depth_blind_mae.py --levels 5 9 --tiles 8

With ``--sweep S.json [...]`` it also reads a depth student's sweep reports (``sparsewalk eval --terrain all``) and
splits their per-tile MAE by the tile's pit depth, each relative to its cell's mean: a map that sees the depth has
no trend, a blind one grows with |d - 0.5|, one that guesses shallow grows with d. Where the reports carry the
signed error per tile (``bias_pit_cm``, since session 37), it fits that error against the depth: a blind map's
pit error grows 1 cm per cm of depth, a blurred one's by the share of the drop it smears, footholds going the other
way.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
from collections import defaultdict

import torch


def depth_blind_mae(terrain: str, level: int, tiles: int = 8, seed: int = 11, step_m: float = 0.1,
                    base_z: float = 0.28) -> dict:
    """Pit share and depth-blind MAE [cm] of H^b along ``tiles`` of Appendix B's ``terrain`` at ``level``."""
    from sparsewalk.config.presets import get_preset
    from sparsewalk.env.env import LocomotionEnv
    from sparsewalk.eval.crossing import crossing_config, pit_cells

    cfg = get_preset("hmap_gt")
    ecfg = crossing_config(cfg, terrain, level, tiles, tiles, 0.8)
    obs = dataclasses.replace(ecfg.env.obs, heightmap_floor=-1.5, heightmap_pit_value=None)  # every pit at its depth
    env = LocomotionEnv(dataclasses.replace(ecfg, env=dataclasses.replace(ecfg.env, obs=obs)), seed=seed)
    lo, hi = ecfg.env.terrain_cfg.pit_depth
    guess = 0.5 * (lo + hi)
    idx = torch.arange(tiles)
    start, end = env.pool.sparse_start[idx], env.pool.sparse_end[idx]
    share, err, cells = 0.0, 0.0, 0
    for dx in torch.arange(-0.5, float((end - start).max()) + 1e-6, step_m):
        x = torch.minimum(start + dx, end)
        pos = torch.stack([x, torch.zeros(tiles), torch.full((tiles,), base_z)], -1)
        hb = env.sampler.body_map(idx, pos, torch.zeros(tiles))  # h - z_base
        pit = pit_cells(hb)
        depth = -(hb + base_z)  # below the nominal tops (z = 0)
        share += float(pit.float().sum())
        err += float(((depth - guess).abs() * pit).sum())
        cells += hb.numel()
    env.close()
    # over Appendix B's uniform draw E|d - mid| = (hi - lo) / 4, whatever depths these tiles drew
    return {"terrain": terrain, "level": level, "tiles": tiles, "pit_share": share / cells,
            "depth_blind_mae_cm": 100.0 * err / cells, "expected_cm": 100.0 * share / cells * (hi - lo) / 4,
            "guess_m": guess}


def mae_by_depth(sweeps: list[str]) -> dict[str, dict[str, float]]:
    """Per type: the per-tile MAE minus its cell's mean [cm], averaged over tiles with pits < 0.4, 0.4-0.6, > 0.6 m."""
    out: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for path in sweeps:
        for r in json.load(open(path))["results"]:
            tiles = [v for v in r.get("per_tile", {}).values() if "mae_cm" in v]
            if len(tiles) < 2:
                continue
            mean = sum(v["mae_cm"] for v in tiles) / len(tiles)
            for v in tiles:
                band = "< 0.4" if v["pit_depth"] < 0.4 else ("> 0.6" if v["pit_depth"] > 0.6 else "0.4-0.6")
                out[r["terrain"]][band].append(v["mae_cm"] - mean)
    return {t: {b: sum(x) / len(x) for b, x in bands.items()} | {"n": sum(len(x) for x in bands.values())}
            for t, bands in out.items()}


def bias_vs_depth(sweeps: list[str]) -> dict[str, dict[str, float]]:
    """Per type: the least-squares slope over tiles of the signed map error on pit cells and on foothold cells
    against the tile's pit depth (cm per cm of depth, from reports whose tiles carry ``bias_pit_cm``), with the pit
    error at 0.5 m. A map blind to the depth but sharp has a pit slope of 1 and a foothold slope of 0 (it reads
    one depth for every tile); one that sees the depth has 0 and 0; a blurred one errs in proportion to the drop,
    on both, in opposite signs (pits high, footholds low)."""
    pts: dict[str, list[tuple[float, float, float]]] = defaultdict(list)
    for path in sweeps:
        for r in json.load(open(path))["results"]:
            for v in r.get("per_tile", {}).values():
                if "bias_pit_cm" in v and "bias_foothold_cm" in v:
                    pts[r["terrain"]].append((100.0 * v["pit_depth"], v["bias_pit_cm"], v["bias_foothold_cm"]))
    out = {}
    for t, p in pts.items():
        d = torch.tensor([x[0] for x in p], dtype=torch.float64)
        if len(p) < 3 or float(d.std()) < 1.0:
            continue
        a = torch.stack([d - 50.0, torch.ones_like(d)], 1)
        fit = lambda y: torch.linalg.lstsq(a, torch.tensor(y, dtype=torch.float64)[:, None]).solution[:, 0]  # noqa: E731
        pit, foot = fit([x[1] for x in p]), fit([x[2] for x in p])
        out[t] = {"tiles": len(p), "pit_slope": float(pit[0]), "pit_bias_at_50cm": float(pit[1]),
                  "foothold_slope": float(foot[0]), "foothold_bias_at_50cm": float(foot[1])}
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--levels", type=int, nargs="+", default=[5, 9])
    p.add_argument("--tiles", type=int, default=8)
    p.add_argument("--seed", type=int, default=11)
    p.add_argument("--sweep", nargs="*", default=[], help="sweep reports of a depth student, to split by pit depth")
    p.add_argument("--out", help="write the figures as JSON here")
    a = p.parse_args(argv)
    from sparsewalk.config import SWEEP_TYPES

    rows = [depth_blind_mae(t, lv, a.tiles, a.seed) for t in SWEEP_TYPES for lv in a.levels]
    print("| terrain | level | pit share | depth-blind MAE on these tiles [cm] | expected over the depth range [cm] |")
    print("| --- | --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r['terrain']} | {r['level']} | {r['pit_share']:.2f} | {r['depth_blind_mae_cm']:.2f} | "
              f"{r['expected_cm']:.2f} |")
    for lv in a.levels:
        at = [r for r in rows if r["level"] == lv]
        tiles_cm, expected_cm = (sum(r[k] for r in at) / len(at) for k in ("depth_blind_mae_cm", "expected_cm"))
        print(f"mean over the five types at level {lv}: {tiles_cm:.2f} cm on these tiles, "
              f"{expected_cm:.2f} cm expected")
    split = mae_by_depth(a.sweep) if a.sweep else {}
    if split:
        print("\n| terrain | tiles | pits < 0.4 m | 0.4-0.6 m | > 0.6 m |  (per-tile MAE minus its cell's mean [cm])")
        print("| --- | --- | --- | --- | --- |")
        for t, v in split.items():
            cols = " | ".join(f"{v[b]:+.2f}" if b in v else "—" for b in ("< 0.4", "0.4-0.6", "> 0.6"))
            print(f"| {t} | {v['n']} | {cols} |")
    slopes = bias_vs_depth(a.sweep) if a.sweep else {}
    if slopes:
        print("\n| terrain | tiles | pit error per cm of depth | pit error at 0.5 m [cm] | foothold error per cm | "
              "foothold error at 0.5 m [cm] |\n| --- | --- | --- | --- | --- | --- |")
        for t, v in slopes.items():
            print(f"| {t} | {v['tiles']} | {v['pit_slope']:+.3f} | {v['pit_bias_at_50cm']:+.2f} | "
                  f"{v['foothold_slope']:+.3f} | {v['foothold_bias_at_50cm']:+.2f} |")
    if a.out:
        with open(a.out, "w") as f:
            json.dump({"depth_blind": rows, "mae_by_depth": split, "bias_vs_depth": slopes, "sweeps": a.sweep}, f,
                      indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
