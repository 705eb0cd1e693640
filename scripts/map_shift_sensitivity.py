"""How far a teacher's actions move when its maps are off by one cell: on the states of a T-RCr recording
(``sparsewalk pretrain --recording``, exact maps), the MSE between each teacher's action means on the recorded
maps and on the same maps moved one 5 cm cell forward, back, left or right (``sensors.heightmap.shift_maps``),
and with uniform noise of ±``--noise`` m per cell. Each teacher reads the maps through its own view of the pits.

    python scripts/map_shift_sensitivity.py ~/campaign/pretrain/rec_s205.pt checkpoints/hmap_gt_s19/policy.pt \
        checkpoints/hmap_gt/policy.pt

A depth student's map is off by about a cell at the edges (docs/model.md), so a teacher whose actions move far
with a shift is a hard labeller: a diagnostic for choosing a labeller or a recipe, not a metric.
"""

from __future__ import annotations

import argparse

import torch


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("recording")
    p.add_argument("teachers", nargs="+")
    p.add_argument("--samples", type=int, default=20000, help="recorded states drawn at random")
    p.add_argument("--noise", type=float, default=0.05, help="uniform noise amplitude per cell [m]")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()
    from sparsewalk.algo.paper_ppo import teacher_input
    from sparsewalk.config import get_preset
    from sparsewalk.eval.policy_io import load_policy
    from sparsewalk.sensors.heightmap import shift_maps
    from sparsewalk.train.pretrain import Recording
    from sparsewalk.train.trainer import teacher_on_maps

    rec = Recording.from_state_dict(torch.load(a.recording, map_location="cpu", weights_only=False, mmap=True))
    T, N = rec.dones.shape
    g = torch.Generator().manual_seed(a.seed)
    idx = torch.randperm(T * N, generator=g)[:a.samples]
    hist, crit = rec.history.reshape(T * N, -1)[idx].float(), rec.critic.reshape(T * N, -1)[idx].float()
    x = teacher_input(hist, crit)
    H = hist.shape[-1]
    maps = x[:, H:]
    n = len(maps)
    variants = {name: shift_maps(maps, torch.full((n,), d)) for d, name in enumerate(("x+", "x-", "y+", "y-"))}
    variants[f"noise {a.noise:g} m"] = maps + (torch.rand(maps.shape, generator=g) * 2 - 1) * a.noise
    student_cfg = get_preset("proposed_campaign")  # the recording's maps: exact (floor -1.5, no pit value)
    print(f"{n:,} states of {a.recording}; action-mean MSE against the recorded maps:")
    print("| teacher | " + " | ".join(variants) + " | mean square of the actions |")
    print("| --- |" + " --- |" * (len(variants) + 1))
    with torch.no_grad():
        for path in a.teachers:
            base, tcfg, _ = load_policy(path)
            t = teacher_on_maps(base, tcfg, student_cfg, H, path)
            a0 = t.action_mean(x)
            mse = [(t.action_mean(torch.cat([hist, m], -1)) - a0).square().mean().item() for m in variants.values()]
            print(f"| {path} | " + " | ".join(f"{v:.4f}" for v in mse) + f" | {a0.square().mean().item():.3f} |")


if __name__ == "__main__":
    main()
