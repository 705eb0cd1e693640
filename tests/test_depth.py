"""The depth camera: ray caster vs MuJoCo's renderer, intrinsics, preprocessing, noise, timing and plumbing."""

import dataclasses
import math

import numpy as np
import pytest
import torch

import sparsewalk  # noqa: F401  (selects the offscreen GL backend before mujoco loads)
from sparsewalk.config import TERRAIN_TYPES, Config, ConfigError, DepthConfig, SimConfig, TerrainConfig
from sparsewalk.robots import lite3
from sparsewalk.sensors.depth import (DepthCamera, DepthStream, RendererDepth, add_noise, preprocess,
                                      sample_poses)
from sparsewalk.terrain.world import TerrainPool

CLEAN = DepthConfig(noise=False)
JOINTS = (np.asarray(lite3.JOINT_LOWER), np.asarray(lite3.JOINT_UPPER))


@pytest.fixture(scope="module")
def pool():
    # one tile of every type; levels vary with the type so that easy and hard tiles both appear
    layouts_pools = [TerrainPool((t,), TerrainConfig(), SimConfig(), 1, seed=k, levels=(3 * k % 10,))
                     for k, t in enumerate(TERRAIN_TYPES)]
    return layouts_pools


@pytest.fixture(scope="module")
def oracle():
    r = RendererDepth(CLEAN)
    yield r
    r.close()


@pytest.mark.parametrize("k", range(len(TERRAIN_TYPES)), ids=list(TERRAIN_TYPES))
def test_ray_cast_matches_the_renderer_on_every_terrain(pool, oracle, k):
    p = pool[k]
    cam = DepthCamera(CLEAN, p.layouts, p.models[0])
    rng = np.random.default_rng(k)
    tiles = np.zeros(20, dtype=np.int64)
    qpos = sample_poses(p.layouts, tiles, rng, p.models[0].nq, JOINTS)
    mine = np.clip(cam.render(tiles, qpos), CLEAN.near, CLEAN.far)
    ref = np.clip(np.stack([oracle.render(p.models[0], q) for q in qpos]), CLEAN.near, CLEAN.far)
    assert mine.shape == (20, 58, 87)
    agree = float((np.abs(mine - ref) <= 0.01).mean())
    assert agree >= 0.99, f"{TERRAIN_TYPES[k]}: {agree:.4f} of pixels within 1 cm"
    # the scene is not trivially empty: terrain is in range in most images
    assert (mine < CLEAN.far).mean() > 0.3


def test_the_robot_legs_appear_when_they_swing_into_view(pool, oracle):
    p = pool[-1]  # flat tile
    cam = DepthCamera(CLEAN, p.layouts, p.models[0])
    bare = DepthCamera(CLEAN, p.layouts, p.models[0], include_robot=False)
    rng = np.random.default_rng(0)
    tiles = np.zeros(64, dtype=np.int64)
    qpos = sample_poses(p.layouts, tiles, rng, p.models[0].nq, JOINTS)
    with_robot, without = cam.render(tiles, qpos), bare.render(tiles, qpos)
    leg_px = (np.abs(with_robot - without) > 0.01).sum(axis=(1, 2))
    k = int(np.argmax(leg_px))
    assert leg_px[k] > 20, "no sampled pose shows a leg"
    assert (with_robot[k] <= without[k] + 1e-6).all()  # legs only ever occlude the terrain
    ref = np.clip(oracle.render(p.models[0], qpos[k]), CLEAN.near, CLEAN.far)
    assert (np.abs(np.clip(with_robot[k], CLEAN.near, CLEAN.far) - ref) <= 0.01).mean() >= 0.99


def test_centre_ray_depth_on_flat_ground_is_height_over_sine_pitch(pool):
    p = pool[-1]
    cfg = DepthConfig(noise=False, height=59, width=87)  # odd height: row 29 is the optical axis
    cam = DepthCamera(cfg, p.layouts, p.models[0])
    q = np.zeros((1, p.models[0].nq))
    q[0, :3] = [1.0, 0.0, 0.3]
    q[0, 3] = 1.0
    q[0, 7:] = lite3.DEFAULT_POSE
    d = cam.render([0], q)[0]
    cam_z = 0.3 + cfg.mount_pos[2]
    expected = cam_z / math.sin(math.radians(cfg.mount_pitch_deg))
    assert d[29, 43] == pytest.approx(expected, abs=1e-4)
    # z-depth is constant along an image row on flat ground seen by an unrolled camera
    np.testing.assert_allclose(d[29], expected, atol=1e-4)


def test_preprocess_clips_normalises_and_fills_invalid_pixels():
    raw = np.array([0.0, 0.1, 0.2, 1.1, 2.0, 5.0, np.nan, np.inf])
    out = preprocess(raw, 0.2, 2.0)
    np.testing.assert_allclose(out, [0.5, -0.5, -0.5, 0.0, 0.5, 0.5, 0.5, 0.5], atol=1e-12)
    torch.testing.assert_close(preprocess(torch.tensor(raw), 0.2, 2.0), torch.tensor(out))


def test_noise_models_each_do_what_they_say():
    g = torch.Generator().manual_seed(0)
    flat = torch.full((64, 40, 60), 1.0)
    far = torch.full((64, 40, 60), 2.0)
    only = dict(noise_std_base=0.0, noise_std_per_m2=0.0, dropout_prob=0.0, holes_per_frame=0.0, edge_noise_prob=0.0)
    # Gaussian std grows with the square of the distance
    gauss = DepthConfig(**{**only, "noise_std_base": 0.002, "noise_std_per_m2": 0.004})
    s1 = (add_noise(flat, gauss, g) - 1.0).std().item()
    s2 = (add_noise(far, gauss, g) - 2.0).std().item()
    assert s1 == pytest.approx(0.006, rel=0.05) and s2 == pytest.approx(0.018, rel=0.05)
    # dropouts: the given share of pixels goes missing (0)
    drop = add_noise(flat, DepthConfig(**{**only, "dropout_prob": 0.1}), g)
    assert (drop == 0).float().mean().item() == pytest.approx(0.1, abs=0.01)
    assert ((drop == 0) | (drop == 1.0)).all()
    # holes: contiguous missing blobs, about holes_per_frame per frame
    holes = add_noise(flat, DepthConfig(**{**only, "holes_per_frame": 2.0, "hole_radius_px": (3.0, 3.0)}), g)
    per_frame = (holes == 0).sum(dim=(1, 2)).float()
    assert 0 < per_frame.mean() < 2 * math.pi * 9 + 10
    # discontinuity noise touches only pixels next to a depth step
    step = torch.ones(64, 40, 60)
    step[:, :, 30:] = 2.0
    edged = add_noise(step, DepthConfig(**{**only, "edge_noise_prob": 1.0}), g)
    changed = edged != step
    assert changed[:, :, 29].all()  # the near side goes missing or flies to the far depth
    assert (changed[:, :, 30] == (edged[:, :, 30] == 0)).all()  # the far side can only go missing
    assert not changed[:, :, :29].any() and not changed[:, :, 31:].any()
    assert set(edged[changed].unique().tolist()) <= {0.0, 2.0}


def test_noise_scale_goes_from_clean_frames_to_heavier_noise_per_episode():
    step = torch.ones(6, 40, 60)
    step[:, :, 30:] = 2.0
    cfg = DepthConfig()
    clean = add_noise(step, cfg, torch.Generator().manual_seed(0), torch.zeros(6))
    assert torch.equal(clean, step)  # a factor of 0: no noise of any kind
    one = add_noise(step, cfg, torch.Generator().manual_seed(0), torch.ones(6))
    assert torch.equal(one, add_noise(step, cfg, torch.Generator().manual_seed(0)))  # 1 is the model itself
    twice = add_noise(step, cfg, torch.Generator().manual_seed(0), torch.full((6,), 2.0))
    assert (twice == 0).sum() > 1.5 * (one == 0).sum()
    side = (slice(None), slice(None), slice(0, 25))  # away from the step: Gaussian noise alone
    sd_twice = (twice - step)[side][twice[side] > 0].std().item()  # floats: pytest 9.2's approx rejects 0-d tensors
    assert sd_twice == pytest.approx(2 * (one - step)[side][one[side] > 0].std().item(), rel=0.1)
    # drawn per episode only when the range is not (1, 1)
    n = 100
    wide = DepthConfig(height=8, width=8, noise_scale=(0.0, 1.5))
    stream = DepthStream(wide, CountingCamera(), n, control_dt=0.02, gen=torch.Generator().manual_seed(2))
    stream.reset(torch.arange(n), torch.zeros(n, dtype=torch.long), torch.zeros(n, 19, dtype=torch.float64))
    f = stream.noise_scale
    assert 0.0 <= f.min() < 0.2 and 1.3 < f.max() <= 1.5 and torch.equal(stream.state_dict()["noise_scale"], f)
    fixed = DepthStream(DepthConfig(height=8, width=8), CountingCamera(), n, 0.02, torch.Generator().manual_seed(2))
    fixed.reset(torch.arange(n), torch.zeros(n, dtype=torch.long), torch.zeros(n, 19, dtype=torch.float64))
    assert not fixed.scaled and torch.equal(fixed.noise_scale, torch.ones(n))
    with pytest.raises(ConfigError, match="DepthConfig.noise_scale"):
        DepthConfig(noise_scale=(1.5, 0.5))


class CountingCamera:
    """Stand-in camera: every pixel of an image holds the env's qpos[0] (where the test writes the step / 2)."""

    def render(self, tiles, qpos, jitter=None):
        return np.broadcast_to(np.asarray(qpos)[:, :1, None], (len(qpos), 8, 8)).astype(np.float32).copy()


def test_frames_arrive_at_10_hz_with_their_latency_and_keep_the_two_latest():
    cfg = DepthConfig(height=8, width=8, near=0.0001, far=20.0, noise=False, latency_s=(0.04, 0.04))
    n = 3
    stream = DepthStream(cfg, CountingCamera(), n, control_dt=0.02, gen=torch.Generator().manual_seed(0))
    assert stream.period == 5
    qpos = torch.zeros(n, 19, dtype=torch.float64)
    qpos[:, 0] = 0.05  # the reset frame reads 0.1
    stream.reset(torch.arange(n), torch.zeros(n, dtype=torch.long), qpos)
    assert stream.latency.tolist() == [2, 2, 2]
    seen = []
    for k in range(1, 31):
        qpos[:, 0] = k / 2
        stream.step(torch.full((n,), k), torch.zeros(n, dtype=torch.long), qpos, torch.zeros(n, dtype=torch.bool))
        seen.append(stream.frames[:, :, 0, 0].clone())
    denorm = lambda x: (x + 0.5) * (cfg.far - cfg.near) + cfg.near  # noqa: E731
    for e in range(n):
        phase = int(stream.phase[e])
        captures = [k for k in range(1, 31) if (k + phase) % 5 == 0]
        for k in range(1, 31):
            visible = [c for c in captures if c + 2 <= k]
            latest = (2 * denorm(seen[k - 1][e])).tolist()
            want = ([0.1, 0.1] + visible)[-2:]
            assert latest == pytest.approx(want, abs=1e-3), (e, k)


def test_latency_and_jitter_are_random_per_episode_with_noise_on():
    cfg = DepthConfig(height=8, width=8, latency_s=(0.0, 0.08))
    n = 200
    stream = DepthStream(cfg, CountingCamera(), n, control_dt=0.02, gen=torch.Generator().manual_seed(1))
    stream.reset(torch.arange(n), torch.zeros(n, dtype=torch.long), torch.zeros(n, 19, dtype=torch.float64))
    assert set(stream.latency.tolist()) == {0, 1, 2, 3, 4}
    assert stream.jitter[:, :3].abs().max() <= cfg.pos_jitter + 1e-9
    assert stream.jitter[:, 3].abs().max() <= math.radians(cfg.pitch_jitter_deg) + 1e-9
    assert stream.jitter.std(0).min() > 0


def test_env_observes_two_depth_frames_and_resumes_them(tiny_cfg):
    from sparsewalk.env import LocomotionEnv

    e = tiny_cfg.env
    cfg = dataclasses.replace(tiny_cfg, env=dataclasses.replace(
        e, num_envs=4, terrain="stepping_stones", depth=DepthConfig(enabled=True),
        curriculum=dataclasses.replace(e.curriculum, variants=1, max_init_level=1)))
    env = LocomotionEnv(cfg, seed=0)
    obs = env.reset()
    assert obs["depth"].shape == (4, 2, 58, 87)
    assert obs["depth"].min() >= -0.5 and obs["depth"].max() <= 0.5
    assert torch.equal(obs["depth"][:, 0], obs["depth"][:, 1])  # a reset fills both frames
    a = torch.zeros(4, 12)
    for _ in range(7):
        obs = env.step(a).obs
    assert not torch.equal(obs["depth"][:, 0], obs["depth"][:, 1])  # a new frame has arrived by now
    st = env.state_dict()
    nxt = [env.step(a).obs["depth"] for _ in range(6)]
    env.load_state_dict(st)
    again = [env.step(a).obs["depth"] for _ in range(6)]
    for x, y in zip(nxt, again):
        torch.testing.assert_close(x, y, rtol=0, atol=0)
    env.close()


@pytest.mark.parametrize("kwargs, needle", [
    ({"height": 4}, "DepthConfig.height"),
    ({"width": 2000}, "DepthConfig.width"),
    ({"hfov_deg": 170.0}, "DepthConfig.hfov_deg"),
    ({"mount_pos": (0.1, 0.0, 0.0)}, "outside the torso box"),
    ({"near": 2.0, "far": 1.0}, "0 < near < far"),
    ({"dropout_prob": 1.5}, "probability"),
])
def test_bad_camera_settings_are_clear_errors(kwargs, needle):
    with pytest.raises(ConfigError, match=needle):
        DepthConfig(**kwargs)


def test_rate_latency_and_terrain_are_checked_against_the_env():
    base = Config()
    with pytest.raises(ConfigError, match="divisor of the 50 Hz control rate"):
        dataclasses.replace(base, env=dataclasses.replace(base.env, depth=DepthConfig(rate_hz=7.0)))
    with pytest.raises(ConfigError, match="below one frame period"):
        dataclasses.replace(base, env=dataclasses.replace(base.env, depth=DepthConfig(latency_s=(0.0, 0.1))))
    with pytest.raises(ConfigError, match="only with a terrain"):
        dataclasses.replace(base, env=dataclasses.replace(base.env, depth=DepthConfig(enabled=True)))


def test_bench_depth_prints_its_figures_line(capsys):
    from sparsewalk.cli import main

    assert main(["bench", "depth", "--num-envs", "8", "--repeats", "1", "--check", "4"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("ms_per_image=") and " agree_1cm=" in last
    assert float(last.split("agree_1cm=")[1]) >= 0.99


def test_play_show_depth_writes_a_strip_and_needs_a_tile(tiny_run_policy, tmp_path, capsys):
    import imageio.v3 as iio

    from sparsewalk.cli import main

    out = tmp_path / "strip.png"
    assert main(["play", "--checkpoint", tiny_run_policy, "--show", "depth", "--terrain", "gaps", "--level", "1",
                 "--frames", "2", "--start-s", "0", "--out", str(out)]) == 0
    img = iio.imread(out)
    assert img.ndim == 3 and img.shape[0] > 100 and img.std() > 0
    capsys.readouterr()
    assert main(["play", "--checkpoint", tiny_run_policy, "--show", "depth", "--out", str(out)]) == 2
    assert "needs a tile" in capsys.readouterr().err
