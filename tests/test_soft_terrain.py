"""Soft terrain (BeamDojo's stage 1): flat physics under the sparse tile's observations, the foothold penalty,
the accuracy curriculum, and the switch to the real tiles within one run."""

import dataclasses

import pytest
import torch

from sparsewalk.config import ConfigError, get_preset
from sparsewalk.env import LocomotionEnv


@pytest.fixture
def soft_cfg(tiny_cfg):
    e = tiny_cfg.env
    return dataclasses.replace(tiny_cfg, preset="hmap_gt", env=dataclasses.replace(
        e, terrain="stepping_stones", privileged_heightmaps=True, policy_heightmaps=True, soft_terrain_iterations=1,
        curriculum=dataclasses.replace(e.curriculum, variants=1, max_init_level=2)),
        train=dataclasses.replace(tiny_cfg.train, max_iterations=3))


def _pit_and_stone(env, i=0):
    """(x, y) over the pit just before the stones, and the centre of the first stone, on env i's tile."""
    layout = env.pool.layouts[int(env.tile[i])]
    stone = layout.boxes[0]
    return (layout.sparse_start + 0.005, 1.45), (float(stone[0]), float(stone[1]))


def test_nothing_falls_through_soft_ground_and_the_maps_show_the_tile(soft_cfg):
    env = LocomotionEnv(soft_cfg, seed=0)
    env.reset()
    assert env.soft.all()
    (px, py), _ = _pit_and_stone(env)
    qpos = env.backend.qpos.clone()
    qpos[:, 0], qpos[:, 1] = px + 0.2, py - 0.3  # the whole robot over the pit
    env.backend.set_state(torch.arange(8), qpos, torch.zeros(8, 18))
    for _ in range(25):
        r = env.step(torch.zeros(8, 12))
        assert not r.terminated.any()
    s = env.state
    assert (s.base_pos[:, 2] > 0.1).all() and (s.foot_pos[..., 2] > -0.01).all()  # the pit floor is >= 0.3 m down
    # the heightmaps are those of the sparse tile, not of the flat physics: pits under the robot
    want = env.sampler.maps(env.tile, s.base_pos, s.rpy[:, 2], s.foot_pos[..., :2])
    torch.testing.assert_close(env.heightmaps, want)
    assert (env.heightmaps[:, :561] < -0.5).any()
    env.close()


def test_the_foothold_penalty_fires_on_a_pit_touchdown_and_not_on_a_stone(soft_cfg):
    from sparsewalk.config import RewardConfig
    from sparsewalk.env.rewards import foothold

    env = LocomotionEnv(soft_cfg, seed=0)
    env.reset()
    (px, py), (sx, sy) = _pit_and_stone(env)
    s = env.state
    env.last_contact[:] = False
    s.foot_contact = torch.zeros(8, 4, dtype=torch.bool)
    s.foot_contact[:, 0] = True  # a touchdown of foot 0
    s.foot_pos = s.foot_pos.clone()
    s.foot_pos[:4, 0, :2] = torch.tensor([px, py])
    s.foot_pos[4:, 0, :2] = torch.tensor([sx, sy])
    env._foothold_misses(s)
    assert s.foothold_miss[:, 0].tolist() == [True] * 4 + [False] * 4 and not s.foothold_miss[:, 1:].any()
    assert foothold(s, RewardConfig()).tolist() == [1.0] * 4 + [0.0] * 4
    assert env.misses.tolist() == [1.0] * 4 + [0.0] * 4 and env.touchdowns.tolist() == [1.0] * 8
    # a foot that stays down is no new touchdown
    env._foothold_misses(s)
    assert not s.foothold_miss.any()
    env.close()


def test_soft_curriculum_promotes_only_accurate_crossings(soft_cfg):
    env = LocomotionEnv(soft_cfg, seed=0)
    env.reset()
    cur = env.curriculum
    cur.level[:] = 3
    ids = torch.arange(4)
    far = torch.full((4,), 5.0)
    miss = torch.tensor([0.0, 0.2, 0.5, float("nan")])  # accurate, middling, sloppy, a real tile
    cur.update_levels(ids, far, torch.full((4,), 8.0), torch.full((4,), 6.0), miss)
    assert cur.level[:4].tolist() == [4, 3, 2, 4]
    env.close()


def test_the_switch_to_the_real_tiles_resumes_exactly(soft_cfg, resume_check, tmp_path):
    e = soft_cfg.env
    cfg = dataclasses.replace(soft_cfg, env=dataclasses.replace(
        e, termination=dataclasses.replace(e.termination, episode_s=0.1)),  # episodes end inside each rollout
        train=dataclasses.replace(soft_cfg.train, run_dir=str(tmp_path)))

    def first(trainer, stats, before):
        assert trainer.env.soft.all() and trainer.iteration == 1  # stage 1 ran; the next iteration is stage 2

    resume_check(cfg, after_first=first)
    from sparsewalk.train.trainer import make_trainer

    b = make_trainer(cfg, resume=True, quiet=True)
    b.train_iteration()
    assert not b.env.soft.any()  # every env has reset onto its real tile
    b.env.close()


def test_bad_soft_terrain_settings_are_refused():
    cfg = get_preset("hmap_gt")
    with pytest.raises(ConfigError, match="soft_terrain_iterations.*flat"):
        dataclasses.replace(cfg.env, terrain="flat", policy_heightmaps=False, privileged_heightmaps=False,
                            soft_terrain_iterations=5)
    with pytest.raises(ConfigError, match="soft_terrain_iterations.*before the run ends"):
        dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, soft_terrain_iterations=cfg.train.max_iterations))


def test_soft_terrain_types_keep_the_other_types_on_their_real_tiles(soft_cfg):
    """``env.soft_terrain_types``: in stage 1 only the named types' episodes run on soft ground; an env on any
    other type steps on its real tile (and its foot in a pit still ends the episode)."""
    e = soft_cfg.env
    cfg = dataclasses.replace(soft_cfg, env=dataclasses.replace(e, terrain="mixed", num_envs=8,
                                                                soft_terrain_types=("balance_beams",)))
    env = LocomotionEnv(cfg, seed=0, cells=[("balance_beams", 1), ("gaps", 1)])
    env.reset()
    beams = env.pool.type_id[env.tile] == env.pool.types.index("balance_beams")
    assert beams.any() and (~beams).any()
    assert torch.equal(env.soft, beams)
    env.close()
    from sparsewalk.config import Config

    assert Config.from_dict(cfg.to_dict()).env.soft_terrain_types == ("balance_beams",)  # through config.json
    with pytest.raises(ConfigError, match=r"soft_terrain_types.*names among"):
        dataclasses.replace(e, soft_terrain_types=("beams",))
    # the evals turn the soft stage off and keep the types: the real tiles everywhere
    off = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, soft_terrain_iterations=0))
    env = LocomotionEnv(off, seed=0, cells=[("balance_beams", 1), ("gaps", 1)])
    env.reset()
    assert not env.soft.any()
    env.close()
