"""MuJoCo Warp backend on Warp's CPU device: parity with the C backend, tile swaps, the env on top, errors.

Warp compiles its kernels on first use (about a minute on a cold cache); the kernel cache makes later runs
fast.
"""

import dataclasses
import math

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
    with pytest.raises(ConfigError, match=r"--env.depth.caster warp needs MuJoCo Warp.*sparsewalk\[gpu\]"):
        backend_mod._import_warp("--env.depth.caster warp")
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


# -- the device path (--train.device, --env.depth.caster warp), exercised on Warp's CPU device ---------------
def test_warp_ray_caster_matches_the_numba_one_on_every_terrain(caster_case):
    import numpy as np

    clean, cam, tiles, qpos, rng = caster_case(48)
    jitter = torch.from_numpy(rng.uniform(-0.01, 0.01, (48, 4)))
    ref = cam.render(tiles, qpos, jitter.numpy())
    mine = cam.render_torch(torch.from_numpy(tiles), torch.from_numpy(qpos), jitter).numpy()
    assert mine.shape == ref.shape == (48, clean.height, clean.width)
    clip = (clean.near, clean.far)
    diff = np.abs(np.clip(mine, *clip) - np.clip(ref, *clip))
    assert (diff <= 1e-3).mean() >= 0.999, f"{(diff <= 1e-3).mean():.5f} of pixels within 1 mm"
    assert (ref < clean.far).mean() > 0.3  # the images are not empty


def _device_path_cfg(caster: str):
    from sparsewalk.config import get_preset

    cfg = get_preset("proposed")
    e = cfg.env
    return dataclasses.replace(
        cfg, sim=dataclasses.replace(cfg.sim, backend="warp", warp_device="cpu", nthread=1),
        env=dataclasses.replace(e, num_envs=6, terrain="stepping_stones",
                                depth=dataclasses.replace(e.depth, caster=caster),
                                curriculum=dataclasses.replace(e.curriculum, variants=1, max_init_level=1)),
        ppo=dataclasses.replace(cfg.ppo, num_steps=6, minibatches=2, epochs=1, actor_hidden=(32,),
                                critic_hidden=(32,)),
        model=dataclasses.replace(cfg.model, adasmpl_window=4),
        train=dataclasses.replace(cfg.train, max_iterations=2, save_interval=1))


def test_the_env_sees_the_same_frames_through_the_warp_caster_and_the_backends_kinematics():
    from sparsewalk.env import LocomotionEnv

    runs = {}
    for caster in ("numba", "warp"):
        env = LocomotionEnv(_device_path_cfg(caster), seed=3)
        assert env.depth.caster == caster
        if caster == "warp":
            assert env.depth.geom_poses is not None  # robot poses from Warp's kinematics, not the host's
        frames = [env.reset()["depth"]]
        g = torch.Generator().manual_seed(0)
        for _ in range(12):
            res = env.step(0.3 * torch.randn(6, 12, generator=g))
            frames.append(res.obs["depth"])
        runs[caster] = (torch.stack(frames), res.obs["policy"])
        env.close()
    (fa, pa), (fb, pb) = runs["numba"], runs["warp"]
    # the same noise draws on frames that differ only by float32 rounding (1 mm is 3.4e-4 after preprocessing)
    assert ((fa - fb).abs() < 3.4e-4).float().mean() >= 0.999
    torch.testing.assert_close(pa, pb)


def test_paper_training_runs_and_resumes_exactly_on_the_device_path(tmp_path, resume_check):
    base = _device_path_cfg("warp")
    cfg = dataclasses.replace(base, train=dataclasses.replace(base.train, run_dir=str(tmp_path)))

    def first(a, stats, before):
        assert a.device.type == "cpu" and a.env.depth.caster == "warp"
        assert math.isfinite(stats["loss/refined_l1"]) and stats["time/depth_s"] > 0

    resume_check(cfg, first)


def test_training_inside_torch_device_contexts_as_on_a_gpu(tmp_path, resume_check, monkeypatch):
    """On CUDA the env's and trainer's methods run inside ``with device:`` (torch's default device); on the CPU
    that context is skipped. Enter it here too, so the code that makes tensors inside it runs in the tests."""
    from sparsewalk.env import env as env_mod
    from sparsewalk.train import trainer as trainer_mod

    entered = []

    def scope(device):
        entered.append(device)
        return device

    monkeypatch.setattr(env_mod, "device_scope", scope)
    monkeypatch.setattr(trainer_mod, "device_scope", scope)
    base = _device_path_cfg("warp")
    resume_check(dataclasses.replace(base, train=dataclasses.replace(base.train, run_dir=str(tmp_path))))
    assert len(entered) > 10 and all(d == torch.device("cpu") for d in entered)


def test_device_choices_are_clear():
    import types

    from sparsewalk.env.env import LocomotionEnv, resolve_device

    assert resolve_device("auto", "cpu") == torch.device("cpu")
    assert resolve_device("auto", "cuda:1") == torch.device("cuda:1")
    assert resolve_device("cpu", "cuda:0") == torch.device("cpu")  # host copies of the GPU state
    with pytest.raises(ConfigError, match="--train.device cuda needs the physics on CUDA.*allowed 'auto' or 'cpu'"):
        resolve_device("cuda", "cpu")
    with pytest.raises(ConfigError, match="unknown --train.device 'tpu'"):
        resolve_device("tpu", "cpu")
    # the caster follows the env's device; numba cannot cast for an env on a GPU
    cfg = _device_path_cfg("auto")
    on_gpu = types.SimpleNamespace(cfg=cfg, device=torch.device("cuda", 0))
    assert LocomotionEnv.depth_caster(on_gpu) == "warp"
    assert LocomotionEnv.depth_caster(types.SimpleNamespace(cfg=cfg, device=torch.device("cpu"))) == "numba"
    with pytest.raises(ConfigError, match="caster numba casts on the host.*allowed 'warp' or 'auto'"):
        LocomotionEnv.depth_caster(types.SimpleNamespace(cfg=_device_path_cfg("numba"), device=on_gpu.device))


def test_train_device_cuda_without_a_gpu_is_a_clear_cli_error(capsys):
    from sparsewalk.cli import main

    rc = main(["train", "--preset", "flat_blind", "--env.num-envs", "2", "--train.device", "cuda"])
    assert rc != 0
    assert "--train.device cuda needs the physics on CUDA" in capsys.readouterr().err


def test_a_checkpoint_of_envs_on_another_device_resumes_with_fresh_envs(tmp_path, capsys):
    from sparsewalk.train import checkpoint as ckpt
    from sparsewalk.train.trainer import CHECKPOINT, make_trainer

    base = _device_path_cfg("numba")
    cfg = dataclasses.replace(base, sim=dataclasses.replace(base.sim, backend="mujoco"),
                              train=dataclasses.replace(base.train, run_dir=str(tmp_path)))
    a = make_trainer(cfg, quiet=True)
    a.train_iteration()
    a.save()
    a.env.close()
    path = tmp_path / CHECKPOINT
    payload = ckpt.load(path)
    payload["ranks"][0]["device"] = "cuda"  # as if written by a run whose envs lived on a GPU
    payload.pop("config_obj", None)
    ckpt.save(path, payload)
    b = make_trainer(cfg, resume=True, quiet=True)
    assert "of cuda envs on 1 ranks of cpu envs" in capsys.readouterr().err
    assert b.iteration == 1 and torch.equal(b.policy.log_std, a.policy.log_std)
    assert int(b.env.episode_length.max()) == 0  # the envs started afresh
    b.train_iteration()
    b.env.close()
    # --train.device may change on --resume (here 'auto' -> 'cpu', the same device: an exact resume)
    a.save()
    c = make_trainer(dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, device="cpu")), resume=True,
                     quiet=True)
    assert c.iteration == 1 and int(c.env.episode_length.max()) > 0
    c.env.close()


def test_a_torchrun_rank_takes_its_own_gpu(monkeypatch):
    from sparsewalk.sim import mujoco_warp as backend_mod

    class FourGpus:
        @staticmethod
        def get_cuda_device_count():
            return 4

    monkeypatch.setenv("LOCAL_RANK", "2")
    assert backend_mod.pick_device(SimConfig(backend="warp"), FourGpus) == "cuda:2"
    monkeypatch.delenv("LOCAL_RANK")
    assert backend_mod.pick_device(SimConfig(backend="warp"), FourGpus) == "cuda:0"
