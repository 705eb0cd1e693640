"""Velocity-tracking evaluation on flat ground: vx error, yaw-rate error and fall rate.

Every env runs exactly one episode (the first one; the auto-resets after it are ignored). Tracking errors
are averaged over the control steps of live robots, leaving out the first ``settle_s`` seconds after each
command change (the episode start counts as one), because a robot cannot reach a new speed at once.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

import torch
from tqdm import tqdm

from sparsewalk.config import Config, ConfigError
from sparsewalk.env import LocomotionEnv
from sparsewalk.eval.matrix import report_paths


@dataclass(frozen=True, kw_only=True)
class LocomotionReport:
    episodes: int
    episode_s: float
    vx_err: float
    """Mean |vx - cmd| [m/s] over forward commands in [min_forward, max]."""
    yaw_err: float
    """Mean |wz - cmd| [rad/s] over turning commands (vx command 0)."""
    fall_rate: float
    """Share of episodes that ended in a termination (fall) before the timeout."""
    forward_samples: int
    turning_samples: int
    settle_s: float
    randomize: bool
    noise: bool
    seed: int
    checkpoint: str
    iteration: int
    env_steps: int

    def last_line(self) -> str:
        return f"vx_err={self.vx_err:.4f} yaw_err={self.yaw_err:.4f} fall_rate={self.fall_rate:.4f}"

    def markdown(self) -> str:
        return "\n".join([
            f"# Eval report: `{self.checkpoint}`",
            "",
            f"Flat-ground velocity tracking, {self.episodes} episodes of {self.episode_s:.0f} s, seed {self.seed}, "
            f"domain randomisation {'on' if self.randomize else 'off'}, observation noise {'on' if self.noise else 'off'}, "
            f"first {self.settle_s:.1f} s after each command change left out. "
            f"Checkpoint iteration {self.iteration}, {self.env_steps:,} training env steps.",
            "",
            "| metric | value | goal |",
            "| --- | --- | --- |",
            f"| mean \\|vx - cmd\\| (forward cmds 0.3-1.5 m/s) | {self.vx_err:.4f} m/s | <= 0.15 |",
            f"| mean \\|wz - cmd\\| (turning cmds) | {self.yaw_err:.4f} rad/s | <= 0.2 |",
            f"| fall rate | {self.fall_rate:.4f} | <= 0.02 |",
            "",
            f"Samples: {self.forward_samples:,} forward-command steps, {self.turning_samples:,} turning-command steps.",
            "",
        ])


def eval_config(cfg: Config, episodes: int, randomize: bool, noise: bool) -> Config:
    env = cfg.env
    if env.policy_heightmaps:
        raise ConfigError(
            f"preset {cfg.preset!r} sees terrain heightmaps; a 20 s flat-ground episode would run off a tile. "
            "Evaluate it with the crossing eval instead: --terrain TYPE --level L"
        )
    return dataclasses.replace(
        cfg,
        env=dataclasses.replace(
            env,
            num_envs=episodes,
            terrain="flat",
            privileged_heightmaps=False,
            obs=dataclasses.replace(env.obs, noise=noise),
            randomization=dataclasses.replace(env.randomization, enabled=randomize),
        ),
    )


@torch.no_grad()
def evaluate_locomotion(act, cfg: Config, *, episodes: int = 256, seed: int = 1, settle_s: float = 1.0,
                        randomize: bool = False, noise: bool = True, progress: bool = True,
                        checkpoint: str = "", iteration: int = 0, env_steps: int = 0) -> LocomotionReport:
    ecfg = eval_config(cfg, episodes, randomize, noise)
    env = LocomotionEnv(ecfg, seed=seed)
    if hasattr(act, "reset"):
        act.reset()
    obs = env.reset()
    n, steps = env.num_envs, env.max_episode_steps
    settle = int(round(settle_s / env.dt))
    live = torch.ones(n, dtype=torch.bool)
    fell = torch.zeros(n, dtype=torch.bool)
    since_change = torch.zeros(n, dtype=torch.long)
    vx_sum = yaw_sum = 0.0
    vx_count = yaw_count = 0
    lo = ecfg.env.commands.min_forward
    hi = ecfg.env.commands.lin_vel_x[1]
    for _ in tqdm(range(steps), desc="eval", unit="step", disable=not progress, leave=False):
        cmd = env.commands.clone()
        res = env.step(act(obs))
        if hasattr(act, "done"):
            act.done(res.terminated | res.truncated)
        s = env.state
        # Steps of robots still in their first episode; the reached state is measured before any reset.
        counted = live & ~(res.terminated | res.truncated) & (since_change >= settle)
        fwd = counted & (cmd[:, 0] >= lo) & (cmd[:, 0] <= hi)
        turn = counted & (cmd[:, 0] == 0)
        vx_sum += (s.lin_vel[:, 0] - cmd[:, 0]).abs()[fwd].sum().item()
        vx_count += int(fwd.sum())
        yaw_sum += (s.ang_vel[:, 2] - cmd[:, 2]).abs()[turn].sum().item()
        yaw_count += int(turn.sum())
        fell |= live & res.terminated
        live &= ~(res.terminated | res.truncated)
        changed = (env.commands != cmd).any(-1)
        since_change = torch.where(changed, torch.zeros_like(since_change), since_change + 1)
        obs = res.obs
    env.close()
    return LocomotionReport(
        episodes=n, episode_s=steps * env.dt, vx_err=vx_sum / max(vx_count, 1), yaw_err=yaw_sum / max(yaw_count, 1),
        fall_rate=float(fell.float().mean()), forward_samples=vx_count, turning_samples=yaw_count, settle_s=settle_s,
        randomize=randomize, noise=noise, seed=seed, checkpoint=checkpoint, iteration=iteration, env_steps=env_steps,
    )


def write_report(report: LocomotionReport, out_prefix: Path) -> tuple[Path, Path]:
    out_prefix.parent.mkdir(parents=True, exist_ok=True)
    jp, mp = report_paths(out_prefix)
    jp.write_text(json.dumps(dataclasses.asdict(report), indent=2) + "\n")
    mp.write_text(report.markdown())
    return jp, mp
