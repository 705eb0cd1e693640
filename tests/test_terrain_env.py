"""The env on terrain tiles: spawning, tile swaps without recompiling, heightmaps, feet-edge and crossing eval."""

import dataclasses

import numpy as np
import pytest
import torch

from sparsewalk.config import ConfigError
from sparsewalk.env import LocomotionEnv


@pytest.fixture
def terrain_cfg(tiny_cfg):
    e = tiny_cfg.env
    return dataclasses.replace(tiny_cfg, preset="hmap_gt", env=dataclasses.replace(
        e, terrain="stepping_stones", privileged_heightmaps=True, policy_heightmaps=True,
        curriculum=dataclasses.replace(e.curriculum, variants=2, max_init_level=2)))


def test_spawn_on_the_start_platform_facing_x(terrain_cfg):
    env = LocomotionEnv(terrain_cfg, seed=0)
    obs = env.reset()
    assert obs["policy"].shape == (8, 450 + 661) and obs["critic"].shape == (8, 52 + 661)
    s = env.state
    pool = env.pool
    assert len(pool) == 10 * 2
    np.testing.assert_allclose(s.base_pos[:, 0].numpy(), pool.spawn[env.tile, 0].numpy(), atol=1e-6)
    torch.testing.assert_close(s.base_quat, torch.tensor([[1.0, 0, 0, 0]]).expand(8, 4))
    assert torch.all(s.base_pos[:, 0] < pool.sparse_start[env.tile])
    # every env steps a copy of its tile's model: same geoms as the pool model
    for i in range(8):
        m, ref = env.backend.models[i], pool.models[int(env.tile[i])]
        assert m is not ref and m.ngeom == ref.ngeom
        np.testing.assert_array_equal(m.geom_pos, ref.geom_pos)
    # the body heightmap at the spawn pose sees the platform under the robot
    hb = env.heightmaps[:, : 33 * 17].view(8, 33, 17)
    torch.testing.assert_close(hb[:, 10, 8], -s.base_pos[:, 2])
    env.close()


def test_tiles_change_at_reset_without_recompiling(terrain_cfg):
    env = LocomotionEnv(terrain_cfg, seed=0)
    env.reset()
    models_before = list(env.pool.models)
    env.curriculum.level[:] = 5
    env._reset_envs(torch.arange(8))
    assert torch.all(env.pool.level[env.tile] == 5)
    assert env.pool.models == models_before  # no new models were compiled
    for i in range(8):
        np.testing.assert_array_equal(env.backend.models[i].geom_size, env.pool.models[int(env.tile[i])].geom_size)
    env.close()


def test_falling_into_a_pit_terminates(terrain_cfg):
    env = LocomotionEnv(terrain_cfg, seed=0)
    env.reset()
    qpos = env.backend.qpos.clone()
    qpos[0, 0] = float(env.pool.sparse_start[env.tile[0]]) + 0.1  # between the platform and the stones
    qpos[0, 2] = -0.2
    env.backend.set_state(torch.tensor([0]), qpos[:1], torch.zeros(1, 18))
    r = env.step(torch.zeros(8, 12))
    assert r.terminated[0] and not r.truncated[0]
    env.close()


def test_a_foot_in_a_pit_terminates_when_asked(terrain_cfg):
    from sparsewalk.eval.crossing import crossing_config

    e = terrain_cfg.env
    cfg = dataclasses.replace(terrain_cfg, env=dataclasses.replace(
        e, termination=dataclasses.replace(e.termination, foot_in_pit=0.15)))
    env = LocomotionEnv(cfg, seed=0)
    env.reset()
    s = env.state
    s.foot_pos = s.foot_pos.clone()
    assert not env._terminated(s).any()  # standing on the platform
    s.foot_pos[3, 2, 2] = -0.2  # one foot 0.2 m below the tops, base still up
    assert env._terminated(s).tolist() == [i == 3 for i in range(8)]
    causes = env.termination_causes(s)  # what scripts/fall_causes.py reports: the test that fired
    assert causes["foot_in_pit"].tolist() == [i == 3 for i in range(8)] and not causes["roll"].any()
    env.close()
    # the crossing eval keeps the paper's falls
    assert crossing_config(cfg, "gaps", 3, 4, 1, 0.8).env.termination.foot_in_pit == 0.0


def test_reaching_the_goal_platform_ends_the_episode_as_a_truncation(terrain_cfg):
    env = LocomotionEnv(terrain_cfg, seed=0)
    env.reset()
    qpos = env.backend.qpos.clone()
    goal = env.pool.sparse_end[env.tile] + terrain_cfg.env.termination.goal_margin
    qpos[0, 0] = float(goal[0]) + 0.05  # standing on the goal platform, past the margin
    qpos[1, 0] = float(goal[1]) - 0.3  # on the goal platform, before the margin
    env.backend.set_state(torch.tensor([0, 1]), qpos[:2], torch.zeros(2, 18))
    r = env.step(torch.zeros(8, 12))
    assert r.truncated[0] and not r.terminated[0]
    assert not r.truncated[1] and not r.terminated[1]
    env.close()


def test_feet_edge_reward_is_gated_by_contact(terrain_cfg):
    from sparsewalk.config import RewardConfig
    from sparsewalk.env.rewards import feet_edge

    env = LocomotionEnv(terrain_cfg, seed=0)
    env.reset()
    s = env.state
    s.feet_edge = torch.tensor([[1.0, 0.5, 0.0, 0.0]] * 8)
    s.foot_contact = torch.tensor([[True, False, True, True]] * 8)
    torch.testing.assert_close(feet_edge(s, RewardConfig()), torch.full((8,), 1.0))
    # a foot placed on a stone edge reads the inner weight from the tile's mask
    pool = env.pool
    t = int(env.tile[0])
    layout = pool.layouts[t]
    stone = layout.boxes[2]
    edge_x = stone[0] - stone[3] / 2 + 0.005
    xy = torch.tensor([[[edge_x, stone[1]], [stone[0] - stone[3] / 2 + 0.04, stone[1]], [stone[0], stone[1]]]])
    codes = pool.edges.codes(torch.tensor([t]), xy)
    if min(stone[3], stone[4]) > 0.1:  # its centre is more than 5 cm from every edge
        assert codes.tolist() == [[1, 2, 0]]
    else:
        assert codes[0, :2].tolist() == [1, 2]
    env.close()


def test_torso_clearance_reward_reads_the_highest_terrain_under_the_torso(terrain_cfg):
    from sparsewalk.env.rewards import torso_clearance

    e = terrain_cfg.env
    cfg = dataclasses.replace(terrain_cfg, env=dataclasses.replace(
        e, rewards=dataclasses.replace(e.rewards, torso_clearance=-10.0, torso_clearance_target=0.3)))
    env = LocomotionEnv(cfg, seed=0)
    try:
        env.reset()
        for _ in range(3):
            env.step(torch.zeros(8, 12))
        s = env.state
        # the same footprint sampled straight from the tiles: 0.05 m apart over x = -0.25..0.25, y = -0.1..0.1
        gx, gy = torch.meshgrid(torch.arange(-0.25, 0.2501, 0.05), torch.arange(-0.1, 0.1001, 0.05), indexing="ij")
        yaw = s.rpy[:, 2:3]
        c, sn = torch.cos(yaw), torch.sin(yaw)
        px = s.base_pos[:, :1] + c * gx.reshape(1, -1) - sn * gy.reshape(1, -1)
        py = s.base_pos[:, 1:2] + sn * gx.reshape(1, -1) + c * gy.reshape(1, -1)
        h = env.sampler.heights(env.tile, torch.stack([px, py], -1)).amax(-1)
        torch.testing.assert_close(s.torso_clearance, s.base_pos[:, 2] - h, atol=1e-5, rtol=0)
        want = (0.3 - (s.base_pos[:, 2] - h)).clamp(min=0)
        torch.testing.assert_close(torso_clearance(s, cfg.env.rewards), want, atol=1e-5, rtol=0)
        assert bool((want > 0).any())  # a robot on the start platform stands lower than 0.3 m
        from sparsewalk.env.rewards import compute_rewards

        _, terms = compute_rewards(s, cfg.env.rewards, env.rewards, env.dt)
        torch.testing.assert_close(terms["torso_clearance"], -10.0 * env.dt * want, atol=1e-6, rtol=0)
    finally:
        env.close()
    # off by default: no term and no clearance computed
    env = LocomotionEnv(terrain_cfg, seed=0)
    try:
        env.reset()
        assert "torso_clearance" not in env.rewards and env.state.torso_clearance is None
    finally:
        env.close()


def test_heightmaps_after_resets_equal_a_full_sample(terrain_cfg):
    e = terrain_cfg.env
    cfg = dataclasses.replace(terrain_cfg, env=dataclasses.replace(
        e, termination=dataclasses.replace(e.termination, episode_s=0.1)))  # resets every 5 steps
    env = LocomotionEnv(cfg, seed=0)
    env.reset()
    gen = torch.Generator().manual_seed(0)
    resets = 0
    for _ in range(12):
        r = env.step(0.3 * torch.randn(8, 12, generator=gen))
        resets += int((r.terminated | r.truncated).sum())
        s = env.state
        full = env.sampler.maps(env.tile, s.base_pos, s.rpy[:, 2], s.foot_pos[..., :2])
        torch.testing.assert_close(env.heightmaps, full, rtol=0, atol=0)
        torch.testing.assert_close(r.obs["policy"][:, -full.shape[1]:], full, rtol=0, atol=0)
    assert resets > 0
    env.close()


def test_hmap_gt_trains_and_resumes_exactly(terrain_cfg, tmp_path):
    from sparsewalk.train.trainer import Trainer

    cfg = dataclasses.replace(terrain_cfg, train=dataclasses.replace(terrain_cfg.train, run_dir=str(tmp_path)))
    a = Trainer(cfg, quiet=True)
    a.train_iteration()
    a.save()
    a.train_iteration()
    straight = {k: v.clone() for k, v in a.policy.state_dict().items()}
    tiles = a.env.tile.clone()
    a.env.close()
    b = Trainer(cfg, resume=True, quiet=True)
    b.train_iteration()
    for k, v in b.policy.state_dict().items():
        torch.testing.assert_close(v, straight[k], rtol=0, atol=0, msg=k)
    torch.testing.assert_close(b.env.tile, tiles)
    b.env.close()


def test_warm_start_can_take_the_curriculum_of_the_run_that_wrote_the_policy(terrain_cfg, tmp_path):
    from sparsewalk.train.checkpoint import CheckpointError
    from sparsewalk.train.trainer import Trainer

    first = Trainer(dataclasses.replace(terrain_cfg, train=dataclasses.replace(
        terrain_cfg.train, run_dir=str(tmp_path / "a"))), quiet=True)
    cur = first.env.curriculum
    cur.level[:] = torch.arange(first.env.num_envs) % 10  # levels a fresh run would not draw
    cur.levels[:] = 7
    cur.cell_fails[0, 3] = 5.0
    first.save()
    first.env.close()
    slim = torch.load(tmp_path / "a" / "policy.pt", weights_only=False)
    assert torch.equal(slim["curriculum"]["level"], cur.level)  # the slim policy records the curriculum
    warm_cfg = lambda name, **kw: dataclasses.replace(terrain_cfg, train=dataclasses.replace(  # noqa: E731
        terrain_cfg.train, run_dir=str(tmp_path / name), init_from=str(tmp_path / "a" / "policy.pt"), **kw))
    warm = Trainer(warm_cfg("b", init_curriculum=True), quiet=True)
    w = warm.env.curriculum
    assert torch.equal(w.levels[:, 1:], cur.levels[:, 1:]) and w.cell_fails[0, 3] == 5.0
    # the reset that started the run kept each env's level on the type it plays
    assert torch.equal(warm.env.pool.level[warm.env.tile], w.level)
    warm.env.close()
    plain = Trainer(warm_cfg("c"), quiet=True)  # without the flag, the curriculum starts afresh
    assert torch.all(plain.env.curriculum.cell_fails == 1.0)
    plain.env.close()
    del slim["curriculum"]  # a policy.pt written before it recorded the curriculum
    torch.save(slim, tmp_path / "old.pt")
    with pytest.raises(CheckpointError, match="holds no terrain curriculum"):
        Trainer(dataclasses.replace(warm_cfg("d", init_curriculum=True), train=dataclasses.replace(
            warm_cfg("d", init_curriculum=True).train, init_from=str(tmp_path / "old.pt"))), quiet=True)
    more = dataclasses.replace(warm_cfg("e", init_curriculum=True), env=dataclasses.replace(
        terrain_cfg.env, num_envs=terrain_cfg.env.num_envs * 2))
    with pytest.raises(CheckpointError, match="same --env.num-envs"):
        Trainer(more, quiet=True)


def test_warm_start_from_a_blind_policy(tiny_cfg, terrain_cfg, tmp_path):
    from sparsewalk.train.trainer import Trainer, warm_start

    blind = Trainer(dataclasses.replace(tiny_cfg, train=dataclasses.replace(tiny_cfg.train,
                                                                             run_dir=str(tmp_path / "b"))), quiet=True)
    blind.ppo.learning_rate = 3e-5  # as if the adaptive schedule had brought it down
    blind.policy.actor_norm.count.fill_(1e6)  # as if it had trained
    blind.save()
    blind.env.close()
    cfg = dataclasses.replace(terrain_cfg, train=dataclasses.replace(
        terrain_cfg.train, run_dir=str(tmp_path / "h"), init_from=str(tmp_path / "b" / "policy.pt")))
    warm = Trainer(cfg, quiet=True)
    w_new = warm.policy.actor[0].weight
    w_old = blind.policy.actor[0].weight
    torch.testing.assert_close(w_new[:, :450], w_old)
    assert torch.all(w_new[:, 450:] == 0)
    # the heightmap inputs start with no statistics of their own: the first batch sets them
    norm = warm.policy.actor_norm
    assert torch.all(norm.count[450:] == 0) and torch.all(norm.count[:450] == 1e6)
    older = {k: (v[0].clone() if k.endswith("norm.count") else v) for k, v in blind.policy.state_dict().items()}
    assert older["actor_norm.count"].dim() == 0  # a checkpoint from before the count was per input
    warm_start(warm.policy, older)
    assert torch.all(norm.count[450:] == 0) and torch.all(norm.count[:450] == 1e6)
    # policy.pt records its learning rate, so the warm start begins there, not at ppo.learning_rate
    assert warm.ppo.learning_rate == pytest.approx(3e-5)
    warm.env.close()
    # a policy.pt written before it recorded its rate starts at the bottom of the adaptive range
    old_slim = torch.load(tmp_path / "b" / "policy.pt", weights_only=False)
    del old_slim["learning_rate"]
    torch.save(old_slim, tmp_path / "old_policy.pt")
    warm = Trainer(dataclasses.replace(cfg, train=dataclasses.replace(
        cfg.train, run_dir=str(tmp_path / "h0"), init_from=str(tmp_path / "old_policy.pt"))), quiet=True)
    assert warm.ppo.learning_rate == pytest.approx(1e-5)
    warm.env.close()
    # from the training checkpoint the run starts at the lower, adapted learning rate
    cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, run_dir=str(tmp_path / "h2"),
                                                             init_from=str(tmp_path / "b" / "checkpoint.pt")))
    warm = Trainer(cfg, quiet=True)
    assert warm.ppo.learning_rate == pytest.approx(3e-5)
    assert all(g["lr"] == pytest.approx(3e-5) for g in warm.ppo.optimizer.param_groups)
    warm.env.close()


def test_crossing_eval_reports_the_paper_metrics(tiny_run_policy):
    from sparsewalk.eval.crossing import evaluate_crossing
    from sparsewalk.eval.policy_io import deterministic_actor, load_policy

    policy, cfg, _ = load_policy(tiny_run_policy)
    r = evaluate_crossing(deterministic_actor(policy), cfg, "gaps", 0, robots=6, tiles=2, progress=False)
    assert r["robots"] == 6 and r["tiles"] <= 2
    for k in ("success_rate", "traversal_rate", "mev"):
        assert 0.0 <= r[k] <= 1.0
    assert r["success_rate"] <= r["traversal_rate"] + 1e-9


def test_batched_sweep_plays_the_one_cell_tiles_with_the_robots_split_evenly(tiny_run_policy):
    from sparsewalk.env import LocomotionEnv
    from sparsewalk.eval.crossing import crossing_config, evaluate_sweep
    from sparsewalk.eval.policy_io import deterministic_actor, load_policy

    policy, cfg, _ = load_policy(tiny_run_policy)
    cells = [("gaps", 0), ("stepping_stones", 3), ("balance_beams", 1)]
    env = LocomotionEnv(crossing_config(cfg, "mixed", -1, 12, 2, 0.8), seed=1, cells=cells)
    assert len(env.pool) == 6 and env.cells[1] == ("stepping_stones_low", 3)
    for c, (t, lv) in enumerate(env.cells):  # the very tiles of each cell's one-cell eval
        one = LocomotionEnv(crossing_config(cfg, t, lv, 4, 2, 0.8), seed=1)
        for v in range(2):
            mine = env.pool.layouts[2 * c + v]
            assert (mine.type, mine.level) == (t, lv)
            assert np.array_equal(mine.boxes, one.pool.layouts[v].boxes) and mine.pit_depth == one.pool.layouts[v].pit_depth
        one.close()
    for _ in range(2):  # every episode of a robot plays its tile: 4 robots a cell, 2 on each of its tiles
        env.reset()
        assert env.tile.tolist() == [0, 1, 0, 1, 2, 3, 2, 3, 4, 5, 4, 5]
        assert torch.all(env.state.base_pos[:, 0] < env.pool.sparse_start[env.tile])
    env.close()
    rows = evaluate_sweep(deterministic_actor(policy), cfg, cells, robots=4, tiles=2, progress=False, episode_s=1.0)
    assert [(r["terrain"], r["level"], r["robots"], r["tiles"]) for r in rows] == [
        ("gaps", 0, 4, 2), ("stepping_stones_low", 3, 4, 2), ("balance_beams", 1, 4, 2)]
    for r in rows:
        assert sorted(r["per_tile"]) == [0, 1] and all(0.0 <= r[k] <= 1.0 for k in ("success_rate", "traversal_rate", "mev"))
    with pytest.raises(ConfigError, match="multiple of the cells"):
        LocomotionEnv(crossing_config(cfg, "mixed", -1, 5, 2, 0.8), seed=1, cells=cells)


def test_crossing_eval_starts_every_robot_on_the_start_platform_of_the_papers_tiles(tiny_run_policy):
    """Even for a policy trained with on-track starts (curriculum.spawn_on_track) on an easier
    training-only terrain (smaller gaps): the eval tiles are always Appendix B's."""
    from sparsewalk.config import TerrainConfig
    from sparsewalk.env import LocomotionEnv
    from sparsewalk.eval.crossing import crossing_config
    from sparsewalk.eval.play import one_tile_config
    from sparsewalk.eval.policy_io import load_policy

    _, cfg, _ = load_policy(tiny_run_policy)
    easy = TerrainConfig(stone_gap_x=(0.02, 0.25), stone_gap_y=(0.01, 0.175))
    cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, terrain_cfg=easy, curriculum=dataclasses.replace(
        cfg.env.curriculum, spawn_on_track=1.0), depth=dataclasses.replace(cfg.env.depth, noise_scale=(0.0, 1.5))))
    ecfg = crossing_config(cfg, "stepping_stones_low", 3, robots=8, tiles=2, vx=0.8)
    assert ecfg.env.terrain_cfg == TerrainConfig() and one_tile_config(cfg, "gaps", 3).env.terrain_cfg == TerrainConfig()
    assert ecfg.env.depth.noise_scale == (1.0, 1.0) and ecfg.env.depth.noise  # the nominal sensor model
    env = LocomotionEnv(ecfg, seed=0)
    env.reset()
    assert not env.on_track.any()
    assert torch.all(env.state.base_pos[:, 0] < env.pool.sparse_start[env.tile])
    # level 3 of Appendix B: 0.2 m gaps along x (0.175 + 3/9 * 0.075), not the easy terrain's 0.097 m
    assert all(abs(t.params["gap_x"] - 0.2) < 1e-9 for t in env.pool.layouts)
    env.close()


def test_play_on_a_tile_and_flat_eval_refusal(terrain_cfg, tmp_path, capsys):
    import imageio.v3 as iio

    from sparsewalk.cli import main
    from sparsewalk.train.trainer import Trainer

    t = Trainer(dataclasses.replace(terrain_cfg, train=dataclasses.replace(terrain_cfg.train, run_dir=str(tmp_path))),
                quiet=True)
    t.save()
    t.env.close()
    ck = str(tmp_path / "policy.pt")
    out = tmp_path / "tile.gif"
    assert main(["play", "--checkpoint", ck, "--out", str(out), "--seconds", "0.4", "--width", "64", "--height",
                 "48", "--fps", "10", "--terrain", "gaps", "--level", "2"]) == 0
    assert iio.imread(out, index=None).shape[0] == 4
    capsys.readouterr()
    assert main(["eval", "--checkpoint", ck, "--episodes", "2", "--quiet"]) == 2
    assert "--terrain TYPE --level L" in capsys.readouterr().err


def test_spawn_on_track_starts_on_a_foothold_and_leaves_the_level_alone(terrain_cfg):
    e = terrain_cfg.env
    cfg = dataclasses.replace(terrain_cfg, env=dataclasses.replace(
        e, curriculum=dataclasses.replace(e.curriculum, spawn_on_track=1.0)))
    env = LocomotionEnv(cfg, seed=0)
    env.reset()
    q = env.backend.qpos
    start, end = env.pool.sparse_start[env.tile], env.pool.sparse_end[env.tile]
    assert bool(((q[:, 0] > start) & (q[:, 0] < end)).all()) and bool(env.on_track.all())
    # every spawn point is the centre of a foothold: the terrain right under it is a top, not the pit
    idx, ok = env.sampler.cells(env.tile, q[:, None, :2].float())
    under = env.pool.heights.view(-1)[idx].squeeze(-1)
    assert bool(ok.all()) and bool((under > -0.1).all())
    levels = env.curriculum.level.clone()
    env._update_curriculum(torch.arange(env.num_envs), env.state)
    assert torch.equal(env.curriculum.level, levels)
    env.close()


def test_spawn_y_jitter_moves_starts_sideways_on_the_platform_and_never_in_the_eval(terrain_cfg):
    from sparsewalk.config import ConfigError
    from sparsewalk.eval.crossing import crossing_config

    e = terrain_cfg.env
    cfg = dataclasses.replace(terrain_cfg, env=dataclasses.replace(
        e, num_envs=32, curriculum=dataclasses.replace(e.curriculum, spawn_y_jitter=0.2)))
    env = LocomotionEnv(cfg, seed=0)
    env.reset()
    dy = env.backend.qpos[:, 1] - env.pool.spawn[env.tile, 1]
    assert bool((dy.abs() <= 0.2 + 1e-6).all()) and float(dy.abs().max()) > 0.1 and float(dy.std()) > 0.05
    assert torch.allclose(env.spawn_xy[:, 1], env.backend.qpos[:, 1].float())
    assert torch.all(env.backend.qpos[:, 0] < env.pool.sparse_start[env.tile])  # still on the start platform
    env.close()
    assert crossing_config(cfg, "gaps", 2, 4, 1, 0.8).env.curriculum.spawn_y_jitter == 0.0
    with pytest.raises(ConfigError, match="spawn_y_jitter"):
        dataclasses.replace(e.curriculum, spawn_y_jitter=-0.1)


def test_heightmap_encoder_trains_loads_exports_and_is_refused_elsewhere(terrain_cfg, tmp_path):
    from sparsewalk.algo.actor_critic import MapEncodedMLP, in_features
    from sparsewalk.config import ConfigError
    from sparsewalk.deploy.export import export_onnx, max_abs_difference
    from sparsewalk.env.observations import HEIGHTMAP_DIM
    from sparsewalk.eval.policy_io import load_policy
    from sparsewalk.train import checkpoint as ckpt
    from sparsewalk.train.trainer import Trainer

    cfg = dataclasses.replace(terrain_cfg, ppo=dataclasses.replace(terrain_cfg.ppo, map_encoder=(24, 8)),
                              train=dataclasses.replace(terrain_cfg.train, run_dir=str(tmp_path / "enc")))
    t = Trainer(cfg, quiet=True)
    for net, dim in ((t.policy.actor, 450 + HEIGHTMAP_DIM), (t.policy.critic, 52 + HEIGHTMAP_DIM)):
        assert isinstance(net, MapEncodedMLP) and in_features(net) == dim
        assert net.encoder[0][0].in_features == HEIGHTMAP_DIM and net.head[0].in_features == dim - HEIGHTMAP_DIM + 8
    # the head sees the encoding of the last HEIGHTMAP_DIM inputs and the rest as they are
    x = torch.randn(5, 450 + HEIGHTMAP_DIM)
    a = t.policy.actor
    want = a.head(torch.cat([x[:, :450], a.encoder(x[:, 450:])], -1))
    torch.testing.assert_close(a(x), want, rtol=1e-5, atol=1e-6)  # split first-layer product: other sum order
    before = a.encoder[0][0].weight.clone()
    t.train_iteration()
    assert not torch.equal(before, a.encoder[0][0].weight)  # the encoder learns
    t.save()
    t.env.close()
    policy, pcfg, _ = load_policy(tmp_path / "enc" / "policy.pt")
    assert pcfg.ppo.map_encoder == (24, 8) and isinstance(policy.actor, MapEncodedMLP)
    onnx = export_onnx(policy, pcfg, tmp_path / "enc.onnx")
    assert max_abs_difference(policy, pcfg, onnx) <= 1e-4
    # a checkpoint with the encoder does not load into a config without it, and the message names the field
    with pytest.raises(ckpt.CheckpointError, match="ppo.map_encoder"):
        ckpt.check_compatible(pcfg, terrain_cfg, "enc/policy.pt")
    with pytest.raises(ConfigError, match="map_encoder"):
        dataclasses.replace(terrain_cfg.ppo, map_encoder=(0,))
    # a plain MLP over the o_t history seeds the encoded policy's head; the encoding's inputs start at zero
    from sparsewalk.algo.actor_critic import ActorCritic
    from sparsewalk.train.trainer import warm_start

    blind = ActorCritic(450, 52, 12, terrain_cfg.ppo.actor_hidden, terrain_cfg.ppo.critic_hidden)
    copied = warm_start(policy, blind.state_dict())
    w = policy.actor.head[0].weight
    torch.testing.assert_close(w[:, :450], blind.actor[0].weight, rtol=0, atol=0)
    assert torch.all(w[:, 450:] == 0) and "actor.head.2.weight" in copied
    torch.testing.assert_close(policy.critic.head[0].weight[:, :52], blind.critic[0].weight, rtol=0, atol=0)
    assert not any(".encoder." in k for k in copied)
    # a plain MLP that saw the maps directly has nothing that fits the head's first layer
    plain = ActorCritic(450 + HEIGHTMAP_DIM, 52 + HEIGHTMAP_DIM, 12, terrain_cfg.ppo.actor_hidden,
                        terrain_cfg.ppo.critic_hidden)
    assert "actor.head.0.weight" not in warm_start(policy, plain.state_dict())
    pytest.importorskip("rsl_rl")
    from sparsewalk.integrations.rsl_rl import train_rsl_rl

    with pytest.raises(ConfigError, match="map-encoder"):
        train_rsl_rl(cfg)


def test_state_onto_a_pool_of_another_size_keeps_the_curriculum_and_restarts_the_episodes(terrain_cfg):
    e = terrain_cfg.env  # with per-tile failure counts, whose size is the pool's
    terrain_cfg = dataclasses.replace(terrain_cfg, env=dataclasses.replace(
        e, curriculum=dataclasses.replace(e.curriculum, tile_focus=0.5)))
    env = LocomotionEnv(terrain_cfg, seed=0)
    env.reset()
    for _ in range(3):
        env.step(torch.zeros(env.num_envs, 12))
    cur = env.curriculum
    cur.level[:] = torch.tensor([0, 1, 2, 3, 4, 5, 6, 7])  # levels the fresh env below would not draw
    cur.levels[:, cur.type_ids["stepping_stones_low"]] = cur.level
    st = env.state_dict()
    assert st["pool_size"] == len(env.pool) == 20
    # the same pool: the episodes continue exactly
    same = LocomotionEnv(terrain_cfg, seed=5)
    assert same.load_state_dict(st) is True
    torch.testing.assert_close(same.state.base_pos, env.state.base_pos)
    same.close()
    # four tiles per level instead of two: the curriculum carries over, the episodes restart on the new tiles
    e = terrain_cfg.env
    bigger = dataclasses.replace(terrain_cfg, env=dataclasses.replace(
        e, curriculum=dataclasses.replace(e.curriculum, variants=4)))
    new = LocomotionEnv(bigger, seed=5)
    assert len(new.pool) == 40
    assert new.load_state_dict(st) is False
    torch.testing.assert_close(new.curriculum.level, cur.level)
    torch.testing.assert_close(new.curriculum.levels, cur.levels)
    new.reset()
    assert torch.equal(new.pool.level[new.tile], cur.level)  # each env restarts at the level it had reached
    assert torch.all(new.state.base_pos[:, 0] < new.pool.sparse_start[new.tile])  # on the start platform
    # the tiles' failure counts start afresh for the new pool, and its draws are recorded
    assert new.curriculum.tile_fails.shape == (40,) and torch.all(new.curriculum.tile_fails == 1)
    assert torch.equal(new.curriculum.tile, new.tile)
    # a state from before pool sizes were saved: the caller says the pool is new
    old = {k: v for k, v in st.items() if k != "pool_size"}
    again = LocomotionEnv(bigger, seed=5)
    assert again.load_state_dict(old, new_pool=True) is False
    torch.testing.assert_close(again.curriculum.level, cur.level)
    for x in (env, new, again):
        x.close()
