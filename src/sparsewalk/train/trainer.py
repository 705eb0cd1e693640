"""Single-process PPO training over the batched env, with exact resume."""

from __future__ import annotations

import json
import math
import os
import signal
import sys
import threading
import time
from pathlib import Path

import torch
from tqdm import tqdm

from sparsewalk.algo.actor_critic import ActorCritic, MapEncodedMLP, actor_critic_for, in_features
from sparsewalk.algo.gae import compute_gae
from sparsewalk.algo.normalizer import per_input_count
from sparsewalk.algo.ppo import PPO
from sparsewalk.algo.storage import RolloutStorage
from sparsewalk.config import Config
from sparsewalk.env import LocomotionEnv
from sparsewalk.env.env import device_scope, on_device, to_device
from sparsewalk.train import checkpoint as ckpt
from sparsewalk.train import distributed as dist

CHECKPOINT = "checkpoint.pt"
"""Full checkpoint for ``--resume`` (policy, optimiser, normalisers, RNG and env states)."""
PREVIOUS = "checkpoint.prev.pt"
"""The full checkpoint before the last one: ``--resume`` falls back to it when checkpoint.pt is damaged."""
POLICY = "policy.pt"
"""Slim checkpoint (policy and normalisers only) for eval, play and export."""
CPU = torch.device("cpu")


def build_policy(cfg: Config, env: LocomotionEnv) -> ActorCritic:
    return actor_critic_for(cfg, env.policy_obs_dim, env.critic_obs_dim, env.num_actions)


def warm_start(policy: ActorCritic, source: dict[str, torch.Tensor]) -> list[str]:
    """Copy a checkpoint's policy tensors into ``policy``; where this policy has more inputs (a wider first
    layer or normaliser), the checkpoint's part is copied into the leading slice and the rest keeps zero
    weights and a zero sample count, so the normaliser learns the new inputs' statistics from the first
    batch. A plain MLP's layers seed the head of a heightmap-encoded one (``--ppo.map-encoder``), whose
    encoder starts fresh. Returns the names of the tensors copied."""
    own = policy.state_dict()
    copied = []
    with torch.no_grad():
        for name, dst in own.items():
            src = source.get(name)
            if src is None and (".head." in name) and isinstance(getattr(policy, name.split(".")[0], None),
                                                                MapEncodedMLP):
                # a plain MLP's layers seed a map-encoded one's head: its first layer's leading inputs are the
                # same (the o_t history, or [o_t, s_t]); the encoding's inputs start at zero weight
                src = source.get(name.replace(".head.", ".", 1))
                if src is not None and src.dim() == 2 and src.shape[1] > dst.shape[1]:
                    continue  # that MLP saw the maps themselves: nothing of it fits
            if src is not None and name.endswith("norm.count"):  # an older checkpoint's count is shared
                src = per_input_count(src, source[name[: -len("count")] + "mean"].shape[0])
            if src is None or src.dim() != dst.dim():
                continue
            if src.shape == dst.shape:
                dst.copy_(src)
            elif src.dim() == 2 and src.shape[0] == dst.shape[0] and src.shape[1] < dst.shape[1]:
                dst.zero_()
                dst[:, : src.shape[1]] = src
            elif src.dim() == 1 and src.shape[0] < dst.shape[0] and ("norm" in name):
                dst[: src.shape[0]] = src
            else:
                continue
            copied.append(name)
    policy.load_state_dict(own)
    return copied


def _raise_interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def set_threads(n: int) -> int:
    """torch's threads: ``n``, or (0) OMP_NUM_THREADS when it is set, else every core. A command beside another
    job (OMP_NUM_THREADS=1) then stays on its core: the evals had asked for every core whatever it said. Returns
    the count set."""
    env = os.environ.get("OMP_NUM_THREADS", "")
    n = n or (int(env) if env.isdigit() and int(env) > 0 else 0) or os.cpu_count() or 1
    torch.set_num_threads(n)
    return n


WARM_START_LR = 1e-5
"""First learning rate of a warm start from a policy that does not record its own (slim policy.pt files
written before they did). A fresh Adam moves every weight by about the learning rate on its first step, whatever
the gradient's size: at 1e-3, the published hmap_gt policy's first update on mixed terrain had a KL of 63 and
it lost every level. The adaptive schedule climbs from here by 1.5x per minibatch while the KL is small."""


class TrainingDiverged(RuntimeError):
    """An update produced NaN or infinite losses or weights."""


def load_resumable(run_dir: Path) -> tuple[Path, dict]:
    """The run's checkpoint.pt, or checkpoint.prev.pt (with a message saying so) when checkpoint.pt is
    missing or damaged, e.g. truncated by a machine that stopped mid-write outside the atomic rename."""
    path, prev = run_dir / CHECKPOINT, run_dir / PREVIOUS
    try:
        return path, ckpt.load(path)
    except ckpt.CheckpointError as e:
        if not prev.is_file():
            raise
        try:
            payload = ckpt.load(prev)
        except ckpt.CheckpointError:
            raise e from None
        print(f"warning: {e}; falling back to the previous checkpoint {prev} (iteration {payload['iteration']})",
              file=sys.stderr)
        return prev, payload


class Trainer:
    """Collect with the current policy, then update; checkpoints every ``save_interval`` iterations."""

    def __init__(self, cfg: Config, resume: bool = False, quiet: bool = False) -> None:
        self.run_dir = Path(cfg.train.run_dir)
        self.quiet = quiet
        self.threads = set_threads(cfg.train.torch_threads)
        self.rank, self.world_size = dist.world()
        payload = None
        if resume:
            _, payload = load_resumable(self.run_dir)
            # the run dir may have been moved or copied: --train.run-dir names where it is now; rank 0 logs
            ckpt.resume_check(payload["config_obj"], cfg, self.run_dir, payload["iteration"], log=self.rank == 0)
        self.cfg = cfg
        # every rank steps its own envs (its own seed); rank 0 logs and writes checkpoints
        self.env = LocomotionEnv(cfg, seed=cfg.train.seed + 1000 * self.rank)
        self.device = self.env.device
        """Where the networks, rollouts and the env live (``--train.device``)."""
        with device_scope(self.device):
            self._start(payload)
        self.writer = None
        self._recent: dict[str, list[float]] = {}

    def _start(self, payload: dict | None) -> None:
        cfg = self.cfg
        torch.manual_seed(cfg.train.seed)  # network initialisation is the only user of the global RNG
        self.gen = torch.Generator(self.device).manual_seed(cfg.train.seed + 1 + 1000 * self.rank)
        self._build()
        dist.broadcast_parameters(self.policy)
        self.iteration = 0
        self.env_steps = 0
        self.wall_time = 0.0
        if payload is not None:
            self._load(payload)
        else:
            if cfg.train.init_from:
                src = ckpt.load(cfg.train.init_from)
                warm_start(self.policy, src["policy"])
                lr = src.get("ppo", {}).get("learning_rate", src.get("learning_rate"))
                if lr is None:  # an older slim policy: start at the bottom of the adaptive range and climb
                    lr = WARM_START_LR
                if cfg.ppo.schedule == "adaptive" and lr < self.ppo.learning_rate:
                    self.ppo.set_learning_rate(lr)
                if cfg.train.init_curriculum:
                    self._init_curriculum(src, cfg.train.init_from)
            self._fresh_start()
            self.obs = self.env.reset()

    def _init_curriculum(self, src: dict, path: str) -> None:
        """``--train.init-curriculum``: the terrain curriculum of the run that wrote ``src``."""
        cur = self.env.curriculum
        saved = src.get("curriculum")
        if cur is None:
            raise ckpt.CheckpointError("--train.init-curriculum needs a terrain: this run has none (--env.terrain flat)")
        if saved is None:
            raise ckpt.CheckpointError(f"--train.init-curriculum: {path} holds no terrain curriculum (a policy.pt "
                                       f"written before it did, or a run on flat ground)")
        if saved["level"].shape[0] != self.env.num_envs:
            raise ckpt.CheckpointError(
                f"--train.init-curriculum: {path} holds the curriculum of {saved['level'].shape[0]} envs, this run "
                f"has {self.env.num_envs}: use the same --env.num-envs")
        cur.load_state_dict(to_device(saved, self.env.device))

    def _build(self) -> None:
        """Policy, optimiser and rollout storage of the model kind ('mlp' here; see PaperTrainer)."""
        cfg = self.cfg
        self.policy = self._on_device_policy(lambda: build_policy(cfg, self.env))
        self.ppo = PPO(self.policy, cfg.ppo)
        self.storage = RolloutStorage(cfg.ppo.num_steps, self.env.num_envs, self.env.policy_obs_dim,
                                      self.env.critic_obs_dim, self.env.num_actions)

    def _on_device_policy(self, make):
        """``make()``'s module, initialised on the CPU (the same weights on every device), on ``self.device``."""
        with torch.device("cpu"):
            module = make()
        return module.to(self.device)

    def _fresh_start(self) -> None:
        """Hook for a run that starts afresh (not ``--resume``), after any ``--train.init-from``."""

    def _extra_state(self) -> dict:
        """Learner state beyond the policy and optimiser that an exact resume needs."""
        return {}

    def _load_extra_state(self, st: dict) -> None:
        pass

    # -- checkpoints -------------------------------------------------------------------------------
    def _payload(self, full: bool) -> dict:
        out = {
            "config": self.cfg.to_dict(),
            "iteration": self.iteration,
            "env_steps": self.env_steps,
            "wall_time": self.wall_time,
            "policy": to_device(self.policy.state_dict(), CPU),  # checkpoints any machine can read
            "learning_rate": self.ppo.learning_rate,  # where a warm start from this policy begins
        }
        if not full and self.env.curriculum is not None:  # small, for --train.init-curriculum
            out["curriculum"] = to_device(self.env.curriculum.state_dict(), CPU)
        if full:
            local = {"gen": self.gen.get_state(), "device": self.device.type, "env": self.env.state_dict(),
                     "obs": {k: v.clone() for k, v in self.obs.items()}, "learner": self._extra_state()}
            local = to_device(local, CPU)
            out.update(ppo=to_device(self.ppo.state_dict(), CPU), ranks=dist.gather_objects(local),
                       world_size=self.world_size)
        return out

    def save(self) -> Path:
        """Write checkpoint.pt (full) and policy.pt (slim); with several ranks, every rank takes part (its env
        state is gathered) and rank 0 writes."""
        full = self._payload(full=True)
        if self.rank == 0:
            self.run_dir.mkdir(parents=True, exist_ok=True)
            ckpt.save_json(self.run_dir / "config.json", self.cfg.to_dict())
            last = self.run_dir / CHECKPOINT
            # keep the one before as a fallback for a damaged checkpoint.pt (not a copy of this iteration)
            if last.is_file() and getattr(self, "_saved_iteration", None) != self.iteration:
                os.replace(last, self.run_dir / PREVIOUS)
            ckpt.save(last, full)
            slim = self._payload(full=False)
            ckpt.save(self.run_dir / POLICY, slim)
            self._saved_iteration = self.iteration
            keep = self.cfg.train.keep_policies
            if keep and self.iteration % keep == 0:
                ckpt.save(self.run_dir / "policies" / f"policy_{self.iteration}.pt", slim)
        return self.run_dir / CHECKPOINT

    def _load(self, payload: dict) -> None:
        self.policy.load_state_dict(payload["policy"])
        self.ppo.load_state_dict(payload["ppo"])
        self.iteration = payload["iteration"]
        self.env_steps = payload["env_steps"]
        self.wall_time = payload["wall_time"]
        # single-process checkpoints of earlier versions keep the rank state at the top level
        ranks = payload.get("ranks") or [{k: payload[k] for k in ("gen", "env", "obs") if k in payload}
                                         | {"learner": payload.get("learner", {})}]
        saved_device = ranks[0].get("device", "cpu")
        if len(ranks) == self.world_size and saved_device == self.device.type:
            # exact resume: every rank continues its own envs
            mine = ranks[self.rank]
            self.gen.set_state(mine["gen"])
            saved_env = payload["config_obj"].env
            saved_variants = saved_env.curriculum.variants
            new_tiles = saved_env.terrain_cfg != self.cfg.env.terrain_cfg  # only training-only fields may differ
            new_pool = saved_variants != self.cfg.env.curriculum.variants or new_tiles
            learner = to_device(mine.get("learner", {}), self.device)
            if self.env.load_state_dict(mine["env"], new_pool=new_pool):
                self.obs = to_device(mine["obs"], self.device)
            else:  # a terrain pool of another size: the episodes restart there, the curriculum carries over
                if self.rank == 0:
                    what = ("its tiles' settings" if new_tiles else
                            f"{saved_variants} -> {self.cfg.env.curriculum.variants} tiles per type and level")
                    print(f"the terrain pool changed ({what}): every episode restarts on the new tiles, at the level "
                          "its env had reached; policy, optimiser, counters and curriculum continue", file=sys.stderr)
                self.obs = self.env.reset()
                learner.pop("hidden", None)  # the recurrent states of the episodes that ended
            self._load_extra_state(learner)
        else:  # another number of ranks or device: the policy, optimiser and counters carry over, the envs restart
            if self.rank == 0:
                print(f"resuming a {len(ranks)}-rank checkpoint of {saved_device} envs on {self.world_size} ranks "
                      f"of {self.device.type} envs: policy, optimiser and counters continue; envs and recurrent "
                      "states start afresh", file=sys.stderr)
            self.obs = self.env.reset()

    # -- one iteration -----------------------------------------------------------------------------
    @on_device
    @torch.no_grad()
    def collect(self) -> dict[str, float]:
        env, pol, st, gamma = self.env, self.policy, self.storage, self.cfg.ppo.gamma
        st.clear()
        pol.eval()
        env.set_iteration(self.iteration)
        env_s = 0.0
        depth_s0 = env.depth.seconds if env.depth is not None else 0.0
        for _ in range(self.cfg.ppo.num_steps):
            a_obs, c_obs = self.obs["policy"], self.obs["critic"]
            pol.update_normalizers(a_obs, c_obs)
            actions, logp, mu, sigma = pol.act(a_obs, self.gen)
            values = pol.value(c_obs)
            t_env = time.perf_counter()
            res = env.step(actions)
            env_s += time.perf_counter() - t_env
            reward = self._bootstrapped_reward(res)
            st.add(actor_obs=a_obs, critic_obs=c_obs, actions=actions, log_probs=logp, mu=mu, sigma=sigma,
                   values=values, rewards=reward, dones=(res.terminated | res.truncated).float())
            self._record_episodes(res)
            self.obs = res.obs
        last_values = pol.value(self.obs["critic"])
        st.advantages, st.returns = compute_gae(st.rewards, st.values, st.dones, last_values, gamma,
                                                self.cfg.ppo.lam)
        depth_s = (env.depth.seconds - depth_s0) if env.depth is not None else 0.0
        return {"collect/step_reward": st.rewards.mean().item(), "time/env_step_s": env_s, "time/depth_s": depth_s}

    def _bootstrapped_reward(self, res) -> torch.Tensor:
        """The step reward, plus gamma * V(reached state) where the episode timed out (truncation)."""
        reward = res.reward.clone()
        if res.truncated.any():
            tr = res.truncated.nonzero().squeeze(-1)
            reward[tr] += self.cfg.ppo.gamma * self.policy.value(res.final_critic_obs[tr])
        return reward

    def _record_episodes(self, res) -> None:
        for k, v in res.episode.items():
            if len(v):
                self._recent.setdefault(k, []).extend(v.float().tolist())

    @on_device
    def update(self) -> dict[str, float]:
        self.policy.train()
        return self.ppo.update(self.storage, self.gen)

    def _keep_threads(self) -> None:
        """The first numba kernels of a process start its OpenMP pool, which torch shares, at numba's own thread
        count: without this the networks would run on another count than asked, and sum in another order than a
        resumed run's (resumes are bit-exact)."""
        if torch.get_num_threads() != self.threads:
            torch.set_num_threads(self.threads)

    def train_iteration(self) -> dict[str, float]:
        t0 = time.perf_counter()
        self._keep_threads()
        stats = self.collect()
        t1 = time.perf_counter()
        self._keep_threads()
        stats |= self.update()
        self._check_finite(stats)
        t2 = time.perf_counter()
        n = self.cfg.ppo.num_steps * self.env.num_envs * self.world_size
        self.iteration += 1
        self.env_steps += n
        self.wall_time += t2 - t0
        stats |= {"time/collect_s": t1 - t0, "time/update_s": t2 - t1, "perf/env_steps_per_s": n / (t2 - t0)}
        stats |= self.terrain_stats()
        return stats

    def _check_finite(self, stats: dict[str, float]) -> None:
        """Stop a diverged update before it is logged or saved: the last checkpoint stays the last good one."""
        bad = {k: v for k, v in stats.items() if k.startswith(("loss/", "ppo/")) and not math.isfinite(v)}
        if not bad and all(torch.isfinite(p).all() for p in self.policy.parameters()):
            return
        what = ", ".join(f"{k}={v}" for k, v in bad.items()) or "non-finite policy weights"
        last = self.run_dir / CHECKPOINT
        kept = (f"the last good checkpoint is kept: {last}" if last.is_file()
                else "no checkpoint was written yet")
        raise TrainingDiverged(f"training diverged in the update of iteration {self.iteration + 1}: {what}; "
                               f"{kept} (lower --ppo.learning-rate or check the rewards, then --resume)")

    def terrain_stats(self) -> dict[str, float]:
        """Mean curriculum level of the envs on each tile type (and overall), for the logs."""
        cur = self.env.curriculum
        return {} if cur is None else cur.level_stats()

    # -- the loop ----------------------------------------------------------------------------------
    def learn(self) -> None:
        from torch.utils.tensorboard import SummaryWriter

        cfg = self.cfg
        main_rank = self.rank == 0
        if main_rank:
            self.run_dir.mkdir(parents=True, exist_ok=True)
            ckpt.save_json(self.run_dir / "config.json", cfg.to_dict())
            self.writer = SummaryWriter(str(self.run_dir / "tb"), purge_step=self.iteration)
        log = open(self.run_dir / "metrics.jsonl", "a") if main_rank else None
        todo = cfg.train.max_iterations - self.iteration
        bar = tqdm(total=cfg.train.max_iterations, initial=self.iteration, unit="it", dynamic_ncols=True,
                   disable=self.quiet or not main_rank, desc=cfg.preset)
        # SIGTERM (kill, a scheduler's stop) ends the run like Ctrl-C: with a checkpoint of the last iteration.
        main = threading.current_thread() is threading.main_thread()
        previous = signal.signal(signal.SIGTERM, _raise_interrupt) if main else None
        try:
            for _ in range(max(todo, 0)):
                stats = self.train_iteration()
                for k, v in self._recent.items():
                    if v:
                        stats[f"episode/{k}"] = sum(v) / len(v)
                self._recent = {}
                if main_rank:
                    for k, v in stats.items():
                        self.writer.add_scalar(k, v, self.iteration)
                    log.write(json.dumps({"iteration": self.iteration, "env_steps": self.env_steps,
                                          "wall_time": self.wall_time, "world_size": self.world_size, **stats}) + "\n")
                    log.flush()
                bar.update(1)
                bar.set_postfix({
                    "steps/s": f"{stats['perf/env_steps_per_s']:.0f}",
                    "reward": f"{stats.get('episode/reward', float('nan')):.2f}",
                    "ep_len": f"{stats.get('episode/length', float('nan')):.0f}",
                    "env_steps": f"{self.env_steps / 1e6:.1f}M",
                    **({"level": f"{stats['terrain/level_mean']:.2f}"} if "terrain/level_mean" in stats else {}),
                })
                if self.iteration % cfg.train.save_interval == 0:
                    self.save()
            self.save()
        except KeyboardInterrupt:
            self.save()
            bar.write(f"interrupted: saved iteration {self.iteration} to {self.run_dir / CHECKPOINT}; "
                      "continue with --resume")
            raise
        finally:
            if main:
                signal.signal(signal.SIGTERM, previous)
            bar.close()
            if main_rank:
                log.close()
                self.writer.close()


class PaperTrainer(Trainer):
    """Single-stage training of the paper's model (``--model.kind paper``): recurrent rollouts whose hidden
    states reset at episode ends, AdaSmpl per episode, and :class:`~sparsewalk.algo.paper_ppo.PaperPPO`."""

    def _build(self) -> None:
        from sparsewalk.algo.paper_ppo import AdaSmpl, PaperPPO, SequenceStorage
        from sparsewalk.models.paper import PaperPolicy

        cfg, env = self.cfg, self.env
        dc = cfg.env.depth
        self.depth_shape = (dc.frames, dc.height, dc.width) if dc.enabled else None
        p = cfg.ppo
        self.policy = self._on_device_policy(lambda: PaperPolicy.from_config(cfg))
        self.teacher = load_teacher(cfg, env).to(self.device) if cfg.train.teacher else None
        self.ppo = PaperPPO(self.policy, p, cfg.model, distill=self.teacher is not None,
                            teacher_coef=cfg.train.teacher_coef)
        foot_dim = 100 if cfg.model.foot_target == "heightmap" else 4
        self.storage = SequenceStorage(p.num_steps, env.num_envs, env.policy_obs_dim, env.critic_obs_dim,
                                       self.depth_shape, foot_dim, in_features(self.policy.actor))
        n = env.num_envs
        self.hidden = self.policy.initial_state(n)
        use_ada = cfg.model.adasmpl and cfg.model.map_source == "reconstruction"
        self.adasmpl = AdaSmpl(n, cfg.model.adasmpl_window, use_ada, self.gen, cfg.model.adasmpl_max_p)
        self.depth_feats: torch.Tensor | None = None
        self.seen_version = torch.full((n,), -1, dtype=torch.long)

    def _fresh_start(self) -> None:
        # a run warm-started with --train.init-from keeps that checkpoint's critic, std and normaliser: they are
        # the student's own, trained further than the teacher's copies they started from
        if self.teacher is not None and not self.cfg.train.init_from:
            copy_from_teacher(self.policy, self.teacher)

    def _extra_state(self) -> dict:
        return {"hidden": {k: v.clone() for k, v in self.hidden.items()}, "adasmpl": self.adasmpl.state_dict()}

    def _load_extra_state(self, st: dict) -> None:
        if "hidden" in st:  # absent when the episodes restarted (a resume onto another terrain pool)
            self.hidden = {k: v.clone() for k, v in st["hidden"].items()}
        if "adasmpl" in st:
            self.adasmpl.load_state_dict(st["adasmpl"])

    def _foot_target(self) -> torch.Tensor:
        return foot_target(self.cfg.model.foot_target, self.env, self.obs["critic"])

    def _depth_features(self) -> torch.Tensor | None:
        """CNN(d) per env, recomputed only for envs whose frames changed since the last step."""
        if self.depth_shape is None:
            return None
        pol = self.policy
        cnn = pol.trcr.cnn if pol.trcr is not None else pol.depth_gru.cnn
        version = self.env.depth.version
        changed = version != self.seen_version
        if self.depth_feats is None:
            self.depth_feats = torch.zeros(self.env.num_envs, cnn.out_dim)
        if changed.any():
            ids = changed.nonzero().squeeze(-1)
            self.depth_feats[ids] = cnn(self.obs["depth"][ids])
            self.seen_version = version.clone()
        return changed

    @on_device
    @torch.no_grad()
    def collect(self) -> dict[str, float]:
        from sparsewalk.algo.paper_ppo import targets_from_critic, teacher_input

        env, pol, st = self.env, self.policy, self.storage
        st.clear()
        pol.eval()
        env.set_iteration(self.iteration)
        st.h0 = {k: v.clone() for k, v in self.hidden.items()}
        teacher_p = self.cfg.train.teacher_probability(self.iteration)
        env_s = 0.0
        depth_s0 = env.depth.seconds if env.depth is not None else 0.0
        for _ in range(self.cfg.ppo.num_steps):
            hist, crit = self.obs["policy"], self.obs["critic"]
            pol.prop_norm.update(hist)
            pol.critic_norm.update(crit)
            changed = self._depth_features()
            foot = self._foot_target()
            out = pol.step(hist, None, self.hidden, gt_map=targets_from_critic(crit)["hb"],
                           use_gt=self.adasmpl.use_gt, depth_features=self.depth_feats)
            mu = out["mean"]
            sigma = pol.log_std.exp().expand_as(mu)
            if self.teacher is not None:  # the teacher's action means label every step
                teacher_mu = self.teacher.action_mean(teacher_input(hist, crit))
                st.teacher_mu[st.step] = teacher_mu
            if self.ppo.distill:  # DAgger: the teacher's action or the student's mean
                by_teacher = torch.rand(env.num_envs, generator=self.gen) < teacher_p
                actions = torch.where(by_teacher[:, None], teacher_mu, mu)
            else:  # PPO (kickstarted or not): the student's own samples
                actions = mu + sigma * torch.randn(mu.shape, generator=self.gen)
            logp = torch.distributions.Normal(mu, sigma).log_prob(actions).sum(-1)
            values = pol.value(crit)
            use_gt = self.adasmpl.use_gt.clone()
            t_env = time.perf_counter()
            res = env.step(actions)
            env_s += time.perf_counter() - t_env
            reward = self._bootstrapped_reward(res)
            done = res.terminated | res.truncated
            next_obs = torch.where(done[:, None], res.final_critic_obs[:, :45], res.obs["critic"][:, :45])
            st.add(history=hist, critic_obs=crit, next_obs=next_obs, next_valid=torch.ones(env.num_envs),
                   foot_target=foot, new_frame=changed if changed is not None else torch.zeros(env.num_envs,
                                                                                              dtype=torch.bool),
                   use_gt=use_gt, actor_in=out["actor_in"], actions=actions, log_probs=logp, mu=mu, sigma=sigma,
                   values=values,
                   rewards=reward, dones=done.float())
            if st.depth is not None:
                st.depth[st.step - 1] = self.obs["depth"].half()
            ended = done.nonzero().squeeze(-1)
            self.adasmpl.episodes_ended(ended, res.episode["reward"])
            self._record_episodes(res)
            keep = (~done).float()[:, None]
            self.hidden = {k: v * keep for k, v in out["state"].items()}
            self.obs = res.obs
        last_values = pol.value(self.obs["critic"])
        st.advantages, st.returns = compute_gae(st.rewards, st.values, st.dones, last_values, self.cfg.ppo.gamma,
                                                self.cfg.ppo.lam)
        depth_s = (env.depth.seconds - depth_s0) if env.depth is not None else 0.0
        return {"collect/step_reward": st.rewards.mean().item(), "adasmpl/p_smpl": self.adasmpl.p,
                "adasmpl/gt_share": float(self.adasmpl.use_gt.float().mean()),
                "time/env_step_s": env_s, "time/depth_s": depth_s,
                **({"distill/teacher_p": teacher_p} if self.ppo.distill else {})}


def foot_target(kind: str, env: LocomotionEnv, critic_obs: torch.Tensor) -> torch.Tensor:
    """The estimator's H^f target for the env's current step: H^f (N, 100) from the critic input
    (``kind`` 'heightmap'), or the 4 foot clearances [m] (foot centre height above the terrain under it)."""
    from sparsewalk.algo.paper_ppo import targets_from_critic

    if kind == "heightmap":
        return targets_from_critic(critic_obs)["hf"]
    s = env.state
    under = env.heightmaps[:, -100:].view(-1, 4, 25)[:, :, 12] + s.base_pos[:, 2:3]
    return s.foot_pos[..., 2] - under


def load_teacher(cfg: Config, env: LocomotionEnv):
    """The ``--train.teacher`` policy, checked against the student's observations (an :class:`ActorCritic`, or a
    :class:`ViewedTeacher` around one when it reads the pits another way than the student's maps)."""
    return teacher_for(cfg.train.teacher, cfg, env.policy_obs_dim)


def teacher_for(path: str, cfg: Config, history_dim: int):
    """The ``hmap_gt`` teacher at ``path``, frozen, for a student with config ``cfg`` whose o_t history has
    ``history_dim`` values: checked against them, and read through its own view of the pits
    (:func:`teacher_on_maps`). A :class:`CheckpointError` says what does not fit."""
    from sparsewalk.env.observations import HEIGHTMAP_DIM
    from sparsewalk.eval.policy_io import load_policy

    teacher, tcfg, _ = load_policy(path)
    if not isinstance(teacher, ActorCritic) or not tcfg.env.policy_heightmaps:
        raise ckpt.CheckpointError(
            f"teacher {path} (preset {tcfg.preset!r}) is not an MLP policy over the ground-truth maps: allowed a "
            "checkpoint of preset 'hmap_gt' (--model.kind mlp with --env.policy-heightmaps)")
    want = history_dim + HEIGHTMAP_DIM
    got = in_features(teacher.actor)
    if got != want or tcfg.env.obs.history != cfg.env.obs.history:
        raise ckpt.CheckpointError(
            f"teacher {path} takes {got} inputs (o_t history of {tcfg.env.obs.history}), but this run gives "
            f"{want} (history of {cfg.env.obs.history}): pass --env.obs.history {tcfg.env.obs.history}")
    for p in teacher.parameters():
        p.requires_grad_(False)
    return teacher_on_maps(teacher, tcfg, cfg, history_dim, path)


class ViewedTeacher(torch.nn.Module):
    """An ``hmap_gt`` teacher that reads the pits another way than the student's maps (a higher
    ``env.obs.heightmap_floor``, or a ``heightmap_pit_value``): each of its inputs' maps is read with its own view
    (:func:`~sparsewalk.sensors.heightmap.coarser_view`) before its actor sees them. So a student can learn the
    exact H^b (every pit at its depth, as the paper's Table 2 scores it) from a teacher that saw every pit at one
    depth. ``base`` is the teacher itself."""

    def __init__(self, base: ActorCritic, floor: float, pit_value: float | None, history_dim: int) -> None:
        super().__init__()
        self.base, self.floor, self.pit_value, self.history_dim = base, floor, pit_value, history_dim

    @property
    def actor(self):
        return self.base.actor

    def action_mean(self, x: torch.Tensor) -> torch.Tensor:
        from sparsewalk.sensors.heightmap import coarser_view

        h = self.history_dim
        return self.base.action_mean(torch.cat([x[..., :h], coarser_view(x[..., h:], self.floor, self.pit_value)], -1))


def teacher_on_maps(teacher: ActorCritic, tcfg: Config, cfg: Config, history_dim: int, path: str):
    """``teacher`` (trained with config ``tcfg``) fed the maps of a student with config ``cfg``: itself when both
    read the pits the same way, a :class:`ViewedTeacher` when the teacher's view follows from the student's (its
    floor is higher), else a :class:`CheckpointError` naming both views and what is allowed."""
    from sparsewalk.sensors.heightmap import view_derivable

    t, s = tcfg.env.obs, cfg.env.obs
    tview, sview = (t.heightmap_floor, t.heightmap_pit_value), (s.heightmap_floor, s.heightmap_pit_value)
    if tview == sview:
        return teacher
    if view_derivable(*sview, *tview):
        return ViewedTeacher(teacher, *tview, history_dim)
    pit = "(leave it out)" if t.heightmap_pit_value is None else str(t.heightmap_pit_value)
    raise ckpt.CheckpointError(
        f"teacher {path} trained on maps whose floor is {t.heightmap_floor} m and whose cells below it read "
        f"{t.heightmap_pit_value} (env.obs.heightmap_floor, env.obs.heightmap_pit_value), but this run's maps floor "
        f"at {s.heightmap_floor} m and read {s.heightmap_pit_value} there, which the teacher's view cannot be made "
        f"from: allowed the teacher's view (pass --env.obs.heightmap-floor {t.heightmap_floor} "
        f"--env.obs.heightmap-pit-value {pit}) or maps whose floor is lower than {t.heightmap_floor} m (e.g. the "
        "exact maps, the default floor -1.5), which the teacher then reads with its own view")


def copy_from_teacher(student, teacher: ActorCritic) -> list[str]:
    """Start the student's critic, critic normaliser and action std from the teacher's (same inputs), and its
    o_t-history normaliser from the first part of the teacher's. Returns what was copied."""
    copied = []
    teacher = getattr(teacher, "base", teacher)  # a ViewedTeacher: the teacher itself
    with torch.no_grad():
        own = dict(student.named_parameters()) | dict(student.named_buffers())
        src = dict(teacher.named_parameters()) | dict(teacher.named_buffers())
        for name, dst in own.items():
            if name.startswith(("critic", "log_std")) and name in src and src[name].shape == dst.shape:
                dst.copy_(src[name])
                copied.append(name)
        src_norm, n = teacher.actor_norm, student.prop_norm.mean.shape[0]
        count = per_input_count(src_norm.count, src_norm.mean.shape[0])
        for k, v in (("mean", src_norm.mean), ("var", src_norm.var), ("count", count)):
            getattr(student.prop_norm, k).copy_(v[:n])
            copied.append(f"prop_norm.{k}")
    return copied


def make_trainer(cfg: Config, resume: bool = False, quiet: bool = False) -> Trainer:
    """The trainer of the config's model kind."""
    return (PaperTrainer if cfg.model.kind == "paper" else Trainer)(cfg, resume=resume, quiet=quiet)
