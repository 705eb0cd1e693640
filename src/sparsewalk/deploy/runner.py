"""The 50 Hz deployment loop around an exported ONNX policy, with its safety checks.

Every tick: read the IMU and joints (and the latest depth frame when it is new), build o_t exactly as in
training from the ONNX metadata (scales, clip, default pose, last action), push it into the H1 history, run
the graph with the recurrent states of the previous tick, clip and write the joint targets with the trained
PD gains. Depth frames are cropped to the trained field of view, resized (nearest) to the trained
resolution, clipped and normalised as in training; the graph sees the latest ``frames`` of them.

Policies trained on ground-truth heightmaps (hmap_gt) also read H^b and H^f each tick from the adapter's
optional ``read_heightmaps()``.

Safety (each stops the robot in damping mode, for good): roll or pitch beyond the limits; proprioception
older than ``stale_proprio_s`` (heightmaps older than ``stale_map_s``); NaN or Inf in any input or output. A depth frame older than
``stale_depth_s`` keeps the last frames and warns. Joint targets are clipped to the joint limits and
actions to the trained range.
"""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sparsewalk.deploy.interface import DepthFrame, RobotInterface


class DeployError(RuntimeError):
    """The policy cannot run on this robot (a mismatch, a corrupt file, missing metadata)."""


REQUIRED_META = ("joint_names", "default_pose", "kp", "kd", "action_scale", "action_clip", "joint_lower",
                 "joint_upper", "control_hz", "history", "proprio_scales", "obs_clip", "model_kind")


def load_graph(path: str | Path, threads: int = 1):
    """(onnxruntime session, metadata dict); a clear :class:`DeployError` for a missing or corrupt file or
    missing metadata."""
    import onnx

    from sparsewalk.deploy.runtime import session

    path = Path(path)
    if not path.is_file():
        raise DeployError(f"ONNX policy {path} not found: export one with `sparsewalk export --checkpoint "
                          "PATH --out policy.onnx`")
    try:
        model = onnx.load(str(path), load_external_data=False)
        meta = {p.key: json.loads(p.value) for p in model.metadata_props}
        sess = session(path, threads)
    except Exception as e:  # onnx/onnxruntime raise several types for a damaged file
        raise DeployError(f"{path} is not a readable ONNX policy ({type(e).__name__}: {e})") from None
    missing = [k for k in REQUIRED_META if k not in meta]
    if missing:
        raise DeployError(f"{path} lacks the sparsewalk metadata {missing}: export it with `sparsewalk export`")
    return sess, meta


def gravity_in_body(quat: np.ndarray) -> np.ndarray:
    """Unit gravity (0, 0, -1) expressed in the body frame of orientation ``quat`` (w, x, y, z)."""
    w, x, y, z = quat / np.linalg.norm(quat)
    # third row of R(q) (world z in body coordinates), negated
    return -np.array([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)])


def roll_pitch(quat: np.ndarray) -> tuple[float, float]:
    w, x, y, z = quat / np.linalg.norm(quat)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    return roll, pitch


def yaw(quat: np.ndarray) -> float:
    """Yaw [rad] in (-pi, pi] of a (w, x, y, z) body-to-world quaternion."""
    w, x, y, z = quat / np.linalg.norm(quat)
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def map_view(h: np.ndarray, hm: dict) -> np.ndarray:
    """Heightmap values h(p) - z_base as the policy trained on them (the metadata's ``heightmaps``): clipped to
    ``clip``, and with ``pit_value`` set, every value below the clip's floor reads it. Idempotent."""
    lo, hi = hm["clip"]
    out = np.clip(h, lo, hi)
    pit = hm.get("pit_value")
    return out if pit is None else np.where(np.asarray(h) < lo, pit, out)


def depth_to_input(frame: DepthFrame, meta: dict) -> np.ndarray:
    """A metric frame -> the (H, W) policy input: crop to the trained field of view around the principal
    point, nearest-neighbour resize, invalid -> far, clip, normalise (metadata ``depth``)."""
    d = meta["depth"]
    H, W = d["height"], d["width"]
    th, tv = math.tan(math.radians(d["hfov_deg"]) / 2), math.tan(math.radians(d["vfov_deg"]) / 2)
    # the source pixel under each target pixel centre, through the same pinhole rays
    j = (np.arange(W) + 0.5 - W / 2) / (W / 2) * th * frame.fx + frame.cx
    i = (np.arange(H) + 0.5 - H / 2) / (H / 2) * tv * frame.fy + frame.cy
    hs, ws = frame.depth.shape
    jj = np.clip(np.floor(j).astype(int), 0, ws - 1)
    ii = np.clip(np.floor(i).astype(int), 0, hs - 1)
    src = frame.depth[np.ix_(ii, jj)].astype(np.float64)
    near, far = d["near"], d["far"]
    src = np.where(np.isfinite(src) & (src > 0), src, far)
    return ((np.clip(src, near, far) - near) / (far - near) - 0.5).astype(np.float32)


@dataclass
class SafetyConfig:
    max_roll: float = 0.8
    """Stop beyond this roll [rad]."""
    max_pitch: float = 1.0
    """Stop beyond this pitch [rad]."""
    stale_proprio_s: float = 0.05
    """Stop when the IMU or joint reading is older than this [s]."""
    stale_depth_s: float = 0.3
    """Warn (and keep the last frames) when the depth frame is older than this [s]."""
    stale_map_s: float = 0.1
    """Stop when the ground-truth heightmaps (hmap_gt policies only) are older than this [s]."""


@dataclass
class TickResult:
    targets: np.ndarray | None
    """(12,) targets written, or None when stopped."""
    stopped: bool
    reason: str = ""
    heightmap: np.ndarray | None = None
    warnings: list[str] = field(default_factory=list)


class PolicyRunner:
    """Runs an exported policy on a :class:`RobotInterface`; see the module doc for the tick and the checks."""

    def __init__(self, onnx_path: str | Path, robot: RobotInterface, command=(0.5, 0.0, 0.0),
                 safety: SafetyConfig | None = None) -> None:
        self.sess, self.meta = load_graph(onnx_path)
        self.robot, self.safety = robot, safety or SafetyConfig()
        m = self.meta
        self.inputs = [i.name for i in self.sess.get_inputs()]
        self.outputs = [o.name for o in self.sess.get_outputs()]
        self._check_robot()
        self.default = np.asarray(m["default_pose"], dtype=np.float64)
        self.scales = np.asarray(m["proprio_scales"], dtype=np.float64)
        self.lower, self.upper = np.asarray(m["joint_lower"]), np.asarray(m["joint_upper"])
        self.kp, self.kd = np.full(12, m["kp"]), np.full(12, m["kd"])
        self.command = np.asarray(command, dtype=np.float64)
        self.history: np.ndarray | None = None
        self.last_action = np.zeros(12)
        self.frames: np.ndarray | None = None
        self.last_depth_stamp = -math.inf
        self.states = {n: np.zeros((1, 128), np.float32) for n in ("h_prop", "h_trcr") if n in self.inputs}
        self.stopped, self.reason = False, ""

    def _check_robot(self) -> None:
        m, info = self.meta, self.robot.info()
        if list(info.joint_names) != list(m["joint_names"]):
            raise DeployError(f"joint order mismatch: the policy expects {m['joint_names']}, the robot reports "
                              f"{list(info.joint_names)}")
        if abs(info.control_hz - m["control_hz"]) > 1e-6:
            raise DeployError(f"control rate mismatch: the policy was trained at {m['control_hz']:g} Hz, the robot "
                              f"runs at {info.control_hz:g} Hz")
        if "depth" in self.inputs:
            shape = self.sess.get_inputs()[self.inputs.index("depth")].shape
            d = m.get("depth")
            if d is None or list(shape[1:]) != [d["frames"], d["height"], d["width"]]:
                raise DeployError(f"depth shape mismatch: the graph takes {shape[1:]}, the metadata says "
                                  f"{None if d is None else [d['frames'], d['height'], d['width']]}")
        elif self.inputs == ["history", "body_map", "foot_maps"]:
            if "heightmaps" not in m:
                raise DeployError("this graph takes heightmaps but its metadata has no 'heightmaps' grid "
                                  "description: re-export it with `sparsewalk export`")
            if not callable(getattr(self.robot, "read_heightmaps", None)):
                raise DeployError(f"this policy (preset {m.get('preset', '?')!r}) takes ground-truth heightmaps "
                                  "H^b and H^f, and this robot adapter has no read_heightmaps() (a mapping source "
                                  "such as MoCap plus a terrain model); the sim adapter has one, or deploy a "
                                  "policy with a reconstructor (e.g. proposed)")
        elif self.inputs != ["obs"] or self.sess.get_inputs()[0].shape[1] != m["history"] * 45:
            raise DeployError(f"this graph (inputs {self.inputs}) needs inputs the runner does not know how to "
                              "feed: export it with `sparsewalk export`")

    def stop(self, reason: str) -> TickResult:
        if not self.stopped:
            self.robot.damp()
        self.stopped, self.reason = True, reason
        return TickResult(None, True, reason)

    def _observation(self, imu, joints) -> np.ndarray:
        raw = np.concatenate([imu.ang_vel, gravity_in_body(imu.quat), self.command, joints.pos - self.default,
                              joints.vel, self.last_action])
        return np.clip(raw * self.scales, -self.meta["obs_clip"], self.meta["obs_clip"])

    def tick(self) -> TickResult:
        if self.stopped:
            return TickResult(None, True, self.reason)
        s, r, now = self.safety, self.robot, self.robot.now()
        imu, joints = r.read_imu(), r.read_joints()
        if now - min(imu.stamp, joints.stamp) > s.stale_proprio_s:
            return self.stop(f"stale proprioception: {now - min(imu.stamp, joints.stamp):.3f} s old "
                             f"(limit {s.stale_proprio_s} s)")
        for name, arr in (("IMU angular velocity", imu.ang_vel), ("IMU orientation", imu.quat),
                          ("joint positions", joints.pos), ("joint velocities", joints.vel)):
            if not np.all(np.isfinite(arr)):
                return self.stop(f"non-finite {name}")
        roll, pitch = roll_pitch(imu.quat)
        if abs(roll) > s.max_roll or abs(pitch) > s.max_pitch:
            return self.stop(f"orientation limit: roll {roll:.2f}, pitch {pitch:.2f} rad "
                             f"(limits {s.max_roll}, {s.max_pitch})")
        notes: list[str] = []
        o = self._observation(imu, joints)
        H = self.meta["history"]
        self.history = np.repeat(o[None], H, 0) if self.history is None else np.concatenate([self.history[1:], o[None]])
        feeds = {}
        if "depth" in self.inputs:
            frame = r.read_depth()
            if frame is not None and frame.stamp > self.last_depth_stamp:
                if not np.all(np.isfinite(frame.depth)):
                    return self.stop("non-finite depth frame")
                img = depth_to_input(frame, self.meta)
                n = self.meta["depth"]["frames"]
                self.frames = np.repeat(img[None], n, 0) if self.frames is None else \
                    np.concatenate([self.frames[1:], img[None]])
                self.last_depth_stamp = frame.stamp
            if self.frames is None:
                return self.stop("no depth frame yet")
            if now - self.last_depth_stamp > s.stale_depth_s:
                msg = f"stale depth: {now - self.last_depth_stamp:.3f} s old; keeping the last frames"
                warnings.warn(msg, stacklevel=2)
                notes.append(msg)
            feeds["depth"] = self.frames[None].astype(np.float32)
            feeds["history"] = self.history.reshape(1, -1).astype(np.float32)
            feeds.update(self.states)
        elif "body_map" in self.inputs:
            maps = r.read_heightmaps()
            if maps is None:
                return self.stop("no heightmap yet")
            if now - maps.stamp > s.stale_map_s:
                return self.stop(f"stale heightmaps: {now - maps.stamp:.3f} s old (limit {s.stale_map_s} s)")
            hm = self.meta["heightmaps"]
            if list(np.shape(maps.body)) != hm["body"]["shape"] or list(np.shape(maps.feet)) != hm["feet"]["shape"]:
                return self.stop(f"heightmap shapes {np.shape(maps.body)}, {np.shape(maps.feet)}; the policy "
                                 f"takes {hm['body']['shape']}, {hm['feet']['shape']}")
            if not (np.all(np.isfinite(maps.body)) and np.all(np.isfinite(maps.feet))):
                return self.stop("non-finite heightmap")
            feeds["history"] = self.history.reshape(1, -1).astype(np.float32)
            feeds["body_map"] = map_view(maps.body, hm)[None].astype(np.float32)
            feeds["foot_maps"] = map_view(maps.feet, hm)[None].astype(np.float32)
        else:
            feeds["obs"] = self.history.reshape(1, -1).astype(np.float32)
        out = dict(zip(self.outputs, self.sess.run(self.outputs, feeds)))
        if not all(np.all(np.isfinite(v)) for v in out.values()):
            return self.stop("non-finite policy output")
        raw_targets = out["joint_targets"][0].astype(np.float64)
        clip = self.meta["action_clip"]
        action = np.clip((raw_targets - self.default) / self.meta["action_scale"], -clip, clip)
        targets = np.clip(self.default + self.meta["action_scale"] * action, self.lower, self.upper)
        self.last_action = action
        for n in self.states:
            self.states[n] = out[n + "_out"]
        r.write_targets(targets, self.kp, self.kd)
        hm = out.get("heightmap")
        return TickResult(targets, False, "", None if hm is None else hm[0], notes)

    def run(self, seconds: float) -> list[TickResult]:
        """Tick at the control rate for ``seconds`` (the adapter's clock), or until a safety stop."""
        dt = 1.0 / self.meta["control_hz"]
        t0 = self.robot.now()
        out = []
        for k in range(int(round(seconds / dt))):
            res = self.tick()
            out.append(res)
            if res.stopped:
                break
            self.robot.wait_until(t0 + (k + 1) * dt)
        return out
