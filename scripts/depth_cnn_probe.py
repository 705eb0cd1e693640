"""Does the depth CNN's downsampling lose what the frames show? A probe with no memory: fresh CNNs map one depth
pair straight to the part of H^b the camera sees (x from 0.5 m to 1.1 m ahead of the base), each trained the same
Adam steps on a recording's frames (``sparsewalk pretrain --recording``), scored on held-out envs' frames.

    python scripts/depth_cnn_probe.py --recording REC.pt [--val-recording OTHER_TILES.pt] --steps 2000 --out PREFIX

Arms: T-RCr's depth CNNs (``--model.depth-cnn``, :data:`DEPTH_CNNS`): ``paper`` (Table 5's as :class:`DepthCNN` reads
it: a stride-4 convolution and a stride-4 max-pool, 128 values), ``mid`` (a stride-2 convolution in place of the
max-pool, 384 values) and ``fine`` (four convolutions of stride 2, 1536 values), each followed by the same MLP head
[256] to the 13 x 17 cells. Each frame pair is paired with H^b of the first step it was shown. The loss is L1 on
those cells. Writes PREFIX.json. A lower MAE of ``fine`` at the same steps says the paper's early downsampling loses
detail that one frame pair holds; the same MAE says the frames are the limit.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch
from torch import nn

from sparsewalk.models.paper import DEPTH_CNNS, DepthCNN
from sparsewalk.sensors.heightmap import BODY_RES, BODY_SHAPE, BODY_X
from sparsewalk.train.pretrain import read_recordings, recordings_held_out

SEEN_FROM_ROW = round((0.5 - BODY_X[0]) / BODY_RES)
"""The first row of H^b at x >= 0.5 m ahead of the base: nearer cells are below the camera's view."""


def probe(kind: str, frames: int, height: int, width: int) -> nn.Module:
    """A depth CNN of ``kind`` (a key of :data:`DEPTH_CNNS`) and an MLP head to the seen rows of H^b."""
    cnn = DepthCNN(frames, height, width, kind)
    with torch.no_grad():
        dim = cnn(torch.zeros(1, frames, height, width)).shape[-1]
    cells = (BODY_SHAPE[0] - SEEN_FROM_ROW) * BODY_SHAPE[1]
    return nn.Sequential(cnn, nn.Linear(dim, 256), nn.ELU(), nn.Linear(256, cells))


def frame_pairs(rec) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(frame index, its first step t, its env n) of every depth pair the recording shows."""
    T, N = rec.frame.shape
    flat = rec.frame.reshape(-1)
    first = torch.full((len(rec.frames),), T * N, dtype=torch.long)
    first.scatter_reduce_(0, flat, torch.arange(T * N), reduce="amin")
    seen = first < T * N
    idx = seen.nonzero().squeeze(-1)
    return idx, first[idx] // N, first[idx] % N


def seen_targets(rec) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(frame index, env, the seen rows of H^b flattened) of every depth pair of ``rec`` (:func:`frame_pairs`)."""
    idx, t, n = frame_pairs(rec)
    return idx, n, rec.hb[t, n, SEEN_FROM_ROW:].reshape(len(idx), -1)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--recording", nargs="+", required=True, help="recordings of equal length (sparsewalk pretrain)")
    ap.add_argument("--arms", nargs="+", default=["paper", "fine"], choices=sorted(DEPTH_CNNS))
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--lr", type=float, default=1e-3, help="Adam's rate at the start (cosine decay to 0)")
    ap.add_argument("--val-share", type=float, default=0.25)
    ap.add_argument("--val-recording", nargs="+", default=[],
                    help="recordings on other tiles whose pairs, all of them, are held out (then every pair of "
                         "--recording trains); without it a share of --recording's envs, on tiles other envs walk")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    if a.val_recording:  # held out by tile: every pair of the training recordings trains
        rec, vrec = read_recordings(a.recording), read_recordings(a.val_recording)
        idx, _, target = seen_targets(rec)
        vidx, _, vtarget = seen_targets(vrec)
        tr, va = torch.arange(len(idx)), torch.arange(len(vidx))
    else:
        rec, _, val_envs = recordings_held_out(a.recording, a.val_share)
        vrec = rec
        idx, n, target = seen_targets(rec)
        vidx, vtarget = idx, target
        val = torch.isin(n, val_envs)
        tr, va = (~val).nonzero().squeeze(-1), val.nonzero().squeeze(-1)
    rows = {}
    for kind in a.arms:
        torch.manual_seed(a.seed)
        net = probe(kind, *rec.frames.shape[1:])
        opt = torch.optim.Adam(net.parameters(), lr=a.lr)
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, a.steps)
        gen = torch.Generator().manual_seed(a.seed)
        t0 = time.perf_counter()
        net.train()
        for _ in range(a.steps):
            i = tr[torch.randint(len(tr), (a.batch,), generator=gen)]
            loss = (net(rec.frames[idx[i]].float()) - target[i].float()).abs().mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
        secs = time.perf_counter() - t0
        net.eval()
        with torch.no_grad():
            err = torch.cat([(net(vrec.frames[vidx[va[j:j + 512]]].float()) - vtarget[va[j:j + 512]].float()).abs()
                             .mean(1) for j in range(0, len(va), 512)])
        rows[kind] = {"mae_cm": 100.0 * float(err.mean()), "train_s": secs,
                      "params": sum(p.numel() for p in net.parameters())}
        print(f"{kind}: {rows[kind]}", flush=True)
    print(f"\n{len(tr)} train / {len(va)} held-out frame pairs; cells x >= 0.5 m ({target.shape[1]}); {a.steps} "
          f"Adam steps of {a.batch}\n\n| CNN | weights | held-out MAE [cm] |\n| --- | --- | --- |")
    for k, r in rows.items():
        print(f"| {k} | {r['params']} | {r['mae_cm']:.2f} |")
    out = Path(a.out + ".json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"recording": a.recording, "val_recording": a.val_recording, "train_pairs": len(tr),
                               "val_pairs": len(va), "steps": a.steps, "batch": a.batch, "lr": a.lr,
                               "seen_from_row": SEEN_FROM_ROW, "rows": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
