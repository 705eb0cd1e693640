"""Adapters that can be tested without hardware: a second MuJoCo simulation (sim-to-sim), a recorder and a
deterministic replay of recorded sensor logs. A real robot's adapter implements the same
:class:`~sparsewalk.deploy.interface.RobotInterface`; that part is the user's."""

from __future__ import annotations

import dataclasses
from collections import deque
from pathlib import Path

import mujoco
import numpy as np

from sparsewalk.deploy.interface import DepthFrame, Heightmaps, Imu, Joints, RobotInfo
from sparsewalk.robots import lite3


class SimRobot:
    """The Lite3 on one terrain tile in a MuJoCo simulation set up unlike training, on purpose:
    a 2 ms physics step (training: 5 ms), link masses scaled by U(mass_scale) and friction drawn from
    ``friction``, the joint targets applied ``delay_s`` late, and depth rendered by ``mujoco.Renderer``
    (not the training ray caster) at the policy's rate, delivered ``depth_latency_s`` late. For policies
    that take ground-truth heightmaps (hmap_gt), :meth:`read_heightmaps` plays the part of a MoCap-based
    map: exact heights of the simulated boxes, not the training sampler's 2 cm raster.

    ``depth_noise`` adds a RealSense-like sensor model to the frames: training's, from the policy's
    metadata, with its own random stream (None: when the metadata has one). ``depth_source`` "raycast"
    renders with the training ray caster instead of ``mujoco.Renderer`` (a diagnostic: it tells a renderer
    gap from any other)."""

    DEPTH_SOURCES = ("renderer", "raycast")

    def __init__(self, layout, meta: dict, seed: int = 0, dt: float = 0.002, delay_s: float = 0.01,
                 mass_scale: tuple[float, float] = (0.9, 1.1), friction: tuple[float, float] = (0.6, 1.2),
                 depth_latency_s: float = 0.04, depth_source: str = "renderer",
                 depth_noise: bool | None = None) -> None:
        from sparsewalk.config import SimConfig
        from sparsewalk.terrain.world import build_tile_model

        rng = np.random.default_rng(seed)
        self.meta, self.layout = meta, layout
        m = build_tile_model(layout, SimConfig(dt=dt, decimation=1), len(layout.boxes))
        robot_bodies = np.arange(1, m.nbody)
        m.body_mass[robot_bodies] *= rng.uniform(*mass_scale, len(robot_bodies))
        m.geom_friction[:, 0] = rng.uniform(*friction)
        self.model, self.data = m, mujoco.MjData(m)
        self.dt, self.delay = dt, delay_s
        self.mass_scale, self.friction_range = tuple(mass_scale), tuple(friction)
        self.depth_latency = depth_latency_s
        d = self.data
        d.qpos[:2] = layout.spawn
        d.qpos[2] = lite3.default_base_height() + 0.01
        d.qpos[3] = 1.0
        d.qpos[7:] = lite3.DEFAULT_POSE
        d.ctrl[:] = lite3.DEFAULT_POSE
        mujoco.mj_forward(m, d)
        self.pending: deque[tuple[float, np.ndarray]] = deque()
        self.torso_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "torso")
        self._terrain = TerrainHeights(m)
        self.foot_sites = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{leg}_foot_site") for leg in lite3.LEG_NAMES]
        if "heightmaps" in meta:  # the map grids of the policy's metadata, as offsets in the yaw-aligned frame
            b, f = meta["heightmaps"]["body"], meta["heightmaps"]["feet"]
            gx, gy = np.meshgrid(np.linspace(*b["x"], b["shape"][0]), np.linspace(*b["y"], b["shape"][1]),
                                 indexing="ij")
            r = np.linspace(-f["half"], f["half"], f["shape"][1])
            fx, fy = np.meshgrid(r, r, indexing="ij")
            self._body_xy, self._foot_xy = (gx.ravel(), gy.ravel()), (fx.ravel(), fy.ravel())
        self.depth_cfg = None
        if "depth" in meta:
            from sparsewalk.config import DepthConfig
            from sparsewalk.sensors.depth import RendererDepth, intrinsics

            dm = meta["depth"]
            self.depth_cfg = DepthConfig(enabled=True, height=dm["height"], width=dm["width"], hfov_deg=dm["hfov_deg"],
                                         vfov_deg=dm["vfov_deg"], mount_pos=tuple(dm["mount_pos"]),
                                         mount_pitch_deg=dm["mount_pitch_deg"], near=dm["near"], far=dm["far"],
                                         noise=False)
            if depth_noise is None:
                depth_noise = bool(dm.get("noise"))
            self.depth_source, self.depth_noise = depth_source, depth_noise
            if depth_source == "renderer":
                self.renderer = RendererDepth(self.depth_cfg)
            else:
                from sparsewalk.sensors.depth import DepthCamera

                self.raycaster = DepthCamera(self.depth_cfg, [layout], m)
            if depth_noise:
                import torch

                noise = dm.get("noise")
                if not noise:
                    raise ValueError("the policy's metadata has no depth sensor model (it trained on clean frames, "
                                     "or was exported before the model was recorded): re-export it, or run without "
                                     "depth noise")
                self.noise_cfg = dataclasses.replace(self.depth_cfg, noise=True, **noise)
                self.noise_gen = torch.Generator().manual_seed(seed)
            self.intr = intrinsics(self.depth_cfg)
            self.depth_period = 1.0 / dm["rate_hz"]
            self.next_capture = 0.0
            self.captured: deque[tuple[float, np.ndarray]] = deque()
            self.latest: DepthFrame | None = None
            self._camera()
            # the camera runs before the policy starts: the first frame is there at t = 0
            stamp, img = self.captured.popleft()
            self.latest = DepthFrame(img, *self.intr, stamp)

    # -- RobotInterface --------------------------------------------------------------------------
    def info(self) -> RobotInfo:
        return RobotInfo(list(lite3.JOINT_NAMES), float(self.meta["control_hz"]))

    def now(self) -> float:
        return float(self.data.time)

    def read_imu(self) -> Imu:
        d = self.data
        return Imu(d.qvel[3:6].copy(), d.qpos[3:7].copy(), self.now())

    def read_joints(self) -> Joints:
        d = self.data
        return Joints(d.qpos[7:].copy(), d.qvel[6:].copy(), self.now())

    def read_depth(self) -> DepthFrame | None:
        return self.latest if self.depth_cfg is not None else None

    def read_heightmaps(self) -> Heightmaps | None:
        """H^b and H^f at the current pose, on the grids of the policy's ``heightmaps`` metadata."""
        hm = self.meta.get("heightmaps")
        if hm is None:
            return None
        d = self.data
        base = d.qpos[:3]
        w, x, y, z = d.qpos[3:7]
        yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        c, s = np.cos(yaw), np.sin(yaw)
        (bx, by), (fx, fy) = self._body_xy, self._foot_xy
        feet = d.site_xpos[self.foot_sites, :2]
        px = np.concatenate([base[0] + c * bx - s * by, (feet[:, 0:1] + c * fx - s * fy).ravel()])
        py = np.concatenate([base[1] + s * bx + c * by, (feet[:, 1:2] + s * fx + c * fy).ravel()])
        from sparsewalk.deploy.runner import map_view

        h = map_view(self._terrain(px, py) - base[2], hm)
        return Heightmaps(h[:bx.size].reshape(hm["body"]["shape"]), h[bx.size:].reshape(hm["feet"]["shape"]),
                          self.now())

    def write_targets(self, targets: np.ndarray, kp: np.ndarray, kd: np.ndarray) -> None:
        self.pending.append((self.now() + self.delay, (np.asarray(targets).copy(), kp.copy(), kd.copy())))

    def damp(self) -> None:
        self.pending.clear()
        m = self.model
        m.actuator_gainprm[:, 0] = 0.0
        m.actuator_biasprm[:, 1] = 0.0
        m.actuator_biasprm[:, 2] = -1.0

    def wait_until(self, t: float) -> None:
        m, d = self.model, self.data
        while d.time < t - 1e-9:
            while self.pending and self.pending[0][0] <= d.time + 1e-9:
                _, (q, kp, kd) = self.pending.popleft()
                d.ctrl[:] = q
                m.actuator_gainprm[:, 0] = kp
                m.actuator_biasprm[:, 1] = -kp
                m.actuator_biasprm[:, 2] = -kd
            mujoco.mj_step(m, d)
            if self.depth_cfg is not None:
                self._camera()

    # -- helpers -----------------------------------------------------------------------------------
    def _camera(self) -> None:
        t = self.now()
        if t + 1e-9 >= self.next_capture:
            self.captured.append((t, self._render()))
            self.next_capture += self.depth_period
        while self.captured and self.captured[0][0] + self.depth_latency <= t + 1e-9:
            stamp, img = self.captured.popleft()
            fx, fy, cx, cy = self.intr
            self.latest = DepthFrame(img, fx, fy, cx, cy, stamp)

    def _render(self) -> np.ndarray:
        if self.depth_source == "renderer":
            img = self.renderer.render(self.model, self.data.qpos.copy())
        else:
            img = self.raycaster.render(np.zeros(1, np.int64), self.data.qpos[None].copy())[0]
        if self.depth_noise:
            import torch

            from sparsewalk.sensors.depth import add_noise

            img = add_noise(torch.from_numpy(img)[None], self.noise_cfg, self.noise_gen)[0].numpy()
        return img

    def fallen(self) -> bool:
        """Torso contact, base below the platform level by 0.1 m, or roll / pitch beyond the training limits."""
        return bool(self.fall_reason())

    def fall_reason(self) -> str:
        """Why :meth:`fallen`: 'torso contact', 'base low' or 'tilt', the first that holds; '' when standing."""
        d = self.data
        for k in range(d.ncon):
            c = d.contact[k]
            if self.torso_geom in (c.geom1, c.geom2):
                return "torso contact"
        from sparsewalk.deploy.runner import roll_pitch

        roll, pitch = roll_pitch(d.qpos[3:7])
        if d.qpos[2] < -0.1:
            return "base low"
        return "tilt" if abs(roll) > 0.8 or abs(pitch) > 1.0 else ""

    def yaw(self) -> float:
        """Base yaw in the world frame [rad], in (-pi, pi] (the simulated truth, for steering the command)."""
        from sparsewalk.deploy.runner import yaw

        return yaw(self.data.qpos[3:7])

    def close(self) -> None:
        if self.depth_cfg is not None and self.depth_source == "renderer":
            self.renderer.close()


class TerrainHeights:
    """Exact terrain heights of a tile model: the highest top of the static, colliding, axis-aligned boxes
    over each point, else the floor plane (the pit)."""

    def __init__(self, model: mujoco.MjModel) -> None:
        static = model.geom_bodyid == 0
        box = static & (model.geom_type == mujoco.mjtGeom.mjGEOM_BOX) & (model.geom_contype != 0)
        plane = np.flatnonzero(static & (model.geom_type == mujoco.mjtGeom.mjGEOM_PLANE))
        pos, size = model.geom_pos[box], model.geom_size[box]
        self.lo, self.hi = pos[:, :2] - size[:, :2], pos[:, :2] + size[:, :2]
        self.top = pos[:, 2] + size[:, 2]
        self.floor = float(model.geom_pos[plane[0], 2]) if len(plane) else -np.inf

    def __call__(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        inside = ((x[:, None] >= self.lo[:, 0]) & (x[:, None] <= self.hi[:, 0]) &
                  (y[:, None] >= self.lo[:, 1]) & (y[:, None] <= self.hi[:, 1]))
        return np.max(np.where(inside, self.top, self.floor), axis=1, initial=self.floor)


class RecordingRobot:
    """Wraps an adapter and records every reading and every command, for :class:`ReplayRobot`."""

    def __init__(self, robot) -> None:
        self.robot = robot
        self.log: dict[str, list] = {"now": [], "imu": [], "joints": [], "depth": [], "maps": [], "targets": []}
        if callable(getattr(robot, "read_heightmaps", None)):  # only then: the runner checks for it
            self.read_heightmaps = self._read_heightmaps

    def info(self) -> RobotInfo:
        return self.robot.info()

    def now(self) -> float:
        t = self.robot.now()
        self.log["now"].append(t)
        return t

    def read_imu(self) -> Imu:
        r = self.robot.read_imu()
        self.log["imu"].append(np.concatenate([r.ang_vel, r.quat, [r.stamp]]))
        return r

    def read_joints(self) -> Joints:
        r = self.robot.read_joints()
        self.log["joints"].append(np.concatenate([r.pos, r.vel, [r.stamp]]))
        return r

    def read_depth(self) -> DepthFrame | None:
        r = self.robot.read_depth()
        self.log["depth"].append(r)
        return r

    def _read_heightmaps(self) -> Heightmaps | None:
        r = self.robot.read_heightmaps()
        self.log["maps"].append(r)
        return r

    def write_targets(self, targets, kp, kd) -> None:
        self.log["targets"].append(np.asarray(targets).copy())
        self.robot.write_targets(targets, kp, kd)

    def damp(self) -> None:
        self.robot.damp()

    def wait_until(self, t: float) -> None:
        self.robot.wait_until(t)

    def save(self, path: str | Path) -> Path:
        """An .npz log: per tick the clock, IMU (ang_vel, quat, stamp), joints (pos, vel, stamp), the depth
        frames (stored once each, with their intrinsics and stamps), the heightmaps when the policy reads
        them, and the commanded targets."""
        frames, index, seen = [], [], {}
        for f in self.log["depth"]:
            if f is None:
                index.append(-1)
                continue
            key = id(f)
            if key not in seen:
                seen[key] = len(frames)
                frames.append(f)
            index.append(seen[key])
        info = self.robot.info()
        maps = {}
        if self.log["maps"] and all(m is not None for m in self.log["maps"]):
            maps = {"maps_body": np.stack([m.body for m in self.log["maps"]]),
                    "maps_feet": np.stack([m.feet for m in self.log["maps"]]),
                    "maps_stamp": np.asarray([m.stamp for m in self.log["maps"]])}
        path = Path(path)
        np.savez_compressed(
            path, now=np.asarray(self.log["now"]), imu=np.asarray(self.log["imu"]), joints=np.asarray(self.log["joints"]),
            depth_index=np.asarray(index, dtype=np.int64),
            depth=np.stack([f.depth for f in frames]) if frames else np.zeros((0, 1, 1), np.float32),
            depth_meta=np.asarray([[f.fx, f.fy, f.cx, f.cy, f.stamp] for f in frames]).reshape(-1, 5),
            targets=np.asarray(self.log["targets"]), joint_names=np.asarray(info.joint_names),
            control_hz=np.asarray(info.control_hz), **maps)
        return path


class ReplayRobot:
    """Feeds a recorded log back tick by tick and records the targets commanded now (deterministic)."""

    def __init__(self, path: str | Path) -> None:
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"replay log {path} not found: record one with `sparsewalk deploy --robot sim "
                                    "--record LOG.npz`")
        z = np.load(path, allow_pickle=False)
        self.z = {k: z[k] for k in z.files}
        self.k = {"now": 0, "imu": 0, "joints": 0, "depth": 0, "maps": 0}
        if "maps_body" in self.z:
            self.read_heightmaps = self._read_heightmaps
        self.targets: list[np.ndarray] = []
        self.ticks = len(self.z["imu"])

    def info(self) -> RobotInfo:
        return RobotInfo([str(s) for s in self.z["joint_names"]], float(self.z["control_hz"]))

    def _next(self, key: str):
        i = self.k[key]
        self.k[key] = i + 1
        return i

    def now(self) -> float:
        return float(self.z["now"][min(self._next("now"), len(self.z["now"]) - 1)])

    def read_imu(self) -> Imu:
        r = self.z["imu"][self._next("imu")]
        return Imu(r[:3], r[3:7], float(r[7]))

    def read_joints(self) -> Joints:
        r = self.z["joints"][self._next("joints")]
        return Joints(r[:12], r[12:24], float(r[24]))

    def read_depth(self) -> DepthFrame | None:
        j = int(self.z["depth_index"][self._next("depth")])
        if j < 0:
            return None
        fx, fy, cx, cy, stamp = self.z["depth_meta"][j]
        return DepthFrame(self.z["depth"][j], fx, fy, cx, cy, float(stamp))

    def _read_heightmaps(self) -> Heightmaps:
        i = self._next("maps")
        return Heightmaps(self.z["maps_body"][i], self.z["maps_feet"][i], float(self.z["maps_stamp"][i]))

    def write_targets(self, targets, kp, kd) -> None:
        self.targets.append(np.asarray(targets).copy())

    def damp(self) -> None:
        pass

    def wait_until(self, t: float) -> None:
        pass

    @property
    def done(self) -> bool:
        return self.k["imu"] >= self.ticks
