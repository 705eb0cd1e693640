"""Atomic checkpoint files and the checks that make a bad one fail with a clear message."""

from __future__ import annotations

import datetime
import json
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

import torch

from sparsewalk.config import Config, ConfigError
from sparsewalk.config.schema import RESUME_CHANGEABLE, resume_accepts

FORMAT = "sparsewalk-checkpoint-v1"


class CheckpointError(RuntimeError):
    """A checkpoint is missing, unreadable, or does not fit the requested config."""


def atomic_write_bytes(path: Path, write) -> None:
    """Write through ``write(file)`` into a temporary file beside ``path``, fsync it, then rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)  # mkstemp creates 0600 files
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def save(path: Path, payload: dict[str, Any]) -> None:
    payload = {"format": FORMAT, **payload}
    atomic_write_bytes(Path(path), lambda f: torch.save(payload, f))


def save_json(path: Path, obj: Any) -> None:
    atomic_write_bytes(Path(path), lambda f: f.write((json.dumps(obj, indent=2) + "\n").encode()))


def load(path: str | Path) -> dict[str, Any]:
    """Load a checkpoint, raising :class:`CheckpointError` with what was wrong and what to do."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(
            f"checkpoint not found: {path} (pass the path of a .pt file written by `sparsewalk train`)"
        )
    try:
        payload = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # torch raises many types for truncated or foreign files
        raise CheckpointError(f"checkpoint {path} is corrupt or not a torch file ({type(e).__name__}: {e})") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a sparsewalk checkpoint (expected format {FORMAT!r})")
    try:
        payload["config_obj"] = Config.from_dict(payload["config"])
    except (KeyError, TypeError, ConfigError) as e:
        raise CheckpointError(f"checkpoint {path} holds an unreadable config: {e}") from None
    return payload


ARCH_FIELDS = (
    ("env", "obs", "history"),
    ("ppo", "actor_hidden"),
    ("ppo", "critic_hidden"),
    ("ppo", "normalize_obs"),
    ("ppo", "map_encoder"),
)
"""Config fields that fix the network shapes: a checkpoint only loads into a config that agrees on them."""


def _get(d: dict, keys: tuple[str, ...]) -> Any:
    for k in keys:
        d = d[k]
    return d


def check_compatible(saved: Config, wanted: Config, path: str | Path, fields=ARCH_FIELDS) -> None:
    """Raise :class:`CheckpointError` naming every field where the checkpoint's config differs."""
    s, w = saved.to_dict(), wanted.to_dict()
    diffs = [
        f"{'.'.join(f)}: checkpoint {_get(s, f)!r} vs requested {_get(w, f)!r}"
        for f in fields
        if _get(s, f) != _get(w, f)
    ]
    if saved.preset != wanted.preset:
        diffs.insert(0, f"preset: checkpoint {saved.preset!r} vs requested {wanted.preset!r}")
    if diffs:
        raise CheckpointError(
            f"checkpoint {path} was trained with an incompatible config: " + "; ".join(diffs)
            + f". Use --preset {saved.preset} with its own settings, or train a new run."
        )


def config_diff(a: Config, b: Config, ignore: tuple[str, ...] = ()) -> list[str]:
    """Dotted names of the leaf fields that differ between two configs."""
    out: list[str] = []

    def walk(x: Any, y: Any, prefix: str) -> None:
        if isinstance(x, dict):
            for k in x:
                walk(x[k], y.get(k), f"{prefix}{k}.")
        elif x != y and prefix[:-1] not in ignore:
            out.append(f"{prefix[:-1]}: {x!r} -> {y!r}")

    walk(a.to_dict(), b.to_dict(), "")
    return out


RESUME_FREE = ("train.max_iterations", "train.device", "train.run_dir", "train.resume_changes", "sim.nthread",
               "train.torch_threads", "train.init_curriculum", "train.keep_policies")
"""Fields that may always differ on ``--resume``: a moved or copied run dir resumes where it is now, the thread
counts (for example one each for two runs sharing a 2-core host) change the speed, not what is learned,
``init_curriculum`` acts only at a fresh start, and ``keep_policies`` only adds copies of the slim policy."""


def resume_check(saved: Config, cfg: Config, where: Path, iteration: int, log: bool = True) -> list[str]:
    """The config changes a ``--resume`` (at ``iteration``) of the run saved with ``saved`` takes on with ``cfg``: raises
    CheckpointError for any change that ``cfg.train.resume_changes`` does not allow, else returns the allowed
    ones (``name: old -> new``) and, with ``log`` (one process of a distributed run), prints them and appends
    them to ``where / config_changes.jsonl``."""
    names = cfg.train.resume_changes
    diffs = config_diff(saved, cfg, ignore=RESUME_FREE)
    refused = [d for d in diffs if not resume_accepts(d.split(":", 1)[0], names)]
    if refused:
        raise CheckpointError(
            f"cannot resume {where}: the requested config differs from the checkpoint's in " + "; ".join(refused)
            + " (train.max_iterations, train.device and the thread counts may always change on --resume; name others in"
            f" --train.resume-changes, which allows fields under {', '.join(RESUME_CHANGEABLE)})")
    if diffs and log:
        line = {"time": datetime.datetime.now().isoformat(timespec="seconds"), "iteration": iteration,
                "changes": diffs}
        with open(Path(where) / "config_changes.jsonl", "a") as f:
            f.write(json.dumps(line) + "\n")
        print("resuming with changed settings: " + "; ".join(diffs), file=sys.stderr)
    return diffs


def average_policies(paths: list[str | Path]) -> dict[str, Any]:
    """A slim checkpoint whose policy is the element-wise mean of the policies in ``paths`` (checkpoints of one
    run, e.g. its slim policy.pt kept every few iterations: weight averaging along a trajectory). Float tensors
    are averaged; the others (counts) and the metadata come from the last checkpoint, and ``averaged_from``
    lists the inputs. All must share the preset and the tensor shapes."""
    if len(paths) < 2:
        raise CheckpointError(f"averaging needs at least 2 checkpoints, got {len(paths)}")
    payloads = [load(p) for p in paths]
    first, last = payloads[0], payloads[-1]
    presets = [p["config"].get("preset") for p in payloads]
    for path, p, preset in zip(paths, payloads, presets):
        if preset != presets[0]:
            raise CheckpointError(f"cannot average {path} (preset {preset!r}) with {paths[0]} (preset {presets[0]!r}): "
                                  "all checkpoints must come from the same preset")
        views = [(q["config_obj"].env.obs.heightmap_floor, q["config_obj"].env.obs.heightmap_pit_value)
                 for q in (first, p)]
        if views[0] != views[1]:
            raise CheckpointError(f"cannot average {path} (maps' floor, pit value {views[1]}) with {paths[0]} "
                                  f"({views[0]}): their policies read different maps (env.obs.heightmap_floor, "
                                  "env.obs.heightmap_pit_value); allowed: checkpoints that trained on the same maps")
        a, b = first["policy"], p["policy"]
        bad = sorted(set(a) ^ set(b)) or [k for k in a if a[k].shape != b[k].shape]
        if bad:
            raise CheckpointError(f"cannot average {path} with {paths[0]}: their policies differ in {bad[:5]} "
                                  "(allowed: checkpoints of the same architecture)")
    policy = {k: (sum(p["policy"][k] for p in payloads) / len(payloads) if torch.is_floating_point(v)
                  else last["policy"][k].clone()) for k, v in last["policy"].items()}
    return {"config": last["config"], "iteration": last["iteration"], "env_steps": last["env_steps"],
            "wall_time": last.get("wall_time", 0.0), "policy": policy,
            "averaged_from": [{"path": str(pa), "iteration": p["iteration"]} for pa, p in zip(paths, payloads)]}
