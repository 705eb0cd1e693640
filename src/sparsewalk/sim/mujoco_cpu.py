"""C MuJoCo backend: every env is one MjModel copy (so parameters can be randomised per env),
stepped by ``mujoco.rollout`` on a persistent thread pool (the GIL is released during the step).

The physics state lives in one (N, nstate) float64 array that we own; rollout reads it, steps
``decimation`` times and writes the next state back. Warm-starts are not carried between control
steps, so every env's trajectory depends only on its own state and inputs: the result is the same for
any thread count or scheduling (a determinism test checks this).
"""

from __future__ import annotations

import copy
import os

import mujoco
import numpy as np
import torch
from mujoco import rollout

from sparsewalk.config import SimConfig
from sparsewalk.robots import lite3
from sparsewalk.sim.backend import SensorLayout

_STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS


def load_model(cfg: SimConfig) -> mujoco.MjModel:
    """Compile the Lite3 MJCF with the sim settings of ``cfg``."""
    model = mujoco.MjModel.from_xml_path(str(lite3.MJCF_PATH))
    model.opt.timestep = cfg.dt
    model.opt.iterations = cfg.solver_iterations
    model.opt.ls_iterations = cfg.solver_iterations
    return model


def sensor_layout(model: mujoco.MjModel) -> SensorLayout:
    def span(first: str, count: int, width: int) -> slice:
        adr = int(model.sensor_adr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, first)])
        return slice(adr, adr + count * width)

    return SensorLayout(
        foot_force=span("FL_foot_contact", 4, 3),
        leg_force=span("FL_thigh_contact", 8, 3),
        torso_contact=span("torso_contact", 1, 1),
        joint_torque=span("FL_HipX_torque", 12, 1),
        foot_pos=span("FL_foot_pos", 4, 3),
    )


class MujocoCpuBackend:
    """See module docstring."""

    def __init__(self, cfg: SimConfig, num_envs: int, template: mujoco.MjModel | None = None) -> None:
        self.cfg = cfg
        self.num_envs = num_envs
        self.base_model = template if template is not None else load_model(cfg)
        m = self.base_model
        self.nq, self.nv, self.nu = m.nq, m.nv, m.nu
        self.nstate = mujoco.mj_stateSize(m, _STATE_SPEC)
        self.sensors = sensor_layout(m)
        self.models = [copy.copy(m) for _ in range(num_envs)]
        nthread = cfg.nthread or os.cpu_count() or 1
        self.nthread = max(1, min(nthread, num_envs))
        self._datas = [mujoco.MjData(m) for _ in range(self.nthread)]
        self._pool = rollout.Rollout(nthread=self.nthread if self.nthread > 1 else 0)

        data = mujoco.MjData(m)
        mujoco.mj_forward(m, data)
        init = np.zeros(self.nstate)
        mujoco.mj_getState(m, data, init, _STATE_SPEC)
        self._state = np.tile(init, (num_envs, 1))
        self._out_state = np.zeros((num_envs, cfg.decimation, self.nstate))
        self._out_sens = np.zeros((num_envs, cfg.decimation, m.nsensordata))
        self._ctrl = np.zeros((num_envs, cfg.decimation, self.nu))
        self._sens = np.zeros((num_envs, m.nsensordata))
        # Torch views share memory with the numpy buffers (no copies).
        self._qpos_t = torch.from_numpy(self._state[:, 1 : 1 + self.nq])
        self._qvel_t = torch.from_numpy(self._state[:, 1 + self.nq : 1 + self.nq + self.nv])
        self._sens_t = torch.from_numpy(self._sens)

        # Nominal per-env parameters, kept to apply randomisation as factors and offsets.
        self._torso = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, lite3.TORSO_BODY)
        self._nominal_mass = float(m.body_mass[self._torso])
        self._nominal_ipos = m.body_ipos[self._torso].copy()
        self._params: dict[str, np.ndarray] = {
            "friction": np.full(num_envs, float(m.geom_friction[0, 0])),
            "added_mass": np.zeros(num_envs),
            "com_offset": np.zeros((num_envs, 3)),
            "kp": np.full((num_envs, self.nu), float(m.actuator_gainprm[0, 0])),
            "kd": np.full((num_envs, self.nu), float(-m.actuator_biasprm[0, 2])),
        }

    # -- state ------------------------------------------------------------------------------------
    @property
    def qpos(self) -> torch.Tensor:
        return self._qpos_t

    @property
    def qvel(self) -> torch.Tensor:
        return self._qvel_t

    @property
    def sensordata(self) -> torch.Tensor:
        return self._sens_t

    def set_state(self, env_ids: torch.Tensor, qpos: torch.Tensor, qvel: torch.Tensor) -> None:
        ids = env_ids.cpu().numpy()
        self._qpos_t[ids] = qpos.to(torch.float64).cpu()
        self._qvel_t[ids] = qvel.to(torch.float64).cpu()

    def step(self, targets: torch.Tensor) -> None:
        t = targets.detach().cpu().numpy()
        self._ctrl[:] = t if t.ndim == 3 else t[:, None, :]
        self._pool.rollout(
            self.models,
            self._datas,
            self._state,
            self._ctrl,
            nstep=self.cfg.decimation,
            state=self._out_state,
            sensordata=self._out_sens,
            skip_checks=True,
        )
        self._state[:] = self._out_state[:, -1]
        self._sens[:] = self._out_sens[:, -1]

    # -- parameters -------------------------------------------------------------------------------
    def set_params(self, env_ids: torch.Tensor, params: dict[str, torch.Tensor]) -> None:
        ids = env_ids.cpu().numpy()
        for key, value in params.items():
            if key not in self._params:
                raise KeyError(f"unknown physics parameter {key!r}: allowed {sorted(self._params)}")
            self._params[key][ids] = value.detach().cpu().numpy()
        for i in ids:
            self._apply(int(i))

    def set_models(self, env_ids: torch.Tensor, models: list) -> None:
        """Step ``env_ids`` with copies of ``models`` (same size signature), keeping their parameters."""
        for i, m in zip(env_ids.tolist(), models):
            self.models[i] = copy.copy(m)
            self._apply(i)

    def _apply(self, i: int) -> None:
        m, p = self.models[i], self._params
        # MuJoCo takes the max of the two geoms' friction, so every geom gets the sampled value.
        m.geom_friction[:, 0] = p["friction"][i]
        m.body_mass[self._torso] = self._nominal_mass + p["added_mass"][i]
        m.body_ipos[self._torso] = self._nominal_ipos + p["com_offset"][i]
        m.actuator_gainprm[:, 0] = p["kp"][i]
        m.actuator_biasprm[:, 1] = -p["kp"][i]
        m.actuator_biasprm[:, 2] = -p["kd"][i]

    def params(self) -> dict[str, np.ndarray]:
        return {k: v.copy() for k, v in self._params.items()}

    # -- checkpointing ----------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {"state": self._state.copy(), "sens": self._sens.copy(), "params": self.params()}

    def load_state_dict(self, state: dict) -> None:
        self._state[:] = state["state"]
        if state["sens"].shape == self._sens.shape:  # older checkpoints may have fewer sensors
            self._sens[:] = state["sens"]
        for k, v in state["params"].items():
            self._params[k][:] = v
        for i in range(self.num_envs):
            self._apply(i)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close()
            self._pool = None

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass
