"""Forward + backward time of each block of the paper's model at one batch size (CPU).

    python benchmarks/bench_modules.py [--batch 1536] [--threads 2] [--depth-cnn paper fine]

Prints one line per block (median of 3 runs after a warm-up), with the depth CNNs of ``--model.depth-cnn`` and the
U-Net refine decoder at several widths, then the time of one optimiser step on a replayed minibatch of T = 24 steps x
batch / 24 envs: the joint step on every loss (the paper's update) against a T-RCr-only step
(``--model.trcr-epochs``), for each of ``--depth-cnn``.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time

import torch

from sparsewalk.algo.actor_critic import mlp
from sparsewalk.algo.paper_ppo import PaperPPO, SequenceStorage
from sparsewalk.config import get_preset
from sparsewalk.models.paper import DEPTH_CNNS, DepthCNN, Fusion, MapEncoder, PaperPolicy, UNetRefine


def timed(module: torch.nn.Module, *inputs: torch.Tensor, repeats: int = 3) -> tuple[float, float]:
    fwd, bwd = [], []
    for k in range(repeats + 1):
        xs = [x.clone().requires_grad_(True) for x in inputs]
        t0 = time.perf_counter()
        y = module(*xs)
        t1 = time.perf_counter()
        y.sum().backward()
        t2 = time.perf_counter()
        if k:
            fwd.append(t1 - t0)
            bwd.append(t2 - t1)
    return statistics.median(fwd) * 1e3, statistics.median(bwd) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=1536)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--depth-cnn", nargs="+", default=["paper", "fine"], choices=sorted(DEPTH_CNNS),
                    help="T-RCr's depth CNNs of the minibatch steps")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    B = a.batch
    blocks = {
        **{f"depth CNN '{k}' (B/5 pairs)": (DepthCNN(kind=k), torch.randn(B // 5, 2, 58, 87)) for k in DEPTH_CNNS},
        "map encoder CNN": (MapEncoder(), torch.randn(B, 33, 17)),
        "fusion (46 tokens)": (Fusion(), torch.randn(B, 128), torch.randn(B, 45, 64)),
        "rough decoder MLP": (mlp(128, (128, 256), 561), torch.randn(B, 128)),
        "critic MLP": (mlp(713, (512, 256, 128), 1), torch.randn(B, 713)),
        "actor MLP": (mlp(96, (512, 256, 128), 12), torch.randn(B, 96)),
        "U-Net C=4 (default)": (UNetRefine(4), torch.randn(B, 33, 17)),
        "U-Net C=8": (UNetRefine(8), torch.randn(B, 33, 17)),
    }
    print(f"batch {B}, {a.threads} torch threads; forward / backward ms, median of 3")
    for name, (module, *inputs) in blocks.items():
        f, b = timed(module, *inputs)
        print(f"{name:30s} {f:8.1f} {b:8.1f}")
    print("one optimiser step on a replayed minibatch, ms, median of 5:")
    for kind in a.depth_cnn:
        for name, ms in minibatch_steps(B, kind).items():
            print(f"{name + f' ({kind} CNN)':30s} {ms:8.1f}")


def minibatch_steps(batch: int, depth_cnn: str = "paper", T: int = 24, repeats: int = 5) -> dict[str, float]:
    """Median ms of one joint step and of one T-RCr-only step over T steps of batch // T envs (random data,
    a new camera frame every 5 steps as at 10 Hz), with T-RCr's depth CNN ``depth_cnn``."""
    cfg = get_preset("proposed")
    cfg = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, depth_cnn=depth_cnn))
    torch.manual_seed(0)
    pol = PaperPolicy.from_config(cfg)
    N = max(1, batch // T)
    st = SequenceStorage(T, N, pol.prop_norm.mean.shape[0], pol.critic_norm.mean.shape[0], (2, 58, 87), 100, 96)
    g = torch.Generator().manual_seed(0)
    st.history, st.critic_obs = torch.randn(T, N, st.history.shape[-1]), torch.randn(T, N, st.critic_obs.shape[-1])
    st.depth = (torch.rand(T, N, 2, 58, 87) - 0.5).half()
    st.new_frame = torch.zeros(T, N, dtype=torch.bool)
    st.new_frame[::5] = True
    st.next_valid = torch.ones(T, N)
    st.h0 = pol.initial_state(N)
    ppo = PaperPPO(pol, cfg.ppo, cfg.model)
    envs = torch.arange(N)
    out = {}
    for name, fn in (("joint step (every loss)", lambda: ppo.losses(st, envs, g)),
                     ("T-RCr-only step", lambda: ppo.reconstruction_losses(st, envs))):
        ts = []
        for k in range(repeats + 1):
            t0 = time.perf_counter()
            ppo._step(fn()["total"])
            if k:
                ts.append(time.perf_counter() - t0)
        out[name] = statistics.median(ts) * 1e3
    return out


if __name__ == "__main__":
    main()
