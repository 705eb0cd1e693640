"""The paper's crossing metrics (Sec. III-C) on one tile type and level.

Every robot runs one episode on a tile of the given type and level (robots are spread over ``tiles``
randomly generated tiles) with a fixed forward command and no domain randomisation (depth frames keep the
nominal sensor model):
- success: the base gets :data:`SUCCESS_DISTANCE` (6 m, the paper's "crossing 6m") into the sparse part before
  a fall, on every type (a sparse part is at least 6 m long; the gaps tile at level 9 is 7.5 m);
- traversal: progress into the sparse part before the fall (or the timeout) / 6 m, clipped to [0, 1];
- MEV: touchdowns (a foot's contact switching on) inside an edge mask / all touchdowns, counted until the
  robot succeeds or falls;
- MAE (policies with a reconstructor): mean |H^refined - H^b| in cm over the steps of robots still crossing,
  overall and per tile; next to it, the signed error (bias) on foothold cells and on pit cells
  (:func:`map_bias_sums`), overall and per tile, which tells a map that is blurred toward the middle from one that
  is shifted, and, against each tile's pit depth, one that reads every pit at one depth from a blurred one. When
  the maps show pits another way than the terrain (``env.obs.heightmap_floor`` / ``heightmap_pit_value``: a
  student trained on the campaign teacher's view), ``mae_exact_cm`` is the same error against the exact H^b, every
  pit at its depth, as the paper's Table 2 measures it.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import torch
from tqdm import tqdm

from sparsewalk.algo.paper_ppo import targets_from_critic
from sparsewalk.config import Config, TerrainConfig
from sparsewalk.env import LocomotionEnv
from sparsewalk.eval.matrix import report_paths
from sparsewalk.sensors.heightmap import HEIGHT_CLIP, HeightSampler


SUCCESS_DISTANCE = 6.0
"""Success is crossing this far into the sparse part [m] (paper, Sec. III-C: "for crossing 6m")."""

PIT_DROP_M = 0.15
"""A ground-truth cell more than this below the highest cell of its map is a pit cell (Appendix B's stones vary
by 5 cm in height and its pits are 0.3-0.7 m deep)."""


def pit_cells(hb: torch.Tensor) -> torch.Tensor:
    """The pit cells of (..., rows, cols) maps ``hb``: more than :data:`PIT_DROP_M` below their map's highest cell."""
    return hb < hb.amax((-2, -1), keepdim=True) - PIT_DROP_M


def map_bias_sums(recon: torch.Tensor, hb: torch.Tensor) -> dict[str, torch.Tensor]:
    """Per-robot sums of the signed error ``recon - hb`` and cell counts over foothold cells and pit cells.

    recon, hb: (N, rows, cols) maps [m]. Returns {"foothold_sum", "foothold_n", "pit_sum", "pit_n"}, each (N,)."""
    err = recon - hb
    pit = pit_cells(hb)
    foot = ~pit
    return {"foothold_sum": (err * foot).sum((1, 2)), "foothold_n": foot.sum((1, 2)),
            "pit_sum": (err * pit).sum((1, 2)), "pit_n": pit.sum((1, 2))}


def crossing_config(cfg: Config, terrain: str, level: int, robots: int, tiles: int, vx: float,
                    episode_s: float | None = None) -> Config:
    """The eval config: ``robots`` robots on ``tiles`` random tiles of ``terrain`` at ``level``. The tiles are
    always the paper's (Appendix B, the default ``TerrainConfig``), whatever terrain the checkpoint trained
    on, so a policy trained on an easier training-only terrain is measured on the real one."""
    e = cfg.env
    # the paper's falls only: a training-only foot-in-pit termination is off
    term = dataclasses.replace(e.termination, foot_in_pit=0.0,
                               **({} if episode_s is None else {"episode_s": episode_s}))
    return dataclasses.replace(cfg, env=dataclasses.replace(
        e, num_envs=robots, terrain=terrain, level=level, termination=term, terrain_cfg=TerrainConfig(),
        obs=dataclasses.replace(e.obs, heightmap_shift=0.0),  # the exact maps: the shift is a training augmentation
        soft_terrain_iterations=0,  # the real tiles
        randomization=dataclasses.replace(e.randomization, enabled=False),
        # the camera's nominal sensor model, not a per-episode noise intensity
        depth=dataclasses.replace(e.depth, noise_scale=(1.0, 1.0)),
        commands=dataclasses.replace(e.commands, lin_vel_x=(vx, vx), min_forward=0.0, resample_s=1e9),
        # every robot starts on the start platform, whatever share of on-track starts it trained with
        curriculum=dataclasses.replace(e.curriculum, variants=tiles, level_curriculum=False, spawn_on_track=0.0,
                                       spawn_y_jitter=0.0),
    ))


def evaluate_crossing(act, cfg: Config, terrain: str, level: int, *, robots: int = 500, tiles: int = 10,
                      vx: float = 0.8, seed: int = 1, progress: bool = True, episode_s: float | None = None) -> dict:
    """``episode_s`` shortens the episode (smoke tests); None keeps the training episode length."""
    ecfg = crossing_config(cfg, terrain, level, robots, tiles, vx, episode_s)
    env = LocomotionEnv(ecfg, seed=seed)
    out = _cross(act, env, f"eval {terrain} L{level}", progress)
    env.close()
    return _row(out, torch.ones(env.num_envs, dtype=torch.bool), terrain, level, vx, seed, ecfg)


def evaluate_sweep(act, cfg: Config, cells: list[tuple[str, int]], *, robots: int = 100, tiles: int = 4,
                   vx: float = 0.8, seed: int = 1, progress: bool = True, episode_s: float | None = None) -> list[dict]:
    """:func:`evaluate_crossing` of every (type, level) in ``cells`` at once: one env of ``robots`` x len(cells)
    robots, so the policy and the physics run batched over the cells (a sweep of the depth student at 10 robots
    a cell is otherwise bound by per-step overheads). Each cell plays the same tiles as its one-cell eval with
    this ``seed``; its robots are split evenly over them (the one-cell eval draws each robot's tile at random),
    and the random streams of the starts differ, so the figures agree within sampling noise, not exactly."""
    ecfg = crossing_config(cfg, "mixed", -1, robots * len(cells), tiles, vx, episode_s)
    env = LocomotionEnv(ecfg, seed=seed, cells=cells)
    out = _cross(act, env, f"eval sweep of {len(cells)} cells", progress)
    env.close()
    return [_row(out, env.cell_of_env == c, t, lv, vx, seed, ecfg) for c, (t, lv) in enumerate(env.cells)]


@torch.no_grad()
def _cross(act, env: LocomotionEnv, desc: str, progress: bool) -> dict:
    """One episode per robot of ``env`` with ``act``: its per-robot outcomes (success, progress, touchdowns,
    edge violations, reconstruction error sums)."""
    if hasattr(act, "reset"):
        act.reset()
    if hasattr(act, "bind"):  # an actor that reads the robots' state (GraftActor: the feet's place)
        act.bind(env)
    obs = env.reset()
    pool, n = env.pool, env.num_envs
    start = pool.sparse_start[env.tile]
    end = torch.minimum(start + SUCCESS_DISTANCE, pool.sparse_end[env.tile])
    tile_of_robot = env.tile.clone()
    live = torch.ones(n, dtype=torch.bool)  # still in the first episode, neither crossed nor fallen
    success = torch.zeros(n, dtype=torch.bool)
    fell = torch.zeros(n, dtype=torch.bool)
    best = torch.zeros(n)
    last_contact = torch.ones(n, 4, dtype=torch.bool)
    touchdowns = torch.zeros(n)
    violations = torch.zeros(n)
    mae_sum, mae_count = torch.zeros(n, dtype=torch.float64), torch.zeros(n, dtype=torch.float64)
    bias = {k: torch.zeros(n, dtype=torch.float64) for k in ("foothold_sum", "foothold_n", "pit_sum", "pit_n")}
    exact = _exact_view(env)
    exact_sum = None if exact is None else torch.zeros(n, dtype=torch.float64)
    for _ in tqdm(range(env.max_episode_steps), desc=desc, unit="step", disable=not progress, leave=False):
        a = act(obs)
        recon = getattr(act, "last_map", None)
        if recon is not None:  # reconstruction error of robots still crossing, at the state the obs shows
            hb = targets_from_critic(obs["critic"])["hb"]
            err = (recon - hb).abs().mean((1, 2))
            mae_sum += torch.where(live, err, torch.zeros(())).double()
            mae_count += live.double()
            for k, v in map_bias_sums(recon, hb).items():
                bias[k] += torch.where(live, v.double(), torch.zeros((), dtype=torch.float64))
            if exact is not None:  # the same error against the terrain's own heights, every pit at its depth
                st = env.state  # the state the obs shows (robots still live have not been reset)
                err = (recon - exact.body_map(env.tile, st.base_pos, st.rpy[:, 2])).abs().mean((1, 2))
                exact_sum += torch.where(live, err, torch.zeros(())).double()
        res = env.step(a)
        s = env.state
        ended = res.terminated | res.truncated
        if hasattr(act, "done"):
            act.done(ended)
        # The state reached by this step, before any reset: final_critic_obs keeps it for ended envs, but the
        # position is simplest read before resets, so ended envs use their last recorded progress.
        x = torch.where(ended, best + start, s.base_pos[:, 0])
        best = torch.where(live, torch.maximum(best, x - start), best)
        td = s.foot_contact & ~last_contact & live[:, None] & ~ended[:, None]
        touchdowns += td.sum(-1)
        violations += (td & (s.feet_edge > 0)).sum(-1)
        last_contact = s.foot_contact.clone()
        crossed = live & ~ended & (s.base_pos[:, 0] >= end)
        success |= crossed
        fell |= live & res.terminated & ~crossed
        live &= ~(ended | crossed)
        obs = res.obs
        if not live.any():
            break
    return {"pool": pool, "start": start, "end": end, "tile": tile_of_robot, "success": success, "fell": fell,
            "best": best, "touchdowns": touchdowns, "violations": violations, "mae_sum": mae_sum,
            "mae_count": mae_count, "bias": bias, "episode_s": env.max_episode_steps * env.dt,
            "mae_exact_sum": exact_sum}


def _exact_view(env: LocomotionEnv) -> HeightSampler | None:
    """A sampler of the exact H^b (every pit at its depth, clipped only at -1.5 m) when the env's maps show pits
    another way (``env.obs.heightmap_floor`` / ``heightmap_pit_value``), else None: a student trained on such maps
    is scored against them (MAE) and, as the paper's Table 2 is, against the terrain itself (``mae_exact_cm``)."""
    s = getattr(env, "sampler", None)
    if s is None or (s.pit_value is None and s.clip[0] <= HEIGHT_CLIP[0]):
        return None
    return HeightSampler(s.grids, s.floor, s.res, s.width)


def _row(out: dict, m: torch.Tensor, terrain: str, level: int, vx: float, seed: int, ecfg: Config) -> dict:
    """The report row of the robots ``m`` of :func:`_cross`'s outcomes ``out``."""
    pool = out["pool"]
    start, success, tile_of_robot = out["start"][m], out["success"][m], out["tile"][m]
    mae_sum, mae_count = out["mae_sum"][m], out["mae_count"][m]
    bias = {k: v[m].sum() for k, v in out["bias"].items()}
    n = int(m.sum())
    length = out["end"][m] - start
    traversal = torch.where(success, torch.ones(n), (out["best"][m] / length).clamp(0, 1))
    per_tile = {}
    for t in tile_of_robot.unique().tolist():
        k = tile_of_robot == t
        v = pool.index[int(t)].variant  # the tile's number within its cell, as in a one-cell pool
        per_tile[v] = {"robots": int(k.sum()), "success_rate": float(success[k].float().mean()),
                       "pit_depth": float(pool.layouts[int(t)].pit_depth)}
        if mae_count[k].sum() > 0:
            per_tile[v]["mae_cm"] = 100.0 * float(mae_sum[k].sum() / mae_count[k].sum())
        for c in ("foothold", "pit"):  # the signed error per tile: against its pit depth, what depth the map reads
            cells = out["bias"][f"{c}_n"][m][k].sum()
            if cells > 0:
                per_tile[v][f"bias_{c}_cm"] = 100.0 * float(out["bias"][f"{c}_sum"][m][k].sum() / cells)
    total_td = float(out["touchdowns"][m].sum())
    return {
        "terrain": terrain, "level": level, "robots": n, "tiles": len(per_tile), "vx": vx, "seed": seed,
        "heading_gain": ecfg.env.commands.heading_gain, "tiles_from": "Appendix B (default TerrainConfig)",
        "success_rate": float(success.float().mean()),
        "traversal_rate": float(traversal.mean()), "traversal_std": float(traversal.std()) if n > 1 else 0.0,
        "mev": float(out["violations"][m].sum()) / total_td if total_td else 0.0,
        "fall_rate": float(out["fell"][m].float().mean()), "touchdowns": int(total_td), "episode_s": out["episode_s"],
        "success_distance_m": float(length.mean()),
        "sparse_length_m": float((pool.sparse_end[tile_of_robot] - start).mean()), "per_tile": per_tile,
        **({"mae_cm": 100.0 * float(mae_sum.sum() / mae_count.sum())} if mae_count.sum() > 0 else {}),
        **({"mae_exact_cm": 100.0 * float(out["mae_exact_sum"][m].sum() / mae_count.sum())}
           if out["mae_exact_sum"] is not None and mae_count.sum() > 0 else {}),
        **({f"bias_{c}_cm": 100.0 * float(bias[f"{c}_sum"] / bias[f"{c}_n"])
            for c in ("foothold", "pit") if bias[f"{c}_n"] > 0}),
    }


def crossing_markdown(rows: list[dict], checkpoint: str) -> str:
    lines = [f"# Crossing eval: `{checkpoint}`", "",
             f"Success: crossing {SUCCESS_DISTANCE:g} m of the sparse part without a fall. Traversal: progress "
             f"before a fall / {SUCCESS_DISTANCE:g} m. MEV: touchdowns in an edge mask / all touchdowns. Tiles: Appendix B's (the "
             "default TerrainConfig), whatever the checkpoint trained on. Every robot starts on the start platform "
             "with a constant forward command; with a heading gain K > 0 (as trained) its yaw-rate command is "
             "clip(-K yaw) within the trained yaw-rate range, steering it back along the track.", "",
             "| terrain | level | robots | tiles | vx cmd | heading gain | success | traversal | MEV | MAE [cm] |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        mae = f"{r['mae_cm']:.2f}" if "mae_cm" in r else "—"
        if "mae_exact_cm" in r:
            mae += f" (exact terrain {r['mae_exact_cm']:.2f})"
        lines.append(f"| {r['terrain']} | {r['level']} | {r['robots']} | {r['tiles']} | {r['vx']:.2f} | "
                     f"{r.get('heading_gain', 0.0):g} | "
                     f"{r['success_rate']:.3f} | {r['traversal_rate']:.3f} ± {r['traversal_std']:.3f} | "
                     f"{r['mev']:.3f} | {mae} |")
    biased = [r for r in rows if "bias_foothold_cm" in r]
    if biased:
        lines += ["", "**Reconstruction bias** (mean signed error H^refined - H^b of robots still crossing; pit cells: "
                  f"more than {PIT_DROP_M:g} m below the highest cell of their map): " + "; ".join(
                      f"{r['terrain']} L{r['level']}: footholds {r['bias_foothold_cm']:+.2f} cm"
                      + (f", pits {r['bias_pit_cm']:+.2f} cm" if "bias_pit_cm" in r else "") for r in biased) + "."]
    if any(r.get("map_input") == "ground_truth" for r in rows):
        lines += ["", "**Diagnostic run (`--gt-map`):** the estimator was fed the ground-truth H^b instead of the "
                  "reconstruction, so these rates are not the deployable policy's; the MAE is still that of its "
                  "reconstruction."]
    grafts = sorted({r["teacher_actor"] for r in rows if "teacher_actor" in r})
    if grafts:
        lines += ["", f"**Diagnostic run (`--teacher-actor {grafts[0]}`):** that teacher's actor acted on this "
                  "checkpoint's reconstruction (H^b as reconstructed, H^f read off it around the feet), in place of "
                  "the checkpoint's own estimator and actor; the MAE is that of its reconstruction."]
    return "\n".join(lines) + "\n"


def write_crossing(rows: list[dict], out_prefix: Path, checkpoint: str) -> tuple[Path, Path]:
    out_prefix.parent.mkdir(parents=True, exist_ok=True)
    jp, mp = report_paths(out_prefix)
    jp.write_text(json.dumps({"checkpoint": checkpoint, "results": rows}, indent=2) + "\n")
    mp.write_text(crossing_markdown(rows, checkpoint))
    return jp, mp
