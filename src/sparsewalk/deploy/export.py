"""Export a trained policy to ONNX: the deployable graph with its recurrent state passed explicitly and the
metadata a robot runner needs to reproduce the training pipeline.

Paper model graph:
    inputs  depth (B, 2, H, W) preprocessed frames, oldest first; history (B, H1*45) raw o^H1, oldest
            first; h_prop (B, 128), h_trcr (B, 128) recurrent states (zeros at start-up)
    outputs joint_targets (B, 12) [rad] for the PD controllers; heightmap (B, 33, 17) the reconstruction
            (when the model has one); h_prop_out, h_trcr_out the new recurrent states
MLP model graph, blind:
    inputs  obs (B, H1*45) the o_t history; outputs joint_targets (B, 12).
MLP model graph with ground-truth heightmaps (preset hmap_gt):
    inputs  history (B, H1*45); body_map (B, 33, 17) H^b; foot_maps (B, 4, 5, 5) H^f (grids, frame and height
            reference in the ``heightmaps`` metadata); outputs joint_targets (B, 12). The maps come from a
            mapping source outside the policy (MoCap and a terrain model on a real robot, the terrain itself
            in the sim-to-sim adapter), as in the paper's HMap GT.
Metadata (``metadata_props``, each value JSON): see :func:`metadata`.
"""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import torch
from torch import nn

from sparsewalk.config import Config
from sparsewalk.robots import lite3


class PaperGraph(nn.Module):
    def __init__(self, policy, action_clip: float) -> None:
        super().__init__()
        self.policy = policy
        self.clip = action_clip
        self.register_buffer("default_pose", torch.tensor(lite3.DEFAULT_POSE, dtype=torch.float32))

    def forward(self, depth, history, h_prop, h_trcr):
        out = self.policy.step(history, depth, {"prop": h_prop, "trcr": h_trcr})
        targets = self.default_pose + lite3.ACTION_SCALE * out["mean"].clamp(-self.clip, self.clip)
        outs = [targets]
        if out["refined"] is not None:
            outs.append(out["refined"])
        return (*outs, out["state"]["prop"], out["state"]["trcr"])


class MLPGraph(nn.Module):
    def __init__(self, policy, action_clip: float) -> None:
        super().__init__()
        self.policy = policy
        self.clip = action_clip
        self.register_buffer("default_pose", torch.tensor(lite3.DEFAULT_POSE, dtype=torch.float32))

    def forward(self, obs):
        return self.default_pose + lite3.ACTION_SCALE * self.policy.action_mean(obs).clamp(-self.clip, self.clip)


class HeightmapMLPGraph(MLPGraph):
    """The MLP actor over [history, H^b, H^f], with the maps as separate, shaped inputs."""

    def forward(self, history, body_map, foot_maps):
        n = history.shape[0]
        return super().forward(torch.cat([history, body_map.reshape(n, -1), foot_maps.reshape(n, -1)], -1))


SENSOR_MODEL_FIELDS = ("noise_std_base", "noise_std_per_m2", "dropout_prob", "holes_per_frame", "hole_radius_px",
                       "edge_threshold", "edge_noise_prob")
"""The DepthConfig fields of the sensor model that the metadata records (``depth.noise``)."""


def metadata(cfg: Config) -> dict:
    """Everything the runner needs besides the weights (values are JSON-serialisable)."""
    from sparsewalk.env.observations import PROPRIO_DIM, proprio_scales
    from sparsewalk.sensors.depth import intrinsics

    e, dc = cfg.env, cfg.env.depth
    fx, fy, cx, cy = intrinsics(dc)
    meta = {
        "format": "sparsewalk-policy-1",
        "preset": cfg.preset,
        "model_kind": cfg.model.kind,
        "map_source": cfg.model.map_source if cfg.model.kind == "paper" else "",
        "joint_names": list(lite3.JOINT_NAMES),
        "default_pose": [float(x) for x in lite3.DEFAULT_POSE],
        "kp": float(lite3.KP), "kd": float(lite3.KD),
        "action_scale": float(lite3.ACTION_SCALE), "action_clip": float(e.action_clip),
        "joint_lower": [float(x) for x in lite3.JOINT_LOWER], "joint_upper": [float(x) for x in lite3.JOINT_UPPER],
        "control_hz": 1.0 / cfg.sim.control_dt,
        "history": e.obs.history, "proprio_dim": PROPRIO_DIM,
        "proprio_layout": ["ang_vel(3)", "gravity(3)", "command(3)", "dof_pos - default(12)", "dof_vel(12)",
                           "last_action(12)"],
        "proprio_scales": [float(x) for x in proprio_scales(e.obs)],
        "obs_clip": float(e.obs.clip),
        # how training steered forward commands: 0 = none, else yaw-rate command = clip(-gain * yaw, yaw_range)
        "heading": {"gain": float(e.commands.heading_gain), "yaw_range": [float(x) for x in e.commands.ang_vel_yaw]},
    }
    if dc.enabled:
        meta["depth"] = {
            "height": dc.height, "width": dc.width, "frames": dc.frames, "rate_hz": dc.rate_hz,
            "hfov_deg": dc.hfov_deg, "vfov_deg": dc.vfov_deg, "fx": fx, "fy": fy, "cx": cx, "cy": cy,
            "near": dc.near, "far": dc.far, "mount_pos": list(dc.mount_pos), "mount_pitch_deg": dc.mount_pitch_deg,
            "preprocess": "invalid (0, nan, inf) -> far; clip [near, far]; (d - near) / (far - near) - 0.5",
            # the sensor model training applied ({} when it trained on clean frames): for sim-to-sim checks
            "noise": {k: getattr(dc, k) for k in SENSOR_MODEL_FIELDS} if dc.noise else {},
        }
    if cfg.model.kind == "mlp" and e.policy_heightmaps:
        from sparsewalk.sensors import heightmap as hm

        meta["heightmaps"] = {
            "body": {"shape": list(hm.BODY_SHAPE), "x": list(hm.BODY_X), "y": list(hm.BODY_Y), "res": hm.BODY_RES,
                     "order": "x-major: [i, j] at x = x0 + res i, y = y0 + res j, yaw-aligned base frame"},
            "feet": {"shape": [4, *hm.FOOT_SHAPE], "half": hm.FOOT_HALF, "res": hm.BODY_RES,
                     "order": "per foot in joint_names leg order, x-major around the foot centre, yaw-aligned"},
            "reference": "terrain height minus base height, h(p) - z_base [m]",
            "clip": [e.obs.heightmap_floor, hm.HEIGHT_CLIP[1]],
            # every value below the clip's floor reads this instead (env.obs.heightmap_pit_value); None: a clip
            "pit_value": e.obs.heightmap_pit_value,
        }
    return meta


def graph_inputs(policy, cfg: Config, batch: int = 1) -> tuple[nn.Module, tuple, list[str], list[str]]:
    """(module, example inputs, input names, output names) of the deployable graph."""
    from sparsewalk.algo.actor_critic import ActorCritic
    from sparsewalk.env.observations import obs_dims

    if isinstance(policy, ActorCritic):
        if cfg.env.policy_heightmaps:
            from sparsewalk.sensors.heightmap import BODY_SHAPE, FOOT_SHAPE

            ex = (torch.zeros(batch, cfg.env.obs.history * 45), torch.zeros(batch, *BODY_SHAPE),
                  torch.zeros(batch, 4, *FOOT_SHAPE))
            return (HeightmapMLPGraph(policy, cfg.env.action_clip), ex, ["history", "body_map", "foot_maps"],
                    ["joint_targets"])
        return (MLPGraph(policy, cfg.env.action_clip), (torch.zeros(batch, obs_dims(cfg.env)[0]),), ["obs"],
                ["joint_targets"])
    dc = cfg.env.depth
    if policy.source == "ground_truth":
        raise ValueError(f"preset {cfg.preset!r} reads the ground-truth map, which a robot does not have: "
                         "export a policy with a reconstructor (e.g. proposed)")
    ex = (torch.zeros(batch, dc.frames, dc.height, dc.width), torch.zeros(batch, cfg.env.obs.history * 45),
          torch.zeros(batch, 128), torch.zeros(batch, 128))
    outs = ["joint_targets"] + (["heightmap"] if policy.source == "reconstruction" else []) + ["h_prop_out",
                                                                                              "h_trcr_out"]
    return PaperGraph(policy, cfg.env.action_clip), ex, ["depth", "history", "h_prop", "h_trcr"], outs


def export_onnx(policy, cfg: Config, out: str | Path) -> Path:
    import onnx

    policy.eval()
    module, example, inputs, outputs = graph_inputs(policy, cfg)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    # the TorchScript exporter traces fixed shapes; torch's attention checks trigger harmless TracerWarnings
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(module, example, str(tmp), input_names=inputs, output_names=outputs,
                          dynamic_axes={n: {0: "batch"} for n in inputs + outputs}, opset_version=17,
                          dynamo=False)
    model = onnx.load(str(tmp))
    for k, v in metadata(cfg).items():
        entry = model.metadata_props.add()
        entry.key, entry.value = k, json.dumps(v)
    onnx.save(model, str(tmp))
    tmp.replace(out)
    return out


def read_metadata(path: str | Path) -> dict:
    import onnx

    model = onnx.load(str(path), load_external_data=False)
    return {p.key: json.loads(p.value) for p in model.metadata_props}


def max_abs_difference(policy, cfg: Config, path: str | Path, batch: int = 8, steps: int = 5, seed: int = 0) -> float:
    """Run torch and onnxruntime side by side on random inputs for ``steps`` recurrent steps; the largest
    absolute difference of any output."""
    import numpy as np
    import onnxruntime as ort

    module, example, inputs, outputs = graph_inputs(policy, cfg, batch)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    g = torch.Generator().manual_seed(seed)
    worst = 0.0
    state = None
    for _ in range(steps):
        xs = [torch.randn(x.shape, generator=g) * (0.3 if x.dim() == 4 else 1.0) for x in example]
        if state is not None:
            xs[-2:] = state
        with torch.no_grad():
            ref = module(*xs)
        ref = ref if isinstance(ref, tuple) else (ref,)
        got = sess.run(outputs, {n: x.numpy() for n, x in zip(inputs, xs)})
        worst = max(worst, max(float(np.abs(r.numpy() - o).max()) for r, o in zip(ref, got)))
        if "h_prop" in inputs:
            state = [torch.from_numpy(got[-2]), torch.from_numpy(got[-1])]
    return worst if math.isfinite(worst) else float("inf")
