import os

import pytest
import torch

os.environ.setdefault("MUJOCO_GL", "egl")
torch.set_num_threads(1)


@pytest.fixture
def tiny_cfg():
    """flat_blind with a handful of envs and short rollouts."""
    import dataclasses

    from sparsewalk.config import get_preset

    cfg = get_preset("flat_blind")
    return dataclasses.replace(
        cfg,
        sim=dataclasses.replace(cfg.sim, nthread=2),
        env=dataclasses.replace(cfg.env, num_envs=8),
        ppo=dataclasses.replace(cfg.ppo, num_steps=8, minibatches=2, epochs=2, actor_hidden=(32, 32),
                                critic_hidden=(32, 32)),
        train=dataclasses.replace(cfg.train, max_iterations=2, save_interval=1),
    )


@pytest.fixture
def tiny_run_policy(tiny_cfg, tmp_path):
    """policy.pt of an untrained tiny flat_blind run."""
    import dataclasses

    from sparsewalk.train.trainer import Trainer

    t = Trainer(dataclasses.replace(tiny_cfg, train=dataclasses.replace(tiny_cfg.train, run_dir=str(tmp_path))),
                quiet=True)
    t.save()
    t.env.close()
    return str(tmp_path / "policy.pt")


@pytest.fixture(scope="session")
def paper_checkpoint(tmp_path_factory):
    """policy.pt of a tiny `proposed` run after one training iteration (trained weights, not the init)."""
    import dataclasses

    from sparsewalk.config import get_preset
    from sparsewalk.train.trainer import make_trainer

    d = tmp_path_factory.mktemp("paper")
    cfg = get_preset("proposed")
    e = cfg.env
    cfg = dataclasses.replace(
        cfg, sim=dataclasses.replace(cfg.sim, nthread=1),
        env=dataclasses.replace(e, num_envs=4, terrain="gaps", curriculum=dataclasses.replace(e.curriculum, variants=1)),
        ppo=dataclasses.replace(cfg.ppo, num_steps=4, minibatches=2, epochs=1),
        train=dataclasses.replace(cfg.train, run_dir=str(d), max_iterations=1))
    t = make_trainer(cfg, quiet=True)
    t.train_iteration()
    t.save()
    t.env.close()
    return str(d / "policy.pt")


@pytest.fixture
def resume_check():
    """``check(cfg, after_first=None)``: train one iteration, save, train one more; a trainer resumed from the
    save must end with the same parameters, bit for bit. ``after_first(trainer, stats, params_before)`` looks
    at the first iteration."""

    def check(cfg, after_first=None):
        from sparsewalk.train.trainer import make_trainer

        a = make_trainer(cfg, quiet=True)
        before = {k: v.clone() for k, v in a.policy.state_dict().items()}
        stats = a.train_iteration()
        if after_first is not None:
            after_first(a, stats, before)
        a.save()
        a.train_iteration()
        straight = {k: v.clone() for k, v in a.policy.state_dict().items()}
        a.env.close()
        b = make_trainer(cfg, resume=True, quiet=True)
        b.train_iteration()
        for k, v in b.policy.state_dict().items():
            torch.testing.assert_close(v, straight[k], rtol=0, atol=0, msg=k)
        b.env.close()

    return check


@pytest.fixture
def caster_case():
    """``make(n)``: a clean depth config, a camera over one tile of every type at levels 2 and 7, and ``n``
    random poses on them with random joint angles (legs swing into view); returns (cfg, camera, tiles, qpos,
    rng), the rng for any further draws. For holding the Warp caster to the numba one."""

    def make(n: int):
        import numpy as np

        from sparsewalk.config import TERRAIN_TYPES, DepthConfig, SimConfig, TerrainConfig
        from sparsewalk.robots import lite3
        from sparsewalk.sensors.depth import DepthCamera, sample_poses
        from sparsewalk.terrain.world import TerrainPool

        clean = DepthConfig(noise=False)
        pool = TerrainPool(tuple(TERRAIN_TYPES), TerrainConfig(), SimConfig(), 1, seed=0, levels=(2, 7))
        cam = DepthCamera(clean, pool.layouts, pool.models[0])
        rng = np.random.default_rng(0)
        tiles = rng.integers(0, len(pool.layouts), n)
        joints = (np.asarray(lite3.JOINT_LOWER), np.asarray(lite3.JOINT_UPPER))
        qpos = sample_poses(pool.layouts, tiles, rng, pool.models[0].nq, joints)
        return clean, cam, tiles, qpos, rng

    return make


@pytest.fixture
def load_script():
    """A loader of ``scripts/NAME.py`` from the checkout (the scripts are not a package): ``load_script(NAME)``."""
    import importlib.util
    from pathlib import Path

    def load(name: str):
        path = Path(__file__).resolve().parents[1] / "scripts" / f"{name}.py"
        spec = importlib.util.spec_from_file_location(name, path)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        return mod

    return load
