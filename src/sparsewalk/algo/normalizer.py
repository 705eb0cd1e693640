"""Running mean / std observation normalisation."""

from __future__ import annotations

import torch
from torch import nn


def per_input_count(count: torch.Tensor, dim: int) -> torch.Tensor:
    """A ``RunningNorm`` sample count as (dim,): checkpoints written before the count was kept per input
    store one shared 0-dim count."""
    return count.expand(dim).clone() if count.dim() == 0 else count


class RunningNorm(nn.Module):
    """Normalises (B, D) inputs with running statistics (Chan et al. parallel update).

    Statistics update only in training mode, via :meth:`update`; they are buffers, so they are saved in
    the module's state dict and exported with the policy. The sample count is kept per input, so inputs that
    a warm start adds (count 0) learn their statistics from the first batch on, while the inherited ones keep
    theirs.
    """

    def __init__(self, dim: int, eps: float = 1e-2, clip: float = 5.0) -> None:
        super().__init__()
        self.eps, self.clip = eps, clip
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("var", torch.ones(dim))
        self.register_buffer("count", torch.zeros(dim, dtype=torch.float64))

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs) -> None:
        count = state_dict.get(prefix + "count")
        if count is not None:
            state_dict[prefix + "count"] = per_input_count(count, self.count.shape[0])
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        from sparsewalk.train.distributed import sum_tensors, world

        b = x.shape[0]
        if world()[1] > 1:  # pool the batch statistics of every rank, so that all normalisers stay equal
            n, s1, s2 = sum_tensors(torch.tensor(float(b)), x.sum(0), x.square().sum(0))
            b = int(n.item())
            if b == 0:
                return
            bm = (s1 / b).float()
            bv = (s2 / b - (s1 / b).square()).clamp(min=0).float()
        else:
            if b == 0:
                return
            # two passes, the second in place on its one temporary: on the 2-core host ``x.var(0)`` over the
            # teacher's (1024, 1111) batch took 4.6 ms and this 0.7 ms (0.14 s of a 2.1 s collection), equal to
            # float32 rounding (tests/test_ppo.py)
            bm = x.mean(0)
            bv = (x - bm).square_().mean(0)
        tot = self.count + b
        delta = bm - self.mean
        w = (b / tot).float()
        self.mean += delta * w
        self.var.copy_((self.var * (1 - w) + bv * w + delta.square() * w * (1 - w)))
        self.count.copy_(tot)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return ((x - self.mean) / torch.sqrt(self.var + self.eps)).clamp(-self.clip, self.clip)
