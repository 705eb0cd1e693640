"""Supervised pre-training of the depth student's terrain reconstructor (T-RCr) on recorded teacher rollouts.

Online, T-RCr learns from one or a few gradient steps per rollout (4 per 24,576 env steps in the campaign's
distillation), so after 1.7 M env steps its H^rough still misses the ground-truth H^b by ~17 cm RMS. Here the
physics runs once: :func:`record_teacher_rollouts` lets an ``hmap_gt`` teacher walk every (type, level) cell with
the student's depth camera on and keeps what T-RCr needs (the depth frame pairs, each kept once, the o_t history
and the ground-truth H^b), and :func:`pretrain_reconstructor` then trains T-RCr for many cheap epochs on it, with
truncated BPTT along each env's recorded time line, as the online replay does (issue 26's "supervised
pre-training" lever). The proprioception encoder that feeds T-RCr its z^prop stays frozen, so the rest of the
student is unchanged and its online training continues from the result (``--train.init-from``).

Budgets: report the env steps recorded beside the env steps trained online.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import torch
from tqdm import tqdm

from sparsewalk.config import SWEEP_TYPES, Config, ConfigError
from sparsewalk.models.paper import HIDDEN
from sparsewalk.sensors.heightmap import BODY_SHAPE


@dataclass
class Recording:
    """(T, N) time lines of N envs: ``history`` (T, N, D) fp16 raw o^H1, ``hb`` (T, N, 33, 17) fp16 ground-truth
    body heightmap, ``dones`` (T, N) bool (the episode ended at step t: the recurrent states restart at t + 1),
    ``frame`` (T, N) long index into ``frames`` (F, 2, H, W) fp16 of the depth pair the student saw at step t,
    and ``cell`` (N,) the index of each env's (type, level) in ``cells``."""

    history: torch.Tensor
    hb: torch.Tensor
    dones: torch.Tensor
    frame: torch.Tensor
    frames: torch.Tensor
    cell: torch.Tensor
    cells: list[tuple[str, int]]

    @property
    def steps(self) -> int:
        return self.dones.numel()

    def state_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    @classmethod
    def from_state_dict(cls, st: dict) -> "Recording":
        missing = [f.name for f in dataclasses.fields(cls) if f.name not in st]
        if missing:
            raise ConfigError(f"not a T-RCr recording: it lacks {missing} (write one with `sparsewalk pretrain "
                              "--recording PATH`)")
        return cls(**{f.name: st[f.name] for f in dataclasses.fields(cls)})


def record_config(cfg: Config, envs: int, tiles: int) -> Config:
    """The student's env for a recording: every (type, level) cell at once (``envs`` a multiple of their
    number), ``tiles`` tiles each, no level curriculum; randomisation, camera noise and commands as trained."""
    e = cfg.env
    if not e.depth.enabled:
        raise ConfigError(f"preset {cfg.preset!r} has no depth camera: a T-RCr recording needs the depth "
                          "student's config (for example preset proposed_campaign)")
    cur = dataclasses.replace(e.curriculum, variants=tiles, level_curriculum=False)
    return dataclasses.replace(cfg, env=dataclasses.replace(e, num_envs=envs, terrain="mixed", level=-1,
                                                            soft_terrain_iterations=0, curriculum=cur))


@torch.no_grad()
def record_teacher_rollouts(teacher_path: str, cfg: Config, *, envs: int = 500, steps: int = 400, tiles: int = 4,
                            levels: tuple[int, ...] = tuple(range(10)), seed: int = 7, noise: float = 0.0,
                            progress: bool = True) -> Recording:
    """``steps`` control steps of ``envs`` robots driven by the ``hmap_gt`` teacher at ``teacher_path`` (its
    action mean plus Gaussian noise of std ``noise``), in the env of the student config ``cfg``, split evenly
    over every type x ``levels`` cell. ``seed`` draws the tiles: keep it away from
    the eval's (1) so that the sweep stays on unseen tiles."""
    from sparsewalk.algo.paper_ppo import targets_from_critic, teacher_input
    from sparsewalk.env.env import LocomotionEnv
    from sparsewalk.train.trainer import load_teacher

    cells = [(t, lv) for t in SWEEP_TYPES for lv in levels]
    if envs % len(cells):
        raise ConfigError(f"--envs {envs}: allowed a multiple of the {len(cells)} (type, level) cells")
    rcfg = record_config(cfg, envs, tiles)
    env = LocomotionEnv(rcfg, seed=seed, cells=cells)
    teacher = load_teacher(dataclasses.replace(rcfg, train=dataclasses.replace(rcfg.train, teacher=teacher_path)),
                           env)
    gen = torch.Generator().manual_seed(seed)
    obs = env.reset()
    n = env.num_envs
    history = torch.zeros(steps, n, env.policy_obs_dim, dtype=torch.float16)
    hb = torch.zeros(steps, n, *BODY_SHAPE, dtype=torch.float16)
    dones = torch.zeros(steps, n, dtype=torch.bool)
    frame = torch.zeros(steps, n, dtype=torch.long)
    frames: list[torch.Tensor] = []
    count = 0
    seen = torch.full((n,), -1, dtype=torch.long)
    current = torch.zeros(n, dtype=torch.long)
    for t in tqdm(range(steps), desc="record T-RCr data", unit="step", disable=not progress, leave=False):
        hist, crit = obs["policy"], obs["critic"]
        changed = env.depth.version != seen
        if changed.any():
            ids = changed.nonzero().squeeze(-1)
            frames.append(obs["depth"][ids].half())
            current[ids] = count + torch.arange(len(ids))
            count += len(ids)
            seen = env.depth.version.clone()
        history[t], hb[t], frame[t] = hist.half(), targets_from_critic(crit)["hb"].half(), current
        a = teacher.action_mean(teacher_input(hist, crit))
        if noise > 0:
            a = a + noise * torch.randn(a.shape, generator=gen)
        res = env.step(a)
        dones[t] = res.terminated | res.truncated
        obs = res.obs
    env.close()
    return Recording(history, hb, dones, frame, torch.cat(frames), env.cell_of_env.clone(), env.cells)


def _replay(policy, rec: Recording, envs: torch.Tensor, t0: int, t1: int, h_prop: torch.Tensor,
            h: torch.Tensor):
    """T-RCr over steps [t0, t1) of ``envs`` from the states (h_prop, h): (rough, refined) (T', B, 33, 17) and
    the states after t1 - 1 (z^prop without gradient: the proprioception encoder is not trained here). The same
    maths as :meth:`TerrainReconstructor.forward` step by step, with the depth CNN and the decoders
    (:meth:`TerrainReconstructor.decode`) batched over all T' x B samples outside the recurrent loop."""
    trcr = policy.trcr
    idx = rec.frame[t0:t1, envs]
    uniq, inv = torch.unique(idx, return_inverse=True)
    feats = trcr.cnn(rec.frames[uniq].float())[inv]  # (T', B, F)
    z_all = []
    for i, t in enumerate(range(t0, t1)):
        keep = (~rec.dones[t, envs]).float()[:, None]
        with torch.no_grad():
            z_prop, h_prop = policy.estimator.encode_prop(policy.prop_norm(rec.history[t, envs].float()), h_prop)
        z, h = trcr.encode(feats[i], z_prop, h)
        z_all.append(z)
        h_prop, h = h_prop * keep, h * keep
    Tn, B = idx.shape
    rough, refined = trcr.decode(torch.cat(z_all))
    return rough.view(Tn, B, *BODY_SHAPE), refined.view(Tn, B, *BODY_SHAPE), h_prop, h


def pretrain_reconstructor(policy, rec: Recording, *, epochs: int = 10, batch_envs: int = 32, chunk: int = 24,
                           lr: float = 1e-3, val_share: float = 0.1, seed: int = 0, max_grad_norm: float = 1.0,
                           progress: bool = True, on_epoch=None) -> list[dict]:
    """Train ``policy.trcr`` (a :class:`~sparsewalk.models.paper.PaperPolicy` with a reconstructor) on ``rec`` for
    ``epochs`` passes: minibatches of ``batch_envs`` env time lines, one Adam step per ``chunk`` steps (the
    recurrent states carried on, detached), on MSE(H^rough, H^b) + L1(H^refined, H^b). A share ``val_share``
    of the envs of every cell is held out. Returns one row per epoch: train losses, and the held-out MAE of
    H^refined [m], overall and per (type, level). ``on_epoch(rows)`` is called after every epoch (to save)."""
    from sparsewalk.algo.paper_ppo import map_losses

    if policy.trcr is None:
        raise ConfigError("the policy has no terrain reconstructor (model.map_source must be 'reconstruction')")
    for name, v, ok in (("epochs", epochs, epochs >= 1), ("batch_envs", batch_envs, batch_envs >= 1),
                        ("chunk", chunk, chunk >= 1), ("val_share", val_share, 0.0 <= val_share < 1.0)):
        if not ok:
            raise ConfigError(f"invalid value {name}={v}: allowed epochs, batch_envs, chunk >= 1, 0 <= val_share < 1")
    gen = torch.Generator().manual_seed(seed)
    T, N = rec.dones.shape
    val = torch.zeros(N, dtype=torch.bool)
    for c in rec.cell.unique():  # the first envs of every cell
        ids = (rec.cell == c).nonzero().squeeze(-1)
        val[ids[: min(int(math.ceil(val_share * len(ids))), len(ids) - 1) if val_share > 0 else 0]] = True
    train_ids, val_ids = (~val).nonzero().squeeze(-1), val.nonzero().squeeze(-1)
    trcr = policy.trcr
    opt = torch.optim.Adam(trcr.parameters(), lr=lr)
    rows = []
    for epoch in range(1, epochs + 1):
        t_start = time.perf_counter()
        trcr.train()
        perm = train_ids[torch.randperm(len(train_ids), generator=gen)]
        groups = [perm[i:i + batch_envs] for i in range(0, len(perm), batch_envs)]
        sums: dict[str, float] = {}
        k = 0
        bar = tqdm(total=len(groups) * math.ceil(T / chunk), desc=f"pretrain T-RCr epoch {epoch}/{epochs}",
                   unit="step", disable=not progress, leave=False)
        for envs in groups:
            h_prop, h = torch.zeros(len(envs), HIDDEN), torch.zeros(len(envs), HIDDEN)
            for t0 in range(0, T, chunk):
                t1 = min(T, t0 + chunk)
                rough, refined, h_prop, h = _replay(policy, rec, envs, t0, t1, h_prop, h)
                L = map_losses(rough, refined, rec.hb[t0:t1, envs].float(), trcr.use_refine)
                loss = sum(L.values())
                opt.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(trcr.parameters(), max_grad_norm)
                opt.step()
                h, h_prop = h.detach(), h_prop.detach()
                for name, v in L.items():
                    sums[name] = sums.get(name, 0.0) + float(v.detach())
                k += 1
                bar.update()
        bar.close()
        row = {"epoch": epoch, **{f"train_{n}": v / k for n, v in sums.items()},
               "seconds": time.perf_counter() - t_start}
        row |= evaluate_reconstructor(policy, rec, val_ids, chunk) if len(val_ids) else {}
        rows.append(row)
        if progress:
            print(f"epoch {epoch}/{epochs}: train rough MSE {row['train_rough_mse']:.4f}"
                  + (f", held-out MAE {100 * row['val_mae']:.2f} cm" if "val_mae" in row else "")
                  + f" ({row['seconds']:.0f} s)", flush=True)
        if on_epoch is not None:
            trcr.eval()
            on_epoch(rows)
    trcr.eval()
    return rows


@torch.no_grad()
def evaluate_reconstructor(policy, rec: Recording, envs: torch.Tensor, chunk: int = 24) -> dict:
    """The MAE of H^refined against H^b [m] over all steps of ``envs``: ``val_mae`` overall and ``val_mae_cells``
    {"type Lk": mae} per recorded cell."""
    policy.trcr.eval()
    T = rec.dones.shape[0]
    err = torch.zeros(len(envs), dtype=torch.float64)
    h_prop, h = torch.zeros(len(envs), HIDDEN), torch.zeros(len(envs), HIDDEN)
    for t0 in range(0, T, chunk):
        t1 = min(T, t0 + chunk)
        _, refined, h_prop, h = _replay(policy, rec, envs, t0, t1, h_prop, h)
        err += (refined - rec.hb[t0:t1, envs].float()).abs().mean((2, 3)).sum(0).double()
    err /= T
    cells = {}
    for c in rec.cell[envs].unique().tolist():
        t, lv = rec.cells[c]
        cells[f"{t} L{lv}"] = float(err[rec.cell[envs] == c].mean())
    return {"val_mae": float(err.mean()), "val_mae_cells": cells}


def run_pretrain(*, teacher: str, student: str = "", preset: str = "proposed_campaign", out: str,
                 recording: str = "", levels: tuple[int, ...] = tuple(range(10)), envs: int = 500,
                 steps: int = 400, tiles: int = 4, noise: float = 0.0, seed: int = 7, epochs: int = 10, batch_envs: int = 32, chunk: int = 24, lr: float = 1e-3,
                 progress: bool = True) -> dict:
    """``sparsewalk pretrain``: the student (the slim policy ``student``, or a new one of ``preset`` started from
    the teacher as a distillation run starts), its T-RCr trained on a recording (``recording`` when that file
    exists, else recorded now and written there if a path is given), written to ``out`` as a slim policy that
    ``--train.init-from`` takes, after every epoch. Also writes ``out`` with suffix .json: the settings and one
    row per epoch."""
    from pathlib import Path

    from sparsewalk.config import get_preset
    from sparsewalk.eval.policy_io import load_policy
    from sparsewalk.models.paper import PaperPolicy
    from sparsewalk.train import checkpoint as ckpt
    from sparsewalk.train.trainer import copy_from_teacher

    if Path(out).suffix != ".pt":
        raise ConfigError(f"invalid value --out={out!r}: allowed a path ending in .pt")
    if student:
        policy, cfg, payload = load_policy(student)
        payload = {k: v for k, v in payload.items() if k not in ("format", "config_obj")}
    else:
        cfg = get_preset(preset)
        policy, payload = None, None
    if cfg.model.kind != "paper" or cfg.model.map_source != "reconstruction":
        raise ConfigError(f"preset {cfg.preset!r} has no terrain reconstructor: allowed the depth student's presets "
                          "(model.kind 'paper' with model.map_source 'reconstruction', e.g. proposed_campaign)")
    if policy is None:
        policy = PaperPolicy.from_config(cfg)
        copy_from_teacher(policy, load_policy(teacher)[0])
        payload = {"config": cfg.to_dict(), "iteration": 0, "env_steps": 0, "wall_time": 0.0}
    t0 = time.perf_counter()
    if recording and Path(recording).is_file():
        try:
            rec = Recording.from_state_dict(torch.load(recording, weights_only=False))
        except (OSError, RuntimeError, EOFError) as e:
            raise ckpt.CheckpointError(f"cannot read the recording {recording}: {e} (delete it to record anew)") from e
        print(f"recording {recording}: {rec.steps:,} env steps, {len(rec.frames):,} depth frame pairs", flush=True)
    else:
        rec = record_teacher_rollouts(teacher, cfg, envs=envs, steps=steps, tiles=tiles, levels=levels, seed=seed,
                                      noise=noise, progress=progress)
        print(f"recorded {rec.steps:,} env steps ({envs} envs x {steps} steps, {len(rec.cells)} cells), "
              f"{len(rec.frames):,} depth frame pairs in {time.perf_counter() - t0:.0f} s", flush=True)
        if recording:
            ckpt.atomic_write_bytes(Path(recording), lambda f: torch.save(rec.state_dict(), f))
    record_s = time.perf_counter() - t0
    info = {"teacher": teacher, "student": student or f"new {preset}", "recorded_env_steps": rec.steps,
            "record_s": record_s, "recording": recording, "levels": sorted({lv for _, lv in rec.cells}),
            "envs": int(rec.dones.shape[1]), "steps": int(rec.dones.shape[0]), "tiles": tiles, "noise": noise,
            "seed": seed, "epochs": epochs, "batch_envs": batch_envs, "chunk": chunk, "lr": lr, "rows": []}

    def save(rows: list[dict]) -> None:  # after every epoch: an interrupted run keeps its last whole epoch
        info["rows"] = rows
        meta = {k: v for k, v in info.items() if k != "rows"} | {"epochs_done": len(rows)}
        ckpt.save(Path(out), {**payload, "policy": policy.state_dict(), "pretrain": meta})
        ckpt.save_json(Path(out).with_suffix(".json"), info)

    pretrain_reconstructor(policy, rec, epochs=epochs, batch_envs=batch_envs, chunk=chunk, lr=lr, seed=seed,
                           progress=progress, on_epoch=save)
    return info
