"""The batched locomotion env: torch logic over (num_envs, ...) tensors on top of a physics backend."""

from __future__ import annotations

import contextlib
import functools
from dataclasses import dataclass

import torch

from sparsewalk.config import Config, ConfigError
from sparsewalk.env import observations as obs_mod
from sparsewalk.env.commands import sample_commands
from sparsewalk.env.rewards import compute_rewards, reward_table
from sparsewalk.env.state import RobotState
from sparsewalk.robots import lite3
from sparsewalk.sim import make_backend
from sparsewalk.utils.math import quat_rotate_inverse, roll_pitch_yaw


@dataclass
class StepResult:
    """What :meth:`LocomotionEnv.step` returns. All tensors are (N, ...)."""

    obs: dict[str, torch.Tensor]
    """'policy': (N, H1*45) noisy o_t history, oldest first (+ H^b, H^f with policy heightmaps); 'critic':
    (N, 45 + 7 [+ 661]) clean [o_t, s_t]; 'depth' (with the camera on): (N, H2, H, W) frames, oldest first."""
    reward: torch.Tensor
    terminated: torch.Tensor
    """Fall (torso contact, roll or pitch limit): no bootstrap."""
    truncated: torch.Tensor
    """Timeout, or the goal platform reached on a tile: bootstrap from ``final_critic_obs``."""
    final_critic_obs: torch.Tensor
    """Critic observation of the state reached by this step, before any reset."""
    episode: dict[str, torch.Tensor]
    """Per ended env: 'reward' sum, 'length' in steps, and 'rew_<term>' sums; empty tensors if none ended."""


FOOTHOLD_PIT = 0.15
"""Soft terrain: a foot over tile cells more than this below the nominal top z = 0 is over a pit [m]."""
TORSO_ROWS, TORSO_COLS = slice(5, 16), slice(6, 11)
"""The H^b cells under the torso (0.47 x 0.18 m, ``lite3.xml``): x = -0.25 ... 0.25 m, y = -0.1 ... 0.1 m."""


def resolve_device(want: str, physics_device: str) -> torch.device:
    """The env's torch device for ``--train.device`` ``want`` and the physics backend's device."""
    on_gpu = str(physics_device).startswith("cuda")
    if want == "cuda" and not on_gpu:
        raise ConfigError(f"--train.device cuda needs the physics on CUDA (--sim.backend warp on a GPU), but it "
                          f"runs on {physics_device!r}: allowed 'auto' or 'cpu'")
    if want not in ("auto", "cpu", "cuda"):
        raise ConfigError(f"unknown --train.device {want!r}: allowed 'auto', 'cpu', 'cuda'")
    return torch.device(physics_device) if on_gpu and want != "cpu" else torch.device("cpu")


def device_scope(device: torch.device):
    """``device`` as torch's default device for the tensors made inside (a no-op context on the CPU)."""
    return contextlib.nullcontext() if device.type == "cpu" else device


def on_device(method):
    """Run an env (or trainer) method with ``self.device`` as torch's default device, so that the tensors it
    makes live where its state does; a no-op on the CPU."""
    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        with device_scope(self.device):
            return method(self, *args, **kwargs)
    return wrapper


def to_device(tree, device: torch.device):
    """Every tensor of a nested dict/list (a saved state) moved to ``device``."""
    if isinstance(tree, torch.Tensor):
        return tree.to(device)
    if isinstance(tree, dict):
        return {k: to_device(v, device) for k, v in tree.items()}
    if isinstance(tree, (list, tuple)):
        return type(tree)(to_device(v, device) for v in tree)
    return tree


class LocomotionEnv:
    """Lite3 velocity tracking with the paper's observations, rewards, commands and randomisation.

    Every tensor lives on ``device`` (``--train.device``): the CPU, or the GPU that MuJoCo Warp steps on, whose
    state the env then reads in place."""

    def __init__(self, cfg: Config, seed: int = 0, cells: list[tuple[str, int]] | None = None) -> None:
        """``cells`` (a batched eval of many (type, level) cells): the pool holds only those cells,
        ``env.curriculum.variants`` tiles each, every cell drawn as the one-cell pool of ``env.terrain`` = its
        type and ``env.level`` = its level would draw it; the envs are split evenly over the cells in order
        (env i plays cell i // (N / len(cells))) and over each cell's tiles in turn, and keep their tile."""
        self.cfg = cfg
        self.cells = list(cells) if cells is not None else None
        ec = cfg.env
        self.num_envs = n = ec.num_envs
        self.dt = cfg.sim.control_dt
        self.device = torch.device("cpu")
        # Terrain: a pool of tile models (built on the host), then the physics, which decides the device.
        self.pool = self.terrain_mode = None
        self.need_heightmaps = ec.policy_heightmaps or ec.privileged_heightmaps
        if ec.terrain != "flat":
            from sparsewalk.config import TERRAIN_TYPES
            from sparsewalk.terrain.generators import resolve_type
            from sparsewalk.terrain.world import TerrainPool

            self.terrain_mode = mode = ec.terrain if ec.terrain == "mixed" else resolve_type(ec.terrain)
            types = TERRAIN_TYPES if mode == "mixed" else (mode,)
            levels = (ec.level,) if ec.level >= 0 else tuple(range(10))
            if self.cells is not None:
                if ec.terrain != "mixed" or ec.level >= 0 or not self.cells or n % len(self.cells):
                    raise ConfigError(f"a batched eval of {len(self.cells)} cells needs --env.terrain mixed, "
                                      f"--env.level -1 and a number of envs that is a multiple of the cells "
                                      f"(got terrain {ec.terrain!r}, level {ec.level}, {n} envs)")
                self.cells = [(resolve_type(t), int(lv)) for t, lv in self.cells]
            self.pool = TerrainPool(types, ec.terrain_cfg, cfg.sim, ec.curriculum.variants, seed, levels,
                                    cells=self.cells)
        elif self.need_heightmaps:
            raise ConfigError("heightmaps need a terrain: --env.terrain flat has none; allowed 'mixed' or a "
                              "tile type, or turn off --env.policy-heightmaps/--env.privileged-heightmaps")
        self.backend = make_backend(cfg.sim, n, self.pool.models[0] if self.pool is not None else None)
        self.device = resolve_device(cfg.train.device, getattr(self.backend, "device", "cpu"))
        if self.device.type != "cpu":
            self.backend.share_state()
            if self.pool is not None:
                self.pool.to(self.device)
        with device_scope(self.device):
            self._setup(seed)

    def _setup(self, seed: int) -> None:
        ec, n = self.cfg.env, self.num_envs
        self.gen = torch.Generator(self.device).manual_seed(seed)
        self.max_episode_steps = int(round(ec.termination.episode_s / self.dt))
        self.resample_steps = max(1, int(round(ec.commands.resample_s / self.dt)))
        rc = ec.randomization
        self.push_steps = int(round(rc.push_interval_s / self.dt)) if rc.enabled and rc.push_interval_s > 0 else 0

        self.default_pose = torch.tensor(lite3.DEFAULT_POSE)
        self.joint_lower = torch.tensor(lite3.JOINT_LOWER)
        self.joint_upper = torch.tensor(lite3.JOINT_UPPER)
        self.spawn_height = lite3.default_base_height() + 0.01
        self.obs_scales = obs_mod.proprio_scales(ec.obs)
        self.obs_noise = obs_mod.proprio_noise(ec.obs)
        self.rewards = reward_table(ec.rewards)
        self.history_len = ec.obs.history
        self.policy_obs_dim, self.critic_obs_dim = obs_mod.obs_dims(ec)
        self.num_actions = 12

        # The curricula and height lookups of the terrain pool, or a plain floor.
        self.curriculum = self.sampler = self.cell_of_env = None
        self.tile = torch.zeros(n, dtype=torch.long)
        self.spawn_xy = torch.zeros(n, 2)
        self.on_track = torch.zeros(n, dtype=torch.bool)
        """Envs whose episode started on a foothold of the sparse part (``curriculum.spawn_on_track``)."""
        if self.pool is not None:
            from sparsewalk.sensors.heightmap import HEIGHT_CLIP, HeightSampler
            from sparsewalk.terrain.curriculum import TerrainCurriculum

            self.curriculum = TerrainCurriculum(ec.curriculum, self.pool, n, self.terrain_mode, ec.level, self.gen)
            if self.cells is not None:  # env i: cell i // per, that cell's tiles in turn
                cur, per = self.curriculum, n // len(self.cells)
                j = torch.arange(n)
                self.cell_of_env = j // per  # (N,) each env's index in ``cells`` (None without cells)
                types = torch.tensor([cur.type_ids[t] for t, _ in self.cells])[self.cell_of_env]
                levels = torch.tensor([lv for _, lv in self.cells])[self.cell_of_env]
                cur.pin(cur.table[types, levels, (j % per) % ec.curriculum.variants])
            self.sampler = HeightSampler(self.pool.heights, self.pool.floor, ec.terrain_cfg.resolution,
                                         ec.terrain_cfg.tile_width, clip=(ec.obs.heightmap_floor, HEIGHT_CLIP[1]),
                                         pit_value=ec.obs.heightmap_pit_value)
        self.soft = torch.zeros(n, dtype=torch.bool)
        """Envs whose physics is soft terrain's flat ground this episode (``env.soft_terrain_iterations``)."""
        self.iteration = 0
        self.soft_model = None
        self.last_contact = torch.zeros(n, 4, dtype=torch.bool)
        self.touchdowns = torch.zeros(n)
        self.misses = torch.zeros(n)
        """Touchdowns and those over a pit in this episode (soft terrain's level curriculum)."""
        self.soft_types = None
        """(types,) bool: the pool's types that go soft in stage 1, when ``env.soft_terrain_types`` names some."""
        if self.pool is not None and ec.soft_terrain_iterations > 0:
            self.soft_model = self.pool.soft_model(self.cfg.sim)
            if ec.soft_terrain_types:
                self.soft_types = torch.tensor([t in ec.soft_terrain_types for t in self.pool.types])
        self.heightmaps: torch.Tensor | None = None
        self.depth = None
        if ec.depth.enabled:
            from sparsewalk.sensors.depth import DepthCamera, DepthStream

            caster = self.depth_caster()
            camera = DepthCamera(ec.depth, self.pool.layouts, self.pool.models[0])
            b = self.backend  # robot poses from the physics' own kinematics where the env shares its state
            own_poses = caster == "warp" and hasattr(b, "geom_poses") and not b.host_state
            poses = functools.partial(b.geom_poses, geom_ids=camera.geom_ids) if own_poses else None
            self.depth = DepthStream(ec.depth, camera, n, self.dt, self.gen, caster, poses)

        self.actions = torch.zeros(n, 12)
        self.action_delay = torch.zeros(n, dtype=torch.long)
        """Physics steps of each env's actuator delay (``randomization.action_delay_s``)."""
        self.last_actions = torch.zeros(n, 12)
        self.last_last_actions = torch.zeros(n, 12)
        self.last_dof_vel = torch.zeros(n, 12)
        self.commands = torch.zeros(n, 3)
        self.episode_length = torch.zeros(n, dtype=torch.long)
        self.episode_sums = {name: torch.zeros(n) for name in self.rewards}
        self.episode_reward = torch.zeros(n)
        self.history = torch.zeros(n, self.history_len, obs_mod.PROPRIO_DIM)
        self.state: RobotState | None = None

    def depth_caster(self) -> str:
        """The ray caster of the frames (``--env.depth.caster``) resolved for this env's device."""
        caster = self.cfg.env.depth.caster
        if caster == "auto":
            caster = "warp" if self.device.type == "cuda" else "numba"
        if caster == "numba" and self.device.type != "cpu":
            raise ConfigError(f"--env.depth.caster numba casts on the host, but the env runs on {self.device}: "
                              "allowed 'warp' or 'auto', or --train.device cpu")
        if caster == "warp":
            from sparsewalk.sim.mujoco_warp import _import_warp

            _import_warp("--env.depth.caster warp")
        return caster

    # -- public API -------------------------------------------------------------------------------
    @on_device
    def reset(self) -> dict[str, torch.Tensor]:
        """Reset every env; returns the first observations."""
        ids = torch.arange(self.num_envs)
        self._reset_envs(ids)
        self.state = self._read_state()
        self.state.foot_contact.zero_()
        if self.depth is not None:
            self.depth.reset(ids, self.tile, self.backend.qpos)
        return self._observe(ids)

    @on_device
    def step(self, actions: torch.Tensor) -> StepResult:
        """Apply actions (N, 12) for one control step (``decimation`` physics steps)."""
        ec = self.cfg.env
        self.last_last_actions = self.last_actions
        self.last_actions = self.actions
        self.actions = actions.detach().to(self.device, torch.float32).clamp(-ec.action_clip, ec.action_clip)
        targets = self.default_pose + lite3.ACTION_SCALE * self.actions
        if bool(self.action_delay.any()):  # the first `delay` physics steps still track the previous targets
            previous = self.default_pose + lite3.ACTION_SCALE * self.last_actions
            late = torch.arange(self.cfg.sim.decimation)[None, :] < self.action_delay[:, None]
            targets = torch.where(late[..., None], previous[:, None], targets[:, None])
        self.backend.step(targets)
        self.episode_length += 1

        s = self._read_state()
        if self.soft_model is not None and bool(self.soft.any()):  # nothing to count once stage 2 has begun
            self._foothold_misses(s)
        reward, terms = compute_rewards(s, ec.rewards, self.rewards, self.dt)
        terminated = self._terminated(s)
        truncated = (self.episode_length >= self.max_episode_steps) & ~terminated
        if self.pool is not None:  # the goal platform is reached: the episode ends without a fall
            goal = self.pool.sparse_end[self.tile] + ec.termination.goal_margin
            truncated |= (s.base_pos[:, 0] > goal) & ~terminated
        for name, value in terms.items():
            self.episode_sums[name] += value
        self.episode_reward += reward
        final_critic = self._critic_obs(s)
        self.last_dof_vel = s.dof_vel.clone()

        done = terminated | truncated
        ended = done.nonzero().squeeze(-1)
        episode = {
            "reward": self.episode_reward[ended].clone(),
            "length": self.episode_length[ended].clone(),
            **{f"rew_{k}": v[ended].clone() for k, v in self.episode_sums.items()},
        }

        # Commands on their timer and pushes, for envs that go on.
        alive = ~done
        resample = alive & (self.episode_length % self.resample_steps == 0)
        if resample.any():
            ids = resample.nonzero().squeeze(-1)
            self.commands[ids] = sample_commands(len(ids), ec.commands, self.gen)
        if self.push_steps:
            push = alive & (self.episode_length % self.push_steps == 0)
            if push.any():
                ids = push.nonzero().squeeze(-1)
                qvel = self.backend.qvel[ids].clone()
                v = ec.randomization.push_vel
                qvel[:, :2] = (torch.rand(len(ids), 2, generator=self.gen) * 2 - 1).double() * v
                self.backend.set_state(ids, self.backend.qpos[ids].clone(), qvel)

        if ec.commands.heading_gain > 0:  # steer forward commands back toward +x (a heading command)
            c = ec.commands
            steer = (-c.heading_gain * s.rpy[:, 2]).clamp(*c.ang_vel_yaw)  # yaw is already in (-pi, pi]
            self.commands[:, 2] = torch.where(alive & (self.commands[:, 0] > 0), steer, self.commands[:, 2])
        if len(ended):
            if self.curriculum is not None:
                self._update_curriculum(ended, s)
            self._reset_envs(ended)
            s = self._read_state(map_ids=ended)  # the other envs' heightmaps are those of this step already
            s.foot_contact[ended] = False
        if self.depth is not None:
            self.depth.reset(ended, self.tile, self.backend.qpos)
            self.depth.step(self.episode_length, self.tile, self.backend.qpos, done)
        self.state = s
        obs = self._observe(ended)
        return StepResult(obs, reward, terminated, truncated, final_critic, episode)

    def set_iteration(self, iteration: int) -> None:
        """Training progress T for the terrain progressive curriculum and the soft-terrain stage."""
        self.iteration = iteration
        if self.curriculum is not None:
            self.curriculum.set_iteration(iteration)

    @property
    def soft_stage(self) -> bool:
        """Whether episodes that start now run on soft terrain (stage 1)."""
        return self.soft_model is not None and self.iteration < self.cfg.env.soft_terrain_iterations

    # -- internals --------------------------------------------------------------------------------
    def _foothold_misses(self, s: RobotState) -> None:
        """Soft terrain: touchdowns whose foot is over a pit of the sparse tile (more than FOOTHOLD_PIT below the
        nominal top), counted for the reward and the level curriculum."""
        touchdown = s.foot_contact & ~self.last_contact
        self.last_contact = s.foot_contact.clone()
        h = self.sampler.heights(self.tile, s.foot_pos[..., :2])
        miss = touchdown & (h < -FOOTHOLD_PIT) & self.soft[:, None]
        s.foothold_miss = miss
        self.touchdowns += (touchdown & self.soft[:, None]).sum(-1)
        self.misses += miss.sum(-1)

    def _update_curriculum(self, ids: torch.Tensor, s: RobotState) -> None:
        ids = ids[~self.on_track[ids]]  # on-track starts do not move the level curriculum
        pool = self.pool
        tiles = self.tile[ids]
        distance = s.base_pos[ids, 0] - self.spawn_xy[ids, 0]
        commanded = self.commands[ids, 0] * self.cfg.env.termination.episode_s
        track = pool.sparse_end[tiles] - pool.sparse_start[tiles]
        miss = None
        if self.soft_model is not None:  # soft episodes: the share of touchdowns over pits; NaN for real tiles
            share = self.misses[ids] / self.touchdowns[ids].clamp(min=1)
            miss = torch.where(self.soft[ids], share, torch.full_like(share, float("nan")))
        self.curriculum.update_levels(ids, distance, commanded, track, miss)

    def _read_state(self, map_ids: torch.Tensor | None = None) -> RobotState:
        """The state of every env; ``map_ids``: only these envs moved since the heightmaps were last sampled
        (a reset), so only their rows are sampled again (the same values as sampling every env)."""
        b, lay = self.backend, self.backend.sensors
        # copies, also where the backend's state is float32 already (Warp): a later set_state or step must not
        # change a state that was read
        qpos = b.qpos.to(torch.float32, copy=True)
        qvel = b.qvel.to(torch.float32, copy=True)
        sens = b.sensordata.to(torch.float32, copy=True)
        quat = qpos[:, 3:7]
        n = self.num_envs
        gravity = quat_rotate_inverse(quat, torch.tensor([0.0, 0.0, -1.0]).expand(n, 3))
        dof_vel = qvel[:, 6:]
        # The contact sensor reports the force of the geom on the world; negate to get the force on the robot.
        foot_force = -sens[:, lay.foot_force].view(n, 4, 3)
        foot_pos = sens[:, lay.foot_pos].view(n, 4, 3)
        if self.pool is not None:
            feet_edge = self.pool.edges.penalty_at(self.tile, foot_pos[..., :2])
        else:
            feet_edge = torch.zeros(n, 4)
        rpy = roll_pitch_yaw(quat)
        if self.need_heightmaps:
            if map_ids is None or self.heightmaps is None:
                self.heightmaps = self.sampler.maps(self.tile, qpos[:, :3], rpy[:, 2], foot_pos[..., :2])
            else:
                i = map_ids
                self.heightmaps[i] = self.sampler.maps(self.tile[i], qpos[i, :3], rpy[i, 2], foot_pos[i, :, :2])
        return RobotState(
            base_pos=qpos[:, :3],
            base_quat=quat,
            lin_vel=quat_rotate_inverse(quat, qvel[:, :3]),
            ang_vel=qvel[:, 3:6],
            gravity=gravity,
            rpy=rpy,
            dof_pos=qpos[:, 7:],
            dof_vel=dof_vel,
            dof_acc=(dof_vel - self.last_dof_vel) / self.dt,
            torques=sens[:, lay.joint_torque],
            foot_force=foot_force,
            leg_force=-sens[:, lay.leg_force].view(n, 8, 3),
            torso_contact=sens[:, lay.torso_contact].squeeze(-1) > 0,
            commands=self.commands,
            actions=self.actions,
            last_actions=self.last_actions,
            last_last_actions=self.last_last_actions,
            default_pose=self.default_pose,
            foot_contact=foot_force[..., 2].abs() > self.cfg.env.contact_threshold,
            foot_pos=foot_pos,
            feet_edge=feet_edge,
            torso_clearance=self._torso_clearance() if "torso_clearance" in self.rewards else None,
        )

    def _torso_clearance(self) -> torch.Tensor | None:
        """(N,) base height above the highest terrain under the torso's footprint: minus the largest H^b value
        (h - z_base) over the cells within 0.25 m along and 0.1 m across the body; None without heightmaps."""
        if not self.need_heightmaps or self.heightmaps is None:
            return None
        from sparsewalk.sensors.heightmap import BODY_SHAPE

        hb = self.heightmaps[:, :BODY_SHAPE[0] * BODY_SHAPE[1]].view(-1, *BODY_SHAPE)
        return -hb[:, TORSO_ROWS, TORSO_COLS].amax(dim=(1, 2))

    def termination_causes(self, s: RobotState) -> dict[str, torch.Tensor]:
        """Each termination test that is on, by name: (N,) bool, True where it fires on the state ``s``."""
        tc = self.cfg.env.termination
        causes = {"roll": s.rpy[:, 0].abs() > tc.max_roll, "pitch": s.rpy[:, 1].abs() > tc.max_pitch}
        if tc.torso_contact:
            causes["torso_contact"] = s.torso_contact
        causes["base_height"] = s.base_pos[:, 2] < tc.min_base_height
        if tc.foot_in_pit > 0 and self.pool is not None:
            causes["foot_in_pit"] = (s.foot_pos[..., 2] < -tc.foot_in_pit).any(-1) & ~self.soft
        return causes

    def _terminated(self, s: RobotState) -> torch.Tensor:
        return torch.stack(list(self.termination_causes(s).values())).any(0)

    def _critic_obs(self, s: RobotState, clean: torch.Tensor | None = None) -> torch.Tensor:
        """[o_t, s_t] for the critic; ``clean`` is o_t when the caller has already computed it."""
        o = obs_mod.proprio(s, self.obs_scales, self.cfg.env.obs.clip) if clean is None else clean
        parts = [o, obs_mod.privileged(s, self.cfg.env.obs)]
        if self.cfg.env.privileged_heightmaps:
            parts.append(self.heightmaps)
        return torch.cat(parts, -1)

    def _observe(self, reset_ids: torch.Tensor) -> dict[str, torch.Tensor]:
        s = self.state
        clean = obs_mod.proprio(s, self.obs_scales, self.cfg.env.obs.clip)
        noisy = clean + (torch.rand(clean.shape, generator=self.gen) * 2 - 1) * self.obs_noise
        self.history = torch.cat([self.history[:, 1:], noisy[:, None]], dim=1)
        if len(reset_ids):
            self.history[reset_ids] = noisy[reset_ids, None].expand(-1, self.history_len, -1)
        policy = [self.history.reshape(self.num_envs, -1)]
        if self.cfg.env.policy_heightmaps:
            policy.append(self._actor_maps())
        obs = {"policy": torch.cat(policy, -1), "critic": self._critic_obs(s, clean)}
        if self.depth is not None:
            obs["depth"] = self.depth.frames.clone()
        return obs

    def _actor_maps(self) -> torch.Tensor:
        """The actor's H^b, H^f: the exact maps, or with ``env.obs.heightmap_shift`` p, those of a share p of the
        envs moved by one cell (drawn only when on: the random stream of other runs is unchanged)."""
        p = self.cfg.env.obs.heightmap_shift
        if p <= 0:
            return self.heightmaps
        from sparsewalk.sensors.heightmap import shift_maps

        n, g = self.num_envs, self.gen
        moved = torch.rand(n, generator=g) < p
        direction = torch.randint(0, 4, (n,), generator=g)
        return torch.where(moved[:, None], shift_maps(self.heightmaps, direction), self.heightmaps)

    def _reset_envs(self, ids: torch.Tensor) -> None:
        k = len(ids)
        rc = self.cfg.env.randomization
        g = self.gen

        def uniform(lo_hi: tuple[float, float], *shape: int) -> torch.Tensor:
            lo, hi = lo_hi
            return lo + (hi - lo) * torch.rand(*shape, generator=g)

        if rc.enabled:
            strength = uniform(rc.motor_strength, k, 12)
            params = {
                "friction": uniform(rc.friction, k),
                "added_mass": uniform(rc.added_mass, k),
                "com_offset": torch.stack([uniform(rc.com_x, k), uniform(rc.com_yz, k), uniform(rc.com_yz, k)], -1),
                "kp": lite3.KP * uniform(rc.kp_factor, k, 1) * strength,
                "kd": lite3.KD * uniform(rc.kd_factor, k, 1) * strength,
            }
            self.backend.set_params(ids, params)
            if rc.action_delay_s[1] > 0:  # drawn only when on: the random stream of other runs is unchanged
                self.action_delay[ids] = torch.round(uniform(rc.action_delay_s, k) / self.cfg.sim.dt).long()
            joint_scale = uniform(rc.init_joint_scale, k, 12)
            base_vel = uniform((-0.5, 0.5), k, 6)
        else:
            joint_scale = torch.ones(k, 12)
            base_vel = torch.zeros(k, 6)

        qpos = torch.zeros(k, self.backend.nq)
        if self.pool is not None:
            tiles = self.curriculum.sample_tiles(ids)
            soft = torch.full((k,), self.soft_stage, dtype=torch.bool)
            if self.soft_types is not None:  # env.soft_terrain_types: the other types keep their real tiles
                soft &= self.soft_types[self.pool.type_id[tiles]]
            changed = (tiles != self.tile[ids]) | (soft != self.soft[ids])
            to_tile, to_soft = changed & ~soft, changed & soft
            if to_tile.any():
                self.backend.set_models(ids[to_tile], [self.pool.models[int(t)] for t in tiles[to_tile]])
            if to_soft.any():
                self.backend.set_models(ids[to_soft], [self.soft_model] * int(to_soft.sum()))
            self.soft[ids] = soft
            self.last_contact[ids] = False
            self.touchdowns[ids] = 0.0
            self.misses[ids] = 0.0
            self.tile[ids] = tiles
            self.spawn_xy[ids] = self.pool.spawn[tiles]
            jitter = self.cfg.env.curriculum.spawn_y_jitter
            if jitter > 0:  # drawn only when on: the random stream of other runs is unchanged
                self.spawn_xy[ids, 1] += (torch.rand(k, generator=g) * 2 - 1) * jitter
            qpos[:, :2] = self.spawn_xy[ids]
            qpos[:, 2] = self.spawn_height
            p_track = self.cfg.env.curriculum.spawn_on_track
            on_track = torch.rand(k, generator=g) < p_track if p_track > 0 else torch.zeros(k, dtype=torch.bool)
            self.on_track[ids] = on_track
            if on_track.any():
                j = on_track.nonzero().squeeze(-1)
                t = tiles[j]
                pick = (torch.rand(len(j), generator=g) * self.pool.num_footholds[t]).long()
                hold = self.pool.footholds[t, pick]
                self.spawn_xy[ids[j]] = hold[:, :2]
                qpos[j, :2] = hold[:, :2]
                qpos[j, 2] = torch.where(soft[j], 0.0, hold[:, 2]) + self.spawn_height  # soft ground is at 0
        else:
            qpos[:, 2] = self.spawn_height
        qpos[:, 3] = 1.0
        qpos[:, 7:] = torch.maximum(torch.minimum(self.default_pose * joint_scale, self.joint_upper), self.joint_lower)
        qvel = torch.zeros(k, self.backend.nv)
        qvel[:, :6] = base_vel
        self.backend.set_state(ids, qpos, qvel)

        self.commands[ids] = sample_commands(k, self.cfg.env.commands, g)
        self.actions[ids] = 0.0
        self.last_actions[ids] = 0.0
        self.last_last_actions[ids] = 0.0
        self.last_dof_vel[ids] = 0.0
        self.episode_length[ids] = 0
        self.episode_reward[ids] = 0.0
        for v in self.episode_sums.values():
            v[ids] = 0.0

    # -- checkpointing ----------------------------------------------------------------------------
    def state_dict(self) -> dict:
        """Everything needed to continue the rollout exactly."""
        return {
            "backend": self.backend.state_dict(),
            "gen": self.gen.get_state(),
            "actions": self.actions.clone(),
            "action_delay": self.action_delay.clone(),
            "last_actions": self.last_actions.clone(),
            "last_last_actions": self.last_last_actions.clone(),
            "last_dof_vel": self.last_dof_vel.clone(),
            "commands": self.commands.clone(),
            "episode_length": self.episode_length.clone(),
            "episode_reward": self.episode_reward.clone(),
            "episode_sums": {k: v.clone() for k, v in self.episode_sums.items()},
            "history": self.history.clone(),
            "tile": self.tile.clone(),
            "pool_size": len(self.pool) if self.pool is not None else 0,
            "spawn_xy": self.spawn_xy.clone(),
            "on_track": self.on_track.clone(),
            "soft": {"soft": self.soft.clone(), "last_contact": self.last_contact.clone(),
                     "touchdowns": self.touchdowns.clone(), "misses": self.misses.clone(), "iteration": self.iteration},
            "curriculum": self.curriculum.state_dict() if self.curriculum is not None else None,
            "depth": self.depth.state_dict() if self.depth is not None else None,
            "device": self.device.type,
        }

    @on_device
    def load_state_dict(self, st: dict, new_pool: bool = False) -> bool:
        """Continue from :meth:`state_dict`; returns whether the episodes continue exactly.

        With ``new_pool`` (the run saved ``st`` with another ``--env.curriculum.variants``; older states do not
        record their pool's size), or when the saved pool's size differs from this env's, the saved tile
        indices name other tiles: only the curriculum (every env's level on each type, the failure counts) and
        the random stream carry over, and the caller must :meth:`reset` the env, which starts every episode
        afresh on a tile of this pool at the env's saved level."""
        st = {k: v if k == "gen" else to_device(v, self.device) for k, v in st.items()}
        if st["actions"].shape[0] != self.num_envs:
            raise ValueError(
                f"env state has {st['actions'].shape[0]} envs, this env has {self.num_envs}: "
                "resume with the same --env.num-envs"
            )
        if self.pool is not None and (new_pool or st.get("pool_size", len(self.pool)) != len(self.pool)):
            self.curriculum.load_state_dict(st["curriculum"])
            self.iteration = st["soft"]["iteration"] if "soft" in st else self.iteration
            self.gen.set_state(st["gen"])
            return False
        if self.pool is not None:
            self.tile = st["tile"].clone()
            self.spawn_xy = st["spawn_xy"].clone()
            self.on_track = st.get("on_track", torch.zeros(self.num_envs, dtype=torch.bool)).clone()
            if "soft" in st:
                so = st["soft"]
                self.soft, self.last_contact = so["soft"].clone(), so["last_contact"].clone()
                self.touchdowns, self.misses, self.iteration = so["touchdowns"].clone(), so["misses"].clone(), so["iteration"]
            self.backend.set_models(torch.arange(self.num_envs),
                                    [self.soft_model if bool(self.soft[i]) else self.pool.models[int(t)]
                                     for i, t in enumerate(self.tile.tolist())])
            self.curriculum.load_state_dict(st["curriculum"])
        self.backend.load_state_dict(st["backend"])
        self.gen.set_state(st["gen"])
        for k in ("actions", "last_actions", "last_last_actions", "last_dof_vel", "commands", "episode_length",
                  "episode_reward", "history"):
            setattr(self, k, st[k].clone())
        self.action_delay = st.get("action_delay", torch.zeros(self.num_envs, dtype=torch.long)).clone()
        saved = st["episode_sums"]
        self.episode_sums = {k: saved[k].clone() if k in saved else torch.zeros(self.num_envs) for k in self.rewards}
        if self.depth is not None and st.get("depth") is not None:
            self.depth.load_state_dict(st["depth"])
        self.state = self._read_state()
        return True

    def close(self) -> None:
        self.backend.close()
