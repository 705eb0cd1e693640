"""Deployment runner: start-up checks, safety stops, preprocessing, replay determinism, sim2sim and bench."""

import dataclasses
import math

import numpy as np
import pytest

from sparsewalk.deploy.interface import DepthFrame, Imu, Joints, RobotInfo
from sparsewalk.robots import lite3


@pytest.fixture(scope="module")
def paper_onnx(paper_checkpoint, tmp_path_factory):
    from sparsewalk.deploy.export import export_onnx
    from sparsewalk.eval.policy_io import load_policy

    policy, cfg, _ = load_policy(paper_checkpoint)
    return str(export_onnx(policy, cfg, tmp_path_factory.mktemp("onnx") / "policy.onnx"))


class FakeRobot:
    """Standing still; fields can be changed between ticks to provoke the checks."""

    def __init__(self, joint_names=None, hz=50.0, depth=True):
        self.names = list(joint_names or lite3.JOINT_NAMES)
        self.hz, self.t = hz, 0.0
        self.quat = np.array([1.0, 0.0, 0.0, 0.0])
        self.ang_vel = np.zeros(3)
        self.pos = np.asarray(lite3.DEFAULT_POSE, dtype=float)
        self.proprio_stamp_lag = 0.0
        self.depth_on = depth
        self.depth_stamp = 0.0
        self.depth_value = 1.0
        self.written, self.damped = [], 0

    def info(self):
        return RobotInfo(self.names, self.hz)

    def now(self):
        return self.t

    def read_imu(self):
        return Imu(self.ang_vel.copy(), self.quat.copy(), self.t - self.proprio_stamp_lag)

    def read_joints(self):
        return Joints(self.pos.copy(), np.zeros(12), self.t - self.proprio_stamp_lag)

    def read_depth(self):
        if not self.depth_on:
            return None
        return DepthFrame(np.full((58, 87), self.depth_value, np.float32), 45.84, 52.33, 43.5, 29.0, self.depth_stamp)

    def write_targets(self, targets, kp, kd):
        self.written.append((targets.copy(), kp.copy(), kd.copy()))

    def damp(self):
        self.damped += 1

    def wait_until(self, t):
        self.t = t


def runner(path, robot, **kw):
    from sparsewalk.deploy.runner import PolicyRunner

    return PolicyRunner(path, robot, **kw)


def test_a_mismatched_robot_is_refused_at_start_up(paper_onnx, tiny_run_policy, tmp_path):
    from sparsewalk.deploy.runner import DeployError

    swapped = list(lite3.JOINT_NAMES)
    swapped[0], swapped[1] = swapped[1], swapped[0]
    with pytest.raises(DeployError, match="joint order mismatch"):
        runner(paper_onnx, FakeRobot(joint_names=swapped))
    with pytest.raises(DeployError, match="control rate mismatch: the policy was trained at 50 Hz"):
        runner(paper_onnx, FakeRobot(hz=100.0))
    # a graph that needs ground-truth heightmaps cannot run on an adapter without a mapping source
    with pytest.raises(DeployError, match="has no read_heightmaps"):
        runner(hmap_onnx(tiny_run_policy, tmp_path)[0], FakeRobot(depth=False))


def hmap_onnx(tiny_run_policy, tmp_path):
    """An untrained small MLP over [history, H^b, H^f] (the hmap_gt graph), exported."""
    from sparsewalk.algo.actor_critic import ActorCritic
    from sparsewalk.deploy.export import export_onnx
    from sparsewalk.env.observations import obs_dims
    from sparsewalk.eval.policy_io import load_policy

    _, cfg, _ = load_policy(tiny_run_policy)
    cfg = dataclasses.replace(cfg, preset="hmap_gt", env=dataclasses.replace(
        cfg.env, policy_heightmaps=True, terrain="gaps", privileged_heightmaps=True))
    a, c = obs_dims(cfg.env)
    torch = pytest.importorskip("torch")
    torch.manual_seed(0)
    policy = ActorCritic(a, c, 12, (32, 32), (32, 32))
    path = export_onnx(policy, cfg, tmp_path / "hm.onnx")
    return str(path), policy, cfg


def test_hmap_gt_graph_takes_the_heightmaps_from_the_adapter(tiny_run_policy, tmp_path):
    from sparsewalk.config import TerrainConfig
    from sparsewalk.deploy.adapters import RecordingRobot, ReplayRobot, SimRobot
    from sparsewalk.deploy.export import max_abs_difference, read_metadata
    from sparsewalk.terrain.generators import generate

    path, policy, cfg = hmap_onnx(tiny_run_policy, tmp_path)
    assert max_abs_difference(policy, cfg, path) <= 1e-4
    meta = read_metadata(path)
    assert meta["heightmaps"]["body"]["shape"] == [33, 17] and meta["heightmaps"]["feet"]["shape"] == [4, 5, 5]
    layout = generate("stepping_stones_low", 2, TerrainConfig(), np.random.default_rng(0))
    assert meta["heading"]["gain"] == cfg.env.commands.heading_gain  # how training steered (sim2sim does the same)
    sim = RecordingRobot(SimRobot(layout, meta, seed=0))
    turned = SimRobot(layout, meta, seed=0)
    turned.data.qpos[3:7] = [np.cos(0.3), 0.0, 0.0, np.sin(0.3)]  # 0.6 rad about z
    assert turned.yaw() == pytest.approx(0.6) and sim.robot.yaw() == pytest.approx(0.0, abs=1e-6)
    assert turned.fall_reason() == "" and not turned.fallen()  # a yaw is no fall
    turned.data.qpos[3:7] = [np.cos(0.5), np.sin(0.5), 0.0, 0.0]  # 1 rad of roll
    assert turned.fall_reason() == "tilt"
    turned.data.qpos[3:7] = [1.0, 0.0, 0.0, 0.0]
    turned.data.qpos[2] = -0.2  # in a pit
    assert turned.fall_reason() == "base low" and turned.fallen()
    turned.close()
    r = runner(path, sim)
    for k in range(10):
        res = r.tick()
        assert not res.stopped, res.reason
        sim.wait_until((k + 1) * 0.02)
    log = sim.save(tmp_path / "log.npz")
    replay = ReplayRobot(log)
    r2 = runner(path, replay)
    while not replay.done:
        assert not r2.tick().stopped
    np.testing.assert_array_equal(np.stack(replay.targets), np.stack(sim.log["targets"]))
    from sparsewalk.cli import main  # sim2sim's default depth noise does not apply to a policy without a camera

    assert main(["sim2sim", "--onnx", str(path), "--terrain", "gaps", "--level", "0", "--episodes", "1"]) == 0
    # stale maps stop the robot
    sim2 = SimRobot(layout, meta, seed=0)
    fresh = sim2.read_heightmaps
    sim2.read_heightmaps = lambda: dataclasses.replace(fresh(), stamp=-1.0)
    res = runner(path, sim2).tick()
    assert res.stopped and "stale heightmaps" in res.reason


def test_sim_adapter_heightmaps_agree_with_the_training_sampler(tiny_run_policy, tmp_path):
    """The sim adapter's exact box heights and the training sampler's 2 cm raster agree away from edges."""
    import mujoco
    import torch

    from sparsewalk.config import TerrainConfig
    from sparsewalk.deploy.adapters import SimRobot
    from sparsewalk.deploy.export import read_metadata
    from sparsewalk.sensors.heightmap import HeightSampler
    from sparsewalk.terrain.generators import generate

    path, _, _ = hmap_onnx(tiny_run_policy, tmp_path)
    meta = read_metadata(path)
    rng = np.random.default_rng(3)
    close, total = 0, 0
    for kind in ("stepping_stones_low", "balance_beams", "stepping_beams", "gaps"):
        layout = generate(kind, 6, TerrainConfig(), rng)
        sim = SimRobot(layout, meta, seed=1)
        sampler = HeightSampler(torch.from_numpy(layout.heights)[None], torch.tensor([-layout.pit_depth]),
                                layout.resolution, layout.width)
        for _ in range(5):
            d = sim.data
            d.qpos[0] = rng.uniform(layout.sparse_start, layout.sparse_end)
            d.qpos[1] = rng.uniform(-0.3, 0.3)
            yaw = rng.uniform(-0.5, 0.5)
            d.qpos[3:7] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
            mujoco.mj_forward(sim.model, d)
            got = sim.read_heightmaps()
            feet = torch.tensor(d.site_xpos[sim.foot_sites, :2], dtype=torch.float32)[None]
            ref = sampler.maps(torch.zeros(1, dtype=torch.long), torch.tensor(d.qpos[None, :3], dtype=torch.float32),
                               torch.tensor([yaw], dtype=torch.float32), feet)[0].numpy()
            mine = np.concatenate([got.body.ravel(), got.feet.ravel()])
            close += int(np.sum(np.abs(mine - ref) < 0.02))
            total += mine.size
        sim.close()
    assert close / total >= 0.95, close / total


def test_targets_are_clipped_to_the_joint_limits_and_actions_to_the_trained_range(paper_onnx):
    r = runner(paper_onnx, FakeRobot())
    big = np.full((1, 12), 1e6, np.float32)

    class Stub:
        def run(self, names, feeds):
            outs = {"joint_targets": big, "heightmap": np.zeros((1, 33, 17), np.float32),
                    "h_prop_out": np.zeros((1, 128), np.float32), "h_trcr_out": np.zeros((1, 128), np.float32)}
            return [outs[n] for n in names]

    r.sess = Stub()
    res = r.tick()
    np.testing.assert_allclose(res.targets, lite3.JOINT_UPPER)
    assert np.all(np.abs(r.last_action) <= r.meta["action_clip"])


def test_orientation_limit_stops_in_damping_mode(paper_onnx):
    robot = FakeRobot()
    r = runner(paper_onnx, robot)
    assert not r.tick().stopped
    robot.quat = np.array([math.cos(0.5), math.sin(0.5), 0.0, 0.0])  # roll 1.0 rad
    res = r.tick()
    assert res.stopped and "orientation limit" in res.reason and robot.damped == 1
    n = len(robot.written)
    assert r.tick().stopped and len(robot.written) == n  # stays stopped, writes nothing


def test_stale_proprioception_stops_and_stale_depth_keeps_the_last_frames(paper_onnx):
    robot = FakeRobot()
    r = runner(paper_onnx, robot)
    r.tick()
    frames = r.frames.copy()
    robot.t = 1.0  # the depth frame (stamp 0) is now 1 s old
    with pytest.warns(UserWarning, match="stale depth"):
        res = r.tick()
    assert not res.stopped and res.warnings and np.array_equal(r.frames, frames)
    robot.proprio_stamp_lag = 0.2
    res = r.tick()
    assert res.stopped and "stale proprioception" in res.reason and robot.damped == 1


@pytest.mark.parametrize("field", ["ang_vel", "pos", "depth"])
def test_non_finite_inputs_stop_the_robot(paper_onnx, field):
    robot = FakeRobot()
    r = runner(paper_onnx, robot)
    r.tick()
    if field == "depth":
        robot.depth_value, robot.depth_stamp = float("nan"), 0.01
    else:
        getattr(robot, field)[0] = float("inf")
    res = r.tick()
    assert res.stopped and "non-finite" in res.reason and robot.damped == 1


def test_non_finite_outputs_stop_the_robot(paper_onnx):
    robot = FakeRobot()
    r = runner(paper_onnx, robot)

    class Stub:
        def run(self, names, feeds):
            return [np.full((1, 12), np.nan, np.float32)] + [np.zeros((1, 33, 17), np.float32)] + \
                [np.zeros((1, 128), np.float32)] * 2

    r.sess = Stub()
    res = r.tick()
    assert res.stopped and "non-finite policy output" in res.reason


def test_depth_preprocessing_matches_training_for_a_frame_with_the_trained_intrinsics(paper_onnx):
    import torch

    from sparsewalk.config import DepthConfig
    from sparsewalk.deploy.runner import depth_to_input, load_graph
    from sparsewalk.sensors.depth import intrinsics, preprocess

    _, meta = load_graph(paper_onnx)
    fx, fy, cx, cy = intrinsics(DepthConfig())
    img = np.random.default_rng(0).uniform(0.0, 3.0, (58, 87)).astype(np.float32)
    img[0, :5] = 0.0
    got = depth_to_input(DepthFrame(img, fx, fy, cx, cy, 0.0), meta)
    np.testing.assert_allclose(got, preprocess(torch.from_numpy(img), 0.2, 2.0).numpy(), atol=1e-6)
    # a 2x finer frame of the same scene gives the same input
    fine = np.repeat(np.repeat(img, 2, 0), 2, 1)
    got2 = depth_to_input(DepthFrame(fine, 2 * fx, 2 * fy, 2 * cx, 2 * cy, 0.0), meta)
    np.testing.assert_allclose(got2, got, atol=1e-6)


def test_replaying_a_recorded_sim_log_gives_the_same_targets(paper_onnx, tmp_path):
    from sparsewalk.config import TerrainConfig
    from sparsewalk.deploy.adapters import RecordingRobot, ReplayRobot, SimRobot
    from sparsewalk.deploy.runner import load_graph
    from sparsewalk.terrain.generators import generate

    _, meta = load_graph(paper_onnx)
    layout = generate("stepping_stones_low", 2, TerrainConfig(), np.random.default_rng(0))
    sim = SimRobot(layout, meta, seed=0)
    rec = RecordingRobot(sim)
    results = runner(paper_onnx, rec).run(0.5)
    assert len(results) == 25 and not results[-1].stopped
    log = rec.save(tmp_path / "log.npz")
    sim.close()
    for _ in range(2):  # twice: replay is deterministic
        rep = ReplayRobot(log)
        runner(paper_onnx, rep).run(0.5)
        np.testing.assert_array_equal(np.asarray(rep.targets), np.asarray(rec.log["targets"]))


def test_cli_deploy_sim2sim_bench_and_bad_input(paper_onnx, tmp_path, capsys):
    from sparsewalk.cli import main

    assert main(["sim2sim", "--onnx", paper_onnx, "--terrain", "gaps", "--level", "0", "--episodes", "1"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("success_rate=") and " traversal_rate=" in last
    # the set-up can be brought back toward training's, one difference at a time
    assert main(["sim2sim", "--onnx", paper_onnx, "--terrain", "gaps", "--level", "0", "--episodes", "1",
                 "--dt", "0.005", "--delay-s", "0", "--mass-scale", "1", "1", "--friction", "1", "1"]) == 0
    out = capsys.readouterr().out
    assert "'dt': 0.005, 'actuator_delay_s': 0.0, 'mass_scale': (1.0, 1.0), 'friction': (1.0, 1.0)" in out
    assert main(["sim2sim", "--onnx", paper_onnx, "--dt", "0.003"]) == 2
    assert "divisor of the 20 ms control period" in capsys.readouterr().err
    assert main(["sim2sim", "--onnx", paper_onnx, "--friction", "1.2", "0.6"]) == 2
    assert "0 < low <= high" in capsys.readouterr().err
    assert main(["sim2sim", "--onnx", paper_onnx, "--terrain", "gaps", "--level", "0", "--episodes", "1",
                 "--depth-source", "raycast", "--no-depth-noise", "--out", str(tmp_path / "s2s")]) == 0
    assert "'depth': 'training ray caster'," in capsys.readouterr().out
    import json

    rep = json.loads((tmp_path / "s2s.json").read_text())
    assert rep["sim2sim"]["episodes"] == 1 and rep["sim2sim"]["setup"]["depth"] == "training ray caster"
    assert rep["training_sim"] is None and "| sim-to-sim | 1 |" in (tmp_path / "s2s.md").read_text()
    assert main(["sim2sim", "--onnx", paper_onnx, "--depth-source", "isaac"]) == 2
    assert "--depth-source 'isaac': allowed renderer, raycast" in capsys.readouterr().err
    assert main(["bench", "deploy", "--onnx", paper_onnx, "--ticks", "20"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("tick_median_ms=") and " tick_p99_ms=" in last
    assert main(["deploy", "--onnx", paper_onnx, "--robot", "spot"]) == 2
    assert "unknown robot adapter 'spot'" in capsys.readouterr().err
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not a model")
    assert main(["deploy", "--onnx", str(bad)]) == 2
    assert "not a readable ONNX policy" in capsys.readouterr().err
    import onnx

    m = onnx.load(paper_onnx)
    del m.metadata_props[:]
    onnx.save(m, str(tmp_path / "nometa.onnx"))
    assert main(["deploy", "--onnx", str(tmp_path / "nometa.onnx")]) == 2
    assert "lacks the sparsewalk metadata" in capsys.readouterr().err


def test_sim_adapter_depth_sources_and_the_recorded_sensor_model(paper_onnx):
    from sparsewalk.config import DepthConfig, TerrainConfig
    from sparsewalk.deploy.adapters import SimRobot
    from sparsewalk.deploy.runner import load_graph
    from sparsewalk.terrain.generators import generate

    _, meta = load_graph(paper_onnx)
    noise = meta["depth"]["noise"]
    assert noise["edge_noise_prob"] == DepthConfig().edge_noise_prob and noise["hole_radius_px"] == [2.0, 6.0]
    layout = generate("stepping_stones_low", 3, TerrainConfig(), np.random.default_rng(1))

    def frame(**kw):
        sim = SimRobot(layout, meta, seed=3, **kw)
        img, flag = sim.latest.depth.copy(), sim.depth_noise
        sim.close()
        return img, flag

    clean, flag = frame(depth_noise=False)
    assert not flag
    ray, _ = frame(depth_noise=False, depth_source="raycast")
    far = DepthConfig().far
    near = np.minimum(clean, far) - np.minimum(ray, far)
    assert np.mean(np.abs(near) < 0.01) > 0.99  # the renderer and the training ray caster see the same scene
    noisy, flag = frame()  # default: the sensor model of the metadata
    assert flag
    assert np.mean(noisy == 0) > 0.005 and np.mean(np.abs(noisy - clean) > 1e-4) > 0.5
    np.testing.assert_array_equal(frame()[0], noisy)  # its own seeded stream: deterministic
    bare = {**meta, "depth": {**meta["depth"], "noise": {}}}  # a policy trained on clean frames
    assert not SimRobot(layout, bare, seed=0).depth_noise
    with pytest.raises(ValueError, match="no depth sensor model"):
        SimRobot(layout, bare, seed=0, depth_noise=True)
