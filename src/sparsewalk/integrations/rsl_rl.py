"""rsl-rl-lib interoperability: :class:`~sparsewalk.env.LocomotionEnv` as rsl_rl's ``VecEnv``, and PPO training
through rsl_rl's ``OnPolicyRunner`` that writes a ``policy.pt`` which ``sparsewalk eval``, ``play`` and
``export`` accept (docs/rsl_rl.md).

Needs the ``rsl_rl`` extra (``pip install 'sparsewalk[rsl-rl]'``, rsl-rl-lib >=6.1,<7). Importing this module
without it, or with an rsl-rl-lib outside that range, raises :class:`IntegrationUnavailable`.
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import io
import json
import os
import re
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import torch

import sparsewalk
from sparsewalk.config import ConfigError
from sparsewalk.integrations import IntegrationUnavailable

SUPPORTED = ">=6.1,<7"
"""The rsl-rl-lib versions this module is written and tested against (the ``rsl_rl`` extra's range)."""
_LOWEST, _BELOW = (6, 1), (7, 0)
MISSING = "rsl_rl integration needs rsl-rl-lib: pip install 'sparsewalk[rsl-rl]'"


def installed_version() -> str | None:
    """The installed rsl-rl-lib distribution's version, or None."""
    try:
        return importlib.metadata.version("rsl-rl-lib")
    except importlib.metadata.PackageNotFoundError:
        return None


def check_version(version: str | None = None) -> str:
    """Raise :class:`IntegrationUnavailable` unless rsl-rl-lib ``version`` (default: the installed one) is in
    :data:`SUPPORTED`; returns it."""
    version = installed_version() if version is None else version
    if version is None:
        raise IntegrationUnavailable(
            f"rsl_rl imports, but no rsl-rl-lib distribution is installed, so its version is unknown: the "
            f"integration supports rsl-rl-lib {SUPPORTED}; pip install 'sparsewalk[rsl-rl]'")
    m = re.match(r"(\d+)(?:\.(\d+))?", version)
    parsed = (int(m.group(1)), int(m.group(2) or 0)) if m else None
    if parsed is None or not (_LOWEST <= parsed < _BELOW):
        raise IntegrationUnavailable(
            f"rsl-rl-lib {version} is installed, but the rsl_rl integration supports rsl-rl-lib {SUPPORTED} "
            f"(its VecEnv, runner config and checkpoints differ between major versions): "
            f"pip install 'sparsewalk[rsl-rl]' (or 'rsl-rl-lib{SUPPORTED}')")
    return version


try:
    import rsl_rl  # noqa: F401
    from rsl_rl.env import VecEnv
    from rsl_rl.models import MLPModel
    from rsl_rl.runners import OnPolicyRunner
    from tensordict import TensorDict
except ImportError as e:
    raise IntegrationUnavailable(f"{MISSING} ({e})") from e
check_version()

from sparsewalk.algo.actor_critic import ActorCritic  # noqa: E402
from sparsewalk.algo.normalizer import RunningNorm  # noqa: E402
from sparsewalk.config import Config, ConfigError  # noqa: E402
from sparsewalk.env import LocomotionEnv  # noqa: E402
from sparsewalk.env.observations import obs_dims  # noqa: E402
from sparsewalk.train import checkpoint as ckpt  # noqa: E402

MODEL = "sparsewalk.integrations.rsl_rl:SparsewalkMLPModel"
"""``class_name`` of the actor and critic in the runner config (and of a distillation teacher trained here)."""
POLICY = "policy.pt"


# -- the env -------------------------------------------------------------------------------------------
class RslRlVecEnv(VecEnv):
    """A :class:`LocomotionEnv` behind rsl_rl's ``VecEnv`` interface (rsl-rl-lib 6).

    Observation groups (a ``TensorDict`` of batch size ``num_envs``):

    - ``"policy"``: the actor input, (N, H1 * 45 [+ 661]): the noisy o_t history [+ ground-truth H^b, H^f];
    - ``"critic"``: the clean [o_t, s_t] (N, 52 [+ 661]);
    - ``"depth"`` (envs with the depth camera, e.g. ``proposed``): (N, H2, 58, 87) frames, oldest first, for a
      CNN student of rsl_rl's ``DistillationRunner``;
    - ``"teacher"`` (envs with privileged but no policy heightmaps, e.g. ``proposed``): the o_t history and the
      ground-truth H^b, H^f, laid out like an ``hmap_gt`` env's ``"policy"``, so that an ``hmap_gt`` actor
      trained with :func:`train_rsl_rl` can be the distillation teacher.

    ``groups`` picks a subset (default: every group the env has). ``step`` returns ``(obs, rewards, dones,
    extras)``: ``dones`` = terminations | truncations (long), ``extras["time_outs"]`` = the env's truncations
    (time-outs and goal reached: rsl_rl bootstraps them), ``extras["log"]`` = the means over the episodes that
    ended in this step of their reward sum, length and per-term reward sums, as ``Episode/<name>``.

    The env is reset on construction. rsl_rl keeps the returned tensors until the step is stored; the env
    makes new ones every step.
    """

    def __init__(self, env: LocomotionEnv, groups: Sequence[str] | None = None) -> None:
        check_version()
        self.env = env
        self.cfg = env.cfg.to_dict()
        self.num_envs = env.num_envs
        self.num_actions = env.num_actions
        self.max_episode_length = env.max_episode_steps
        self.device = env.device
        ec = env.cfg.env
        self.available = ["policy", "critic"] + (["depth"] if env.depth is not None else []) \
            + (["teacher"] if ec.privileged_heightmaps and not ec.policy_heightmaps else [])
        self.groups = list(self.available if groups is None else groups)
        unknown = [g for g in self.groups if g not in self.available]
        if unknown or not self.groups:
            raise ConfigError(f"observation groups {unknown or self.groups} are not offered by this env "
                              f"(preset {env.cfg.preset!r}): allowed a non-empty subset of {self.available}")
        self._episodes: dict[str, list[float]] = {}
        self._obs = self._tensordict(env.reset())

    # rsl_rl reads and (with init_at_random_ep_len) assigns this; it is the env's own step counter
    @property
    def episode_length_buf(self) -> torch.Tensor:
        return self.env.episode_length

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        self.env.episode_length.copy_(value.to(self.env.episode_length))

    def _tensordict(self, obs: dict[str, torch.Tensor]) -> TensorDict:
        out = {}
        for g in self.groups:
            if g == "teacher":
                from sparsewalk.algo.paper_ppo import teacher_input

                out[g] = teacher_input(obs["policy"], obs["critic"])
            else:
                out[g] = obs[g]
        return TensorDict(out, batch_size=[self.num_envs], device=self.device)

    def get_observations(self) -> TensorDict:
        return self._obs

    def reset(self) -> TensorDict:
        """Reset every env (not part of rsl_rl's interface; for your own loops)."""
        self._obs = self._tensordict(self.env.reset())
        return self._obs

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        res = self.env.step(actions)
        self._obs = self._tensordict(res.obs)
        dones = (res.terminated | res.truncated).long()
        log = {}
        for k, v in res.episode.items():
            if len(v):
                v = v.float()
                log[f"Episode/{k}"] = v
                self._episodes.setdefault(k, []).extend(v.tolist())
        extras = {"time_outs": res.truncated.clone(), "log": log}
        return self._obs, res.reward, dones, extras

    def pop_episodes(self) -> dict[str, float]:
        """Means of the episodes that ended since the last call (reward, length, rew_<term>)."""
        out = {k: sum(v) / len(v) for k, v in self._episodes.items() if v}
        self._episodes = {}
        return out

    def close(self) -> None:
        self.env.close()


# -- the networks ------------------------------------------------------------------------------------------
class SparsewalkMLPModel(MLPModel):
    """rsl_rl's ``MLPModel`` whose observation normaliser is sparsewalk's :class:`RunningNorm`
    ((x - mean) / sqrt(var + 1e-2), clipped to +-5) instead of rsl_rl's ``EmpiricalNormalization``
    ((x - mean) / (std + 1e-2), unclipped). rsl_rl still decides when it updates (once per iteration, over the
    whole rollout). With this, :func:`to_actor_critic` copies a trained actor and critic into
    :class:`ActorCritic` tensor for tensor, and the copy computes the same actions for every observation."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        if self.obs_normalization:
            self.obs_normalizer = RunningNorm(self.obs_dim)


def runner_config(cfg: Config) -> dict:
    """rsl_rl's ``OnPolicyRunner`` config for our PPO fields (the table in docs/rsl_rl.md)."""
    p = cfg.ppo
    if p.sample_share != 1:
        raise ConfigError(f"invalid value ppo.sample_share={p.sample_share} for the rsl_rl runner: rsl_rl's PPO uses "
                          "every sample of a rollout; allowed: 1 (or train with sparsewalk's own PPO)")
    model = {"class_name": MODEL, "activation": "elu", "obs_normalization": p.normalize_obs}
    return {
        "num_steps_per_env": p.num_steps,
        "save_interval": cfg.train.save_interval,
        "obs_groups": {"actor": ["policy"], "critic": ["critic"]},
        "logger": "tensorboard",
        "check_for_nan": True,
        "algorithm": {
            "class_name": "rsl_rl.algorithms:PPO",
            "num_learning_epochs": p.epochs,
            "num_mini_batches": p.minibatches,
            "clip_param": p.clip,
            "use_clipped_value_loss": p.value_clip,
            "value_loss_coef": p.value_coef,
            "entropy_coef": p.entropy_coef,
            "learning_rate": p.learning_rate,
            "schedule": p.schedule,
            "desired_kl": p.desired_kl,
            "gamma": p.gamma,
            "lam": p.lam,
            "max_grad_norm": p.max_grad_norm,
            "optimizer": "adam",
            "normalize_advantage_per_mini_batch": True,  # as our PPO does
            "rnd_cfg": None,
            "symmetry_cfg": None,
        },
        "actor": {**model, "hidden_dims": list(p.actor_hidden),
                  "distribution_cfg": {"class_name": "rsl_rl.modules:GaussianDistribution",
                                       "init_std": p.init_noise_std, "std_type": "log"}},
        "critic": {**model, "hidden_dims": list(p.critic_hidden)},
    }


def to_actor_critic(actor: MLPModel, critic: MLPModel, cfg: Config) -> ActorCritic:
    """Our :class:`ActorCritic` (on the CPU, eval mode) holding a copy of an rsl_rl actor and critic built from
    :func:`runner_config`: MLP layers, normalisers and the action log std (clamped to the distribution's range,
    as rsl_rl applies it)."""
    p = cfg.ppo
    actor_dim, critic_dim = obs_dims(cfg.env)
    policy = ActorCritic(actor_dim, critic_dim, 12, p.actor_hidden, p.critic_hidden, p.init_noise_std,
                         p.normalize_obs)
    state = {f"actor.{k}": v for k, v in actor.mlp.state_dict().items()}
    state |= {f"critic.{k}": v for k, v in critic.mlp.state_dict().items()}
    if p.normalize_obs:
        state |= {f"actor_norm.{k}": v for k, v in actor.obs_normalizer.state_dict().items()}
        state |= {f"critic_norm.{k}": v for k, v in critic.obs_normalizer.state_dict().items()}
    dist = actor.distribution
    log_std = getattr(dist, "log_std_param", None)
    if log_std is None:
        raise ckpt.CheckpointError("the rsl_rl actor has no log-space GaussianDistribution (std_type 'log'): "
                                   "build it with runner_config()")
    state["log_std"] = log_std.detach().clamp(*dist.log_std_range)
    try:
        policy.load_state_dict({k: v.detach().cpu() for k, v in state.items()})
    except RuntimeError as e:
        raise ckpt.CheckpointError(f"the rsl_rl actor/critic do not match the {cfg.preset!r} ActorCritic "
                                   f"(build them with runner_config() from the same config): {e}") from None
    return policy.eval()


# -- training --------------------------------------------------------------------------------------------
def _checkpoints(run_dir: Path) -> dict[int, Path]:
    """rsl_rl's model_<it>.pt files in ``run_dir`` by iteration index (0-based: model_<it> holds it + 1
    completed iterations)."""
    out = {}
    for f in run_dir.glob("model_*.pt"):
        m = re.fullmatch(r"model_(\d+)\.pt", f.name)
        if m:
            out[int(m.group(1))] = f
    return out


def _refuse(cfg: Config) -> None:
    if cfg.model.kind == "paper":
        raise ConfigError(
            f"--algo rsl_rl cannot train preset {cfg.preset!r} (--model.kind paper): rsl_rl's PPO has no place "
            "for the paper's single-stage losses (T-RCr reconstruction, the I-E estimator, AdaSmpl) nor its "
            "recurrent model. Train it with the default --algo sparsewalk, or distil it with rsl_rl's "
            "DistillationRunner: RslRlVecEnv on this preset's env offers a 'depth' observation group (and a "
            "'teacher' group for an hmap_gt teacher trained with --algo rsl_rl); see docs/rsl_rl.md")
    if cfg.ppo.map_encoder:
        raise ConfigError(f"--algo rsl_rl cannot train --ppo.map-encoder {list(cfg.ppo.map_encoder)}: rsl_rl's "
                          "MLPModel feeds the heightmaps straight into the MLP; pass --ppo.map-encoder with no "
                          "sizes (the default), or train the encoder with --algo sparsewalk")
    if cfg.train.init_from:
        raise ConfigError("--train.init-from is not supported with --algo rsl_rl: start a fresh run, or train "
                          "the warm start with --algo sparsewalk")
    if int(os.environ.get("WORLD_SIZE", "1")) > 1:
        raise ConfigError("--algo rsl_rl runs in one process here (no torchrun): launch it without torchrun")


def _terrain_stats(env: LocomotionEnv) -> dict[str, float]:
    cur = env.curriculum
    return {} if cur is None else cur.level_stats()


def save_policy(runner: OnPolicyRunner, cfg: Config, path: Path, iteration: int, wall_time: float) -> None:
    """Write a slim sparsewalk checkpoint (what ``sparsewalk eval``, ``play`` and ``export`` read) of the
    runner's actor and critic after ``iteration`` completed iterations."""
    alg = runner.alg
    policy = to_actor_critic(alg.get_policy(), getattr(alg, "_raw_critic", alg.critic), cfg)
    ckpt.save(path, {
        "config": cfg.to_dict(), "iteration": iteration,
        "env_steps": iteration * cfg.ppo.num_steps * cfg.env.num_envs, "wall_time": wall_time,
        "policy": policy.state_dict(), "learning_rate": float(alg.learning_rate),
        "algo": "rsl_rl", "rsl_rl_version": installed_version(), "rsl_rl_checkpoint": f"model_{iteration - 1}.pt",
    })


def train_rsl_rl(cfg: Config, resume: bool = False, quiet: bool = False) -> Path:
    """Train ``cfg`` (an MLP preset: flat_blind, hmap_gt) with rsl_rl's PPO for ``cfg.train.max_iterations``
    iterations. Writes into ``cfg.train.run_dir``: config.json, rsl_rl_cfg.json (the runner config),
    rsl_rl's checkpoints ``model_<it>.pt`` (every ``save_interval`` and the last; ``resume`` continues from
    the newest: models, optimiser and iteration; the envs and random generators restart), its TensorBoard
    events, metrics.jsonl, and policy.pt (our slim checkpoint, rewritten with every model_<it>.pt). ``quiet``
    hides rsl_rl's printing. Returns the path of policy.pt."""
    from sparsewalk.train.trainer import set_threads

    check_version()
    _refuse(cfg)
    run_dir = Path(cfg.train.run_dir)
    have = _checkpoints(run_dir) if run_dir.is_dir() else {}
    wall0 = 0.0
    if resume:
        if not have:
            raise ckpt.CheckpointError(
                f"cannot resume {run_dir}: no rsl_rl checkpoint model_<it>.pt there (a run of --algo sparsewalk "
                "resumes without --algo rsl_rl; or start without --resume)")
        try:
            saved = Config.from_dict(json.loads((run_dir / "config.json").read_text()))
        except (OSError, ValueError, TypeError, ConfigError) as e:
            raise ckpt.CheckpointError(f"cannot resume {run_dir}: unreadable config.json ({e})") from None
        ckpt.resume_check(saved, cfg, run_dir, max(have) + 1)
        if (run_dir / POLICY).is_file():
            with contextlib.suppress(ckpt.CheckpointError):
                wall0 = float(ckpt.load(run_dir / POLICY).get("wall_time", 0.0))
    elif have:
        names = ", ".join(have[i].name for i in sorted(have))
        raise ConfigError(f"{run_dir} already holds rsl_rl checkpoints ({names}): continue it with --resume, or "
                          "pass another --train.run-dir")

    set_threads(cfg.train.torch_threads)
    torch.manual_seed(cfg.train.seed)  # network initialisation and rsl_rl's action sampling
    env = LocomotionEnv(cfg, seed=cfg.train.seed)
    out = contextlib.redirect_stdout(io.StringIO()) if quiet else contextlib.nullcontext()
    try:
        vec = RslRlVecEnv(env, groups=("policy", "critic"))
        run_dir.mkdir(parents=True, exist_ok=True)
        ckpt.save_json(run_dir / "config.json", cfg.to_dict())
        train_cfg = runner_config(cfg)
        ckpt.save_json(run_dir / "rsl_rl_cfg.json", train_cfg)
        with out:
            runner = OnPolicyRunner(vec, train_cfg, log_dir=str(run_dir), device=str(env.device))
        # rsl_rl stores the git state of the repository around rsl_rl itself (site-packages may sit in an
        # unrelated one, e.g. pyenv's): record sparsewalk's checkout instead (run_dir/git/<repo>.diff)
        runner.logger.git_status_repos = [sparsewalk.__file__]
        done = 0
        if resume:
            last = max(have)
            with out:
                runner.load(str(have[last]), map_location=str(env.device))
            done = last + 1
        physics = f"{cfg.sim.backend} on {getattr(env.backend, 'device', 'cpu')}"
        print(f"run dir: {run_dir}  iteration {done}/{cfg.train.max_iterations}  physics {physics}; env and "
              f"networks on {env.device}; rsl-rl-lib {installed_version()} OnPolicyRunner", file=sys.stderr)
        env.set_iteration(done)
        t0 = time.perf_counter()
        metrics = open(run_dir / "metrics.jsonl", "a")

        def after_iteration(runner: OnPolicyRunner, it: int, loss: dict, stats: dict) -> None:
            n = it + 1
            env.set_iteration(n)
            wall = wall0 + time.perf_counter() - t0
            # our trainer's names and signs: loss/entropy is the mean entropy (rsl_rl's entropy loss is minus it)
            row = {f"loss/{k}": -v if k == "entropy" else v for k, v in loss.items()}
            row |= {"ppo/learning_rate": stats.get("Optimizer/learning_rate"),
                    "ppo/action_std": stats.get("Model/mean_policy_std")}
            row |= {f"episode/{k}": v for k, v in vec.pop_episodes().items()}
            terrain = _terrain_stats(env)
            writer = runner.logger.writer
            if writer is not None:
                for k, v in terrain.items():
                    writer.add_scalar(k, v, it)
            metrics.write(json.dumps({"iteration": n, "env_steps": n * cfg.ppo.num_steps * env.num_envs,
                                      "wall_time": wall, **row, **terrain}) + "\n")
            metrics.flush()
            if it % cfg.train.save_interval == 0:  # rsl_rl writes model_<it>.pt right after this
                save_policy(runner, cfg, run_dir / POLICY, n, wall)
                keep = cfg.train.keep_policies
                if keep and it % keep == 0:  # named by its completed iterations, like its "iteration"
                    save_policy(runner, cfg, run_dir / "policies" / f"policy_{n}.pt", n, wall)

        runner.iteration_callbacks.append(after_iteration)
        try:
            todo = cfg.train.max_iterations - done
            if todo > 0:
                with out:
                    runner.learn(todo)
        finally:
            metrics.close()
        last = runner.current_learning_iteration
        n = done if last is None else last + 1
        save_policy(runner, cfg, run_dir / POLICY, n, wall0 + time.perf_counter() - t0)
    finally:
        env.close()
    print(f"checkpoint: {run_dir / f'model_{n - 1}.pt'}  policy: {run_dir / POLICY}")
    print(f"iterations={n} env_steps={n * cfg.ppo.num_steps * cfg.env.num_envs} "
          f"train_wall_s={wall0 + time.perf_counter() - t0:.0f}")
    return run_dir / POLICY
