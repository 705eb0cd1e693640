"""Eager torch ops per control step and per PPO update of a preset, and the host syncs among them (CPU).

    python benchmarks/op_counts.py [--preset proposed] [--num-envs 64]

On a GPU every eager op that computes is one kernel launch (views such as ``slice`` or ``t`` launch none), and
a host sync (``item()``, ``nonzero``, a boolean-mask index) waits for the GPU to drain its queue. These counts
hardly depend on the number of envs, so a CPU run tells how many launches and syncs the GPU path makes per
control step and per update; timing them needs a GPU (benchmarks/gpu_check.sh). Counted with a
``TorchDispatchMode``, so the backward pass of the update is included.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import tempfile

import torch
from torch.utils._python_dispatch import TorchDispatchMode

from sparsewalk.bench import with_num_envs
from sparsewalk.config import get_preset
from sparsewalk.train.trainer import make_trainer

SYNCS = {"aten._local_scalar_dense.default": "item()", "aten.nonzero.default": "nonzero",
         "aten.masked_select.default": "masked_select", "aten._unique2.default": "unique",
         "aten.repeat_interleave.Tensor": "repeat_interleave"}
VIEWS = {"view", "_unsafe_view", "slice", "select", "t", "transpose", "permute", "expand", "unsqueeze", "squeeze",
         "reshape", "alias", "detach", "as_strided", "unbind", "split", "split_with_sizes", "chunk", "narrow",
         "diagonal", "unfold", "view_as_real", "_reshape_alias", "lift_fresh"}


class OpCounter(TorchDispatchMode):
    """Counts the aten ops that run inside it: all, those that are not views, and host syncs by kind."""

    def __init__(self, host_scalars=()) -> None:
        """``host_scalars``: tensors that stay on the host on a GPU too (Adam's step counts), whose reads are
        not syncs."""
        super().__init__()
        self.host = {id(t) for t in host_scalars}
        self.ops = 0
        self.views = 0
        self.syncs: collections.Counter[str] = collections.Counter()

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        name = str(func)
        self.ops += 1
        self.views += name.split(".")[1] in VIEWS
        if name in SYNCS:
            if not (args and id(args[0]) in self.host):
                self.syncs[SYNCS[name]] += 1
        elif name.startswith("aten.index") and len(args) > 1 and isinstance(args[1], (list, tuple)) and any(
                isinstance(i, torch.Tensor) and i.dtype == torch.bool for i in args[1]):
            self.syncs["bool-mask index"] += 1
        return func(*args, **(kwargs or {}))

    def line(self, what: str, per: int = 1) -> str:
        syncs = ", ".join(f"{k} {v / per:.1f}" for k, v in sorted(self.syncs.items())) or "none"
        return (f"{what}: {self.ops / per:,.0f} ops, of which {(self.ops - self.views) / per:,.0f} compute "
                f"(≈ kernel launches on a GPU); host syncs: {syncs}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--preset", default="proposed")
    ap.add_argument("--num-envs", type=int, default=64)
    args = ap.parse_args()
    cfg = with_num_envs(get_preset(args.preset), args.num_envs)
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as d:
        cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, run_dir=d))
        tr = make_trainer(cfg, quiet=True)
        tr.train_iteration()  # warm-up: lazy buffers, normalisers
        steps = cfg.ppo.num_steps
        print(f"preset {args.preset}; num_envs {args.num_envs}; {steps} control steps per iteration")
        with OpCounter() as c:
            tr.collect()
        print(c.line("collection, per control step (env step included)", steps))
        with OpCounter() as c:
            for _ in range(steps):
                tr.env.step(torch.zeros(args.num_envs, 12))
        print(c.line("env step alone, per control step", steps))
        steps_of_adam = [st["step"] for st in tr.ppo.optimizer.state.values()]
        with OpCounter(steps_of_adam) as c:
            tr.update()
        print(c.line(f"update, per iteration (preset's joint steps: {cfg.model.joint_minibatches or 'all'})"))
        if cfg.model.kind == "paper" and cfg.model.joint_minibatches != 1:
            tr.ppo.model = dataclasses.replace(tr.ppo.model, joint_minibatches=1)
            with OpCounter(steps_of_adam) as c:
                tr.update()
            print(c.line("update, per iteration, --joint-minibatches 1"))
        tr.env.close()


if __name__ == "__main__":
    main()
