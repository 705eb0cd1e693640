"""MuJoCo Warp backend on Warp's CPU device: parity with the C backend, tile swaps, the env on top, errors.

Warp compiles its kernels on first use (about a minute on a cold cache); the kernel cache makes later runs
fast.
"""

import dataclasses

import pytest
import torch

from sparsewalk.config import ConfigError, SimConfig, TerrainConfig
from sparsewalk.robots import lite3
from sparsewalk.sim import make_backend

pytest.importorskip("mujoco_warp", reason="the gpu extra (mujoco-warp, warp-lang) is not installed")

N = 4
FLAT_TOL = 1e-4
"""rad: on flat ground the two engines agree to float32 rounding."""
STONES_TOL = 0.05
"""rad: box-edge contacts amplify float32 (Warp) vs float64 (C) differences over 50 control steps."""


def _rollout(backend: str, template=None, tile=None, spawn=(0.75, 0.0), steps=50, delay=0) -> torch.Tensor:
    """``delay``: physics steps of each control step that still hold the previous targets."""
    cfg = SimConfig(backend=backend, warp_device="cpu", nthread=1)
    b = make_backend(cfg, N, template)
    if tile is not None:
        b.set_models(torch.arange(N), [tile] * N)
    q = torch.zeros(N, b.nq)
    q[:, 0], q[:, 1] = spawn
    q[:, 2] = lite3.default_base_height() + 0.01
    q[:, 3] = 1.0
    q[:, 7:] = torch.tensor(lite3.DEFAULT_POSE)
    b.set_state(torch.arange(N), q, torch.zeros(N, b.nv))
    previous = lite3.DEFAULT_POSE_TENSOR.expand(N, 12)
    for k in range(steps):
        a = 0.3 * torch.sin(torch.arange(12) * 0.5 + k * 0.2).expand(N, 12)
        targets = lite3.DEFAULT_POSE_TENSOR + lite3.ACTION_SCALE * a
        if delay:
            late = (torch.arange(cfg.decimation) < delay)[None, :, None]
            b.step(torch.where(late, previous[:, None], targets[:, None]))
        else:
            b.step(targets)
        previous = targets
    out = b.qpos.clone().double().cpu()
    b.close()
    return out


def test_joint_positions_agree_with_the_c_backend_after_50_control_steps():
    from sparsewalk.terrain.world import TerrainPool

    flat_c, flat_w = _rollout("mujoco"), _rollout("warp")
    assert (flat_c[:, 7:] - flat_w[:, 7:]).abs().max() < FLAT_TOL
    # per-physics-step targets (an actuator delay of 2 physics steps) agree too, and do differ from none
    late_c, late_w = _rollout("mujoco", delay=2), _rollout("warp", delay=2)
    assert (late_c[:, 7:] - late_w[:, 7:]).abs().max() < FLAT_TOL
    assert (late_c[:, 7:] - flat_c[:, 7:]).abs().max() > 10 * FLAT_TOL
    # stepping stones: start from one tile and swap every env to another, as a reset does
    pool = TerrainPool(("stepping_stones_low",), TerrainConfig(), SimConfig(), 2, 0, levels=(0,))
    spawn = (pool.layouts[1].sparse_start + 0.3, 0.0)
    st_c = _rollout("mujoco", pool.models[0], pool.models[1], spawn)
    st_w = _rollout("warp", pool.models[0], pool.models[1], spawn)
    assert (st_c[:, 7:] - st_w[:, 7:]).abs().max() < STONES_TOL
    assert st_w[:, 2].min() > 0.1  # standing on the new tile's stones, not fallen through


def test_the_env_runs_on_the_warp_backend(tiny_cfg):
    from sparsewalk.env import LocomotionEnv

    e = tiny_cfg.env
    cfg = dataclasses.replace(
        tiny_cfg, sim=dataclasses.replace(tiny_cfg.sim, backend="warp", warp_device="cpu"),
        env=dataclasses.replace(e, num_envs=4, terrain="stepping_stones", privileged_heightmaps=True,
                                curriculum=dataclasses.replace(e.curriculum, variants=1, max_init_level=2)))
    env = LocomotionEnv(cfg, seed=0)
    obs = env.reset()
    for _ in range(5):
        res = env.step(torch.zeros(4, 12))
    assert res.obs["critic"].shape == obs["critic"].shape and torch.isfinite(res.obs["critic"]).all()
    st = env.state_dict()
    a = [env.step(torch.zeros(4, 12)).obs["policy"] for _ in range(3)]
    env.load_state_dict(st)
    b = [env.step(torch.zeros(4, 12)).obs["policy"] for _ in range(3)]
    for x, y in zip(a, b):
        torch.testing.assert_close(x, y)
    env.close()


def test_missing_extra_and_missing_gpu_are_clear(monkeypatch):
    import builtins

    from sparsewalk.sim import mujoco_warp as backend_mod

    real = builtins.__import__

    def fake(name, *args, **kw):
        if name.startswith("mujoco_warp"):
            raise ImportError("no", name="mujoco_warp")
        return real(name, *args, **kw)

    monkeypatch.setattr(builtins, "__import__", fake)
    with pytest.raises(ConfigError, match=r"pip install 'sparsewalk\[gpu\]'"):
        backend_mod._import_warp()
    monkeypatch.setattr(builtins, "__import__", real)

    class NoGpu:
        @staticmethod
        def get_cuda_device_count():
            return 0

    assert backend_mod.pick_device(SimConfig(backend="warp"), NoGpu) == "cpu"
    with pytest.raises(ConfigError, match="no CUDA device"):
        backend_mod.pick_device(SimConfig(backend="warp", warp_device="cuda"), NoGpu)
    with pytest.raises(ConfigError, match="refuses Warp's CPU device"):
        backend_mod.pick_device(SimConfig(backend="warp", warp_cpu_fallback=False), NoGpu)
