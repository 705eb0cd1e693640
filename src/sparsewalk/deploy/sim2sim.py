"""Sim-to-sim: run an exported policy through the deployment runner on a differently set-up MuJoCo
simulation (:class:`~sparsewalk.deploy.adapters.SimRobot`) and score it like the crossing eval."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from tqdm import tqdm

from sparsewalk.deploy.adapters import SimRobot
from sparsewalk.deploy.runner import PolicyRunner, load_graph
from sparsewalk.eval.crossing import SUCCESS_DISTANCE


def check_setup(control_dt: float, dt: float = 0.002, delay_s: float = 0.0, mass_scale=(1.0, 1.0),
                friction=(1.0, 1.0), depth_latency_s: float = 0.0, depth_source: str = "renderer",
                depth_noise: bool | None = None) -> None:
    """Refuse a second-simulation set-up (:class:`SimRobot` keywords) that cannot run the policy's rate."""
    from sparsewalk.config import ConfigError

    n = control_dt / dt if dt > 0 else 0.0
    if not (0 < dt <= control_dt and abs(n - round(n)) < 1e-6):
        raise ConfigError(f"invalid sim2sim option --dt {dt}: allowed a divisor of the {1000 * control_dt:g} ms "
                          "control period (e.g. 0.002 or 0.005)")
    for name, (lo, hi) in (("mass-scale", mass_scale), ("friction", friction)):
        if not 0 < lo <= hi:
            raise ConfigError(f"invalid sim2sim option --{name} {lo} {hi}: allowed 0 < low <= high")
    if delay_s < 0 or depth_latency_s < 0:
        raise ConfigError("invalid sim2sim option: --delay-s and --depth-latency-s must be >= 0")
    if depth_source not in SimRobot.DEPTH_SOURCES:
        raise ConfigError(f"invalid sim2sim option --depth-source {depth_source!r}: allowed "
                          f"{', '.join(SimRobot.DEPTH_SOURCES)}")


def sim2sim(onnx: str | Path, terrain: str, level: int, episodes: int = 20, seed: int = 0, vx: float = 0.8,
            seconds: float = 20.0, progress: bool = True, **robot_kw) -> dict:
    """Success (the base crosses the sparse part without a fall or a safety stop) and traversal rates over
    ``episodes`` episodes, each on a freshly generated tile with its own perturbations; ``falls_by`` counts
    the falls by :meth:`~sparsewalk.deploy.adapters.SimRobot.fall_reason`. ``robot_kw`` (dt, delay_s,
    mass_scale, friction, depth_latency_s, depth_source, depth_noise) changes the set-up, to find which
    difference a policy fails on."""
    from sparsewalk.config import TerrainConfig
    from sparsewalk.terrain.generators import generate, resolve_type

    _, meta = load_graph(onnx)
    heading = meta.get("heading", {"gain": 0.0})  # graphs exported before it was recorded: no steering
    dt = 1.0 / meta["control_hz"]
    check_setup(dt, **robot_kw)
    # a policy without a camera (blind, hmap_gt) has no frames to corrupt: depth_noise does not apply
    if robot_kw.get("depth_noise") and "depth" in meta and not meta["depth"].get("noise"):
        from sparsewalk.config import ConfigError

        raise ConfigError("invalid sim2sim option --depth-noise: the policy's metadata has no depth sensor model "
                          "(it trained on clean frames, or was exported before the model was recorded): re-export "
                          "it, or pass --no-depth-noise")
    kind = resolve_type(terrain)
    rng = np.random.default_rng(seed)
    success, traversal, stops = [], [], []
    falls_by = {"torso contact": 0, "base low": 0, "tilt": 0}
    for e in tqdm(range(episodes), desc=f"sim2sim {kind} L{level}", unit="ep", disable=not progress, leave=False):
        layout = generate(kind, level, TerrainConfig(), rng)
        robot = SimRobot(layout, meta, seed=seed * 1000 + e, **robot_kw)
        runner = PolicyRunner(onnx, robot, command=(vx, 0.0, 0.0))
        best, ok, reason, why = 0.0, False, "", ""
        goal = min(layout.sparse_start + SUCCESS_DISTANCE, layout.sparse_end)
        for k in range(int(round(seconds / dt))):
            if heading["gain"] > 0:  # steer back toward +x as training did (on a robot: the operator's command)
                runner.command[2] = np.clip(-heading["gain"] * robot.yaw(), *heading["yaw_range"])
            res = runner.tick()
            if res.stopped:
                reason = res.reason
                break
            robot.wait_until((k + 1) * dt)
            x = float(robot.data.qpos[0])
            best = max(best, x - layout.sparse_start)
            fall = robot.fall_reason()
            if fall:
                reason, why = "fall", fall
                break
            if x >= goal:
                ok = True
                break
        robot.close()
        success.append(ok)
        traversal.append(1.0 if ok else float(np.clip(best / (goal - layout.sparse_start), 0.0, 1.0)))
        stops.append(reason)
        if why:
            falls_by[why] += 1
    return {"terrain": kind, "level": level, "episodes": episodes, "vx": vx, "seed": seed,
            "success_rate": float(np.mean(success)), "traversal_rate": float(np.mean(traversal)),
            "safety_stops": sum(1 for r in stops if r and r != "fall"), "falls": stops.count("fall"),
            "falls_by": falls_by, "setup": _setup(robot)}


def falls_text(result: dict) -> str:
    """The falls of a :func:`sim2sim` result by reason, e.g. 'torso contact 4, tilt 1' ('' without falls)."""
    return ", ".join(f"{k} {v}" for k, v in result["falls_by"].items() if v)


def _setup(robot: SimRobot) -> dict:
    """The second simulation's set-up, as the results and the CLI report it."""
    setup = {"dt": robot.dt, "actuator_delay_s": robot.delay, "mass_scale": robot.mass_scale,
             "friction": robot.friction_range, "depth": "none"}
    if robot.depth_cfg is not None:
        src = {"renderer": "mujoco.Renderer", "raycast": "training ray caster"}[robot.depth_source]
        setup |= {"depth": src + (" + sensor noise" if robot.depth_noise else ""),
                  "depth_latency_s": robot.depth_latency}
    return setup


def sim2sim_markdown(result: dict, onnx: str, training: dict | None = None, checkpoint: str | None = None) -> str:
    """A short report: the set-up, the sim-to-sim rates, and the training-sim eval beside them if given."""
    r = result
    why = falls_text(r) or "none"
    lines = [f"# Sim-to-sim: {onnx}", "",
             f"{r['episodes']} episodes on {r['terrain']} level {r['level']}, forward command {r['vx']:.2f} m/s, seed "
             f"{r['seed']}. Second simulation: " + ", ".join(f"{k} {v}" for k, v in r["setup"].items()) + ".", "",
             "| simulation | episodes / robots | success | traversal | falls (by reason) | safety stops |",
             "| --- | --- | --- | --- | --- | --- |",
             f"| sim-to-sim | {r['episodes']} | {r['success_rate']:.3f} | {r['traversal_rate']:.3f} | {r['falls']} "
             f"({why}) | {r['safety_stops']} |"]
    if training is not None:
        lines.append(f"| training sim ({checkpoint}) | {training['robots']} | {training['success_rate']:.3f} | "
                     f"{training['traversal_rate']:.3f} | {training['fall_rate'] * training['robots']:.0f} | - |")
        gap = training["success_rate"] - r["success_rate"]
        lines += ["", f"Gap in success: {gap:+.3f} (training minus sim-to-sim)."]
    return "\n".join(lines) + "\n"


def write_sim2sim(result: dict, out_prefix: str | Path, onnx: str, training: dict | None = None,
                  checkpoint: str | None = None) -> tuple[Path, Path]:
    """OUT.json ({"onnx", "sim2sim", "training_sim", "checkpoint"}) and OUT.md."""
    import json

    out = Path(out_prefix)
    out.parent.mkdir(parents=True, exist_ok=True)
    jp, mp = out.with_name(out.name + ".json"), out.with_name(out.name + ".md")
    jp.write_text(json.dumps({"onnx": str(onnx), "checkpoint": checkpoint, "sim2sim": result,
                              "training_sim": training}, indent=2, default=list) + "\n")
    mp.write_text(sim2sim_markdown(result, str(onnx), training, checkpoint))
    return jp, mp
