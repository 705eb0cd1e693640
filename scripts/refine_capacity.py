"""Does the refine U-Net's size, or the rough decoder's, hold the map back? A depth student's T-RCr is replayed over a recording (``sparsewalk
pretrain --recording``) once, without gradient, which gives every step's rough map H^rough; then U-Nets of several
widths learn H^rough -> H^b on the same train envs for the same Adam steps, each scored on the held-out envs.

    python scripts/refine_capacity.py --checkpoint STUDENT.pt --recording REC.pt [REC2.pt ...] \
        --channels 4 8 16 --steps 3000 --out PREFIX

Arms: ``own`` (the student's U-Net, trained on from its weights: what more steps alone give) and ``fresh C`` for
every C of ``--channels`` (a new :class:`UNetRefine` of C channels from random weights). The loss is the student's
own (L1 with its ``model.recon_edge_weight`` on the edge cells). Because the rough maps are fixed, an arm can only
deblur what the rough decoder gives; in joint training the rough map would move with it too. Prints and writes
(PREFIX.json) the held-out MAE of H^rough, of the student's H^refined and of every arm, with the signed error on
foothold and pit cells (the eval's pit-cell rule), and the seconds each arm took.

With ``--decoders own 128,256 512,512 L1:128,256`` the arms are rough decoders instead, each reading the student's
z^depth (the memory's output, also replayed once): the student's own trained on, and fresh MLPs of the given hidden
widths with the paper's MSE (or L1). Their H^rough is scored: a wider decoder that reads a sharper map from the same
z^depth says the decoder is the bottleneck, none that does says the memory's 128 values are. ``cnn@512,512`` and
``pool@512,512`` feed a decoder z^depth together with the depth CNN's output for the step's frames, or its finer
768-value activation before the last two convolutions (:data:`CNN_LAYERS`): if these read a sharper map, the
memory loses what the CNN gives it, or the CNN's last convolutions lose what its image holds.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from sparsewalk.algo.actor_critic import mlp
from sparsewalk.algo.paper_ppo import map_losses
from sparsewalk.eval.crossing import map_bias_sums
from sparsewalk.eval.policy_io import load_policy
from sparsewalk.models.paper import HIDDEN, UNetRefine
from sparsewalk.sensors.heightmap import BODY_SHAPE
from sparsewalk.train.pretrain import Recording, recordings_held_out, replay_sequence


@torch.no_grad()
def rough_and_refined(policy, rec: Recording, chunk: int = 24) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(T, N, 33, 17) fp16 H^rough and H^refined of every env and step, and (T, N, 128) fp16 z^depth, the memory's
    output that the rough decoder reads (T-RCr from zero states, eval mode)."""
    policy.trcr.eval()
    T, N = rec.dones.shape
    rough = torch.empty(T, N, *rec.hb.shape[2:], dtype=torch.float16)
    refined = torch.empty_like(rough)
    z = torch.empty(T, N, HIDDEN, dtype=torch.float16)
    state, envs = {"prop": torch.zeros(N, HIDDEN), "trcr": torch.zeros(N, HIDDEN)}, torch.arange(N)
    for t0 in range(0, T, chunk):
        t1 = min(T, t0 + chunk)
        out = replay_sequence(policy, rec, envs, t0, t1, state)
        rough[t0:t1], refined[t0:t1], z[t0:t1] = out["rough"].half(), out["refined"].half(), out["z"].half()
        state = out["state"]
    return rough, refined, z


CNN_LAYERS = {"cnn": 8, "pool": 3}
"""Depth-CNN outputs a decoder arm may read beside z^depth: ``cnn`` its output (64 x 1 x 2 = 128 values, what the
memory reads), ``pool`` the first convolution's output after the max-pool and ELU (32 x 4 x 6 = 768 values, before
the two stride-2 convolutions); the number is how many of the CNN's modules run."""


@torch.no_grad()
def frame_features(policy, rec: Recording, layer: str, batch: int = 1024) -> torch.Tensor:
    """(F, D) fp16 outputs of the student's depth CNN, cut after ``layer`` (:data:`CNN_LAYERS`), for every recorded
    depth pair; ``rec.frame`` indexes them per env and step."""
    net = policy.trcr.cnn.net[:CNN_LAYERS[layer]]
    out = [net(rec.frames[i:i + batch].float().contiguous(memory_format=torch.channels_last)).flatten(1).half()
           for i in range(0, len(rec.frames), batch)]
    return torch.cat(out)


def scores(pred: torch.Tensor, hb: torch.Tensor, batch: int = 8192) -> dict[str, float]:
    """MAE and the foothold / pit signed errors [cm] of maps ``pred`` against ``hb`` (both (M, 33, 17))."""
    tot, n, sums = 0.0, 0, {"foothold_sum": 0.0, "foothold_n": 0.0, "pit_sum": 0.0, "pit_n": 0.0}
    for i in range(0, len(pred), batch):
        p, g = pred[i:i + batch].float(), hb[i:i + batch].float()
        tot += float((p - g).abs().mean((1, 2)).sum())
        n += len(p)
        for k, v in map_bias_sums(p, g).items():
            sums[k] += float(v.sum())
    out = {"mae_cm": 100.0 * tot / n}
    for c in ("foothold", "pit"):
        if sums[f"{c}_n"] > 0:
            out[f"bias_{c}_cm"] = 100.0 * sums[f"{c}_sum"] / sums[f"{c}_n"]
    return out


@torch.no_grad()
def apply(net: torch.nn.Module, rough: torch.Tensor, batch: int = 4096) -> torch.Tensor:
    net.eval()
    return torch.cat([net(rough[i:i + batch].float()) for i in range(0, len(rough), batch)])


def _fit(net: torch.nn.Module, x: torch.Tensor, hb: torch.Tensor, loss_of, *, steps: int, batch: int, lr: float,
         gen: torch.Generator) -> float:
    """Adam on ``loss_of(net, x[i], hb[i])`` over random minibatches, the rate decaying to 0 (cosine); returns the
    seconds it took."""
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    net.train()
    t = time.perf_counter()
    for _ in range(steps):
        i = torch.randint(len(x), (batch,), generator=gen)
        loss = loss_of(net, x[i].float(), hb[i].float())
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
    return time.perf_counter() - t


def train_arm(net: torch.nn.Module, rough: torch.Tensor, hb: torch.Tensor, *, steps: int, batch: int, lr: float,
              edge_weight: float, gen: torch.Generator) -> float:
    """A U-Net on L1(net(rough), hb) (edge-weighted as the student's loss); returns the seconds it took."""
    return _fit(net, rough, hb, lambda n, r, g: map_losses(r, n(r), g, True, edge_weight)["refined_l1"],
                steps=steps, batch=batch, lr=lr, gen=gen)


def train_decoder(dec: torch.nn.Module, z: torch.Tensor, hb: torch.Tensor, *, steps: int, batch: int, lr: float,
                  edge_weight: float, loss: str, gen: torch.Generator) -> float:
    """A rough decoder alone, its inputs (z^depth, maybe with CNN features) -> H^rough: the paper's MSE (``loss``
    'mse') or L1, edge-weighted as the student's loss; returns the seconds it took."""
    key = "rough_mse" if loss == "mse" else "refined_l1"

    def loss_of(n, x, g):
        pred = n(x).view(-1, *BODY_SHAPE)
        return map_losses(pred, pred, g, True, edge_weight)[key]

    return _fit(dec, z, hb, loss_of, steps=steps, batch=batch, lr=lr, gen=gen)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", required=True, help="a depth student with a refine decoder")
    ap.add_argument("--recording", nargs="+", required=True, help="recordings of equal length (sparsewalk pretrain)")
    ap.add_argument("--channels", type=int, nargs="+", default=[4, 8, 16], help="widths of the fresh U-Nets")
    ap.add_argument("--decoders", nargs="*", default=[],
                    help="rough-decoder arms instead of U-Nets: hidden widths as 128,256 (the paper's) or 512,512, "
                         "each trained fresh with MSE; 'own' is the student's decoder trained on, 'L1:128,256' the "
                         "paper's widths with an L1 loss")
    ap.add_argument("--steps", type=int, default=3000, help="Adam steps per arm")
    ap.add_argument("--batch", type=int, default=512, help="maps per Adam step")
    ap.add_argument("--lr", type=float, default=1e-3, help="Adam's rate at the start (cosine decay to 0)")
    ap.add_argument("--val-share", type=float, default=0.25, help="share of each cell's envs held out")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", required=True, help="PREFIX: writes PREFIX.json")
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    policy, cfg, _ = load_policy(a.checkpoint)
    trcr = getattr(policy, "trcr", None)
    if trcr is None or trcr.refine is None:
        raise SystemExit(f"{a.checkpoint} has no refine decoder: allowed a depth student (model.refine on)")
    rec, train_envs, val_envs = recordings_held_out(a.recording, a.val_share)
    rough, refined, z = rough_and_refined(policy, rec)
    flat = lambda x, e: x[:, e].reshape(-1, *x.shape[2:])  # noqa: E731
    r_tr, g_tr = flat(rough, train_envs), flat(rec.hb, train_envs)
    r_va, g_va = flat(rough, val_envs), flat(rec.hb, val_envs)
    edge_weight = cfg.model.recon_edge_weight
    rows = {"rough (the student's)": scores(r_va, g_va), "refined (the student's)": scores(flat(refined, val_envs), g_va)}
    if a.decoders:  # the rough decoder's arms: what z^depth holds, read by decoders of other widths and losses
        feats = {}
        for spec in a.decoders:
            loss, _, widths = spec.rpartition(":")
            extra, _, widths = widths.rpartition("@")
            if extra and extra not in CNN_LAYERS:
                raise SystemExit(f"--decoders {spec}: unknown input {extra!r}, allowed {sorted(CNN_LAYERS)}")
            if extra and extra not in feats:  # z^depth and the depth CNN's cut output of the step's frames
                f = frame_features(policy, rec, extra)[rec.frame]
                feats[extra] = torch.cat([z, f], -1)
            x = feats[extra] if extra else z
            x_tr, x_va = flat(x, train_envs), flat(x, val_envs)
            if widths == "own" and extra:
                raise SystemExit(f"--decoders {spec}: the student's own decoder reads z^depth only")
            dec = trcr.rough if widths == "own" else mlp(x.shape[-1], tuple(int(w) for w in widths.split(",")),
                                                          BODY_SHAPE[0] * BODY_SHAPE[1])
            gen = torch.Generator().manual_seed(a.seed)
            secs = train_decoder(dec, x_tr, g_tr, steps=a.steps, batch=a.batch, lr=a.lr, edge_weight=edge_weight,
                                 loss=(loss or "mse").lower(), gen=gen)
            dec.eval()
            with torch.no_grad():
                pred = torch.cat([dec(x_va[i:i + 4096].float()) for i in range(0, len(x_va), 4096)])
            name = f"rough decoder {spec}"
            rows[name] = {**scores(pred.view(-1, *BODY_SHAPE), g_va), "train_s": secs,
                          "params": sum(p.numel() for p in dec.parameters())}
            print(f"{name}: {rows[name]}", flush=True)
    arms = [] if a.decoders else [("own", trcr.refine)] + [(f"fresh C={c}", UNetRefine(c)) for c in a.channels]
    for name, net in arms:
        gen = torch.Generator().manual_seed(a.seed)
        secs = train_arm(net, r_tr, g_tr, steps=a.steps, batch=a.batch, lr=a.lr, edge_weight=edge_weight, gen=gen)
        rows[name] = {**scores(apply(net, r_va), g_va), "train_s": secs,
                      "params": sum(p.numel() for p in net.parameters())}
        print(f"{name}: {rows[name]}", flush=True)
    print(f"\nheld-out maps: {len(r_va)} ({len(val_envs)} envs), train maps {len(r_tr)}; {a.steps} Adam steps of "
          f"{a.batch}, edge weight {edge_weight:g}\n")
    print("| map | params | MAE [cm] | footholds [cm] | pits [cm] |\n| --- | --- | --- | --- | --- |")
    for name, r in rows.items():
        print(f"| {name} | {r.get('params', '')} | {r['mae_cm']:.2f} | {r.get('bias_foothold_cm', float('nan')):+.2f} "
              f"| {r.get('bias_pit_cm', float('nan')):+.2f} |")
    out = Path(a.out + ".json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"checkpoint": a.checkpoint, "recording": a.recording, "steps": a.steps,
                               "batch": a.batch, "lr": a.lr, "edge_weight": edge_weight, "rows": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
