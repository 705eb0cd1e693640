"""Forward + backward time of each block of the paper's model at one batch size (CPU).

    python benchmarks/bench_modules.py [--batch 1536] [--threads 2]

Prints one line per block (median of 3 runs after a warm-up) and the U-Net refine decoder at several widths.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from sparsewalk.algo.actor_critic import mlp
from sparsewalk.models.paper import DepthCNN, Fusion, MapEncoder, UNetRefine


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
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    B = a.batch
    blocks = {
        "depth CNN (B/5 frame pairs)": (DepthCNN(), torch.randn(B // 5, 2, 58, 87)),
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


if __name__ == "__main__":
    main()
