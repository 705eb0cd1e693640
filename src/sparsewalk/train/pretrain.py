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
import pickle
import time
from dataclasses import dataclass

import torch
from tqdm import tqdm

from sparsewalk.config import SWEEP_TYPES, Config, ConfigError
from sparsewalk.models.paper import HIDDEN
from sparsewalk.sensors.heightmap import BODY_SHAPE


STAGES = ("reconstructor", "student")
"""What ``sparsewalk pretrain --stage`` trains: T-RCr alone, or every block of the student but the critic."""


@dataclass
class Recording:
    """(T, N) time lines of N envs: ``history`` (T, N, D) fp16 raw o^H1, ``hb`` (T, N, 33, 17) fp16 ground-truth
    body heightmap, ``dones`` (T, N) bool (the episode ended at step t: the recurrent states restart at t + 1),
    ``frame`` (T, N) long index into ``frames`` (F, 2, H, W) fp16 of the depth pair the student saw at step t,
    and ``cell`` (N,) the index of each env's (type, level) in ``cells``. For the whole student (``--stage
    student``) also, fp16: ``critic`` (T, N, C) the clean critic input (the estimator's targets), ``teacher_mu``
    (T, N, 12) the teacher's action means, ``next_obs`` (T, N, 45) o_t+1 and ``foot`` (T, N, F) the H^f target
    (recordings written before session 20 lack them: None)."""

    history: torch.Tensor
    hb: torch.Tensor
    dones: torch.Tensor
    frame: torch.Tensor
    frames: torch.Tensor
    cell: torch.Tensor
    cells: list[tuple[str, int]]
    critic: torch.Tensor | None = None
    teacher_mu: torch.Tensor | None = None
    next_obs: torch.Tensor | None = None
    foot: torch.Tensor | None = None

    STUDENT_FIELDS = ("critic", "teacher_mu", "next_obs", "foot")

    @property
    def steps(self) -> int:
        return self.dones.numel()

    def state_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    @classmethod
    def from_state_dict(cls, st: dict) -> "Recording":
        missing = [f.name for f in dataclasses.fields(cls) if f.name not in st and f.name not in cls.STUDENT_FIELDS]
        if missing:
            raise ConfigError(f"not a T-RCr recording: it lacks {missing} (write one with `sparsewalk pretrain "
                              "--recording PATH`)")
        return cls(**{f.name: st.get(f.name) for f in dataclasses.fields(cls)})

    @classmethod
    def concat(cls, recs: list["Recording"]) -> "Recording":
        """The env time lines of several recordings of equal length side by side (DAgger's aggregated data set);
        the student's targets are kept only where every recording has them."""
        T = recs[0].dones.shape[0]
        if any(r.dones.shape[0] != T for r in recs):
            raise ConfigError(f"recordings of {[r.dones.shape[0] for r in recs]} steps: allowed recordings of equal "
                              "length (--steps)")
        cells = list(dict.fromkeys(c for r in recs for c in map(tuple, r.cells)))
        offsets = torch.tensor([0] + [len(r.frames) for r in recs]).cumsum(0)
        out = {"frames": torch.cat([r.frames for r in recs]), "cells": cells,
               "frame": torch.cat([r.frame + offsets[i] for i, r in enumerate(recs)], 1),
               "cell": torch.cat([torch.tensor([cells.index(tuple(r.cells[c])) for c in r.cell.tolist()],
                                               dtype=torch.long) for r in recs])}
        for n in ("history", "hb", "dones") + cls.STUDENT_FIELDS:
            parts = [getattr(r, n) for r in recs]
            out[n] = torch.cat(parts, 1) if all(p is not None for p in parts) else None
        return cls(**out)

    @torch.no_grad()
    def relabel(self, teacher, chunk: int = 8192) -> None:
        """``teacher_mu`` recomputed with ``teacher`` (a policy over the ground-truth maps) from the recorded
        inputs (the o^H1 history and the critic input, fp16): a recording labelled by another teacher then
        trains the student toward this one."""
        from sparsewalk.algo.actor_critic import in_features
        from sparsewalk.algo.paper_ppo import HB_SLICE, teacher_input

        if not self.has_student_targets:
            raise ConfigError("this recording has no teacher actions to relabel (written before session 20): "
                              "allowed a recording written since, with --stage student")
        T, N = self.dones.shape
        h, c = self.history.reshape(T * N, -1), self.critic.reshape(T * N, -1)
        want, got = in_features(teacher.actor), h.shape[-1] + c.shape[-1] - HB_SLICE.start
        if want != got:
            raise ConfigError(f"the relabelling teacher takes {want} inputs, but this recording gives {got} (o_t "
                              f"history {h.shape[-1]} + maps {got - h.shape[-1]}): allowed a teacher of the "
                              "recording's history length and heightmap grids")
        mu = torch.empty(T * N, self.teacher_mu.shape[-1], dtype=torch.float16)
        for i in range(0, T * N, chunk):
            mu[i:i + chunk] = teacher.action_mean(teacher_input(h[i:i + chunk].float(), c[i:i + chunk].float())).half()
        self.teacher_mu = mu.view(T, N, -1)

    @property
    def has_student_targets(self) -> bool:
        return all(getattr(self, n) is not None for n in self.STUDENT_FIELDS)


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
                            levels: tuple[int, ...] = tuple(range(10)), types: tuple[str, ...] = SWEEP_TYPES,
                            seed: int = 7, noise: float = 0.0,
                            driver=None, driver_share: float = 0.0, driver_teacher_actor: str = "",
                            label_pair=None, label_pair_floor: float | None = None,
                            progress: bool = True) -> Recording:
    """``steps`` control steps of ``envs`` robots driven by the ``hmap_gt`` teacher at ``teacher_path`` (its
    action mean plus Gaussian noise of std ``noise``), in the env of the student config ``cfg``, split evenly
    over every ``types`` x ``levels`` cell. ``seed`` draws the tiles: keep it away from
    the eval's (1) so that the sweep stays on unseen tiles. With a ``driver`` (a depth student, as
    :func:`~sparsewalk.eval.policy_io.load_policy` returns it), each env at each step takes the driver's action
    instead with probability ``driver_share`` (DAgger: the states the student reaches, labelled with the
    teacher's actions, which are recorded either way). ``driver_teacher_actor`` (an ``hmap_gt`` checkpoint) makes
    the driver the teacher-actor diagnostic: that checkpoint's actor on the driver's reconstruction
    (:class:`~sparsewalk.eval.policy_io.GraftActor`), so that its T-RCr learns the states that policy reaches.
    ``label_pair`` (a depth student) makes the labelling teacher that pair: the ``teacher_path`` teacher's actor on
    ``label_pair``'s reconstruction, whose actions are a function of what a depth student observes (the depth frames
    and proprioception; the feet's place is the legs' kinematics), not of the exact maps. The pair's actions are
    recorded as ``teacher_mu`` and taken wherever the driver does not drive; ``label_pair_floor`` is the pair's floor
    (:class:`~sparsewalk.eval.policy_io.GraftActor`)."""
    from sparsewalk.algo.paper_ppo import targets_from_critic, teacher_input
    from sparsewalk.env.env import LocomotionEnv
    from sparsewalk.train.trainer import foot_target, load_teacher

    cells = [(t, lv) for t in types for lv in levels]
    if envs % len(cells):
        raise ConfigError(f"--envs {envs}: allowed a multiple of the {len(cells)} (type, level) cells")
    rcfg = record_config(cfg, envs, tiles)
    env = LocomotionEnv(rcfg, seed=seed, cells=cells)
    teacher = load_teacher(dataclasses.replace(rcfg, train=dataclasses.replace(rcfg.train, teacher=teacher_path)),
                           env)
    gen = torch.Generator().manual_seed(seed)
    obs = env.reset()
    n = env.num_envs
    if not 0.0 <= driver_share <= 1.0:
        raise ConfigError(f"invalid value driver_share={driver_share}: allowed 0 <= driver_share <= 1")
    from sparsewalk.eval.policy_io import deterministic_actor, graft_actor

    label = None
    if label_pair is not None:
        label = graft_actor(label_pair, cfg, teacher, label_pair_floor)  # the teacher loaded above, on the pair's map
        label.bind(env)
    drive = None
    if driver is not None and driver_share > 0:
        if driver_teacher_actor:
            drive = graft_actor(driver, cfg, driver_teacher_actor)
            drive.bind(env)
        else:
            drive = deterministic_actor(driver)
    history = torch.zeros(steps, n, env.policy_obs_dim, dtype=torch.float16)
    hb = torch.zeros(steps, n, *BODY_SHAPE, dtype=torch.float16)
    dones = torch.zeros(steps, n, dtype=torch.bool)
    frame = torch.zeros(steps, n, dtype=torch.long)
    critic = torch.zeros(steps, n, env.critic_obs_dim, dtype=torch.float16)
    teacher_mu = torch.zeros(steps, n, 12, dtype=torch.float16)
    next_obs = torch.zeros(steps, n, 45, dtype=torch.float16)
    foot: torch.Tensor | None = None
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
        critic[t] = crit.half()
        f = foot_target(cfg.model.foot_target, env, crit)
        if foot is None:
            foot = torch.zeros(steps, n, f.shape[-1], dtype=torch.float16)
        foot[t] = f.half()
        mu = label(obs) if label is not None else teacher.action_mean(teacher_input(hist, crit))
        teacher_mu[t] = mu.half()
        a = mu + noise * torch.randn(mu.shape, generator=gen) if noise > 0 else mu
        if drive is not None:
            by_driver = torch.rand(n, generator=gen) < driver_share
            a = torch.where(by_driver[:, None], drive(obs), a)
        res = env.step(a)
        dones[t] = res.terminated | res.truncated
        for actor in (drive, label):
            if actor is not None:
                actor.done(dones[t])
        next_obs[t] = torch.where(dones[t][:, None], res.final_critic_obs[:, :45], res.obs["critic"][:, :45]).half()
        obs = res.obs
    env.close()
    return Recording(history, hb, dones, frame, torch.cat(frames), env.cell_of_env.clone(), env.cells, critic,
                     teacher_mu, next_obs, foot)


def replay_sequence(policy, rec: Recording, envs: torch.Tensor, t0: int, t1: int, state: dict[str, torch.Tensor]):
    """T-RCr over steps [t0, t1) of ``envs`` from ``state`` ({"prop", "trcr"}): the output of
    :meth:`PaperPolicy.reconstruct_sequence` ('rough', 'refined', 'z', 'state'; z^prop without gradient, the
    proprioception encoder is not trained here), each recorded depth pair through the CNN once."""
    idx = rec.frame[t0:t1, envs]
    uniq, inv = torch.unique(idx, return_inverse=True)
    feats = policy.trcr.cnn(rec.frames[uniq].float())[inv]  # (T', B, F)
    return policy.reconstruct_sequence(rec.history[t0:t1, envs].float(), state, rec.dones[t0:t1, envs], feats)


def _replay(policy, rec: Recording, envs: torch.Tensor, t0: int, t1: int, h_prop: torch.Tensor,
            h: torch.Tensor):
    """:func:`replay_sequence` as (rough, refined) (T', B, 33, 17) and the states (h_prop, h) after t1 - 1."""
    out = replay_sequence(policy, rec, envs, t0, t1, {"prop": h_prop, "trcr": h})
    return out["rough"], out["refined"], out["state"]["prop"], out["state"]["trcr"]


def _held_out(rec: Recording, val_share: float) -> tuple[torch.Tensor, torch.Tensor]:
    """(train env ids, held-out env ids): the first ``val_share`` of the envs of every recorded cell held out."""
    if not 0.0 <= val_share < 1.0:
        raise ConfigError(f"invalid value val_share={val_share}: allowed 0 <= val_share < 1")
    val = torch.zeros(rec.dones.shape[1], dtype=torch.bool)
    for c in rec.cell.unique():
        ids = (rec.cell == c).nonzero().squeeze(-1)
        val[ids[: min(int(math.ceil(val_share * len(ids))), len(ids) - 1) if val_share > 0 else 0]] = True
    return (~val).nonzero().squeeze(-1), val.nonzero().squeeze(-1)


def _fit(rec: Recording, params: list, chunk_losses, initial_state, evaluate, *, what: str, epochs: int,
         batch_envs: int, chunk: int, lr: float, lr_decay: float, val_share: float, seed: int, max_grad_norm: float,
         progress: bool, on_epoch) -> list[dict]:
    """The loop both stages share: ``epochs`` passes over the train envs of ``rec`` in minibatches of ``batch_envs``
    env time lines, one Adam step on ``params`` per ``chunk`` steps (truncated BPTT: the recurrent states carried
    on, detached). The learning rate rises linearly over the first ``warmup`` steps (a fresh Adam's first steps
    move every weight by about the rate, which wrecks a trained policy), then falls along a cosine to
    ``lr_decay * lr`` by the last step.
    ``chunk_losses(envs, t0, t1, state, gen)`` -> (losses incl. 'loss', new state); ``initial_state(B)``;
    ``evaluate(val_ids)`` -> the held-out row entries (:func:`_evaluator`: {} when nothing is held out)."""
    for name, v in (("epochs", epochs), ("batch_envs", batch_envs), ("chunk", chunk)):
        if v < 1:
            raise ConfigError(f"invalid value {name}={v}: allowed an integer >= 1")
    if lr <= 0 or not 0.0 < lr_decay <= 1.0:
        raise ConfigError(f"invalid value lr={lr}, lr_decay={lr_decay}: allowed lr > 0 and 0 < lr_decay <= 1")
    gen = torch.Generator().manual_seed(seed)
    T = rec.dones.shape[0]
    train_ids, val_ids = _held_out(rec, val_share)
    opt = torch.optim.Adam(params, lr=lr)
    per_epoch = math.ceil(len(train_ids) / batch_envs) * math.ceil(T / chunk)
    total, k_all = epochs * per_epoch, 0
    warmup = min(50, total // 10)
    rows = []
    for epoch in range(1, epochs + 1):
        t_start = time.perf_counter()
        perm = train_ids[torch.randperm(len(train_ids), generator=gen)]
        sums: dict[str, float] = {}
        k = 0
        bar = tqdm(total=per_epoch, desc=f"pretrain {what} epoch {epoch}/{epochs}", unit="step",
                   disable=not progress, leave=False)
        for i in range(0, len(perm), batch_envs):
            envs = perm[i:i + batch_envs]
            state = initial_state(len(envs))
            for t0 in range(0, T, chunk):
                rate = lr * (lr_decay + (1 - lr_decay) * 0.5 * (1 + math.cos(math.pi * k_all / max(1, total - 1))))
                rate *= min(1.0, (k_all + 1) / (warmup + 1))
                for g in opt.param_groups:
                    g["lr"] = rate
                L, state = chunk_losses(envs, t0, min(T, t0 + chunk), state, gen)
                opt.zero_grad(set_to_none=True)
                L["loss"].backward()
                torch.nn.utils.clip_grad_norm_(params, max_grad_norm)
                opt.step()
                state = {n: v.detach() for n, v in state.items()}
                for n, v in L.items():
                    if n != "loss":
                        sums[n] = sums.get(n, 0.0) + float(v.detach())
                k += 1
                k_all += 1
                bar.update()
        bar.close()
        row = {"epoch": epoch, **{f"train_{n}": v / k for n, v in sums.items()}, "lr": rate,
               "seconds": time.perf_counter() - t_start}
        row |= evaluate(val_ids)
        rows.append(row)
        if progress:
            print(f"epoch {epoch}/{epochs}: train rough MSE {row['train_rough_mse']:.4f}"
                  + (f", action MSE {row['train_action_mse']:.4f}" if "train_action_mse" in row else "")
                  + (f", held-out MAE {100 * row['val_mae']:.2f} cm" if "val_mae" in row else "")
                  + (f", held-out action MSE {row['val_action_mse']:.4f}" if "val_action_mse" in row else "")
                  + f" ({row['seconds']:.0f} s)", flush=True)
        if on_epoch is not None:
            on_epoch(rows)
    return rows


def _evaluator(score, rec: Recording, val_rec: Recording | None, val_share: float):
    """(evaluate(val_ids), the val_share for :func:`_fit`) from ``score(recording, env ids)``: ``rec``'s held-out envs
    ({} when there are none), or, with ``val_rec``, every env of ``val_rec`` (and a share of 0: every env of ``rec``
    trains)."""
    if val_rec is None:
        return (lambda ids: score(rec, ids) if len(ids) else {}), val_share
    every = torch.arange(val_rec.dones.shape[1])
    return (lambda ids: score(val_rec, every)), 0.0


def pretrain_reconstructor(policy, rec: Recording, *, epochs: int = 10, batch_envs: int = 32, chunk: int = 24,
                           lr: float = 1e-3, lr_decay: float = 0.1, val_share: float = 0.1, seed: int = 0,
                           max_grad_norm: float = 1.0, progress: bool = True, on_epoch=None,
                           edge_weight: float = 0.0, val_rec: Recording | None = None) -> list[dict]:
    """Train ``policy.trcr`` (a :class:`~sparsewalk.models.paper.PaperPolicy` with a reconstructor) on ``rec`` for
    ``epochs`` passes (:func:`_fit`) on MSE(H^rough, H^b) + L1(H^refined, H^b) (edge cells weighted 1 +
    ``edge_weight``, :func:`~sparsewalk.algo.paper_ppo.map_losses`). A share ``val_share`` of the envs
    of every cell is held out; with ``val_rec`` (a recording on other tiles) every env of ``rec`` trains and all of
    ``val_rec``'s are held out. Returns one row per epoch: train losses, and the held-out MAE of H^refined [m],
    overall and per (type, level). ``on_epoch(rows)`` is called after every epoch (to save)."""
    from sparsewalk.algo.paper_ppo import map_losses

    if policy.trcr is None:
        raise ConfigError("the policy has no terrain reconstructor (model.map_source must be 'reconstruction')")
    trcr = policy.trcr

    def chunk_losses(envs, t0, t1, state, gen):
        rough, refined, hp, h = _replay(policy, rec, envs, t0, t1, state["prop"], state["trcr"])
        L = map_losses(rough, refined, rec.hb[t0:t1, envs].float(), trcr.use_refine, edge_weight)
        return L | {"loss": sum(L.values())}, {"prop": hp, "trcr": h}

    evaluate, val_share = _evaluator(lambda r, ids: evaluate_reconstructor(policy, r, ids, chunk), rec, val_rec,
                                     val_share)
    trcr.train()
    try:
        return _fit(rec, list(trcr.parameters()), chunk_losses, policy.initial_state, evaluate, what="T-RCr",
                    epochs=epochs, batch_envs=batch_envs, chunk=chunk, lr=lr, lr_decay=lr_decay, val_share=val_share,
                    seed=seed, max_grad_norm=max_grad_norm, progress=progress, on_epoch=on_epoch)
    finally:
        trcr.eval()


def read_recordings(paths: list[str]) -> Recording:
    """The recordings at ``paths`` side by side (:meth:`Recording.concat`)."""
    recs = [_read_recording(p) for p in paths]
    return recs[0] if len(recs) == 1 else Recording.concat(recs)


def recordings_held_out(paths: list[str], val_share: float) -> tuple[Recording, torch.Tensor, torch.Tensor]:
    """The recordings at ``paths`` side by side (:func:`read_recordings`), with (train env ids, held-out env ids) as
    :func:`_held_out` splits them; refuses a split that holds no env out."""
    rec = read_recordings(paths)
    train_envs, val_envs = _held_out(rec, val_share)
    if len(val_envs) == 0:
        raise ConfigError(f"no env held out at a held-out share of {val_share}: allowed recordings with 2 or more envs "
                          "in a recorded cell and a share above 0")
    return rec, train_envs, val_envs


def _per_cell(rec: Recording, envs: torch.Tensor, err: torch.Tensor) -> dict[str, float]:
    cells = {}
    for c in rec.cell[envs].unique().tolist():
        t, lv = rec.cells[c]
        cells[f"{t} L{lv}"] = float(err[rec.cell[envs] == c].mean())
    return cells


@torch.no_grad()
def refined_maps(policy, rec: Recording, envs: torch.Tensor, chunk: int = 24):
    """T-RCr (in eval mode) over all steps of ``envs`` from zero recurrent states, ``chunk`` steps at a time: yields
    (t0, t1, H^refined of steps [t0, t1), (t1 - t0, B, 33, 17))."""
    policy.trcr.eval()
    T = rec.dones.shape[0]
    h_prop, h = torch.zeros(len(envs), HIDDEN), torch.zeros(len(envs), HIDDEN)
    for t0 in range(0, T, chunk):
        t1 = min(T, t0 + chunk)
        _, refined, h_prop, h = _replay(policy, rec, envs, t0, t1, h_prop, h)
        yield t0, t1, refined


@torch.no_grad()
def evaluate_reconstructor(policy, rec: Recording, envs: torch.Tensor, chunk: int = 24) -> dict:
    """The MAE of H^refined against H^b [m] over all steps of ``envs``: ``val_mae`` overall and ``val_mae_cells``
    {"type Lk": mae} per recorded cell."""
    err = torch.zeros(len(envs), dtype=torch.float64)
    for t0, t1, refined in refined_maps(policy, rec, envs, chunk):
        err += (refined - rec.hb[t0:t1, envs].float()).abs().mean((2, 3)).sum(0).double()
    err /= rec.dones.shape[0]
    return {"val_mae": float(err.mean()), "val_mae_cells": _per_cell(rec, envs, err)}


def _chunk_storage(rec: Recording, envs: torch.Tensor, t0: int, t1: int, h0: dict, use_gt: torch.Tensor):
    """Steps [t0, t1) of ``envs`` as the online update's :class:`~sparsewalk.algo.paper_ppo.SequenceStorage`
    (what :meth:`PaperPPO.replay` and :meth:`PaperPPO.supervised_losses` read), starting from the states ``h0``;
    ``use_gt`` (B,) feeds those envs' estimators the ground-truth H^b, as AdaSmpl does."""
    from sparsewalk.algo.paper_ppo import SequenceStorage

    T, B = t1 - t0, len(envs)
    idx = rec.frame[t0:t1, envs]
    st = SequenceStorage(T, B, rec.history.shape[-1], rec.critic.shape[-1], None, rec.foot.shape[-1], 1)
    f = lambda x: x[t0:t1, envs].float()  # noqa: E731
    st.history, st.critic_obs, st.next_obs, st.foot_target, st.teacher_mu = (
        f(rec.history), f(rec.critic), f(rec.next_obs), f(rec.foot), f(rec.teacher_mu))
    st.next_valid = torch.ones(T, B)
    st.dones = rec.dones[t0:t1, envs].float()
    st.depth = rec.frames[idx]
    st.new_frame = torch.ones(T, B, dtype=torch.bool)
    st.new_frame[1:] = idx[1:] != idx[:-1]
    st.use_gt = use_gt[None].expand(T, B)
    st.h0 = h0
    return st


def pretrain_student(policy, rec: Recording, cfg: Config, *, epochs: int = 10, batch_envs: int = 32,
                     chunk: int = 24, lr: float = 1e-3, lr_decay: float = 0.1, gt_share: float = 0.3,
                     val_share: float = 0.1, seed: int = 0, max_grad_norm: float = 1.0, progress: bool = True,
                     on_epoch=None, val_rec: Recording | None = None,
                     freeze_reconstructor: bool = False) -> list[dict]:
    """Offline distillation of the whole student (``--stage student``): every block but the critic (T-RCr, the
    estimator, the actor) trains on the recording with the online distillation's losses
    (:meth:`PaperPPO.supervised_losses`: MSE to the teacher's recorded action means, T-RCr's and the estimator's
    losses, the latent's KL), replayed in ``chunk``-step pieces by the online update's own
    :meth:`PaperPPO.replay`. In each piece a share ``gt_share`` of the env time lines feeds the estimator the
    ground-truth H^b instead of the reconstruction (AdaSmpl's switch). The value loss needs returns, which a
    recording has not: the critic stays as it is. Rows as :func:`pretrain_reconstructor`'s plus the action MSE;
    ``val_rec`` as there. ``freeze_reconstructor`` keeps T-RCr's weights as they are: for labels that were
    computed on that T-RCr's own map (``--label-pair``), which a changed map would match less. Its z^prop input comes
    from the estimator's proprioception encoder, which still trains, so the map still moves a little."""
    from sparsewalk.algo.paper_ppo import PaperPPO

    if policy.trcr is None:
        raise ConfigError("the policy has no terrain reconstructor (model.map_source must be 'reconstruction')")
    if not rec.has_student_targets:
        raise ConfigError("this recording has no teacher actions or estimator targets (it was written before "
                          "--stage student existed): record anew (a new --recording path)")
    if not 0.0 <= gt_share <= 1.0:
        raise ConfigError(f"invalid value gt_share={gt_share}: allowed 0 <= gt_share <= 1")
    algo = PaperPPO(policy, cfg.ppo, cfg.model, distill=True)
    frozen = ("critic", "log_std") + (("trcr.",) if freeze_reconstructor else ())
    params = [p for n, p in policy.named_parameters() if not n.startswith(frozen)]
    kept = [p for p in policy.trcr.parameters() if p.requires_grad] if freeze_reconstructor else []

    def chunk_losses(envs, t0, t1, state, gen):
        use_gt = torch.rand(len(envs), generator=gen) < gt_share
        st = _chunk_storage(rec, envs, t0, t1, state, use_gt)
        out = algo.replay(st, torch.arange(len(envs)), gen)
        L = algo.supervised_losses(st, torch.arange(len(envs)), out)
        L["loss"] = L.pop("aux")
        return L, out["state"]

    evaluate, val_share = _evaluator(lambda r, ids: evaluate_student(policy, r, cfg, ids, chunk), rec, val_rec,
                                     val_share)
    policy.train()
    for p in kept:
        p.requires_grad_(False)
    try:
        return _fit(rec, params, chunk_losses, policy.initial_state, evaluate, what="student", epochs=epochs,
                    batch_envs=batch_envs, chunk=chunk, lr=lr, lr_decay=lr_decay, val_share=val_share, seed=seed,
                    max_grad_norm=max_grad_norm, progress=progress, on_epoch=on_epoch)
    finally:
        for p in kept:
            p.requires_grad_(True)
        policy.eval()


@torch.no_grad()
def evaluate_student(policy, rec: Recording, cfg: Config, envs: torch.Tensor, chunk: int = 24,
                     batch_envs: int = 64) -> dict:
    """The student as deployed (its own reconstruction, no ground truth) over all steps of ``envs``: the MAE of
    H^refined against H^b [m] and the MSE of its action means to the teacher's, overall (``val_mae``,
    ``val_action_mse``) and per cell (``..._cells``)."""
    from sparsewalk.algo.paper_ppo import PaperPPO

    policy.eval()
    algo = PaperPPO(policy, cfg.ppo, cfg.model, distill=True)
    T = rec.dones.shape[0]
    mae = torch.zeros(len(envs), dtype=torch.float64)
    act = torch.zeros(len(envs), dtype=torch.float64)
    gen = torch.Generator().manual_seed(0)
    for i in range(0, len(envs), batch_envs):
        ids = envs[i:i + batch_envs]
        state = policy.initial_state(len(ids))
        for t0 in range(0, T, chunk):
            t1 = min(T, t0 + chunk)
            st = _chunk_storage(rec, ids, t0, t1, state, torch.zeros(len(ids), dtype=torch.bool))
            out = algo.replay(st, torch.arange(len(ids)), gen)
            state = out["state"]
            mae[i:i + len(ids)] += (out["refined"] - rec.hb[t0:t1, ids].float()).abs().mean((2, 3)).sum(0).double()
            act[i:i + len(ids)] += (out["mean"] - st.teacher_mu).square().mean(-1).sum(0).double()
    mae, act = mae / T, act / T
    return {"val_mae": float(mae.mean()), "val_mae_cells": _per_cell(rec, envs, mae),
            "val_action_mse": float(act.mean()), "val_action_mse_cells": _per_cell(rec, envs, act)}


def fresh_reconstructor(policy, cfg: Config, depth_cnn: str, seed: int):
    """``policy`` (a PaperPolicy) with T-RCr started afresh (torch seed ``seed``) around the depth CNN ``depth_cnn``
    and every other block's weights kept; returns (policy, its config). For pre-training reconstructors side by side
    from the same start (``sparsewalk pretrain --new-reconstructor``)."""
    from sparsewalk.models.paper import DEPTH_CNNS, PaperPolicy

    if depth_cnn not in DEPTH_CNNS:
        raise ConfigError(f"unknown depth CNN {depth_cnn!r}: allowed {', '.join(DEPTH_CNNS)}")
    cfg = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, depth_cnn=depth_cnn))
    torch.manual_seed(seed)
    fresh = PaperPolicy.from_config(cfg)
    kept = {k: v for k, v in policy.state_dict().items() if not k.startswith("trcr.")}
    missing, unexpected = fresh.load_state_dict(kept, strict=False)
    assert not unexpected and all(k.startswith("trcr.") for k in missing), (missing, unexpected)
    return fresh, cfg


def _read_recording(path: str, mmap: bool = False) -> Recording:
    """The recording at ``path``; ``mmap``: its tensors map the file (read when touched, from the page cache),
    so that concatenating several holds one copy of them in memory, not two."""
    from pathlib import Path

    from sparsewalk.train import checkpoint as ckpt

    if not Path(path).is_file():
        raise ckpt.CheckpointError(f"no recording at {path}: allowed a file written by `sparsewalk pretrain "
                                   "--recording PATH`")
    try:
        return Recording.from_state_dict(torch.load(path, weights_only=False, mmap=mmap))
    except (OSError, RuntimeError, EOFError, pickle.UnpicklingError) as e:
        raise ckpt.CheckpointError(f"cannot read the recording {path}: {e} (delete it to record anew)") from e


def _depth_student(path: str, cfg: Config, flag: str):
    """The policy at ``path`` (``flag`` names the option in the error), refused unless it is a depth student with
    the camera of ``cfg``."""
    from sparsewalk.eval.policy_io import load_policy

    pol, pcfg, _ = load_policy(path)
    if getattr(pol, "trcr", None) is None or pcfg.env.depth != cfg.env.depth:
        raise ConfigError(f"{flag} {path} (preset {pcfg.preset!r}) is not a depth student with this student's camera "
                          f"(preset {cfg.preset!r}): allowed a student checkpoint of it")
    return pol


def run_pretrain(*, teacher: str, student: str = "", preset: str = "proposed_campaign", out: str,
                 recording: str = "", levels: tuple[int, ...] = tuple(range(10)),
                 types: tuple[str, ...] = SWEEP_TYPES, envs: int = 500,
                 steps: int = 400, tiles: int = 4, noise: float = 0.0, seed: int = 7, stage: str = "reconstructor",
                 epochs: int = 10, batch_envs: int = 32, chunk: int = 24, lr: float = 1e-3, lr_decay: float = 0.1,
                 gt_share: float = 0.3, driver: str = "", driver_share: float = 0.0, driver_teacher_actor: str = "",
                 label_pair: str = "", label_pair_floor: float | None = None, freeze_reconstructor: bool = False,
                 extra_recordings: tuple[str, ...] = (),
                 relabel: bool = False, threads: int = 0,
                 keep_epochs: bool = False, recon_edge_weight: float | None = None, new_reconstructor: str = "",
                 val_recording: str = "", progress: bool = True) -> dict:
    """``sparsewalk pretrain``: the student (the slim policy ``student``, or a new one of ``preset`` started from
    the teacher as a distillation run starts), trained on a recording (``recording`` when that file exists, else
    recorded now and written there if a path is given): its T-RCr alone (``stage`` 'reconstructor') or every block
    but the critic ('student'), written to ``out`` as a slim policy that ``--train.init-from`` takes, after every
    epoch. Also writes ``out`` with suffix .json: the settings and one row per epoch. ``epochs`` 0 records only
    (into ``recording``, which must be new) and trains nothing. ``keep_epochs`` also writes every epoch's policy
    beside ``out`` (suffix .epochN.pt), for weight averaging over a round. ``recon_edge_weight`` (None: the
    student's own ``model.recon_edge_weight``) weighs T-RCr's losses on the map's edge cells and is written into
    ``out``'s config. ``new_reconstructor`` (a depth CNN of :data:`~sparsewalk.models.paper.DEPTH_CNNS`) starts T-RCr
    afresh with that CNN (seeded by ``seed``) and keeps every other block of the student; written into ``out``'s
    config (``model.depth_cnn``). ``val_recording`` (an existing recording, on other tiles) holds out all of its envs
    and none of the training recordings'. ``driver_teacher_actor``: the driver is that ``hmap_gt`` checkpoint's actor on
    the driver's reconstruction (:func:`record_teacher_rollouts`). ``label_pair`` (a depth student checkpoint): the
    recording's labels are ``teacher``'s actor on that student's reconstruction (:func:`record_teacher_rollouts`); it
    labels a new recording only, read with the pair floor ``label_pair_floor``. ``freeze_reconstructor`` (``stage``
    'student'): T-RCr does not train.
    ``threads`` > 0 also sets the recording's physics threads
    (``sim.nthread``; 0: every core)."""
    from pathlib import Path

    from sparsewalk.config import get_preset
    from sparsewalk.eval.policy_io import load_policy
    from sparsewalk.models.paper import PaperPolicy
    from sparsewalk.train import checkpoint as ckpt
    from sparsewalk.train.trainer import copy_from_teacher

    if driver_share and not driver:
        raise ConfigError(f"--driver-share {driver_share} needs --driver (the student that drives that share)")
    if driver_teacher_actor and not driver:
        raise ConfigError(f"--driver-teacher-actor {driver_teacher_actor} needs --driver (the student whose "
                          "reconstruction that actor reads)")
    if label_pair and recording and Path(recording).is_file():
        raise ConfigError(f"--label-pair labels a new recording, and {recording} exists already: allowed a new "
                          "--recording path")
    if freeze_reconstructor and stage != "student":
        raise ConfigError(f"--freeze-reconstructor keeps T-RCr out of --stage student's training; --stage {stage} "
                          "trains nothing else: allowed it with --stage student")
    if label_pair_floor is not None and not label_pair:
        raise ConfigError(f"--label-pair-floor {label_pair_floor} is the label pair's: allowed it with --label-pair")
    if label_pair and relabel:
        raise ConfigError("--label-pair and --relabel both set the labels: allowed one of them")
    if stage not in STAGES:
        raise ConfigError(f"unknown stage {stage!r}: allowed {', '.join(STAGES)}")
    if relabel and stage != "student":
        raise ConfigError(f"--relabel recomputes the teacher's actions, which only --stage student trains on (got "
                          f"--stage {stage})")
    if Path(out).suffix != ".pt":
        raise ConfigError(f"invalid value --out={out!r}: allowed a path ending in .pt")
    if epochs < 0 or (epochs == 0 and not recording):
        raise ConfigError(f"invalid value epochs={epochs}: allowed >= 1, or 0 (record only) with a recording path")
    if epochs == 0 and Path(recording).is_file():
        raise ConfigError(f"epochs=0 records only, and {recording} exists already: allowed a new recording path")
    if val_recording and not Path(val_recording).is_file():
        raise ConfigError(f"--val-recording {val_recording} does not exist: allowed an existing recording (record one "
                          "on another --seed with --epochs 0)")
    if student:
        policy, cfg, payload = load_policy(student)
        payload = {k: v for k, v in payload.items() if k not in ("format", "config_obj")}
    else:
        cfg = get_preset(preset)
        policy, payload = None, None
    if cfg.model.kind != "paper" or cfg.model.map_source != "reconstruction":
        raise ConfigError(f"preset {cfg.preset!r} has no terrain reconstructor: allowed the depth student's presets "
                          "(model.kind 'paper' with model.map_source 'reconstruction', e.g. proposed_campaign)")
    if recon_edge_weight is not None:  # ModelConfig refuses a negative weight
        cfg = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, recon_edge_weight=recon_edge_weight))
        if payload is not None:
            payload["config"] = cfg.to_dict()
    if policy is None:
        policy = PaperPolicy.from_config(cfg)
        copy_from_teacher(policy, load_policy(teacher)[0])
        payload = {"config": cfg.to_dict(), "iteration": 0, "env_steps": 0, "wall_time": 0.0}
    if new_reconstructor:
        policy, cfg = fresh_reconstructor(policy, cfg, new_reconstructor, seed)
        payload["config"] = cfg.to_dict()
    t0 = time.perf_counter()
    if recording and Path(recording).is_file():
        rec, recorded = _read_recording(recording, mmap=bool(extra_recordings)), False
        print(f"recording {recording}: {rec.steps:,} env steps, {len(rec.frames):,} depth frame pairs", flush=True)
    else:
        recorded = True
        drv = _depth_student(driver, cfg, "--driver") if driver else None
        pair = _depth_student(label_pair, cfg, "--label-pair") if label_pair else None
        sim = dataclasses.replace(cfg.sim, nthread=threads) if threads else cfg.sim
        rec = record_teacher_rollouts(teacher, dataclasses.replace(cfg, sim=sim), envs=envs, steps=steps, tiles=tiles,
                                      levels=levels, types=types, seed=seed, noise=noise, driver=drv,
                                      driver_share=driver_share,
                                      driver_teacher_actor=driver_teacher_actor, label_pair=pair,
                                      label_pair_floor=label_pair_floor,
                                      progress=progress)
        print(f"recorded {rec.steps:,} env steps ({envs} envs x {steps} steps, {len(rec.cells)} cells), "
              f"{len(rec.frames):,} depth frame pairs in {time.perf_counter() - t0:.0f} s", flush=True)
        if recording:
            ckpt.atomic_write_bytes(Path(recording), lambda f: torch.save(rec.state_dict(), f))
    record_s = time.perf_counter() - t0
    if not epochs:  # record only: the recording is the product
        return {"teacher": teacher, "recorded_env_steps": rec.steps, "record_s": record_s, "recording": recording,
                "rows": []}
    if threads:  # again: after a recording, the training ran with a 2-thread OpenMP team beside the teacher run
        torch.set_num_threads(threads)
    if extra_recordings:
        # every part mapped from its file, the new one too once written: the concatenation is the only copy in memory
        recs = [_read_recording(recording, mmap=True) if recording and recorded else rec]
        del rec
        for path in extra_recordings:
            recs.append(_read_recording(path, mmap=True))
            print(f"recording {path}: {recs[-1].steps:,} env steps, {len(recs[-1].frames):,} depth frame pairs",
                  flush=True)
        rec = Recording.concat(recs)
        del recs
    if relabel:  # the recordings' teacher actions from ``teacher``, whichever teacher recorded them
        t_relabel = time.perf_counter()
        from sparsewalk.train.trainer import teacher_on_maps

        labeller, tcfg, _ = load_policy(teacher)  # fed the recorded maps, which are in the student's view
        rec.relabel(teacher_on_maps(labeller, tcfg, cfg, rec.history.shape[-1], teacher))
        print(f"relabelled {rec.steps:,} env steps with {teacher} in {time.perf_counter() - t_relabel:.0f} s",
              flush=True)
    info = {"teacher": teacher, "student": student or f"new {preset}", "recorded_env_steps": rec.steps,
            **({"extra_recordings": list(extra_recordings)} if extra_recordings else {}),
            **({"relabelled": True} if relabel else {}),
            "record_s": record_s, "recording": recording, "levels": sorted({lv for _, lv in rec.cells}),
            "types": list(dict.fromkeys(t for t, _ in rec.cells)),
            "envs": int(rec.dones.shape[1]), "steps": int(rec.dones.shape[0]), "tiles": tiles, "noise": noise,
            "seed": seed, **({"driver": driver, "driver_share": driver_share} if driver else {}),
            **({"driver_teacher_actor": driver_teacher_actor} if driver_teacher_actor else {}),
            **({"label_pair": label_pair} if label_pair else {}),
            **({"label_pair_floor": label_pair_floor} if label_pair_floor is not None else {}),
            "stage": stage, "epochs": epochs,
            "batch_envs": batch_envs, "chunk": chunk, "lr": lr,
            "lr_decay": lr_decay, **({"gt_share": gt_share} if stage == "student" else {}),
            **({"freeze_reconstructor": True} if freeze_reconstructor else {}),
            "recon_edge_weight": cfg.model.recon_edge_weight,
            **({"new_reconstructor": new_reconstructor} if new_reconstructor else {}),
            **({"val_recording": val_recording} if val_recording else {}), "rows": []}

    def save(rows: list[dict]) -> None:  # after every epoch: an interrupted run keeps its last whole epoch
        info["rows"] = rows
        meta = {k: v for k, v in info.items() if k != "rows"} | {"epochs_done": len(rows)}
        state = {**payload, "policy": policy.state_dict(), "pretrain": meta}
        ckpt.save(Path(out), state)
        if keep_epochs:
            ckpt.save(Path(out).with_suffix(f".epoch{len(rows)}.pt"), state)
        ckpt.save_json(Path(out).with_suffix(".json"), info)

    val_rec = _read_recording(val_recording) if val_recording else None
    common = dict(epochs=epochs, batch_envs=batch_envs, chunk=chunk, lr=lr, lr_decay=lr_decay, seed=seed,
                  progress=progress, on_epoch=save, val_rec=val_rec)
    if stage == "student":
        pretrain_student(policy, rec, cfg, gt_share=gt_share, freeze_reconstructor=freeze_reconstructor, **common)
    else:
        pretrain_reconstructor(policy, rec, edge_weight=cfg.model.recon_edge_weight, **common)
    return info
