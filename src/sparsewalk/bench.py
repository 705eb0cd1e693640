"""Throughput benchmarks (figures only; no pass/fail)."""

from __future__ import annotations

import dataclasses
import statistics
import time

import torch

from sparsewalk.config import Config, ConfigError
from sparsewalk.env import LocomotionEnv
from sparsewalk.robots import lite3


def _timed(fn, steps: int, n: int) -> float:
    t = time.perf_counter()
    for k in range(steps):
        fn(k)
    return n * steps / (time.perf_counter() - t)


def bench_env(cfg: Config, steps: int = 100, repeats: int = 5, seed: int = 0,
              flat_cfg: Config | None = None) -> dict:
    """Median env control steps/s of the full env and of bare batched physics of the same model and threads,
    with the same random actions; timed runs alternate so that host noise hits both alike. With ``flat_cfg``
    the flat env is timed in the same rotation, for the terrain / flat ratio."""
    envs = {"env": LocomotionEnv(cfg, seed=seed)}
    if flat_cfg is not None:
        envs["flat"] = LocomotionEnv(flat_cfg, seed=seed)
    n = cfg.env.num_envs
    gen = torch.Generator().manual_seed(seed)
    physics_device = str(getattr(envs["env"].backend, "device", "cpu"))
    device = envs["env"].device  # the GPU with MuJoCo Warp on CUDA (--train.device auto)
    actions = [0.5 * torch.randn(n, 12, generator=gen).to(device) for _ in range(steps)]
    targets = [lite3.DEFAULT_POSE_TENSOR.to(device) + lite3.ACTION_SCALE * a for a in actions]
    for e in envs.values():
        e.reset()
        for a in actions[:10]:  # warm-up
            e.step(a)
    runs: dict[str, list[float]] = {k: [] for k in [*envs, "physics"]}
    for _ in range(repeats):
        for name, e in envs.items():
            runs[name].append(_timed(lambda k, e=e: e.step(actions[k]), steps, n))
        backend = envs["env"].backend
        runs["physics"].append(_timed(lambda k: backend.step(targets[k]), steps, n))
    for e in envs.values():
        e.close()
    med = {k: statistics.median(v) for k, v in runs.items()}
    out = {"env_steps_per_s": med["env"], "physics_steps_per_s": med["physics"],
           "ratio": med["env"] / med["physics"], "runs": runs, "device": str(device),
           "physics_device": physics_device}
    if flat_cfg is not None:
        out["flat_env_steps_per_s"] = med["flat"]
        out["terrain_vs_flat"] = med["env"] / med["flat"]
    return out


def bench_heightmaps(cfg: Config, repeats: int = 20, seed: int = 0) -> dict:
    """Median ms to sample H^b and H^f for every env once (one control step)."""
    env = LocomotionEnv(cfg, seed=seed)
    env.reset()
    s = env.state
    yaw = s.rpy[:, 2]
    times = []
    for _ in range(repeats + 2):
        t = time.perf_counter()
        env.sampler.maps(env.tile, s.base_pos, yaw, s.foot_pos[..., :2])
        times.append((time.perf_counter() - t) * 1e3)
    env.close()
    return {"ms_per_step": statistics.median(times[2:]), "points_per_env": 33 * 17 + 4 * 25}


def with_num_envs(cfg: Config, num_envs: int) -> Config:
    return dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, num_envs=num_envs))


def _ms_per_image(render, n: int) -> float:
    """Wall ms of one ``render()`` call of ``n`` images, per image."""
    t = time.perf_counter()
    render()
    return (time.perf_counter() - t) * 1e3 / n


def bench_depth(cfg: Config, num_envs: int, repeats: int = 5, check: int = 60, seed: int = 0) -> dict:
    """Ray-cast depth for ``num_envs`` robots on random tiles of every type (the env's pool):
    median ms per image, with and without the robot's own geoms, and the share of pixels within 1 cm of
    ``mujoco.Renderer`` depth on ``check`` of them (noise off, clipped to [near, far])."""
    import numpy as np

    from sparsewalk.config import TERRAIN_TYPES
    from sparsewalk.sensors.depth import DepthCamera, RendererDepth, sample_poses
    from sparsewalk.terrain.world import TerrainPool

    dc = dataclasses.replace(cfg.env.depth, noise=False)
    pool = TerrainPool(TERRAIN_TYPES, cfg.env.terrain_cfg, cfg.sim, 1, seed)
    cam = DepthCamera(dc, pool.layouts, pool.models[0])
    rng = np.random.default_rng(seed)
    tiles = rng.integers(0, len(pool), num_envs)
    joints = (np.asarray(lite3.JOINT_LOWER), np.asarray(lite3.JOINT_UPPER))
    qpos = sample_poses(pool.layouts, tiles, rng, pool.models[0].nq, joints)
    cam.render(tiles[:4], qpos[:4])  # compile / load the kernels
    legs, no_legs = [], []
    bare = DepthCamera(dc, pool.layouts, pool.models[0], include_robot=False)
    for _ in range(repeats):  # alternated, so that host noise hits both alike
        legs.append(_ms_per_image(lambda: cam.render(tiles, qpos), num_envs))
        no_legs.append(_ms_per_image(lambda: bare.render(tiles, qpos), num_envs))
    warp = {}
    try:  # the Warp kernel of the same caster, on the GPU when there is one (else Warp's CPU device)
        dev = torch.device("cuda" if torch.cuda.is_available() else "cpu")
        tt, qt = torch.from_numpy(tiles).to(dev), torch.from_numpy(qpos).to(dev)
        cam.render_torch(tt[:4], qt[:4])  # compile / load the kernel
        runs = [_ms_per_image(lambda: cam.render_torch(tt, qt), num_envs) for _ in range(repeats)]
        warp = {"warp_ms_per_image": statistics.median(runs), "warp_device": str(dev)}
    except ConfigError:  # no gpu extra: numba only
        pass
    k = min(check, num_envs)
    agree, renderer_ms = float("nan"), float("nan")
    if k > 0:  # check 0 skips the renderer (a machine without offscreen GL)
        oracle = RendererDepth(dc)
        mine = np.clip(cam.render(tiles[:k], qpos[:k]), dc.near, dc.far)
        ref = [oracle.render(pool.models[t], q) for t, q in zip(tiles[:k], qpos[:k])]  # sets up the contexts
        t = time.perf_counter()
        ref = np.clip(np.stack([oracle.render(pool.models[t], q) for t, q in zip(tiles[:k], qpos[:k])]), dc.near,
                      dc.far)
        renderer_ms = (time.perf_counter() - t) * 1e3 / k
        oracle.close()
        agree = float((np.abs(mine - ref) <= 0.01).mean())
    period = round(1.0 / (dc.rate_hz * cfg.sim.control_dt))
    ms = statistics.median(legs)
    return {"ms_per_image": ms, "ms_per_image_no_robot": statistics.median(no_legs), "runs": legs,
            "runs_no_robot": no_legs, "frame_period_steps": period, "ms_per_env_step": ms / period,
            "ms_per_control_step": ms * num_envs / period, "agree_1cm": agree,
            "checked_images": k, "pixels": dc.height * dc.width, "renderer_ms_per_image": renderer_ms, **warp}


def bench_train(cfg: Config, iterations: int = 2, warmup: int = 1, progress=None) -> dict:
    """Median timings of whole training iterations (collection plus update) of ``cfg``, after ``warmup``
    iterations; with the collection split into env stepping (of which depth rendering) and the policy.
    ``progress(k, total, warm_up, stats)`` is called after each iteration ``k`` of ``total`` (from 0), with the
    trainer's stats of that iteration."""
    import tempfile

    from sparsewalk.train.trainer import make_trainer

    with tempfile.TemporaryDirectory() as d:
        cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, run_dir=d))
        tr = make_trainer(cfg, quiet=True)
        device = str(tr.device)
        runs, rewards = [], []
        for k in range(warmup + iterations):
            stats = tr.train_iteration()
            rewards.append(stats["collect/step_reward"])
            if progress is not None:
                progress(k, warmup + iterations, k < warmup, stats)
            if k >= warmup:
                runs.append(stats)
        tr.env.close()
    med = lambda key: statistics.median(r.get(key, 0.0) for r in runs)  # noqa: E731
    n = cfg.ppo.num_steps * cfg.env.num_envs
    collect, update = med("time/collect_s"), med("time/update_s")
    env_s, depth_s = med("time/env_step_s"), med("time/depth_s")
    return {"train_env_steps_per_s": n / (collect + update), "collect_s": collect, "update_s": update,
            "env_step_s": env_s, "depth_s": depth_s, "policy_s": collect - env_s if env_s else collect,
            "steps_per_iteration": n, "iterations": iterations, "rewards": rewards, "device": device}


class _SyntheticRobot:
    """Constant proprioception and a new 848 x 480 depth frame every 5 ticks (D435i-like intrinsics)."""

    def __init__(self, control_hz: float) -> None:
        import numpy as np

        from sparsewalk.deploy.interface import DepthFrame

        self.hz, self.t, self.k = control_hz, 0.0, 0
        rng = np.random.default_rng(0)
        images = [rng.uniform(0.3, 3.0, (480, 848)).astype(np.float32) for _ in range(4)]  # made up front
        self.frame = lambda stamp: DepthFrame(images[self.k // 5 % 4], 424.0, 424.0, 424.0, 240.0, stamp)
        self.depth = self.frame(0.0)

    def info(self):
        from sparsewalk.deploy.interface import RobotInfo

        return RobotInfo(list(lite3.JOINT_NAMES), self.hz)

    def now(self) -> float:
        return self.t

    def read_imu(self):
        import numpy as np

        from sparsewalk.deploy.interface import Imu

        return Imu(np.zeros(3), np.array([1.0, 0, 0, 0]), self.t)

    def read_joints(self):
        import numpy as np

        from sparsewalk.deploy.interface import Joints

        return Joints(np.asarray(lite3.DEFAULT_POSE, dtype=float), np.zeros(12), self.t)

    def read_depth(self):
        if self.k % 5 == 0:
            self.depth = self.frame(self.t)
        return self.depth

    def write_targets(self, targets, kp, kd) -> None:
        self.k += 1
        self.t += 1.0 / self.hz

    def damp(self) -> None:
        pass

    def wait_until(self, t: float) -> None:
        pass


def bench_deploy(onnx_path, ticks: int = 2000, warmup: int = 100) -> dict:
    """Whole runner ticks (sensor reads, o_t, depth preprocessing, ONNX, safety, write) on one core."""
    from sparsewalk.deploy.runner import PolicyRunner, load_graph
    from sparsewalk.deploy.runtime import one_core, tick_stats

    _, meta = load_graph(onnx_path)
    with one_core():
        runner = PolicyRunner(onnx_path, _SyntheticRobot(meta["control_hz"]))
        times = []
        for k in range(warmup + ticks):
            t = time.perf_counter()
            res = runner.tick()
            dt = (time.perf_counter() - t) * 1e3
            if res.stopped:
                raise RuntimeError(f"synthetic robot stopped: {res.reason}")
            if k >= warmup:
                times.append(dt)
    return tick_stats(times)
