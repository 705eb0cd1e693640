"""MuJoCo Warp backend: the same MJCF and env logic, all envs as Warp "worlds" on a GPU (or, for tests,
on Warp's CPU device).

State is exposed through zero-copy ``wp.to_torch`` views of the Warp arrays (on a GPU the env, which runs
its torch logic, heightmaps and depth on the CPU, reads CPU copies refreshed after every step). The per-env physical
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

BATCHED = ("geom_pos", "geom_size", "geom_aabb", "geom_rbound", "geom_friction", "body_mass", "body_ipos",
           "actuator_gainprm", "actuator_biasprm")


def _import_warp():
    try:
        import mujoco_warp as mjw
        import warp as wp
    except ImportError as e:
        raise ConfigError(f"--sim.backend warp needs MuJoCo Warp ({e.name} is missing): install it with "
                          "`pip install 'sparsewalk[gpu]'` (mujoco-warp, warp-lang)") from None
    return wp, mjw


def pick_device(cfg: SimConfig, wp) -> str:
    if cfg.warp_device == "cpu":
        return "cpu"
    if wp.get_cuda_device_count() > 0:
        return "cuda:0"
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
        wp.config.quiet = True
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
        self._geom = {k: t(getattr(mw, k)) for k in ("geom_pos", "geom_size", "geom_aabb", "geom_rbound",
                                                        "geom_friction")}
        self._body_mass, self._body_ipos = t(mw.body_mass), t(mw.body_ipos)
        self._gain, self._bias = t(mw.actuator_gainprm), t(mw.actuator_biasprm)
        self._torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, lite3.TORSO_BODY)
        self._nominal_mass = float(m.body_mass[self._torso])
        self._nominal_ipos = torch.tensor(m.body_ipos[self._torso], dtype=self._body_ipos.dtype)
        self._friction = torch.full((num_envs,), float(m.geom_friction[0, 0]))
        self._graph = None
        self._refresh()

    # -- state ------------------------------------------------------------------------------------
    # The env's torch logic, heightmaps and depth run on the CPU: on Warp's CPU device the state tensors are
    # the zero-copy views themselves; on a GPU they are CPU copies refreshed after every step and reset.
    def _refresh(self) -> None:
        if self.device != "cpu":
            self._host = {"qpos": self._qpos.cpu(), "qvel": self._qvel.cpu(), "sens": self._sens.cpu()}

    @property
    def qpos(self) -> torch.Tensor:
        return self._qpos if self.device == "cpu" else self._host["qpos"]

    @property
    def qvel(self) -> torch.Tensor:
        return self._qvel if self.device == "cpu" else self._host["qvel"]

    @property
    def sensordata(self) -> torch.Tensor:
        return self._sens if self.device == "cpu" else self._host["sens"]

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
                self._friction[env_ids] = v.float().cpu()
                self._geom["geom_friction"][ids, :, 0] = v.to(self._geom["geom_friction"]).unsqueeze(-1)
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
            g["geom_pos"][ids] = torch.as_tensor(model.geom_pos, dtype=g["geom_pos"].dtype, device=ids.device)
            g["geom_size"][ids] = torch.as_tensor(model.geom_size, dtype=g["geom_size"].dtype, device=ids.device)
            g["geom_aabb"][ids] = torch.as_tensor(model.geom_aabb.reshape(-1, 2, 3), dtype=g["geom_aabb"].dtype,
                                                  device=ids.device)
            g["geom_rbound"][ids] = torch.as_tensor(model.geom_rbound, dtype=g["geom_rbound"].dtype,
                                                    device=ids.device)
            g["geom_friction"][ids, :, 0] = self._friction[rows].to(g["geom_friction"]).unsqueeze(-1)

    def state_dict(self) -> dict:
        return {"qpos": self._qpos.cpu().clone(), "qvel": self._qvel.cpu().clone(), "warm": self._warm.cpu().clone(),
                "friction": self._friction.clone(), "body_mass": self._body_mass.cpu().clone(),
                "body_ipos": self._body_ipos.cpu().clone(), "gain": self._gain.cpu().clone(),
                "bias": self._bias.cpu().clone()}

    def load_state_dict(self, st: dict) -> None:
        self._qpos.copy_(st["qpos"])
        self._qvel.copy_(st["qvel"])
        self._warm.copy_(st["warm"])
        self._refresh()
        self._friction = st["friction"].clone()
        for name, dst in (("body_mass", self._body_mass), ("body_ipos", self._body_ipos), ("gain", self._gain),
                          ("bias", self._bias)):
            dst.copy_(st[name])

    def close(self) -> None:
        self._graph = None
