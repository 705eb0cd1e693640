"""Load a trained policy from a checkpoint for eval, play and export."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import torch

from sparsewalk.algo.actor_critic import ActorCritic, actor_critic_for
from sparsewalk.config import Config, ConfigError, get_preset
from sparsewalk.train import checkpoint as ckpt


def load_policy(path: str | Path, preset: str | None = None) -> tuple[ActorCritic, Config, dict]:
    """Return (policy in eval mode, the checkpoint's config, the raw payload).

    If ``preset`` is given, the checkpoint must have been trained with it (architecture fields included).
    """
    payload = ckpt.load(path)
    cfg: Config = payload["config_obj"]
    # evals, play and export run the policy on the host: so do their envs, whatever device it trained on
    # evals, play and export run on the host and on the real tiles (no soft-terrain stage)
    cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, device="cpu"),
                              env=dataclasses.replace(cfg.env, soft_terrain_iterations=0))
    if preset is not None:
        get_preset(preset)  # unknown names fail here, listing the allowed ones
        if preset != cfg.preset:
            raise ckpt.CheckpointError(
                f"checkpoint {path} was trained with preset {cfg.preset!r}, not the requested {preset!r}: "
                f"pass --preset {cfg.preset} or a checkpoint of {preset!r}"
            )
    from sparsewalk.env.observations import obs_dims

    actor_dim, critic_dim = obs_dims(cfg.env)
    if cfg.model.kind == "paper":
        from sparsewalk.models.paper import PaperPolicy

        policy = PaperPolicy.from_config(cfg)
    else:
        policy = actor_critic_for(cfg, actor_dim, critic_dim)
    try:
        policy.load_state_dict(payload["policy"])
    except (RuntimeError, KeyError) as e:
        raise ckpt.CheckpointError(f"checkpoint {path} does not match the {cfg.preset!r} architecture: {e}") from None
    policy.eval()
    return policy, cfg, payload


class Actor:
    """obs dict -> deterministic actions (N, 12) without gradients. For the paper's model it carries the
    recurrent state: call :meth:`done` with the envs whose episode ended after every env step.
    ``last_map`` is the reconstruction (N, 33, 17) of the last call, or None."""

    def __init__(self, policy, gt_map: bool = False) -> None:
        self.policy = policy
        self.recurrent = not isinstance(policy, ActorCritic)
        self.gt_map = gt_map
        self.state: dict[str, torch.Tensor] | None = None
        self.last_map: torch.Tensor | None = None

    @torch.no_grad()
    def __call__(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        if not self.recurrent:
            return self.policy.action_mean(obs["policy"])
        from sparsewalk.algo.paper_ppo import targets_from_critic

        n = obs["policy"].shape[0]
        if self.state is None:
            self.state = self.policy.initial_state(n)
        gt = targets_from_critic(obs["critic"])["hb"] if self.policy.source == "ground_truth" or self.gt_map else None
        use_gt = torch.ones(n, dtype=torch.bool) if self.gt_map else None
        out = self.policy.step(obs["policy"], obs.get("depth"), self.state, gt_map=gt, use_gt=use_gt)
        self.state = out["state"]
        self.last_map = out["refined"]
        return out["mean"]

    def reset(self) -> None:
        """Forget the recurrent state (a new env, possibly of another size)."""
        self.state = None
        self.last_map = None

    def done(self, ended: torch.Tensor) -> None:
        """Zero the recurrent state of envs whose episode ended (bool (N,) or indices)."""
        if self.state is not None:
            for v in self.state.values():
                v[ended] = 0.0


def foot_patches(hb: torch.Tensor, feet: torch.Tensor) -> torch.Tensor:
    """H^f (N, 4, 5, 5) read off body maps ``hb`` (N, 33, 17) by bilinear interpolation: each foot's 5 x 5 patch
    (:func:`~sparsewalk.sensors.heightmap.foot_points`) around ``feet`` (N, 4, 2), the feet's xy in the robot's
    yaw-aligned frame relative to the base [m]. Points beyond the map read its border."""
    from sparsewalk.sensors.heightmap import BODY_RES, BODY_SHAPE, BODY_X, BODY_Y, FOOT_SHAPE, foot_points

    n = hb.shape[0]
    pts = feet[:, :, None, :] + foot_points()[None, None]  # (N, 4, 25, 2) yaw frame
    rows = (pts[..., 0] - BODY_X[0]) / BODY_RES  # fractional H^b indices
    cols = (pts[..., 1] - BODY_Y[0]) / BODY_RES
    grid = torch.stack([cols / (BODY_SHAPE[1] - 1), rows / (BODY_SHAPE[0] - 1)], -1) * 2 - 1  # (x = cols, y = rows)
    out = torch.nn.functional.grid_sample(hb[:, None], grid.view(n, 4 * 25, 1, 2), mode="bilinear",
                                          padding_mode="border", align_corners=True)
    return out.view(n, 4, *FOOT_SHAPE)


class GraftActor(Actor):
    """A diagnostic depth policy: the student's T-RCr maps the terrain, and a teacher's actor (an ``hmap_gt`` MLP)
    acts on that map, H^b the reconstruction itself and H^f read off it around the feet (:func:`foot_patches`),
    read with the teacher's view of the pits (``ViewedTeacher``). It answers whether the student's map would carry
    a better actor than its own. The feet's place relative to the base is the one thing it takes from the
    simulator (:meth:`bind`); on a robot the leg kinematics and the IMU's roll and pitch give it.

    ``floor`` (h(p) - z_base [m], None: off) reads every reconstructed cell below it as ``pit_value``, the teacher's
    lowest map value (:func:`graft_actor` sets both): a floor above the teacher's own (its
    ``env.obs.heightmap_floor``) keeps a pit that the reconstruction reads too shallow from looking like a low
    foothold to an actor that saw every pit at one depth (docs/model.md, "Session 41")."""

    def __init__(self, student, teacher, floor: float | None = None, pit_value: float | None = None) -> None:
        super().__init__(student)
        self.teacher = teacher
        self.env = None
        self.floor, self.pit_value = floor, pit_value

    def bind(self, env) -> None:
        """The env whose robots it drives (for the feet's place): :func:`~sparsewalk.eval.crossing._cross`."""
        self.env = env

    def feet(self) -> torch.Tensor:
        """(N, 4, 2) the feet's xy relative to the base in the robot's yaw-aligned frame [m]."""
        s = self.env.state
        yaw = s.rpy[:, 2]
        rel = s.foot_pos[..., :2] - s.base_pos[:, None, :2]
        c, sn = torch.cos(yaw)[:, None], torch.sin(yaw)[:, None]
        return torch.stack([c * rel[..., 0] + sn * rel[..., 1], -sn * rel[..., 0] + c * rel[..., 1]], -1)

    def maps(self, obs: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """(H^b (N, 33, 17), H^f (N, 4, 5, 5)) the teacher acts on: the reconstruction and H^f read off it (a
        what-if subclass puts other maps here: scripts/map_band_swap.py)."""
        hb = self.last_map
        if self.floor is not None:
            from sparsewalk.sensors.heightmap import coarser_view

            hb = coarser_view(hb, self.floor, self.pit_value)
        return hb, foot_patches(hb, self.feet())

    @torch.no_grad()
    def __call__(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        if self.env is None:
            raise RuntimeError("GraftActor needs bind(env) before its first step (it reads the feet's place)")
        super().__call__(obs)  # the student's step: its recurrent state and its map (last_map)
        hb, hf = self.maps(obs)
        n = hb.shape[0]
        return self.teacher.action_mean(torch.cat([obs["policy"], hb.reshape(n, -1), hf.reshape(n, -1)], -1))


def graft_actor(student, cfg: Config, teacher, floor: float | None = None) -> GraftActor:
    """:class:`GraftActor` of the student ``student`` (config ``cfg``) and the ``hmap_gt`` teacher ``teacher``: the
    path of its checkpoint, or the teacher :func:`~sparsewalk.train.trainer.teacher_for` already loaded for ``cfg``;
    ``floor`` its pair floor. A :class:`~sparsewalk.train.checkpoint.CheckpointError` says what does not fit."""
    from sparsewalk.env.observations import obs_dims
    from sparsewalk.train.trainer import teacher_for

    if isinstance(student, ActorCritic) or student.trcr is None:
        raise ckpt.CheckpointError("the teacher-actor diagnostic needs a student with a terrain reconstructor (a "
                                   "paper model with --model.map-source reconstruction)")
    if isinstance(teacher, (str, Path)):
        teacher = teacher_for(str(teacher), cfg, obs_dims(cfg.env)[0])
    if floor is None:
        return GraftActor(student, teacher)
    # the teacher's view of the pits: a ViewedTeacher's own, else the student's (the same)
    own, pit = getattr(teacher, "floor", cfg.env.obs.heightmap_floor), getattr(
        teacher, "pit_value", cfg.env.obs.heightmap_pit_value)
    if not own <= floor < 0:
        raise ConfigError(f"invalid pair floor {floor} m: allowed from the teacher's own floor ({own} m, its "
                          "env.obs.heightmap_floor) up to 0 m")
    return GraftActor(student, teacher, floor, own if pit is None else pit)


def deterministic_actor(policy, gt_map: bool = False) -> Actor:
    """The :class:`Actor` of a loaded policy (either model kind). ``gt_map`` (a diagnostic for a policy with a
    reconstructor) feeds its estimator the ground-truth H^b instead of the reconstruction, as AdaSmpl does in
    training; the reconstruction still runs, so its error is still measured."""
    if gt_map and (isinstance(policy, ActorCritic) or policy.trcr is None):
        raise ValueError("the ground-truth-map diagnostic needs a policy with a terrain reconstructor (a paper "
                         "model with --model.map-source reconstruction)")
    return Actor(policy, gt_map=gt_map)
