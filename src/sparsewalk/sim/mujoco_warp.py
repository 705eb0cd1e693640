"""MuJoCo Warp backend: the same MJCF and env logic, all envs as Warp "worlds" on a GPU (or, for tests,
on Warp's CPU device).

State is exposed through zero-copy ``wp.to_torch`` views of the Warp arrays: the env reads them in place
when it runs on the backend's device (``--train.device auto`` on a GPU, and Warp's CPU device), else it
reads host copies refreshed after every step (``--train.device cpu`` with the physics on a GPU). The per-env physical
parameters and the terrain tile of each env live in batched model fields (``put_model(batch_sizes=...)``):
geom positions, sizes, bounding boxes and friction, the torso mass and centre of mass, and the actuator
gains, so moving an env to another tile writes a few rows instead of recompiling. On CUDA the
``decimation`` physics steps of a control step are replayed from a captured graph.
"""

from __future__ import annotations

import mujoco
import torch

from sparsewalk.config import ConfigError, SimConfig
from sparsewalk.robots import lite3
from sparsewalk.sim.mujoco_cpu import load_model, sensor_layout

TILE_FIELDS = ("geom_pos", "geom_size", "geom_aabb", "geom_rbound")
"""The model fields that differ between terrain tiles (written per world by :meth:`MujocoWarpBackend.set_models`)."""
BATCHED = ("geom_pos", "geom_size", "geom_aabb", "geom_rbound", "geom_friction", "body_mass", "body_ipos",
           "actuator_gainprm", "actuator_biasprm")


def _import_warp(what: str = "--sim.backend warp"):
    try:
        import mujoco_warp as mjw
        import warp as wp
    except ImportError as e:
        raise ConfigError(f"{what} needs MuJoCo Warp ({e.name} is missing): install it with "
                          "`pip install 'sparsewalk[gpu]'` (mujoco-warp, warp-lang)") from None
    quiet_warp(wp)
    return wp, mjw


def quiet_warp(wp) -> None:
    """No banner and no per-module compile/load lines (Warp >= 1.10 logs those at INFO level)."""
    wp.config.quiet = True
    if hasattr(wp, "LOG_WARNING"):
        wp.config.log_level = wp.LOG_WARNING


def pick_device(cfg: SimConfig, wp) -> str:
    if cfg.warp_device == "cpu":
        return "cpu"
    count = wp.get_cuda_device_count()
    if count > 0:  # one GPU per torchrun rank
        from sparsewalk.train.distributed import local_rank

        return f"cuda:{local_rank() % count}"
    if cfg.warp_device == "cuda":
        raise ConfigError("--sim.warp-device cuda: no CUDA device found; allowed 'auto' (falls back to Warp's "
                          "CPU device when --sim.warp-cpu-fallback) or 'cpu'")
    if not cfg.warp_cpu_fallback:
        raise ConfigError("--sim.backend warp found no GPU and --sim.no-warp-cpu-fallback refuses Warp's CPU "
                          "device; use --sim.backend mujoco on CPU")
    return "cpu"


class MujocoWarpBackend:
    """The :class:`~sparsewalk.sim.backend.PhysicsBackend` on MuJoCo Warp; tensors live on the Warp device."""

    def __init__(self, cfg: SimConfig, num_envs: int, template: mujoco.MjModel | None = None) -> None:
        wp, mjw = _import_warp()
        self.wp, self.mjw, self.cfg = wp, mjw, cfg
        self.device = pick_device(cfg, wp)
        m = template if template is not None else load_model(cfg)
        self.base_model = m
        self.num_envs, self.nq, self.nv, self.nu = num_envs, m.nq, m.nv, m.nu
        self.sensors = sensor_layout(m)
        data = mujoco.MjData(m)
        mujoco.mj_forward(m, data)
        with wp.ScopedDevice(self.device):
            self.mw = mjw.put_model(m, batch_sizes={k: num_envs for k in BATCHED})
            self.dw = mjw.put_data(m, data, nworld=num_envs, nconmax=cfg.warp_nconmax, njmax=cfg.warp_njmax)
        t = wp.to_torch
        d, mw = self.dw, self.mw
        self._qpos, self._qvel = t(d.qpos), t(d.qvel)
        # The targets of each physics step of a control step, copied into d.ctrl before that step (inside
        # the CUDA graph too): an actuator delay holds the previous targets for the first few.
        self._ctrl_steps_wp = wp.zeros((cfg.decimation, num_envs, m.nu), dtype=d.ctrl.dtype, device=self.device)
        self._ctrl_steps = t(self._ctrl_steps_wp)
        self._sens = t(d.sensordata)
        self._warm = t(d.qacc_warmstart)
        self._time = t(d.time)
        self._geom = {k: t(getattr(mw, k)) for k in (*TILE_FIELDS, "geom_friction")}
        self._body_mass, self._body_ipos = t(mw.body_mass), t(mw.body_ipos)
        self._gain, self._bias = t(mw.actuator_gainprm), t(mw.actuator_biasprm)
        self._torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, lite3.TORSO_BODY)
        self._nominal_mass = float(m.body_mass[self._torso])
        self._nominal_ipos = torch.tensor(m.body_ipos[self._torso], dtype=self._body_ipos.dtype)
        self._friction = torch.full((num_envs,), float(m.geom_friction[0, 0]), device=self._qpos.device)
        self._graph = None
        self._tile_geoms: dict[int, tuple] = {}
        self._kinematics_fresh = False
        self._geom_key: tuple[int, ...] | None = None  # the geoms geom_poses() selects, and their index tensor
        self._geom_sel: torch.Tensor | None = None
        self.host_state = self.device != "cpu"
        """The state properties are host copies (True on a GPU until :meth:`share_state`)."""
        self._refresh()

    def _torch_done(self) -> None:
        """Wait for torch's writes into the shared arrays (torch and Warp use their own CUDA streams)."""
        if self.device.startswith("cuda"):
            torch.cuda.synchronize(self.device)

    def share_state(self) -> None:
        """Expose the state as the zero-copy device tensors themselves (the env runs on this device)."""
        self.host_state = False
        self._host = {}

    # -- state ------------------------------------------------------------------------------------
    # The state tensors are the zero-copy views themselves, or host copies refreshed after every step and
    # reset when the env runs on the CPU and the physics on a GPU (``host_state``).
    def _refresh(self) -> None:
        self._kinematics_fresh = False
        if self.host_state:
            self._host = {"qpos": self._qpos.cpu(), "qvel": self._qvel.cpu(), "sens": self._sens.cpu()}

    @property
    def qpos(self) -> torch.Tensor:
        return self._host["qpos"] if self.host_state else self._qpos

    @property
    def qvel(self) -> torch.Tensor:
        return self._host["qvel"] if self.host_state else self._qvel

    @property
    def sensordata(self) -> torch.Tensor:
        return self._host["sens"] if self.host_state else self._sens

    def geom_poses(self, env_ids: torch.Tensor, geom_ids) -> tuple[torch.Tensor, torch.Tensor]:
        """World positions (K, G, 3) and rotation matrices (K, G, 3, 3) of geoms ``geom_ids`` of envs
        ``env_ids`` at the current state (forward kinematics on the device, once per state), for the depth
        ray caster."""
        if not self._kinematics_fresh:
            self._torch_done()
            with self.wp.ScopedDevice(self.device):
                self.mjw.kinematics(self.mw, self.dw)
                self.wp.synchronize_device()
            self._kinematics_fresh = True
        key = tuple(int(g) for g in geom_ids)
        if self._geom_key != key:
            self._geom_key, self._geom_sel = key, torch.as_tensor(key, dtype=torch.long, device=self._qpos.device)
        ids = env_ids.to(self._qpos.device)
        xpos = self.wp.to_torch(self.dw.geom_xpos)[ids][:, self._geom_sel]
        if hasattr(self.dw, "geom_xmat"):  # mujoco-warp < 4.1
            xmat = self.wp.to_torch(self.dw.geom_xmat)[ids][:, self._geom_sel].reshape(len(ids), len(key), 3, 3)
        else:  # mujoco-warp 4.1 keeps the geom orientations as quaternions (w, x, y, z)
            from sparsewalk.sensors.depth import quat_to_mat

            xmat = quat_to_mat(self.wp.to_torch(self.dw.geom_xquat)[ids][:, self._geom_sel])
        return xpos, xmat

    def set_state(self, env_ids: torch.Tensor, qpos: torch.Tensor, qvel: torch.Tensor) -> None:
        ids = env_ids.to(self._qpos.device)
        self._qpos[ids] = qpos.to(self._qpos)
        self._qvel[ids] = qvel.to(self._qvel)
        self._warm[ids] = 0.0
        self._refresh()

    def _steps(self) -> None:
        for i in range(self.cfg.decimation):
            self.wp.copy(self.dw.ctrl, self._ctrl_steps_wp[i])
            self.mjw.step(self.mw, self.dw)

    def step(self, targets: torch.Tensor) -> None:
        t = targets.detach().to(self._ctrl_steps)
        self._ctrl_steps[:] = t.transpose(0, 1) if t.ndim == 3 else t[None]
        wp = self.wp
        self._torch_done()
        with wp.ScopedDevice(self.device):
            if self.device.startswith("cuda") and self.cfg.warp_graph:
                if self._graph is None:
                    self._steps()  # compile outside the capture
                    with wp.ScopedCapture() as cap:
                        self._steps()
                    self._graph = cap.graph
                wp.capture_launch(self._graph)
            else:
                self._steps()
            wp.synchronize()
        self._refresh()

    # -- parameters -------------------------------------------------------------------------------
    def set_params(self, env_ids: torch.Tensor, params: dict[str, torch.Tensor]) -> None:
        allowed = {"friction", "added_mass", "com_offset", "kp", "kd"}
        ids = env_ids.to(self._qpos.device)
        for key, v in params.items():
            if key not in allowed:
                raise KeyError(f"unknown physics parameter {key!r}: allowed {sorted(allowed)}")
            v = v.detach().to(self._qpos.device)
            if key == "friction":
                self._friction[ids] = v.to(self._friction)
                self._write_friction(ids)
            elif key == "added_mass":
                self._body_mass[ids, self._torso] = (self._nominal_mass + v).to(self._body_mass)
            elif key == "com_offset":
                self._body_ipos[ids, self._torso] = (self._nominal_ipos.to(v.device) + v).to(self._body_ipos)
            elif key == "kp":
                self._gain[ids, :, 0] = v.to(self._gain)
                self._bias[ids, :, 1] = -v.to(self._bias)
            elif key == "kd":
                self._bias[ids, :, 2] = -v.to(self._bias)

    def set_models(self, env_ids: torch.Tensor, models: list) -> None:
        """Write each env's tile geometry (positions, sizes, bounding boxes) into its world's rows."""
        if len(models) == 0:
            return
        by_model: dict[int, list[int]] = {}
        keep = {}
        for i, model in zip(env_ids.tolist(), models):
            by_model.setdefault(id(model), []).append(i)
            keep[id(model)] = model
        for key, rows in by_model.items():
            model = keep[key]
            if model.ngeom != self.base_model.ngeom:
                raise ValueError(f"tile model has {model.ngeom} geoms, the backend {self.base_model.ngeom}: every "
                                 "tile must be padded to the same geom count")
            ids = torch.tensor(rows, device=self._qpos.device)
            g = self._geom
            for name, value in zip(TILE_FIELDS, self._tile_rows(model)):
                g[name][ids] = value
            self._write_friction(ids)

    def _write_friction(self, ids) -> None:
        """Every geom of worlds ``ids`` (a tensor or a slice) gets its env's sliding friction."""
        self._geom["geom_friction"][ids, :, 0] = self._friction[ids].to(self._geom["geom_friction"]).unsqueeze(-1)

    def _tile_rows(self, model) -> tuple:
        """A tile model's geom positions, sizes, bounding boxes and radii on the device (cached per model)."""
        key = id(model)
        if key not in self._tile_geoms:
            g = self._geom
            arrays = (model.geom_pos, model.geom_size, model.geom_aabb.reshape(-1, 2, 3), model.geom_rbound)
            self._tile_geoms[key] = (model, tuple(  # the model is kept so that its id is not reused
                torch.as_tensor(a, dtype=g[name].dtype, device=self._qpos.device)
                for name, a in zip(TILE_FIELDS, arrays)))
        return self._tile_geoms[key][1]

    def state_dict(self) -> dict:
        return {"qpos": self._qpos.cpu().clone(), "qvel": self._qvel.cpu().clone(), "warm": self._warm.cpu().clone(),
                "friction": self._friction.cpu().clone(), "body_mass": self._body_mass.cpu().clone(),
                "body_ipos": self._body_ipos.cpu().clone(), "gain": self._gain.cpu().clone(),
                "bias": self._bias.cpu().clone()}

    def load_state_dict(self, st: dict) -> None:
        self._qpos.copy_(st["qpos"])
        self._qvel.copy_(st["qvel"])
        self._warm.copy_(st["warm"])
        self._refresh()
        self._friction = st["friction"].to(self._friction).clone()
        self._write_friction(slice(None))
        for name, dst in (("body_mass", self._body_mass), ("body_ipos", self._body_ipos), ("gain", self._gain),
                          ("bias", self._bias)):
            dst.copy_(st[name])

    def close(self) -> None:
        self._graph = None
