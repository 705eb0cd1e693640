"""Write a copy of a checkpoint with some config values changed, for what-if evals of settings that a policy can
run under without retraining (e.g. the maps' floor): the weights are untouched, and the new values are checked
as a training run would check them.

    python scripts/set_config.py IN.pt OUT.pt env.obs.heightmap_floor=-0.42 env.obs.heightmap_pit_value=-1.0

A value is read as JSON (numbers, true/false, null, lists), else kept as a string. The architecture's fields
(``checkpoint.ARCH_FIELDS``) are refused: the weights would no longer fit them.
"""

from __future__ import annotations

import argparse
import copy
import json
import sys

from sparsewalk.config import Config, ConfigError
from sparsewalk.train import checkpoint as ckpt


def set_values(config: dict, items: list[str]) -> dict:
    """A copy of the config dict with each ``dotted.key=value`` applied; raises ConfigError on a bad item."""
    out = Config.from_dict(copy.deepcopy(config)).to_dict()  # an older file gains the keys added since, at defaults
    arch = {".".join(f) for f in ckpt.ARCH_FIELDS}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"bad item {item!r}: expected dotted.key=value, e.g. env.obs.heightmap_floor=-0.42")
        if key in arch:
            raise ConfigError(f"{key} is an architecture field (allowed: any other key): the weights would not fit")
        *path, leaf = key.split(".")
        node = out
        for part in path:
            if not isinstance(node.get(part), dict):
                raise ConfigError(f"unknown config section {part!r} in {key!r} (allowed: {sorted(node)})")
            node = node[part]
        if leaf not in node:
            raise ConfigError(f"unknown config key {leaf!r} in {key!r} (allowed: {sorted(node)})")
        try:
            node[leaf] = json.loads(raw)
        except json.JSONDecodeError:
            node[leaf] = raw
    Config.from_dict(out)  # every value checked as for training
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("src")
    p.add_argument("dst")
    p.add_argument("items", nargs="+", metavar="KEY=VALUE")
    a = p.parse_args(argv)
    try:
        payload = ckpt.load(a.src)
        payload.pop("config_obj", None)
        payload["config"] = set_values(payload["config"], a.items)
    except (ckpt.CheckpointError, ConfigError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    payload.pop("format", None)
    ckpt.save(a.dst, payload)
    print(f"wrote {a.dst}: " + ", ".join(a.items))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
