"""The device path on a real GPU (skipped without CUDA; ``benchmarks/gpu_check.sh`` runs these first): the
Warp ray caster on CUDA against numba, the env's tensors on the GPU, and training with a resume there."""

import dataclasses

import numpy as np
import pytest
import torch

pytest.importorskip("mujoco_warp", reason="the gpu extra (mujoco-warp, warp-lang) is not installed")
pytestmark = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU")


def _gpu_cfg(num_envs: int = 32):
    from sparsewalk.config import get_preset

    cfg = get_preset("proposed")
    e = cfg.env
    return dataclasses.replace(
        cfg, sim=dataclasses.replace(cfg.sim, backend="warp"),
        env=dataclasses.replace(e, num_envs=num_envs, terrain="mixed",
                                curriculum=dataclasses.replace(e.curriculum, variants=1)),
        ppo=dataclasses.replace(cfg.ppo, num_steps=6, minibatches=2, epochs=1),
        train=dataclasses.replace(cfg.train, max_iterations=2, save_interval=1))


def test_warp_caster_on_cuda_matches_numba(caster_case):
    clean, cam, tiles, qpos, _ = caster_case(256)
    ref = np.clip(cam.render(tiles, qpos), clean.near, clean.far)
    out = cam.render_torch(torch.from_numpy(tiles).cuda(), torch.from_numpy(qpos).cuda())
    assert out.is_cuda
    mine = np.clip(out.cpu().numpy(), clean.near, clean.far)
    assert (np.abs(mine - ref) <= 1e-3).mean() >= 0.999


def test_the_env_lives_on_the_gpu():
    from sparsewalk.env import LocomotionEnv

    env = LocomotionEnv(_gpu_cfg(), seed=0)
    assert env.device.type == "cuda" and env.depth.caster == "warp" and env.depth.geom_poses is not None
    obs = env.reset()
    for _ in range(20):
        res = env.step(0.3 * torch.randn(env.num_envs, 12, device=env.device))
    for name, x in {**obs, **res.obs}.items():
        assert x.is_cuda and torch.isfinite(x).all(), name
    assert res.reward.is_cuda and env.heightmaps.is_cuda
    frames = res.obs["depth"]
    assert (frames < 0.5).float().mean() > 0.3  # terrain in range, not an empty image
    env.close()


def test_training_and_resume_on_the_gpu(tmp_path):
    from sparsewalk.train.trainer import CHECKPOINT, make_trainer
    from sparsewalk.train import checkpoint as ckpt

    base = _gpu_cfg()
    cfg = dataclasses.replace(base, train=dataclasses.replace(base.train, run_dir=str(tmp_path)))
    a = make_trainer(cfg, quiet=True)
    assert a.device.type == "cuda" and next(a.policy.parameters()).is_cuda
    stats = a.train_iteration()
    assert np.isfinite(stats["loss/refined_l1"])
    a.save()
    a.env.close()
    saved = ckpt.load(tmp_path / CHECKPOINT)
    assert not saved["policy"]["log_std"].is_cuda  # checkpoints hold CPU tensors
    b = make_trainer(cfg, resume=True, quiet=True)
    assert b.iteration == 1 and b.env.device.type == "cuda"
    b.train_iteration()
    b.env.close()
